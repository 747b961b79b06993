"""The model-proposal rule (rules/model_proposals.py, built in) and its density
(knowledge_base/parzen.py), on working memory built for each case."""

from __future__ import annotations

import numpy as np

from engine.inference.loader import engine_class
from knowledge_base.facts import Episode
from knowledge_base.parzen import Parzen, model_proposal, nearest, split_good
from rules.model_proposals import EVERY, MIN_SCORED, UNEXPLORED_SHARE
from tests.rules.working_memory import bare_engine, candidate_seen

CLS, _ = engine_class()
RADIUS = 1.5

# Twelve tested candidates: the good ones have one channel with low, equal thresholds.
POOL = [
    (1, "0.8-1.1-1.1", 0.14), (2, "1.0-1.0-1.2", 0.13), (3, "0.7-1.3-1.3", 0.135),
    (4, "3.0-2.0-5.0/1.0-2.0-5.0", 0.10), (5, "2.4-2.0-5.0/1.7-2.0-5.0", 0.09),
    (6, "3.0-2.0-5.0/1.0-2.0-5.0/0.4-2.0-5.0", 0.11), (7, "1.0-6.0-9.0", 0.05),
    (8, "2.0-4.0-8.0/1.0-4.0-8.0", 0.06), (9, "4.0-3.0-6.0/2.0-3.0-6.0/1.0-3.0-6.0", 0.07),
    (10, "1.5-5.0-7.0", 0.04), (11, "3.0-1.0-3.0/1.5-1.0-3.0", 0.08),
    (12, "2.0-2.0-5.0/1.4-2.0-5.0/0.7-2.0-5.0/0.3-2.0-5.0", 0.03),
]


def _engine(space, pool=POOL, seed=0):
    eng = bare_engine(CLS, space, seed=seed, radius=RADIUS, pool=len(pool))
    for cid, text, score in pool:
        candidate_seen(eng, space, cid, text, score, var=1e-7)
    eng.next_cid = 100
    return eng


def _fired(eng):
    return [f.rule for f in eng.firings]


def _scored(space, pool=POOL):
    return [(s, cid, space.parse(t)) for cid, t, s in pool]


# ---------------------------------------------------------------- helpers

def test_split_good_takes_the_top_quarter_by_score(space):
    good, others = split_good(_scored(space))
    assert [cid for _, cid, _ in good] == [1, 3, 2]
    assert len(others) == 9


def test_split_good_keeps_at_least_two():
    good, others = split_good([(0.3, 1, None), (0.2, 2, None), (0.1, 3, None)])
    assert [g[1] for g in good] == [1, 2] and [o[1] for o in others] == [3]


def test_density_is_higher_at_the_good_points(space):
    good = [space.parse(t) for t in ("0.8-1.1-1.1", "1.0-1.0-1.2")]
    lx = Parzen(space, good)
    near = np.array(space.vector(space.parse("0.9-1.1-1.1")))
    far = np.array(space.vector(space.parse("4.5-8.0-12.0")))
    assert lx.log_pdf(1, near) > lx.log_pdf(1, far)
    # the smoothed channel count still gives every count some weight
    assert lx.p_count[1] > lx.p_count[3] > 0


def test_proposal_is_inside_the_space_unexplored_and_seeded(space):
    scored = _scored(space)
    good, others = split_good(scored)
    known = [p for *_, p in scored]
    radius = UNEXPLORED_SHARE * RADIUS
    runs = [model_proposal(space, [p for *_, p in good], [p for *_, p in others], known,
                           radius, np.random.default_rng(seed)) for seed in (0, 0, 1)]
    assert runs[0] == runs[1]
    for point, ratio in runs:
        assert space.check(point) == point
        assert space.unexplored(point, known, radius)
        assert ratio > 1.0


def test_proposals_follow_the_good_channel_count(space):
    scored = _scored(space)
    good, others = split_good(scored)
    known = [p for *_, p in scored]
    counts = [model_proposal(space, [p for *_, p in good], [p for *_, p in others], known,
                             UNEXPLORED_SHARE * RADIUS, np.random.default_rng(s))[0].n_channels
              for s in range(10)]
    assert counts.count(1) >= 8


def test_nearest_good_of_the_same_channel_count(space):
    good, _ = split_good(_scored(space))
    assert nearest(space, space.parse("0.8-1.2-1.2"), good) == 1
    # no good candidate has two channels: the best good one
    assert nearest(space, space.parse("2.0-1.0-1.0/1.0-1.0-1.0"), good) == 1


# ------------------------------------------------------------------ rule

def test_rule_takes_its_turn_and_proposes(space):
    eng = _engine(space)
    eng.assert_fact(Episode(eid=EVERY, step="select", turn="model_proposals"))
    eng.run()
    assert _fired(eng)[:2] == ["model_propose_from_good_density", "admit_proposal"]
    new = eng.candidate(100)
    assert new["origin"] == "model_propose_from_good_density"
    assert new["parent"] in (1, 2, 3)
    others = [c["params"] for c in eng.candidates() if c["cid"] != 100]
    assert space.check(new["params"]) == new["params"]
    assert space.unexplored(new["params"], others, UNEXPLORED_SHARE * RADIUS)
    notes = " ".join(n for f in eng.firings for n in f.notes)
    assert "l(x)/g(x)" in notes and "3 good / 9 others" in notes


def test_rule_is_deterministic_given_the_seed(space):
    made = []
    for _ in range(2):
        eng = _engine(space, seed=7)
        eng.assert_fact(Episode(eid=EVERY, step="select", turn="model_proposals"))
        eng.run()
        made.append(eng.candidate(100)["params"])
    assert made[0] == made[1]


def test_rule_leaves_other_turns_to_table_5_2(space):
    eng = _engine(space)
    eng.assert_fact(Episode(eid=EVERY + 1, step="select", turn="generation"))
    eng.run(steps=1)
    assert _fired(eng) == ["rule1_select_reference"]


def test_rule_is_built_in_and_rules_off_leaves_it_out():
    assert "model_propose_from_good_density" in {r.name for r in engine_class()[1]}
    left = {r.name for r in engine_class((), ["model_proposals"])[1]}
    assert "model_propose_from_good_density" not in left and "rule1_select_reference" in left


def test_rule_waits_for_enough_candidate_seens(space):
    eng = _engine(space, pool=POOL[: MIN_SCORED - 1])
    eng.assert_fact(Episode(eid=EVERY, step="select", turn="model_proposals"))
    eng.run(steps=2)
    assert _fired(eng) == ["model_propose_from_good_density", "rule1_select_reference"]
    assert eng.candidate(100) is None
