"""Issue 12: Transform facts, the turn meta-rule, rules 1 and 3's corrections,
structural transforms and a space without channels, on hand-built working memory."""

from __future__ import annotations

import math

import numpy as np
import pytest

from engine.inference.loader import engine_class
from engine.run.tuning import TuneConfig, Tuner
from engine.statistics.blocked import BlockedScores
from knowledge_base import transforms as tf
from knowledge_base.evaluator import Measurement
from knowledge_base.facts import (
    Candidate,
    Episode,
    Neighbor,
    NewlyWellTested,
    Pool,
    Transform,
    Yield,
)
from knowledge_base.space import Parameter, ParameterSpace
from rules.turns import STARVE
from tests.rules.working_memory import bare_engine, turns_drawn

CLS, _ = engine_class()
IMAGES = [f"i{k}" for k in range(6)]


def var(well_tested: bool) -> float:
    """A variance that leaves a candidate of six tests well-tested, or not."""
    return 1e-4 if well_tested else 1.0


def _engine(space, cands, *, seed=0):
    eng = bare_engine(CLS, space, seed=seed, radius=3.0, pool=len(cands))
    eng.images = IMAGES
    eng.scores = BlockedScores(IMAGES)
    for c in cands:
        cid, text, score, wt = c[:4]
        parent = c[4] if len(c) > 4 else 0
        p = space.parse(text)
        eng.assert_fact(Candidate(cid=cid, params=p, text=space.format(p),
                                  origin="seed" if not parent else "rule7_random_transform",
                                  parent=parent, n=6, mean=score, m2=5 * var(wt),
                                  var=var(wt),
                                  well_tested=wt))
    eng.next_cid = 100
    return eng


def _results(eng, cid, qualities):
    for image, q in zip(IMAGES, qualities):
        eng.scores.add(cid, image, q)


def _fired(eng):
    return [f.rule for f in eng.firings]


# ------------------------------------------------------------ Transform facts

def test_a_transform_is_known_once_child_and_parent_are_well_tested(space):
    eng = _engine(space, [(1, "1.0-2.0-5.0", 0.5, True), (2, "1.4-2.0-5.0", 0.6, True, 1)])
    eng.assert_fact(Yield(rule="rule7_random_transform", group="generation", made=1))
    _results(eng, 1, [0.5, 0.4, 0.6, 0.5, 0.5, 0.4])
    _results(eng, 2, [0.6, 0.5, 0.7, 0.6, 0.5, 0.5])
    eng.assert_fact(NewlyWellTested(cid=2))
    eng.run(steps=1)
    assert _fired(eng) == ["record_transform"]
    (t,) = list(eng.all_facts(Transform))
    assert (t["parent"], t["child"], t["kind"], t["common"]) == (1, 2, "move", 6)
    assert math.isclose(t["gain"], np.mean([0.1, 0.1, 0.1, 0.1, 0.0, 0.1]))
    assert t["half"] > 0 and math.isclose(t["change"].move[0][0], 0.4)
    y = eng.one_fact(Yield)
    assert (y["tested"], y["better"]) == (1, 1) and math.isclose(y["gain"], t["gain"])
    assert eng.one_fact(Pool)["news"] == 1


def test_no_transform_while_the_parent_is_not_well_tested(space):
    eng = _engine(space, [(1, "1.0-2.0-5.0", 0.5, False), (2, "1.4-2.0-5.0", 0.6, True, 1)])
    _results(eng, 1, [0.5] * 6)
    _results(eng, 2, [0.6] * 6)
    eng.assert_fact(NewlyWellTested(cid=2))
    eng.run(steps=2)
    assert "record_transform" in _fired(eng)
    assert list(eng.all_facts(Transform)) == []


def test_a_seed_has_no_transform(space):
    eng = _engine(space, [(1, "1.0-2.0-5.0", 0.5, True)])
    _results(eng, 1, [0.5] * 6)
    eng.assert_fact(NewlyWellTested(cid=1))
    eng.run(steps=2)
    assert list(eng.all_facts(Transform)) == []


