"""OpenCV's StereoSGBM as a second built-in algorithm under tuning.

It proves the engine tunes any algorithm: the same database of tiles, the
same objective (Eq 5.1-5.3, with density = pixels given a valid disparity
per tile pixel), the same rules and reports; only the parameter space and
the evaluator differ.  ``teacher tune --algorithm sgbm``.

Tuned, as one channel of eight values (``block-p1-p2-uniqueness-
speckle_window-speckle_range-disp12-prefilter``):

    block           r, the block is 2r+1 pixels square (blockSize 3..15)
    p1, p2          smoothness penalties for disparity changes of 1 and of
                    more than 1 between neighbours (p1 <= p2; OpenCV's rule
                    of thumb is 8 and 32 times blockSize^2)
    uniqueness      margin in percent by which the best cost must win
    speckle_window  largest speckle (pixels) the filter removes; 0 = off
    speckle_range   disparity variation (px) within a connected component
    disp12          largest left-right check difference (px); 0 = off
    prefilter       truncation of the prefiltered x-derivative (1..63)

Not tuned: numDisparities is each scene's search range rounded up to a
multiple of 16; minDisparity 0; mode SGBM.  One thread per test.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import cv2
import numpy as np

from engine.algorithms.stereo import DatabaseSpec, TiledEvaluator, run_clock_times
from knowledge_base.errors import UsageError
from knowledge_base.evaluator import Measurement
from knowledge_base.space import Parameter, ParameterSpace, Params
from stereo import Database, Objective, StereoInputError, nearest_fill

SGBM_PARAMETERS: tuple[Parameter, ...] = (
    Parameter("block", 1, 7, unit="px", integer=True, scale=1.0,
              doc="half-width r of the matched block (blockSize = 2r+1)"),
    Parameter("p1", 0, 2000, unit="cost", integer=True, scale=100.0,
              doc="penalty of a disparity change of 1 between neighbours"),
    Parameter("p2", 1, 8000, unit="cost", integer=True, scale=400.0,
              doc="penalty of a disparity change of more than 1 between neighbours"),
    Parameter("uniqueness", 0, 30, unit="%", integer=True, scale=3.0,
              doc="margin by which the best matching cost must beat the second"),
    Parameter("speckle_window", 0, 200, unit="px", integer=True, scale=20.0,
              doc="largest speckle removed by the speckle filter (0 = off)"),
    Parameter("speckle_range", 0, 8, unit="px", integer=True, scale=1.0,
              doc="disparity variation within one connected component"),
    Parameter("disp12", 0, 10, unit="px", integer=True, scale=1.0,
              doc="largest difference allowed by the left-right check (0 = off)"),
    Parameter("prefilter", 1, 63, unit="intensity", integer=True, scale=6.0,
              doc="truncation of the prefiltered image derivative"),
)

SGBM_SEEDS = {
    # bench/stereo.py's SGBM: block 5, P1 = 8*25, P2 = 32*25, uniqueness 10.
    "bench": "2-200-800-10-0-0-0-63",
    # OpenCV's stereo_match.py sample: block 3, speckle filter and LR check on.
    "sample": "1-72-288-10-100-2-1-63",
    # A smoother, larger block.
    "smooth": "3-392-1568-5-50-1-1-31",
}

# Deterministic "work" time for Objective(time="work"): SGBM's cost is about
# linear in pixels x disparities.
WORK_PER_CELL = 2e-9


def sgbm_space() -> ParameterSpace:
    return ParameterSpace(
        name="opencv-sgbm", channel=SGBM_PARAMETERS, min_channels=1, max_channels=1,
        ordered=(("p1", "p2"),), named=dict(SGBM_SEEDS),
        doc="OpenCV StereoSGBM (semi-global block matching)",
    )


@dataclass
class _Result:
    """The part of a MatchResult the objective reads."""

    disparity: np.ndarray
    roi: tuple[int, int, int, int]

    @property
    def dense(self) -> np.ndarray:
        return nearest_fill(self.disparity)


def _gray8(img: np.ndarray) -> np.ndarray:
    a = np.asarray(img)
    if a.ndim == 3:
        a = cv2.cvtColor(np.clip(a, 0, 255).astype(np.uint8), cv2.COLOR_RGB2GRAY)
    return np.clip(a, 0, 255).astype(np.uint8)


class SgbmEvaluator(TiledEvaluator):
    """StereoSGBM on a tiled stereo database, scored by Eq 5.1-5.3.

    Measurement.components: density, error (px), accuracy, time, penalty, q.
    Measurement.diagnostics: valid (pixels with a disparity), pixels (tile
    area), time, t0, cpu, wall, work, disparities.
    """

    algorithm = "sgbm"

    def __init__(self, database: DatabaseSpec | Database | str | None = None,
                 objective: Objective | None = None) -> None:
        if isinstance(database, str) or database is None:
            database = DatabaseSpec(database)
        self.database = database
        self.objective = objective if objective is not None else Objective()
        self.space = sgbm_space()

    def matcher(self, params: Params, search: int):
        block, p1, p2, uniq, sw, sr, d12, cap = (round(v) for v in params.channels[0])
        size = 2 * block + 1
        return cv2.StereoSGBM_create(
            minDisparity=0, numDisparities=16 * math.ceil(search / 16), blockSize=size,
            P1=p1, P2=p2, uniquenessRatio=uniq, speckleWindowSize=sw, speckleRange=sr,
            disp12MaxDiff=d12 if d12 > 0 else -1, preFilterCap=cap,
        )

    def disparity(self, params: Params, image: str) -> np.ndarray:
        """SGBM's disparity map (px, NaN where it has none) of ``image``'s crop, for pictures."""
        cv2.setNumThreads(1)
        views = self.db.views(image)
        try:
            raw = self.matcher(params, views.search).compute(_gray8(views.left),
                                                             _gray8(views.right))
        except (cv2.error, ValueError, IndexError) as exc:
            raise UsageError(f"{image}: SGBM failed: {exc}".splitlines()[0]) from None
        disp = raw.astype(np.float32) / 16.0
        disp[raw < 0] = np.nan
        return disp

    def evaluate(self, params: Params, image: str) -> Measurement:
        cv2.setNumThreads(1)
        try:
            views = self.db.views(image)
        except StereoInputError as exc:
            raise UsageError(str(exc)) from None
        wall0, cpu0 = time.perf_counter(), time.process_time()
        try:
            matcher = self.matcher(params, views.search)
            raw = matcher.compute(_gray8(views.left), _gray8(views.right))
        except (cv2.error, ValueError, IndexError) as exc:
            return Measurement.failed(f"{image}: SGBM failed: {exc}".splitlines()[0],
                                      time.perf_counter() - wall0)
        cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
        disp = raw.astype(np.float32) / 16.0
        disp[raw < 0] = np.nan
        h, w = raw.shape
        ndisp = matcher.getNumDisparities()
        work = h * w * ndisp * WORK_PER_CELL
        charged = self.objective.charge(cpu=cpu, wall=wall, work=work)
        result = _Result(disp, views.tile.roi)
        score = self.objective.score(result, views.gt_tile, charged, key=image)
        x0, y0, x1, y1 = views.tile.roi
        return Measurement(
            quality=score.quality,
            components={"density": score.density, "error": score.error,
                        "accuracy": score.accuracy, "time": score.seconds,
                        "penalty": score.penalty, "q": score.quality},
            seconds=score.seconds,
            diagnostics={"valid": float(score.matched), "pixels": float((x1 - x0) * (y1 - y0)),
                         "time": float(score.seconds), "t0": float(self.objective.t0),
                         **run_clock_times(self.objective.time, cpu=cpu, wall=wall, work=work),
                         "disparities": float(ndisp)},
        ).checked()

    def __repr__(self) -> str:
        where = (self.database.describe() if isinstance(self.database, DatabaseSpec)
                 else f"{len(self.database.tiles)} tiles in memory")
        return f"SgbmEvaluator({where}, {self.objective})"
