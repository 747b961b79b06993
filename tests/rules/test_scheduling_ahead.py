"""rules/scheduling.py's tests decided ahead (decide_test_ahead): while a stage's last tests
run, its free slots go to the next stage's first tests, and the stage still closes on its
own results only.  Real in-process runs of the analytic problem at a width of 16 (the
tests come back in test order, as K workers would hand them back)."""

from __future__ import annotations

import pytest

from engine.algorithms.analytic import AnalyticEvaluator
from engine.algorithms.registry import stereo_space
from engine.run.tuning import TuneConfig, Tuner
from engine.runners.executors import InlineRunner
from knowledge_base.store import Store


def _run(tmp_path, width: int, budget: int = 256, seed: int = 0):
    ev = AnalyticEvaluator(stereo_space(), noise=0.15)
    store = Store.open(tmp_path / f"ahead-{width}.db")
    out = Tuner(TuneConfig(budget=budget, seed=seed, width=width), ev, store,
                runner=InlineRunner(ev)).run()
    return store, out


@pytest.fixture(scope="module")
def wide(tmp_path_factory):
    store, out = _run(tmp_path_factory.mktemp("ahead"), 16)
    yield store, out
    store.close()


def test_the_presample_s_free_slots_get_one_more_test_of_each_presampled_candidate(wide):
    store, out = wide
    stages = store.stages(out.run)  # idx, name, guidance, tests, n, opened
    results = store.results(out.run)
    presample, opened = stages[0][3], stages[1][5]
    presampled = {r.cid for r in results if r.seq <= presample}
    ahead = [r for r in results if presample < r.seq <= opened]
    assert 0 < len(ahead) <= len(presampled)
    assert {r.cid for r in ahead} <= presampled
    assert len({r.cid for r in ahead}) == len(ahead)  # one more test each, no more
    assert all(r.stage == 1 for r in ahead)  # the stage they were decided for
    assert all(r.stage == 0 for r in results if r.seq <= presample)
    assert store.firings(out.run, rule_prefix="decide_test_ahead")


def test_the_presample_closes_on_its_own_results_while_the_tests_ahead_run(wide):
    store, out = wide
    stages = store.stages(out.run)
    presample, opened = stages[0][3], stages[1][5]
    close = store.firings(out.run, rule_prefix="carry_out_advance")[0]
    # The close (and the plan made at it) came when the presample's own tests were back,
    # and before any test decided ahead was: the plan is for the budget left after them.
    assert close.tests == opened > presample
    plan = [n for f in store.firings(out.run, rule_prefix="carry_out_advance")
            for n in [f.note] if n and "tests left to plan" in n]
    assert plan and f"{out.tests - opened} tests left to plan" in plan[0]


def test_the_budget_is_spent_exactly_and_each_stage_s_share_holds(wide):
    store, out = wide
    stages = store.stages(out.run)
    results = store.results(out.run)
    assert out.tests == len(results) == 256
    assert [r.seq for r in results] == list(range(1, 257))
    # every stage's tests: those decided ahead for it, then its own share
    start = 0
    for idx, _name, _guidance, tests, _n, opened in stages:
        end = opened + tests if idx < len(stages) - 1 else out.tests
        mine = [r.seq for r in results if r.stage == idx]
        assert mine == list(range(start + 1, end + 1))
        start = end


def test_with_one_slot_nothing_is_decided_ahead(tmp_path):
    store, out = _run(tmp_path, 1, budget=120)
    try:
        assert not store.firings(out.run, rule_prefix="decide_test_ahead")
        stages = store.stages(out.run)
        assert stages[1][5] == stages[0][3]  # stage 1 opens where the presample's share ends
    finally:
        store.close()
