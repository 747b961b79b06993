"""The inference host: the experta engine every rule file is composed into.

It owns what rule actions use at run time and are given from outside —
the evaluator's test runner, the guidance strategies, the stage planner, the
run's journal (engine/run/journal.py: the only writer of the run to the
store), the random source, the clock — and the defences against experta's
defects:

* a conflict-resolution strategy with a total order and exact removal
  (engine/inference/agenda.py);
* a run loop that records every firing (rule, activating facts, bindings,
  and the note the rule left) for `teacher why`, and leaves the engine in a
  clean state when an action raises (RuleFailure names the rule and facts);
* ``assert_fact`` / ``change``, which refuse the silent ``None`` experta
  returns for a duplicate fact.
"""

from __future__ import annotations

import math
import operator
import os
import signal
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

from engine.inference import rete
from engine.inference.agenda import TotalOrderStrategy
from knowledge_base.errors import TeacherError
from knowledge_base.expert import Fact, KnowledgeEngine, Strategy, watchers
from knowledge_base.facts import Action, Candidate, Deadline, FactError, Pool, Stage
from knowledge_base.host import Ledger, Services
from knowledge_base.space import ParameterSpace, Params, PointSet

# TEACHER_KILL_AT_FIRING=N kills the process with SIGKILL just before firing N
# (tests/system/test_crash_resume.py); unset in normal use.
_KILL_AT_FIRING = int(os.environ.get("TEACHER_KILL_AT_FIRING", "0") or 0)

# The same matching as experta's, with less Python per fact change (engine/inference/rete.py).
rete.install()


_FACTID = operator.itemgetter("__factid__")
_ACTIVATIONS = watchers.ACTIVATIONS


class RuleFailure(TeacherError):
    """A rule's action raised; the run stopped cleanly after it."""


@dataclass(slots=True)
class Firing:
    fire: int
    rule: str
    facts: list
    bindings: dict
    notes: list = field(default_factory=list)
    cids: set = field(default_factory=set)
    episode: int = 0


class FactSummary(dict):
    """A declared fact as its firing records show it.  A fact never changes once
    declared, so its summary is made once; ``json`` is a place for the store to keep
    its JSON text (knowledge_base/store.py writes it once, not at every firing)."""

    __slots__ = ("json",)


# Values a summary keeps as they are: no value of these exact types has a
# ``__factid__`` (a fact) or is a float, so its first tests need not be asked.
_AS_IS = frozenset({int, str, bool, type(None)})


def _fact_summary(f) -> dict:
    out = FactSummary(fact=type(f).__name__, id=f.get("__factid__"))
    untraced = getattr(f, "_untraced", ())
    for k, v in f.items():
        if isinstance(k, str) and k.startswith("__") or k in untraced:
            continue
        t = type(v)
        if t in _AS_IS:
            out[str(k)] = v
            continue
        if t is float:   # what the float branch below makes of one, without its tests
            out[str(k)] = None if not math.isfinite(v) else round(v, 6)
            continue
        if isinstance(v, Params):
            continue
        if isinstance(v, float):
            v = None if not math.isfinite(v) else round(v, 6)
        elif not isinstance(v, (int, str, bool, type(None))):
            v = repr(v) if not hasattr(v, "text") else v.text()
        out[str(k)] = v
    return out


def _binding_summary(context: dict) -> dict:
    out = {}
    for k, v in context.items():
        if k.startswith("__"):
            continue
        if type(v) in _AS_IS:
            out[k] = v
        elif isinstance(v, Fact):   # what the test below asks of a fact, in one look
            out[k] = f"f-{dict.get(v, '__factid__')}"
        elif hasattr(v, "__factid__") and isinstance(v, dict):
            out[k] = f"f-{v.get('__factid__')}"
        elif isinstance(v, float):
            out[k] = round(v, 6) if math.isfinite(v) else None
        elif isinstance(v, (int, str, bool, type(None))):
            out[k] = v
        else:
            out[k] = repr(v)
    return out


