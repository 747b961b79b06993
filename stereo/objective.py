"""The objective the matcher is tuned for (thesis 5.2, Eq 5.1-5.3).

q(i, P) = d * a * p(t): density d = matched pixels per pixel of the tile,
accuracy a = max(0, 1 - err / e_max) with err the mean absolute disparity error
against ground truth, and the time penalty p(t) = (1 + e^{-q t0}) / (1 + e^{q (t - t0)}).
The objective of a candidate is the mean of q over the test images.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from stereo.errors import StereoInputError
from stereo.matching import MatchResult

TIME_MODES = ("cpu", "wall", "work")


def penalty(t: float, t0: float, q: float) -> float:
    """Time penalty p(t) of Eq 5.1: 1 at t = 0, 1/2-ish at t0, falling towards 0.

    ``t`` and ``t0`` in one time unit (seconds), ``q`` in its inverse (1/second).
    """
    # Eq 5.1, written to stay finite for large q * t.
    z = q * (t - t0)
    if z > 700.0:
        return 0.0
    return (1.0 + math.exp(-q * t0)) / (1.0 + math.exp(z))


def accuracy(error: float, e_max: float) -> float:
    """Normalised accuracy: 1 at zero error, 0 at ``e_max`` pixels or more (thesis 5.2)."""
    if not math.isfinite(error):
        return 0.0
    return max(0.0, 1.0 - error / e_max)


def quality(density: float, acc: float, pen: float) -> float:
    """q(i, P) of Eq 5.2."""
    return density * acc * pen


def objective(qualities: Iterable[float]) -> float:
    """O(P, B) of Eq 5.3: the mean quality over the images (0 for none)."""
    qs = list(qualities)
    return sum(qs) / len(qs) if qs else 0.0


@dataclass(frozen=True)
class TileScore:
    """The parts of q(i, P) for one tile.

    density  matched pixels per tile pixel
    error    mean |d - gt| (px) at the scored points; inf when none could be scored
    accuracy max(0, 1 - error / e_max)
    seconds  time charged (in the Objective's time mode)
    penalty  p(seconds)
    quality  density * accuracy * penalty
    matched  matched pixels in the tile
    scored   points at which the error was measured
    """

    density: float
    error: float
    accuracy: float
    seconds: float
    penalty: float
    quality: float
    matched: int
    scored: int


@dataclass(frozen=True)
class Objective:
    """The user's objective: Eq 5.1-5.3 with their t0, q and e_max.

    t0     time limit (seconds)
    q      steepness of the penalty (1/second)
    e_max  error (pixels) at which accuracy reaches 0
    time   what t is: "work" (default: the matcher's deterministic work count,
           MatchResult.work, times ``scale``; see stereo/clock.py), "cpu"
           (process CPU time of the test) or "wall"
    scale  seconds of this machine per nominal work second (``time="work"``);
           1.0 = the nominal seconds of the development machine.  TEACHER's
           command line sets it from this machine's calibration
    probes 0 to score every matched pixel with known ground truth; k > 0 to
           score k fixed probe points per tile read from the dense
           (nearest-neighbour) map, as the thesis did with k = 10
    """

    t0: float = 0.015
    q: float = 200.0
    e_max: float = 5.0
    time: str = "work"
    probes: int = 0
    scale: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.t0) and self.t0 >= 0):
            raise StereoInputError(f"t0 = {self.t0}: the time limit must be >= 0")
        if not (math.isfinite(self.q) and self.q > 0):
            raise StereoInputError(f"q = {self.q}: the penalty steepness must be > 0")
        if not (math.isfinite(self.e_max) and self.e_max > 0):
            raise StereoInputError(f"e_max = {self.e_max}: the largest error must be > 0 px")
        if self.time not in TIME_MODES:
            raise StereoInputError(f"time = {self.time!r}: choose one of {', '.join(TIME_MODES)}")
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise StereoInputError(f"scale = {self.scale}: seconds per work-second must be > 0")
        if self.probes < 0:
            raise StereoInputError(f"probes = {self.probes}: give 0 (every match) or k > 0")

    def charge(self, *, cpu: float, wall: float, work: float) -> float:
        """The time (seconds) charged to a test that took ``cpu``, ``wall`` and ``work``."""
        if self.time == "work":
            return work * self.scale
        return cpu if self.time == "cpu" else wall

    def clock(self) -> str:
        """What the charged time is, in a few words."""
        if self.time == "work":
            return (f"work: deterministic work count x {self.scale:.3g} s "
                    f"(least CPU time of this machine)")
        if self.time == "cpu":
            return "cpu: process CPU time of each test (varies with load)"
        return "wall: wall-clock time of each test (varies with load)"

    def score(self, result: MatchResult, gt_tile: np.ndarray, seconds: float, *,
              key: str = "") -> TileScore:
        """Score ``result`` against the tile's ground truth (NaN = unknown).

        ``gt_tile`` covers exactly the result's roi; ``key`` (the tile id) seeds
        the choice of probe points, so every candidate is probed at the same points.
        """
        x0, y0, x1, y1 = result.roi
        sparse = result.disparity[y0:y1, x0:x1]
        if gt_tile.shape != sparse.shape:
            raise StereoInputError(f"ground truth {gt_tile.shape} does not cover roi {sparse.shape}")
        matched = np.isfinite(sparse)
        n_matched = int(matched.sum())
        density = n_matched / sparse.size
        if self.probes:
            points = probe_points(gt_tile, self.probes, key)
            dense = result.dense[y0:y1, x0:x1]
            est = dense[points] if n_matched else np.full(points[0].size, np.nan)
            diffs = np.abs(est - gt_tile[points])
        else:
            use = matched & np.isfinite(gt_tile)
            diffs = np.abs(sparse[use] - gt_tile[use])
        scored = int(np.isfinite(diffs).sum())
        error = float(np.nanmean(diffs)) if scored else math.inf
        acc = accuracy(error, self.e_max)
        pen = penalty(seconds, self.t0, self.q)
        return TileScore(density, error, acc, seconds, pen, quality(density, acc, pen),
                         n_matched, scored)


def probe_points(gt_tile: np.ndarray, k: int, key: str) -> tuple[np.ndarray, np.ndarray]:
    """k fixed pixels with known ground truth, the same for every candidate on a tile."""
    rows, cols = np.nonzero(np.isfinite(gt_tile))
    if rows.size == 0:
        return rows, cols
    rng = np.random.default_rng(zlib.crc32(key.encode()))
    pick = rng.choice(rows.size, size=min(k, rows.size), replace=False)
    pick.sort()
    return rows[pick], cols[pick]
