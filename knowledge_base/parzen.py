"""A Parzen model of the tested candidates: where the good ones lie, and the others.

The density of Bergstra et al.'s tree-structured Parzen estimator (Optuna's
TPE), on any ParameterSpace: split the tested candidates by score into the
good (the top quarter) and the rest, put a kernel density l(x) over the good
and g(x) over the rest -- the channel count as a smoothed categorical, the
channel values in normalised coordinates (value / Parameter.scale), each
density mixed with a uniform prior over the space -- draw a few dozen points
from l, and keep the one with the greatest ratio l(x)/g(x) that lies in
unexplored space.  rules/model_proposals.py proposes with it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from knowledge_base.space import ParameterSpace, Params, SpaceError

# The good candidates are this top share by score (TPE's gamma), at least MIN_GOOD.
GOOD_SHARE = 0.25
MIN_GOOD = 2
# Draws from the good density per proposal.
SAMPLES = 48
# Kernel bandwidths in parameter scales (a scale is a tenth of a range by default):
# Scott's rule on the points of one channel count, kept within these bounds; one
# point alone gets DEFAULT_BAND.
MIN_BAND = 0.5
MAX_BAND = 3.0
DEFAULT_BAND = 1.0
# Each density is mixed with the uniform prior at the weight of this many points,
# and each channel count gets this many pseudo-candidates (Laplace smoothing).
PRIOR_WEIGHT = 1.0
COUNT_SMOOTHING = 1.0


def split_good(scored: Sequence[tuple[float, int, Params]], share: float = GOOD_SHARE,
               least: int = MIN_GOOD) -> tuple[list, list]:
    """(good, others) of ``scored`` = (score, cid, params) triples: the top ``share`` by
    score (at least ``least``, ties to the lower cid), and the rest."""
    ranked = sorted(scored, key=lambda s: (-s[0], s[1]))
    k = min(len(ranked), max(least, math.ceil(share * len(ranked))))
    return ranked[:k], ranked[k:]


def _bounds(space: ParameterSpace, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Normalised lower and upper bounds of a point of ``k`` channels."""
    params = list(space.channel) * k + list(space.shared)
    return (np.array([p.low / p.scale for p in params]),
            np.array([p.high / p.scale for p in params]))


def to_params(space: ParameterSpace, k: int, x: np.ndarray) -> Params:
    """The point of ``k`` channels whose normalised coordinates are ``x`` (not repaired)."""
    m = len(space.channel)
    x = x.tolist()
    chans = tuple(tuple(x[i * m + j] * p.scale for j, p in enumerate(space.channel))
                  for i in range(k))
    off = k * m
    shared = tuple(x[off + j] * p.scale for j, p in enumerate(space.shared))
    return Params(chans, shared)


def bandwidths(points: np.ndarray) -> np.ndarray:
    """Per-coordinate kernel widths for ``points`` (rows), Scott's rule, bounded."""
    n, d = points.shape
    if n < 2:
        return np.full(d, DEFAULT_BAND)
    h = points.std(axis=0, ddof=1) * n ** (-1.0 / (d + 4))
    return np.clip(h, MIN_BAND, MAX_BAND)


