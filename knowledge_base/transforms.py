"""Transforms between candidates, structural ones included, on any parameter space.

Knowledge held here: the step from one candidate to another is what Table
5.2 reasons with (thesis 5.5: the "direction" of the greatest change in
performance is a transform, recorded and followed).  A step is a
:class:`Change`:

* ``move``: every value shifted (per channel and shared), same channel count;
* ``add``: a channel inserted at position ``at``, made from its neighbour
  channel plus ``offset``;
* ``remove``: channel ``at`` dropped;
* ``split``: channel ``at`` replaced by two, itself plus ``offset`` and
  itself plus ``offset2`` (one blurred more, one less, say);
* ``merge``: channels ``at`` and ``at + 1`` replaced by their mean plus
  ``offset``;
* ``sweep``: every channel shifted by the same ``offset`` (one step of the
  whole channel stack, say every channel's thresholds lowered together); it
  applies to a candidate of any channel count and is not structural.

Any of them may also move the shared parameters (``--tune-matcher``), and a
space with no channels (a user's algorithm) has only flat moves.  A change
recorded between two candidates can be applied to a third (rules 5 and 6
follow the best one found), is measured in parameter scales, and is
compared with others by direction and length (rules 6 and 7 refuse to
repeat a step already taken).

Positions count from the coarsest channel (0); a change applied to a
candidate with fewer channels acts on its last one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from knowledge_base.lazy import LazyModule
from knowledge_base.space import ParameterSpace, Params, SpaceError

# Imported at first use: scipy.special costs ~0.3 s of CPU at start-up (knowledge_base/lazy.py).
special = LazyModule("scipy.special")

KINDS = ("move", "add", "remove", "split", "merge", "sweep")
# Kinds that keep the channel count and move values only.
MOVES = ("move", "sweep")
# Two changes are similar when they are of one kind at one place, their
# directions agree this well and their lengths are within a factor of two.
SIMILAR_COSINE = 0.9
SIMILAR_RATIO = 2.0
# A structural step counts this many parameter scales in a change's size.
STRUCTURE_SIZE = 1.0

Vector = tuple[float, ...]


@dataclass(frozen=True)
class Change:
    """A step from one candidate to another (see the module docstring)."""

    kind: str
    move: tuple[Vector, ...] = ()
    shared: Vector = ()
    at: int = 0
    offset: Vector = ()
    offset2: Vector = ()

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise SpaceError(f"change kind {self.kind!r} is not one of {', '.join(KINDS)}")

    @property
    def structural(self) -> bool:
        return self.kind not in MOVES

    def text(self) -> str:
        def vec(v):
            return ",".join(f"{x:+g}" for x in v)

        parts = []
        if self.kind == "add":
            parts.append(f"add ch{self.at + 1} ({vec(self.offset)})")
        elif self.kind == "remove":
            parts.append(f"remove ch{self.at + 1}")
        elif self.kind == "split":
            parts.append(f"split ch{self.at + 1} ({vec(self.offset)} | {vec(self.offset2)})")
        elif self.kind == "merge":
            parts.append(f"merge ch{self.at + 1}+ch{self.at + 2} ({vec(self.offset)})")
        elif self.kind == "sweep":
            parts.append(f"every channel ({vec(self.offset)})")
        if any(v for ch in self.move for v in ch):
            parts.append("/".join(vec(ch) for ch in self.move))
        if any(self.shared):
            parts.append(":" + vec(self.shared))
        return "T(" + " ".join(parts or ["0"]) + ")"

    def scaled(self, factor: float) -> Change:
        return Change(self.kind, tuple(tuple(v * factor for v in ch) for ch in self.move),
                      tuple(v * factor for v in self.shared), self.at,
                      tuple(v * factor for v in self.offset),
                      tuple(v * factor for v in self.offset2))


def move(space: ParameterSpace, a: Params, b: Params) -> Change:
    """The move from ``a`` to ``b`` (same channel count)."""
    if a.n_channels != b.n_channels:
        raise SpaceError("a move joins candidates of the same channel count")
    return Change("move",
                  tuple(tuple(y - x for x, y in zip(ca, cb)) for ca, cb in zip(a.channels, b.channels)),
                  tuple(y - x for x, y in zip(a.shared, b.shared)))


def _diff(a: Vector, b: Vector) -> Vector:
    return tuple(y - x for x, y in zip(a, b))


def _channel_distance(space: ParameterSpace, a: Sequence, b: Sequence) -> float:
    return math.sqrt(sum(((y - x) / p.scale) ** 2 for p, x, y in zip(space.channel, a, b)))


def describe(space: ParameterSpace, a: Params, b: Params) -> Change | None:
    """The change that takes ``a`` to ``b``: a move, or a channel added or removed
    (at the position that explains ``b`` best) plus a move; None when the channel
    counts differ by more than one."""
    na, nb = a.n_channels, b.n_channels
    shared = _diff(a.shared, b.shared)
    if na == nb:
        return move(space, a, b)
    if nb == na + 1:
        best = None
        for k in range(nb):
            rest = b.channels[:k] + b.channels[k + 1:]
            d = sum(_channel_distance(space, x, y) for x, y in zip(a.channels, rest))
            if best is None or d < best[0]:
                best = (d, k, rest)
        _, k, rest = best
        src = a.channels[min(k, na - 1)] if na else b.channels[k]
        return Change("add", tuple(_diff(x, y) for x, y in zip(a.channels, rest)), shared, k,
                      _diff(src, b.channels[k]))
    if na == nb + 1:
        best = None
        for k in range(na):
            rest = a.channels[:k] + a.channels[k + 1:]
            d = sum(_channel_distance(space, x, y) for x, y in zip(rest, b.channels))
            if best is None or d < best[0]:
                best = (d, k, rest)
        _, k, rest = best
        return Change("remove", tuple(_diff(x, y) for x, y in zip(rest, b.channels)), shared, k)
    return None


def apply(space: ParameterSpace, params: Params, change: Change) -> Params | None:
    """``params`` changed by ``change``, repaired into the space; None when the change
    does not apply (channel counts out of range, a move of another channel count)
    or moves nothing."""
    chans = [tuple(ch) for ch in params.channels]
    n = len(chans)
    kind = change.kind
    if kind != "move":
        zero = tuple(0.0 for _ in space.channel)
        offset, offset2 = change.offset or zero, change.offset2 or zero
    if kind == "add":
        if n + 1 > space.max_channels or not space.channel:
            return None
        src = chans[min(change.at, n - 1)]
        chans.insert(min(change.at, n), tuple(v + d for v, d in zip(src, offset)))
    elif kind == "remove":
        if n - 1 < max(1, space.min_channels):
            return None
        del chans[min(change.at, n - 1)]
    elif kind == "split":
        if n + 1 > space.max_channels or n == 0:
            return None
        j = min(change.at, n - 1)
        ch = chans[j]
        chans[j: j + 1] = [tuple(v + d for v, d in zip(ch, offset)),
                           tuple(v + d for v, d in zip(ch, offset2))]
    elif kind == "merge":
        if n < 2 or n - 1 < max(1, space.min_channels):
            return None
        j = min(change.at, n - 2)
        mean = tuple((x + y) / 2 for x, y in zip(chans[j], chans[j + 1]))
        chans[j: j + 2] = [tuple(v + d for v, d in zip(mean, offset))]
    elif kind == "sweep":
        if n == 0:
            return None
        chans = [tuple(v + d for v, d in zip(ch, offset)) for ch in chans]
    if any(any(ch) for ch in change.move):
        if len(change.move) != len(chans):
            if kind == "move":
                return None
        else:
            chans = [tuple(v + d for v, d in zip(ch, dt)) for ch, dt in zip(chans, change.move)]
    shared = params.shared
    if change.shared and len(change.shared) == len(shared):
        shared = tuple(v + d for v, d in zip(shared, change.shared))
    moved = space.repair(Params(tuple(chans), shared))
    try:
        moved = space.check(moved)
    except SpaceError:
        return None
    return None if moved == params else moved


def vector(space: ParameterSpace, change: Change) -> np.ndarray:
    """The change's numbers in parameter scales (move, shared, offsets), for comparisons."""
    out = [d / p.scale for ch in change.move for p, d in zip(space.channel, ch)]
    out += [d / p.scale for p, d in zip(space.shared, change.shared)]
    out += [d / p.scale for p, d in zip(space.channel, change.offset)]
    out += [d / p.scale for p, d in zip(space.channel, change.offset2)]
    return np.array(out, dtype=float)


