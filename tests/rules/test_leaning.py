"""Issue 12, session 8: directional knowledge learnt from Transform facts (rule 7's lean),
the sweep transform (one parameter moved alike in every channel), and the "top" reading
of the turns meta-rule, on hand-built working memory."""

from __future__ import annotations

import numpy as np
import pytest

from engine.inference.loader import engine_class
from knowledge_base import transforms as tf
from knowledge_base.facts import Candidate, Episode, Transform, Yield
from knowledge_base.space import Parameter, ParameterSpace
from rules import generation
from tests.rules.working_memory import bare_engine, turns_drawn

CLS, _ = engine_class()


def _globals(rule: str) -> dict:
    """The globals of the loaded rule file that holds ``rule`` (CLS's own copy)."""
    for k in CLS.__mro__:
        f = k.__dict__.get(rule)
        if f is not None:
            return f._wrapped.__globals__
    raise KeyError(rule)


def _high_moves(space, gains):
    """(change, gain) pairs that move every channel's high threshold by +-1 scale."""
    hi = [p.name for p in space.channel].index("high")
    out = []
    for sign, gain in gains:
        off = [0.0] * len(space.channel)
        off[hi] = sign * space.channel[hi].scale
        out.append((tf.Change("move", (tuple(off),)), gain))
    return out


# ------------------------------------------------------------------ the leaning

def test_leaning_learns_which_way_a_parameter_pays(space):
    # high lowered and gained twice, raised and lost three times: down pays.
    known = _high_moves(space, [(-1, 0.02), (-1, 0.01), (1, -0.03), (1, -0.01), (1, -0.02)])
    lean = tf.leaning(space, known)
    names = [p.name for p in space.channel]
    up = dict(zip(names, lean.channel))
    assert lean.votes == 5
    assert up["high"] == pytest.approx(1 / 7)       # Beta(1 + 0 up, 1 + 5 down)
    assert up["sigma"] == up["low"] == 0.5          # never moved: the prior
    assert "from 5 transforms" in lean.text(space)


def test_per_channel_leaning_tells_the_finest_channel_from_the_coarser(space):
    # two-channel moves of sigma: raising the coarse one pays, raising the fine one loses
    sg = [p.name for p in space.channel].index("sigma")
    step = [0.0] * len(space.channel)
    step[sg] = space.channel[sg].scale
    zero = (0.0,) * len(space.channel)
    known = [(tf.Change("move", (tuple(step), zero)), 0.02)] * 3 + \
            [(tf.Change("move", (zero, tuple(step))), -0.02)] * 3
    lean = tf.leaning(space, known, per_channel=True)
    assert lean.channel[sg] == pytest.approx(4 / 8)            # pooled: three up, three down
    finest, coarser = lean.for_channel(1, 2), lean.for_channel(0, 2)
    assert finest[sg] == pytest.approx((2 * 0.5 + 0) / (2 + 3))   # down pays in the finest
    assert coarser[sg] == pytest.approx((2 * 0.5 + 3) / (2 + 3))  # up pays in the coarser
    assert lean.for_channel(0, 3) == lean.channel               # no votes at that place
    assert tf.leaning(space, known).for_channel(1, 2) == lean.channel
    assert "finest: " in lean.text(space) and "finest - 1: " in lean.text(space)


def test_leaning_ignores_structural_changes_and_zero_gains(space):
    known = [(tf.Change("remove", at=1), 0.05)] + _high_moves(space, [(1, 0.0)])
    lean = tf.leaning(space, known)
    assert lean.votes == 0 and set(lean.channel) == {0.5}


def test_leaning_covers_shared_parameters_of_a_flat_space():
    flat = ParameterSpace(name="flat", channel=(), shared=(Parameter("x", 0.0, 10.0),
                                                           Parameter("y", -1.0, 1.0)))
    known = [(tf.Change("move", (), (1.0, 0.0)), -0.1), (tf.Change("move", (), (-1.0, 0.2)), 0.1)]
    lean = tf.leaning(flat, known)
    assert lean.channel == () and lean.shared[0] == pytest.approx(1 / 4)
    assert lean.shared[1] == pytest.approx(2 / 3)


