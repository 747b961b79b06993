"""Monte Carlo simulation: allocation, designs, replay, the honest estimate, successive halving."""

from __future__ import annotations

import json
from itertools import pairwise

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from engine.cli import main
from engine.statistics.guidance import RoundRobin
from engine.statistics.planning import StageSpec
from engine.statistics.simulation import (
    RecordedPool,
    SyntheticPool,
    paired_statistics,
    round_robin_allocation,
    simulate,
    successive_halving_plan,
)
from knowledge_base.errors import UsageError

TWO_STAGE = [StageSpec("stage 1", "round-robin", 60, 60), StageSpec("stage 2", "round-robin", 40, 8)]


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), m=st.integers(1, 12), tests=st.integers(0, 40))
def test_round_robin_allocation_equals_stepping_round_robin(seed, m, tests):
    n = np.random.default_rng(seed).integers(0, 6, (3, m))
    stepped = n.copy()
    rr = RoundRobin()
    for _ in range(tests):
        i = rr.choose_many(stepped, stepped * 0.0, stepped * 0.0, rng=None, remaining=1)
        stepped[np.arange(3), i] += 1
    assert (round_robin_allocation(n, tests) == stepped).all()


def test_simulation_is_deterministic_given_a_seed():
    plan = [StageSpec("stage 1", "round-robin", 40, 20), StageSpec("stage 2", "minimum-risk", 40, 5)]
    a = simulate(plan, replications=300, seed=7)
    b = simulate(plan, replications=300, seed=7)
    c = simulate(plan, replications=300, seed=8)
    assert np.array_equal(a.selected_mu, b.selected_mu)
    assert not np.array_equal(a.selected_mu, c.selected_mu)
    assert a.tests == 80 and a.replications == 300


def test_chunks_do_not_change_the_answer_statistically():
    one = simulate(TWO_STAGE, replications=3000, seed=1, chunk=3000)
    many = simulate(TWO_STAGE, replications=3000, seed=2, chunk=700)
    assert abs(one.mean - many.mean) < 3 * np.hypot(one.stderr, many.stderr)


def test_the_winners_sample_mean_is_biased_and_the_shrunk_estimate_is_not():
    res = simulate(TWO_STAGE, replications=4000, seed=3)
    bias_naive = res.selected_mean - res.selected_mu
    bias_shrunk = res.selected_shrunk - res.selected_mu
    se = bias_shrunk.std() / np.sqrt(res.replications)
    assert bias_naive.mean() > 0.2
    assert abs(bias_shrunk.mean()) < 3 * se + 0.01


def test_per_candidate_sigma_and_image_effects_lower_performance():
    base = simulate(TWO_STAGE, replications=3000, seed=4)
    noisy = simulate(TWO_STAGE, SyntheticPool(sigma_cv=0.5, image_sd=1.0), replications=3000,
                     seed=4)
    assert noisy.mean < base.mean - 3 * np.hypot(base.stderr, noisy.stderr)


def test_paired_statistics_remove_a_shared_image_effect():
    effect = np.array([5.0, -3.0, 1.0, 0.5])
    mu = np.array([1.0, 2.0, 0.0])
    values = (mu[:, None] + effect[None, :])[None]      # noise-free, one replication
    n = np.array([[4, 4, 4]])
    mean, var = paired_statistics(values, n)
    assert np.allclose(mean - mean.mean(), mu - mu.mean())
    assert np.allclose(var, 0.0, atol=1e-12)


def test_blocked_design_beats_random_images_when_images_differ_a_lot():
    pool = SyntheticPool(image_sd=2.0)
    plan = [StageSpec("stage 1", "round-robin", 60, 30), StageSpec("stage 2", "minimum-risk", 40, 6)]
    random = simulate(plan, pool, replications=600, seed=5, design="random")
    blocked = simulate(plan, pool, replications=600, seed=5, design="blocked")
    assert blocked.mean > random.mean + 3 * np.hypot(random.stderr, blocked.stderr)


def test_replay_draws_recorded_qualities_and_finds_a_clear_winner():
    rng = np.random.default_rng(6)
    recorded = {f"C{i}": rng.normal(0.02, 0.004, 30) for i in range(20)}
    recorded["C7"] = rng.normal(0.05, 0.004, 30)
    pool = RecordedPool.from_mapping(recorded)
    plan = [StageSpec("stage 1", "round-robin", 40, 20), StageSpec("stage 2", "minimum-risk", 40, 4)]
    res = simulate(plan, pool, replications=300, seed=6)
    best = pool.population_means.max()
    assert np.mean(np.isclose(res.selected_mu, best)) > 0.95
    with pytest.raises(UsageError):
        RecordedPool.from_mapping({"only": [1.0, 2.0]})


def test_replay_cannot_deal_more_candidates_than_were_recorded():
    pool = RecordedPool.from_mapping({i: [float(i), float(i) + 0.1] for i in range(5)})
    res = simulate([StageSpec("stage 1", "round-robin", 20, 50)], pool, replications=50, seed=0)
    assert set(np.round(res.selected_mu, 6)) <= {round(i + 0.05, 6) for i in range(5)}


@pytest.mark.parametrize("eta", [2, 3, 4])
def test_successive_halving_plans_spend_the_budget_and_shrink_by_eta(eta):
    plan = successive_halving_plan(200, eta, 60)
    assert sum(s.tests for s in plan) == 200
    assert all(b.n == a.n // eta for a, b in pairwise(plan))
    assert successive_halving_plan(50, eta, 60) is None


def test_screening_beats_single_stage_round_robin():
    single = simulate([StageSpec("stage 1", "round-robin", 100, 50)], replications=800, seed=9)
    ours = simulate([StageSpec("stage 1", "screening", 100, 100)], replications=800, seed=9,
                    prior=(0.0, 1.0, 1.0))
    assert ours.mean > single.mean + 3 * np.hypot(single.stderr, ours.stderr)


def test_teacher_simulate_prints_a_figure(capsys):
    assert main(["simulate", "--figures", "4.2", "--reps", "40"]) == 0
    out = capsys.readouterr().out
    assert "Fig 4.2" in out and "binary search" in out


def test_teacher_simulate_replays_a_mapping(tmp_path, capsys):
    rng = np.random.default_rng(1)
    path = tmp_path / "recorded.json"
    path.write_text(json.dumps({f"C{i}": list(rng.normal(i * 0.01, 0.01, 12)) for i in range(8)}))
    assert main(["simulate", "--replay", str(path), "--deadlines", "40", "--reps", "20"]) == 0
    assert "Table 6.4 counterpart" in capsys.readouterr().out


def test_teacher_simulate_rejects_unknown_figures(capsys):
    assert main(["simulate", "--figures", "9.9"]) == 2
    assert "unknown 9.9" in capsys.readouterr().err
