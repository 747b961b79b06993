"""The conflict-resolution strategy TEACHER's engine uses instead of experta's.

experta 1.9.4's DepthStrategy orders activations by (salience, fact ids) and,
removing one, probes only three neighbours of its bisect position: with three
or more activations of equal key a cancelled activation can stay on the agenda
and later fire on retracted facts (../shared/EXPERTA.md, defect 1).  Here,
as in CLIPS, every activation gets a unique timetag, so the order is total,
and removal is exact: by the activation's identity (rule, facts, bindings),
looked up in a dictionary, not by probing.

Order (the agenda pops its last element, so the largest key fires first):
salience, then recency of the activating facts (depth-first, as in CLIPS),
then the newest activation.
"""

from __future__ import annotations

import bisect
import itertools

from knowledge_base.expert import Strategy


def _identity(act) -> tuple:
    return _identity_of(act, tuple(sorted([f["__factid__"] for f in act.facts])))


def _identity_of(act, facts: tuple) -> tuple:
    """``_identity(act)``, its sorted fact ids given."""
    if act.__dict__.get("_by_facts"):
        # Its rule's tokens are identified by their facts (engine/inference/rete.py).
        return (id(act.rule), facts)
    try:
        # The conflict set node's activations carry their context's frozenset
        # (engine/inference/rete.py); it is the same set as built here.
        ctx = act.__dict__.get("_ctx")
        if ctx is None:
            ctx = frozenset((k, v) for k, v in act.context.items())
        hash(ctx)
    except TypeError:
        ctx = repr(sorted(act.context.items(), key=lambda kv: kv[0]))
    return (id(act.rule), facts, ctx)


class TotalOrderStrategy(Strategy):
    """Depth-first, total, exact: what the engine's agenda must be."""

    def __init__(self) -> None:
        super().__init__()
        self._tags = itertools.count(1)
        self._keys: list[tuple] = []        # parallel to agenda.activations, ascending
        self._idents: list[tuple] = []      # parallel too: each activation's identity
        self._by_identity: dict[tuple, tuple] = {}
        self._agenda = None

    def _sync(self, agenda) -> None:
        if agenda is not self._agenda:  # engine.reset() made a fresh agenda
            self._agenda = agenda
            self._keys, self._idents, self._by_identity = [], [], {}
        # The engine fires by popping the agenda's last activation; forget it.
        while len(self._keys) > len(agenda.activations):
            self._keys.pop()
            self._by_identity.pop(self._idents.pop(), None)

    def _update_agenda(self, agenda, added, removed):
        self._sync(agenda)
        acts = agenda.activations
        for act in removed:
            key = self._by_identity.pop(_identity(act), None)
            if key is None:
                continue  # already fired, or never on the agenda
            i = bisect.bisect_left(self._keys, key)
            if i < len(self._keys) and self._keys[i] == key:
                del self._keys[i]
                del self._idents[i]
                del acts[i]
        for act in added:
            ids = sorted([f["__factid__"] for f in act.facts])
            ident = _identity_of(act, tuple(ids))
            if ident in self._by_identity:
                continue
            # Fact ids are distinct: the descending order is the ascending one reversed.
            ids.reverse()
            key = (act.rule.salience, tuple(ids), next(self._tags))
            act.key = key
            self._by_identity[ident] = key
            i = bisect.bisect_right(self._keys, key)
            self._keys.insert(i, key)
            self._idents.insert(i, ident)
            acts.insert(i, act)
