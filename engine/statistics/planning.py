"""Planning a deadline: presample, estimate the pool, choose the stages (thesis 4.3, 4.4).

The analysis works in standard units: population means f_mu = N(mu0, sigma0^2)
and one test of a candidate ~ N(mu, sigma^2).  Every expected value below is
``mu0 + sigma0 * value(tau)`` with ``tau = sigma / sigma0``: only the ratio of
the test noise to the spread of the candidates, and the number of tests,
matter (thesis, after Eq 4.11).

What is here
------------
- the upper bound of Eq 4.7 and its expectation (the best of T candidates,
  each known after one test);
- E[mu(selected)] of single-stage round-robin (Eq 4.11), of two-stage
  round-robin by the thesis's approximation (Eq 4.14) and exactly (Eq 4.13,
  numerically, for any number of stages);
- the binary search of 4.3.3 for n (one stage) and for r, n1, n2 (two stages),
  and a coordinate search for more stages;
- the presample of 4.4 (about 10% of the budget, 4 tests per candidate), the
  estimates mu0, sigma0^2 and mean sigma^2 taken from it, and the shrunk
  estimate E[mu | xbar] of Eq 4.10.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from knowledge_base.errors import UsageError
from knowledge_base.lazy import LazyModule

# Imported at first use: scipy.special costs ~0.3 s of CPU at start-up (knowledge_base/lazy.py).
special = LazyModule("scipy.special")

__all__ = [
    "StageSpec",
    "best_multistage",
    "best_single_stage",
    "best_two_stage",
    "binary_search_max",
    "expected_max_normal",
    "multistage_rr_value",
    "plan_stages",
    "presample_estimates",
    "presample_plan",
    "shrunk_estimate",
    "single_stage_rr_value",
    "tests_to_well_tested",
    "two_stage_rr_cells",
    "two_stage_rr_value",
    "upper_bound_expectation",
    "upper_bound_pdf",
]

PRESAMPLE_FRACTION = 0.10   # thesis 4.4: the first 10% of the time
PRESAMPLE_TESTS = 4         # thesis 4.4: four samples per candidate (minimum-risk needs 4)
PRESAMPLE_MIN_CANDIDATES = 2  # a spread of candidate means needs at least two


@dataclass(frozen=True)
class StageSpec:
    """One stage G_i(g_i, t_i, n_i) of the multistage framework (thesis 4.2).

    Attributes
    ----------
    name : str
        'presample', 'stage 1', 'stage 2', ...
    guidance : str
        A ``engine.guidance.STRATEGIES`` key.
    tests : int
        Tests this stage may spend (t_i).
    n : int
        Candidates this stage works with (n_i): the top n_i by sample mean of
        the previous stage, topped up with new candidates when the pool is
        smaller.
    last : bool
        The run's last stage (it ends the run when its tests are spent).

    A run's plan is a list of these (engine/run/planner.py); the stage under way
    is the Stage fact made from one, and the store's stages table records it.
    """

    name: str
    guidance: str
    tests: int
    n: int
    last: bool = False


# ---------------------------------------------------------------------------
# Presample (thesis 4.4)

def presample_plan(budget: int) -> StageSpec:
    """The presample: about 10% of ``budget``, four tests on each of as many candidates.

    Raises
    ------
    UsageError
        If the budget cannot pay for four tests on two candidates at 10%.
    """
    candidates = int(budget * PRESAMPLE_FRACTION / PRESAMPLE_TESTS + 0.5)
    if candidates < PRESAMPLE_MIN_CANDIDATES:
        need = int(np.ceil((PRESAMPLE_MIN_CANDIDATES - 0.5) * PRESAMPLE_TESTS
                           / PRESAMPLE_FRACTION))
        raise UsageError(f"budget {budget} is too small for a presample; it needs at least "
                         f"{need} tests ({PRESAMPLE_TESTS} tests on each of "
                         f"{PRESAMPLE_MIN_CANDIDATES} candidates in about 10% of the budget)")
    return StageSpec("presample", "round-robin", candidates * PRESAMPLE_TESTS, candidates)


def presample_estimates(means, variances, *, tests_each: int = PRESAMPLE_TESTS
                        ) -> tuple[float, float, float]:
    """mu0, sigma0^2 and mean sigma^2 from the presampled candidates (thesis 4.4).

    The spread of sample means over-states the spread of population means by
    the noise of ``tests_each`` tests, var(xbar) = sigma0^2 + sigma^2 / s, so
    that part is removed; sigma0^2 is kept at least 1% of var(xbar) so that
    planning always has a pool to choose from.

    Parameters
    ----------
    means, variances : array_like
        Sample mean and unbiased sample variance of each presampled candidate.
    tests_each : int
        Tests on each presampled candidate.
    """
    means = np.asarray(means, dtype=float)
    variances = np.asarray(variances, dtype=float)
    if means.size < 2 or means.shape != variances.shape:
        raise ValueError("presample_estimates needs >= 2 candidates with a mean and variance each")
    mu0 = float(means.mean())
    mean_var = float(np.nanmean(variances)) if np.isfinite(variances).any() else 0.0
    spread = float(means.var(ddof=1))
    sigma0_sq = max(spread - mean_var / tests_each, 0.01 * spread, 1e-12)
    return mu0, sigma0_sq, max(mean_var, 0.0)


def tests_to_well_tested(results, *, delta: float, gamma: float, most: int) -> int | None:
    """The test at which a candidate with these results (in test order) becomes well-tested.

    The smallest k >= 2 whose first k results give P(|x̄ - μ| < delta |x̄|) >= gamma
    under Student t with k - 1 degrees of freedom (knowledge_base/confidence.py, thesis
    5.5), which is when rules/well_tested.py raises the flag.  Past the results given,
    their mean and variance are held as they are.  None when no k up to ``most``
    reaches gamma.
    """
    from knowledge_base.confidence import mean_confidence

    q = np.asarray(results, dtype=float)
    for k in range(2, int(most) + 1):
        head = q[:k]
        if len(head) < 2:
            break
        if mean_confidence(k, float(head.mean()), float(head.var(ddof=1)), delta) >= gamma:
            return k
    return None


def shrunk_estimate(mean, n, *, mu0: float, sigma0_sq: float, var: float):
    """E[mu | xbar] of Eq 4.10 for f_mu = N(mu0, sigma0^2) and tests of variance ``var``.

    The winner's sample mean is biased upward (it won because it was lucky);
    this is the honest estimate of its population mean.  Works on arrays.
    """
    mean = np.asarray(mean, dtype=float)
    noise = np.asarray(var, dtype=float) / np.maximum(np.asarray(n, dtype=float), 1e-300)
    est = (mean * sigma0_sq + mu0 * noise) / (sigma0_sq + noise)  # Eq 4.10, 4.11
    est = np.where(np.asarray(n) > 0, est, mu0)
    return float(est) if est.ndim == 0 else est


# ---------------------------------------------------------------------------
# The upper bound (Eq 4.7)

_LOG_SQRT_2PI = np.log(np.sqrt(2 * np.pi))


def _norm_logpdf(x):
    """log N(0, 1) density, as scipy.stats.norm.logpdf computes it."""
    return -x**2 / 2.0 - _LOG_SQRT_2PI


def _norm_pdf(x):
    """N(0, 1) density, as scipy.stats.norm.pdf computes it."""
    return np.exp(-x**2 / 2.0) / np.sqrt(2 * np.pi)


_X = np.linspace(-9.0, 11.0, 8001)
_DX = _X[1] - _X[0]


@lru_cache(maxsize=4096)
def _expected_max_normal(count: int) -> float:
    if count <= 1:
        return 0.0
    log_density = np.log(count) + _norm_logpdf(_X) + (count - 1) * special.log_ndtr(_X)
    return float(np.sum(_X * np.exp(log_density)) * _DX)


def expected_max_normal(count: int) -> float:
    """E[max of ``count`` standard normals] (E of Eq 4.7 for N(0, 1)); 2.5076 for 100."""
    return _expected_max_normal(int(count))


def upper_bound_pdf(x, T: int, *, mu0: float = 0.0, sigma0_sq: float = 1.0):
    """f_best(x) = T F_mu(x)^{T-1} f_mu(x) (Eq 4.7) for f_mu = N(mu0, sigma0^2)."""
    sd = np.sqrt(sigma0_sq)
    z = (np.asarray(x, dtype=float) - mu0) / sd
    return np.exp(np.log(T) + _norm_logpdf(z) + (T - 1) * special.log_ndtr(z)) / sd


def upper_bound_expectation(T: int, *, mu0: float = 0.0, sigma0_sq: float = 1.0) -> float:
    """E of Eq 4.7: the mean of the best of T random candidates."""
    return mu0 + np.sqrt(sigma0_sq) * expected_max_normal(T)


# ---------------------------------------------------------------------------
# Static strategies, analytically (Eq 4.11, 4.13, 4.14), in standard units

def _tau(sigma0_sq: float, sigma_sq: float) -> float:
    return float(np.sqrt(max(sigma_sq, 0.0) / max(sigma0_sq, 1e-300)))


def single_stage_rr_value(T: float, n: int, *, mu0: float = 0.0, sigma0_sq: float = 1.0,
                          sigma_sq: float = 1.0) -> float:
    """E[mu(selected)] for single-stage round-robin G(RR, T, n) (Eq 4.11).

    Each of n candidates gets s = T/n tests; xbar ~ N(mu0, sigma0^2 + sigma^2/s)
    and E[mu | xbar] is linear in xbar, so
    E = mu0 + sigma0^2 / sqrt(sigma0^2 + sigma^2 n / T) * E[max of n N(0,1)].
    """
    spread = sigma0_sq + sigma_sq * n / T
    return mu0 + sigma0_sq / np.sqrt(spread) * expected_max_normal(n)  # Eq 4.11


def _top_k_weight(cdf: np.ndarray, n: int, k: int) -> np.ndarray:
    """f_(k:n)(x) / f(x) of Eq 4.2: (n/k) P(at most k-1 of the other n-1 lie above x)."""
    return (n / k) * special.bdtr(k - 1, n - 1, np.clip(1.0 - cdf, 0.0, 1.0))


def _normal_grid(sd: float, points: int, low: float = -7.0, high: float = 8.0):
    return np.linspace(low * sd, high * sd, points)


def _gauss(z: np.ndarray) -> np.ndarray:
    return np.exp(-0.5 * z * z) * (1.0 / np.sqrt(2.0 * np.pi))


@lru_cache(maxsize=512)
def _stage_one(tau: float, s1: float, points: int):
    """What Eq 4.14 needs of stage 1 that does not depend on n2: the mu grid, the c.d.f.
    of xbar1's marginal on its grid, and P(xbar1 in cell | mu).  A plan search asks for
    many n2 at one (r, n1); this is computed once for them (read-only arrays)."""
    mu = _normal_grid(1.0, points)
    dmu = mu[1] - mu[0]
    # stage 1: xbar1 | mu ~ N(mu, tau^2/s1); marginal N(0, 1 + tau^2/s1)
    sd1 = max(tau / np.sqrt(s1), 1e-9)
    spread = np.sqrt(1 + sd1**2)
    x = _normal_grid(spread, points)
    cdf1 = special.ndtr(x / spread)
    # P(xbar1 in cell | mu) by c.d.f. differences, so a tiny sd1 is no trouble
    edges = np.concatenate([[-np.inf], (x[:-1] + x[1:]) / 2, [np.inf]])
    like = np.diff(special.ndtr((edges[None, :] - mu[:, None]) / sd1), axis=1)
    prior = _gauss(mu)
    for a in (mu, cdf1, like, prior):
        a.flags.writeable = False
    return mu, dmu, cdf1, like, prior


def two_stage_rr_value(T: float, r: float, n1: int, n2: int, *, mu0: float = 0.0,
                       sigma0_sq: float = 1.0, sigma_sq: float = 1.0,
                       points: int = 161) -> float:
    """E[mu(selected)] for {G1(RR, rT, n1), G2(RR, (1-r)T, n2)} by Eq 4.14.

    The thesis's approximation: the n2 survivors' population means follow
    g_mu(n2:n1) (Eq 4.14) and their s1 + s2 tests are treated as fresh, as if
    the first-stage selection had not conditioned the first s1 tests.
    """
    tau = _tau(sigma0_sq, sigma_sq)
    s1, s2 = r * T / n1, (1 - r) * T / n2
    mu, dmu, cdf1, like, prior = _stage_one(tau, s1, points)
    weight = _top_k_weight(cdf1, n1, n2)
    g = prior * (like @ weight)  # Eq 4.14
    g /= g.sum() * dmu
    if n2 == 1:
        return mu0 + np.sqrt(sigma0_sq) * float((mu * g).sum() * dmu)
    # stage 2: best of n2 drawn from g with s1 + s2 tests each (Eq 4.9 with g for f_mu)
    sd = max(tau / np.sqrt(s1 + s2), 1e-9)
    xs = np.linspace(mu[0] - 6 * sd, mu[-1] + 6 * sd, 2 * points)
    dxs = xs[1] - xs[0]
    z = (xs[None, :] - mu[:, None]) / sd
    cdf = np.clip((special.ndtr(z) * g[:, None]).sum(axis=0) * dmu, 0.0, 1.0)
    inner = (_gauss(z) / sd) @ (cdf ** (n2 - 1)) * dxs
    f_sel = n2 * g * inner
    f_sel /= f_sel.sum() * dmu
    return mu0 + np.sqrt(sigma0_sq) * float((mu * f_sel).sum() * dmu)


@lru_cache(maxsize=512)
def _stage_one_cells(tau: float, s1: float, points: int):
    """``_stage_one`` as ``two_stage_rr_cells`` reads it: the mu grid, P(xbar1 above its
    cell) for the top-k weight, and prior(mu) P(xbar1 in cell | mu) (read-only arrays).
    ``_stage_one``'s arrays are made afresh, not cached a second time."""
    mu, _, cdf1, like, prior = _stage_one.__wrapped__(tau, s1, points)
    upper = np.clip(1.0 - cdf1, 0.0, 1.0)
    joint = prior[:, None] * like
    for a in (upper, joint):
        a.flags.writeable = False
    return mu, upper, joint


