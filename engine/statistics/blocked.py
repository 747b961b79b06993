"""Candidate scores that discount which images a candidate happened to be tested on.

TEACHER tests every candidate on the same seeded sequence of images (a
blocked design, as racing tools do), so a candidate with k tests has seen
the first k images of the sequence.  Images differ far more than candidates
do (a textured tile gives every candidate a high quality, a blank one a low
one), so raw sample means of candidates with different test counts are not
comparable: the one that has seen only the easy first images looks best.

The additive model q(c, i) = mu_c + beta_i + noise separates the two: mu_c
is the candidate's quality on the average image, beta_i the image's effect.
It is fitted by a few rounds of backfitting over every result so far (cheap:
bincounts over the results).  Guidance, stage cuts, generation and the final
selection compare candidates by mu_c, with the residual variance as their
variance, so image-to-image spread no longer swamps candidate differences.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from knowledge_base.lazy import LazyModule

# Imported at first use: scipy.special costs ~0.3 s of CPU at start-up (knowledge_base/lazy.py).
special = LazyModule("scipy.special")

ROUNDS = 6


def fit_additive(cand: np.ndarray, image: np.ndarray, q: np.ndarray, *, n_cand: int,
                 n_image: int, rounds: int = ROUNDS,
                 start: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Backfit q = mu[cand] + beta[image]; beta is centred (mean 0 over seen images).

    ``start`` is a previous beta to begin from (a refit after a few more results
    needs only a round or two).  Returns (mu, beta); entries of candidates or
    images without data are nan / 0.
    """
    mu = np.zeros(n_cand)
    beta = np.zeros(n_image)
    if start is not None:
        beta[: min(len(start), n_image)] = start[:n_image]
    c_count = np.bincount(cand, minlength=n_cand).astype(float)
    i_count = np.bincount(image, minlength=n_image).astype(float)
    c_seen = c_count > 0
    i_seen = i_count > 0
    for _ in range(rounds):
        mu = np.bincount(cand, weights=q - beta[image], minlength=n_cand) / np.maximum(c_count, 1)
        beta = np.bincount(image, weights=q - mu[cand], minlength=n_image) / np.maximum(i_count, 1)
        if i_seen.any():
            shift = beta[i_seen].mean()
            beta[i_seen] -= shift
            mu[c_seen] += shift
        beta[~i_seen] = 0.0
    mu[~c_seen] = np.nan
    return mu, beta


RESULT_ROUNDS = 60   # a stored run is fitted to convergence, not warm-started


@dataclass
class ResultsFit:
    """The additive model fitted to stored results (reports, plots, ``--from RUN``)."""

    index: dict[int, int]   # cid -> row of mu
    mu: np.ndarray          # score of each candidate: quality on the average image
    resid_var: float        # pooled residual variance (nan without residual dof)
    df: int                 # its degrees of freedom
    # each candidate's residual variance (nan below two tests), by row of mu
    var: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def score(self, cid: int) -> float:
        """The candidate's score (nan if it has none)."""
        k = self.index.get(cid)
        return float(self.mu[k]) if k is not None else math.nan


def fit_results(results, rounds: int = RESULT_ROUNDS) -> ResultsFit:
    """Fit the additive model to records with ``cid``, ``image`` and ``quality``."""
    cids = sorted({r.cid for r in results})
    images = sorted({r.image for r in results})
    ci = {c: i for i, c in enumerate(cids)}
    if not results:
        return ResultsFit(ci, np.array([]), math.nan, 0)
    ii = {m: i for i, m in enumerate(images)}
    cand = np.array([ci[r.cid] for r in results])
    image = np.array([ii[r.image] for r in results])
    q = np.array([r.quality for r in results], dtype=float)
    mu, beta = fit_additive(cand, image, q, n_cand=len(cids), n_image=len(images),
                            rounds=rounds)
    resid_var, df = residual_variance(cand, image, q, mu, beta)
    return ResultsFit(ci, mu, resid_var, df, candidate_variances(cand, image, q, mu, beta))


def result_scores(results, rounds: int = RESULT_ROUNDS) -> dict[int, float]:
    """cid -> score (quality on the average image) fitted to stored results.

    ``results`` are records with ``cid``, ``image`` and ``quality`` (a store's
    results); candidates without a finite score are left out.
    """
    fit = fit_results(results, rounds)
    return {c: float(fit.mu[i]) for c, i in fit.index.items() if np.isfinite(fit.mu[i])}


