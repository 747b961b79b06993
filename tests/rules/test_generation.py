"""Table 5.2, rule by rule, on working memory built for each case."""

from __future__ import annotations

import pytest

from engine.inference.loader import engine_class
from knowledge_base.facts import Episode, Neighbor
from tests.rules.working_memory import bare_engine, candidate_seen

CLS, _ = engine_class()


def _engine(space, cands, neighbours=(), seed=0, var=0.001):
    eng = bare_engine(CLS, space, seed=seed, radius=3.0, pool=len(cands))
    for cid, text, mean, wt in cands:
        candidate_seen(eng, space, cid, text, mean, var=var, well_tested=wt)
    for a, b in neighbours:
        eng.assert_fact(Neighbor(a=a, b=b, distance=1.0))
        eng.assert_fact(Neighbor(a=b, b=a, distance=1.0))
    eng.next_cid = 100
    return eng


def _fired(eng):
    return [f.rule for f in eng.firings]


POOL = [
    (1, "1.0-2.0-5.0", 0.50, True),
    (2, "1.4-2.0-5.0", 0.70, True),
    (3, "0.7-2.0-5.0", 0.45, True),
    (4, "2.4-2.0-5.0/1.7-2.0-5.0", 0.90, True),
    (5, "3.0-2.0-5.0/1.0-2.0-5.0", 0.20, True),
    (6, "1.8-2.0-5.0/1.5-2.0-5.0", 0.30, True),
]


def test_rule1_draws_c_ref_from_the_top_third(space):
    for seed in range(8):
        eng = _engine(space, POOL, seed=seed)
        eng.assert_fact(Episode(eid=1, step="select", turn="generation"))
        eng.run(steps=1)
        assert _fired(eng) == ["rule1_select_reference"]
        ep = eng.one_fact(Episode)
        assert ep["ref"] in (4, 2)  # the top third of six well-tested by mean


def test_start_rule_when_nothing_is_well_tested(space):
    eng = _engine(space, [(c, t, m, False) for c, t, m, _ in POOL], var=1.0)
    eng.assert_fact(Episode(eid=1, step="select", turn="generation"))
    eng.run(steps=1)
    assert _fired(eng) == ["start_without_well_tested"]
    assert eng.one_fact(Episode)["ref"] == 4 and eng.one_fact(Episode)["step"] == "random"


def test_rule2_switches_to_the_better_widest_neighbour(space):
    eng = _engine(space, POOL, neighbours=[(1, 2), (1, 3)])
    eng.assert_fact(Episode(eid=1, step="prefer", ref=1))
    eng.run(steps=2)  # survey, then rule 2
    assert _fired(eng) == ["survey_neighbourhood", "rule2_prefer_better_neighbour"]
    assert eng.one_fact(Episode)["ref"] == 2


def test_rule2_keeps_c_ref_when_the_widest_neighbour_is_worse(space):
    pool = [(1, "1.0-2.0-5.0", 0.50, True), (2, "1.4-2.0-5.0", 0.55, True),
            (3, "0.7-2.0-5.0", 0.10, True)]
    eng = _engine(space, pool, neighbours=[(1, 2), (1, 3)])
    eng.assert_fact(Episode(eid=1, step="prefer", ref=1))
    eng.run(steps=2)
    assert "rule2_prefer_better_neighbour" not in _fired(eng)
    assert eng.one_fact(Episode)["step"] == "fallback" and eng.one_fact(Episode)["ref"] == 1


def test_rule3_falls_back_to_the_incumbent(space):
    # C5's only child C6 is below the top two thirds (0.45 is the cut); C4 is best.
    eng = _engine(space, POOL, neighbours=[(5, 6)])
    eng.change(eng.candidate(6), parent=5)
    eng.assert_fact(Episode(eid=1, step="fallback", ref=5))
    eng.run(steps=2)
    assert _fired(eng) == ["survey_neighbourhood", "rule3_fall_back_to_incumbent"]
    assert eng.one_fact(Episode)["ref"] == 4
    # its note says where the best neighbour stands: C6 (0.30) has four better, of six
    notes = " ".join(n for f in eng.firings for n in f.notes)
    assert "the best is no. 5 of the 6 well-tested in the pool, the cut no. 4" in notes


def test_rule3_does_not_fire_when_a_neighbour_is_in_the_top_two_thirds(space):
    eng = _engine(space, POOL, neighbours=[(1, 2)])
    eng.change(eng.candidate(2), parent=1)
    eng.assert_fact(Episode(eid=1, step="fallback", ref=1))
    eng.run(steps=3)
    assert "rule3_fall_back_to_incumbent" not in _fired(eng)
    notes = " ".join(n for f in eng.firings for n in f.notes)
    assert "child C2 of C1" in notes
    assert "the best is no. 2 of the 6 well-tested in the pool, the cut no. 4" in notes