def two_stage_rr_cells(T: float, r: float, n1: int, n2: int, *, mu0: float = 0.0,
                       sigma0_sq: float = 1.0, sigma_sq: float = 1.0,
                       points: int = 61, cells: int = 2) -> float:
    """E[mu(selected)] of Eq 4.14, as ``two_stage_rr_value``, with its second stage on cells.

    What the plan search values plans with.  Stage 1 is ``two_stage_rr_value``'s: the
    survivors' population means follow g_mu(n2:n1) on the mu grid.  In stage 2 each
    survivor's mean over its s1 + s2 tests falls in a cell of a grid ``cells`` times
    finer than mu's with the normal c.d.f.'s difference over that cell, and the one
    selected is the best of n2 such draws (a draw in a cell beats the others in it at
    random).  The cells are the mu grid's own, so the cell probabilities depend only on
    the offset between a survivor's mu and the cell: one kernel of about 14 sd / cell
    entries, and a convolution and a correlation with it, instead of the normal c.d.f.
    and density on a mu x x grid.  Mass is kept whatever sd is: the point density of
    ``two_stage_rr_value`` on its x grid is no density when sd is below that grid's step
    (few tests' noise small against the pool's spread), and its value can then be
    above the best mu on the grid.  Fractional tests per candidate are allowed.
    """
    tau = _tau(sigma0_sq, sigma_sq)
    s1, s2 = r * T / n1, (1 - r) * T / n2
    mu, upper, joint = _stage_one_cells(tau, s1, points)
    # g_mu(n2:n1) of Eq 4.14 up to a constant: prior x P(xbar1 in the top n2 of n1)
    g = joint @ special.bdtr(n2 - 1, n1 - 1, upper)
    if n2 == 1:
        return mu0 + np.sqrt(sigma0_sq) * float(mu @ g / g.sum())
    sd = max(tau / np.sqrt(s1 + s2), 1e-9)
    step = (mu[1] - mu[0]) / cells
    reach = int(7.0 * sd / step) + 2
    edges = special.ndtr(np.arange(-reach - 0.5, reach + 1.0) * (step / sd))
    kernel = edges[1:] - edges[:-1]
    if cells > 1:
        spread = np.zeros(cells * (points - 1) + 1)
        spread[::cells] = g
    else:
        spread = g
    mass = np.convolve(spread, kernel)        # the survivors' xbar, cell by cell
    cdf = mass.cumsum()
    below = (cdf / cdf[-1]) ** n2             # P(the best of n2 is in or below the cell)
    below[1:] -= below[:-1].copy()            # P(it is in the cell)
    beat = np.divide(below, mass, out=np.zeros(len(mass)), where=mass > 0)
    f_sel = g * np.correlate(beat, kernel, "valid")[::cells]
    return mu0 + np.sqrt(sigma0_sq) * float(mu @ f_sel / f_sel.sum())