class _PoolRows:
    """Each candidate's raw statistics in one row of numpy arrays (rows in the order
    candidates first appear), for ``TeacherEngine.alive_arrays``."""

    def __init__(self) -> None:
        self.row: dict[int, int] = {}
        self.size = 0
        self.cid = np.zeros(16, dtype=np.int64)
        self.n = np.zeros(16, dtype=np.int64)
        self.mean = np.zeros(16)
        self.var = np.zeros(16)
        self.alive_mask = np.zeros(16, dtype=bool)
        self.ordered = True

    def put(self, f) -> None:
        cid = f["cid"]
        r = self.row.get(cid)
        if r is None:
            if self.size == len(self.cid):
                for name in ("cid", "n", "mean", "var", "alive_mask"):
                    a = getattr(self, name)
                    setattr(self, name, np.concatenate([a, np.zeros_like(a)]))
            r = self.row[cid] = self.size
            if r and cid < self.cid[r - 1]:
                self.ordered = False
            self.size += 1
            self.cid[r] = cid
        n = f["n"]
        self.n[r] = n
        self.mean[r] = f["mean"]
        self.var[r] = f["var"] if n >= 2 else math.nan
        self.alive_mask[r] = bool(f["alive"])

    def take(self, cid: int) -> None:
        r = self.row.get(cid)
        if r is not None:
            self.alive_mask[r] = False

    def alive(self) -> tuple:
        rows = np.flatnonzero(self.alive_mask[: self.size])
        if not self.ordered:
            rows = rows[np.argsort(self.cid[rows], kind="stable")]
        return self.cid[rows], self.n[rows], self.mean[rows], self.var[rows]