# ------------------------------------------------------------------- the sweep

def test_a_sweep_moves_every_channel_alike_at_any_channel_count(space):
    sweep = tf.Change("sweep", offset=(0.0, 0.0, -1.0))
    assert not sweep.structural
    for text, want in (("1.0-2.0-5.0", "1.0-2.0-4.0"),
                       ("2.4-2.0-5.0/1.0-1.0-3.0", "2.4-2.0-4.0/1.0-1.0-2.0")):
        assert tf.apply(space, space.parse(text), sweep) == space.parse(want)
    ch, sh = tf.parameter_steps(space, sweep)
    assert ch[2] == pytest.approx(-1.0 / space.channel[2].scale) and ch[0] == ch[1] == 0
    assert tf.similar(space, sweep, tf.Change("sweep", offset=(0.0, 0.0, -1.5)))
    assert not tf.similar(space, sweep, tf.Change("sweep", offset=(0.0, 0.0, 1.0)))
    assert "every channel" in sweep.text()


def test_rule7_search_leans_down_where_down_paid(space, monkeypatch):
    """With high's P(up pays) at 0.05, rule 7's sweeps and channel moves lower it far more
    often than they raise it; without a lean they go both ways."""
    monkeypatch.setattr(generation, "SWEEP_SHARE", 0.5)
    hi = [p.name for p in space.channel].index("high")
    lean = tf.Leaning((0.5, 0.5, 0.05), ())
    ref = space.parse("2.4-2.0-9.0/1.0-2.0-9.0")

    def signs(lean, seed):
        rng = np.random.default_rng(seed)
        out = []
        for _ in range(60):
            found = generation.random_transform_search(space, ref, None, [], [ref], 1.5,
                                                       rng, lean)
            steps = tf.parameter_steps(space, found[1])
            if steps is not None and abs(steps[0][hi]) > 1e-9:
                out.append(steps[0][hi] < 0)
        return out

    leant, plain = signs(lean, 1), signs(None, 1)
    assert sum(leant) >= 0.8 * len(leant)
    assert 0.25 * len(plain) <= sum(plain) <= 0.75 * len(plain)


def test_rule7_leans_on_the_runs_transforms_when_told(space, monkeypatch):
    monkeypatch.setitem(_globals("rule7_random_transform"), "LEAN", True)
    eng = bare_engine(CLS, space, seed=3, radius=3.0, pool=1)
    p = space.parse("2.4-2.0-9.0")
    eng.assert_fact(Candidate(cid=1, params=p, text=space.format(p), origin="seed", n=6,
                              mean=0.5, m2=5e-4, var=1e-4, well_tested=True))
    for k, (change, gain) in enumerate(_high_moves(space, [(-1, 0.02), (1, -0.03)])):
        eng.assert_fact(Transform(parent=50 + k, child=60 + k, rule="rule7_random_transform",
                                  change=change, kind="move", size=1.0, gain=gain))
    eng.next_cid = 100
    eng.assert_fact(Episode(eid=1, step="random", ref=1, turn="generation"))
    eng.run()
    notes = " ".join(n for f in eng.firings for n in f.notes)
    assert "leaning on P(up pays)" in notes and "high 0.25" in notes
    assert eng.candidate(100)["origin"] == "rule7_random_transform"


# ------------------------------------------------------------ turns, "top" reading