def size(space: ParameterSpace, change: Change) -> float:
    """Length in parameter scales; a structural step adds STRUCTURE_SIZE."""
    v = vector(space, change)
    return float(np.linalg.norm(v)) + (STRUCTURE_SIZE if change.structural else 0.0)


def similar(space: ParameterSpace, a: Change, b: Change) -> bool:
    """Same kind at the same place, and directions within SIMILAR_COSINE and lengths
    within a factor SIMILAR_RATIO (two structural steps without moves are similar)."""
    if a.kind != b.kind or (a.structural and a.at != b.at):
        return False
    va, vb = vector(space, a), vector(space, b)
    if va.shape != vb.shape:
        return False
    na, nb = float(np.linalg.norm(va)), float(np.linalg.norm(vb))
    if na == 0 or nb == 0:
        return a.structural and na == nb
    cos = float(va @ vb) / (na * nb)
    return cos >= SIMILAR_COSINE and 1 / SIMILAR_RATIO <= na / nb <= SIMILAR_RATIO


def channel_similar(space: ParameterSpace, a: Sequence[float], b: Sequence[float]) -> bool:
    """Rule 7's test on one channel's part of two moves."""
    va = np.array([d / p.scale for p, d in zip(space.channel, a)])
    vb = np.array([d / p.scale for p, d in zip(space.channel, b)])
    na, nb = float(np.linalg.norm(va)), float(np.linalg.norm(vb))
    if na == 0 or nb == 0:
        return False
    return float(va @ vb) / (na * nb) >= SIMILAR_COSINE and \
        1 / SIMILAR_RATIO <= na / nb <= SIMILAR_RATIO