class Parzen:
    """A kernel density over points of one space, the channel count categorical.

    ``log_pdf(k, x)`` = log p(k) + log f_k(x), with p(k) the smoothed share of
    the points with k channels and f_k the Gaussian kernels on those points
    mixed with the uniform prior over the space's box.
    """

    def __init__(self, space: ParameterSpace, points: Sequence[Params]):
        self.space = space
        self.counts = list(range(space.min_channels, space.max_channels + 1))
        by_k: dict[int, list] = {k: [] for k in self.counts}
        for p in points:
            if p.n_channels in by_k:
                by_k[p.n_channels].append(space.vector(p))
        self.box = {k: _bounds(space, k) for k in self.counts}
        self.points = {k: np.array(v, dtype=float).reshape(len(v), len(self.box[k][0]))
                       for k, v in by_k.items()}
        self.bands = {k: bandwidths(v) if len(v) else None for k, v in self.points.items()}
        total = sum(len(v) for v in self.points.values()) + COUNT_SMOOTHING * len(self.counts)
        self.p_count = {k: (len(v) + COUNT_SMOOTHING) / total for k, v in self.points.items()}
        # What every log_pdf and sample of this density reads, worked out once: the log
        # of the prior's term, the kernels' log normaliser, the log of p(k) and of the
        # mixture's weight, and the draw probabilities (the same numbers, in the same
        # order of operations, as working them out at every call).
        probs = np.array([self.p_count[k] for k in self.counts])
        self._p_count = probs / probs.sum()
        self._prior_term, self._log_h, self._log_p, self._log_n, self._p_kernel = {}, {}, {}, {}, {}
        for k in self.counts:
            lo, hi = self.box[k]
            self._prior_term[k] = math.log(PRIOR_WEIGHT) - float(np.sum(np.log(hi - lo)))
            n = len(self.points[k])
            if n:
                self._log_h[k] = np.sum(np.log(self.bands[k]))
            self._log_p[k] = math.log(self.p_count[k])
            self._log_n[k] = math.log(n + PRIOR_WEIGHT)
            weights = np.r_[np.ones(n), PRIOR_WEIGHT]
            self._p_kernel[k] = weights / weights.sum()

    def log_pdf(self, k: int, x: np.ndarray) -> float:
        pts = self.points[k]
        terms = [self._prior_term[k]]
        if len(pts):
            z = (x - pts) / self.bands[k]
            terms += (-0.5 * (z * z).sum(axis=1) - self._log_h[k]
                      - 0.5 * len(x) * math.log(2 * math.pi)).tolist()
        top = max(terms)
        mix = top + math.log(sum(math.exp(t - top) for t in terms))
        return self._log_p[k] + mix - self._log_n[k]

    def sample(self, rng: np.random.Generator) -> tuple[int, np.ndarray]:
        """One draw: a channel count, then a kernel (or the prior), then a point."""
        k = self.counts[int(rng.choice(len(self.counts), p=self._p_count))]
        pts = self.points[k]
        lo, hi = self.box[k]
        p = self._p_kernel[k]
        j = int(rng.choice(len(p), p=p))
        if j == len(pts):
            return k, rng.uniform(lo, hi)
        return k, pts[j] + self.bands[k] * rng.normal(size=len(lo))


def model_proposal(space: ParameterSpace, good: Sequence[Params], others: Sequence[Params],
                   known: Sequence[Params], radius: float, rng: np.random.Generator,
                   samples: int = SAMPLES) -> tuple[Params, float] | None:
    """The draw from the good density with the greatest l(x)/g(x) that lies in the
    space and in unexplored space (no known point within ``radius``), with that ratio;
    None when every draw is explored or invalid.

    Draws are repaired into the space (clipped, quantised, low <= high: a low
    drawn above its high meets it halfway, so equal thresholds are reachable).
    """
    lx, gx = Parzen(space, good), Parzen(space, others)
    best: tuple[float, Params] | None = None
    seen: set[Params] = set()
    for _ in range(samples):
        k, x = lx.sample(rng)
        try:
            point = space.check(space.repair(to_params(space, k, x)))
        except SpaceError:
            continue
        if point in seen:
            continue
        seen.add(point)
        v = np.array(space.vector(point))
        ratio = lx.log_pdf(k, v) - gx.log_pdf(k, v)
        # Only a draw that would be the best so far needs the (dearer) unexplored test.
        if (best is None or ratio > best[0]) and space.unexplored(point, known, radius):
            best = (ratio, point)
    if best is None:
        return None
    return best[1], math.exp(best[0])


def nearest(space: ParameterSpace, point: Params, among: Sequence[tuple[float, int, Params]]) -> int:
    """The cid of the candidate of ``among`` (score, cid, params) nearest ``point``; the best
    one when none has its channel count."""
    same = [(space.distance(point, p), cid) for _, cid, p in among
            if p.n_channels == point.n_channels]
    if same:
        return min(same)[1]
    return max(among, key=lambda s: (s[0], -s[1]))[1]