def pool_scores(results, cids, rounds: int = RESULT_ROUNDS) -> tuple[np.ndarray, np.ndarray]:
    """Scores and residual variances of ``cids``, as a run's ``pool_statistics`` gives them.

    ``results`` are records with ``cid``, ``image`` and ``quality`` (a store's results,
    or re-scored copies of them).  The additive model is fitted to every result, then
    each candidate's variance is the spread of its own residuals (one degree of freedom
    to its mean, nan below two tests), exactly as :class:`BlockedScores` computes them;
    the fit here is run to convergence where the run's is warm-started.  A candidate
    without results gets nan for both.
    """
    fit = fit_results(results, rounds)
    at = [fit.index.get(c) for c in cids]
    mean = np.array([fit.mu[k] if k is not None else np.nan for k in at], dtype=float)
    var = np.array([fit.var[k] if k is not None else np.nan for k in at], dtype=float)
    return mean, var


def candidate_variances(cand: np.ndarray, image: np.ndarray, q: np.ndarray, mu: np.ndarray,
                        beta: np.ndarray, count: np.ndarray | None = None) -> np.ndarray:
    """Each candidate's residual variance under the model: the spread of its own
    residuals, one degree of freedom going to its mean (nan below two tests).
    ``count`` = each candidate's number of results, if the caller keeps it."""
    resid = q - beta[image] - mu[cand]
    if count is None:
        count = np.bincount(cand, minlength=len(mu)).astype(float)
    ss = np.bincount(cand, weights=resid**2, minlength=len(mu))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count >= 2, ss / np.maximum(count - 1, 1), np.nan)


def residual_variance(cand: np.ndarray, image: np.ndarray, q: np.ndarray, mu: np.ndarray,
                      beta: np.ndarray) -> tuple[float, int]:
    """The model's residual variance pooled over every result, and its degrees of freedom.

    What is left of a test's quality once its candidate and its image are known; nan
    (and df < 1) while there are no more results than parameters.
    """
    df = int(len(q) - np.count_nonzero(np.bincount(cand)) - np.count_nonzero(np.bincount(image))
             + 1)
    if df < 1:
        return math.nan, df
    return float(np.sum((q - mu[cand] - beta[image]) ** 2) / df), df


def score_half_width(resid_var: float, df: int, n: int, level: float = 0.95) -> float:
    """Half-width of the interval of a score mu_c from n tests (nan when unknown)."""
    if n < 1 or df < 1 or not math.isfinite(resid_var):
        return math.nan
    return float(special.stdtrit(df, 0.5 + level / 2) * math.sqrt(max(resid_var, 0.0) / n))


# A refit warm-started from the last one needs few rounds.
WARM_ROUNDS = 2


