"""Generation: Table 5.2, how TEACHER makes a new candidate.

Knowledge held here: the thesis's seven generation rules, each its own rule,
firing in order within one generation episode (the Episode fact's ``step``
says whose turn it is), each leaving its trace for `teacher why`:

1. pick C_ref at random from the top third of the well-tested candidates;
2. if a neighbour of C_ref is better and has the greatest quality disparity
   in the neighbourhood, use it instead;
3. if no neighbour of C_ref is in the top two thirds of the well-tested,
   use the incumbent C_inc instead;
4. find C_max, the neighbour with the greatest disparity from C_ref, and
   record T_max and the quality change Delta;
5. take the transform with the highest increase in the neighbourhood as the
   basis transform;
6. if no candidate lies in its direction, apply it to make the new candidate;
7. otherwise make progressively greater random transforms (one channel
   replaced at a time, rejected while similar to an existing transform of
   that channel) until one reaches unexplored space.

At the start nothing is well-tested; then the start rule takes the candidate
with the best sample mean as C_ref and goes straight to rule 7.  A rule whose
condition does not hold lets the episode pass to the next rule, and says so.
"""

from __future__ import annotations

import math

import numpy as np

from knowledge_base.expert import AS, EXISTS, MATCH, NOT, TEST, Rule
from knowledge_base.facts import Candidate, Episode, Neighbor, Policy, Pool, Proposal, Survey
from knowledge_base.ranks import rank
from knowledge_base.space import ParameterSpace, Params, Transform

# Rule 7: the first random channel transform has this magnitude (in scales),
# grows by GROWTH after every rejection, and gives up after MAX_TRIES.
RANDOM_START = 1.0
GROWTH = 1.3
MAX_TRIES = 60
# Two channel transforms are similar when their directions agree this well
# and their magnitudes are within a factor of two.
SIMILAR_COSINE = 0.9
# A point is unexplored when no candidate lies within this share of the radius.
UNEXPLORED_SHARE = 0.25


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


def none_in_top_two_thirds(members, two_thirds: float) -> bool:
    """Rule 3's condition: no neighbour reaches the top two thirds of the well-tested."""
    return all(mean < two_thirds for _, mean in members)


def _ranked_well_tested(engine) -> list:
    wt = [c for c in engine.candidates() if c["well_tested"]]
    wt.sort(key=lambda c: (-c["score"], c["cid"]))
    return wt


def _survey(engine, eid: int, ref: int) -> Survey:
    wt = _ranked_well_tested(engine)
    means = {c["cid"]: c["score"] for c in wt}
    members = sorted(
        (f["b"], means[f["b"]]) for f in engine.all_facts(Neighbor)
        if f["a"] == ref and f["b"] in means
    )
    me = engine.candidate(ref)
    k = max(1, math.ceil(2 * len(wt) / 3))
    two_thirds = wt[k - 1]["score"] if wt else -math.inf
    incumbent = wt[0]["cid"] if wt else ref
    return Survey(eid=eid, ref=ref, ref_mean=float(me["score"]), members=tuple(members),
                  two_thirds=float(two_thirds), incumbent=int(incumbent))


def _channel_similar(space: ParameterSpace, a, b) -> bool:
    na, nb = space.channel_magnitude(a), space.channel_magnitude(b)
    if na == 0 or nb == 0:
        return False
    va = [d / p.scale for p, d in zip(space.channel, a)]
    vb = [d / p.scale for p, d in zip(space.channel, b)]
    cos = sum(x * y for x, y in zip(va, vb)) / (na * nb)
    return cos >= SIMILAR_COSINE and 0.5 <= na / nb <= 2.0


