"""The facts of working memory (knowledge_base/facts.py): one declaration per field,
checked when a fact is built, refused with a line naming the fact, field and value."""

from __future__ import annotations

import math
import re

import pytest

from knowledge_base import facts
from knowledge_base.expert import MATCH, Field
from knowledge_base.facts import (
    FACT_CLASSES,
    Action,
    Candidate,
    Deadline,
    FactError,
    Result,
    Stage,
    Survey,
)
from knowledge_base.space import Params

P = Params(((1.0, 2.0, 5.0),))


def test_each_field_is_declared_once_and_its_type_derived_from_the_declaration():
    for cls in FACT_CLASSES:
        declared = {n for n, f in cls.__fields__.items() if isinstance(f, Field)}
        assert declared and set(cls._types) == declared, cls.__name__
        for name, want in cls._types.items():
            kinds = want if isinstance(want, tuple) else (want,)
            assert all(isinstance(k, type) for k in kinds), f"{cls.__name__}.{name}"
    assert Candidate._types["params"] is Params and Stage._types["last"] is bool


@pytest.mark.parametrize("build, words", [
    (lambda: Stage(index="0", name="p", guidance="g", tests=1, n=1), r"Stage\.index = '0'"),
    (lambda: Stage(index=0, name="p", guidance="g", tests=-1, n=1), "must be >= 0"),
    (lambda: Action(kind="dance"), "one of test, generate, advance, terminate"),
    (lambda: Candidate(cid=1, params=P, text="t", origin="seed", n=True), "expected int"),
    (lambda: Candidate(cid=1, params="1-2-5", text="t", origin="seed"), "expected Params"),
    (lambda: Result(cid=1, image="a", seq=1, quality=math.nan), "a finite number"),
    (lambda: Deadline(budget=10, used=0, unit="hours"), "'tests' or 'seconds'"),
    (lambda: Stage(index=0, name="p", guidance="g", tests=1, n=1, colour="red"),
     r"Stage has no field 'colour' \(fields: "),
])
def test_a_wrong_value_is_refused_naming_fact_field_and_value(build, words):
    with pytest.raises(FactError, match=words) as err:
        build()
    assert "\n" not in str(err.value)


def test_patterns_carry_constraints_unchecked():
    # A rule's pattern binds variables where values would go: not a wrong type.
    pattern = Stage(index=MATCH.index, tests=MATCH.tests)
    assert set(pattern) == {"index", "tests"}


def test_numbers_of_either_kind_and_defaults():
    d = Deadline(budget=2.5, used=0, unit="seconds")
    assert d["budget"] == 2.5 and d["used"] == 0
    c = Candidate(cid=3, params=P, text="1-2-5", origin="seed")
    assert "n" not in c  # defaults are experta's, filled when a rule reads them
    assert Candidate.__fields__["n"].default == 0 and math.isnan(
        Candidate.__fields__["var"].default)


def test_a_result_carries_its_diagnostics_but_the_trace_leaves_them_out():
    r = Result(cid=1, image="a", seq=4, quality=0.5, diagnostics={"edgels": 10.0})
    assert dict(r["diagnostics"]) == {"edgels": 10.0}
    assert Result._untraced == {"diagnostics"} and not Candidate._untraced


def test_survey_members_are_tuples():
    s = Survey(eid=1, ref=2, ref_mean=0.1, members=[[3, 0.2], [4, 0.05]], two_thirds=0.0,
               incumbent=2)
    assert s["members"] == ((3, 0.2), (4, 0.05))


def test_docstrings_name_only_fields_that_exist():
    """A fact's docstring names its fields as ``name``; each so named must exist
    (the Neighbor docstring once named a ``delta`` it did not have)."""
    words = re.compile(r"``([a-z][a-z_0-9]*)``")
    # Values and other names the docstrings quote: Action kinds, Deadline units, the
    # host's sync_deadline, diagnostics keys.
    known_not_fields = {"test", "generate", "advance", "terminate", "tests", "seconds",
                        "sync_deadline", "edgels", "ambiguous"}
    for cls in FACT_CLASSES:
        named = set(words.findall(cls.__doc__ or ""))
        stray = named - set(cls._types) - known_not_fields
        assert not stray, f"{cls.__name__} docstring names {sorted(stray)}"
    assert facts.Neighbor._types.keys() == {"a", "b", "distance"}


