"""Monte Carlo simulation of multistage selection (thesis 4.2, 4.3.4, figs 4.2-4.8, tables 6.3-6.4).

A plan is a list of ``StageSpec`` (the multistage framework G(T) = {G_i(g_i, t_i, n_i)}):
at the start of stage i the pool is cut to the top n_i by sample mean, or topped
up with new candidates when it holds fewer; the stage spends t_i tests as its
guidance strategy picks; at the end the last stage's goodness function (or its
strategy's ``select``) names the winner.  The simulator runs many replications
at once: the pool statistics are arrays (replications x candidates) and each
quantum asks the strategy's ``choose_many`` for every replication together, so
a strategy is one piece of code here and in the live engine.

Populations
-----------
``SyntheticPool``
    Population means from f_mu = N(mu0, sigma0^2), a test ~ N(mu, sigma^2) with
    one sigma or a per-candidate sigma drawn from a gamma distribution, an
    unlimited supply of candidates (thesis 4.3.1), and optionally a per-image
    effect shared by all candidates (stereo images differ in difficulty).
``RecordedPool``
    Replay (tables 6.3, 6.4): each recorded candidate is a population, a test
    draws one of its recorded qualities at random; the supply of candidates is
    the recorded ones (each replication draws them in a random order).

Designs
-------
``random``
    Each test draws a new image (the thesis): the image effect is noise.
``blocked``
    A candidate's k-th test is on image k of one image sequence shared by all
    candidates (paired testing, as irace and SMAC do).  Strategies then see
    paired statistics (``paired_statistics``): means and variances with the
    estimated image effects removed.

Round-robin stages are simulated in one step (the allocation of the rule
"fewest tests, ties to the lowest index" is computed, then each candidate's
new tests are drawn as a block); every other strategy is stepped one quantum
at a time.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from engine.statistics.guidance import RoundRobin, get_guidance
from engine.statistics.planning import StageSpec, shrunk_estimate
from knowledge_base.errors import UsageError

__all__ = [
    "DESIGNS",
    "RecordedPool",
    "SimulationResult",
    "SyntheticPool",
    "paired_statistics",
    "replay_pool_from_store",
    "round_robin_allocation",
    "simulate",
    "successive_halving_plan",
]

DESIGNS = ("random", "blocked")


@dataclass(frozen=True)
class SyntheticPool:
    """A model of the candidate space (thesis 4.3.1).

    Attributes
    ----------
    mu0, sigma0 : float
        f_mu = N(mu0, sigma0^2), the distribution of population means.
    sigma : float
        Test-to-test standard deviation of a candidate's quality (the mean
        sigma when ``sigma_cv > 0``).
    sigma_cv : float
        0 for one sigma shared by all candidates; otherwise each candidate's
        sigma is drawn from a gamma distribution with mean ``sigma`` and this
        coefficient of variation.
    image_sd : float
        Standard deviation of a per-image effect shared by all candidates.
    """

    mu0: float = 0.0
    sigma0: float = 1.0
    sigma: float = 1.0
    sigma_cv: float = 0.0
    image_sd: float = 0.0

    supply: int | None = None  # unlimited

    def draw(self, rng: np.random.Generator, shape: tuple[int, ...]):
        """Population means and standard deviations of new candidates."""
        mu = self.mu0 + self.sigma0 * rng.standard_normal(shape)
        if self.sigma_cv > 0:
            k = 1.0 / self.sigma_cv**2
            sd = rng.gamma(k, self.sigma / k, shape)
        else:
            sd = np.full(shape, float(self.sigma))
        return mu, sd

    def test(self, rng: np.random.Generator, mu, sd, which=None):
        """One test of each candidate (image effect excluded)."""
        return mu + sd * rng.standard_normal(np.shape(mu))

    @property
    def prior(self) -> tuple[float, float, float]:
        """mu0, sigma0^2 and mean test variance, as Eq 4.10 needs them."""
        mean_var = self.sigma**2 * (1 + self.sigma_cv**2) + self.image_sd**2
        return self.mu0, self.sigma0**2, mean_var


@dataclass(frozen=True)
class RecordedPool:
    """Recorded results as populations (replay, thesis tables 6.3 and 6.4).

    Build it from a plain mapping ``{candidate_id: qualities}``; each
    candidate needs at least one recorded quality.  The lead's store feeds it
    through ``replay_pool_from_store`` (``Store.qualities(run)``).
    """

    ids: tuple
    values: np.ndarray         # (candidates, max recorded) padded with nan
    counts: np.ndarray         # recorded qualities per candidate
    image_sd: float = 0.0
    sigma0: float = field(default=0.0)

    @classmethod
    def from_mapping(cls, recorded: Mapping) -> RecordedPool:
        items = [(cid, np.asarray(q, dtype=float).ravel()) for cid, q in recorded.items()]
        items = [(cid, q[np.isfinite(q)]) for cid, q in items]
        items = [(cid, q) for cid, q in items if q.size > 0]
        if len(items) < 2:
            raise UsageError("replay needs recorded qualities for at least 2 candidates")
        width = max(q.size for _, q in items)
        values = np.full((len(items), width), np.nan)
        for i, (_, q) in enumerate(items):
            values[i, :q.size] = q
        counts = np.array([q.size for _, q in items])
        means = np.nanmean(values, axis=1)
        return cls(tuple(cid for cid, _ in items), values, counts,
                   sigma0=float(np.std(means, ddof=1)))

    @property
    def supply(self) -> int:
        return len(self.ids)

    @property
    def population_means(self) -> np.ndarray:
        return np.nanmean(self.values, axis=1)

    @property
    def prior(self) -> tuple[float, float, float]:
        means = self.population_means
        var = np.array([np.var(v[:c], ddof=1) if c > 1 else np.nan
                        for v, c in zip(self.values, self.counts)])
        mean_var = float(np.nanmean(var)) if np.isfinite(var).any() else 0.0
        return float(means.mean()), float(np.var(means, ddof=1)), mean_var

    def draw(self, rng: np.random.Generator, shape: tuple[int, ...]):
        raise NotImplementedError("recorded candidates are dealt, not drawn; see _deal")

    def test(self, rng: np.random.Generator, mu, sd, which=None):
        """A random recorded quality of each candidate ``which`` (indices into ids)."""
        which = np.asarray(which)
        pick = (rng.random(which.shape) * self.counts[which]).astype(np.int64)
        return self.values[which, pick]


def replay_pool_from_store(store, run: int | None = None) -> RecordedPool:
    """The recorded qualities of a run in a TEACHER store, as a ``RecordedPool``.

    Expects ``store.qualities(run) -> {cid: [quality, ...]}`` (knowledge_base.store);
    the latest run when ``run`` is None.
    """
    record = store.run(run) if run is not None else store.latest_run()
    return RecordedPool.from_mapping(store.qualities(record.run))


@dataclass(frozen=True)
class SimulationResult:
    """What a simulated run selected, one entry per replication."""

    selected_mu: np.ndarray       # population mean of the selected candidate
    selected_mean: np.ndarray     # its sample mean (biased upward: it won)
    selected_shrunk: np.ndarray   # E[mu | xbar] of Eq 4.10, the honest estimate (random design)
    selected_n: np.ndarray        # tests it received
    tests: int

    @property
    def replications(self) -> int:
        return int(self.selected_mu.size)

    @property
    def mean(self) -> float:
        """E[mu(selected)]."""
        return float(self.selected_mu.mean())

    @property
    def stderr(self) -> float:
        return float(self.selected_mu.std(ddof=1) / np.sqrt(max(self.replications, 1)))


# ---------------------------------------------------------------------------

def round_robin_allocation(n: np.ndarray, tests: int) -> np.ndarray:
    """Counts after ``tests`` round-robin tests from counts ``n`` (rows are replications).

    Equal to applying "fewest tests, ties to the lowest index" ``tests`` times:
    every candidate is raised to a level L, and the tests left over go one each
    to the lowest-indexed candidates at L.
    """
    n = np.asarray(n, dtype=np.int64)
    lo = n.min(axis=-1)
    hi = n.min(axis=-1) + tests + 1
    def need(level):
        return np.maximum(level[..., None] - n, 0).sum(axis=-1)
    while True:  # largest level L with need(L) <= tests, by bisection
        open_ = hi - lo > 1
        if not open_.any():
            break
        mid = (lo + hi) // 2
        ok = need(mid) <= tests
        lo = np.where(open_ & ok, mid, lo)
        hi = np.where(open_ & ~ok, mid, hi)
    level = lo
    counts = np.maximum(n, level[..., None])
    extra = tests - need(level)
    at_level = counts == level[..., None]
    rank = np.cumsum(at_level, axis=-1)
    return counts + (at_level & (rank <= extra[..., None]))


def paired_statistics(values: np.ndarray, n: np.ndarray):
    """Means and variances of candidates tested on a shared image sequence.

    ``values[..., c, k]`` is candidate c's quality on image k (valid for
    k < n[c]).  The image effect b_k is estimated as the average, over the
    candidates tested on image k, of their deviation from their own mean; the
    paired mean and variance of a candidate are those of q_ck - b_k.

    Returns
    -------
    mean, var : numpy.ndarray
        Shape of ``n``; var is nan where n < 2.
    """
    k = np.arange(values.shape[-1])
    valid = k < n[..., None]
    q = np.where(valid, values, 0.0)
    cnt = np.maximum(n, 1)[..., None]
    raw = q.sum(axis=-1, keepdims=True) / cnt
    dev = np.where(valid, q - raw, 0.0)
    on_image = valid.sum(axis=-2)
    effect = dev.sum(axis=-2) / np.maximum(on_image, 1)                     # b_k
    adj = np.where(valid, q - effect[..., None, :], 0.0)
    mean = adj.sum(axis=-1) / cnt[..., 0]
    ss = np.where(valid, (adj - mean[..., None]) ** 2, 0.0).sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        var = np.where(n >= 2, ss / (n - 1), np.nan)
    mean = np.where(n > 0, mean, 0.0)
    return mean, var


class _Pools:
    """One chunk of replications: the current stage's candidates and their statistics."""

    def __init__(self, pool, design: str, rng: np.random.Generator, reps: int, tests: int):
        self.pool, self.design, self.rng, self.reps = pool, design, rng, reps
        self.rows = np.arange(reps)
        self.mu = np.zeros((reps, 0))
        self.sd = np.zeros((reps, 0))
        self.which = np.zeros((reps, 0), dtype=np.int64)  # recorded candidate index (replay)
        self.n = np.zeros((reps, 0), dtype=np.int64)
        self.total = np.zeros((reps, 0))
        self.total_sq = np.zeros((reps, 0))
        self.values = np.zeros((reps, 0, 0))               # blocked design only
        self.image_effect = pool.image_sd * rng.standard_normal((reps, max(tests, 1)))
        self.dealt = 0
        self._mean = self._var = None
        if isinstance(pool, RecordedPool):
            self.order = np.argsort(rng.random((reps, pool.supply)), axis=1)

    # -- membership -------------------------------------------------------
    def resize(self, size: int) -> None:
        self._mean = self._var = None
        m = self.n.shape[1]
        if size < m:
            mean, _ = self.statistics()
            ranked = np.where(self.n > 0, mean, -np.inf)
            keep = np.sort(np.argsort(-ranked, axis=1, kind="stable")[:, :size], axis=1)
            for name in ("mu", "sd", "which", "n", "total", "total_sq"):
                setattr(self, name, np.take_along_axis(getattr(self, name), keep, axis=1))
            self.values = np.take_along_axis(self.values, keep[..., None], axis=1)
            self._mean = self._var = None
        elif size > m:
            add = size - m
            if isinstance(self.pool, RecordedPool):
                add = min(add, self.pool.supply - self.dealt)
                which = self.order[:, self.dealt:self.dealt + add]
                self.dealt += add
                mu = self.pool.population_means[which]
                sd = np.zeros_like(mu)
            else:
                mu, sd = self.pool.draw(self.rng, (self.reps, add))
                which = np.zeros((self.reps, add), dtype=np.int64)
            self.mu = np.concatenate([self.mu, mu], axis=1)
            self.sd = np.concatenate([self.sd, sd], axis=1)
            self.which = np.concatenate([self.which, which], axis=1)
            zeros = np.zeros((self.reps, add))
            self.n = np.concatenate([self.n, zeros.astype(np.int64)], axis=1)
            self.total = np.concatenate([self.total, zeros], axis=1)
            self.total_sq = np.concatenate([self.total_sq, zeros], axis=1)
            self.values = np.concatenate(
                [self.values, np.zeros((self.reps, add, self.values.shape[2]))], axis=1)

    def reserve(self, depth: int) -> None:
        if self.design == "blocked" and depth > self.values.shape[2]:
            grow = depth - self.values.shape[2]
            self.values = np.concatenate(
                [self.values, np.zeros(self.values.shape[:2] + (grow,))], axis=2)

    # -- statistics ---------------------------------------------------------
    def statistics(self, width: int | None = None):
        """Sample (or paired) means and variances of the first ``width`` candidates."""
        cut = slice(None, width)
        if self.design == "blocked":
            return paired_statistics(self.values[:, cut], self.n[:, cut])
        if self._mean is None:
            self._mean, self._var = self._moments(self.n, self.total, self.total_sq)
        return self._mean[:, cut], self._var[:, cut]

    @staticmethod
    def _moments(n, total, total_sq):
        mean = total / np.maximum(n, 1)
        with np.errstate(invalid="ignore", divide="ignore"):
            var = np.where(n >= 2, np.maximum(total_sq - total * mean, 0.0)
                           / np.maximum(n - 1, 1), np.nan)
        return mean, var

    # -- testing ---------------------------------------------------------
    def _quality(self, mu, sd, which, image):
        q = self.pool.test(self.rng, mu, sd, which)
        if self.design == "blocked":  # image k of the shared sequence
            image = np.minimum(image, self.image_effect.shape[1] - 1)
            if image.ndim == 1:
                image = image[:, None]
            return q + np.take_along_axis(self.image_effect, image, axis=1).reshape(q.shape)
        return q + self.pool.image_sd * self.rng.standard_normal(np.shape(q))

    def test_one(self, idx: np.ndarray) -> None:
        """One test of candidate idx[r] in each replication r."""
        r = self.rows
        k = self.n[r, idx]
        q = self._quality(self.mu[r, idx], self.sd[r, idx], self.which[r, idx], k)
        if self.design == "blocked":
            self.reserve(int(k.max()) + 1)
            self.values[r, idx, k] = q
        self.n[r, idx] += 1
        self.total[r, idx] += q
        self.total_sq[r, idx] += q * q
        if self._mean is not None:  # keep the moments current for the tested entries only
            mean, var = self._moments(self.n[r, idx], self.total[r, idx], self.total_sq[r, idx])
            self._mean[r, idx] = mean
            self._var[r, idx] = var

    def test_round_robin(self, tests: int) -> None:
        """A whole round-robin stage at once (same allocation as stepping RoundRobin)."""
        new_n = round_robin_allocation(self.n, tests)
        self._mean = self._var = None
        if self.design == "blocked":
            depth = int(new_n.max())
            self.reserve(depth)
            k = np.arange(depth)
            fresh = (k >= self.n[..., None]) & (k < new_n[..., None])
            m = self.n.shape[1]
            q = np.zeros((self.reps, m, depth))
            for j in range(depth):  # depth is small for a round-robin stage
                col = fresh[:, :, j]
                if col.any():
                    qj = self._quality(self.mu, self.sd, self.which,
                                       np.full((self.reps, m), j))
                    q[:, :, j] = np.where(col, qj, 0.0)
            self.values[:, :, :depth] = np.where(fresh, q, self.values[:, :, :depth])
            self.total += q.sum(axis=2)
            self.total_sq += (q * q).sum(axis=2)
            self.n = new_n
            return
        add = new_n - self.n
        if isinstance(self.pool, RecordedPool):
            for _ in range(int(add.max()) if add.size else 0):
                go = add > 0
                q = self._quality(self.mu, self.sd, self.which, None)
                self.total += np.where(go, q, 0.0)
                self.total_sq += np.where(go, q * q, 0.0)
                add = add - go
            self.n = new_n
            return
        # a block of a normal tests: its mean and within-block sum of squares
        noise = np.sqrt(self.sd**2 + self.pool.image_sd**2)
        a = np.maximum(add, 1)
        block_mean = self.mu + noise / np.sqrt(a) * self.rng.standard_normal(add.shape)
        within = noise**2 * self.rng.chisquare(np.maximum(add - 1, 1)) * (add > 1)
        self.total += np.where(add > 0, add * block_mean, 0.0)
        self.total_sq += np.where(add > 0, within + add * block_mean**2, 0.0)
        self.n = new_n


