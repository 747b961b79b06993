"""Working memory: the facts TEACHER's rules reason about.

Facts hold summaries, not raw data.  The store keeps every raw test result;
working memory holds what the rules need to decide: the deadline, the stage,
each candidate's running statistics, pending actions, the result of the test
just finished (consumed as soon as it is folded into its candidate), the
neighbourhood relation among well-tested candidates, and the working facts of
a generation episode (Table 5.2).

Every fact class declares each field once, as an experta ``Field`` whose type
is also the type checked here: a value of the wrong type is refused when the
fact is built (FactError names the fact, the field and the value).
Patterns in rules build the same classes with constraints instead of values,
and those are not checked.  Missing mandatory fields are refused when the
fact is declared.
"""

from __future__ import annotations

import math
from numbers import Real

from knowledge_base.errors import TeacherError
from knowledge_base.expert import ConditionalElement as _CE
from knowledge_base.expert import Fact, Field, freeze, frozendict, frozenlist
from knowledge_base.space import Params
from knowledge_base.transforms import Change


class FactError(TeacherError):
    """A fact built with a value its field does not accept."""


_NUMBER = Real


def _is_constraint(value: object) -> bool:
    return isinstance(value, _CE)


class Checked(Fact):
    """A fact whose field types are checked when it is built.

    The accepted type of each field is the one its ``Field`` declares
    (``_types`` is derived from the declarations, never written by hand);
    subclasses may add ``_checks``: field name -> (predicate, what it must be).
    """

    _types: dict[str, type | tuple[type, ...]] = {}
    _checks: dict[str, tuple] = {}
    # Fields the firing record (the trace ``teacher why`` reads) leaves out, because
    # the store keeps them elsewhere (engine/inference/host.py's _fact_summary).
    _untraced: frozenset[str] = frozenset()
    _mandatory: tuple[str, ...] = ()
    _defaults: dict = {}
    _trustable = False
    _object_fields: tuple[str, ...] = ()
    _exact: dict[str, frozenset] = {}

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        cls._types = {name: f.validator._schema for name, f in cls.__fields__.items()
                      if isinstance(name, str)}
        # What lets a fact skip experta's second look at it (see _trust below): every
        # field's schema a type (schema then asks isinstance, as __init__ does), and no
        # field name that experta would take for a nested accessor.
        cls._mandatory = tuple(name for name, f in cls.__fields__.items() if f.mandatory)
        cls._defaults = {name: f.default for name, f in cls.__fields__.items()
                         if f.default is not Field.NODEFAULT and not callable(f.default)}
        cls._object_fields = tuple(name for name, want in cls._types.items() if want is object)
        # The types of value that pass each field's checks at sight (``replaced``): its
        # own type (a bool is no int here, as _check says), and int or float for a number.
        cls._exact = {name: frozenset({float, int} if want is _NUMBER else {want})
                      for name, want in cls._types.items()
                      if isinstance(want, type) and want is not object}
        cls._trustable = bool(cls._types) and all(
            isinstance(want, type) and "__" not in name.strip("_")
            for name, want in cls._types.items()) and len(cls._types) == len(cls.__fields__)

    def __init__(self, *args, **kwargs):
        if args:
            super().__init__(*args, **kwargs)
        else:
            # experta's Fact.__init__ without its merged dict and update(): each value
            # set through Fact.__setitem__ (which freezes it), as update() would.
            setitem = Fact.__setitem__
            for name, value in kwargs.items():
                setitem(self, name, value)
            self._Fact__defaults = {}
        trusted = self._trustable and not args
        types, checks = self._types, self._checks
        for name, value in kwargs.items():
            if name.startswith("_"):
                trusted = False
                continue
            want = types.get(name)
            if want is None:
                if types:
                    raise FactError(
                        f"{type(self).__name__} has no field {name!r} "
                        f"(fields: {', '.join(sorted(types))})"
                    )
                continue
            if isinstance(value, _CE):   # _is_constraint
                trusted = False
                continue
            # A value of exactly the field's type with no further check passes _check.
            if type(value) is not want or name in checks:
                self._check(name, value, want)
            if type(value) in _FREEZABLE and want is not object:
                trusted = False
        if trusted:
            self._trusted = True

    def __missing__(self, key):
        # A field left out reads as its default: what experta's Fact.__missing__ returns
        # for a default that is not callable, without its look-ups; anything else there.
        try:
            return self._defaults[key]
        except (KeyError, TypeError):
            return Fact.__missing__(self, key)

    def _check(self, name: str, value, want) -> None:
        if isinstance(value, bool) and bool not in _as_tuple(want):
            raise FactError(f"{type(self).__name__}.{name} = {value!r}: expected {_name(want)}")
        if not isinstance(value, want):
            raise FactError(f"{type(self).__name__}.{name} = {value!r}: expected {_name(want)}")
        check = self._checks.get(name)
        if check is not None and not check[0](value):
            raise FactError(f"{type(self).__name__}.{name} = {value!r}: must be {check[1]}")

    # ---------------------------------------------------------- validation once
    #
    # experta validates a fact again when it is declared (Fact.validate: each field's
    # schema, and the mandatory fields), and ``modify`` builds the changed fact by
    # copying the old one through the class (so __init__ checks every value again)
    # and then setting the new values, which only the schema sees, at declare.  A
    # fact whose values all passed __init__ here ("trusted") passes the schema too:
    # every schema is a type, checked with isinstance like here (schema even lets a
    # bool through for an int), and no value of a freezable type (dict, list, set)
    # is left for experta to unfreeze.  So for a trusted fact the second look is
    # kept only for what it can still refuse: the values set since the fact was
    # built (``_unchecked``: at declare, their schema; at the next copy, __init__'s
    # checks) and missing mandatory fields.  Anything else, or anything refused,
    # goes through experta's own code, so errors are the same as before.

    def __setitem__(self, key, value):
        Fact.__setitem__(self, key, value)
        d = self.__dict__
        d.pop("_validated", None)
        if "_trusted" in d:
            unchecked = d.get("_unchecked")
            if unchecked is None:
                unchecked = self._unchecked = []
            unchecked.append(key)

    def declarable(self) -> bool:
        """True when declaring this fact needs none of experta's checks for
        conditional elements or nested accessors (see TeacherEngine.declare)."""
        d = self.__dict__
        if "_trusted" not in d:
            return False
        if "_validated" in d:
            return True
        unchecked = d.get("_unchecked")
        if unchecked:
            for key in unchecked:
                if key not in self._types or _is_constraint(dict.get(self, key)):
                    return False
        return True

    def plain_keys(self) -> bool:
        """True when every key is a field's name (none of experta's special ``__x__``
        keys, such as ``__factid__``): what a trusted fact holds, unless a key was set
        since it was built."""
        d = self.__dict__
        if "_trusted" not in d or "__factid__" in self:
            return False
        unchecked = d.get("_unchecked")
        if unchecked:
            types = self._types
            for key in unchecked:
                if key not in types:
                    return False
        return True

    def validate(self):
        d = self.__dict__
        if "_trusted" not in d:
            return Fact.validate(self)
        if "_validated" in d:   # made by replaced(), which checked what this would
            return None
        for name in self._mandatory:
            if name not in self:
                return Fact.validate(self)
        unchecked = d.get("_unchecked")
        if unchecked:
            fields = self.__fields__
            types = self._types
            for name in unchecked:
                field = fields.get(name)
                if field is not None and name in self:
                    value = self[name]
                    if not isinstance(value, _UNFROZEN):
                        # The schema is a type (_trustable): schema's own test.
                        if isinstance(value, types[name]):
                            continue
                        return Fact.validate(self)
                    try:
                        field.validate(value)
                    except Exception:
                        return Fact.validate(self)
        return None

    def copy(self):
        d = self.__dict__
        cls = type(self)
        if "_trusted" not in d or cls.__init__ is not Checked.__init__:
            return Fact.copy(self)
        trusted = True
        unchecked = d.get("_unchecked")
        if unchecked:
            # __init__ would check these again (in item order): the others passed it.
            types = self._types
            for name, value in self.items():
                if name not in unchecked or not isinstance(name, str):
                    continue
                if name.startswith("_") or name not in types:
                    return Fact.copy(self)
                if _is_constraint(value):
                    return Fact.copy(self)
                want = types[name]
                self._check(name, value, want)
                if type(value) in _FREEZABLE and want is not object:
                    trusted = False
        new = cls.__new__(cls)
        for k, v in self.items():
            if not isinstance(k, str):
                return Fact.copy(self)
            if k.startswith("__") and k.endswith("__"):
                continue
            dict.__setitem__(new, k, v if type(v) in _KEPT else freeze(v))
        new._Fact__defaults = {}
        if trusted:
            new._trusted = True
        return new


    def replaced(self, values: dict):
        """The fact ``copy()`` then ``update(values)`` would make, checked as its declare
        would check it, in one step; or None where that path could refuse it or do
        anything else (the caller then takes that path, which says why).

        The new fact is what that path makes: the same items in the same order, frozen
        the same way, trusted, with ``values``' names left for the next copy to check
        (``_unchecked``), and already validated (``_validated``: its mandatory fields
        came from a declared fact, and each new value is an instance of its field's
        type, the schema's own test)."""
        d = self.__dict__
        cls = type(self)
        if "_trusted" not in d or cls.__init__ is not Checked.__init__:
            return None
        types, exact = self._types, self._exact
        unchecked = d.get("_unchecked")
        if unchecked:
            # What copy() checks again: the values set since this fact was built.
            checks = self._checks
            for name in unchecked:
                value = dict.get(self, name, _MISSING)
                ok = exact.get(name)
                if ok is not None and type(value) in ok and name not in checks:
                    continue   # what _check would pass
                want = types.get(name)
                if want is None:
                    return None
                if value is _MISSING:
                    continue
                if type(value) in _FREEZABLE and want is not object:
                    return None
                if isinstance(value, _CE):
                    return None
                try:
                    self._check(name, value, want)
                except FactError:
                    return None
        for name, value in values.items():
            ok = exact.get(name)
            if ok is not None and type(value) in ok:
                continue   # an instance of the field's type, not freezable
            want = types.get(name)
            if want is None:
                return None
            if want is object:
                if isinstance(value, _CE):
                    return None
                continue
            if type(value) in _FREEZABLE or not isinstance(value, want):
                return None
        new = cls.__new__(cls)
        dict.update(new, self)
        dict.pop(new, "__factid__", None)
        for name in self._object_fields:
            v = dict.get(new, name, _MISSING)
            if v is not _MISSING and type(v) not in _KEPT:
                dict.__setitem__(new, name, freeze(v))
        for name, value in values.items():
            dict.__setitem__(new, name, value if type(value) in _AS_FROZEN else freeze(value))
        new._Fact__defaults = {}
        new._trusted = True
        new._unchecked = list(values)
        new._validated = True
        return new