def test_rules_4_5_6_follow_the_basis_into_open_space(space):
    eng = _engine(space, POOL, neighbours=[(1, 2)])
    eng.assert_fact(Episode(eid=1, step="widest", ref=2))
    eng.run()
    assert _fired(eng) == ["survey_neighbourhood", "rule4_widest_neighbour",
                           "rule5_basis_transform", "rule6_follow_basis", "admit_proposal"]
    new = eng.candidate(100)
    # C1 -> C2 raised sigma by 0.4 and quality by 0.2: the new candidate continues upwards
    assert new["origin"] == "rule6_follow_basis" and new["parent"] == 2
    assert new["params"].channels[0][0] == pytest.approx(1.8)


def test_rule7_when_the_basis_direction_is_occupied(space):
    pool = POOL + [(7, "1.8-2.0-5.0", 0.60, False)]  # lies on C1 -> C2 continued
    eng = _engine(space, pool, neighbours=[(1, 2)])
    eng.assert_fact(Episode(eid=1, step="widest", ref=2))
    eng.run()
    fired = _fired(eng)
    assert "rule6_follow_basis" not in fired
    assert fired[-2:] == ["rule7_random_transform", "admit_proposal"]
    new = eng.candidate(100)
    assert new["origin"] == "rule7_random_transform"
    assert new["params"] not in [c["params"] for c in eng.candidates() if c["cid"] != 100]


def test_admitted_proposal_becomes_a_traced_candidate(space):
    eng = _engine(space, POOL, neighbours=[(1, 2)])
    eng.assert_fact(Episode(eid=1, step="widest", ref=2))
    eng.run()
    new = eng.candidate(100)
    assert new is not None and new["origin"] == "rule6_follow_basis" and new["parent"] == 2
    notes = " ".join(n for f in eng.firings for n in f.notes)
    assert "rule 4" in notes and "rule 5" in notes and "rule 6" in notes


def _generation_globals() -> dict:
    """The globals the loaded generation rules read (the loader executes rule files afresh,
    so they are those of CLS's own copy of rules/generation.py)."""
    gen = next(k for k in CLS.__mro__ if k.__name__ == "Generation")
    return gen.rule3_fall_back_to_incumbent._wrapped.__globals__


@pytest.mark.parametrize("reading, fires", [("tested", False), ("well-tested", True)])
def test_rule3_reading_decides_whether_a_barely_tested_neighbour_counts(space, monkeypatch,
                                                                       reading, fires):
    # C5's well-tested neighbour C6 is below the cut; C7 near C5 is good but not well-tested
    monkeypatch.setitem(_generation_globals(), "RULE3_NEIGHBOURS", reading)
    eng = _engine(space, POOL, neighbours=[(5, 6)])
    candidate_seen(eng, space, 7, "3.1-2.0-5.0/1.0-2.0-5.0", 0.80, var=1.0, n=2,
                   well_tested=False)
    eng.assert_fact(Episode(eid=1, step="fallback", ref=5))
    eng.run(steps=3)
    assert ("rule3_fall_back_to_incumbent" in _fired(eng)) is fires
    notes = " ".join(n for f in eng.firings for n in f.notes)
    assert ("only well-tested neighbour does not reach" in notes) is fires
    if not fires:
        assert "neighbour C7 of C5 (2 tests" in notes


def test_rule3_judges_what_was_made_from_c_ref(space):
    # C5 (0.20) is linked to C2 (0.70, top two thirds), which would save it under the
    # radius readings; the default ("children") judges only C5's own children: C7 (two
    # tests, 0.10).
    eng = _engine(space, POOL, neighbours=[(5, 2)])
    eng.assert_fact(Episode(eid=1, step="fallback", ref=5))
    eng.run(steps=2)
    assert _fired(eng) == ["survey_neighbourhood", "episode_step_passes"]
    assert "no child of C_ref has been tested" in eng.firings[-1].notes[0]
    eng = _engine(space, POOL, neighbours=[(5, 2)])
    candidate_seen(eng, space, 7, "3.2-2.0-5.0/1.0-2.0-5.0", 0.10, var=1.0, n=2,
                   well_tested=False, parent=5)
    eng.assert_fact(Episode(eid=1, step="fallback", ref=5))
    eng.run(steps=2)
    assert _fired(eng) == ["survey_neighbourhood", "rule3_fall_back_to_incumbent"]
    assert eng.one_fact(Episode)["ref"] == 4
    assert "C5's only tested child does not reach the top two thirds" in eng.firings[-1].notes[0]
    # a child in the top two thirds keeps C_ref
    eng = _engine(space, POOL, neighbours=[(5, 6)])
    candidate_seen(eng, space, 7, "3.2-2.0-5.0/1.0-2.0-5.0", 0.60, var=1.0, n=2,
                   well_tested=False, parent=5)
    eng.assert_fact(Episode(eid=1, step="fallback", ref=5))
    eng.run(steps=2)
    assert "rule3_fall_back_to_incumbent" not in _fired(eng)
    assert "child C7 of C5 (2 tests, score 0.6)" in eng.firings[-1].notes[0]