@dataclass
class BlockedScores:
    """The run's additive model, refitted as results arrive.

    Results are kept in numpy arrays that grow by doubling, and each refit
    starts from the previous image effects.  A round of backfitting is
    linear in the image effects beta:

        mu   = (S - N beta) / n                       (per candidate)
        beta = (T - N' mu) / m = (T - u + A beta) / m  (per image)

    with N the candidate x image count matrix, S and n each candidate's sum
    and number of results, T and m each image's, u = N' (S / n) and
    A = N' diag(1/n) N.  So the sums are kept up to date as results arrive
    (A changes in one candidate's row and column of outer products), a round
    costs an images x images product whatever the run's length, and only the
    last round's mu, and the residual variances, pass over the results.  The
    fit is the one the rounds over every result give (fit_additive), up to
    rounding.
    """

    images: list[str]
    _n: int = 0
    _cand: np.ndarray = field(default_factory=lambda: np.zeros(64, dtype=np.int64))
    _image: np.ndarray = field(default_factory=lambda: np.zeros(64, dtype=np.int64))
    _q: np.ndarray = field(default_factory=lambda: np.zeros(64))
    _cids: dict[int, int] = field(default_factory=dict)
    _mu: np.ndarray = field(default_factory=lambda: np.zeros(0))
    _beta: np.ndarray | None = None
    _resid_var: np.ndarray = field(default_factory=lambda: np.zeros(0))
    _dirty: bool = False

    def __post_init__(self) -> None:
        self._image_index = {name: i for i, name in enumerate(self.images)}
        self._at: list[list[int]] = []       # each candidate's rows of the results, in order
        g = len(self.images)
        self._counts = np.zeros((16, g))     # N: results of each candidate on each image
        self._sum = np.zeros(16)             # S
        self._tests = np.zeros(16)           # n
        self._image_sum = np.zeros(g)        # T
        self._image_tests = np.zeros(g)      # m
        self._gram = np.zeros((g, g))        # A = N' diag(1/n) N
        self._cross = np.zeros(g)            # u = N' (S / n)
        self._seen_images: set[int] = set()  # images with a result

    def add(self, cid: int, image: str, quality: float) -> None:
        idx = self._cids.setdefault(cid, len(self._cids))
        if idx == len(self._at):
            self._at.append([])
        self._at[idx].append(self._n)
        if self._n == len(self._q):
            grow = 2 * len(self._q)
            self._cand = np.resize(self._cand, grow)
            self._image = np.resize(self._image, grow)
            self._q = np.resize(self._q, grow)
        i = self._image_index[image]
        q = float(quality)
        self._cand[self._n] = idx
        self._image[self._n] = i
        self._q[self._n] = q
        self._n += 1
        self._dirty = True
        if idx == len(self._sum):
            grow = 2 * len(self._sum)
            self._counts = np.vstack([self._counts, np.zeros_like(self._counts)])
            self._sum = np.resize(self._sum, grow)
            self._sum[idx:] = 0.0
            self._tests = np.resize(self._tests, grow)
            self._tests[idx:] = 0.0
        row = self._counts[idx]
        n = self._tests[idx]
        if n:
            # the candidate's old terms leave A and u ...
            self._gram -= np.multiply.outer(row, row / n)
            self._cross -= row * (self._sum[idx] / n)
        row[i] += 1.0
        n = self._tests[idx] = n + 1.0
        self._sum[idx] += q
        # ... and its new ones come in
        self._gram += np.multiply.outer(row, row / n)
        self._cross += row * (self._sum[idx] / n)
        self._image_sum[i] += q
        if not self._image_tests[i]:
            self._seen_images.add(i)
        self._image_tests[i] += 1.0

    def _refit(self) -> None:
        if not self._dirty:
            return
        k = self._n
        cand, image, q = self._cand[:k], self._image[:k], self._q[:k]
        n_c = len(self._cids)
        rounds = ROUNDS if self._beta is None else WARM_ROUNDS
        beta = np.zeros(len(self.images)) if self._beta is None else self._beta
        seen, unseen = self._seen()
        per_image = np.maximum(self._image_tests, 1.0)
        # (T - u + A beta) / m, with T - u and the seen images' rows taken once per refit:
        # the same operations in the same order as one expression per round.
        base = self._image_sum - self._cross
        shift = 0.0
        for _ in range(rounds):
            last = beta
            beta = (base + self._gram @ last) / per_image
            on = beta[seen]
            # beta[seen].mean(), as numpy's mean computes it (the sum, then / count)
            shift = np.add.reduce(on) / len(on)
            beta[seen] = on - shift
            beta[unseen] = 0.0
        n = self._tests[:n_c]
        mu = (self._sum[:n_c] - np.bincount(cand, weights=last[image], minlength=n_c)) / n
        mu += shift
        self._mu, self._beta = mu, beta
        # candidate_variances(cand, image, q, mu, beta, n): every candidate here has a
        # result, so the divisor is never 0 and no warning needs silencing.
        resid = q - beta[image] - mu[cand]
        ss = np.bincount(cand, weights=resid**2, minlength=n_c)
        rvar = ss / np.maximum(n - 1, 1)
        rvar[n < 2] = np.nan
        self._resid_var = rvar
        self._dirty = False

    def _seen(self) -> tuple[np.ndarray, np.ndarray]:
        """The images with results and those without, as index arrays (ascending: the
        elements a boolean mask picks, in its order), rebuilt when an image is first seen."""
        got = self.__dict__.get("_seen_rows")
        if got is None or self.__dict__.get("_seen_n") != len(self._seen_images):
            mask = self._image_tests > 0
            got = self._seen_rows = (np.flatnonzero(mask), np.flatnonzero(~mask))
            self._seen_n = len(self._seen_images)
        return got

    def paired(self, a: int, b: int) -> np.ndarray:
        """q(b, i) - q(a, i) over the images both candidates were tested on."""
        ia, ib = self._cids.get(a), self._cids.get(b)
        if ia is None or ib is None:
            return np.zeros(0)
        at_a, at_b = self._at[ia], self._at[ib]
        qa = dict(zip(self._image[at_a].tolist(), self._q[at_a].tolist()))
        qb = dict(zip(self._image[at_b].tolist(), self._q[at_b].tolist()))
        common = sorted(set(qa) & set(qb))
        return np.array([qb[i] - qa[i] for i in common], dtype=float)

    def results(self, cid: int) -> np.ndarray:
        """q of ``cid``'s results in the order of ``images`` (a run walks every candidate
        through the images in that order, so this is its tests in turn, however their
        results arrived)."""
        i = self._cids.get(cid)
        if i is None:
            return np.zeros(0)
        mine = self._at[i]
        order = np.argsort(self._image[mine], kind="stable")
        return self._q[mine][order]

    def own(self, cid: int) -> tuple[float, float]:
        """(score, residual variance) of ``cid`` from its own results with the image effects
        as last fitted, without refitting (so reading it changes no later fit): the score
        is the mean of its qualities less their images' effects, the variance their spread
        about it (nan below two results).  Before any fit the effects are 0 and this is
        the raw sample mean and variance; (nan, nan) for an untested candidate."""
        i = self._cids.get(cid)
        if i is None:
            return math.nan, math.nan
        mine = self._at[i]    # its rows in order: the results a mask over all rows picks
        q = self._q[mine]
        if self._beta is not None:
            q = q - self._beta[self._image[mine]]
        # q.mean() and q.var(ddof=1) as numpy computes them (sum / n; the sum of squared
        # deviations from that mean / (n - 1)), without their Python-level wrappers.
        k = len(q)
        m = np.add.reduce(q) / k
        if k < 2:
            return float(m), math.nan
        d = q - m
        return float(m), float(np.add.reduce(d * d) / (k - 1))

    def _lookup(self) -> np.ndarray:
        """cid -> model index (-1 if untested), rebuilt when a candidate is new."""
        got = self.__dict__.get("_lookup_array")
        if got is None or self.__dict__.get("_lookup_n") != len(self._cids):
            n = len(self._cids)
            got = np.full(max(self._cids, default=0) + 1, -1, dtype=np.int64)
            if n:
                got[np.fromiter(self._cids, dtype=np.int64, count=n)] = \
                    np.fromiter(self._cids.values(), dtype=np.int64, count=n)
            self._lookup_array, self._lookup_n = got, n
        return got

    def score(self, cid: int, fallback: float) -> float:
        """mu_c: the candidate's quality on the average image (``fallback`` if untested)."""
        self._refit()
        i = self._cids.get(cid)
        if i is None or not np.isfinite(self._mu[i]):
            return fallback
        return float(self._mu[i])

    def known(self, cids) -> tuple[np.ndarray, np.ndarray] | None:
        """``arrays(cids, ...)`` where every cid is tested and has a finite score (a
        decision's pool, nearly always), so that no fallback is read: the model's numbers
        themselves (new arrays); None otherwise."""
        self._refit()
        if not isinstance(cids, np.ndarray):
            cids = np.fromiter(cids, dtype=np.int64, count=len(cids))
        if not len(cids) or cids.dtype != np.int64:
            return None
        lookup = self._lookup()
        if cids.min() < 0 or cids.max() >= len(lookup):
            return None
        idx = lookup[cids]
        if idx.min() < 0:
            return None
        mean = self._mu[idx]
        if not np.isfinite(mean).all():
            return None
        return mean, self._resid_var[idx]

    def arrays(self, cids: list[int], fallback_mean, fallback_var) -> tuple[np.ndarray, np.ndarray]:
        """Scores and residual variances of ``cids`` (fallbacks where untested)."""
        if not isinstance(cids, np.ndarray):
            cids = np.fromiter(cids, dtype=np.int64, count=len(cids))
        if len(cids) == len(fallback_mean) == len(fallback_var):
            got = self.known(cids)
            if got is not None:
                return got
        self._refit()
        # cid -> model index by one array lookup (-1: untested)
        lookup = self._lookup()
        mean = np.array(fallback_mean, dtype=float)
        var = np.array(fallback_var, dtype=float)
        inside = (cids >= 0) & (cids < len(lookup))
        idx = np.where(inside, lookup[np.where(inside, cids, 0)], -1)
        known = idx >= 0
        if known.any():
            at = idx[known]
            use = np.zeros(len(idx), dtype=bool)
            use[known] = np.isfinite(self._mu[at])
            mean[use] = self._mu[idx[use]]
            var[use] = self._resid_var[idx[use]]
        return mean, var
