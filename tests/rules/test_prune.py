"""The prune-and-re-tune rules (rules/prune.py) on hand-built working
memory: each proposes when it should and not otherwise, on the stereo space and on a space
without channels; the child's step is recorded as a Transform."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

from engine.inference.loader import engine_class
from engine.statistics.blocked import BlockedScores
from knowledge_base import transforms as tf
from knowledge_base.facts import Candidate, Episode, NewlyWellTested, Transform, Yield
from knowledge_base.space import Parameter, ParameterSpace
from tests.rules.working_memory import bare_engine

RULE_FILE = Path(__file__).resolve().parents[2] / "rules" / "prune.py"
_spec = importlib.util.spec_from_file_location("builtin_prune", RULE_FILE)
pr = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(pr)

CLS, INFOS = engine_class()
THREE = "3.0-2.0-5.0/1.0-2.0-5.0/0.4-2.0-5.0"

FLAT = ParameterSpace(name="flat", channel=(),
                      shared=(Parameter("x", 0.0, 10.0, default=2.0),
                              Parameter.log_scale("rate", 0.001, 1.0, default=0.01)),
                      named={"start": ":x=2.0,rate=0.01"})


def _engine(space, cands, *, seed=0):
    """``cands``: (cid, text, score, well_tested, origin)."""
    eng = bare_engine(CLS, space, seed=seed, radius=1.5, pool=len(cands))
    for cid, text, score, wt, origin in cands:
        p = space.parse(text)
        eng.assert_fact(Candidate(cid=cid, params=p, text=space.format(p), origin=origin,
                                  n=8, mean=score, m2=7e-6 if wt else 7.0,
                                  var=1e-6 if wt else 1.0, well_tested=wt))
    eng.next_cid = 100
    eng.rule_files = {r.name: r.file.rsplit("/", 1)[-1] for r in INFOS}
    return eng


def _fired(eng):
    return [f.rule for f in eng.firings]


def _notes(eng):
    return " ".join(n for f in eng.firings for n in f.notes)


# ------------------------------------------------------------ prune_channel

def test_prune_removes_the_finest_channel_of_a_well_tested_reference(space):
    eng = _engine(space, [(1, THREE, 0.10, True, "seed")])
    eng.assert_fact(Episode(eid=1, step="widest", ref=1, turn="prune"))
    eng.run(50)
    assert "prune_channel" in _fired(eng)
    new = eng.candidate(100)
    assert new["origin"] == "prune_channel" and new["parent"] == 1
    assert new["text"] == "3.0-2.0-5.0/1.0-2.0-5.0"
    assert eng.ledger.made_by[100] == tf.Change("remove", at=2)


def test_prune_takes_the_next_removal_when_one_is_explored(space):
    eng = _engine(space, [(1, THREE, 0.10, True, "seed"),
                          (2, "3.0-2.0-5.0/1.0-2.0-5.0", 0.09, False, "seed")])
    eng.assert_fact(Episode(eid=1, step="widest", ref=1, turn="prune"))
    eng.run(50)
    assert eng.candidate(100)["text"] == "3.0-2.0-5.0/0.4-2.0-5.0"


def test_prune_says_so_when_every_removal_is_explored_and_table_5_2_goes_on(space):
    eng = _engine(space, [(1, "3.0-2.0-5.0/1.0-2.0-5.0", 0.10, True, "seed"),
                          (2, "3.0-2.0-5.0", 0.09, False, "seed"),
                          (3, "1.0-2.0-5.0", 0.09, False, "seed")])
    eng.assert_fact(Episode(eid=1, step="widest", ref=1, turn="prune"))
    eng.run(50)
    fired = _fired(eng)
    assert "prune_channel" in fired and "rule4_widest_neighbour" not in fired[:1]
    assert "every one of C1's 2 single-channel removals lands on explored ground" in _notes(eng)
    new = eng.candidate(100)
    assert new is None or new["origin"] != "prune_channel"


def test_prune_leaves_a_one_channel_reference_and_other_groups_turns(space):
    eng = _engine(space, [(1, "1.3-2.0-5.0", 0.10, True, "seed")])
    eng.assert_fact(Episode(eid=1, step="widest", ref=1, turn="prune"))
    eng.run(50)
    assert "prune_channel" not in _fired(eng)
    eng = _engine(space, [(1, THREE, 0.10, True, "seed")])
    eng.assert_fact(Episode(eid=1, step="widest", ref=1, turn="domain"))
    eng.run(50)
    assert "prune_channel" not in _fired(eng)
    eng = _engine(space, [(1, THREE, 0.10, False, "seed")])
    eng.assert_fact(Episode(eid=1, step="widest", ref=1, turn="prune"))
    eng.run(50)
    assert "prune_channel" not in _fired(eng)


# ------------------------------------------------------------ retune_pruned

def test_retune_moves_the_best_pruned_candidate_a_long_way(space):
    eng = _engine(space, [(1, THREE, 0.10, True, "seed"),
                          (2, "3.0-2.0-5.0/1.0-2.0-5.0", 0.06, False, "prune_channel"),
                          (3, "3.0-2.0-5.0/0.4-2.0-5.0", 0.07, False, "prune_channel")])
    eng.assert_fact(Yield(rule="prune_channel", group="prune", made=2))
    eng.assert_fact(Episode(eid=1, step="select", turn="prune"))
    eng.run(50)
    assert _fired(eng)[:2] == ["retune_pruned", "admit_proposal"]
    new = eng.candidate(100)
    assert new["origin"] == "retune_pruned" and new["parent"] == 3
    old, moved = space.parse("3.0-2.0-5.0/0.4-2.0-5.0"), new["params"]
    assert moved.n_channels == 2
    ratios = {round(b / a, 3) for ca, cb in zip(old.channels, moved.channels)
              for a, b in zip(ca, cb) if a != b}
    assert ratios and ratios <= {2.0, 0.5}, ratios
    assert eng.ledger.made_by[100] == tf.move(space, old, moved)
    assert "re-tuning what is left after a channel was removed" in _notes(eng)


def test_retune_waits_for_a_removal_and_keeps_to_its_share(space):
    # a 3-channel seed only: nothing was pruned, rule 1 takes the episode
    eng = _engine(space, [(1, THREE, 0.10, True, "seed")])
    eng.assert_fact(Episode(eid=1, step="select", turn="prune"))
    eng.run(3)
    assert "rule1_select_reference" in _fired(eng)
    assert eng.candidate(100) is None or eng.candidate(100)["origin"] != "retune_pruned"
    # two re-tunes for one removal already: no third
    eng = _engine(space, [(1, THREE, 0.10, True, "seed"),
                          (2, "3.0-2.0-5.0/1.0-2.0-5.0", 0.06, False, "prune_channel")])
    eng.assert_fact(Yield(rule="prune_channel", group="prune", made=1))
    eng.assert_fact(Yield(rule="retune_pruned", group="prune", made=2))
    eng.assert_fact(Episode(eid=1, step="select", turn="prune"))
    eng.run(3)
    assert "rule1_select_reference" in _fired(eng)
    # and another group's turn
    eng = _engine(space, [(2, "3.0-2.0-5.0/1.0-2.0-5.0", 0.06, True, "prune_channel")])
    eng.assert_fact(Yield(rule="prune_channel", group="prune", made=1))
    eng.assert_fact(Episode(eid=1, step="select", turn="generation"))
    eng.run(1)
    assert _fired(eng) == ["rule1_select_reference"]


def test_the_pruned_child_becomes_a_remove_transform_once_both_are_well_tested(space):
    images = [f"i{k}" for k in range(6)]
    eng = _engine(space, [(1, THREE, 0.10, True, "seed")])
    eng.images, eng.scores = images, BlockedScores(images)
    eng.assert_fact(Episode(eid=1, step="widest", ref=1, turn="prune"))
    eng.run(50)
    assert eng.candidate(100)["origin"] == "prune_channel"
    for k, image in enumerate(images):
        eng.scores.add(1, image, 0.10 + 0.001 * k)
        eng.scores.add(100, image, 0.09 + 0.001 * k)
    # tested but not yet well-tested: no Transform
    eng.change(eng.candidate(100), n=6, mean=0.09, m2=5.0, var=1.0)
    eng.assert_fact(NewlyWellTested(cid=100))
    eng.run(5)
    assert not list(eng.all_facts(Transform))
    eng.change(eng.candidate(100), well_tested=True, m2=5e-6, var=1e-6)
    eng.assert_fact(NewlyWellTested(cid=100))
    eng.run(5)
    [t] = list(eng.all_facts(Transform))
    assert (t["parent"], t["child"], t["rule"], t["kind"]) == (1, 100, "prune_channel", "remove")
    assert t["change"] == tf.Change("remove", at=2) and math.isclose(t["gain"], -0.01)
    y = next(f for f in eng.all_facts(Yield) if f["rule"] == "prune_channel")
    assert (y["group"], y["made"], y["tested"], y["better"]) == ("prune", 1, 1, 0)


# ------------------------------------------------------------ helpers, a flat space

def test_long_values_on_each_kind_of_parameter():
    lin = Parameter("t", 0.0, 255.0, resolution=0.1)
    assert pr.long_value(lin, 2.0, up=False) == 1.0 and pr.long_value(lin, 2.0, up=True) == 4.0
    assert pr.long_value(lin, 0.0, up=True) > 0  # a zero threshold can grow
    neg = Parameter("d", -5.0, 5.0)
    assert pr.long_value(neg, -1.0, up=False) == -1.0 - pr.LONG_SCALES * neg.scale
    log = Parameter.log_scale("r", 0.001, 1.0)
    assert math.isclose(pr.long_value(log, -2.0, up=True), -2.0 + math.log10(pr.LONG_FACTOR))
    cat = Parameter.categorical("c", ("a", "b"))
    assert pr.long_value(cat, 0.0, up=True) is None


def test_long_moves_of_the_stereo_space_cover_channel_pair_and_parameter(space):
    moves = dict(pr.long_moves(space, space.parse("1.0-2.0-5.0")))
    assert space.format(moves["channel 1's low/high ÷2"]) == "1.0-1.0-2.5"
    assert space.format(moves["channel 1 ×2"]) == "2.0-4.0-10.0"
    assert space.format(moves["channel 1's sigma ÷2"]) == "0.5-2.0-5.0"
    assert all(p != space.parse("1.0-2.0-5.0") for p in moves.values())


def test_a_space_without_channels_gets_flat_long_moves():
    eng = _engine(FLAT, [(1, "start", 0.5, True, "seed")])
    eng.assert_fact(Episode(eid=1, step="select", turn="prune"))
    eng.run(50)
    assert _fired(eng)[:2] == ["retune_pruned", "admit_proposal"]
    new = eng.candidate(100)
    assert new["params"].n_channels == 0 and new["params"] != FLAT.parse("start")
    assert "a candidate that cannot lose a channel" in _notes(eng)
    assert "prune_channel" not in _fired(eng)


def test_the_file_reaches_the_host_only_through_its_contract():
    import ast

    from knowledge_base.host import MEMBERS

    tree = ast.parse(RULE_FILE.read_text(encoding="utf-8"))
    own = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
    used = {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)
            and isinstance(n.value, ast.Name) and n.value.id == "self" and n.attr not in own}
    assert used and used <= MEMBERS, used - MEMBERS
    assert not [n for n in ast.walk(tree) if isinstance(n, ast.Assign) and any(
        isinstance(t, ast.Attribute) and isinstance(t.value, ast.Name) and t.value.id == "self"
        for t in n.targets)]


def test_the_file_is_built_in_and_can_be_left_out():
    assert {"prune_channel", "retune_pruned"} <= {r.name for r in INFOS}
    assert not {"prune_channel", "retune_pruned"} & {r.name for r in engine_class((), ["prune"])[1]}