# What experta's freeze leaves as it is (engine/inference/rete.py), and the types it
# makes from dicts, lists and sets (which its validation unfreezes first).
_PLAIN = frozenset({int, float, str, bool, type(None), tuple})
_FREEZABLE = frozenset({dict, list, set, frozendict, frozenlist, frozenset})
# What a copy keeps as it is: the plain values, the immutable points and changes (freeze
# returns them as they are), and frozen mappings, which hold only frozen values once in a
# fact (freeze made them) and so would be rebuilt equal.
_KEPT = _PLAIN | {Params, Change, frozendict}
# What experta's Fact.__setitem__ sets as it is (engine/inference/rete.py's _fact_setitem).
_AS_FROZEN = _PLAIN | {Params}
_MISSING = object()
# What experta's unfreeze changes before the schema sees it (these and their subclasses).
_UNFROZEN = (dict, list, set, frozendict, frozenlist, frozenset)


def _as_tuple(t) -> tuple:
    return t if isinstance(t, tuple) else (t,)


def _name(t) -> str:
    return " or ".join(x.__name__ for x in _as_tuple(t))


def _finite(v) -> bool:
    return math.isfinite(v)


def _nonneg(v) -> bool:
    return v >= 0


class Deadline(Checked):
    """The testing resource: ``budget`` and ``used`` in ``unit`` (tests or seconds).

    ``issued`` counts tests issued so far (pending ones included); for a
    budget in tests it equals ``used``.  ``free`` is the number of evaluator
    slots free for a new test (the executor's ``width`` minus the tests in
    flight).  The counters are brought up to date once per test, when its
    result is folded (``sync_deadline``), which is what wakes the deciding
    rules: only they join on this fact.
    """

    budget = Field(_NUMBER, mandatory=True)
    used = Field(_NUMBER, mandatory=True)
    unit = Field(str, mandatory=True)
    issued = Field(int, default=0)
    free = Field(int, default=1)
    width = Field(int, default=1)
    _checks = {
        "budget": (lambda v: v > 0, "positive"),
        "used": (_nonneg, ">= 0"),
        "unit": (lambda v: v in ("tests", "seconds"), "'tests' or 'seconds'"),
    }


