"""Evaluators: the algorithms TEACHER tunes, behind knowledge_base.evaluator.Evaluator.

:class:`StereoEvaluator` runs the multi-channel edgel matcher (``stereo``) on
one tile of an image database and scores it with the objective of Eq 5.1-5.3.
It is cheap to build and to pickle: it holds only the database's description
(:class:`DatabaseSpec`) and the objective; each process opens the database
once, on first use, and keeps it (with its cut tiles) for every later test.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2

from engine.algorithms.registry import stereo_space
from knowledge_base.errors import UsageError
from knowledge_base.evaluator import Measurement
from knowledge_base.space import ParameterSpace, Params
from stereo import Database, Objective, StereoInputError, match_pair, prepare
from stereo.database import TILE

# The objective's defaults (Eq 5.1-5.3); why these values: engine/cli/options.py.
DEFAULT_T0 = 0.015  # seconds
DEFAULT_Q = 200.0   # 1/second
DEFAULT_EMAX = 5.0  # pixels, table 6.2's first objective

# Options of stereo.match_pair a user may fix for a whole run (table 5.1's
# hand-set parameters); everything else a candidate decides.
MATCHER_OPTIONS = ("search", "min_disparity", "vertical", "gradient", "orientation", "intensity",
                   "refine", "reach", "continuity")


@dataclass(frozen=True)
class DatabaseSpec:
    """Where the test images come from; opening it is deferred and cached per process.

    path       a scene folder or a folder of scene folders; None = the built-in
               motorcycle pair
    tile_size  side of a test image (pixels)
    limit      keep only this many tiles, spread evenly over the database
    sample_seed  with ``limit``: draw the tiles at random with this seed instead
    """

    path: str | None = None
    tile_size: int = TILE
    limit: int | None = None
    sample_seed: int | None = None

    def open(self) -> Database:
        """The database, read once per process."""
        db = _OPEN.get(self)
        if db is None:
            try:
                db = Database.open(self.path, tile_size=self.tile_size, limit=self.limit,
                                   sample_seed=self.sample_seed)
            except StereoInputError as exc:
                raise UsageError(str(exc)) from None
            _OPEN[self] = db
        return db

    def describe(self) -> str:
        where = "built-in motorcycle pair (scikit-image)" if self.path is None else self.path
        extra = ""
        if self.limit and self.sample_seed is not None:
            extra = f", {self.limit} tiles drawn at random (tile seed {self.sample_seed})"
        elif self.limit:
            extra = f", {self.limit} tiles spread evenly"
        return f"{where}, {self.tile_size}px tiles{extra}"


_OPEN: dict[DatabaseSpec, Database] = {}


def run_clock_times(clock: str, *, cpu: float, wall: float, work: float) -> dict[str, float]:
    """The timings a test's diagnostics carry: the run's clock and the work count.

    Anything a rule can read must be as deterministic as the clock the run chose:
    under ``--time work`` a test's diagnostics hold no wall or CPU seconds, so
    neither the rules' decisions nor the facts recorded with each firing vary
    from one run of the same seed to the next.
    """
    out = {"work": float(work)}
    if clock == "cpu":
        out["cpu"] = float(cpu)
    elif clock == "wall":
        out["wall"] = float(wall)
    return out


def _quiet_threads() -> None:
    # One test, one thread: the executor parallelises across processes, and a
    # CPU time charged to a test must not include helper threads.
    cv2.setNumThreads(1)


class TiledEvaluator:
    """What every evaluator on the tiled stereo database shares: its tiles.

    ``database`` is a DatabaseSpec (opened lazily, once per process) or an
    open Database.
    """

    database: DatabaseSpec | Database

    @property
    def db(self) -> Database:
        if isinstance(self.database, Database):
            return self.database
        return self.database.open()

    def images(self) -> Sequence[str]:
        """Tile ids (``scene@x,y``) in database order."""
        return self.db.ids()


class StereoEvaluator(TiledEvaluator):
    """The edgel matcher on a tiled stereo database, scored by Eq 5.1-5.3.

    Parameters
    ----------
    database : DatabaseSpec, Database, str or None
        The test images: a spec (opened lazily, once per process), an already
        open Database (shipped whole when pickled; for synthetic or in-memory
        scenes), or a path (None = built-in).
    objective : Objective, optional
        t0, q, e_max, the time mode and probes; defaults to ``Objective()``.
    matcher : mapping, optional
        Fixed match_pair options (``MATCHER_OPTIONS``), e.g. ``{"gradient": 10}``.
        ``search`` defaults to each scene's search range.

    Measurement.components: density, error (px, inf when nothing could be
    scored), accuracy, time (the charged time), penalty, q.
    Measurement.diagnostics: sums over channels of edgels, right_edgels,
    matched, ambiguous, dissimilar, resolved, predicted, pairs; cpu, wall and
    work times; matched_pixels; channels; and per channel ``ch<k>.<name>``
    (k = 1 for the coarsest) for the same counts and ``ch<k>.seconds``.
    """

    def __init__(
        self,
        database: DatabaseSpec | Database | str | Path | None = None,
        objective: Objective | None = None,
        *,
        matcher: Mapping[str, float] | None = None,
    ) -> None:
        if isinstance(database, (str, Path)) or database is None:
            database = DatabaseSpec(None if database is None else str(database))
        self.database = database
        self.objective = objective if objective is not None else Objective()
        options = dict(matcher or {})
        unknown = set(options) - set(MATCHER_OPTIONS)
        if unknown:
            raise UsageError(f"unknown matcher option(s) {sorted(unknown)}; "
                             f"choose from {', '.join(MATCHER_OPTIONS)}")
        self.matcher = options
        self.space: ParameterSpace = stereo_space()

    # ----------------------------------------------------------- protocol

    def evaluate(self, params: Params, image: str) -> Measurement:
        """Match ``image`` with ``params`` and score it; a matcher failure is a failed Measurement."""
        _quiet_threads()
        db = self.db
        try:
            views = db.views(image)
        except StereoInputError as exc:
            raise UsageError(str(exc)) from None
        options = {"search": views.search, **self.matcher}
        prepare()  # the matcher's compiled kernels, loaded once per process, not timed
        wall0, cpu0 = time.perf_counter(), time.process_time()
        try:
            result = match_pair(views.left, views.right, channels=params.channels,
                                roi=views.tile.roi, **options)
        except (StereoInputError, cv2.error, ValueError, MemoryError) as exc:
            wall = time.perf_counter() - wall0
            return Measurement.failed(f"{image}: matcher failed: {exc}".splitlines()[0], wall)
        cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
        charged = self.objective.charge(cpu=cpu, wall=wall, work=result.work)
        score = self.objective.score(result, views.gt_tile, charged, key=image)
        diagnostics: dict[str, float] = {
            **run_clock_times(self.objective.time, cpu=cpu, wall=wall, work=result.work),
            "matched_pixels": float(score.matched), "scored": float(score.scored),
            "channels": float(len(result.channels)),
        }
        for name in _COUNTS:
            diagnostics[name] = float(sum(getattr(c, name) for c in result.channels))
        walls = sum(ch.seconds for ch in result.channels)
        for k, ch in enumerate(result.channels, 1):
            for name in _COUNTS:
                diagnostics[f"ch{k}.{name}"] = float(getattr(ch, name))
            # The channel's share of the charged time, in the run's clock: under
            # --time work its share of the work, so a rule reading it (which
            # channel is slowest) decides the same way in every run.
            if self.objective.time == "work":
                diagnostics[f"ch{k}.seconds"] = charged * (ch.work / result.work
                                                           if result.work > 0 else 0.0)
            else:
                diagnostics[f"ch{k}.seconds"] = charged * (ch.seconds / walls if walls > 0
                                                           else 1.0 / len(result.channels))
        return Measurement(
            quality=score.quality,
            components={
                "density": score.density, "error": score.error, "accuracy": score.accuracy,
                "time": score.seconds, "penalty": score.penalty, "q": score.quality,
            },
            seconds=score.seconds,
            diagnostics=diagnostics,
        ).checked()

    def __repr__(self) -> str:
        where = (self.database.describe() if isinstance(self.database, DatabaseSpec)
                 else f"{len(self.database.tiles)} tiles in memory")
        return f"StereoEvaluator({where}, {self.objective})"


_COUNTS = ("edgels", "right_edgels", "matched", "ambiguous", "dissimilar", "resolved",
           "predicted", "pairs")
