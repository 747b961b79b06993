"""rules/scheduling.py on working memory built by hand: the test decision (as many tests
as free slots, numbered, each a ``chosen`` event), the stage cut (the planner's next stage,
the top n by score kept, the rest dropped in rank order) and the selection at the deadline."""

from __future__ import annotations

import numpy as np
import pytest

from engine.algorithms.analytic import AnalyticEvaluator
from engine.algorithms.registry import stereo_space
from engine.inference.loader import engine_class
from engine.run.planner import StagePlanner
from engine.run.tuning import TuneConfig
from engine.runners.executors import InlineRunner
from engine.statistics.blocked import BlockedScores
from engine.statistics.guidance import get_guidance, get_selection
from engine.statistics.planning import StageSpec
from knowledge_base.facts import Action, Deadline, Policy, Pool, Selected, Stage
from knowledge_base.host import Services

IMAGES = ["a", "b", "c", "d", "e", "f"]
# Scheduling and evaluation only: no generation, no neighbourhoods, no domain advice.
OTHERS = ["domain", "generation", "neighbourhoods", "turns", "well_tested"]
TEXTS = ["1.0-2.0-5.0", "2.0-2.0-5.0", "3.0-2.0-5.0", "4.0-2.0-5.0"]


@pytest.fixture(scope="module")
def cls():
    return engine_class(exclude=OTHERS)[0]


def engine(cls, *, budget=40, used=0, free=2, stage_tests=8, last=False, stages=1):
    space = stereo_space()
    events: list = []
    scores = BlockedScores(IMAGES)
    config = TuneConfig(budget=budget, stages=stages)
    presample = StageSpec("presample", "round-robin", stage_tests, len(TEXTS))
    planner = StagePlanner(config, presample, scores=scores, clock=lambda: 0.0, test_seconds=[], width=free)
    eng = cls()
    eng.use(Services(space=space, rng=np.random.default_rng(0), images=IMAGES,
                     tests=InlineRunner(AnalyticEvaluator(space)), scores=scores,
                     guidance_for=get_guidance, goodness=get_selection("expected"),
                     on_event=lambda kind, data: events.append((kind, data)),
                     plan_stage=planner.after))
    eng.reset()
    eng.assert_fact(Policy(delta=0.25, gamma=0.8, radius=1.5))
    eng.assert_fact(Pool(size=0, barren=0))
    for text in TEXTS:
        eng.add_candidate(space.parse(text), origin="seed")
    eng.assert_fact(Deadline(budget=budget, used=used, unit="tests", issued=used,
                             width=free, free=free))
    eng.assert_fact(Stage(index=0, name="presample", guidance="round-robin",
                          tests=stage_tests, n=len(TEXTS), start_pool=len(TEXTS), last=last))
    return eng, events, planner


def _tested(eng, qualities: dict[int, list[float]]) -> None:
    """Give each candidate results on the first images, as folded tests would."""
    for cid, qs in qualities.items():
        for image, q in zip(IMAGES, qs):
            eng.scores.add(cid, image, q)
        n, mean = len(qs), float(np.mean(qs))
        var = float(np.var(qs, ddof=1)) if n > 1 else float("nan")
        eng.change(eng.candidate(cid), n=n, mean=mean, m2=var * (n - 1) if n > 1 else 0.0,
                   var=var)


def test_one_firing_decides_a_test_per_free_slot(cls):
    eng, events, _ = engine(cls, free=3)
    eng.run()
    actions = sorted(eng.all_facts(Action), key=lambda a: a["seq"])
    assert [a["seq"] for a in actions] == [1, 2, 3] and eng.tests_issued == 3
    assert len({a["cid"] for a in actions}) == 3  # round-robin spreads them
    chosen = [d for kind, d in events if kind == "event" and d["kind"] == "chosen"]
    assert [d["cid"] for d in chosen] == [a["cid"] for a in actions]
    assert {d["rule"] for d in chosen} == {"decide_test"} and chosen[0]["stage"] == 0
    assert eng.tests.pending() == 3  # run_test handed each to the runner


def test_no_test_is_decided_without_a_free_slot(cls):
    eng, _, _ = engine(cls, free=0)
    eng.run()
    assert eng.tests_issued == 0 and not list(eng.all_facts(Action))


SCORES = {1: [0.2, 0.3], 2: [0.8, 0.9], 3: [0.5, 0.6], 4: [0.1, 0.2]}
BY_SCORE = [2, 3, 1, 4]


def _spent(eng, issued: int) -> None:
    """``issued`` tests decided and folded already (the host's count and the Deadline's)."""
    eng.tests_issued = issued
    eng.sync_deadline()


