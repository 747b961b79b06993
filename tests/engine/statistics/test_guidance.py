"""Guidance strategies: the shared conformance test, and each strategy's own behaviour."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from engine.statistics.guidance import (
    STRATEGIES,
    Guidance,
    MinimumRisk,
    RoundRobin,
    Screening,
    contenders,
    get_guidance,
    goodness,
    probability_best,
)
from knowledge_base.errors import UsageError


def _pool(rng: np.random.Generator, m: int, *, low: int = 0, high: int = 12):
    n = rng.integers(low, high, m)
    mean = np.where(n > 0, rng.normal(0, 1, m), 0.0)
    var = np.where(n >= 2, rng.uniform(0.2, 2.0, m), np.nan)
    return n, mean, var


# ---------------------------------------------------------------- conformance

@pytest.mark.parametrize("name", sorted(STRATEGIES))
@settings(max_examples=25, deadline=None)
@given(m=st.integers(1, 40), seed=st.integers(0, 2**31 - 1), low=st.integers(0, 5),
       remaining=st.integers(1, 300))
def test_every_strategy_conforms(name, m, seed, low, remaining):
    """Valid index among the given candidates, deterministic given a seed, quick."""
    strategy = get_guidance(name)
    assert isinstance(strategy, Guidance)
    assert strategy.name == name and strategy.min_samples >= 0
    n, mean, var = _pool(np.random.default_rng(seed), m, low=low)
    first = strategy.choose(n, mean, var, rng=np.random.default_rng(1), remaining=remaining)
    start = time.perf_counter()  # timed after the first call has built any lookup tables
    again = get_guidance(name).choose(n, mean, var, rng=np.random.default_rng(1),
                                      remaining=remaining)
    elapsed = time.perf_counter() - start
    assert isinstance(first, int) and 0 <= first < m
    assert first == again
    assert elapsed < 0.25
    # the batch form gives each replication the same answer as one call
    rows = np.stack([n, n]), np.stack([mean, mean]), np.stack([var, var])
    batch = strategy.choose_many(*rows, rng=np.random.default_rng(1), remaining=remaining)
    assert list(batch) == [first, first]


@pytest.mark.parametrize("name", sorted(STRATEGIES))
def test_every_strategy_brings_untested_pools_up_to_its_minimum(name):
    strategy = get_guidance(name)
    n = np.zeros(6, dtype=int)
    pick = strategy.choose(n, np.zeros(6), np.full(6, np.nan), rng=np.random.default_rng(0),
                           remaining=10)
    assert pick == 0  # untested candidates are interchangeable: the lowest index


def test_unknown_strategy_is_a_usage_error_naming_the_known_ones():
    with pytest.raises(UsageError, match="minimum-risk") as err:
        get_guidance("best-guess")
    assert "round-robin" in str(err.value) and "\n" not in str(err.value)


# ---------------------------------------------------------------- round-robin

def test_round_robin_takes_the_fewest_tested_lowest_index_first():
    rr = RoundRobin()
    rng = np.random.default_rng(0)
    assert rr.choose([3, 1, 2, 1], [0, 9, 9, 9], [1, 1, 1, 1], rng=rng, remaining=5) == 1
    n = np.zeros(4, dtype=int)
    order = []
    for _ in range(8):
        i = rr.choose(n, np.zeros(4), np.zeros(4), rng=rng, remaining=1)
        order.append(i)
        n[i] += 1
    assert order == [0, 1, 2, 3, 0, 1, 2, 3]


def test_greedy_tests_the_highest_sample_mean_once_all_are_tested():
    g = get_guidance("greedy")
    rng = np.random.default_rng(0)
    assert g.choose([1, 1, 0], [5.0, 1.0, 0.0], [np.nan] * 3, rng=rng, remaining=3) == 2
    assert g.choose([1, 4, 2], [0.1, 0.9, 0.5], [np.nan, 1, 1], rng=rng, remaining=3) == 1


# ---------------------------------------------------------------- Eq 4.18

@settings(max_examples=40, deadline=None)
@given(m=st.integers(1, 60), seed=st.integers(0, 2**31 - 1))
def test_probability_best_sums_to_one(m, seed):
    n, mean, var = _pool(np.random.default_rng(seed), m, low=0)
    p = probability_best(n, mean, var)
    assert p.shape == (m,)
    assert np.all(p >= 0) and np.isclose(p.sum(), 1.0)
    assert np.all(p[n == 0] == 0) or not (n > 0).any()


def test_probability_best_concentrates_on_a_clearly_best_candidate():
    n = np.full(8, 10)
    mean = np.array([0.0, 0.1, 5.0, -0.3, 0.2, 0.0, 0.1, 0.05])
    p = probability_best(n, mean, np.ones(8))
    assert p.argmax() == 2 and p[2] > 0.999


def test_probability_best_matches_sampling_the_t_posteriors():
    rng = np.random.default_rng(3)
    n = np.array([4, 6, 9, 12, 5])
    mean = np.array([0.2, 0.5, 0.45, 0.1, 0.6])
    var = np.array([1.0, 0.6, 1.4, 0.8, 2.0])
    draws = mean + rng.standard_t(n - 1, (400_000, 5)) * np.sqrt(var / n)
    sampled = np.bincount(draws.argmax(axis=1), minlength=5) / len(draws)
    assert np.allclose(probability_best(n, mean, var), sampled, atol=0.01)


# ---------------------------------------------------------------- minimum-risk

def test_minimum_risk_falls_back_to_round_robin_below_four_tests():
    mr = MinimumRisk()
    pick = mr.choose([4, 3, 4], [9.0, 0.0, 1.0], [1.0, 1.0, 1.0],
                     rng=np.random.default_rng(0), remaining=5)
    assert pick == 1


def test_minimum_risk_tests_only_a_known_best_candidate():
    """Thesis 4.3.4: if P_i = 1 for the best, only the best is tested further."""
    mr = MinimumRisk()
    rng = np.random.default_rng(0)
    n = np.array([6, 6, 6, 6])
    mean = np.array([0.0, 8.0, 0.5, -1.0])
    var = np.ones(4)
    for _ in range(5):
        i = mr.choose(n, mean, var, rng=rng, remaining=5)
        assert i == 1
        n[i] += 1


def _risk_after_pairwise(n, mean, var):
    """Eq 4.19 term by term: P_i for every (tested j, other i) pair, O(m^2 G)."""
    from engine.statistics import guidance as g
    n = np.maximum(np.asarray(n), 4)
    mean, var = np.asarray(mean, float), np.asarray(var, float)
    grid, se, dof, _cdf, log_cdf, weights, others = g._best_terms(n, mean, var)
    s2 = se**2 * n
    cdf_next = g._cdf_on_grid(grid, mean, np.sqrt(s2 / (n + 1)), dof + 1)
    log_next = g._log_cdf(cdf_next)
    loss, loss_next = g.expected_loss(n, s2), g.expected_loss(n + 1, s2)
    m = len(n)
    risk = np.empty(m)
    for j in range(m):
        num = den = 0.0
        for i in range(m):
            if i == j:
                p = float((g._grid_weights(cdf_next[j]) * others[j]).sum())
                num, den = num + p * loss_next[j], den + p
            else:
                # candidate i's leave-one-out product, with j's c.d.f. after its test
                prod = np.exp(log_cdf.sum(0) - log_cdf[i] - log_cdf[j] + log_next[j])
                p = float((weights[i] * prod).sum())
                num, den = num + p * loss[i], den + p
        risk[j] = num / den
    return risk


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_minimum_risk_look_ahead_is_eq_4_19_pair_by_pair(seed):
    """The O(m G) look-ahead folds the i axis into the grid; it is the same sum as
    the pair-by-pair risk, and picks the same candidate."""
    n, mean, var = _pool(np.random.default_rng(seed), 30, low=4, high=20)
    mean = 0.1 * mean  # contenders that overlap, so many P_i matter
    fast = MinimumRisk.risk_after(n, mean, var)
    slow = _risk_after_pairwise(n, mean, var)
    assert np.allclose(fast, slow, rtol=1e-9, atol=0)
    assert int(np.argmin(fast)) == int(np.argmin(slow))


def test_minimum_risk_decides_over_200_candidates_the_same_way_twice():
    # Its speed (about 1 ms per decision) is bench/selection.py's to measure: a timed
    # assertion here would fail on a loaded machine, not on slow code.
    n, mean, var = _pool(np.random.default_rng(0), 200, low=4, high=30)
    picks = [MinimumRisk().choose(n, mean, var, rng=np.random.default_rng(1), remaining=10)
             for _ in range(2)]
    assert picks[0] == picks[1] and 0 <= int(picks[0]) < 200


def test_contenders_are_the_highest_upper_bounds_in_stage_order():
    """xbar + t_{0.999} s/sqrt(n): a wide candidate below the leaders can be a contender,
    a narrow one just as far below is not; ties go to the lower index."""
    n = np.array([20, 20, 4, 20, 20, 20])
    mean = np.array([1.0, 0.0, 0.0, 0.0, 0.9, 1.0])
    var = np.array([1.0, 1.0, 4.0, 1.0, 1.0, 1.0])
    assert contenders(n, mean, var, 3).tolist() == [0, 2, 5]
    assert contenders(n, mean, var, 4).tolist() == [0, 2, 4, 5]
    assert contenders(n, mean, var, 5).tolist() == [0, 1, 2, 4, 5]


def test_minimum_risk_in_a_large_pool_decides_over_its_contenders():
    """Above ``contenders`` candidates, the pick is Eq 4.19's over the contenders alone
    (the others' c.d.f. taken as 1), mapped back to the pool; at or below it, over all."""
    n, mean, var = _pool(np.random.default_rng(3), 300, low=4, high=30)
    mean = 0.2 * mean
    mr = MinimumRisk()
    assert mr.contenders == 128
    top = contenders(n, mean, var, 128)
    pick = mr.choose(n, mean, var, rng=np.random.default_rng(0), remaining=10)
    assert pick == top[int(np.argmin(MinimumRisk.risk_after(n[top], mean[top], var[top])))]
    small = top[:100]
    assert mr.choose(n[small], mean[small], var[small], rng=np.random.default_rng(0),
                     remaining=10) == int(np.argmin(MinimumRisk.risk_after(
                         n[small], mean[small], var[small])))
    mr.contenders = None
    assert mr.choose(n, mean, var, rng=np.random.default_rng(0), remaining=10) == \
        int(np.argmin(MinimumRisk.risk_after(n, mean, var)))


def test_minimum_risk_never_tests_a_candidate_far_below_a_large_pool():
    """A candidate whose upper bound is below 128 others' is not tested, however wide."""
    n, mean, var = _pool(np.random.default_rng(4), 400, low=6, high=12)
    mean = 0.1 * mean
    n[7], mean[7], var[7] = 6, -50.0, 2.0
    picks = MinimumRisk().choose_many(np.stack([n, n]), np.stack([mean, mean]),
                                      np.stack([var, var]), rng=np.random.default_rng(0),
                                      remaining=10)
    assert picks.tolist()[0] == picks.tolist()[1] != 7
    assert picks[0] in contenders(n, mean, var, 128)


# ---------------------------------------------------------------- goodness, screening

def test_goodness_selects_the_highest_sample_mean_among_the_tested():
    assert goodness([3, 0, 5], [1.0, 9.0, 2.0], [1, np.nan, 1]) == 2
    with pytest.raises(ValueError):
        goodness([0, 0], [0.0, 0.0], [np.nan, np.nan])


def test_screening_selects_by_posterior_mean_not_a_lucky_single_test():
    s = Screening(prior=(0.0, 1.0, 1.0))
    # one test at 2.2 -> posterior 1.1; twenty tests at 1.8 -> posterior 1.71
    assert s.select([1, 20], [2.2, 1.8], [np.nan, 1.0]) == 1
    assert goodness([1, 20], [2.2, 1.8], [np.nan, 1.0]) == 0


def test_screening_opens_a_new_candidate_when_the_tested_ones_look_poor():
    s = Screening(prior=(0.0, 1.0, 1.0))
    n = np.array([3, 3, 0, 0])
    mean = np.array([-1.5, -2.0, 0.0, 0.0])
    assert s.choose(n, mean, np.ones(4), rng=np.random.default_rng(0), remaining=50) == 2


def test_posterior_goodness_does_not_crown_a_lucky_newcomer():
    from engine.statistics.guidance import posterior_goodness

    n = np.array([15, 15, 15, 1])
    mean = np.array([0.070, 0.066, 0.060, 0.075])
    var = np.array([4e-4, 4e-4, 4e-4, np.nan])
    assert posterior_goodness(n, mean, var) == 0
    # with equal test counts it is the highest sample mean
    assert posterior_goodness(np.array([9, 9, 9]), mean[:3], var[:3]) == 0
    assert posterior_goodness(np.array([9, 9, 9]), mean[[2, 1, 0]], var[:3]) == 2


def test_the_t_table_fills_its_rows_as_look_ups_need_them():
    """_t_cdf's table is filled up to the highest dof asked for (guidance.py): a look-up
    gives the same value before and after more rows are filled, and matches scipy's
    c.d.f. to the table's interpolation error (the normal one above dof 120)."""
    from scipy import special

    from engine.statistics import guidance

    z = np.array([[-2.5, -0.3, 0.0, 0.7, 3.1]] * 2)
    dof = np.array([[3], [12]])
    first = guidance._t_cdf(z, dof)
    wide = guidance._t_cdf(z, np.array([[200], [200]]))
    assert guidance._T_ROWS[1] == guidance._T_DOF_MAX + 1
    assert np.array_equal(guidance._t_cdf(z, dof), first)
    assert np.allclose(first, special.stdtr(dof, z), atol=2e-5)
    assert np.allclose(wide, special.ndtr(z), atol=2e-5)