class TeacherEngine(KnowledgeEngine):
    """Base of every composed engine.  Rule mixins come before it in the MRO."""

    __strategy__ = TotalOrderStrategy

    # Services (knowledge_base.host.Services), injected by the run before reset().
    space: ParameterSpace
    journal = None           # engine.run.journal.Journal; None: nothing is recorded
    rng: np.random.Generator
    guidance_for: Callable   # strategy name -> Guidance (engine/statistics/guidance.py)
    goodness: Callable       # (n, mean, var) -> index selected at the end
    plan_stage: Callable     # (index, alive pool, tests issued) -> (stage after it, sentence)
    scores = None            # engine.blocked.BlockedScores
    tests = None             # the test runner: submit(cid=, params=, image=, seq=)
    clock: Callable[[], float]
    images: list[str]        # the run's common image order
    on_event: Callable[[str, dict], None] = staticmethod(lambda kind, data: None)
    # The sentence that tells people a candidate left the pool; readers use the
    # ``dropped`` event instead (tests/engine/report/test_reworded_notes.py rewords it).
    DROPPED_NOTE = "C{cid} leaves the pool: {reason}"

    def __init__(self) -> None:
        super().__init__()
        self.fire_count = 0
        self.event_count = 0
        self.current: Firing | None = None
        self.firings: list[Firing] = []
        self.next_cid = 1
        self.next_episode = 1
        self.tests_issued = 0
        self.rule_files: dict[str, str] = {}
        self.ledger = Ledger()
        self._said: set = set()
        self._by_class = {}
        self._by_cid = {}

    # ------------------------------------------------------------ firing

    def get_activations(self):
        """Pass this firing's fact changes to the matcher, minus the transient ones.

        experta hands the matcher every fact removed since the last match
        before every fact added.  A fact both declared and retracted within one
        action (``modify`` twice, or assert-then-retract) then reaches the Rete
        network as the removal of a token it never saw, which corrupts its
        memories (KeyError in NotNode, or silent stale matches).  Such a fact
        never existed as far as matching is concerned, so it is dropped from
        both lists.
        """
        added, removed = self.facts.changes
        if not added and not removed:
            return [], []  # nothing changed: no conflict-set node has news
        transient = None
        if added and removed:
            born = {id(f) for f in added}
            transient = {id(f) for f in removed if id(f) in born}
        if transient:
            added = [f for f in added if id(f) not in transient]
            removed = [f for f in removed if id(f) not in transient]
        return self.matcher.changes(added, removed)

    def run(self, steps: float = math.inf) -> None:
        """Fire activations until the agenda is empty, halt() or ``steps``."""
        self.running = True
        strategy = self.strategy
        # TotalOrderStrategy under experta's update_agenda: its update itself, unless the
        # ACTIVATIONS watcher is on (experta's path logs), and none with no news (the
        # agenda is as it was; the fired ones leave its keys at the next update, _sync).
        own = (type(strategy).update_agenda is Strategy.update_agenda
               and type(strategy)._update_agenda is TotalOrderStrategy._update_agenda)
        try:
            while steps > 0 and self.running:
                added, removed = self.get_activations()
                if not own or _ACTIVATIONS.level > 0:
                    strategy.update_agenda(self.agenda, added, removed)
                elif added or removed:
                    strategy._update_agenda(self.agenda, added, removed)
                activation = self.agenda.get_next()
                if activation is None:
                    break
                steps -= 1
                self._fire(activation)
        finally:
            self.running = False

    def _fire(self, activation) -> None:
        self.fire_count += 1
        if self.fire_count == _KILL_AT_FIRING:
            # Fault injection for the crash tests: die as a power cut would, mid-run.
            os.kill(os.getpid(), signal.SIGKILL)
        rule = activation.rule
        fn = rule._wrapped
        name = fn.__name__ if fn else "?"
        facts = sorted(activation.facts, key=_FACTID)
        # A declared fact never changes, so its summary is made once (dropped at retract).
        summaries = self.__dict__.setdefault("_summaries", {})
        traced = []
        cids = set()
        for f in facts:
            fid = f["__factid__"]
            got = summaries.get(fid)
            if got is None:
                got = summaries[fid] = _fact_summary(f)
            traced.append(got)
            if isinstance(f, Candidate):
                cids.add(f["cid"])
        context = activation.context
        self.current = Firing(self.fire_count, name, traced, _binding_summary(context),
                              cids=cids)
        try:
            if fn is None:
                rule(self, **{k: v for k, v in context.items() if not k.startswith("__")})
            else:
                # What experta's Rule.__call__ does with the bindings (only the names the
                # action takes, unless it takes **kwargs), in one dict instead of two.
                wanted = rule._wrapped_args
                if wanted:
                    kwargs = {k: v for k, v in context.items()
                              if k in wanted and not k.startswith("__")}
                else:
                    kwargs = {k: v for k, v in context.items() if not k.startswith("__")}
                bound = rule._wrapped_self
                if bound is None:
                    fn(self, **kwargs)
                else:
                    fn(bound, self, **kwargs)
        except TeacherError:
            raise
        except Exception as exc:
            where = self.rule_files.get(name, "")
            facts_text = "; ".join(
                f"{d['fact']}({', '.join(f'{k}={v}' for k, v in d.items() if k not in ('fact', 'id'))})"
                for d in self.current.facts
            )
            raise RuleFailure(
                f"rule {name}{' (' + where + ')' if where else ''} failed on "
                f"[{facts_text[:300]}]: {type(exc).__name__}: {exc}"
            ) from exc
        finally:
            self._record_firing(self.current)
            self.current = None

    def _record_firing(self, firing: Firing) -> None:
        self.firings.append(firing)
        if len(self.firings) > 200:
            del self.firings[:100]
        if self.journal is not None:
            self.journal.firing(
                fire=firing.fire, tests=self.tests_issued, rule=firing.rule,
                cids=firing.cids, episode=firing.episode, facts=firing.facts,
                bindings=firing.bindings, note=" ".join(firing.notes),
            )

    def use(self, services: Services) -> None:
        """Take the run's services (knowledge_base/host.py), once, before ``reset``."""
        self.services = services
        services.install(self)

    def note(self, text: str, *, cids=(), episode: int = 0, event: str = "") -> None:
        """Attach a sentence in domain words to the firing under way (for people).

        ``event`` names the structured event (:meth:`event`) the sentence tells,
        so that a reader can leave the sentence out without reading it.
        """
        if self.current is not None:
            self.current.notes.append(text)
            self.current.cids.update(int(c) for c in cids if c)
            if episode:
                self.current.episode = episode
        data = {"rule": self.current.rule if self.current else "", "text": text}
        if event:
            data["event"] = event
        self.on_event("note", data)

    def note_once(self, key, text: str, *, cids=(), episode: int = 0) -> bool:
        """:meth:`note`, the first time ``key`` is given in the run; later, nothing (False)."""
        if key in self._said:
            return False
        self._said.add(key)
        self.note(text, cids=cids, episode=episode)
        return True

    def mark(self, *, cids=(), episode: int = 0) -> None:
        """Tie the firing under way to candidates and a generation episode (for
        ``teacher why`` and the store's firing record), without a sentence."""
        if self.current is not None:
            self.current.cids.update(int(c) for c in cids if c)
            if episode:
                self.current.episode = episode

    def event(self, kind: str, cid: int = 0, *, stage: int | None = None,
              reason: str = "") -> None:
        """Record a decision as data: reports, the live view and plots read these fields.

        Kinds: ``dropped`` (a candidate leaves the pool), ``chosen`` (a test of the
        candidate was decided: issue_test), ``proposed`` (a generating rule's proposal
        became the candidate), ``selected`` (the run's answer).  ``stage`` defaults to
        the current stage's index.
        """
        if stage is None:
            st = self.one_fact(Stage)
            stage = int(st["index"]) if st is not None else 0
        self.event_count += 1
        rule = self.current.rule if self.current else ""
        if self.journal is not None:
            self.journal.event(seq=self.event_count,
                               fire=self.current.fire if self.current else 0,
                               tests=self.tests_issued, rule=rule, kind=kind, cid=cid,
                               stage=stage, reason=reason)
        self.on_event("event", {"kind": kind, "cid": int(cid), "stage": stage,
                                "reason": reason, "rule": rule})

    # -------------------------------------------------------------- facts

    def assert_fact(self, fact):
        """Declare ``fact``; refuse experta's silent None for a duplicate."""
        try:
            declared = self.declare(fact)
        except ValueError as exc:
            raise FactError(f"{type(fact).__name__} refused: {exc}") from None
        if declared is None:
            raise FactError(f"{type(fact).__name__} already in working memory: {dict(fact)}")
        return declared

    def change(self, fact, **values):
        """``modify`` that returns the new fact and refuses a lost original."""
        try:
            # experta's modify (retract, copy, update, declare), the copy and update in
            # one step where the fact allows it (knowledge_base/facts.py: replaced, which
            # changes nothing and takes no name experta would read as positional).
            replaced = getattr(fact, "replaced", None)
            new = replaced(values) if replaced is not None else None
            if new is not None:
                self.retract(fact)
                new = self.declare(new)
            elif any(k[:1] == "_" for k in values):
                new = self.modify(fact, **values)   # experta's "_0" positional names
            else:
                # experta's modify without its look for positional names.
                self.retract(fact)
                new = fact.copy()
                new.update(values)
                new = self.declare(new)
        except ValueError as exc:
            raise FactError(f"{type(fact).__name__} change refused: {exc}") from None
        if new is None:
            raise FactError(f"{type(fact).__name__} change made a duplicate: {values}")
        return new

    # experta keeps facts in one dict; rules ask "all Action", "the Deadline",
    # "candidate 17", "the alive candidates" many times per test, so the engine keeps
    # an index by class, and candidates by cid (all of them, and the alive ones), updated
    # on every declare and retract.  The cid indexes keep cid order without sorting: a
    # change (retract + declare) keeps the candidate's place, and cids are made ascending.

    def reset(self, **kwargs):
        self._by_class: dict[type, dict[int, object]] = {}
        self._by_cid: dict[int, object] = {}
        self._alive: dict[int, object] = {}
        self._alive_sorted = True
        self._known = None
        self._pool_rows = None
        self._summaries: dict[int, dict] = {}
        self._by_field: dict[type, dict[str, dict]] = {}
        super().reset(**kwargs)

    def _declare(self, facts):
        """experta's ``declare``, without its look for conditional elements and nested
        accessors in facts that cannot hold them (knowledge_base/facts.py: Checked)."""
        for f in facts:
            declarable = getattr(f, "declarable", None)
            if declarable is None or not declarable():
                return super().declare(*facts)
        if not self.facts:
            watchers.ENGINE.warning("Declaring fact before reset()")
        last = None
        for fact in facts:
            last = self.facts.declare(fact)
        if not self.running:
            added, removed = self.get_activations()
            self.strategy.update_agenda(self.agenda, added, removed)
        return last

    def declare(self, *facts):
        out = self._declare(facts)
        index = self.__dict__.setdefault("_by_class", {})
        by_field = self.__dict__.setdefault("_by_field", {})
        for f in facts:
            fid = f.get("__factid__")
            if fid is not None and self.facts.get(fid) is f:
                index.setdefault(type(f), {})[fid] = f
                if type(f) is Candidate:
                    self._index_candidate(f)
                fields = by_field.get(type(f))
                if fields:
                    for name, values in fields.items():
                        values.setdefault(f.get(name), {})[fid] = f
        return out

    def _index_candidate(self, f) -> None:
        cid = f["cid"]
        self._by_cid[cid] = f
        self._points().put(cid, f["params"])
        self._rows().put(f)
        alive = self.__dict__.setdefault("_alive", {})
        if f["alive"]:
            if cid not in alive and alive and cid < next(reversed(alive)):
                self._alive_sorted = False
            alive[cid] = f
        else:
            alive.pop(cid, None)

    def retract(self, idx_or_declared_fact):
        f = idx_or_declared_fact
        if isinstance(f, int):
            f = self.facts.get(f)
        out = super().retract(idx_or_declared_fact)
        if f is not None:
            fid = f.get("__factid__")
            self._by_class.get(type(f), {}).pop(fid, None)
            self.__dict__.get("_summaries", {}).pop(fid, None)
            fields = self._by_field.get(type(f))
            if fields:
                for name, values in fields.items():
                    bucket = values.get(f.get(name))
                    if bucket is not None:
                        bucket.pop(fid, None)
                        if not bucket:
                            del values[f.get(name)]
            if type(f) is Candidate:
                cid = f["cid"]
                # A placeholder keeps the candidate's place for the declare of a change.
                if self._by_cid.get(cid) is f:
                    self._by_cid[cid] = None
                    self._points().take(cid)
                if self._alive.get(cid) is f:
                    self._alive[cid] = None
                    self._rows().take(cid)
        return out

    def all_facts(self, cls) -> Iterator:
        # A snapshot (facts may change while a caller iterates), as an iterator.
        return iter(list(self.__dict__.get("_by_class", {}).get(cls, {}).values()))

    def facts_where(self, cls, field: str, value) -> list:
        """Every fact of ``cls`` whose ``field`` equals ``value``, in ``all_facts`` order.

        The first question about a (class, field) builds an index of that field's
        values (which must be hashable), kept up to date on every declare and retract
        from then on, so asking costs the answer's length, not the class's."""
        fields = self.__dict__.setdefault("_by_field", {}).setdefault(cls, {})
        values = fields.get(field)
        if values is None:
            values = fields[field] = {}
            for fid, f in self.__dict__.get("_by_class", {}).get(cls, {}).items():
                values.setdefault(f.get(field), {})[fid] = f
        return list(values.get(value, {}).values())

    def one_fact(self, cls):
        for f in self.__dict__.get("_by_class", {}).get(cls, {}).values():
            return f
        return None

    def candidates(self, *, alive: bool | None = None) -> list:
        """Candidates in cid order: all of them, or the alive (or dead) ones."""
        if alive:
            if not self._alive_sorted:
                self._alive = dict(sorted(self._alive.items()))
                self._alive_sorted = True
            return [f for f in self._alive.values() if f is not None]
        out = [f for f in self._by_cid.values() if f is not None]
        if alive is None:
            return out
        return [f for f in out if f["alive"] == alive]

    def candidate(self, cid: int):
        return self.__dict__.get("_by_cid", {}).get(cid)

    # --------------------------------------------------------- candidates

    def add_candidate(self, params: Params, *, origin: str, parent: int = 0,
                      episode: int = 0) -> int:
        """Put a new candidate into the pool, the store and the current stage."""
        params = self.space.check(params)
        cid = self.next_cid
        self.next_cid += 1
        text = self.space.format(params)
        if self.journal is not None:
            self.journal.candidate(cid, text, params.n_channels, origin, parent, episode,
                                   self.tests_issued)
        self.assert_fact(Candidate(cid=cid, params=params, text=text, origin=origin,
                                   parent=parent))
        self._resize_pool(+1)
        if self.current is not None:
            self.current.cids.add(cid)
        self.on_event("candidate", {"cid": cid, "text": text, "origin": origin, "parent": parent})
        return cid

    def retire(self, cand, reason: str) -> None:
        self.change(cand, alive=False)
        self._resize_pool(-1)
        self.event("dropped", cand["cid"], reason=reason)
        self.note(self.DROPPED_NOTE.format(cid=cand["cid"], reason=reason),
                  cids=[cand["cid"]], event="dropped")

    def _resize_pool(self, by: int) -> None:
        pool = self.one_fact(Pool)
        if pool is not None:
            self.change(pool, size=pool["size"] + by, barren=0 if by > 0 else pool["barren"])

    def pool_statistics(self, pool) -> tuple:
        """Scores (quality on the average image) and residual variances of ``pool``,
        the numbers guidance, stage cuts, generation and selection compare
        (engine/statistics/blocked.py), as the model stands now.  Without a model (working
        memory built by hand in a test): the sample means and variances."""
        if self.scores is not None:
            cids = [c["cid"] for c in pool]
            got = self.scores.known(cids)   # every one scored: no fallback is read
            if got is not None:
                return got
        raw_mean = [c["mean"] for c in pool]
        raw_var = [c["var"] if c["n"] >= 2 else float("nan") for c in pool]
        if self.scores is None:
            return np.array(raw_mean, dtype=float), np.array(raw_var, dtype=float)
        return self.scores.arrays(cids, raw_mean, raw_var)

    def alive_arrays(self) -> tuple:
        """(cid, n, mean, var) of the alive candidates in cid order, as numpy arrays: the
        raw statistics pool_statistics starts from (var nan below two tests), kept up to
        date on every change of a candidate, so a decision needs no loop over the pool."""
        return self._rows().alive()

    def _rows(self) -> _PoolRows:
        rows = self.__dict__.get("_pool_rows")
        if rows is None:
            rows = self._pool_rows = _PoolRows()
        return rows

    def known_points(self) -> PointSet:
        """Every candidate's point, in cid order, as a PointSet (knowledge_base/space.py):
        a sequence of Params whose geometry (``within``, ``unexplored``, ``in_direction``)
        is one array pass over all of them."""
        return self._points()

    def _points(self) -> PointSet:
        # Kept in step with the candidates on every declare and retract.
        known = self.__dict__.get("_known")
        if known is None:
            known = self._known = PointSet(self.space)
        return known

    def image_for(self, cand) -> str:
        """The image of a candidate's next test: the run's common image order.

        Every candidate walks the same seeded permutation of the database, so
        two candidates' k-th tests are on the same image (a blocked design:
        comparisons are paired), and a candidate's sequence does not depend on
        when or where its tests complete.
        """
        k = cand["n"] + self.pending_for(cand["cid"])
        return self.images[k % len(self.images)]

    def issue_test(self, cid: int, image: str, *, reason: str):
        """Decide a test of ``cid`` on ``image``: the run's next test number, the firing
        under way concerns ``cid``, its Action(kind="test") is asserted (returned), and a
        ``chosen`` event records the decision (``reason``: the guidance and stage)."""
        self.tests_issued += 1
        self.mark(cids=[cid])
        action = self.assert_fact(Action(kind="test", cid=cid, image=image,
                                         seq=self.tests_issued, reason=reason))
        self.event("chosen", cid, reason=reason)
        return action

    def open_stage(self, index: int, plan, *, start_pool: int):
        """Stage ``index`` begins now, as ``plan`` (a planned stage: name, guidance, tests,
        n, last) says: its Stage fact is asserted (returned) and the journal records it."""
        stage = self.assert_fact(Stage(index=index, name=plan.name, guidance=plan.guidance,
                                       tests=plan.tests, n=plan.n, start_pool=start_pool,
                                       last=plan.last, opened=self.tests_issued))
        if self.journal is not None:
            self.journal.stage(index, plan.name, plan.guidance, plan.tests, plan.n,
                               self.tests_issued)
        return stage

    def new_episode(self) -> int:
        """A fresh generation episode number, 1, 2, ... in the order asked."""
        eid = self.next_episode
        self.next_episode += 1
        return eid

    def pending_for(self, cid: int) -> int:
        """Tests of ``cid`` in flight: its Action(kind="test") facts."""
        return sum(1 for f in self.all_facts(Action) if f["kind"] == "test" and f["cid"] == cid)

    def sync_deadline(self, deadline=None, **values):
        """Bring the Deadline's counters up to date (and set ``values``): tests issued,
        used (for a budget in tests), and free slots, the width minus the tests in
        flight.  The fold of every result calls it; it is what wakes the deciding rules."""
        d = deadline if deadline is not None else self.one_fact(Deadline)
        in_flight = sum(1 for a in self.all_facts(Action) if a["kind"] == "test")
        now = {"issued": self.tests_issued, "free": d["width"] - in_flight}
        if d["unit"] == "tests":
            now["used"] = self.tests_issued
        now.update(values)
        if all(d[k] == v for k, v in now.items()):
            return d
        return self.change(d, **now)