def _presample_prior(state: _Pools) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-replication mu0, sigma0^2, mean sigma^2 from a presample stage (thesis 4.4)."""
    mean, var = state.statistics()
    tested = state.n > 0
    count = np.maximum(tested.sum(axis=1), 2)
    mu0 = np.where(tested, mean, 0.0).sum(axis=1) / count
    mean_var = np.nanmean(np.where(state.n >= 2, var, np.nan), axis=1)
    mean_var = np.where(np.isfinite(mean_var), mean_var, 0.0)
    spread = np.where(tested, (mean - mu0[:, None]) ** 2, 0.0).sum(axis=1) / (count - 1)
    each = np.maximum(np.where(tested, state.n, 0).sum(axis=1) / count, 1)
    sigma0_sq = np.maximum(np.maximum(spread - mean_var / each, 0.01 * spread), 1e-12)
    return mu0, sigma0_sq, mean_var


def simulate(plan: Sequence[StageSpec], pool=None, *, replications: int = 10_000,
             seed: int = 0, design: str = "random", chunk: int = 2000,
             prior: tuple[float, float, float] | None = None) -> SimulationResult:
    """Monte Carlo of a multistage plan.

    Parameters
    ----------
    plan : sequence of StageSpec
        The stages, run in order (a presample is just a first stage).
    pool : SyntheticPool or RecordedPool
        The candidate space; f_mu = N(0, 1), sigma = 1 by default.
    replications : int
        Independent runs; done ``chunk`` at a time.
    seed : int
        Everything is determined by it.
    design : {'random', 'blocked'}
        A new random image per test, or a shared image sequence with paired
        statistics.
    prior : (mu0, sigma0^2, mean sigma^2), optional
        Known pool parameters: given to strategies that take a prior (such as
        ``screening``) and used for the honest estimate (Eq 4.10).  When not
        given, such strategies get the estimates of a first stage named
        'presample' (per replication), or estimate from the pool themselves;
        the honest estimate uses the pool's own parameters.
    """
    pool = pool or SyntheticPool()
    if design not in DESIGNS:
        raise UsageError(f"unknown design {design!r}; known: {', '.join(DESIGNS)}")
    if not plan:
        raise UsageError("a plan needs at least one stage")
    if design == "blocked" and isinstance(pool, RecordedPool):
        raise UsageError("replay draws recorded qualities at random; use --design random")
    tests = sum(s.tests for s in plan)
    rng = np.random.default_rng(seed)
    strategies = [get_guidance(s.guidance) for s in plan]
    mu0, s0, mv = prior or pool.prior
    out = {k: [] for k in ("mu", "mean", "shrunk", "n")}
    strategy_prior_given = prior
    done = 0
    while done < replications:
        reps = min(chunk, replications - done)
        state = _Pools(pool, design, rng, reps, tests)
        strategy_prior = strategy_prior_given
        for spec, guidance in zip(plan, strategies):
            state.resize(spec.n)
            if spec.tests <= 0 or state.n.shape[1] == 0:
                continue
            if isinstance(guidance, RoundRobin):
                state.test_round_robin(spec.tests)
                if spec.name == "presample" and strategy_prior is None:
                    strategy_prior = _presample_prior(state)
                continue
            if hasattr(guidance, "prior"):
                guidance.prior = strategy_prior
            m = state.n.shape[1]
            for step in range(spec.tests):
                # untested candidates are interchangeable and every strategy takes the
                # lowest-indexed one, so only the tested ones and the next new one matter
                tested = state.n > 0
                width = int(min(m, (m - np.argmax(tested[:, ::-1], axis=1)).max() + 1)) \
                    if tested.any() else 1
                mean, var = state.statistics(width)
                idx = guidance.choose_many(state.n[:, :width], mean, var, rng=rng,
                                           remaining=spec.tests - step)
                state.test_one(np.asarray(idx))
            if spec.name == "presample" and strategy_prior is None:
                strategy_prior = _presample_prior(state)
        mean, var = state.statistics()
        select = getattr(strategies[-1], "select_many", None)
        if select is not None:
            best = select(state.n, mean, var)
        else:  # the goodness function: highest sample mean among the tested
            best = np.argmax(np.where(state.n > 0, mean, -np.inf), axis=1)
        r = state.rows
        out["mu"].append(state.mu[r, best])
        out["mean"].append(mean[r, best])
        out["n"].append(state.n[r, best])
        out["shrunk"].append(shrunk_estimate(mean[r, best], state.n[r, best],
                                             mu0=mu0, sigma0_sq=s0, var=mv))
        done += reps
    cat = {k: np.concatenate(v) for k, v in out.items()}
    return SimulationResult(cat["mu"], cat["mean"], cat["shrunk"], cat["n"], tests)


def successive_halving_plan(T: int, eta: int, n0: int, r0: int = 1) -> list[StageSpec] | None:
    """Successive halving (Jamieson & Talwalkar 2016; the pruning rule of Optuna and Hyperband).

    Rung i holds n0 // eta^i candidates (the top 1/eta of rung i-1 by sample
    mean), each raised to r0 * eta^i tests round-robin.  Rungs are added while
    the budget pays for them; the last rung, which has at least two
    candidates, spends whatever is left round-robin.  None when rung 0 itself
    cannot be paid for.
    """
    if eta < 2 or n0 < 2 or r0 < 1 or n0 * r0 > T:
        return None
    stages = [StageSpec("rung 1", "round-robin", n0 * r0, n0)]
    left = T - n0 * r0
    size, each = n0, r0
    while size // eta >= 2:
        nxt, nxt_each = size // eta, each * eta
        cost = nxt * (nxt_each - each)
        if cost > left:
            break
        stages.append(StageSpec(f"rung {len(stages) + 1}", "round-robin", cost, nxt))
        left -= cost
        size, each = nxt, nxt_each
    if left > 0:
        last = stages[-1]
        if len(stages) > 1 or size // eta < 2:
            stages[-1] = StageSpec(last.name, last.guidance, last.tests + left, last.n)
        else:
            stages.append(StageSpec("rung 2", "round-robin", left, max(2, size // eta)))
    return stages
