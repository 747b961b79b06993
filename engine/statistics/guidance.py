"""Guidance strategies: which candidate of a stage to test next (thesis 4.3.3, 4.3.4).

A strategy is a pure function of a stage's pool statistics, given as arrays in
stage order: ``n`` (tests so far), ``mean`` (sample mean) and ``var`` (unbiased
sample variance, nan or 0 where ``n < 2``).  The live engine calls
``choose`` once per quantum; the simulator calls ``choose_many`` once per
quantum for thousands of replications at a time.  Both run the same code: a
strategy implements ``choose_many`` over arrays with a leading replication axis
and ``choose`` is that call on one replication.

Strategies
----------
round-robin
    The candidate with the fewest tests, ties to the lowest index (static).
greedy
    The candidate with the highest sample mean, once every candidate has one
    test (thesis 4.3.4).
minimum-risk
    One-step look-ahead on the risk of Eq 4.16: the loss of Eq 4.15 with its
    Student t expectation (Eq 4.17), weighted by the probability of being best
    (Eq 4.18); test the candidate whose extra test lowers the risk most
    (Eq 4.19).  Needs four tests per candidate; below that, round-robin.
screening
    Ours (beyond the thesis): see ``Screening``.

A strategy below its ``min_samples`` on some candidate falls back to
round-robin, so every strategy can run a stage from scratch.  Untested
candidates are interchangeable: every strategy takes the lowest-indexed one.
A strategy may define ``select(n, mean, var) -> int`` (and ``select_many``) to
replace the goodness function at the end of its stage; the multistage
framework uses it when present.  A strategy with a ``prior`` attribute
(``screening``) takes (mu0, sigma0^2, sigma^2) -- known, or the presample's
estimates -- and otherwise estimates them from the pool it is shown.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache
from typing import Protocol, runtime_checkable

import numpy as np

from knowledge_base.errors import UsageError
from knowledge_base.lazy import LazyModule

# Imported at first use: scipy.special costs ~0.3 s of CPU at start-up (knowledge_base/lazy.py).
special = LazyModule("scipy.special")

__all__ = [
    "STRATEGIES",
    "Greedy",
    "Guidance",
    "MinimumRisk",
    "RoundRobin",
    "contenders",
    "SELECTIONS",
    "expected_loss",
    "get_guidance",
    "goodness",
    "probability_best",
]


@runtime_checkable
class Guidance(Protocol):
    """Decides which candidate of a stage to test next.

    Attributes
    ----------
    name : str
        The key under which the strategy is registered in ``STRATEGIES``.
    min_samples : int
        Tests every candidate needs before the strategy applies; below it the
        strategy behaves as round-robin.
    """

    name: str
    min_samples: int

    def choose(self, n: np.ndarray, mean: np.ndarray, var: np.ndarray, *,
               rng: np.random.Generator, remaining: int) -> int:
        """Index of the candidate to test next.

        ``n`` = tests so far (int), ``mean``/``var`` = sample mean and unbiased
        sample variance (``var`` is nan/0 where ``n < 2``), ``remaining`` =
        tests left in this stage.
        """
        ...

    def choose_many(self, n: np.ndarray, mean: np.ndarray, var: np.ndarray, *,
                    rng: np.random.Generator, remaining: int) -> np.ndarray:
        """``choose`` for a batch: arrays of shape (replications, candidates) -> indices."""
        ...


class _Batched:
    """Derives ``choose`` from ``choose_many`` so one code path serves both."""

    name = ""
    min_samples = 1

    def choose(self, n: np.ndarray, mean: np.ndarray, var: np.ndarray, *,
               rng: np.random.Generator, remaining: int) -> int:
        n, mean, var = _as_pool(n, mean, var)
        if n.shape[-1] == 0:
            raise ValueError("choose needs at least one candidate")
        return int(self.choose_many(n[None], mean[None], var[None],
                                    rng=rng, remaining=remaining)[0])

    def choose_many(self, n: np.ndarray, mean: np.ndarray, var: np.ndarray, *,
                    rng: np.random.Generator, remaining: int) -> np.ndarray:
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


def _as_pool(n, mean, var) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = np.asarray(n, dtype=np.int64)
    mean = np.asarray(mean, dtype=float)
    var = np.asarray(var, dtype=float)
    if not n.shape == mean.shape == var.shape:
        raise ValueError(f"pool arrays differ in shape: n {n.shape}, mean {mean.shape}, "
                         f"var {var.shape}")
    return n, mean, var


def _fewest_tested(n: np.ndarray) -> np.ndarray:
    # argmin returns the first minimum: ties go to the lowest index
    return np.argmin(n, axis=-1)


class RoundRobin(_Batched):
    """Static round-robin: the candidate with the fewest tests, ties to the lowest index."""

    name = "round-robin"
    min_samples = 0

    def choose_many(self, n, mean, var, *, rng, remaining):
        return _fewest_tested(np.asarray(n))


class Greedy(_Batched):
    """The candidate with the highest sample mean (thesis 4.3.4), after one test each."""

    name = "greedy"
    min_samples = 1

    def choose_many(self, n, mean, var, *, rng, remaining):
        n = np.asarray(n)
        pick = np.argmax(np.where(n > 0, mean, -np.inf), axis=-1)
        short = n.min(axis=-1) < self.min_samples
        return np.where(short, _fewest_tested(n), pick)


# ---------------------------------------------------------------------------
# Student t c.d.f. by table look-up: scipy's stdtr costs ~0.2 us a value, too
# slow for a 1 ms decision over 200 candidates x a quadrature grid.

_T_Z = 30.0          # |z| beyond which the c.d.f. is taken as its end value
_T_STEP = 0.02       # linear interpolation error < 2e-5
_T_DOF_MAX = 120     # dof above this use the normal c.d.f. (difference < 1e-3)


# The table's rows are dof 1 ... _T_DOF_MAX, then the normal c.d.f.  A row is filled
# when a look-up first needs it or one below it: the whole table is about 360,000 stdtr
# values (~0.1 s of CPU, a run's largest fixed cost: 0.5 ms a test of a 200-test run),
# and a run's candidates seldom have more than 60 tests.  Each value is stdtr's (or
# ndtr's) of the same dof and z as the whole table's, so the look-ups do not change.
_T_ROWS: list = []   # [table, rows filled from the first]


def _t_table(rows: int = _T_DOF_MAX + 1) -> np.ndarray:
    """The look-up table (_T_DOF_MAX + 1 rows by the z points), its first ``rows`` rows
    filled."""
    if not _T_ROWS:
        z = np.arange(-_T_Z, _T_Z + _T_STEP / 2, _T_STEP)
        _T_ROWS[:] = [np.empty((_T_DOF_MAX + 1, len(z))), 0, z]
    table, filled, z = _T_ROWS
    if rows > filled:
        t_rows = min(rows, _T_DOF_MAX)
        if filled < t_rows:
            dof = np.arange(filled + 1, t_rows + 1, dtype=float)[:, None]
            table[filled:t_rows] = special.stdtr(dof, z[None, :])
        if rows > _T_DOF_MAX:
            table[_T_DOF_MAX] = special.ndtr(z)
        _T_ROWS[1] = rows
    return table


def _t_cdf(z: np.ndarray, dof: np.ndarray) -> np.ndarray:
    """F_t(dof, z) for arrays broadcast together (dof >= 1; float dof are floored)."""
    row = np.minimum(np.asarray(dof, dtype=np.int64), _T_DOF_MAX + 1) - 1
    table = _T_ROWS[0] if _T_ROWS else None
    if table is None or (row.size and row.max() >= _T_ROWS[1]):
        table = _t_table(int(row.max()) + 1 if row.size else 0)
    width = table.shape[1]
    # in place where it can be: the same operations in the same order, fewer temporaries
    # (np.clip's values, which are max then min for floats, without its Python wrappers)
    pos = np.maximum(z, -_T_Z)
    np.minimum(pos, _T_Z, out=pos)
    pos += _T_Z
    pos *= 1.0 / _T_STEP
    col = pos.astype(np.int64)
    np.minimum(col, width - 2, out=col)
    frac = pos
    frac -= col
    flat = table.ravel()
    base = col
    base += row * width
    lo = flat[base]
    base += 1
    hi = flat[base]
    hi -= lo
    hi *= frac
    hi += lo
    return hi


# ---------------------------------------------------------------------------
# Eq 4.18 on a shared quadrature grid.
#
# P_i = P(mu_i > mu_j for all j != i) with mu_j ~ xbar_j + t_{n_j-1} s_j/sqrt(n_j).
# All candidates share one grid of points e_0 < ... < e_{G-1} in quality units.
# Candidate i's mass is spread on the grid points with weights W_i (differences
# of its c.d.f., tails lumped at the ends, so each W_i sums to exactly 1), and
# P_i = sum_e W_i(e) prod_{j != i} F_j(e).  The leave-one-out product is done
# in the log domain, so a c.d.f. that underflows costs no division by zero.
# Cost O(m G); the look-ahead of Eq 4.19 for all m candidates at once is one
# (m x G) @ (G x m) product.

_GRID = 32            # quadrature points
_GRID_WIDTH = 5.0     # grid reaches this many standard errors beyond the extremes
_GRID_BELOW = (3.0, 1.5, 0.8, 0.4, 0.15)  # extra points below, in grid spans
_LOG_FLOOR = -700.0   # log of a c.d.f. value that underflowed


def _standard_errors(n: np.ndarray, var: np.ndarray) -> np.ndarray:
    """s_i / sqrt(n_i), with the pooled variance where a candidate has none of its own."""
    usable = (n >= 2) & np.isfinite(var) & (var > 0)
    weight = np.where(usable, n - 1, 0)
    total = weight.sum(axis=-1, keepdims=True)
    pooled = np.where(total > 0,
                      (np.where(usable, var, 0.0) * weight).sum(axis=-1, keepdims=True)
                      / np.maximum(total, 1), 1.0)
    pooled = np.where(pooled > 0, pooled, 1.0)
    s2 = np.where(usable, var, pooled)
    # a candidate whose tests all agree still has some uncertainty
    s2 = np.maximum(s2, 1e-12 * pooled)
    return np.sqrt(s2 / np.maximum(n, 1))


@lru_cache(maxsize=1)
def _steps() -> np.ndarray:
    """The grid's points in spans from its low end: a few points further down, so mass
    far below the leaders is not lumped at the edge, then _GRID from 0 to 1."""
    steps = np.concatenate([-np.array(_GRID_BELOW), np.linspace(0.0, 1.0, _GRID)])
    steps.flags.writeable = False
    return steps


def _grid(mean: np.ndarray, se: np.ndarray, live: np.ndarray) -> np.ndarray:
    """Quadrature points (..., G) spanning where the best population mean can lie."""
    lo = np.where(live, mean - _GRID_WIDTH * se, -np.inf).max(axis=-1)
    hi = np.where(live, mean + _GRID_WIDTH * se, -np.inf).max(axis=-1)
    lo = np.where(np.isfinite(lo), lo, 0.0)   # no candidate tested: any grid will do
    hi = np.where(np.isfinite(hi), hi, 1.0)
    hi = np.maximum(hi, lo + 1e-12 * (1 + np.abs(lo)))
    return lo[..., None] + (hi - lo)[..., None] * _steps()


def _cdf_on_grid(grid, mean, se, dof):
    z = grid[..., None, :] - mean[..., :, None]
    z /= se[..., :, None]
    return _t_cdf(z, dof[..., :, None])


def _grid_weights(cdf: np.ndarray) -> np.ndarray:
    """Mass of each candidate at each grid point: c.d.f. differences split between
    neighbouring points, the tails lumped at the ends (rows sum to 1)."""
    cell = cdf[..., 1:] - cdf[..., :-1]   # np.diff(cdf, axis=-1), without its wrapper
    cell *= 0.5
    w = np.empty_like(cdf)
    w[..., :-1] = cell
    w[..., -1] = 0.0
    w[..., 1:] += cell
    w[..., 0] += cdf[..., 0]
    w[..., -1] += 1.0 - cdf[..., -1]
    return w


def _log_cdf(cdf: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        out = np.log(cdf)
    return np.maximum(out, _LOG_FLOOR, out=out)


def _best_terms(n, mean, var):
    """Grid, per-candidate c.d.f./weights and leave-one-out products for Eq 4.18."""
    live = n > 0
    se = _standard_errors(n, var)
    dof = np.maximum(n - 1, 1)
    grid = _grid(mean, se, live)
    cdf = _cdf_on_grid(grid, mean, se, dof)
    everyone = bool(live.all())
    # an untested candidate is not in the running: c.d.f. 1 everywhere, weight 0
    if not everyone:
        cdf = np.where(live[..., None], cdf, 1.0)
    log_cdf = _log_cdf(cdf)
    others = np.exp(log_cdf.sum(axis=-2, keepdims=True) - log_cdf)  # prod_{j != i} F_j
    weights = _grid_weights(cdf)
    if not everyone:
        weights = np.where(live[..., None], weights, 0.0)
    return grid, se, dof, cdf, log_cdf, weights, others


def probability_best(n, mean, var) -> np.ndarray:
    """P_i of Eq 4.18: the probability that candidate i has the highest population mean.

    Parameters
    ----------
    n, mean, var : array_like, shape (m,) or (replications, m)
        Tests so far, sample means and unbiased sample variances.  A candidate
        with fewer than 2 tests is given the pool's variance; one with no test
        gets probability 0.

    Returns
    -------
    numpy.ndarray
        Probabilities, same shape as ``mean``, summing to 1 along the last axis
        (uniform if no candidate has been tested).
    """
    n, mean, var = _as_pool(n, mean, var)
    *_, weights, others = _best_terms(n, mean, var)
    p = (weights * others).sum(axis=-1)
    total = p.sum(axis=-1, keepdims=True)
    m = max(n.shape[-1], 1)
    return np.where(total > 0, p / np.where(total > 0, total, 1.0), 1.0 / m)


def expected_loss(n, var) -> np.ndarray:
    """E[L_i] = E[(mu_i - xbar_i)^2] of Eq 4.17, with s_i^2 for E[s_i^2]; needs n > 3."""
    n = np.asarray(n, dtype=float)
    return (1.0 + 2.0 / (n - 3.0)) * np.asarray(var, dtype=float) / n  # Eq 4.17


def goodness(n, mean, var) -> int:
    """The candidate selected at the end of the last stage: the highest sample mean.

    Untested candidates are never selected; ties go to the lowest index.
    """
    n, mean, var = _as_pool(n, mean, var)
    if not (n > 0).any():
        raise ValueError("goodness needs at least one tested candidate")
    return int(np.argmax(np.where(n > 0, mean, -np.inf)))


def posterior_goodness(n, mean, var) -> int:
    """The candidate whose population mean is highest in expectation (Eq 4.10).

    Each sample mean is shrunk towards the pool's mean by how little it has
    been tested: E[mu | xbar] = (s0 xbar + (s2 / n) mu0) / (s0 + s2 / n), with
    mu0 and s0 the pool's mean and the spread of its population means (the
    spread of sample means less the test noise), and s2 the pooled test
    variance.  So a candidate lucky on one or two tests does not win against
    one known well; with equal test counts it picks the highest sample mean.
    """
    n, mean, var = _as_pool(n, mean, var)
    tested = n > 0
    if not tested.any():
        raise ValueError("goodness needs at least one tested candidate")
    enough = tested & (n >= 2) & np.isfinite(var)
    s2 = float(np.mean(var[enough])) if enough.any() else 0.0
    m = mean[tested]
    mu0 = float(m.mean())
    noise = np.where(tested, s2 / np.maximum(n, 1), 0.0)
    s0 = float(m.var()) - float(noise[tested].mean()) if m.size > 1 else 0.0
    s0 = max(s0, 1e-12 * max(1.0, mu0 * mu0))
    post = (s0 * mean + noise * mu0) / (s0 + noise)
    return int(np.argmax(np.where(tested, post, -np.inf)))


def probable_best_goodness(n, mean, var) -> int:
    """The candidate most likely to have the highest population mean (P_i of Eq 4.18).

    Untested candidates are never selected; ties go to the lowest index.
    """
    n, mean, var = _as_pool(n, mean, var)
    if not (n > 0).any():
        raise ValueError("goodness needs at least one tested candidate")
    p = probability_best(n, mean, var)
    return int(np.argmax(np.where(n > 0, p, -np.inf)))


goodness.reason = "highest sample mean (score on the average image)"
posterior_goodness.reason = ("highest expected quality (Eq 4.10, sample means shrunk by how "
                             "little they are tested)")
probable_best_goodness.reason = "highest probability of being the best (P_i, Eq 4.18)"

# The selection rule at the end of the last stage (`teacher tune --selection`).
SELECTIONS: dict[str, Callable] = {
    "expected": posterior_goodness,
    "mean": goodness,
    "p-best": probable_best_goodness,
}
DEFAULT_SELECTION = "expected"


def get_selection(name: str) -> Callable:
    """The selection rule registered as ``name``; UsageError naming the known ones otherwise."""
    try:
        return SELECTIONS[name]
    except KeyError:
        raise UsageError(f"unknown selection rule {name!r}; known: "
                         f"{', '.join(SELECTIONS)}") from None


class MinimumRisk(_Batched):
    """One-step look-ahead minimum-risk guidance (Eq 4.15-4.19).

    The risk after test k is R^k = sum_i P_i^k E[L_i] (Eq 4.16).  For each
    candidate j the risk after one more test of j is evaluated with j's sample
    mean and variance held and n_j + 1 (Eq 4.19); the candidate giving the
    smallest risk is tested, ties to the lowest index.

    In a pool larger than ``contenders`` the look-ahead is taken over the
    ``contenders`` candidates with the highest upper bounds (``contenders()``),
    the others' c.d.f. taken as 1 on the grid: they are far enough below to
    have little chance of being best, and a decision then costs the same in a
    pool of 2,000 as in one of 128.
    """

    name = "minimum-risk"
    min_samples = 4
    # The look-ahead runs over at most this many candidates of a larger pool: those
    # with the highest upper bounds (``contenders``), the others' c.d.f. taken as 1.
    # None: every candidate (Eq 4.19 as written, a cost that grows with the pool).
    contenders: int | None = 128

    def choose_many(self, n, mean, var, *, rng, remaining):
        n, mean, var = _as_pool(n, mean, var)
        short = n.min(axis=-1) < self.min_samples
        if short.all():
            return _fewest_tested(n)
        pick = self._look_ahead(n, mean, var)
        return np.where(short, _fewest_tested(n), pick)

    @staticmethod
    def risk_after(n: np.ndarray, mean: np.ndarray, var: np.ndarray) -> np.ndarray:
        """R^{k+1} given one more test of each candidate j (Eq 4.19), shape like ``mean``."""
        n, mean, var = _as_pool(n, mean, var)
        n = np.maximum(n, 4)  # Eq 4.17 needs n > 3
        grid, se, dof, _cdf, log_cdf, weights, others = _best_terms(n, mean, var)
        s2 = se**2 * n
        # candidate j after one more test: narrower, one more degree of freedom
        se_next = np.sqrt(s2 / (n + 1))
        cdf_next = _cdf_on_grid(grid, mean, se_next, dof + 1)
        ratio = _log_cdf(cdf_next)
        ratio -= log_cdf
        ratio = np.exp(ratio, out=ratio)                         # F'_j / F_j
        base = weights * others                                 # terms of P_i (Eq 4.18)
        loss = expected_loss(n, s2)                             # Eq 4.17
        loss_next = expected_loss(n + 1, s2)
        # P_i if j is tested (i != j) is sum_g base[i, g] ratio[j, g]: only j's c.d.f.
        # changes.  Summed over i, plain or weighted by E[L_i], the i axis folds into
        # the grid first, so the look-ahead for every j costs O(m G), not O(m^2 G).
        # Candidate j's own term (i = j) is taken out again and replaced by p_self.
        every = np.einsum("...jg,...g->...j", ratio, base.sum(axis=-2))
        every_loss = np.einsum("...jg,...g->...j", ratio,
                               np.einsum("...ig,...i->...g", base, loss))
        diag_with = np.einsum("...jg,...jg->...j", base, ratio)
        p_self = (_grid_weights(cdf_next) * others).sum(axis=-1)  # P_j if j is tested
        total = every - diag_with + p_self
        weighted = every_loss - diag_with * loss + p_self * loss_next  # Eq 4.16
        return weighted / np.where(total > 0, total, 1.0)

    def _look_ahead(self, n, mean, var):
        k = self.contenders
        if k is None or n.shape[-1] <= k:
            return np.argmin(self.risk_after(n, mean, var), axis=-1)
        at = contenders(n, mean, var, k)
        risk = self.risk_after(np.take_along_axis(n, at, axis=-1),
                               np.take_along_axis(mean, at, axis=-1),
                               np.take_along_axis(var, at, axis=-1))
        return np.take_along_axis(at, np.argmin(risk, axis=-1)[..., None], axis=-1)[..., 0]


_UPPER_LEVEL = 0.999  # one-sided level of the upper bound that ranks contenders


@lru_cache(maxsize=1)
def _upper_quantiles() -> np.ndarray:
    """t quantile at _UPPER_LEVEL by dof 1.._T_DOF_MAX, then the normal one."""
    dof = np.arange(1, _T_DOF_MAX + 1, dtype=float)
    return np.append(special.stdtrit(dof, _UPPER_LEVEL), special.ndtri(_UPPER_LEVEL))


def contenders(n: np.ndarray, mean: np.ndarray, var: np.ndarray, k: int) -> np.ndarray:
    """Indices (ascending, shape (..., k)) of the k candidates with the highest upper
    bounds xbar_i + t_{n_i-1, 0.999} s_i/sqrt(n_i), on the scale the look-ahead uses:
    the candidates whose population mean can still be the highest.  Ties go to the
    lower index.  O(m log m) for a pool of m, against the look-ahead's O(m G)."""
    n4 = np.maximum(n, 4)
    se = _standard_errors(n4, var)
    dof = np.minimum(np.maximum(n4 - 1, 1), _T_DOF_MAX + 1) - 1
    upper = mean + _upper_quantiles()[dof] * se
    upper = np.where(np.isfinite(upper), upper, -np.inf)
    order = np.argsort(-upper, axis=-1, kind="stable")[..., :k]
    return np.sort(order, axis=-1)