class Stage(Checked):
    """A stage G_i(g_i, t_i, n_i) of multistage testing (thesis 4.2).

    ``index`` 0 is the presample; ``tests`` is the stage's share of the budget
    (t_i), ``n`` the candidates it works with (n_i), ``opened`` the tests
    issued when it began (the tests it has spent are Deadline.issued minus
    ``opened``: one fact changes per test instead of two), ``start_pool`` the
    candidates it began with.
    """

    index = Field(int, mandatory=True)
    name = Field(str, mandatory=True)
    guidance = Field(str, mandatory=True)
    tests = Field(int, mandatory=True)
    n = Field(int, mandatory=True)
    opened = Field(int, default=0)
    start_pool = Field(int, default=0)
    last = Field(bool, default=False)
    _checks = {"tests": (_nonneg, ">= 0"), "n": (lambda v: v >= 1, ">= 1")}


class Candidate(Checked):
    """One parameter set in the pool and its running statistics.

    ``mean`` and ``m2`` are Welford's running mean and sum of squared
    deviations of the qualities seen; ``var`` = m2 / (n - 1).  ``alive`` is
    False once a stage boundary or a rule has dropped it; ``failures`` counts
    failed subtests (quality 0 in the statistics).  ``diagnostics`` maps the
    evaluator's internal numbers (``edgels``, ``ambiguous``, ``ch1.matched``
    ...) to their running means over the candidate's successful tests; domain
    rules read it.  ``exhausted``: it has been tested on every image of the database
    (another test would repeat one).  A candidate's score, its quality on the average
    image (engine/statistics/blocked.py), is not kept here: it moves with every result
    of every candidate, so rules read it from the model (the host's pool_statistics).
    ``score`` and ``rvar`` are only a snapshot of that score and of the candidate's
    residual variance (its qualities with the image effects removed) as they stood when
    its last result was folded, with the image effects as last fitted: what
    rules/well_tested.py's residual reading of "well-tested" reads (nan before the first
    result).
    """

    cid = Field(int, mandatory=True)
    params = Field(Params, mandatory=True)
    text = Field(str, mandatory=True)
    origin = Field(str, mandatory=True)
    parent = Field(int, default=0)
    n = Field(int, default=0)
    mean = Field(_NUMBER, default=0.0)
    m2 = Field(_NUMBER, default=0.0)
    var = Field(_NUMBER, default=math.nan)
    failures = Field(int, default=0)
    well_tested = Field(bool, default=False)
    alive = Field(bool, default=True)
    diagnostics = Field(object, default=None)
    exhausted = Field(bool, default=False)
    score = Field(_NUMBER, default=math.nan)
    rvar = Field(_NUMBER, default=math.nan)
    _checks = {"cid": (lambda v: v >= 1, ">= 1"), "n": (_nonneg, ">= 0"),
               "mean": (_finite, "finite")}


