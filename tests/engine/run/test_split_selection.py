"""The planner off (a fixed stage-1 share, thesis ch. 6's f = 0.5) and the selection rules."""

from __future__ import annotations

import numpy as np
import pytest

from engine.run.tuning import TuneConfig, Tuner
from engine.statistics import planning
from engine.statistics.guidance import SELECTIONS, get_selection, probability_best
from knowledge_base.errors import UsageError


def test_a_fixed_split_gives_stage_1_that_share_of_the_tests():
    specs = planning.plan_stages(300, mu0=0.1, sigma0_sq=1e-4, mean_var=4e-4, split=0.5)
    assert [s.tests for s in specs] == [150, 150]
    assert specs[0].guidance == "round-robin" and specs[1].guidance == "minimum-risk"
    _, n1, n2 = planning.best_two_stage(300, sigma0_sq=1e-4, sigma_sq=4e-4, r=0.5)
    assert (specs[0].n, specs[1].n) == (n1, n2)
    planned = planning.plan_stages(300, mu0=0.1, sigma0_sq=1e-4, mean_var=4e-4)
    assert planned[0].tests != 150  # the planner's own r differs from 0.5 here


@pytest.mark.parametrize("kw, words", [
    ({"split": 1.5}, "between 0 and 1"),
    ({"split": 0.5, "stages": 3}, "--stages 2"),
    ({"selection": "best"}, "unknown selection rule 'best'"),
])
def test_bad_split_or_selection_is_refused(kw, words):
    with pytest.raises(UsageError, match=words):
        TuneConfig(**kw).check()


def test_selection_rules_differ_where_they_should():
    n = np.array([15, 15, 15, 1])
    mean = np.array([0.070, 0.066, 0.060, 0.075])
    var = np.array([4e-4, 4e-4, 4e-4, np.nan])
    assert get_selection("mean")(n, mean, var) == 3            # the lucky newcomer
    assert get_selection("expected")(n, mean, var) == 0        # shrunk towards the pool
    p = probability_best(n, mean, var)
    assert get_selection("p-best")(n, mean, var) == int(np.argmax(p))
    with pytest.raises(UsageError, match="known: expected, mean, p-best"):
        get_selection("nope")


@pytest.mark.parametrize("name", sorted(SELECTIONS))
def test_a_run_selects_by_its_rule(analytic, store, name):
    t = Tuner(TuneConfig(budget=150, seed=2, split=0.5, selection=name), analytic, store)
    out = t.run()
    assert [s.tests for s in t.plan] == [sum(s.tests for s in t.plan) // 2,
                                         sum(s.tests for s in t.plan) - sum(
                                             s.tests for s in t.plan) // 2]
    alive = [c for c in t.engine.candidates(alive=True) if c["n"] > 0]
    mean, var = t.engine.pool_statistics(alive)
    n = np.array([c["n"] for c in alive])
    assert out.selected == alive[SELECTIONS[name](n, mean, var)]["cid"]
    assert store.run(out.run).config["selection"] == name


def test_plan_noise_residual_plans_with_the_blocked_scores_noise(analytic, store):
    raw = Tuner(TuneConfig(budget=200, seed=4, plan_noise="raw"), analytic, store)
    raw.run()
    res = Tuner(TuneConfig(budget=200, seed=4), analytic, store)  # the default
    out = res.run()
    assert store.run(out.run).config["plan_noise"] == "residual"
    # the same presample, planned with a smaller noise: at least as many stage-1 candidates
    assert res.plan[0].n >= raw.plan[0].n
    with pytest.raises(UsageError, match="--plan-noise 'loud'"):
        TuneConfig(plan_noise="loud").check()


def test_a_run_stored_before_plan_noise_resumes_with_the_raw_noise():
    """Runs stored before --plan-noise planned with the raw noise; a resume keeps that."""
    assert TuneConfig.from_stored({"budget": 60, "seed": 1}).plan_noise == "raw"
    assert TuneConfig.from_stored({"budget": 60, "plan_noise": "residual"}).plan_noise == \
        "residual"
    assert TuneConfig().plan_noise == "residual"