def test_rule5_follows_the_best_known_transform_and_rule6_applies_it(space):
    # C1 -> C2 raised sigma and quality (paired); C3 is C2's neighbour: the basis is that move.
    eng = _engine(space, [(1, "1.0-2.0-5.0", 0.5, True), (2, "1.4-2.0-5.0", 0.7, True, 1),
                          (3, "1.4-2.6-5.0", 0.6, True)])
    change = tf.move(space, space.parse("1.0-2.0-5.0"), space.parse("1.4-2.0-5.0"))
    eng.assert_fact(Transform(parent=1, child=2, rule="rule7_random_transform", change=change,
                              kind="move", size=1.0, gain=0.2, half=0.05, common=6))
    for a, b in ((2, 3), (3, 2), (1, 2), (2, 1)):
        eng.assert_fact(Neighbor(a=a, b=b, distance=1.0))
    eng.assert_fact(Episode(eid=1, step="widest", ref=3, turn="generation"))
    eng.run()
    fired = _fired(eng)
    assert fired[:5] == ["survey_neighbourhood", "rule4_widest_neighbour",
                         "rule5_basis_transform", "rule6_follow_basis", "admit_proposal"]
    new = eng.candidate(100)
    assert new["origin"] == "rule6_follow_basis" and new["parent"] == 3
    assert new["params"] == space.parse("1.8-2.6-5.0")
    notes = " ".join(n for f in eng.firings for n in f.notes)
    assert "following the known transform C1 → C2" in notes and "paired" in notes


def test_rule6_does_not_repeat_a_transform_taken_from_c_ref(space):
    eng = _engine(space, [(1, "1.0-2.0-5.0", 0.5, True), (2, "1.4-2.0-5.0", 0.7, True, 1)])
    change = tf.move(space, space.parse("1.0-2.0-5.0"), space.parse("1.4-2.0-5.0"))
    eng.assert_fact(Transform(parent=1, child=2, rule="rule7_random_transform", change=change,
                              kind="move", size=1.0, gain=0.2, half=0.05, common=6))
    eng.assert_fact(Episode(eid=1, step="apply", ref=1, basis=change, basis_clear=True,
                            turn="generation"))
    eng.run()
    assert "rule6_follow_basis" in _fired(eng)
    assert eng.candidate(100)["origin"] == "rule7_random_transform"


def test_a_child_cut_before_it_was_well_tested_counts_in_its_rules_yield(space):
    # C2 (a child of C1) is cut after 3 tests, worse than C1 on them; C3 (a child too) is
    # alive and untested enough: only C2 is judged, and only once
    eng = _engine(space, [(1, "1.0-2.0-5.0", 0.5, True), (2, "1.4-2.0-5.0", 0.3, False, 1),
                          (3, "0.6-2.0-5.0", 0.6, False, 1), (4, "2.0-2.0-5.0", 0.2, False)])
    eng.assert_fact(Yield(rule="rule7_random_transform", group="generation", made=2))
    _results(eng, 1, [0.5, 0.4, 0.6, 0.5, 0.5, 0.4])
    _results(eng, 2, [0.3, 0.3, 0.4])
    eng.change(eng.candidate(2), alive=False)
    eng.change(eng.candidate(4), alive=False)  # a seed: no parent, nothing to judge
    eng.run(steps=3)
    assert _fired(eng) == ["judge_cut_child"]
    y = eng.one_fact(Yield)
    assert (y["made"], y["tested"], y["better"]) == (2, 1, 0)
    assert math.isclose(y["gain"], np.mean([-0.2, -0.1, -0.2]))
    assert "cut before it was well-tested" in eng.firings[0].notes[0]
    assert list(eng.all_facts(Transform)) == []  # a Transform still needs both well-tested


def test_a_cut_child_whose_transform_is_known_is_not_counted_twice(space):
    # C2 was well-tested (its Transform counted), its flag came down, then it was cut
    eng = _engine(space, [(1, "1.0-2.0-5.0", 0.5, True), (2, "1.4-2.0-5.0", 0.6, False, 1)])
    eng.assert_fact(Yield(rule="rule7_random_transform", group="generation", made=1,
                          tested=1, better=1, gain=0.1))
    change = tf.move(space, space.parse("1.0-2.0-5.0"), space.parse("1.4-2.0-5.0"))
    eng.assert_fact(Transform(parent=1, child=2, rule="rule7_random_transform", change=change,
                              kind="move", size=1.0, gain=0.1, half=0.05, common=6))
    eng.change(eng.candidate(2), alive=False)
    eng.run(steps=3)
    assert "judge_cut_child" not in _fired(eng)
    assert eng.one_fact(Yield)["tested"] == 1


def test_news_grows_the_pool_past_n_only_while_the_tests_left_allow(monkeypatch):
    from rules import generation as gen
    assert gen.news_room(size=9, n=10, tests=100, spent=99)  # below n: always room
    assert not gen.news_room(size=10, n=10, tests=200, spent=0)  # NEWS_GROWTH = 1: n is n
    monkeypatch.setattr(gen, "NEWS_GROWTH", 2.0)
    assert gen.news_room(size=10, n=10, tests=200, spent=0)
    assert not gen.news_room(size=10, n=10, tests=200, spent=160)  # 40 left < 4 * 11
    assert not gen.news_room(size=20, n=10, tests=1000, spent=0)  # 2n reached


