"""Planning: the upper bound, the analytic values against Monte Carlo, the searches, the presample."""

from __future__ import annotations

from itertools import pairwise

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from engine.statistics import planning
from engine.statistics.planning import StageSpec
from engine.statistics.simulation import simulate
from knowledge_base.errors import UsageError


def test_expected_upper_bound_is_the_mean_of_the_best_of_T_normals():
    assert planning.upper_bound_expectation(100) == pytest.approx(2.5076, abs=2e-4)
    rng = np.random.default_rng(0)
    draws = rng.standard_normal((20_000, 30)).max(axis=1)
    se = draws.std() / np.sqrt(draws.size)
    assert abs(planning.expected_max_normal(30) - draws.mean()) < 3 * se
    # Eq 4.7 scales with f_mu
    assert planning.upper_bound_expectation(100, mu0=1.0, sigma0_sq=4.0) == pytest.approx(
        1.0 + 2 * 2.5076, abs=1e-3)


def test_upper_bound_density_integrates_to_one():
    x = np.linspace(-4, 8, 4001)
    f = planning.upper_bound_pdf(x, 100)
    assert np.sum(f) * (x[1] - x[0]) == pytest.approx(1.0, abs=1e-4)


@pytest.mark.parametrize("n", [4, 10, 25, 50])
def test_single_stage_round_robin_analysis_agrees_with_monte_carlo(n):
    T = 100  # n divides T: every candidate gets T/n tests, as Eq 4.11 assumes
    res = simulate([StageSpec("stage 1", "round-robin", T, n)], replications=4000, seed=n)
    assert abs(res.mean - planning.single_stage_rr_value(T, n)) < 3 * res.stderr


@pytest.mark.parametrize("T, t1, n1, t2, n2", [(500, 250, 250, 250, 25), (200, 120, 60, 80, 8)])
def test_two_stage_round_robin_analysis_agrees_with_monte_carlo(T, t1, n1, t2, n2):
    plan = [StageSpec("stage 1", "round-robin", t1, n1), StageSpec("stage 2", "round-robin", t2, n2)]
    res = simulate(plan, replications=4000, seed=T)
    exact = planning.multistage_rr_value(T, [t1 / T, t2 / T], [n1, n2])       # Eq 4.13
    approx = planning.two_stage_rr_value(T, t1 / T, n1, n2)                   # Eq 4.14
    assert abs(res.mean - exact) < 3 * res.stderr
    assert abs(approx - exact) < 0.03 * exact


@pytest.mark.parametrize("T, r, n1, n2, tau", [(500, 0.5, 250, 25, 1.0), (200, 0.6, 60, 8, 0.7),
                                             (460, 0.75, 345, 14, 2.0), (100, 0.75, 75, 1, 1.0)])
def test_cells_valuation_agrees_with_eq_4_14_where_its_grid_resolves_the_tests(T, r, n1, n2, tau):
    fine = planning.two_stage_rr_value(T, r, n1, n2, sigma_sq=tau**2, points=241)
    assert planning.two_stage_rr_cells(T, r, n1, n2, sigma_sq=tau**2) == pytest.approx(
        fine, abs=0.01)
    assert planning.two_stage_rr_cells(T, r, n1, n2, mu0=2.0, sigma0_sq=4.0,
                                       sigma_sq=4 * tau**2) == pytest.approx(
        2.0 + 2.0 * planning.two_stage_rr_cells(T, r, n1, n2, sigma_sq=tau**2))


@pytest.mark.parametrize("T, r, n1, n2, tau", [(720, 0.5, 338, 97, 0.05), (1881, 0.1, 23, 15, 0.036),
                                             (172, 0.75, 129, 2, 0.2)])
def test_cells_valuation_keeps_its_mass_when_the_tests_are_precise(T, r, n1, n2, tau):
    # sd of stage 2 far below the mu grid's step: Eq 4.14's point density on its x grid is
    # no density there, and its 61-point value can be far above the best of the n1
    value = planning.two_stage_rr_cells(T, r, n1, n2, sigma_sq=tau**2)
    assert value <= planning.upper_bound_expectation(n1) + 0.02
    exact = planning.multistage_rr_value(T, [r, 1 - r], [n1, n2], sigma_sq=tau**2,
                                         points=241)                            # Eq 4.13
    assert value == pytest.approx(exact, abs=0.02)