def _error_corners(space) -> list:
    """Facts built, declared and changed with good and bad values, as one list of outcomes."""
    from engine.inference.host import TeacherEngine
    from knowledge_base.expert import L

    params = space.parse("seed5")
    out = []

    def attempt(fn):
        try:
            got = fn()
            out.append(("ok", None if got is None else sorted(
                (str(k), repr(v)) for k, v in got.items())))
            return got
        except Exception as exc:  # the outcome compared, whatever it is
            out.append((type(exc).__name__, str(exc)))
            return None

    eng = TeacherEngine()
    eng.space = space
    eng.reset()

    def cand(cid):
        return eng.assert_fact(Candidate(cid=cid, params=params, text="t", origin="o"))

    attempt(lambda: eng.assert_fact(Candidate(cid=2, text="t", origin="o")))  # mandatory
    c = eng.change(cand(1), n=True)            # the schema lets a bool through for an int ...
    attempt(lambda: eng.change(c, mean=0.5))   # ... which the next copy refuses
    attempt(lambda: eng.change(cand(3), n="x"))
    c = attempt(lambda: eng.change(cand(4), foo=1))
    attempt(lambda: eng.change(c, n=1))
    attempt(lambda: eng.change(cand(6), n=L(1)))
    c = attempt(lambda: eng.change(cand(7), mean=float("nan")))
    attempt(lambda: eng.change(c, n=2))
    attempt(lambda: eng.change(cand(9), diagnostics={"a": [1, 2]}))
    survey = {"ref": 1, "ref_mean": 0.1, "members": [(1, 0.2)], "two_thirds": 0.0,
              "incumbent": 1}
    attempt(lambda: eng.change(eng.assert_fact(Survey(eid=2, **survey)), transforms=[1, 2]))
    attempt(lambda: eng.change(eng.assert_fact(Survey(eid=3, **survey)), members=[(2, 0.3)]))
    attempt(lambda: eng.assert_fact(Candidate(cid=9, params=params, text="t", origin="o")))
    attempt(lambda: eng.change(eng.assert_fact(Deadline(budget=10, used=0, unit="tests")),
                               used=-1))
    out.append(("facts", sorted(eng.facts)))
    return out


def test_validation_once_refuses_what_experta_refuses(space, monkeypatch):
    """A trusted fact skips experta's second validation; with no fact trusted (experta's
    own declare, copy and validate), every outcome and message is the same."""
    fast = _error_corners(space)
    for cls in vars(facts).values():
        if isinstance(cls, type) and issubclass(cls, facts.Checked):
            monkeypatch.setattr(cls, "_trustable", False)
    slow = _error_corners(space)
    assert fast == slow
    kinds = [k for k, _ in fast]
    assert kinds.count("FactError") >= 5 and "TypeError" in kinds


def _changes(space) -> list:
    """A candidate changed as a fold of results changes it, and a Deadline and a Survey:
    every fact made, as its items in order with their types, and what it leaves to check."""
    from engine.inference.host import TeacherEngine

    eng = TeacherEngine()
    eng.space = space
    eng.reset()
    c = eng.assert_fact(Candidate(cid=1, params=space.parse("seed5"), text="t", origin="o"))
    d = eng.assert_fact(Deadline(budget=10, used=0, unit="tests"))
    s = eng.assert_fact(Survey(eid=1, ref=1, ref_mean=0.1, members=[(1, 0.2)], two_thirds=0.0,
                               incumbent=1))
    made = []
    for k in range(1, 5):
        c = eng.change(c, n=k, mean=0.5 / k, m2=0.1 * k, var=math.nan if k < 2 else 0.2,
                       score=0.3, rvar=math.nan, failures=k // 3,
                       diagnostics={"edgels": 10.0 * k, "ch1.matched": k} if k % 2 else None,
                       exhausted=k == 4)
        c = eng.change(c, well_tested=k > 2)
        d = eng.change(d, issued=k, used=k, free=1)
        s = eng.change(s, members=((k, 0.1),), judged=(), place=k)
        made += [c, d, s]
    return [([(key, type(v).__name__, repr(v)) for key, v in f.items()],
             sorted(f.__dict__.get("_unchecked", [])), "_trusted" in f.__dict__) for f in made]


def test_a_change_in_one_step_makes_the_fact_copy_and_update_make(space, monkeypatch):
    """``Checked.replaced`` (the host's change in one step) makes the very fact experta's
    copy then update make: the same items in the same order, frozen the same way, the
    same values left for the next copy to check."""
    fast = _changes(space)
    monkeypatch.setattr(facts.Checked, "replaced", lambda self, values: None)
    slow = _changes(space)
    assert fast == slow
    assert any("frozendict" in str(items) for items, _, _ in fast)