def _gain(z: np.ndarray) -> np.ndarray:
    """The knowledge-gradient factor f(z) = z Phi(z) + phi(z) (z <= 0 here)."""
    z = np.maximum(z, -40.0)
    return z * special.ndtr(z) + np.exp(-0.5 * z * z) * (1.0 / np.sqrt(2.0 * np.pi))


_SCREEN_Z = np.linspace(-6.0, 12.0, 1801)
_SCREEN_K = np.unique(np.geomspace(1, 20000, 80).astype(np.int64))


@lru_cache(maxsize=1)
def _screening_table() -> np.ndarray:
    """H[z, j] = max over k <= K_j of E[max(0, max of k N(0,1) - z)] / k."""
    u = np.linspace(-8.0, 14.0, 4401)
    du = u[1] - u[0]
    log_cdf = special.log_ndtr(u)
    rows = []
    for k in _SCREEN_K:
        tail = -np.expm1(k * log_cdf)                    # 1 - Phi(u)^k
        above = np.cumsum(tail[::-1])[::-1] * du          # integral from u to infinity
        rows.append(np.interp(_SCREEN_Z, u, above) / k)
    per_test = np.array(rows).T                           # (z, k)
    return np.maximum.accumulate(per_test, axis=1)


def _screening_gain(z: np.ndarray, remaining: int) -> np.ndarray:
    """Best gain per test of screening new candidates once each (standard units)."""
    j = max(int(np.searchsorted(_SCREEN_K, max(remaining, 1), side="right")) - 1, 0)
    return np.interp(z, _SCREEN_Z, _screening_table()[:, j])