def random_transform_search(space: ParameterSpace, ref: Params, basis: Transform | None,
                            existing: list[Transform], known: list[Params], radius: float,
                            rng: np.random.Generator) -> tuple[Params, Transform, int] | None:
    """Rule 7: progressively greater random transforms until one reaches unexplored space.

    Starts from the basis (or no change), replaces one channel's part with a
    random one, rejects it while it is similar to an existing transform of that
    channel, and grows the magnitude after each rejection.  Returns the new
    point, the transform and the number of tries, or None.
    """
    k_ch = ref.n_channels
    base = basis if basis is not None else Transform(
        tuple(tuple(0.0 for _ in space.channel) for _ in range(k_ch)),
        tuple(0.0 for _ in space.shared),
    )
    magnitude = RANDOM_START
    for tries in range(1, MAX_TRIES + 1):
        k = int(rng.integers(k_ch))
        direction = rng.normal(size=len(space.channel))
        direction /= max(1e-12, float(np.linalg.norm(direction)))
        deltas = tuple(float(d * magnitude * p.scale) for d, p in zip(direction, space.channel))
        if any(_channel_similar(space, deltas, t.channels[k]) for t in existing):
            magnitude *= GROWTH
            continue
        t = base.with_channel(k, deltas)
        point = space.apply(ref, t)
        if point is not None and space.unexplored(point, known, UNEXPLORED_SHARE * radius):
            return point, t, tries
        magnitude *= GROWTH
    return None


# ---------------------------------------------------------------- rules