def test_after_the_presample_the_planner_plans_the_rest(cls):
    eng, events, planner = engine(cls, used=8, stage_tests=8, stages=2)
    _tested(eng, SCORES)
    _spent(eng, 8)
    eng.run()
    stage = eng.one_fact(Stage)
    first = planner.plan[0]
    assert len(planner.plan) == 2 and sum(s.tests for s in planner.plan) == 40 - 8
    assert (stage["index"], stage["name"], stage["n"], stage["tests"], stage["opened"]) == (
        1, first.name, first.n, first.tests, 8)
    notes = [d["text"] for kind, d in events if kind == "note"]
    assert any(n.startswith("presample estimates") for n in notes)  # the planner's sentence


def test_a_spent_stage_is_cut_to_the_planned_n_by_score(cls):
    eng, events, planner = engine(cls, used=8, stage_tests=8, stages=2)
    _tested(eng, SCORES)
    planner.after(0, eng.candidates(alive=True), 8)  # the plan the presample cut made
    first, second = planner.plan
    assert second.n < len(TEXTS)
    eng.retract(eng.one_fact(Stage))
    eng.assert_fact(Stage(index=1, name=first.name, guidance=first.guidance,
                          tests=first.tests, n=first.n, start_pool=len(TEXTS), opened=8))
    _spent(eng, 8 + first.tests)
    eng.run()
    stage = eng.one_fact(Stage)
    assert (stage["index"], stage["n"], stage["last"], stage["opened"]) == (
        2, second.n, True, 8 + first.tests)
    assert [c["cid"] for c in eng.candidates(alive=True)] == sorted(BY_SCORE[:second.n])
    dropped = [d["cid"] for kind, d in events if kind == "event" and d["kind"] == "dropped"]
    assert dropped == BY_SCORE[second.n:]  # in rank order: the report's fates read that


def test_at_the_deadline_the_best_by_the_goodness_is_selected(cls):
    eng, events, _ = engine(cls, budget=12, used=12, stage_tests=12, last=True)
    _tested(eng, {1: [0.2, 0.3, 0.2], 2: [0.8, 0.9, 0.85], 3: [0.5, 0.6, 0.5], 4: [0.1] * 3})
    eng.run()
    sel = eng.one_fact(Selected)
    assert sel is not None and sel["cid"] == 2 and not eng.running
    assert [(d["kind"], d["cid"]) for kind, d in events
            if kind == "event" and d["kind"] == "selected"] == [("selected", 2)]
    assert eng.one_fact(Deadline)["used"] == 12 and eng.tests_issued == 0


def _fired(eng) -> list[str]:
    return [f.rule for f in eng.firings]


def test_a_stage_without_candidates_closes_and_one_with_candidates_does_not(cls):
    """decide_test_no_candidates: with no alive candidate the stage is cut to the tests it
    spent; the last one leaving the pool mid-stage wakes the rule, and while any is alive
    it stays quiet whatever the Deadline does."""
    eng, _, _ = engine(cls, free=1)
    eng.change(eng.one_fact(Pool), barren=3)   # no generation asked for
    _spent(eng, 3)
    eng.run(steps=1)
    assert _fired(eng) == ["decide_test"]      # ranked below decide_test_no_candidates
    for c in eng.candidates(alive=True):
        eng.retire(c, "gone")
    eng.sync_deadline(free=1)
    eng.run(steps=2)
    assert _fired(eng)[1:] == ["run_test", "decide_test_no_candidates"]
    assert eng.one_fact(Stage)["tests"] == 4 and eng.tests_issued == 4


@pytest.mark.parametrize("barren, rule", [(0, "decide_test_all_images_seen"),
                                          (3, "decide_test_all_images_seen_barren")])
def test_a_stage_whose_candidates_have_seen_every_image(cls, barren, rule):
    """Every alive candidate exhausted: the stage asks for one more candidate while
    generation is fruitful, and closes when it is barren; one candidate with images left
    keeps both rules quiet."""
    eng, _, _ = engine(cls, free=1)
    eng.change(eng.one_fact(Pool), barren=barren)
    cands = eng.candidates(alive=True)
    for c in cands[:-1]:
        eng.change(c, exhausted=True)
    eng.run(steps=1)
    assert _fired(eng) == ["decide_test"]      # ranked below both rules
    eng.sync_deadline(free=1)
    eng.change(eng.candidate(cands[-1]["cid"]), exhausted=True)
    eng.run(steps=2)
    assert _fired(eng)[1:] == ["run_test", rule]
    stage = eng.one_fact(Stage)
    if barren:
        assert stage["tests"] == 1   # the one test it spent
    else:
        assert stage["n"] == len(cands) + 1 and stage["start_pool"] == len(cands)