class PerSpace:
    """Answers of a pure function of a space and hashable arguments, each worked out once.

    An entry holds its space, so the space's id in its key is that space's own (a space
    freed and its id reused is a miss).  At ``limit`` entries the table starts again.
    """

    def __init__(self, limit: int) -> None:
        self.limit = limit
        self.table: dict = {}

    def get(self, space, key: tuple, work):
        """``work()``'s answer for (``space``, *``key``), from the table when it is there."""
        k = (id(space), *key)
        got = self.table.get(k)
        if got is not None and got[0] is space:
            return got[1]
        value = work()
        if len(self.table) >= self.limit:
            self.table.clear()
        self.table[k] = (space, value)
        return value


class SimilarTo:
    """``similar(space, change, t)`` and rule 7's ``channel_similar`` against every ``t`` of
    ``changes``, with each ``t``'s numbers in parameter scales and its length worked out
    once (a search asks about many tries against the same transforms).  The answers are
    exactly those of the two functions."""

    def __init__(self, space: ParameterSpace, changes: Sequence[Change]) -> None:
        self.space = space
        self.changes = list(changes)
        self._vectors: list | None = None
        self._channels: dict = {}

    def any(self, change: Change) -> bool:
        """``any(similar(space, change, t) for t in changes)``."""
        if self._vectors is None:
            self._vectors = [None] * len(self.changes)
        va = na = None
        for i, b in enumerate(self.changes):
            if change.kind != b.kind or (change.structural and change.at != b.at):
                continue
            if va is None:
                va = vector(self.space, change)
                na = float(np.linalg.norm(va))
            got = self._vectors[i]
            if got is None:
                vb = vector(self.space, b)
                got = self._vectors[i] = (vb, float(np.linalg.norm(vb)))
            vb, nb = got
            if va.shape != vb.shape:
                continue
            if na == 0 or nb == 0:
                if change.structural and na == nb:
                    return True
                continue
            cos = float(va @ vb) / (na * nb)
            if cos >= SIMILAR_COSINE and 1 / SIMILAR_RATIO <= na / nb <= SIMILAR_RATIO:
                return True
        return False

    def any_channel(self, deltas: Sequence[float], slot: int, channels: int) -> bool:
        """``any(t.kind == "move" and len(t.move) == channels and
        channel_similar(space, deltas, t.move[slot]) for t in changes)``."""
        key = (slot, channels)
        prepared = self._channels.get(key)
        if prepared is None:
            prepared = []
            for t in self.changes:
                if t.kind == "move" and len(t.move) == channels:
                    vb = np.array([d / p.scale for p, d in zip(self.space.channel, t.move[slot])])
                    prepared.append((vb, float(np.linalg.norm(vb))))
            self._channels[key] = prepared
        if not prepared:
            return False
        va = np.array([d / p.scale for p, d in zip(self.space.channel, deltas)])
        na = float(np.linalg.norm(va))
        if na == 0:
            return False
        for vb, nb in prepared:
            if nb == 0:
                continue
            if float(va @ vb) / (na * nb) >= SIMILAR_COSINE and \
                    1 / SIMILAR_RATIO <= na / nb <= SIMILAR_RATIO:
                return True
        return False