class Generation:
    @Rule(
        AS.ep << Episode(eid=MATCH.eid, step="select"),
        NOT(Candidate(well_tested=True)),
        salience=rank("start_without_well_tested"),
    )
    def start_without_well_tested(self, ep, eid):
        """Start of a run: nothing is well-tested yet, so take the candidate with the best
        sample mean (a seed if none is tested) as C_ref and go to rule 7's random transforms."""
        pool = self.candidates()
        tested = [c for c in pool if c["n"] > 0]
        if tested:
            ref = max(tested, key=lambda c: (c["score"], -c["cid"]))
            why = f"best score {ref['score']:.4g} over {ref['n']} tests"
        else:
            ref = pool[int(self.rng.integers(len(pool)))]
            why = "chosen at random, nothing is tested yet"
        self.change(ep, ref=ref["cid"], step="random")
        self.note(f"start: no candidate is well-tested yet; C_ref = C{ref['cid']} ({why})",
                  cids=[ref["cid"]], episode=eid)

    @Rule(
        AS.ep << Episode(eid=MATCH.eid, step="select"),
        EXISTS(Candidate(well_tested=True)),
        salience=rank("rule1_select_reference"),
    )
    def rule1_select_reference(self, ep, eid):
        """Table 5.2 rule 1: randomly select C_ref from the top third of the well-tested."""
        wt = _ranked_well_tested(self)
        top = wt[: max(1, math.ceil(len(wt) / 3))]
        ref = top[int(self.rng.integers(len(top)))]
        self.change(ep, ref=ref["cid"], step="prefer")
        self.note(f"rule 1: C_ref = C{ref['cid']}, drawn from the top third "
                  f"({len(top)} of {len(wt)} well-tested)", cids=[ref["cid"]], episode=eid)

    @Rule(
        Episode(eid=MATCH.eid, ref=MATCH.ref),
        NOT(Survey(eid=MATCH.eid, ref=MATCH.ref)),
        TEST(lambda ref: ref > 0),
        salience=rank("survey_neighbourhood"),
    )
    def survey_neighbourhood(self, eid, ref):
        """Whenever C_ref changes, survey its well-tested neighbourhood for rules 2-5."""
        for old in list(self.all_facts(Survey)):
            if old["eid"] == eid:
                self.retract(old)
        self.assert_fact(_survey(self, eid, ref))
        self.current.episode = eid

    @Rule(
        AS.ep << Episode(eid=MATCH.eid, step="prefer", ref=MATCH.ref),
        Survey(eid=MATCH.eid, ref=MATCH.ref, members=MATCH.members, ref_mean=MATCH.ref_mean),
        TEST(lambda members, ref_mean: better_widest(members, ref_mean)),
        salience=rank("rule2_prefer_better_neighbour"),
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
        Survey(eid=MATCH.eid, ref=MATCH.ref, members=MATCH.members,
               two_thirds=MATCH.cut, incumbent=MATCH.inc),
        TEST(lambda members, cut, inc, ref: inc != ref and none_in_top_two_thirds(members, cut)),
        salience=rank("rule3_fall_back_to_incumbent"),
    )
    def rule3_fall_back_to_incumbent(self, ep, eid, ref, members, cut, inc):
        """Table 5.2 rule 3: no neighbour of C_ref in the top two thirds: use C_inc instead."""
        self.change(ep, ref=inc, step="widest")
        self.note(f"rule 3: none of C{ref}'s {len(members)} neighbours reaches the top two "
                  f"thirds (mean ≥ {cut:.4g}); C_ref = incumbent C{inc}",
                  cids=[ref, inc], episode=eid)

    @Rule(
        AS.ep << Episode(eid=MATCH.eid, step="widest", ref=MATCH.ref),
        Survey(eid=MATCH.eid, ref=MATCH.ref, members=MATCH.members, ref_mean=MATCH.ref_mean),
        TEST(lambda members: len(members) > 0),
        salience=rank("rule4_widest_neighbour"),
    )
    def rule4_widest_neighbour(self, ep, eid, ref, members, ref_mean):
        """Table 5.2 rule 4: find C_max, the neighbour with the greatest disparity from C_ref;
        record T_max and the quality change Delta."""
        cid, delta = widest(members, ref_mean)
        t = self.space.transform(self.candidate(ref)["params"], self.candidate(cid)["params"])
        self.change(ep, cmax=cid, delta=float(delta), step="basis")
        self.note(f"rule 4: C_max = C{cid}, T_max = {t.text()}, Δ = {delta:+.4g}",
                  cids=[ref, cid], episode=eid)

    @Rule(
        AS.ep << Episode(eid=MATCH.eid, step="basis", ref=MATCH.ref),
        Survey(eid=MATCH.eid, ref=MATCH.ref, members=MATCH.members, ref_mean=MATCH.ref_mean),
        TEST(lambda members: len(members) > 0),
        salience=rank("rule5_basis_transform"),
    )
    def rule5_basis_transform(self, ep, eid, ref, members, ref_mean):
        """Table 5.2 rule 5: the transform with the highest increase in C_ref's neighbourhood
        is the basis: the step from the worst neighbour into C_ref, continued through it
        (or, when every neighbour is better, the step towards the best one)."""
        me = self.candidate(ref)["params"]
        worst_cid, worst = min(members, key=lambda m: (m[1], m[0]))
        if worst < ref_mean:
            cid = worst_cid
            t = self.space.transform(self.candidate(cid)["params"], me)
            how = f"from C{cid} into C{ref} (+{ref_mean - worst:.4g})"
        else:
            cid, best = max(members, key=lambda m: (m[1], -m[0]))
            t = self.space.transform(me, self.candidate(cid)["params"])
            how = f"from C{ref} towards C{cid} (+{best - ref_mean:.4g})"
        known = [p for p in self.known_points() if p != me]
        blocked = self.space.in_direction(me, t, known)
        self.change(ep, basis=t, basis_clear=not blocked, step="apply")
        where = ("no candidate lies in its direction" if not blocked else
                 f"{len(blocked)} candidate(s) lie in its direction")
        self.note(f"rule 5: basis transform {t.text()} {how}; {where}",
                  cids=[ref, cid], episode=eid)

    @Rule(
        AS.ep << Episode(eid=MATCH.eid, step="apply", ref=MATCH.ref, basis=MATCH.basis,
                         basis_clear=True),
        Policy(radius=MATCH.radius),
        salience=rank("rule6_follow_basis"),
    )
    def rule6_follow_basis(self, ep, eid, ref, basis, radius):
        """Table 5.2 rule 6: no candidate in the basis direction, so apply it to C_ref."""
        me = self.candidate(ref)["params"]
        point = self.space.apply(me, basis)
        if point is None or not self.space.unexplored(point, self.known_points(),
                                                      UNEXPLORED_SHARE * radius):
            self.change(ep, basis_clear=False)
            self.note(f"rule 6: {basis.text()} from C{ref} lands on explored ground "
                      "(a range edge or a known candidate); over to rule 7", episode=eid)
            return
        self.retract(ep)
        self.assert_fact(Proposal(eid=eid, params=point, parent=ref, rule="rule6_follow_basis",
                                  because=f"rule 6: C{ref} moved along {basis.text()}"))
        self.note(f"rule 6: apply {basis.text()} to C{ref}", cids=[ref], episode=eid)

    @Rule(
        AS.ep << Episode(eid=MATCH.eid, ref=MATCH.ref, step=MATCH.step,
                         basis=MATCH.basis, basis_clear=False),
        TEST(lambda step: step in ("apply", "random")),
        Policy(radius=MATCH.radius),
        salience=rank("rule7_random_transform"),
    )
    def rule7_random_transform(self, ep, eid, ref, step, basis, radius):
        """Table 5.2 rule 7: progressively greater random transforms until one leads to
        unexplored space; apply it to C_ref."""
        me = self.candidate(ref)["params"]
        existing = [
            self.space.transform(me, c["params"]) for c in self.candidates()
            if c["cid"] != ref and c["params"].n_channels == me.n_channels
            and self.space.distance(me, c["params"]) <= radius
        ]
        found = random_transform_search(self.space, me, basis, existing, self.known_points(),
                                        radius, self.rng)
        if found is None:
            self.change(ep, step="barren")
            self.note(f"rule 7: no transform from C{ref} reached unexplored space in "
                      f"{MAX_TRIES} tries", cids=[ref], episode=eid)
            return
        point, t, tries = found
        self.retract(ep)
        self.assert_fact(Proposal(eid=eid, params=point, parent=ref,
                                  rule="rule7_random_transform",
                                  because=f"rule 7: C{ref} moved along random {t.text()}"))
        self.note(f"rule 7: random {t.text()} from C{ref} reaches unexplored space after "
                  f"{tries} tries", cids=[ref], episode=eid)

    @Rule(
        AS.ep << Episode(eid=MATCH.eid, step=MATCH.step),
        TEST(lambda step: step in ("prefer", "fallback", "widest", "basis", "barren")),
        salience=rank("episode_step_passes"),
    )
    def episode_step_passes(self, ep, eid, step):
        """A generation rule whose condition does not hold passes the episode to the next."""
        following = {"prefer": ("fallback", "rule 2: no better neighbour with the greatest "
                                            "disparity; C_ref kept"),
                     "fallback": ("widest", "rule 3: a neighbour is in the top two thirds "
                                            "(or C_ref is the incumbent); C_ref kept"),
                     "widest": ("apply", "rule 4: C_ref has no well-tested neighbour"),
                     "basis": ("apply", "rule 5: no neighbourhood, no basis transform")}
        if step == "barren":
            self.retract(ep)
            for s in list(self.all_facts(Survey)):
                if s["eid"] == eid:
                    self.retract(s)
            pool = self.one_fact(Pool)
            self.change(pool, barren=pool["barren"] + 1)
            self.note(f"generation episode {eid} ended without a new candidate", episode=eid)
            return
        nxt, why = following[step]
        self.change(ep, step=nxt)
        self.note(why, episode=eid)

    @Rule(
        AS.proposal << Proposal(eid=MATCH.eid, params=MATCH.params, parent=MATCH.parent,
                                rule=MATCH.rule, because=MATCH.because),
        salience=rank("admit_proposal"),
    )
    def admit_proposal(self, proposal, eid, params, parent, rule, because):
        """A proposal that is new becomes a candidate of the pool, recording who made it."""
        self.retract(proposal)
        for s in list(self.all_facts(Survey)):
            if s["eid"] == eid:
                self.retract(s)
        if params in self.known_points():
            pool = self.one_fact(Pool)
            self.change(pool, barren=pool["barren"] + 1)
            self.note(f"episode {eid}: {self.space.format(params)} is already a candidate",
                      episode=eid)
            return
        cid = self.add_candidate(params, origin=rule, parent=parent, episode=eid)
        self.note(f"C{cid} = {self.space.format(params)} generated by {rule} from C{parent} "
                  f"({because})", cids=[cid, parent], episode=eid)
