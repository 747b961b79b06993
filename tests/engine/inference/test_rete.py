"""engine/inference/rete.py: experta's Rete with its fast paths fires exactly as without them."""

from __future__ import annotations

from engine.algorithms.analytic import AnalyticEvaluator
from engine.inference import rete
from engine.run.tuning import TuneConfig, Tuner
from knowledge_base.expert import MATCH, TEST, Fact, KnowledgeEngine, L, P, Rule
from knowledge_base.store import Store


def _firings(space, path, width: int) -> list[tuple]:
    store = Store.open(path)
    try:
        out = Tuner(TuneConfig(budget=120, seed=4, width=width), AnalyticEvaluator(space),
                    store).run()
        return [(f.fire, f.rule, f.facts, f.bindings, f.note) for f in store.firings(out.run)]
    finally:
        store.close()


def test_fast_paths_fire_as_experta_does(space, tmp_path):
    fast = {w: _firings(space, tmp_path / f"fast{w}.db", w) for w in (1, 3)}
    rete.uninstall()
    try:
        slow = {w: _firings(space, tmp_path / f"slow{w}.db", w) for w in (1, 3)}
    finally:
        rete.install()
    for w in (1, 3):
        assert len(fast[w]) > 300
        assert fast[w] == slow[w]


class _Reading(Fact):
    pass


class _Echo(Fact):
    pass


def _matches(fast: bool) -> list:
    """What a few alpha-network corners (a NaN bound to a variable, a variable bound
    twice in one pattern, a literal, a predicate, a negated literal, a TEST) fire."""

    class Corners(KnowledgeEngine):
        @Rule(_Reading(v=MATCH.v, w=MATCH.v))
        def same(self, v):
            self.seen.append(("same", v))

        @Rule(_Reading(v=MATCH.v, kind="a"), TEST(lambda v: v > 1))
        def big_a(self, v):
            self.seen.append(("big_a", v))

        @Rule(_Reading(v=P(lambda x: x == x) & MATCH.v, kind=~L("a")), _Echo(v=MATCH.v))
        def echoed(self, v):
            self.seen.append(("echoed", v))

    if not fast:
        rete.uninstall()
    try:
        eng = Corners()
        eng.seen = []
        eng.reset()
        nan = float("nan")
        for fact in (_Reading(v=nan, w=nan, kind="a"), _Reading(v=2, w=2, kind="a"),
                     _Reading(v=3, w=4, kind="b"), _Reading(v=1, w=1, kind="b"),
                     _Echo(v=3), _Echo(v=nan), _Echo(v=1)):
            eng.declare(fact)
        eng.run()
        eng.retract(eng.facts[2])
        eng.declare(_Reading(v=5, w=5, kind="a"))
        eng.run()
        return eng.seen
    finally:
        if not fast:
            rete.install()


def test_alpha_network_corners_match_as_experta_does():
    # The same firings; their order among equal-salience rules follows experta's network
    # layout, which depends on the ids of the checks, so it is compared as a set.
    fast = sorted(_matches(True))
    assert fast == sorted(_matches(False))
    assert ("same", 2) in fast and ("echoed", 3) in fast and ("big_a", 5) in fast
    assert not any(v != v for _, v in fast)   # experta never binds a NaN to a variable


class _Left(Fact):
    pass


class _Right(Fact):
    pass