class Action(Checked):
    """A scheduler decision waiting to be carried out.

    kind: ``test`` (run ``cid`` on ``image``, the ``seq``-th test of the run),
    ``generate`` (start a generation episode), ``advance`` (close the stage),
    ``terminate`` (select and halt).  ``reason`` says why, in words.
    """

    kind = Field(str, mandatory=True)
    cid = Field(int, default=0)
    image = Field(str, default="")
    seq = Field(int, default=0)
    reason = Field(str, default="")
    _checks = {"kind": (lambda v: v in ("test", "generate", "advance", "terminate"),
                        "one of test, generate, advance, terminate")}


class Pending(Checked):
    """A test issued to the evaluator whose result has not come back.

    Not used by the built-in rules: a test in flight is its Action(kind="test"),
    which stays in working memory until its result is folded."""

    cid = Field(int, mandatory=True)
    image = Field(str, mandatory=True)
    seq = Field(int, mandatory=True)


class Result(Checked):
    """One finished subtest, already committed to the store.

    Consumed by the rule that folds it into its Candidate.  ``diagnostics`` are
    the evaluator's internal numbers for this test (a mapping; rules/evaluation.py
    folds them into the candidate's running means).  The results table stores
    them, so the firing record leaves them out.
    """

    cid = Field(int, mandatory=True)
    image = Field(str, mandatory=True)
    seq = Field(int, mandatory=True)
    quality = Field(_NUMBER, mandatory=True)
    seconds = Field(_NUMBER, default=0.0)
    failure = Field(str, default="")
    diagnostics = Field(object, default=None)
    _untraced = frozenset({"diagnostics"})
    # Any sign: an evaluator with a direction maximises any real number (a quality
    # >= 0 is checked where the evaluator's measurement is, knowledge_base/evaluator.py).
    _checks = {"quality": (lambda v: math.isfinite(v), "a finite number")}


