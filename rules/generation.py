"""Generation: Table 5.2, how TEACHER makes a new candidate.

Knowledge held here: the thesis's seven generation rules, each its own rule,
firing in order within one generation episode (the Episode fact's ``step``
says whose turn it is; the order, the ranks and what a rule says when its
condition does not hold are the one table ``TABLE_5_2`` below), each
leaving its trace for `teacher why`:

1. pick C_ref at random from the top third of the well-tested candidates
   still in the pool;
2. if a neighbour of C_ref is better and has the greatest quality disparity
   in the neighbourhood, use it instead;
3. if no candidate in the neighbourhood of C_ref has a performance in the top
   two thirds of the well-tested, use the incumbent C_inc instead.  The
   neighbourhood rule 3 judges is C_ref's children, the candidates made from
   it (RULE3_NEIGHBOURS): every one with a score counts, well-tested or not,
   alive or cut by a stage (only C_ref must be worthy of reference); a C_ref
   with no tested child is kept, and the note says which case held;
4. find C_max and T_max, the known transform of the neighbourhood with the
   greatest quality change Delta (Transform facts, paired on common tiles;
   the neighbours' scores when none is known yet);
5. take the transform with the highest increase in the neighbourhood as the
   basis transform (or, with none in the neighbourhood, the best transform
   remembered anywhere in the run);
6. if no candidate lies in its direction and it has not been taken from
   C_ref already, apply it to make the new candidate;
7. otherwise make progressively greater random transforms (one channel, or
   the shared parameters, replaced at a time; now and then a structural one:
   a channel added, removed, split or merged; with SWEEP_SHARE, a sweep: one
   parameter moved alike in every channel), rejected while similar to an
   existing transform, until one reaches unexplored space.  With LEAN, each
   random direction leans the way this run's known transforms say each
   parameter pays (learnt from their paired gains' signs, for any space).

An episode is opened when the stage wants more candidates (rules/scheduling.py)
or when something new is known (``decide_generate_on_news``: a candidate
became well-tested, a transform's outcome became known).  At the start
nothing is well-tested; then the start rule takes the candidate with the best
sample mean as C_ref and goes straight to rule 7.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from knowledge_base import transforms as tf
from knowledge_base.expert import AS, EXISTS, MATCH, NOT, TEST, Rule
from knowledge_base.facts import (
    Action,
    Candidate,
    Deadline,
    Episode,
    Neighbor,
    Policy,
    Pool,
    Proposal,
    Stage,
    Survey,
    Transform,
    Yield,
)
from knowledge_base.ranks import rank
from knowledge_base.space import ParameterSpace, Params, PointSet
from knowledge_base.space import Transform as Move
from knowledge_base.transforms import Change

# Rule 7: the first random transform has this magnitude (in scales), grows by
# GROWTH after every rejection, and gives up after MAX_TRIES.  A try is a
# structural change with probability STRUCTURAL_SHARE when the space has channels.
RANDOM_START = 1.0
GROWTH = 1.3
MAX_TRIES = 60
STRUCTURAL_SHARE = 0.2
# A split blurs one half this much more (in sigma scales) and the other as much less.
SPLIT_BLUR = 1.0
# A point is unexplored when no candidate lies within this share of the radius.
UNEXPLORED_SHARE = 0.25
# Consecutive episodes without a new candidate before news stops opening episodes
# (as rules/scheduling.py's BARREN_LIMIT).
BARREN_LIMIT = 3
# News may grow the pool past the stage's n, up to NEWS_GROWTH * n, while the stage's
# tests left still give every candidate of the grown pool MIN_TESTS_EACH tests on
# average (thesis 4.4's four samples per candidate: enough for a mean and a variance).
NEWS_GROWTH = 1.0
MIN_TESTS_EACH = 4
# Rule 3's neighbourhood: "children" (C_ref's children with a score, well-tested or not,
# alive or cut: the neighbourhood as explored from C_ref, the candidates thesis 5.5's
# "transforms from the reference candidate to the neighbors" lead to), "tested" (every
# candidate within the radius with a score, well-tested or not, alive or cut) or
# "well-tested" (only the linked well-tested neighbours, the ones rules 2 and 4 read).
# The two radius readings can hardly hold: C_ref is drawn from the top third and its
# parent and siblings lie within the radius and are top third too (session 8's five
# acceptance runs: of 162 judged turns the best neighbour stood in the top third in 152;
# rule 3 fired in 3 turns, in 2 of the 5 runs; 2 of 10 runs with seeds 0-9).  Judging
# the children, rule 3 holds when what was made from C_ref all fell below the top two
# thirds.  Measured (session 9, `teacher tune --budget 400 --time work --seed S`, S =
# 0..9, built-in database): rule 3 fired in 5 of 10 runs (radius reading: 2 of 10) on
# this machine's work-clock calibration, and in 8 of 10 with TEACHER_WORK_SCALE=1; the
# selected candidates' estimates paired -0.0002 +- 0.0015.  bench/peers.py at 800
# subtests, 30 seeds, paired against "tested": 2001 split -0.0004 +- 0.0020, 2005
# scenes +0.0005 +- 0.0010.
RULE3_NEIGHBOURS = "children"
# Channel parameters whose random steps (rule 7) are relative: a step of one scale
# multiplies the value by LOG_STEP (from at least the parameter's resolution), so small
# thresholds move in small steps and large ones in large steps.
LOG_STEPS: tuple[str, ...] = ()
LOG_STEP = 1.5
# Rule 5 takes a transform that lowered the quality backwards (from its child to its
# parent, applied to C_ref).  REVERSE_STRUCTURAL: also a structural one (a channel added,
# removed, split or merged), whose reverse applied to another candidate is no "other
# direction" at all.
REVERSE_STRUCTURAL = True
# Rule 7's random directions lean the way the run's known transforms say each parameter
# pays (each component's sign is drawn with knowledge_base/transforms.py's Leaning, learnt
# afresh at every firing).  LEAN: False, symmetric as in the thesis; True or "known", from
# the Transform facts (child and parent well-tested); "children", from every generated
# child with at least LEAN_COMMON tiles in common with its parent (its paired gain so
# far: earlier and from more children, cut ones included, but noisier).
# Measured (session 8, bench/peers.py arm teacher-leansweep = LEAN True with SWEEP_SHARE
# 0.2, paired against the default over seeds, --time work): 2001 split +0.0030 +- 0.0022
# at 800 subtests (30 seeds, better in 20), -0.0010 +- 0.0055 at 400 (20 seeds); 2005
# scenes +0.0001 +- 0.0023 at 800 (30), +0.0026 +- 0.0045 at 400 (20); t0 10 ms, q 300/s
# at 800: +0.0010 +- 0.0023 (2001, 20 seeds), -0.0002 +- 0.0077 (2005, 10); e_max 2.5 px
# at 800: -0.0015 +- 0.0031 (2001, 20), -0.0004 +- 0.0027 (2005, 20).  Pooled over the
# 170 pairs, +0.0006 +- 0.0012.  Each alone, and LEAN "children", was within +-0.0025 of
# the default at 800 (10 seeds).  One cell of eight pays beyond its interval and the pool
# does not, so alone they stayed off.  With the model rule (rules/model_proposals.py) they
# paid (session 9, arm teacher-model-leansweep, rule 3's radius reading: pooled over the
# same eight cells, 170 pairs, +0.0016 +- 0.0010 against that default, +0.0035 +- 0.0012
# against optuna-sha), so since session 10 all three are the default; remeasured with rule
# 3's children reading (2001 split and 2005 scenes at 800 subtests, 30 seeds each, paired
# against the session 9 default): 2001 +0.0017 +- 0.0027 (better in 16), 2005 +0.0024 +-
# 0.0025 (18), pooled +0.0020 +- 0.0018 over the 60 pairs; against optuna-sha +0.0012 +-
# 0.0022 and +0.0031 +- 0.0024.  Over all eight cells (session 10, 20-30 seeds each): 170
# pairs +0.0017 +- 0.0012 against the default before (worst cell 2005 e_max -0.0012 +-
# 0.0030), 210 pairs +0.0040 +- 0.0011 against optuna-sha (ahead in every cell).
# bench/peers.py arm teacher-s9 is the default before.
# LEAN "channel": as True, and each channel leans by its own place counted from the
# finest (knowledge_base/transforms.py Leaning.by_place), centred on the pooled lean.
LEAN: bool | str = True
LEAN_COMMON = 2
# A try of rule 7 is, with this probability, a sweep: one channel parameter moved by the
# same step in every channel (every channel's thresholds lowered together, say), a
# transform of its own kind that rules 5 and 6 can follow from a C_ref of any channel count.
SWEEP_SHARE = 0.2


def news_room(size: int, n: int, tests: int, spent: int) -> bool:
    """decide_generate_on_news's room: the pool is below the stage's n, or below
    NEWS_GROWTH * n with MIN_TESTS_EACH tests left for each candidate of the grown pool."""
    if size < n:
        return True
    return size < math.ceil(NEWS_GROWTH * n) and tests - spent >= MIN_TESTS_EACH * (size + 1)


# ------------------------------------------------------------ the table

@dataclass(frozen=True)
class Step:
    """One row of Table 5.2: at ``step``, ``rule`` (rank ``rank``) may act; when its
    condition does not hold, the episode passes to ``then`` with the note ``passes``
    (a function of the episode's Survey, or None)."""

    step: str
    rule: str
    rank: int
    then: str = ""
    passes: object = None


def _pass_rule2(s) -> str:
    return "rule 2: no better neighbour with the greatest disparity; C_ref kept"


def _pass_rule3(s) -> str:
    if s is None or not s["judged"]:
        what = ("candidate near C_ref is well-tested" if RULE3_NEIGHBOURS == "well-tested"
                else "child of C_ref has been tested" if RULE3_NEIGHBOURS == "children"
                else "candidate near C_ref has been tested")
        return (f"rule 3: no {what}, so there is no neighbourhood to judge; C_ref kept")
    if s["incumbent"] == s["ref"]:
        return "rule 3: C_ref is the incumbent; C_ref kept"
    cid, score, how = max(s["judged"], key=lambda m: (m[1], -m[0]))
    who = "child" if RULE3_NEIGHBOURS == "children" else "neighbour"
    return (f"rule 3: {who} C{cid} of C{s['ref']} ({how}, score {score:.4g}) is in the "
            f"top two thirds (score ≥ {s['two_thirds']:.4g}; {_standing(s)}); C_ref kept")


def _standing(s) -> str:
    """Where rule 3's best judged neighbour stands among the pool's well-tested, and the cut."""
    n = s["ranked"]
    return (f"by score the best is no. {s['place']} of the {n} well-tested in the pool, "
            f"the cut no. {max(1, math.ceil(2 * n / 3))}")


def _pass_rule4(s) -> str:
    return "rule 4: C_ref has no well-tested neighbour and no known transform near it"


def _pass_rule5(s) -> str:
    return "rule 5: no transform is known near C_ref or anywhere in the run; over to rule 7"


TABLE_5_2 = (
    Step("select", "rule1_select_reference", 80),
    Step("prefer", "rule2_prefer_better_neighbour", 66, "fallback", _pass_rule2),
    Step("fallback", "rule3_fall_back_to_incumbent", 65, "widest", _pass_rule3),
    Step("widest", "rule4_widest_neighbour", 64, "basis", _pass_rule4),
    Step("basis", "rule5_basis_transform", 63, "apply", _pass_rule5),
    Step("apply", "rule6_follow_basis", 62),
    Step("random", "rule7_random_transform", 61),
)
STEPS = {s.step: s for s in TABLE_5_2}
_RANK = {s.rule: s.rank for s in TABLE_5_2}
# Steps whose rule may not hold; the episode then passes on (or ends, when barren).
PASSING = tuple(s.step for s in TABLE_5_2 if s.then) + ("barren",)


def _rank(name: str) -> int:
    return _RANK[name]


# ----------------------------------------------------------- conditions

def widest(members, ref_mean: float):
    """(cid, delta) of the neighbour with the greatest |quality disparity| from C_ref."""
    if not members:
        return None
    cid, mean = max(members, key=lambda m: (abs(m[1] - ref_mean), -m[0]))
    return cid, mean - ref_mean


def better_widest(members, ref_mean: float) -> bool:
    """Rule 2's condition: the widest-disparity neighbour is better than C_ref."""
    w = widest(members, ref_mean)
    return w is not None and w[1] > 0


def none_in_top_two_thirds(judged, two_thirds: float) -> bool:
    """Rule 3's condition: C_ref has tested neighbours and none reaches the top two thirds
    (``judged``: (cid, score, ...) of every neighbour with a performance estimate)."""
    return bool(judged) and all(m[1] < two_thirds for m in judged)


def judged_state(c) -> str:
    """How a neighbour's performance is known, for rule 3's notes."""
    if c["well_tested"]:
        return "well-tested" if c["alive"] else "well-tested, cut"
    return f"{c['n']} tests" + ("" if c["alive"] else ", cut")


def scores_now(engine, cands) -> dict[int, float]:
    """cid -> score (quality on the average image) of ``cands``, from the run's blocked
    model as it stands now (the numbers guidance, stage cuts and selection compare)."""
    cands = list(cands)
    if not cands:
        return {}
    mean, _ = engine.pool_statistics(cands)
    return dict(zip([c["cid"] for c in cands], mean.tolist()))


# A Candidate field read for every well-tested candidate, read with its default without
# Fact.__missing__ (a field left at its default is not in the fact's dict).
_ALIVE = Candidate._defaults["alive"]


def _well_tested(engine, *, alive_only: bool) -> list:
    """The well-tested candidates (alive ones only, or all), in no particular order:
    callers sort them by score and cid."""
    wt = engine.facts_where(Candidate, "well_tested", True)
    return [c for c in wt if c.get("alive", _ALIVE)] if alive_only else wt


def _ranked_well_tested(engine, *, alive_only: bool = True, score=None) -> list:
    wt = _well_tested(engine, alive_only=alive_only)
    score = score if score is not None else scores_now(engine, wt)
    wt.sort(key=lambda c: (-score[c["cid"]], c["cid"]))
    return wt


def _survey(engine, eid: int, ref: int) -> Survey:
    # Scores are read for the candidates the survey looks at: the well-tested, the
    # neighbours it judges and C_ref (the model's score of a candidate does not depend
    # on which others are asked with it; one read, so the model is refitted as before).
    ranked = _well_tested(engine, alive_only=False)
    wt_cids = {c["cid"] for c in ranked}
    me = engine.candidate(ref)
    linked = sorted(f["b"] for f in engine.facts_where(Neighbor, "a", ref) if f["b"] in wt_cids)
    policy = engine.one_fact(Policy)
    radius = policy["radius"] if policy is not None else math.inf
    # Rule 3's neighbourhood: the linked well-tested neighbours (Neighbor facts), and every
    # candidate not (or no longer) well-tested within the radius that link_neighbourhood
    # uses, tested at least once: its score is its performance so far.
    # With RULE3_NEIGHBOURS = "well-tested", only the linked well-tested neighbours.
    near_ref = set(linked)
    if RULE3_NEIGHBOURS == "children":
        near_ref = {c["cid"] for c in engine.facts_where(Candidate, "parent", ref)
                    if c["n"] > 0}
    elif RULE3_NEIGHBOURS != "well-tested":
        within = (engine.known_points().within(me["params"], radius) if math.isfinite(radius)
                  else [(0.0, c["cid"]) for c in engine.candidates()])
        for _, o in within:
            if o != ref and o not in wt_cids:
                c = engine.candidate(o)
                if c["n"] > 0 and not c["well_tested"]:
                    near_ref.add(o)
    extra = [engine.candidate(o) for o in sorted(near_ref | {ref}) if o not in wt_cids]
    score = scores_now(engine, ranked + extra)
    ranked.sort(key=lambda c: (-score[c["cid"]], c["cid"]))
    alive = [c for c in ranked if c.get("alive", _ALIVE)]
    members = sorted((b, score[b]) for b in linked)
    judged = tuple(
        (c["cid"], score[c["cid"]], judged_state(c))
        for c in (engine.candidate(o) for o in sorted(near_ref)))
    k = max(1, math.ceil(2 * len(alive) / 3))
    two_thirds = score[alive[k - 1]["cid"]] if alive else -math.inf
    incumbent = alive[0]["cid"] if alive else ref
    best = max((m[1] for m in judged), default=None)
    place = 1 + sum(score[c["cid"]] > best for c in alive) if best is not None else 0
    near = {ref} | {m[0] for m in members}
    transforms = list(engine.all_facts(Transform))
    local = sorted(f["child"] for f in transforms if f["parent"] in near or f["child"] in near)
    return Survey(eid=eid, ref=ref, ref_mean=score[ref], members=tuple(members),
                  judged=judged, two_thirds=float(two_thirds), incumbent=int(incumbent),
                  transforms=tuple(local), remembered=len(transforms),
                  ranked=len(alive), place=int(place))


def _transforms_by_child(engine) -> dict:
    """child -> its Transform fact (the first in ``all_facts`` order, as _transform_of)."""
    out: dict = {}
    for f in engine.all_facts(Transform):
        out.setdefault(f["child"], f)
    return out


# Rule 5 weighs every known transform at every firing, and C_ref is often a candidate it
# has weighed them for before: the reverse of a Transform (child back to parent) and where
# a change leads from a point depend only on the space, the points and the change, which
# never change, so each is worked out once.
_REVERSES = tf.PerSpace(50_000)
_APPLIED = tf.PerSpace(50_000)


def _reverse(space: ParameterSpace, child: Params, parent: Params) -> Change | None:
    """tf.describe(space, child, parent), worked out once per space and pair of points."""
    return _REVERSES.get(space, (child, parent), lambda: tf.describe(space, child, parent))


def _apply(space: ParameterSpace, point: Params, change: Change) -> Params | None:
    """tf.apply(space, point, change), worked out once per space, point and change."""
    try:
        hash((point, change))
    except TypeError:   # a change holding lists: not a key
        return tf.apply(space, point, change)
    return _APPLIED.get(space, (point, change), lambda: tf.apply(space, point, change))


def _transform_of(engine, child: int):
    for f in engine.all_facts(Transform):
        if f["child"] == child:
            return f
    return None


def random_transform_search(space: ParameterSpace, ref: Params, basis: Change | None,
                            existing: list[Change], known: list[Params], radius: float,
                            rng: np.random.Generator, lean: tf.Leaning | None = None,
                            ) -> tuple[Params, Change, int] | None:
    """Rule 7: progressively greater random transforms until one reaches unexplored space.

    Starts from the basis move (or no change) and replaces one part with a
    random one: a channel's values, or the shared values (the only part of a
    space without channels); with probability STRUCTURAL_SHARE it makes a
    structural change instead (a channel added, removed, split or merged), and
    with probability SWEEP_SHARE a sweep (one parameter moved alike in every
    channel).  With a ``lean``, each direction's components take the sign that
    the known transforms say pays, with its learnt probability.
    A change similar to an existing transform is rejected, and the magnitude
    grows after each rejection.  Returns the new point, the change and the
    number of tries, or None.
    """
    k_ch = ref.n_channels
    m = len(space.channel)
    if basis is not None and basis.kind == "move" and len(basis.move) == k_ch:
        base_move, base_shared = list(basis.move), tuple(basis.shared)
    else:
        base_move = [tuple(0.0 for _ in space.channel) for _ in range(k_ch)]
        base_shared = tuple(0.0 for _ in space.shared)
    if len(base_shared) != len(space.shared):
        base_shared = tuple(0.0 for _ in space.shared)
    slots = list(range(k_ch)) + (["shared"] if space.shared else [])
    if not slots:
        return None
    magnitude = RANDOM_START
    against = tf.SimilarTo(space, existing)
    for tries in range(1, MAX_TRIES + 1):
        change = None
        if k_ch and SWEEP_SHARE > 0 and rng.random() < SWEEP_SHARE:
            change = _random_sweep(space, magnitude, lean, rng)
        elif k_ch and rng.random() < STRUCTURAL_SHARE:
            change = _random_structure(space, ref, magnitude, rng)
        if change is None:
            slot = slots[int(rng.integers(len(slots)))]
            if slot == "shared":
                d = rng.normal(size=len(space.shared))
                if lean is not None:
                    d = _leant(d, lean.shared, rng)
                d /= max(1e-12, float(np.linalg.norm(d)))
                shared = tuple(float(x * magnitude * p.scale) for x, p in zip(d, space.shared))
                change = Change("move", tuple(base_move), shared)
            else:
                d = rng.normal(size=m)
                if lean is not None:
                    d = _leant(d, lean.for_channel(slot, k_ch), rng)
                d /= max(1e-12, float(np.linalg.norm(d)))
                deltas = channel_step(space, ref.channels[slot], d * magnitude)
                if against.any_channel(deltas, slot, k_ch):
                    magnitude *= GROWTH
                    continue
                mv = list(base_move)
                mv[slot] = deltas
                change = Change("move", tuple(mv), base_shared)
        if against.any(change):
            magnitude *= GROWTH
            continue
        point = tf.apply(space, ref, change)
        if point is not None and space.unexplored(point, known, UNEXPLORED_SHARE * radius):
            return point, change, tries
        magnitude *= GROWTH
    return None


def _leant(d: np.ndarray, up: tuple[float, ...], rng: np.random.Generator) -> np.ndarray:
    """``d`` with each component's sign drawn: up with the learnt probability ``up``."""
    return np.abs(d) * np.where(rng.random(d.size) < np.asarray(up), 1.0, -1.0)


def _random_sweep(space: ParameterSpace, magnitude: float, lean: tf.Leaning | None,
                  rng: np.random.Generator) -> Change:
    """A sweep: one channel parameter, drawn at random, moved ``magnitude`` scales in
    every channel, up or down at random (with the ``lean``'s probability when given)."""
    m = len(space.channel)
    i = int(rng.integers(m))
    up = lean.channel[i] if lean is not None else 0.5
    sign = 1.0 if rng.random() < up else -1.0
    offset = [0.0] * m
    offset[i] = float(sign * magnitude * space.channel[i].scale)
    return Change("sweep", offset=tuple(offset))


def channel_step(space: ParameterSpace, values, units) -> tuple[float, ...]:
    """The deltas of one channel moved ``units`` parameter scales: linear steps, or for
    the parameters named in LOG_STEPS a factor of LOG_STEP per scale (from at least the
    parameter's resolution, so a value of 0 can move)."""
    out = []
    for p, v, u in zip(space.channel, values, units):
        if p.name in LOG_STEPS and not p.log and not p.choices:
            base = max(v, p.low, p.resolution)
            out.append(float(base * LOG_STEP ** float(u) - v))
        else:
            out.append(float(u * p.scale))
    return tuple(out)


def _random_structure(space: ParameterSpace, ref: Params, magnitude: float,
                      rng: np.random.Generator) -> Change | None:
    """A random structural change of ``ref`` that its channel count allows, or None."""
    n = ref.n_channels
    kinds = []
    if n < space.max_channels:
        kinds += ["add", "split"]
    if n > max(1, space.min_channels):
        kinds += ["remove", "merge"]
    if not kinds:
        return None
    kind = kinds[int(rng.integers(len(kinds)))]
    m = len(space.channel)

    def offset(scale_factor: float) -> tuple:
        d = rng.normal(size=m)
        d /= max(1e-12, float(np.linalg.norm(d)))
        return tuple(float(x * scale_factor * p.scale) for x, p in zip(d, space.channel))

    sigma = next((i for i, p in enumerate(space.channel) if p.name == "sigma"), None)
    if kind == "add":
        at = int(rng.integers(n + 1))
        off = list(offset(magnitude))
        if sigma is not None:
            # a channel in front is coarser, one behind finer (thesis 5.1: coarse to fine)
            s = space.channel[sigma].scale * max(1.0, magnitude)
            off[sigma] = s if at == 0 else (-s if at >= n else off[sigma])
        return Change("add", at=at, offset=tuple(off))
    if kind == "remove":
        return Change("remove", at=int(rng.integers(n)))
    if kind == "split":
        a, b = [0.0] * m, [0.0] * m
        if sigma is not None:
            s = space.channel[sigma].scale * SPLIT_BLUR * max(1.0, magnitude / 2)
            a[sigma], b[sigma] = s, -s
        else:
            a, b = list(offset(magnitude / 2)), list(offset(magnitude / 2))
        return Change("split", at=int(rng.integers(n)), offset=tuple(a), offset2=tuple(b))
    return Change("merge", at=int(rng.integers(n - 1)), offset=offset(magnitude / 2)
                  if magnitude > RANDOM_START else tuple(0.0 for _ in space.channel))


def _blocked(space: ParameterSpace, ref: Params, change: Change, point: Params | None,
             known: list[Params], radius: float) -> list[Params]:
    """Candidates in the basis direction: along the move (for a move of C_ref's
    channel count), or at the point it leads to."""
    if point is None:
        return []
    if change.kind == "move" and len(change.move) == ref.n_channels:
        # in_direction leaves ``ref`` itself out.
        return space.in_direction(ref, Move(change.move, change.shared if change.shared
                                            else tuple(0.0 for _ in space.shared)), known)
    if isinstance(known, PointSet):
        return [known.point(key) for _, key in known.within(point, UNEXPLORED_SHARE * radius)
                if known.point(key) != ref]
    return [p for p in known if p != ref
            and space.distance(p, point) <= UNEXPLORED_SHARE * radius]


# ---------------------------------------------------------------- rules

class Generation:
    @Rule(
        AS.pool << Pool(news=MATCH.news, size=MATCH.size, barren=MATCH.barren),
        TEST(lambda news, barren: news > 0 and barren < BARREN_LIMIT),
        Stage(n=MATCH.n, tests=MATCH.tests, opened=MATCH.opened),
        Deadline(used=MATCH.used, budget=MATCH.budget, issued=MATCH.issued),
        TEST(lambda size, n, used, budget, tests, issued, opened:
             used < budget and news_room(size, n, tests, issued - opened)),
        salience=rank("decide_generate_on_news"),
    )
    def decide_generate_on_news(self, pool, news, size, n):
        """Something new is known (a candidate became well-tested, a transform's outcome
        became known) and the stage has room (below its n, or below NEWS_GROWTH * n while
        its tests left allow): generate from it now, not at a set pace."""
        self.change(pool, news=0)
        self.assert_fact(Action(kind="generate",
                                reason=f"{news} new thing(s) known; pool holds {size} of n={n}"))

    @Rule(
        AS.ep << Episode(eid=MATCH.eid, step="select"),
        NOT(Candidate(well_tested=True, alive=True)),
        salience=rank("start_without_well_tested"),
    )
    def start_without_well_tested(self, ep, eid):
        """Start of a run: no candidate in the pool is well-tested yet, so take the one
        with the best sample mean (a seed if none is tested) as C_ref and go to rule 7's
        random transforms."""
        pool = self.candidates(alive=True) or self.candidates()
        tested = [c for c in pool if c["n"] > 0]
        if tested:
            score = scores_now(self, tested)
            ref = max(tested, key=lambda c: (score[c["cid"]], -c["cid"]))
            why = f"best score {score[ref['cid']]:.4g} over {ref['n']} tests"
        else:
            ref = pool[int(self.rng.integers(len(pool)))]
            why = "chosen at random, nothing is tested yet"
        self.change(ep, ref=ref["cid"], step="random")
        self.note(f"start: no candidate is well-tested yet; C_ref = C{ref['cid']} ({why})",
                  cids=[ref["cid"]], episode=eid)

    @Rule(
        AS.ep << Episode(eid=MATCH.eid, step="select"),
        EXISTS(Candidate(well_tested=True, alive=True)),
        salience=_rank("rule1_select_reference"),
    )
    def rule1_select_reference(self, ep, eid):
        """Table 5.2 rule 1: randomly select C_ref from the top third of the well-tested
        candidates still in the pool."""
        wt = _ranked_well_tested(self)
        top = wt[: max(1, math.ceil(len(wt) / 3))]
        ref = top[int(self.rng.integers(len(top)))]
        self.change(ep, ref=ref["cid"], step="prefer")
        self.note(f"rule 1: C_ref = C{ref['cid']}, drawn from the top third "
                  f"({len(top)} of {len(wt)} well-tested in the pool)", cids=[ref["cid"]],
                  episode=eid)

    @Rule(
        Episode(eid=MATCH.eid, ref=MATCH.ref),
        NOT(Survey(eid=MATCH.eid, ref=MATCH.ref)),
        TEST(lambda ref: ref > 0),
        salience=rank("survey_neighbourhood"),
    )
    def survey_neighbourhood(self, eid, ref):
        """Whenever C_ref changes, survey its well-tested neighbourhood and the known
        transforms near it for rules 2-5."""
        for old in list(self.all_facts(Survey)):
            if old["eid"] == eid:
                self.retract(old)
        self.assert_fact(_survey(self, eid, ref))
        self.mark(episode=eid)

    @Rule(
        AS.ep << Episode(eid=MATCH.eid, step="prefer", ref=MATCH.ref),
        Survey(eid=MATCH.eid, ref=MATCH.ref, members=MATCH.members, ref_mean=MATCH.ref_mean),
        TEST(lambda members, ref_mean: better_widest(members, ref_mean)),
        salience=_rank("rule2_prefer_better_neighbour"),
    )
    def rule2_prefer_better_neighbour(self, ep, eid, ref, members, ref_mean):
        """Table 5.2 rule 2: a better neighbour with the greatest disparity replaces C_ref."""
        cid, delta = widest(members, ref_mean)
        self.change(ep, ref=cid, step="fallback")
        self.note(f"rule 2: C{cid} is better than C{ref} by {delta:.4g} with the greatest "
                  f"disparity of {len(members)} neighbours; C_ref = C{cid}",
                  cids=[ref, cid], episode=eid)

    @Rule(
        AS.ep << Episode(eid=MATCH.eid, step="fallback", ref=MATCH.ref),
        Survey(eid=MATCH.eid, ref=MATCH.ref, judged=MATCH.judged,
               two_thirds=MATCH.cut, incumbent=MATCH.inc),
        TEST(lambda judged, cut, inc, ref: inc != ref and none_in_top_two_thirds(judged, cut)),
        salience=_rank("rule3_fall_back_to_incumbent"),
    )
    def rule3_fall_back_to_incumbent(self, ep, eid, ref, judged, cut, inc):
        """Table 5.2 rule 3: no candidate in C_ref's neighbourhood has a performance in the
        top two thirds of the well-tested: use C_inc.  The neighbourhood is C_ref's
        children with a performance estimate (RULE3_NEIGHBOURS; well-tested or not, alive
        or cut by a stage): only C_ref must be worthy of reference, and a good C_ref's bad
        children are typically cut before they are well-tested."""
        best = max(judged, key=lambda m: (m[1], -m[0]))
        how = ", ".join(f"C{c} {score:.4g} ({state})" for c, score, state in judged[:4])
        more = f" and {len(judged) - 4} more" if len(judged) > 4 else ""
        self.change(ep, ref=inc, step="widest")
        kind, kinds = {"well-tested": ("well-tested neighbour", "well-tested neighbours"),
                       "children": ("tested child", "tested children")}.get(
            RULE3_NEIGHBOURS, ("tested neighbour", "tested neighbours"))
        survey = next((s for s in self.all_facts(Survey) if s["eid"] == eid), None)
        where = f"; {_standing(survey)}" if survey is not None else ""
        who = (f"C{ref}'s only {kind} does not reach" if len(judged) == 1 else
               f"none of C{ref}'s {len(judged)} {kinds} reaches")
        self.note(f"rule 3: {who} the top "
                  f"two thirds (score ≥ {cut:.4g}; best C{best[0]} {best[1]:.4g}{where}): "
                  f"{how}{more}; C_ref = incumbent C{inc}",
                  cids=[ref, inc, *(m[0] for m in judged[:4])], episode=eid)

    @Rule(
        AS.ep << Episode(eid=MATCH.eid, step="widest", ref=MATCH.ref),
        Survey(eid=MATCH.eid, ref=MATCH.ref, members=MATCH.members, ref_mean=MATCH.ref_mean,
               transforms=MATCH.local),
        TEST(lambda members, local: len(members) > 0 or len(local) > 0),
        salience=_rank("rule4_widest_neighbour"),
    )
    def rule4_widest_neighbour(self, ep, eid, ref, members, ref_mean, local):
        """Table 5.2 rule 4: find C_max and T_max, the known transform of C_ref's
        neighbourhood with the greatest quality change Delta (paired on common tiles);
        with no transform known there yet, the neighbour of greatest score disparity."""
        by_child = _transforms_by_child(self) if local else {}
        facts = [by_child[c] for c in local if c in by_child]
        if facts:
            f = max(facts, key=lambda f: (abs(f["gain"]), -f["child"]))
            cid = f["child"]
            self.change(ep, cmax=cid, delta=float(f["gain"]), step="basis")
            self.note(f"rule 4: C_max = C{cid}, T_max = {f['change'].text()} from "
                      f"C{f['parent']}, Δ = {f['gain']:+.4g} ± {f['half']:.2g} paired on "
                      f"{f['common']} tiles (greatest of {len(facts)} known transforms near "
                      f"C{ref})", cids=[ref, cid, f["parent"]], episode=eid)
            return
        cid, delta = widest(members, ref_mean)
        t = tf.describe(self.space, self.candidate(ref)["params"], self.candidate(cid)["params"])
        self.change(ep, cmax=cid, delta=float(delta), step="basis")
        self.note(f"rule 4: C_max = C{cid}, T_max = {t.text() if t else '?'}, Δ = {delta:+.4g} "
                  "by score (no transform near C_ref is known yet)", cids=[ref, cid],
                  episode=eid)

    @Rule(
        AS.ep << Episode(eid=MATCH.eid, step="basis", ref=MATCH.ref),
        Survey(eid=MATCH.eid, ref=MATCH.ref, members=MATCH.members, ref_mean=MATCH.ref_mean,
               transforms=MATCH.local, remembered=MATCH.remembered),
        TEST(lambda members, local, remembered: members or local or remembered),
        Policy(radius=MATCH.radius),
        salience=_rank("rule5_basis_transform"),
    )
    def rule5_basis_transform(self, ep, eid, ref, members, ref_mean, local, remembered,
                              radius):
        """Table 5.2 rule 5: the transform with the highest increase in C_ref's neighbourhood
        is the basis: a Transform fact near C_ref, taken forwards when its child was better
        and backwards when it was worse (paired gains); else, from the neighbours' scores, the
        step from the worst neighbour into C_ref continued; else the best transform
        remembered anywhere in the run.  Of transforms that lead where a candidate already
        lies, the next best is taken; says whether the basis is clear."""
        me = self.candidate(ref)["params"]
        options, where_from = self._basis_options(ref, me, members, ref_mean, local)
        if not options:
            self.change(ep, step="apply", basis=None, basis_clear=False)
            self.note("rule 5: no transform near C_ref or remembered applies to it with a "
                      "gain; over to rule 7", episode=eid)
            return
        known = self.known_points()
        skipped = 0
        for option in options:
            point = option[3] if len(option) > 3 else _apply(self.space, me, option[0])
            if point is not None and not _blocked(self.space, me, option[0], point, known,
                                                  radius):
                break
            skipped += 1
        clear = skipped < len(options)
        basis, source, how = options[skipped][:3] if clear else options[0][:3]
        self.change(ep, basis=basis, basis_from=source, basis_clear=clear, step="apply")
        where = (f"no candidate lies in its direction ({skipped} better one(s) of "
                 f"{len(options)} {where_from} blocked)" if clear and skipped else
                 "no candidate lies in its direction" if clear else
                 f"candidates lie in the direction of all {len(options)} {where_from}")
        self.note(f"rule 5: basis transform {basis.text()} {how}; {where}",
                  cids=[ref, source], episode=eid)

    def _transform_options(self, me, facts) -> list:
        """(increase, change, child, how, point) for each Transform fact, forwards when it
        raised the quality and backwards when it lowered it, that applies to ``me``
        (``point``: where it leads from ``me``)."""
        out = []
        space = self.space
        for f in facts:
            gain = f["gain"]
            if gain > 0:
                change = f["change"]
            elif gain < 0 and (REVERSE_STRUCTURAL or f["kind"] == "move"):
                p, c = self.candidate(f["parent"]), self.candidate(f["child"])
                if p is None or c is None:
                    continue
                change = _reverse(space, c["params"], p["params"])
            else:
                continue
            if change is None:
                continue
            point = _apply(space, me, change)
            if point is None:
                continue
            how = (f"C{f['parent']} → C{f['child']}" if gain > 0 else
                   f"C{f['child']} → C{f['parent']} (the reverse of {f['rule']})")
            half = f["half"] if math.isfinite(f["half"]) else 0.0
            out.append((abs(gain), change, f["child"],
                        f"{how}, +{abs(gain):.4g} ± {half:.2g} paired on "
                        f"{f['common']} tiles", point))
        out.sort(key=lambda o: (-o[0], o[2]))
        return out

    def _basis_options(self, ref, me, members, ref_mean, local):
        """Rule 5's transforms, best first, as (change, Transform child or 0, how[, point]),
        and where they came from (``point``, where known: where the change leads from
        ``me``)."""
        by_child = _transforms_by_child(self) if local else {}
        facts = [by_child[c] for c in local if c in by_child]
        near = self._transform_options(me, facts)
        if near:
            return [(c, src, f"{how}, of {len(facts)} known near C{ref}", point)
                    for _, c, src, how, point in near], "known near C_ref"
        same = [m for m in members if self.candidate(m[0])["params"].n_channels == me.n_channels]
        if same:
            worst_cid, worst = min(same, key=lambda m: (m[1], m[0]))
            if worst < ref_mean:
                t = tf.move(self.space, self.candidate(worst_cid)["params"], me)
                return [(t, 0, f"from C{worst_cid} into C{ref} (+{ref_mean - worst:.4g} by "
                               "score)")], "by score"
            cid, best = max(same, key=lambda m: (m[1], -m[0]))
            t = tf.move(self.space, me, self.candidate(cid)["params"])
            return [(t, 0, f"from C{ref} towards C{cid} (+{best - ref_mean:.4g} by score)")], \
                "by score"
        anywhere = self._transform_options(
            me, [f for f in self.all_facts(Transform) if ref not in (f["parent"], f["child"])])
        return [(c, src, f"remembered {how} (none known near C{ref})", point)
                for _, c, src, how, point in anywhere], "remembered"

    @Rule(
        AS.ep << Episode(eid=MATCH.eid, step="apply", ref=MATCH.ref, basis=MATCH.basis,
                         basis_from=MATCH.source, basis_clear=True),
        Policy(radius=MATCH.radius),
        salience=_rank("rule6_follow_basis"),
    )
    def rule6_follow_basis(self, ep, eid, ref, basis, source, radius):
        """Table 5.2 rule 6: no candidate lies in the basis direction, so apply it to
        C_ref, unless a similar transform was taken from C_ref already."""
        me = self.candidate(ref)["params"]
        taken = [f for f in self.facts_where(Transform, "parent", ref)
                 if tf.similar(self.space, f["change"], basis)]
        point = _apply(self.space, me, basis)
        if taken or point is None or not self.space.unexplored(
                point, self.known_points(), UNEXPLORED_SHARE * radius):
            self.change(ep, basis_clear=False)
            why = (f"C{taken[0]['child']} was made from C{ref} by a similar transform"
                   if taken else "it lands on explored ground (a range edge or a known "
                   "candidate)")
            self.note(f"rule 6: {basis.text()} from C{ref}: {why}; over to rule 7", episode=eid)
            return
        self.retract(ep)
        known = _transform_of(self, source) if source else None
        origin = (f" (following the known transform C{known['parent']} → C{known['child']}, "
                  f"{known['rule']})" if known is not None else "")
        self.assert_fact(Proposal(eid=eid, params=point, parent=ref, rule="rule6_follow_basis",
                                  because=f"rule 6: C{ref} moved along {basis.text()}{origin}"))
        self.note(f"rule 6: apply {basis.text()}{origin} to C{ref}", cids=[ref, source],
                  episode=eid)
        self.ledger.proposed[eid] = basis

    @Rule(
        AS.ep << Episode(eid=MATCH.eid, ref=MATCH.ref, step=MATCH.step,
                         basis=MATCH.basis, basis_clear=False),
        TEST(lambda step: step in ("apply", "random")),
        Policy(radius=MATCH.radius),
        salience=_rank("rule7_random_transform"),
    )
    def rule7_random_transform(self, ep, eid, ref, step, basis, radius):
        """Table 5.2 rule 7: progressively greater random transforms (sometimes structural)
        until one leads to unexplored space, none similar to a transform from C_ref to a
        neighbour or to a known Transform; apply it to C_ref."""
        me = self.candidate(ref)["params"]
        known = self.known_points()
        existing = [
            tf.move(self.space, me, known.point(c)) for _, c in known.within(me, radius)
            if c != ref
        ] + [f["change"] for f in self.all_facts(Transform)]
        lean = (tf.leaning(self.space, self._outcomes(), per_channel=LEAN == "channel")
                if LEAN else None)
        found = random_transform_search(self.space, me, basis, existing, known, radius,
                                        self.rng, lean)
        if found is None:
            self.change(ep, step="barren")
            self.note(f"rule 7: no transform from C{ref} reached unexplored space in "
                      f"{MAX_TRIES} tries", cids=[ref], episode=eid)
            return
        point, t, tries = found
        self.retract(ep)
        kind = "structural" if t.structural else "sweep" if t.kind == "sweep" else "random"
        self.assert_fact(Proposal(eid=eid, params=point, parent=ref,
                                  rule="rule7_random_transform",
                                  because=f"rule 7: C{ref} moved along {kind} {t.text()}"))
        leant = f"; leaning on {lean.text(self.space)}" if lean is not None else ""
        self.note(f"rule 7: {kind} {t.text()} from C{ref} reaches unexplored space after "
                  f"{tries} tries{leant}", cids=[ref], episode=eid)
        self.ledger.proposed[eid] = t

    def _outcomes(self) -> list:
        """(change, paired gain) of the transforms rule 7's lean learns from (LEAN)."""
        if LEAN != "children":
            return [(f["change"], f["gain"]) for f in self.all_facts(Transform)]
        out = []
        made_by = self.ledger.made_by
        for c in self.candidates():
            parent = c["parent"]
            if not parent or self.scores is None:
                continue
            diffs = self.scores.paired(parent, c["cid"])
            if len(diffs) < LEAN_COMMON:
                continue
            change = made_by.get(c["cid"])
            if change is None:
                p = self.candidate(parent)
                change = tf.describe(self.space, p["params"], c["params"]) if p else None
            if change is not None:
                out.append((change, float(np.mean(diffs))))
        return out

    @Rule(
        AS.ep << Episode(eid=MATCH.eid, step=MATCH.step),
        TEST(lambda step: step in PASSING),
        salience=rank("episode_step_passes"),
    )
    def episode_step_passes(self, ep, eid, step):
        """A generation rule whose condition does not hold passes the episode to the next
        step of TABLE_5_2 (saying which condition failed); a barren episode ends."""
        survey = next((s for s in self.all_facts(Survey) if s["eid"] == eid), None)
        if step == "barren":
            self.retract(ep)
            if survey is not None:
                self.retract(survey)
            pool = self.one_fact(Pool)
            self.change(pool, barren=pool["barren"] + 1)
            self.note(f"generation episode {eid} ended without a new candidate", episode=eid)
            return
        row = STEPS[step]
        self.change(ep, step=row.then)
        self.note(row.passes(survey), episode=eid)

    @Rule(
        AS.proposal << Proposal(eid=MATCH.eid, params=MATCH.params, parent=MATCH.parent,
                                rule=MATCH.rule, because=MATCH.because),
        salience=rank("admit_proposal"),
    )
    def admit_proposal(self, proposal, eid, params, parent, rule, because):
        """A proposal that is new becomes a candidate of the pool, recording who made it
        and counting it in its rule's yield."""
        self.retract(proposal)
        for s in list(self.all_facts(Survey)):
            if s["eid"] == eid:
                self.retract(s)
        change = self.ledger.proposed.pop(eid, None)
        if params in self.known_points():
            pool = self.one_fact(Pool)
            self.change(pool, barren=pool["barren"] + 1)
            self.note(f"episode {eid}: {self.space.format(params)} is already a candidate",
                      episode=eid)
            return
        cid = self.add_candidate(params, origin=rule, parent=parent, episode=eid)
        self.event("proposed", cid, reason=because)
        if change is not None:
            self.ledger.made_by[cid] = change
        y = next((f for f in self.all_facts(Yield) if f["rule"] == rule), None)
        if y is None:
            self.assert_fact(Yield(rule=rule, group=rule_group(self, rule), made=1))
        else:
            self.change(y, made=y["made"] + 1)
        self.note(f"C{cid} = {self.space.format(params)} generated by {rule} from C{parent} "
                  f"({because})", cids=[cid, parent], episode=eid)


def rule_group(engine, rule: str) -> str:
    """The rule file (stem) a generating rule belongs to: the unit that gets turns."""
    where = engine.rule_files.get(rule, "")
    return where.rsplit("/", 1)[-1].removesuffix(".py") or "generation"
