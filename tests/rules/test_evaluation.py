"""rules/evaluation.py on working memory built by hand: a decided test goes to the runner,
its Result (with the diagnostics it carries) is folded into the candidate, and a
candidate that fails on most images leaves the pool."""

from __future__ import annotations

import math

import numpy as np
import pytest

from engine.algorithms.analytic import AnalyticEvaluator
from engine.algorithms.registry import stereo_space
from engine.inference.loader import engine_class
from engine.runners.executors import InlineRunner
from engine.statistics.blocked import BlockedScores
from knowledge_base.facts import Action, Deadline, Policy, Pool, Result
from knowledge_base.host import Services

IMAGES = ["a", "b", "c", "d", "e"]
# Only the evaluation rules: nothing decides, generates or links.
OTHERS = ["domain", "generation", "neighbourhoods", "scheduling", "turns", "well_tested"]


@pytest.fixture(scope="module")
def cls():
    return engine_class(exclude=OTHERS)[0]


def engine(cls, events: list):
    space = stereo_space()
    eng = cls()
    eng.use(Services(space=space, rng=np.random.default_rng(0), images=IMAGES,
                     tests=InlineRunner(AnalyticEvaluator(space)), scores=BlockedScores(IMAGES),
                     on_event=lambda kind, data: events.append((kind, data))))
    eng.reset()
    eng.assert_fact(Policy(delta=0.25, gamma=0.8, radius=1.5))
    eng.assert_fact(Pool(size=0, barren=0))
    eng.assert_fact(Deadline(budget=20, used=0, unit="tests", width=2, free=2))
    eng.add_candidate(space.parse("1.0-2.0-5.0"), origin="seed")
    return eng


def result(eng, image: str, quality: float, diagnostics: dict, failure: str = "") -> None:
    """A test of C1 decided (its Action) and finished (its Result), as the run makes them."""
    action = eng.issue_test(1, image, reason="by hand")
    eng.assert_fact(Result(cid=1, image=image, seq=action["seq"], quality=quality,
                           failure=failure, diagnostics=diagnostics))
    eng.run()


def test_a_decided_test_goes_to_the_runner(cls):
    eng = engine(cls, [])
    eng.issue_test(1, "a", reason="by hand")
    eng.run()
    assert eng.tests.pending() == 1
    (done,) = eng.tests.completed(wait=True)
    assert (done.cid, done.image, done.seq) == (1, "a", 1)


def test_results_fold_into_running_statistics_and_diagnostics(cls):
    eng = engine(cls, [])
    result(eng, "a", 0.5, {"edgels": 10.0})
    c = eng.candidate(1)
    assert (c["n"], c["mean"], c["failures"]) == (1, 0.5, 0)
    assert math.isnan(c["var"]) and dict(c["diagnostics"]) == {"edgels": 10.0}
    result(eng, "b", 0.7, {"edgels": 20.0})
    c = eng.candidate(1)
    assert c["n"] == 2 and c["mean"] == pytest.approx(0.6) and c["var"] == pytest.approx(0.02)
    assert dict(c["diagnostics"]) == {"edgels": pytest.approx(15.0)}
    # A failed test counts as its quality in the statistics, not in the diagnostics.
    result(eng, "c", 0.0, {"edgels": 99.0}, failure="matcher crashed")
    c = eng.candidate(1)
    assert (c["n"], c["failures"]) == (3, 1) and dict(c["diagnostics"])["edgels"] == 15.0
    # Nothing of a test is left in working memory once it is folded; the Deadline's
    # counters (issued, free slots) are up to date.
    assert not list(eng.all_facts(Result)) and not list(eng.all_facts(Action))
    d = eng.one_fact(Deadline)
    assert (d["issued"], d["used"], d["free"]) == (3, 3, 2)
    assert eng.scores.paired(1, 1).size == 3  # the score model has every result


def test_a_candidate_failing_on_most_images_leaves_the_pool(cls):
    events: list = []
    eng = engine(cls, events)
    for image in IMAGES[:4]:
        result(eng, image, 0.0, {}, failure="no matches")
    c = eng.candidate(1)
    assert not c["alive"] and eng.one_fact(Pool)["size"] == 0
    dropped = [d for kind, d in events if kind == "event" and d["kind"] == "dropped"]
    assert [(d["cid"], d["rule"]) for d in dropped] == [(1, "drop_failing_candidate")]
    assert "4 of 4" in dropped[0]["reason"]


def test_a_candidate_failing_on_few_images_stays(cls):
    eng = engine(cls, [])
    for image, failure in zip(IMAGES[:4], ["x", "", "", "x"]):
        result(eng, image, 0.0 if failure else 0.4, {}, failure=failure)
    c = eng.candidate(1)
    assert c["alive"] and (c["n"], c["failures"]) == (4, 2)  # 2 of 4 is not most
