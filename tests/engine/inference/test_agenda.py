"""The engine's agenda: total order, exact removal (EXPERTA.md defect 1)."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from engine.inference.agenda import TotalOrderStrategy
from knowledge_base.expert import AS, Fact, KnowledgeEngine, Rule


class Token(Fact):
    pass


def _engine(saliences: list[int], strategy):
    attrs = {"__strategy__": strategy}
    for i, sal in enumerate(saliences):
        def action(self, f, i=i):
            self.fired.append((i, f["k"]))
            self.retract(f)  # a stale activation would retract it again: IndexError
        action.__name__ = f"r{i}"
        attrs[f"r{i}"] = Rule(AS.f << Token(), salience=sal)(action)
    cls = type("TieEngine", (KnowledgeEngine,), attrs)
    eng = cls()
    eng.fired = []
    return eng


@settings(max_examples=150, deadline=None)
@given(
    rules=st.integers(min_value=3, max_value=9),
    levels=st.integers(min_value=1, max_value=2),
    facts=st.integers(min_value=1, max_value=4),
    data=st.data(),
)
def test_ties_never_fire_on_retracted_facts(rules, levels, facts, data):
    # Few saliences, few facts, many rules: every fact activates every rule with
    # an equal (salience, fact ids) key, the case DepthStrategy's removal misses.
    saliences = [data.draw(st.integers(0, levels - 1)) for _ in range(rules)]
    eng = _engine(saliences, TotalOrderStrategy)
    eng.reset()
    for k in range(facts):
        eng.declare(Token(k=k))
    eng.run()
    assert sorted(k for _, k in eng.fired) == list(range(facts))


def test_order_is_salience_then_recency():
    eng = _engine([5, 1, 9], TotalOrderStrategy)
    eng.reset()
    eng.declare(Token(k=0))
    eng.run()
    assert eng.fired == [(2, 0)]  # the highest salience takes the only fact


def test_newest_fact_fires_first_at_equal_salience():
    eng = _engine([3], TotalOrderStrategy)
    eng.reset()
    for k in range(4):
        eng.declare(Token(k=k))
    eng.run()
    assert [k for _, k in eng.fired] == [3, 2, 1, 0]