def _bin_kernel(centre: np.ndarray, sd: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """P(x' in bin b | centre) for x' ~ N(centre, sd^2): c.d.f. differences, mass-conserving."""
    z = (edges - centre[..., None]) / np.maximum(sd, 1e-12)[..., None]
    cdf = special.ndtr(z)
    cdf[..., 0] = 0.0
    cdf[..., -1] = 1.0
    return np.diff(cdf, axis=-1)


def multistage_rr_value(T: float, fractions: Sequence[float], sizes: Sequence[int], *,
                        mu0: float = 0.0, sigma0_sq: float = 1.0, sigma_sq: float = 1.0,
                        points: int = 161) -> float:
    """E[mu(selected)] for multistage round-robin, exactly (Eq 4.13, numerically).

    Stage i spends ``fractions[i] * T`` tests round-robin over ``sizes[i]``
    candidates (sizes decreasing); the top ``sizes[i+1]`` by sample mean go on,
    the last stage's best is selected.  The joint density of (mu, xbar) is
    carried on a grid from stage to stage: each stage convolves xbar with its
    new tests (Eq 4.13) and weights by the chance of being in the top k
    (Eq 4.2, 4.3).  Fractional tests per candidate are allowed.
    """
    if len(fractions) != len(sizes) or not sizes:
        raise ValueError("one fraction and one size per stage")
    tau = _tau(sigma0_sq, sigma_sq)
    mu = _normal_grid(1.0, points)
    joint = None          # density over (mu, xbar) on the grid, summing to 1
    tests_so_far = 0.0
    x = x_prev = edges = None
    for i, (frac, size) in enumerate(zip(fractions, sizes)):
        s = frac * T / size
        total = tests_so_far + s
        sd_total = tau / np.sqrt(total)
        x = np.linspace(-7.0 * np.sqrt(1 + sd_total**2), 8.0 * np.sqrt(1 + sd_total**2),
                        points)
        edges = np.concatenate([[x[0] - (x[1] - x[0]) / 2], (x[:-1] + x[1:]) / 2,
                                [x[-1] + (x[1] - x[0]) / 2]])
        if joint is None:
            prior = _norm_pdf(mu)
            prior /= prior.sum()
            joint = prior[:, None] * _bin_kernel(mu, np.full_like(mu, sd_total), edges)
        else:
            # Eq 4.13: xbar' = (S xbar + s y) / (S + s), y ~ N(mu, tau^2 / s)
            centre = (tests_so_far * x_prev[None, :] + s * mu[:, None]) / total
            sd_new = tau * np.sqrt(s) / total
            kernel = _bin_kernel(centre, np.full_like(centre, sd_new), edges)  # (mu, x, x')
            joint = np.einsum("ax,axy->ay", joint, kernel)
        keep = sizes[i + 1] if i + 1 < len(sizes) else 1
        cdf = np.cumsum(joint.sum(axis=0))
        cdf_mid = cdf - joint.sum(axis=0) / 2
        joint = joint * _top_k_weight(np.clip(cdf_mid, 0, 1), size, keep)[None, :]  # Eq 4.3
        joint /= joint.sum()
        tests_so_far = total
        x_prev = x
    return mu0 + np.sqrt(sigma0_sq) * float((joint.sum(axis=1) * mu).sum())


# ---------------------------------------------------------------------------
# Searches (thesis 4.3.3)

def binary_search_max(value: Callable[[int], float], lo: int, hi: int) -> int:
    """argmax of ``value`` over integers lo..hi, assuming one local maximum (4.3.3).

    If value(m) < value(m + 1) the maximum lies above m, otherwise at or below
    it; about 2 log2(hi - lo) evaluations.  Ties go to the smaller integer.
    """
    if lo > hi:
        raise ValueError(f"empty range {lo}..{hi}")
    cache: dict[int, float] = {}

    def f(k: int) -> float:
        if k not in cache:
            cache[k] = value(k)
        return cache[k]

    while lo < hi:
        mid = (lo + hi) // 2
        if f(mid) < f(mid + 1):
            lo = mid + 1
        else:
            hi = mid
    return lo


def best_single_stage(T: int, *, sigma0_sq: float = 1.0, sigma_sq: float = 1.0) -> int:
    """The n maximising Eq 4.11, by binary search over 1..T."""
    return binary_search_max(
        lambda n: single_stage_rr_value(T, n, sigma0_sq=sigma0_sq, sigma_sq=sigma_sq), 1, T)


R_GRID = tuple(np.round(np.arange(0.05, 0.951, 0.05), 2))


def best_two_stage(T: int, *, sigma0_sq: float = 1.0, sigma_sq: float = 1.0,
                   r: float | None = None,
                   value: Callable[..., float] | None = None) -> tuple[float, int, int]:
    """r, n1, n2 maximising two-stage round-robin, by nested binary searches (4.3.3).

    ``r`` is searched over 0.05..0.95 in steps of 0.05 (or fixed if given); for
    each r, n1 over 2..rT and, for each n1, n2 over 1..min(n1 - 1, (1 - r)T).
    ``value(T, r, n1, n2, sigma0_sq=, sigma_sq=)`` defaults to Eq 4.14 with its second
    stage on cells (``two_stage_rr_cells``, 61 mu points).
    """
    return _best_two_stage(int(T), float(sigma0_sq), float(sigma_sq), r, value)


@lru_cache(maxsize=256)
def _best_two_stage(T, sigma0_sq, sigma_sq, r, value) -> tuple[float, int, int]:
    if value is None:
        value = two_stage_rr_cells

    # Each plan is valued once: the searches below ask for some plans again (the best n2
    # of an n1 after its search, the best n1 of an r after its search).
    valued: dict[tuple[float, int, int], float] = {}

    def best_for_r(r_: float) -> tuple[float, int, int]:
        top1 = max(2, int(r_ * T))
        def top2_of(n1: int) -> int:
            return max(1, min(n1 - 1, int((1 - r_) * T)))

        def v(n1: int, n2: int) -> float:
            key = (r_, n1, n2)
            if key not in valued:
                valued[key] = value(T, r_, n1, n2, sigma0_sq=sigma0_sq, sigma_sq=sigma_sq)
            return valued[key]

        best_n2: dict[int, int] = {}

        def of_n1(n1: int) -> float:
            best_n2[n1] = binary_search_max(lambda n2: v(n1, n2), 1, top2_of(n1))
            return v(n1, best_n2[n1])

        n1 = binary_search_max(of_n1, 2, top1)
        of_n1(n1)
        return v(n1, best_n2[n1]), n1, best_n2[n1]

    if r is not None:
        _, n1, n2 = best_for_r(r)
        return r, n1, n2
    found: dict[int, tuple[float, int, int]] = {}

    def of_r(k: int) -> float:
        if k not in found:
            found[k] = best_for_r(R_GRID[k])
        return found[k][0]

    k = binary_search_max(of_r, 0, len(R_GRID) - 1)
    _, n1, n2 = found[k] if k in found else best_for_r(R_GRID[k])
    return float(R_GRID[k]), n1, n2


def best_multistage(T: int, stages: int, *, sigma0_sq: float = 1.0, sigma_sq: float = 1.0,
                    rounds: int = 1) -> tuple[tuple[float, ...], tuple[int, ...]]:
    """Fractions and sizes for ``stages``-stage round-robin (beyond the thesis).

    Starts from the two-stage plan stretched geometrically, then improves each
    stage's size and each boundary between stages in turn by binary search on
    the exact value (``multistage_rr_value``), ``rounds`` times over.
    """
    if stages == 1:
        return (1.0,), (best_single_stage(T, sigma0_sq=sigma0_sq, sigma_sq=sigma_sq),)
    r, n1, n2 = best_two_stage(T, sigma0_sq=sigma0_sq, sigma_sq=sigma_sq)
    if stages == 2:
        return (r, 1 - r), (n1, n2)
    ratio = (n1 / max(n2, 1)) ** (1 / (stages - 1))
    sizes = [max(1, round(n1 / ratio**i)) for i in range(stages)]
    for i in range(1, stages):
        sizes[i] = max(1, min(sizes[i], sizes[i - 1] - 1))
    fractions = [r] + [(1 - r) / (stages - 1)] * (stages - 1)
    step = 0.05

    def val(fr: Sequence[float], sz: Sequence[int]) -> float:
        return multistage_rr_value(T, fr, sz, sigma0_sq=sigma0_sq, sigma_sq=sigma_sq,
                                   points=101)

    for _ in range(rounds):
        for i in range(stages):
            lo = sizes[i + 1] + 1 if i + 1 < stages else 1
            hi = sizes[i - 1] - 1 if i > 0 else max(lo, int(fractions[0] * T))
            if lo >= hi:
                continue
            sizes[i] = binary_search_max(
                lambda k, i=i, fr=tuple(fractions), sz=tuple(sizes):
                    val(fr, [*sz[:i], k, *sz[i + 1:]]), lo, hi)
        for i in range(stages - 1):
            pair = fractions[i] + fractions[i + 1]
            units = round(pair / step)
            if units < 2:
                continue

            def shifted(u: int, i: int = i, pair: float = pair,
                        base: tuple = tuple(fractions)) -> list[float]:
                fr = list(base)
                fr[i], fr[i + 1] = u * step, pair - u * step
                return fr

            u = binary_search_max(lambda u: val(shifted(u), sizes), 1, units - 1)
            fractions = shifted(u)
    return tuple(fractions), tuple(sizes)


# ---------------------------------------------------------------------------
# The plan

_DYNAMIC_MIN_TESTS = 4  # dynamic strategies need four tests a candidate before they apply


def plan_stages(budget_left: int, *, mu0: float, sigma0_sq: float, mean_var: float,
                strategy: str = "minimum-risk", stages: int = 2,
                split: float | None = None) -> list[StageSpec]:
    """Stages for the budget left after the presample (thesis 4.3.3, 4.4).

    The sizes and durations are those of the best round-robin plan with the
    same number of stages; the last stage runs ``strategy`` (the thesis's
    heuristic of reusing the two-stage round-robin r, n1, n2 for the dynamic
    strategies).  With one stage, n maximises Eq 4.11.  ``screening`` gets one
    stage open to as many candidates as tests, whatever ``stages`` says.

    Parameters
    ----------
    budget_left : int
        Tests to plan (the deadline minus the presample).
    mu0, sigma0_sq, mean_var : float
        The presample's estimates (``presample_estimates``).
    strategy : str
        Guidance of the last stage, a ``STRATEGIES`` key.
    stages : int
        Number of stages, >= 1.
    split : float, optional
        A fixed share of the tests for stage 1 of two (the thesis's chapter 6 ran
        with f = 0.5); n1 and n2 are then the best for that share (Eq 4.14).
        None (default): the share is planned too.
    """
    from engine.statistics.guidance import STRATEGIES, get_guidance

    if strategy not in STRATEGIES:
        get_guidance(strategy)  # raises the UsageError listing the known names
    if stages < 1:
        raise UsageError(f"stages must be at least 1, not {stages}")
    if budget_left < stages:
        raise UsageError(f"{budget_left} tests cannot fill {stages} stages")
    sigma0_sq = max(float(sigma0_sq), 1e-12)
    mean_var = max(float(mean_var), 0.0)
    if split is not None:
        if stages != 2:
            raise UsageError(f"a fixed split divides two stages; give --stages 2, not {stages}")
        if not 0 < split < 1:
            raise UsageError(f"split {split}: give the share of stage 1, between 0 and 1")
    if strategy == "screening":
        # it decides itself between new candidates and more tests: one stage, open pool
        return [StageSpec("stage 1", strategy, budget_left, budget_left)]
    if stages == 1:
        n = best_single_stage(budget_left, sigma0_sq=sigma0_sq, sigma_sq=mean_var)
        return [StageSpec("stage 1", strategy, budget_left, n)]
    if split is not None:
        _, n1, n2 = best_two_stage(budget_left, sigma0_sq=sigma0_sq, sigma_sq=mean_var,
                                   r=float(split))
        fractions, sizes = (float(split), 1.0 - float(split)), (n1, n2)
    else:
        fractions, sizes = best_multistage(budget_left, stages, sigma0_sq=sigma0_sq,
                                           sigma_sq=mean_var)
    tests = [round(f * budget_left) for f in fractions[:-1]]
    tests.append(budget_left - sum(tests))
    specs = [StageSpec(f"stage {i + 1}", "round-robin", t, k)
             for i, (t, k) in enumerate(zip(tests, sizes))]
    specs[-1] = StageSpec(specs[-1].name, strategy, specs[-1].tests, specs[-1].n)
    return specs