def _turn_engine(space, children_top: bool):
    eng = bare_engine(CLS, space, seed=0, radius=3.0, pool=6)
    eng.rule_files = {"rule7_random_transform": "generation.py",
                      "domain_blur_slow_channel": "domain.py"}
    texts = ["1.0-2.0-5.0", "1.4-2.0-5.0", "1.8-2.0-5.0", "2.2-2.0-5.0", "2.6-2.0-5.0",
             "3.0-2.0-5.0"]
    # the domain group's two children (C1, C2) are the best two (the top third of six) and
    # Table 5.2's (C3, C4) the worst two, or the other way round
    scores = [0.9, 0.8, 0.3, 0.2, 0.5, 0.4] if children_top else [0.3, 0.2, 0.9, 0.8, 0.5, 0.4]
    for cid, (text, score) in enumerate(zip(texts, scores), start=1):
        p = space.parse(text)
        origin = ("domain_blur_slow_channel" if cid <= 2 else
                  "rule7_random_transform" if cid <= 4 else "seed")
        eng.assert_fact(Candidate(cid=cid, params=p, text=space.format(p), origin=origin,
                                  n=6, mean=score, m2=5e-4, var=1e-4, well_tested=True))
    # by the share of better children the domain group never pays, Table 5.2 always does
    eng.assert_fact(Yield(rule="domain_blur_slow_channel", group="domain", made=2, tested=2,
                          better=0))
    eng.assert_fact(Yield(rule="rule7_random_transform", group="generation", made=2,
                          tested=2, better=2))
    return eng


@pytest.mark.parametrize("children_top", [True, False])
def test_the_top_reading_counts_children_in_the_top_third(space, monkeypatch, children_top):
    monkeypatch.setitem(_globals("allot_generation_turn"), "MEASURE", "top")
    eng = _turn_engine(space, children_top)
    groups = _globals("allot_generation_turn")["generating_groups"](eng)
    top = _globals("allot_generation_turn")["group_top"](eng, groups)
    assert top == ({"generation": 0, "domain": 2} if children_top else
                   {"generation": 2, "domain": 0})
    drawn = turns_drawn(eng, 30)
    assert all("in the top third" in firing.notes[0] for _, firing in drawn)
    turns = [turn for turn, _ in drawn]
    # the group whose children stand in the top third gets most turns, and neither starves
    assert turns.count("domain") > 15 if children_top else turns.count("domain") < 15
    assert {"domain", "generation"} <= set(turns)


@pytest.mark.parametrize("lean", ["known", "children"])
def test_rule7s_lean_reads_transforms_or_every_tested_child(space, monkeypatch, lean):
    """"known" learns only from Transform facts (none here: C2 is not well-tested);
    "children" also from a child with two tiles in common with its parent."""
    from engine.statistics.blocked import BlockedScores
    monkeypatch.setitem(_globals("rule7_random_transform"), "LEAN", lean)
    eng = bare_engine(CLS, space, seed=3, radius=3.0, pool=2)
    eng.images = ["i0", "i1", "i2"]
    eng.scores = BlockedScores(eng.images)
    for cid, text, parent, wt, qs in ((1, "2.4-2.0-9.0", 0, True, [0.5, 0.4, 0.6]),
                                      (2, "2.4-2.0-6.5", 1, False, [0.6, 0.5])):
        p = space.parse(text)
        eng.assert_fact(Candidate(cid=cid, params=p, text=space.format(p), origin="seed",
                                  parent=parent, n=len(qs), mean=float(np.mean(qs)),
                                  m2=1e-4 if wt else 1.0, var=1e-4 if wt else 1.0,
                                  well_tested=wt))
        for image, q in zip(eng.images, qs):
            eng.scores.add(cid, image, q)
    eng.next_cid = 100
    eng.assert_fact(Episode(eid=1, step="random", ref=1, turn="generation"))
    eng.run()
    notes = " ".join(n for f in eng.firings for n in f.notes)
    # C1 -> C2 lowered high and gained 0.1 on both common tiles: one vote for down
    want = "high 0.33 from 1 transforms" if lean == "children" else "from 0 transforms"
    assert want in notes