def test_log_steps_move_thresholds_by_factors(space, monkeypatch):
    from rules import generation as gen
    values = (1.0, 2.0, 5.0)
    linear = gen.channel_step(space, values, np.array([1.0, 1.0, -1.0]))
    assert linear == (0.4, 1.5, -2.5)  # one parameter scale each
    monkeypatch.setattr(gen, "LOG_STEPS", ("low", "high"))
    logged = gen.channel_step(space, values, np.array([1.0, 1.0, -1.0]))
    assert logged[0] == 0.4
    assert math.isclose(logged[1], 2.0 * 1.5 - 2.0) and math.isclose(logged[2], 5.0 / 1.5 - 5.0)
    # from 0 a relative step starts at the resolution
    assert gen.channel_step(space, (1.0, 0.0, 5.0), np.array([0.0, 1.0, 0.0]))[1] > 0


# ----------------------------------------------------------- rules 1 and 3

def test_rule1_draws_only_among_candidates_still_alive(space):
    for seed in range(6):
        eng = _engine(space, [(1, "1.0-2.0-5.0", 0.9, True), (2, "1.4-2.0-5.0", 0.8, True),
                              (3, "0.7-2.0-5.0", 0.3, True), (4, "2.0-2.0-5.0", 0.2, True)],
                      seed=seed)
        eng.change(eng.candidate(1), alive=False)
        eng.assert_fact(Episode(eid=1, step="select", turn="generation"))
        eng.run(steps=1)
        assert eng.one_fact(Episode)["ref"] == 2


def _rule3(space, neighbours, *, ref_score=0.5):
    """C1 the incumbent (0.9), C4 a well-tested candidate far away (0.6), C2 = C_ref
    (``ref_score``), and ``neighbours``: (cid, text near C2, score, n, well_tested, alive),
    all children of C2; the well-tested ones are linked to C2 by Neighbor facts."""
    eng = _engine(space, [(1, "1.0-2.0-5.0", 0.9, True), (2, "3.4-2.0-5.0", ref_score, True),
                          (4, "0.2-9.0-9.0", 0.6, True)])
    for cid, text, score, n, wt, alive in neighbours:
        p = space.parse(text)
        eng.assert_fact(Candidate(cid=cid, params=p, text=space.format(p), parent=2,
                                  origin="rule7_random_transform", n=n, mean=score,
                                  m2=(n - 1) * var(wt), var=var(wt) if n > 1 else math.nan,
                                  well_tested=wt, alive=alive))
        if wt:  # link_neighbourhood links well-tested candidates
            eng.assert_fact(Neighbor(a=2, b=cid, distance=1.0))
    eng.assert_fact(Episode(eid=1, step="fallback", ref=2, turn="generation"))
    cut = sum(1 for *_, alive in neighbours if not alive)
    eng.run(steps=2 + cut)  # a cut child is judged first (judge_cut_child)
    assert _fired(eng)[:cut] == ["judge_cut_child"] * cut
    eng.firings[:cut] = []
    return eng


def test_rule3_keeps_c_ref_without_tested_neighbours_and_says_so(space):
    # C3 lies near C_ref but has not been tested: it has no performance to judge
    eng = _rule3(space, [(3, "3.6-2.0-5.0", 0.0, 0, False, True)])
    assert _fired(eng) == ["survey_neighbourhood", "episode_step_passes"]
    assert eng.one_fact(Episode)["ref"] == 2
    assert "no child of C_ref has been tested" in eng.firings[-1].notes[0]


def test_rule3_falls_back_when_no_neighbour_is_in_the_top_two_thirds(space):
    # the top two thirds of the well-tested (0.9, 0.6, 0.5) start at 0.6
    eng = _rule3(space, [(3, "3.6-2.0-5.0", 0.1, 6, True, True)])
    assert _fired(eng) == ["survey_neighbourhood", "rule3_fall_back_to_incumbent"]
    assert eng.one_fact(Episode)["ref"] == 1
    assert "C2's only tested child does not reach" in eng.firings[-1].notes[0]


