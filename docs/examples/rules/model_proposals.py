"""Model proposals: a new candidate drawn from a model of the tested ones.

Knowledge held here: where the good candidates of a run lie, and where the
others lie, says where the next good one is likely to be.  This is the idea
of Bergstra et al.'s tree-structured Parzen estimator (Optuna's TPE): split
the tested candidates by score into the good (the top quarter) and the rest,
put a kernel density l(x) over the good and g(x) over the rest -- the
channel count as a smoothed categorical, the channel values in normalised
coordinates (value / Parameter.scale), each density mixed with a uniform
prior over the space -- draw a few dozen points from l, and propose the one
with the greatest ratio l(x)/g(x) that lies in unexplored space.

Table 5.2's rules move from one reference candidate by transforms; this rule
can jump to a channel count or a region (one channel with low, equal
thresholds, say) that no short transform of a seed reaches.

How it takes part in a generation episode without disturbing Table 5.2's
order: in the episodes rules/turns.py gives this file by its yield (without
turns, every EVERY-th episode), once MIN_SCORED candidates have a score,
it takes the episode at its first step (``select``, rank above rule 1) and
proposes; when the model has too little to go on or every draw lands on
explored ground it says so and leaves the episode to rule 1 as if it had
never looked.

Opt-in, not a built-in rule: measured with bench/peers.py (10 seeds, budgets
200/400/800) it did not beat Table 5.2 alone by more than the seed-to-seed
noise.  Load it with ``teacher tune --rules docs/examples/rules/model_proposals.py``
(or ``bench/peers.py --teacher-rules`` the same path).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from knowledge_base.expert import AS, MATCH, TEST, Rule
from knowledge_base.facts import Episode, Policy, Proposal
from knowledge_base.ranks import rank
from knowledge_base.space import ParameterSpace, Params, SpaceError

# The rule takes every EVERY-th generation episode (the others stay Table 5.2's),
# once this many candidates have been tested.
EVERY = 2
MIN_SCORED = 10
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
# A point is unexplored when no candidate lies within this share of the radius
# (the same test Table 5.2's rules 6 and 7 use).
UNEXPLORED_SHARE = 0.25


# ------------------------------------------------------------------ model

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
    chans = tuple(tuple(float(x[i * m + j] * p.scale) for j, p in enumerate(space.channel))
                  for i in range(k))
    off = k * m
    shared = tuple(float(x[off + j] * p.scale) for j, p in enumerate(space.shared))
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
        self.points = {k: np.array(v, dtype=float).reshape(len(v), len(_bounds(space, k)[0]))
                       for k, v in by_k.items()}
        self.bands = {k: bandwidths(v) if len(v) else None for k, v in self.points.items()}
        total = sum(len(v) for v in self.points.values()) + COUNT_SMOOTHING * len(self.counts)
        self.p_count = {k: (len(v) + COUNT_SMOOTHING) / total for k, v in self.points.items()}

    def log_pdf(self, k: int, x: np.ndarray) -> float:
        lo, hi = _bounds(self.space, k)
        log_prior = -float(np.sum(np.log(hi - lo)))
        pts = self.points[k]
        terms = [math.log(PRIOR_WEIGHT) + log_prior]
        if len(pts):
            h = self.bands[k]
            z = (x - pts) / h
            terms += list(-0.5 * np.sum(z * z, axis=1) - np.sum(np.log(h))
                          - 0.5 * len(x) * math.log(2 * math.pi))
        top = max(terms)
        mix = top + math.log(sum(math.exp(t - top) for t in terms))
        return math.log(self.p_count[k]) + mix - math.log(len(pts) + PRIOR_WEIGHT)

    def sample(self, rng: np.random.Generator) -> tuple[int, np.ndarray]:
        """One draw: a channel count, then a kernel (or the prior), then a point."""
        probs = np.array([self.p_count[k] for k in self.counts])
        k = self.counts[int(rng.choice(len(self.counts), p=probs / probs.sum()))]
        pts = self.points[k]
        lo, hi = _bounds(self.space, k)
        weights = np.r_[np.ones(len(pts)), PRIOR_WEIGHT]
        j = int(rng.choice(len(weights), p=weights / weights.sum()))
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
        if not space.unexplored(point, known, radius):
            continue
        v = np.array(space.vector(point))
        ratio = lx.log_pdf(k, v) - gx.log_pdf(k, v)
        if best is None or ratio > best[0]:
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


# ---------------------------------------------------------------- rules

class ModelProposals:
    @Rule(
        AS.ep << Episode(eid=MATCH.eid, step="select", turn=MATCH.turn),
        TEST(lambda eid, turn: turn == "model_proposals" or (turn == "" and eid % EVERY == 0)),
        Policy(radius=MATCH.radius),
        salience=rank("model_propose_from_good_density"),
    )
    def model_propose_from_good_density(self, ep, eid, turn, radius):
        """In this file's turns (rules/turns.py; without turns, every other episode),
        propose where the good candidates are dense and the others sparse: draw from a
        density over the top quarter by score and keep the unexplored draw with the
        greatest ratio to the density over the rest (TPE).  With too few tested
        candidates, or no unexplored draw, Table 5.2's rule 1 takes the episode."""
        tested = [c for c in self.candidates() if c["n"] > 0]
        score = self.pool_statistics(tested)[0] if tested else []
        scored = [(float(s), c["cid"], c["params"]) for s, c in zip(score, tested)
                  if math.isfinite(s)]
        if len(scored) < MIN_SCORED:
            return  # too early for a model; said nowhere, it would repeat every episode
        good, others = split_good(scored)
        found = model_proposal(self.space, [p for *_, p in good], [p for *_, p in others],
                               self.known_points(), UNEXPLORED_SHARE * radius, self.rng)
        if found is None:
            self.note(f"model: no draw from the density of {len(good)} good candidates "
                      f"reached unexplored space; Table 5.2 continues", episode=eid)
            return
        point, ratio = found
        parent = nearest(self.space, point, good)
        because = (f"model: l(x)/g(x) = {ratio:.3g} over {len(good)} good / {len(others)} "
                   f"others; nearest good C{parent}")
        self.retract(ep)
        self.assert_fact(Proposal(eid=eid, params=point, parent=parent,
                                  rule="model_propose_from_good_density", because=because))
        self.note(f"{because}; propose {self.space.format(point)}", cids=[parent], episode=eid)