class Neighbor(Checked):
    """``a`` and ``b`` are well-tested candidates of one neighbourhood.

    ``distance`` is their normalised distance (knowledge_base.space).
    """

    a = Field(int, mandatory=True)
    b = Field(int, mandatory=True)
    distance = Field(_NUMBER, mandatory=True)


class Episode(Checked):
    """One generation episode of Table 5.2, stepping through its rules.

    ``step`` names whose turn it is, one of the steps of the table
    ``TABLE_5_2`` in rules/generation.py (select, prefer, fallback, widest,
    basis, apply, random, barren).  ``turn`` is the rule file whose
    generating rules may propose in this episode (rules/turns.py; empty:
    every file).  ``ref`` is C_ref once chosen; ``cmax`` and ``delta`` are
    rule 4's C_max and quality change; ``basis`` is rule 5's transform (a
    knowledge_base.transforms.Change), ``basis_from`` the Transform fact's
    child it was read from (0: none), and ``basis_clear`` whether no
    candidate lies in its direction.
    """

    eid = Field(int, mandatory=True)
    step = Field(str, mandatory=True)
    ref = Field(int, default=0)
    cmax = Field(int, default=0)
    delta = Field(_NUMBER, default=0.0)
    basis = Field(object, default=None)
    basis_from = Field(int, default=0)
    basis_clear = Field(bool, default=False)
    turn = Field(str, default="")
    _checks = {"basis": (lambda v: v is None or isinstance(v, Change), "a Change or None")}


class Survey(Checked):
    """What generation knows about C_ref's neighbourhood in episode ``eid``.

    ``members`` holds (cid, score) of the well-tested neighbours of ``ref``
    (rules 2, 4, 5 reason from them); ``judged`` holds (cid, score, state) of
    the neighbourhood rule 3 judges (rules/generation.py RULE3_NEIGHBOURS; by
    default C_ref's children tested at least once, well-tested or not, alive
    or cut by a stage); ``ref_mean`` is C_ref's score; ``two_thirds`` the score above which a
    well-tested candidate of the pool is in the top two thirds;
    ``incumbent`` the best well-tested candidate C_inc of the pool;
    ``transforms`` the children of the Transform facts with an end in the
    neighbourhood (C_ref or a member); ``remembered`` how many Transform
    facts the run holds.  ``ranked``: how many well-tested candidates the pool
    holds (the two-thirds cut is the score of the ceil(2 ranked / 3)-th);
    ``place``: the best judged neighbour's place among them by score (1 + how many
    score higher; 0 with none judged), which rule 3's notes give.
    """

    eid = Field(int, mandatory=True)
    ref = Field(int, mandatory=True)
    ref_mean = Field(_NUMBER, mandatory=True)
    members = Field(tuple, mandatory=True)
    judged = Field(tuple, default=())
    two_thirds = Field(_NUMBER, mandatory=True)
    incumbent = Field(int, mandatory=True)
    transforms = Field(tuple, default=())
    remembered = Field(int, default=0)
    ranked = Field(int, default=0)
    place = Field(int, default=0)

    def __init__(self, *args, **kwargs):
        # experta freezes lists into its own frozenlist; hand it tuples.
        for key in ("members", "judged"):
            if key in kwargs and not _is_constraint(kwargs[key]):
                kwargs[key] = tuple(tuple(m) for m in kwargs[key])
        super().__init__(*args, **kwargs)


class Proposal(Checked):
    """A generation episode's outcome before it becomes a Candidate."""

    eid = Field(int, mandatory=True)
    params = Field(Params, mandatory=True)
    parent = Field(int, mandatory=True)
    rule = Field(str, mandatory=True)
    because = Field(str, mandatory=True)


class Selected(Checked):
    """The candidate the goodness function picked at the deadline."""

    cid = Field(int, mandatory=True)
    reason = Field(str, mandatory=True)