def test_multistage_value_with_one_stage_is_eq_4_11():
    assert planning.multistage_rr_value(100, [1.0], [20]) == pytest.approx(
        planning.single_stage_rr_value(100, 20), abs=2e-3)


@pytest.mark.parametrize("T", [10, 50, 100, 300])
def test_binary_search_finds_the_exhaustive_best_n(T):
    values = [planning.single_stage_rr_value(T, n) for n in range(1, T + 1)]
    assert planning.best_single_stage(T) == 1 + int(np.argmax(values))


@settings(max_examples=60, deadline=None)
@given(lo=st.integers(-50, 50), width=st.integers(0, 200), peak=st.floats(0, 1),
       left=st.floats(0.01, 5), right=st.floats(0.01, 5))
def test_binary_search_matches_a_grid_on_unimodal_functions(lo, width, peak, left, right):
    hi = lo + width
    top = lo + peak * width

    def f(k: int) -> float:  # strictly unimodal, with different slopes either side
        return -(top - k) * left if k <= top else -(k - top) * right

    grid = max(range(lo, hi + 1), key=lambda k: (f(k), -k))
    assert planning.binary_search_max(f, lo, hi) == grid


def test_two_stage_search_with_fixed_r_matches_an_exhaustive_grid():
    T, r = 40, 0.5
    _, n1, n2 = planning.best_two_stage(T, r=r)
    grid = max(((a, b) for a in range(2, int(r * T) + 1) for b in range(1, a)
                if b <= (1 - r) * T),
               key=lambda ab: planning.two_stage_rr_cells(T, r, *ab))
    found = planning.two_stage_rr_cells(T, r, n1, n2)  # the search's valuation
    assert found == pytest.approx(planning.two_stage_rr_cells(T, r, *grid), abs=1e-9)


def test_two_stage_plan_for_the_thesis_setting():
    r, n1, n2 = planning.best_two_stage(100)
    assert r == pytest.approx(0.75)  # fig 4.4: r = 0.75 appears best
    assert planning.two_stage_rr_value(100, r, n1, n2) > planning.single_stage_rr_value(
        100, planning.best_single_stage(100))


def test_presample_is_about_a_tenth_with_four_tests_each():
    spec = planning.presample_plan(400)
    assert spec == StageSpec("presample", "round-robin", 40, 10)
    with pytest.raises(UsageError, match="at least 60 tests"):
        planning.presample_plan(50)
    assert planning.presample_plan(60).n == 2


def test_presample_estimates_recover_the_pool():
    rng = np.random.default_rng(0)
    mu = 2.0 + 0.5 * rng.standard_normal(4000)
    tests = mu[:, None] + 0.3 * rng.standard_normal((4000, 4))
    mu0, s0, mv = planning.presample_estimates(tests.mean(axis=1), tests.var(axis=1, ddof=1))
    assert mu0 == pytest.approx(2.0, abs=0.03)
    assert s0 == pytest.approx(0.25, rel=0.1)
    assert mv == pytest.approx(0.09, rel=0.05)


def test_shrunk_estimate_pulls_toward_mu0_less_with_more_tests():
    one = planning.shrunk_estimate(3.0, 1, mu0=0.0, sigma0_sq=1.0, var=1.0)
    many = planning.shrunk_estimate(3.0, 100, mu0=0.0, sigma0_sq=1.0, var=1.0)
    assert one == pytest.approx(1.5)
    assert 2.9 < many < 3.0
    assert planning.shrunk_estimate(3.0, 0, mu0=0.5, sigma0_sq=1.0, var=1.0) == 0.5


@pytest.mark.parametrize("stages", [1, 2, 3])
def test_plan_stages_spends_the_budget_and_ends_with_the_strategy(stages):
    specs = planning.plan_stages(120, mu0=0.0, sigma0_sq=1.0, mean_var=1.0,
                                 strategy="greedy", stages=stages)
    assert len(specs) == stages
    assert sum(s.tests for s in specs) == 120
    assert specs[-1].guidance == "greedy"
    assert all(a.n > b.n for a, b in pairwise(specs))


def test_plan_stages_rejects_unknown_strategies():
    with pytest.raises(UsageError, match="round-robin"):
        planning.plan_stages(100, mu0=0, sigma0_sq=1, mean_var=1, strategy="nope")


def test_screening_gets_one_open_stage():
    specs = planning.plan_stages(90, mu0=0, sigma0_sq=1, mean_var=1, strategy="screening")
    assert specs == [StageSpec("stage 1", "screening", 90, 90)]