def pool_prior(n, mean, var) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Empirical-Bayes mu0, sigma0^2 and sigma^2 from a pool's own statistics (per replication).

    sigma^2 is the pooled within-candidate variance (n >= 2); mu0 and sigma0^2
    come from the tested candidates' sample means by the method of moments,
    var(xbar) = sigma0^2 + sigma^2 / n (the spread of sample means over-states
    the spread of population means by the test noise).
    """
    n, mean, var = _as_pool(n, mean, var)
    tested = n > 0
    usable = (n >= 2) & np.isfinite(var)
    dof = np.where(usable, n - 1, 0)
    sigma_sq = (np.where(usable, var, 0.0) * dof).sum(-1) / np.maximum(dof.sum(-1), 1)
    count = np.maximum(tested.sum(-1), 1)
    mu0 = np.where(tested, mean, 0.0).sum(-1) / count
    spread = np.where(tested, (mean - mu0[..., None]) ** 2, 0.0).sum(-1) / np.maximum(count - 1, 1)
    noise = np.where(tested, sigma_sq[..., None] / np.maximum(n, 1), 0.0).sum(-1) / count
    sigma0_sq = np.maximum(spread - noise, 0.05 * spread)
    sigma0_sq = np.where(sigma0_sq > 0, sigma0_sq, np.maximum(sigma_sq, 1e-12))
    sigma_sq = np.where(sigma_sq > 0, sigma_sq, sigma0_sq)
    return mu0, sigma0_sq, sigma_sq


class Screening(_Batched):
    """Ours (beyond the thesis): Bayesian screening of an unlimited pool by knowledge gradient.

    Run it as one stage over a pool of untested candidates (as many as tests).
    Each candidate's population mean has the normal posterior of Eq 4.10 under
    an empirical-Bayes prior taken from the pool itself (``pool_prior``).  The
    next test goes where it is expected to raise the final answer -- the best
    posterior mean at the deadline -- most per test: for each candidate the
    gain of b more tests, sigma~ f(-|m_i - m_best_other| / sigma~), divided by b
    and maximised over b up to the tests remaining (the KG(*) policy of Frazier
    and Powell).  An untested candidate competes as a draw from the prior, so
    the strategy itself decides between screening new candidates and
    confirming promising ones.  Before it has a variance to work with it tests
    the first ``warm_up`` candidates twice each.  At the end it selects the
    highest posterior mean, not the highest sample mean: a candidate that
    looked good on one lucky test does not beat a well-tested one.
    """

    name = "screening"
    min_samples = 0
    warm_up = 3          # candidates tested twice before a variance exists
    shortlist = 12       # candidates by posterior mean whose gain is computed
    boost = 1.0          # weight of screening new candidates against confirming

    def __init__(self, prior: tuple[float, float, float] | None = None):
        self.prior = prior

    def _prior(self, n, mean, var):
        if self.prior is None:
            mu0, s0, s2 = pool_prior(n, mean, var)
        else:
            shape = n.shape[:-1]
            mu0, s0, s2 = (np.broadcast_to(np.asarray(v, dtype=float), shape)
                           for v in self.prior)
        return mu0[..., None], np.maximum(s0, 1e-12)[..., None], np.maximum(s2, 1e-12)[..., None]

    @staticmethod
    def _posterior_of(n, mean, mu0, s0, s2):
        """Posterior mean and variance of mu (Eq 4.10 for a normal prior)."""
        post_var = 1.0 / (1.0 / s0 + n / s2)
        return post_var * (mu0 / s0 + n * mean / s2), post_var

    def _posterior(self, n, mean, var):
        mu0, s0, s2 = self._prior(n, mean, var)
        post_mean, post_var = self._posterior_of(n, mean, mu0, s0, s2)
        return post_mean, post_var, s2[..., 0]

    def select_many(self, n, mean, var) -> np.ndarray:
        n, mean, var = _as_pool(n, mean, var)
        post_mean, _, _ = self._posterior(n, mean, var)
        return np.argmax(np.where(n > 0, post_mean, -np.inf), axis=-1)

    def select(self, n, mean, var) -> int:
        n, mean, var = _as_pool(n, mean, var)
        return int(self.select_many(n[None], mean[None], var[None])[0])

    def choose_many(self, n, mean, var, *, rng, remaining):
        n, mean, var = _as_pool(n, mean, var)
        m = n.shape[-1]
        untested = n == 0
        first_new = np.argmax(untested, axis=-1)
        has_new = untested.any(axis=-1)
        # warm-up: two tests on each of the first candidates give a variance
        need_two = (n < 2) & (np.arange(m) < (0 if self.prior is not None else self.warm_up))
        warming = need_two.any(axis=-1)
        warm_pick = np.argmax(need_two, axis=-1)
        if warming.all():
            return warm_pick
        mu0, s0, s2_ = self._prior(n, mean, var)
        s2 = s2_[..., 0]
        post_mean, _ = self._posterior_of(n, np.where(untested, 0.0, mean), mu0, s0, s2_)
        # the shortlist: the best posterior means among the tested, plus one new candidate
        score = np.where(untested, -np.inf, post_mean)
        k = min(self.shortlist, m)
        top = np.argpartition(-score, k - 1, axis=-1)[..., :k] if k < m else \
            np.broadcast_to(np.arange(m), n.shape).copy()
        new_col = np.where(has_new, first_new, top[..., 0])
        cand = np.concatenate([top, new_col[..., None]], axis=-1)
        pm, pv = self._posterior_of(np.take_along_axis(n, cand, axis=-1),
                                    np.take_along_axis(np.where(untested, 0.0, mean), cand, -1),
                                    mu0, s0, s2_)
        valid = np.take_along_axis(~untested, cand, axis=-1)
        valid[..., -1] = has_new
        pm = np.where(valid, pm, -np.inf)
        listed = np.where(valid[..., :-1], pm[..., :-1], -np.inf)
        listed = np.concatenate([np.full(listed.shape[:-1] + (1,), -np.inf), listed], axis=-1)
        ranked = np.sort(listed, axis=-1)
        best, second = ranked[..., -1:], ranked[..., -2:-1]
        rival = np.where(pm >= best, second, best)                # best of the others
        rival = np.where(np.isfinite(rival), rival, pm - 10 * np.sqrt(pv))
        steps = np.unique(np.clip(np.geomspace(1, max(remaining, 1), 6).astype(np.int64),
                                  1, max(remaining, 1)))
        gain = np.full(pm.shape, -np.inf)
        for b in steps:
            after = 1.0 / (1.0 / pv + b / s2[..., None])
            spread = np.sqrt(np.maximum(pv - after, 1e-300))       # sd of the change in m_i
            with np.errstate(invalid="ignore"):
                g = spread * _gain(-np.abs(pm - rival) / spread) / b
            gain = np.maximum(gain, np.where(np.isfinite(pm), g, -np.inf))
        # a new candidate stands for all of them: screening k new ones once each raises
        # the best posterior mean by E[max(0, max_k m' - best)], paid with k tests
        one_test = np.sqrt(np.maximum(pv[..., -1] - 1.0 / (1.0 / pv[..., -1] + 1.0 / s2), 1e-300))
        screen = self.boost * one_test * _screening_gain((best[..., 0] - pm[..., -1]) / one_test,
                                                      remaining)
        gain[..., -1] = np.where(has_new, np.maximum(gain[..., -1], screen), -np.inf)
        pick = np.take_along_axis(cand, np.argmax(gain, axis=-1)[..., None], axis=-1)[..., 0]
        return np.where(warming, warm_pick, pick)


STRATEGIES: dict[str, Callable[[], Guidance]] = {
    RoundRobin.name: RoundRobin,
    Greedy.name: Greedy,
    MinimumRisk.name: MinimumRisk,
    Screening.name: Screening,
}


def get_guidance(name: str) -> Guidance:
    """The strategy registered as ``name``; UsageError naming the known ones otherwise."""
    try:
        factory = STRATEGIES[name]
    except KeyError:
        known = ", ".join(sorted(STRATEGIES))
        raise UsageError(f"unknown guidance strategy {name!r}; known: {known}") from None
    return factory()