def test_rule3_judges_neighbours_cut_before_they_were_well_tested(space):
    # C_ref's children: one cut by a stage after 2 tests, one alive with 3 tests; neither
    # is well-tested, neither reaches 0.6: the neighbourhood is poor, go to C_inc
    eng = _rule3(space, [(3, "3.6-2.0-5.0", 0.2, 2, False, False),
                         (5, "3.4-2.4-5.0", 0.3, 3, False, True)])
    assert _fired(eng) == ["survey_neighbourhood", "rule3_fall_back_to_incumbent"]
    assert eng.one_fact(Episode)["ref"] == 1
    note = eng.firings[-1].notes[0]
    assert "C3 0.2 (2 tests, cut)" in note and "C5 0.3 (3 tests)" in note


def test_rule3_keeps_c_ref_when_a_neighbour_not_yet_well_tested_is_good(space):
    eng = _rule3(space, [(3, "3.6-2.0-5.0", 0.2, 2, False, False),
                         (5, "3.4-2.4-5.0", 0.7, 3, False, True)])
    assert _fired(eng) == ["survey_neighbourhood", "episode_step_passes"]
    assert eng.one_fact(Episode)["ref"] == 2
    assert "child C5 of C2 (3 tests, score 0.7)" in eng.firings[-1].notes[0]


def test_rule3_keeps_the_incumbent(space):
    eng = _rule3(space, [(3, "3.6-2.0-5.0", 0.1, 6, True, True)], ref_score=0.95)
    assert _fired(eng) == ["survey_neighbourhood", "episode_step_passes"]
    assert "C_ref is the incumbent" in eng.firings[-1].notes[0]


# ------------------------------------------------------------------ turns

def test_the_turn_meta_rule_starves_no_group(space):
    """Even when Table 5.2 pays and the domain rules do not, the domain group gets a
    turn at least every STARVE + 1 episodes."""
    eng = _engine(space, [(1, "1.0-2.0-5.0", 0.9, True)])
    eng.rule_files = {"rule7_random_transform": "generation.py",
                      "domain_blur_slow_channel": "domain.py"}
    eng.assert_fact(Yield(rule="rule7_random_transform", group="generation", made=40,
                          tested=40, better=39, gain=1.0))
    eng.assert_fact(Yield(rule="domain_blur_slow_channel", group="domain", made=40,
                          tested=40, better=0, gain=-1.0))
    turns = [turn for turn, _ in turns_drawn(eng, 40)]
    assert turns.count("generation") > 25
    where = [k for k, t in enumerate(turns) if t == "domain"]
    assert where and where[0] <= STARVE + 1
    assert all(b - a <= STARVE + 1 for a, b in zip(where, where[1:])), where


def test_a_pooled_prior_centres_a_group_without_evidence_on_the_pooled_share(space,
                                                                          monkeypatch):
    from rules import turns
    eng = _engine(space, [(1, "1.0-2.0-5.0", 0.9, True)])
    eng.rule_files = {"rule7_random_transform": "generation.py",
                      "domain_blur_slow_channel": "domain.py"}
    eng.assert_fact(Yield(rule="rule7_random_transform", group="generation", made=12,
                          tested=10, better=2, gain=-0.1))
    groups = turns.generating_groups(eng)
    assert turns.prior(eng, groups) == (1.0, 1.0)  # the default: uniform
    monkeypatch.setattr(turns, "PRIOR", "pooled")
    a, b = turns.prior(eng, groups)
    assert math.isclose(a / (a + b), (1 + 4 * 3 / 12) / 6)  # share (2 + 1) / (10 + 2)
    assert math.isclose(a + b, 2 + turns.PRIOR_WEIGHT)


def test_domain_rules_act_only_in_their_turn(space):
    eng = _engine(space, [(1, "2.4-2.0-5.0/1.0-2.0-5.0", 0.9, True)])
    cand = eng.candidate(1)
    diag = {"channels": 2.0, "pixels": 16384.0, "time": 0.012, "t0": 0.010,
            "ch1.seconds": 0.002, "ch2.seconds": 0.01}
    eng.change(cand, diagnostics=diag)
    eng.assert_fact(Episode(eid=1, step="widest", ref=1, turn="generation"))
    eng.run()
    assert not any(r.startswith("domain_") for r in _fired(eng))
    eng2 = _engine(space, [(1, "2.4-2.0-5.0/1.0-2.0-5.0", 0.9, True)])
    eng2.change(eng2.candidate(1), diagnostics=diag)
    eng2.assert_fact(Episode(eid=1, step="widest", ref=1, turn="domain"))
    eng2.run()
    assert any(r.startswith("domain_") for r in _fired(eng2))


# ------------------------------------------------------- structural transforms