def parameter_steps(space: ParameterSpace, change: Change) -> tuple[np.ndarray, np.ndarray] | None:
    """How far ``change`` moves each parameter, in parameter scales: (one number per
    channel parameter, summed over the channels; one per shared parameter), or None for
    a structural change (whose values move relative to a channel that is not there)."""
    if change.structural:
        return None
    ch = np.zeros(len(space.channel))
    for deltas in change.move:
        ch += [d / p.scale for p, d in zip(space.channel, deltas)]
    if change.kind == "sweep" and change.offset:
        ch += [d / p.scale for p, d in zip(space.channel, change.offset)]
    sh = np.array([d / p.scale for p, d in zip(space.shared, change.shared)]
                  if len(change.shared) == len(space.shared) else [0.0] * len(space.shared))
    return ch, sh


@dataclass(frozen=True)
class Leaning:
    """Which way each parameter pays, as learnt from transforms whose outcome is known:
    for every channel parameter and every shared one, the chance that moving it up
    raises the quality (a Beta(1, 1) prior updated by one vote per transform that moved
    it: up when the transform moved it up and gained, or down and lost)."""

    channel: tuple[float, ...]
    shared: tuple[float, ...]
    votes: int = 0
    # With per_channel: the same chances for each channel by its place counted from the
    # finest (0 = the finest channel, 1 = the next coarser, ...), each a Beta centred on
    # the pooled chance (PER_CHANNEL_PRIOR votes' worth) updated by that place's votes.
    by_place: tuple[tuple[float, ...], ...] = ()

    def for_channel(self, slot: int, channels: int) -> tuple[float, ...]:
        """The chances for channel ``slot`` of a point with ``channels`` channels."""
        place = channels - 1 - slot
        return self.by_place[place] if 0 <= place < len(self.by_place) else self.channel

    def text(self, space: ParameterSpace) -> str:
        parts = [f"{p.name} {u:.2f}" for p, u in zip(space.channel, self.channel)]
        parts += [f"{p.name} {u:.2f}" for p, u in zip(space.shared, self.shared)]
        places = "".join(
            f"; finest{f' - {k}' if k else ''}: " + ", ".join(f"{u:.2f}" for u in row)
            for k, row in enumerate(self.by_place))
        return f"P(up pays) {', '.join(parts)}{places} from {self.votes} transforms"


# A per-channel chance starts from the pooled one with this many votes' weight.
PER_CHANNEL_PRIOR = 2.0


def leaning(space: ParameterSpace, known: Sequence[tuple[Change, float]], *,
            per_channel: bool = False) -> Leaning:
    """The Leaning of (change, paired gain) pairs: signs only, so one transform is one
    vote whatever its size, and a transform that moved several parameters votes for
    each of them.  ``per_channel``: also one Leaning per channel place (counted from
    the finest), from the moves' steps in that channel, since a coarse and a fine
    channel may pay for opposite moves."""
    m, s = len(space.channel), len(space.shared)
    up, down = np.zeros(m + s), np.zeros(m + s)
    place_up: list[np.ndarray] = []
    place_down: list[np.ndarray] = []
    votes = 0
    for change, gain in known:
        steps = parameter_steps(space, change)
        if steps is None or not gain or not math.isfinite(gain):
            continue
        v = np.concatenate(steps)
        moved = np.abs(v) > 1e-9
        if not moved.any():
            continue
        votes += 1
        pays_up = (v > 0) == (gain > 0)
        up += moved & pays_up
        down += moved & ~pays_up
        if per_channel and change.kind == "move":
            k = len(change.move)
            for slot, deltas in enumerate(change.move):
                place = k - 1 - slot
                while len(place_up) <= place:
                    place_up.append(np.zeros(m))
                    place_down.append(np.zeros(m))
                c = np.array([d / p.scale for p, d in zip(space.channel, deltas)])
                on = np.abs(c) > 1e-9
                pays = (c > 0) == (gain > 0)
                place_up[place] += on & pays
                place_down[place] += on & ~pays
    p = (1.0 + up) / (2.0 + up + down)
    pooled = p[:m]
    w = PER_CHANNEL_PRIOR
    by_place = tuple(tuple(float(x) for x in (w * pooled + u) / (w + u + d))
                     for u, d in zip(place_up, place_down))
    return Leaning(tuple(float(x) for x in pooled), tuple(float(x) for x in p[m:]), votes,
                   by_place)


def paired_gain(diffs: Sequence[float], level: float = 0.95) -> tuple[float, float, int]:
    """(mean, half-width of its Student-t interval, count) of paired differences;
    the half-width is nan below two pairs."""
    x = np.asarray(diffs, dtype=float)
    if x.size == 0:
        return math.nan, math.nan, 0
    if x.size < 2:
        return float(x.mean()), math.nan, 1
    half = float(special.stdtrit(x.size - 1, 0.5 + level / 2) * x.std(ddof=1) / math.sqrt(x.size))
    return float(x.mean()), half, int(x.size)