class Policy(Checked):
    """The run's settings that rules consult.

    ``delta`` and ``gamma``: a candidate is well-tested when the probability
    that its sample mean lies within delta * |mean| of its population mean is
    at least gamma (thesis 5.5).  ``radius``: the normalised distance that
    makes two candidates of the same channel count neighbours.
    """

    delta = Field(_NUMBER, mandatory=True)
    gamma = Field(_NUMBER, mandatory=True)
    radius = Field(_NUMBER, mandatory=True)
    _checks = {"delta": (lambda v: v > 0, "positive"),
               "gamma": (lambda v: 0 < v < 1, "between 0 and 1"),
               "radius": (lambda v: v > 0, "positive")}


class Shape(Checked):
    """What the run's parameter space offers, for rules whose advice needs it.

    ``stereo``: every channel has the edgel matcher's blur and two hysteresis
    thresholds (sigma, low, high); ``similarity``: the shared parameters include
    the matcher's gradient and orientation similarity thresholds (teacher tune
    --tune-matcher); ``min_channels`` and ``max_channels``: how many channels a
    candidate may have.
    """

    stereo = Field(bool, mandatory=True)
    similarity = Field(bool, mandatory=True)
    min_channels = Field(int, mandatory=True)
    max_channels = Field(int, mandatory=True)

    @classmethod
    def of(cls, space) -> Shape:
        """The shape of a ParameterSpace."""
        channel = {p.name for p in space.channel}
        shared = {p.name for p in space.shared}
        return cls(stereo={"sigma", "low", "high"} <= channel,
                   similarity={"gradient", "orientation"} <= shared,
                   min_channels=int(space.min_channels), max_channels=int(space.max_channels))


class Pool(Checked):
    """How many candidates the current stage holds (alive), how many
    generation episodes in a row ended without a new candidate (barren), and
    how many things became known since the last episode (news: a candidate
    became well-tested, a transform's outcome became known)."""

    size = Field(int, mandatory=True)
    barren = Field(int, default=0)
    news = Field(int, default=0)


class NewlyWellTested(Checked):
    """``cid`` has just become well-tested; its neighbourhood is to be linked."""

    cid = Field(int, mandatory=True)


class Transform(Checked):
    """A transform whose outcome is known: ``child`` was made from ``parent`` by
    rule ``rule``, and both are well-tested.

    ``change`` is the step from parent to child (knowledge_base.transforms.
    Change: a move per channel and of the shared parameters, or a structural
    change such as a channel added); ``kind`` its kind (move, add, remove,
    split, merge); ``size`` its length in parameter scales; ``gain`` the
    paired quality change child - parent on the tiles both were tested on
    (``common`` of them), ``half`` the half-width of its 95% interval
    (nan with fewer than two common tiles).
    """

    parent = Field(int, mandatory=True)
    child = Field(int, mandatory=True)
    rule = Field(str, mandatory=True)
    change = Field(object, mandatory=True)
    kind = Field(str, mandatory=True)
    size = Field(_NUMBER, mandatory=True)
    gain = Field(_NUMBER, mandatory=True)
    half = Field(_NUMBER, default=math.nan)
    common = Field(int, default=0)
    _checks = {"change": (lambda v: isinstance(v, Change), "a Change"),
               "gain": (_finite, "finite")}


class Yield(Checked):
    """What one generating rule has earned so far (rules/turns.py reads it).

    ``rule`` is the rule (a Candidate's origin), ``group`` the rule file it
    belongs to (the unit that gets generation turns); ``made`` its children,
    ``tested`` those whose outcome became known (a Transform fact, or a
    CutChild: cut before it was well-tested),
    ``better`` those better than their parent paired on common tiles, and
    ``gain`` the sum of their paired gains (mean = gain / tested).
    """

    rule = Field(str, mandatory=True)
    group = Field(str, mandatory=True)
    made = Field(int, default=0)
    tested = Field(int, default=0)
    better = Field(int, default=0)
    gain = Field(_NUMBER, default=0.0)


class CutChild(Checked):
    """A generated candidate cut (a stage boundary, or failing tests) before it was
    well-tested: its outcome is known all the same.  ``gain`` is its paired quality
    change over its parent on their ``common`` tiles (0 with none); its rule's Yield
    counts it as known, and as better when ``gain`` > 0."""

    cid = Field(int, mandatory=True)
    rule = Field(str, mandatory=True)
    gain = Field(_NUMBER, default=0.0)
    common = Field(int, default=0)


FACT_CLASSES = (
    Deadline, Stage, Candidate, Action, Pending, Result, Neighbor, Episode,
    Proposal, Selected, Policy, Shape, Pool, NewlyWellTested, Survey, Transform, Yield, CutChild,
)
