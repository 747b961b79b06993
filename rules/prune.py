"""Prune and re-tune: a good candidate with one channel fewer, then long moves of what is left.

Knowledge held here: a candidate grown from a seed keeps channels it no
longer needs, and the channels that remain were tuned alongside the one
that goes, so a channel removed is only half a step: the rest must be
tuned again, and by long moves (a threshold halved, a blur doubled), since
the removed channel's work falls to them at once.  (On the 2001 split
Optuna's answers have two channels in 6 of 10 runs and thresholds of about
0.1-4; TEACHER's keep three or four channels, seed channels unchanged among
them: issue 12's notes.)

Two rules, one group (this file) that gets turns by its yield like any other
(rules/turns.py; an empty turn is everyone's):

* ``retune_pruned`` (at an episode's first step, above rule 1): while this
  file's re-tunes are fewer than RETUNES_PER_PRUNE per channel removed, take
  the best-scoring candidate still in the pool that came from a removal or
  one of its re-tunes (tested MIN_TESTS times; it need not be in the top
  third: a candidate that just lost a channel is not judged until what is
  left is tuned again), and propose it with one *part* moved a long way: a
  whole channel, an ordered pair of one channel (low and high together),
  one channel parameter, all shared parameters or one of them.  Positive
  values are multiplied or divided by LONG_FACTOR (a step on a log scale),
  a log-scale parameter moves by log10(LONG_FACTOR) decades, values that
  may be zero or negative move LONG_SCALES parameter scales.  Of the moves,
  in an order drawn from the run's seeded random source, the first that
  reaches unexplored space.  In a space where no candidate can lose a
  channel (a user's algorithm without channels gets flat transforms), every
  candidate is re-tuned this way, without the limit.
* ``prune_channel`` (at rule 4's turn, ``step="widest"``, after rules 1-3
  chose C_ref): C_ref is well-tested and has more channels than the space's
  minimum: propose each single-channel removal in turn (finest first), the
  first whose result is unexplored.

Both consume the episode with a Proposal; when every move they know leads to
explored ground they say so once and leave the episode to Table 5.2.  A
child's step is recorded as a Transform when it becomes well-tested, so
rules 5 and 6 can follow a long move that paid.

Built in because it paid, measured with bench/peers.py paired over seeds
(issue 12's session 4 note); leave it out with ``teacher tune --rules-off
prune`` (bench/peers.py's ``teacher-noprune`` arm).
"""

from __future__ import annotations

import math

from knowledge_base import transforms as tf
from knowledge_base.expert import AS, MATCH, TEST, P, Rule
from knowledge_base.facts import Candidate, Episode, Policy, Proposal, Shape, Yield
from knowledge_base.ranks import rank
from knowledge_base.space import Params, SpaceError
from knowledge_base.transforms import Change

GROUP = "prune"
RULES = ("prune_channel", "retune_pruned")
# A long move multiplies a positive value by LONG_FACTOR (or divides it); a value that
# may be zero or negative moves LONG_SCALES parameter scales.
LONG_FACTOR = 2.0
LONG_SCALES = 2.0
# retune_pruned re-tunes at most this many times per channel removed (so the file's turns
# go on pruning too), from candidates tested at least MIN_TESTS times; without turns it
# takes every EVERY-th episode.
RETUNES_PER_PRUNE = 2
MIN_TESTS = 2
EVERY = 3
# A point is unexplored when no candidate lies within this share of the radius
# (the test Table 5.2's rules 6 and 7 use).
UNEXPLORED_SHARE = 0.25


def long_value(p, value: float, up: bool) -> float | None:
    """``value`` of parameter ``p`` moved a long way up or down; None for a categorical one."""
    if p.choices:
        return None
    if p.log:
        step = math.log10(LONG_FACTOR)
        return value + (step if up else -step)
    if p.low >= 0 and value > 0:
        base = max(value, p.resolution)
        return base * LONG_FACTOR if up else base / LONG_FACTOR
    if p.low >= 0 and up:
        return max(p.resolution, LONG_SCALES * p.scale)
    return value + (LONG_SCALES if up else -LONG_SCALES) * p.scale


def parts(space, params: Params) -> list[tuple[str, object, tuple[int, ...]]]:
    """The parts of ``params`` a long move may move: (label, where, parameter indices);
    ``where`` is a channel index or "shared".  Per channel: the whole channel, each
    ordered pair of the space, each parameter; then all shared parameters and each."""
    index = {p.name: i for i, p in enumerate(space.channel)}
    m = len(space.channel)
    out = []
    for k in range(params.n_channels):
        if m > 1:
            out.append((f"channel {k + 1}", k, tuple(range(m))))
        for a, b in space.ordered:
            out.append((f"channel {k + 1}'s {a}/{b}", k, (index[a], index[b])))
        out += [(f"channel {k + 1}'s {p.name}", k, (i,)) for i, p in enumerate(space.channel)]
    if len(space.shared) > 1:
        out.append(("the shared parameters", "shared", tuple(range(len(space.shared)))))
    out += [(p.name, "shared", (i,)) for i, p in enumerate(space.shared)]
    return out


def long_moves(space, params: Params) -> list[tuple[str, Params]]:
    """Every long move of one part of ``params`` (label, point in the space), up and down;
    moves that leave the space or change nothing are left out."""
    out = []
    for label, where, idx in parts(space, params):
        for up in (False, True):
            chans = [list(ch) for ch in params.channels]
            shared = list(params.shared)
            values, defs = (chans[where], space.channel) if where != "shared" else \
                (shared, space.shared)
            moved = False
            for i in idx:
                v = long_value(defs[i], values[i], up)
                if v is not None:
                    values[i], moved = v, True
            if not moved:
                continue
            try:
                point = space.check(space.repair(Params(tuple(tuple(c) for c in chans),
                                                        tuple(shared))))
            except SpaceError:
                continue
            if point != params:
                out.append((f"{label} {'×' if up else '÷'}{LONG_FACTOR:g}", point))
    return out