def test_structural_changes_apply_and_are_described(space):
    two = space.parse("2.4-2.0-5.0/1.0-2.0-5.0")
    three = tf.apply(space, two, tf.Change("add", at=0, offset=(1.0, 0.0, 0.0)))
    assert three == space.parse("3.4-2.0-5.0/2.4-2.0-5.0/1.0-2.0-5.0")
    d = tf.describe(space, two, three)
    assert (d.kind, d.at) == ("add", 0)
    one = tf.apply(space, two, tf.Change("remove", at=5))
    assert one == space.parse("2.4-2.0-5.0")
    assert tf.describe(space, two, one).kind == "remove"
    split = tf.apply(space, space.parse("2.0-2.0-5.0"),
                     tf.Change("split", at=0, offset=(0.5, 0, 0), offset2=(-0.5, 0, 0)))
    assert split == space.parse("2.5-2.0-5.0/1.5-2.0-5.0")
    merged = tf.apply(space, split, tf.Change("merge", at=0))
    assert merged == space.parse("2.0-2.0-5.0")
    assert tf.apply(space, space.parse("2.0-2.0-5.0"), tf.Change("remove")) is None
    assert tf.similar(space, tf.Change("remove", at=1), tf.Change("remove", at=1))
    assert not tf.similar(space, tf.Change("remove", at=1), tf.Change("remove", at=0))


# ------------------------------------------------------------ a flat space

FLAT = ParameterSpace(name="flat", channel=(),
                      shared=(Parameter("x", 0.0, 10.0, default=2.0),
                              Parameter("y", 0.0, 10.0, default=8.0)),
                      named={"start": ":x=2.0,y=8.0", "other": ":x=7.0,y=3.0"})


class FlatEvaluator:
    """A user's algorithm with two shared parameters and no channels; best at (6, 6)."""

    space = FLAT

    def images(self):
        return [f"t{k}" for k in range(8)]

    def evaluate(self, params, image):
        x, y = params.shared
        k = int(image[1:])
        q = math.exp(-((x - 6) ** 2 + (y - 6) ** 2) / 20) * (1 + 0.1 * math.sin(k + x))
        return Measurement(quality=q)


def test_table_5_2_works_on_a_space_without_channels(store):
    out = Tuner(TuneConfig(budget=120, seed=1), FlatEvaluator(), store).run()
    assert out.selected is not None
    origins = {c.origin for c in store.candidates(out.run)}
    assert origins & {"rule6_follow_basis", "rule7_random_transform"}, origins
    fired = {f.rule for f in store.firings(out.run)}
    assert {"rule1_select_reference", "rule7_random_transform"} <= fired
    assert "record_transform" in fired
    start = FLAT.parse("start")
    best = FLAT.parse(out.text)
    assert math.dist(best.shared, (6, 6)) < math.dist(start.shared, (6, 6))


def _knowledge_globals() -> dict:
    """The globals the loaded generation rules read (CLS's own copy of rules/generation.py)."""
    gen = next(k for k in CLS.__mro__ if k.__name__ == "Generation")
    return gen.rule5_basis_transform._wrapped.__globals__


@pytest.mark.parametrize("reverse", [True, False])
def test_rule5_takes_a_losing_structural_transform_backwards_only_if_told(space, monkeypatch,
                                                                          reverse):
    # C1 -> C2 removed C1's second channel and lowered the quality (paired); C3, C_ref, is
    # C2's neighbour.  Backwards, that removal is "add a channel": applied to C3 it is no
    # other direction of anything C3 has tried.
    monkeypatch.setitem(_knowledge_globals(), "REVERSE_STRUCTURAL", reverse)
    eng = _engine(space, [(1, "1.0-2.0-5.0/0.6-2.0-5.0", 0.7, True),
                          (2, "1.0-2.0-5.0", 0.5, True, 1), (3, "1.4-2.6-5.0", 0.6, True)])
    one, two = space.parse("1.0-2.0-5.0/0.6-2.0-5.0"), space.parse("1.0-2.0-5.0")
    change = tf.describe(space, one, two)
    assert change.structural
    eng.assert_fact(Transform(parent=1, child=2, rule="rule7_random_transform", change=change,
                              kind=change.kind, size=1.0, gain=-0.2, half=0.05, common=6))
    for a, b in ((2, 3), (3, 2)):
        eng.assert_fact(Neighbor(a=a, b=b, distance=1.0))
    eng.assert_fact(Episode(eid=1, step="widest", ref=3, turn="generation"))
    eng.run()
    notes = " ".join(n for f in eng.firings for n in f.notes)
    assert ("the reverse of" in notes) is reverse
    new = eng.candidate(100)
    assert (new["params"].n_channels == 2) is reverse