def _joins(fast: bool) -> list:
    """What a few join corners fire: a shared variable whose values are of mixed types
    (1, True, 1.0, a frozen dict, a tuple), a join with no shared variable (every pair),
    a negated binding on the right port, and retractions on both ports."""

    class Joins(KnowledgeEngine):
        @Rule(_Left(k=MATCH.k, tag=MATCH.tag), _Right(k=MATCH.k, name=MATCH.name))
        def shared(self, k, tag, name):
            self.seen.append(("shared", repr(k), tag, name))

        @Rule(_Left(tag=MATCH.tag), _Right(name=MATCH.name), TEST(lambda tag: tag != "x"))
        def cross(self, tag, name):
            self.seen.append(("cross", tag, name))

        @Rule(_Left(k=MATCH.k, tag=MATCH.tag), _Right(k=~MATCH.k, name=MATCH.name))
        def unequal(self, k, tag, name):
            self.seen.append(("unequal", repr(k), tag, name))

    if not fast:
        rete.uninstall()
    try:
        eng = Joins()
        eng.seen = []
        eng.reset()
        values = (1, True, 1.0, {"a": 1}, (2, 3), "s", None)
        for i, v in enumerate(values):
            eng.declare(_Left(k=v, tag=f"l{i}"))
        eng.run()
        for i, v in enumerate(values):
            eng.declare(_Right(k=v, name=f"r{i}"))
        eng.run()
        eng.seen.append("--")
        eng.retract(eng.facts[1])        # the first _Left
        eng.retract(eng.facts[len(values) + 2])   # the second _Right
        eng.declare(_Left(k=1, tag="x"))
        eng.declare(_Right(k=(2, 3), name="again"))
        eng.run()
        return eng.seen
    finally:
        if not fast:
            rete.install()


def test_join_corners_match_as_experta_does():
    fast = _joins(True)
    slow = _joins(False)
    cut_fast, cut_slow = fast.index("--"), slow.index("--")
    assert sorted(fast[:cut_fast]) == sorted(slow[:cut_slow])
    assert sorted(fast[cut_fast:], key=repr) == sorted(slow[cut_slow:], key=repr)
    assert ("shared", "1", "l0", "r2") in fast      # 1 joins 1.0 (equal, and unequal types)
    assert ("shared", "(2, 3)", "x", "again") not in fast
    assert any(s[0] == "cross" for s in fast) and any(s[0] == "unequal" for s in fast)


def _symmetric(fast: bool) -> list:
    """Two patterns of one class join the facts {f1, f2} twice (a=1, b=2 and a=2, b=1):
    a join below them, and the rule's conflict set node, hold two tokens of the same
    facts.  Retracting f1 must take both out (the fast paths' memories keyed by facts
    alone kept one of them, and the retraction failed with a KeyError)."""

    class Symmetric(KnowledgeEngine):
        @Rule(_Left(k=MATCH.a), _Left(k=MATCH.b), _Right(name=MATCH.c),
              TEST(lambda a, b: a != b))
        def pair(self, a, b, c):
            self.seen.append(("pair", a, b, c))

        @Rule(_Left(k=MATCH.a), _Right(name=MATCH.c))
        def single(self, a, c):
            self.seen.append(("single", a, c))

    if not fast:
        rete.uninstall()
    try:
        eng = Symmetric()
        eng.seen = []
        eng.reset()
        first = eng.declare(_Left(k=1))
        eng.declare(_Left(k=2))
        eng.declare(_Right(name="r0"))
        eng.run()
        eng.seen.append("--")
        eng.retract(first)
        eng.declare(_Right(name="r1"))
        eng.declare(_Left(k=3))
        eng.run()
        return eng.seen
    finally:
        if not fast:
            rete.install()


def test_symmetric_patterns_match_as_experta_does():
    fast = _symmetric(True)
    slow = _symmetric(False)
    cut_fast, cut_slow = fast.index("--"), slow.index("--")
    assert sorted(fast[:cut_fast]) == sorted(slow[:cut_slow])
    assert sorted(fast[cut_fast + 1:]) == sorted(slow[cut_slow + 1:])
    assert ("pair", 1, 2, "r0") in fast and ("pair", 2, 1, "r0") in fast
    assert ("pair", 3, 2, "r1") in fast and ("pair", 2, 3, "r1") in fast
    assert not any(s[0] == "pair" and 1 in s[1:3] for s in fast[cut_fast + 1:])