# long_moves depends only on the space and the point, and retune_pruned asks it for the
# same best candidates at every turn of this file: each answer is kept.
_MOVES = tf.PerSpace(10_000)


def _long_moves(space, params: Params) -> list[tuple[str, Params]]:
    return list(_MOVES.get(space, (params,), lambda: tuple(long_moves(space, params))))


def _episode():
    return AS.ep << Episode(eid=MATCH.eid, step="widest", ref=MATCH.ref,
                            turn=P(lambda t: t in ("", GROUP)))


class PruneAndRetune:
    def _propose(self, ep, eid: int, ref: int, rule: str, label: str, point: Params,
                 change: Change, what: str) -> None:
        """Consume the episode with a Proposal of ``point``, a child of C_ref by ``change``."""
        because = f"{rule}: C{ref} {label}"
        self.retract(ep)
        self.assert_fact(Proposal(eid=eid, params=point, parent=ref, rule=rule,
                                  because=because))
        self.ledger.proposed[eid] = change
        self.note(f"{because} ({what}); propose {self.space.format(point)}",
                  cids=[ref], episode=eid)

    def _prune_propose(self, ep, eid: int, ref: int, options, rule: str, what: str) -> bool:
        """Consume the episode with the first unexplored option (label, point, Change);
        otherwise say so once for C_ref and leave the episode to Table 5.2."""
        radius = self.one_fact(Policy)["radius"]
        known = self.known_points()
        for label, point, change in options:
            if self.space.unexplored(point, known, UNEXPLORED_SHARE * radius):
                self._propose(ep, eid, ref, rule, label, point, change, what)
                return True
        where = (f"every one of C{ref}'s {len(options)} {what} lands on explored ground"
                 if options else f"C{ref} has no {what} to make")
        self.note_once((rule, "explored", ref), f"{rule}: {where}; Table 5.2 continues",
                       cids=[ref], episode=eid)
        return False

    @Rule(
        AS.ep << Episode(eid=MATCH.eid, step="select", turn=MATCH.turn),
        TEST(lambda eid, turn: turn == GROUP or (turn == "" and eid % EVERY == 0)),
        Shape(min_channels=MATCH.fewest),
        salience=rank("retune_pruned"),
    )
    def retune_pruned(self, ep, eid, turn, fewest):
        """In this file's turns, while re-tunes are fewer than RETUNES_PER_PRUNE per channel
        removed: take the best-scoring candidate still in the pool that came from a removal
        (or its re-tunes; in a space where no candidate can lose a channel, any candidate),
        tested MIN_TESTS times, and move one part of it a long way on a log scale: the first
        such move, in a seeded random order, that reaches unexplored space.  Otherwise rule
        1 takes the episode."""
        made = {f["rule"]: f["made"] for f in self.all_facts(Yield) if f["rule"] in RULES}
        lineage = [c for c in self.candidates(alive=True) if c["n"] >= MIN_TESTS and (
            c["origin"] in RULES or c["params"].n_channels <= max(1, fewest))]
        pruned = made.get("prune_channel", 0)
        # no candidate can ever lose a channel (no channels: a user's algorithm): no limit
        flat = not self.space.channel or self.space.max_channels <= max(1, fewest)
        if not lineage or (not flat and made.get("retune_pruned", 0)
                           >= RETUNES_PER_PRUNE * pruned):
            return  # nothing to re-tune yet: rule 1 takes the episode (said nowhere: it
            #         would repeat in every turn of this file)
        score = self.pool_statistics(lineage)[0]
        ranked = sorted(zip(score, lineage), key=lambda sc: (-float(sc[0]), sc[1]["cid"]))
        radius = self.one_fact(Policy)["radius"]
        known = self.known_points()
        for s, c in ranked:
            params = c["params"]
            moves = _long_moves(self.space, params)
            for i in self.rng.permutation(len(moves)) if moves else []:
                label, point = moves[i]
                if not self.space.unexplored(point, known, UNEXPLORED_SHARE * radius):
                    continue
                what = ("re-tuning what is left after a channel was removed"
                        if c["origin"] in RULES else "a candidate that cannot lose a channel")
                self._propose(ep, eid, c["cid"], "retune_pruned", label, point,
                              tf.move(self.space, params, point),
                              f"{what}; best of {len(lineage)} by score, {float(s):.4g}")
                return
        self.note_once(("retune_pruned", "explored", len(known)),
                       f"retune_pruned: every long move of the {len(lineage)} candidate(s) to "
                       "re-tune lands on explored ground; rule 1 takes the episode",
                       episode=eid)

    @Rule(
        _episode(),
        Candidate(cid=MATCH.ref, well_tested=True, params=MATCH.params),
        Shape(min_channels=MATCH.fewest),
        TEST(lambda params, fewest: params.n_channels > max(1, fewest)),
        salience=rank("prune_channel"),
    )
    def prune_channel(self, ep, eid, ref, params, fewest):
        """C_ref has more channels than the space's minimum: propose each single-channel
        removal in turn (finest first), the first whose result is unexplored."""
        options = []
        for k in reversed(range(params.n_channels)):
            point = Params(params.channels[:k] + params.channels[k + 1:], params.shared)
            try:
                point = self.space.check(self.space.repair(point))
            except SpaceError:
                continue
            options.append((f"without channel {k + 1}", point, Change("remove", at=k)))
        self._prune_propose(ep, eid, ref, options, "prune_channel", "single-channel removals")
