"""Turns: which generating rules get the next generation episode.

Knowledge held here: a rule earns its turns by what its children turned out
to be.  Every generating rule's yield is kept in working memory (Yield
facts: children made, children whose outcome is known, children better than
their parent paired on common tiles, and the sum of those paired gains),
and rules are grouped by the file they come from (rules/generation.py is
Table 5.2, rules/domain.py the domain knowledge, rules/prune.py channels
removed and re-tuned, a user's file its own group).  At the start of every
episode the group that gets the turn is drawn by Thompson sampling: each
group's share of children better than their parent has a Beta(1 + better,
1 + worse) posterior; one draw per group from the run's seeded random
source, and the highest draw wins (so a group that pays gets most turns, a
group with little evidence still gets some).  A group that has had no turn
in STARVE episodes gets the next one, so no rule starves.  Ties go to the group with the highest-ranked rule.

What counts as paying is MEASURE's to say: "better" (the default) is the
share of children better than their parent; "top" is the share of children
whose outcome is known that stand in the top third of the well-tested
candidates still in the pool now (the incumbent among them), since the
answer is made of a few good children and not of the average one.

A group's rules take part only in their own turn (they match
``Episode(turn=...)``); Table 5.2's rules 1-7 carry every episode that no
other group's rule takes, whatever the turn.  Leave this file out
(``teacher tune --rules-off turns``) and every group acts in every episode,
as before turns existed.
"""

from __future__ import annotations

import math

from knowledge_base.expert import AS, MATCH, Rule
from knowledge_base.facts import Candidate, Episode, Yield
from knowledge_base.ranks import rank

# A group that has had no turn for this many episodes gets the next one.
STARVE = 8
# The prior of every group's share of better children: "uniform" is Beta(1, 1); "pooled"
# centres it on the share over all groups (PRIOR_WEIGHT children's worth, plus one better
# and one worse), so a group without evidence draws around what children usually do,
# not around one half, and earns its turns from there.
PRIOR = "uniform"
PRIOR_WEIGHT = 4.0
# What a group's Beta posterior counts as a success: "better" (a child better than its
# parent, paired) or "top" (a child in the top third of the pool's well-tested now).
# Measured (session 8, arm teacher-top, 10 seeds at 800 subtests, paired): 2001 split
# +0.0004 +- 0.0056, 2005 scenes +0.0004 +- 0.0039; it stays "better".
MEASURE = "better"


def prior(engine, groups) -> tuple[float, float]:
    """(a, b) of the Beta prior every group's share of better children starts from."""
    if PRIOR != "pooled":
        return 1.0, 1.0
    tested = better = 0
    for g in groups:
        _, t, b, _ = group_yield(engine, g)
        tested += t
        better += b
    share = (better + 1) / (tested + 2)
    return 1.0 + PRIOR_WEIGHT * share, 1.0 + PRIOR_WEIGHT * (1 - share)
# Rule files that hold no generating rule.
NOT_GENERATING = frozenset({"evaluation", "scheduling", "well_tested", "neighbourhoods", "turns"})
TABLE = "generation"


def generating_groups(engine) -> list[str]:
    """Table 5.2's group first, then every other loaded file with rules, by name."""
    files = {f.rsplit("/", 1)[-1].removesuffix(".py") for f in
             engine.rule_files.values()}
    return [TABLE] + sorted(files - NOT_GENERATING - {TABLE})


def group_rank(engine, group: str) -> int:
    """The highest rank among the group's rules (ties between groups go to it)."""
    best = 0
    for name, where in engine.rule_files.items():
        if where.rsplit("/", 1)[-1].removesuffix(".py") == group:
            rule = getattr(type(engine), name, None)
            best = max(best, int(getattr(rule, "salience", 0) or 0))
    return best


def group_yield(engine, group: str) -> tuple[int, int, int, float]:
    """(made, tested, better, gain sum) over the group's Yield facts."""
    made = tested = better = 0
    gain = 0.0
    for f in engine.all_facts(Yield):
        if f["group"] == group:
            made += f["made"]
            tested += f["tested"]
            better += f["better"]
            gain += f["gain"]
    return made, tested, better, gain


def group_top(engine, groups) -> dict[str, int]:
    """group -> how many of its children stand in the top third (by score) of the
    well-tested candidates still in the pool."""
    alive = Candidate._defaults["alive"]
    wt = [c for c in engine.facts_where(Candidate, "well_tested", True)
          if c.get("alive", alive)]
    out = dict.fromkeys(groups, 0)
    if not wt:
        return out
    score, _ = engine.pool_statistics(wt)
    order = sorted(range(len(wt)), key=lambda i: (-score[i], wt[i]["cid"]))
    for i in order[: max(1, math.ceil(len(wt) / 3))]:
        where = engine.rule_files.get(wt[i]["origin"], "")
        g = where.rsplit("/", 1)[-1].removesuffix(".py")
        if where and g in out:
            out[g] += 1
    return out


class Turns:
    @Rule(
        AS.ep << Episode(eid=MATCH.eid, step="select", turn=""),
        salience=rank("allot_generation_turn"),
    )
    def allot_generation_turn(self, ep, eid):
        """Give the episode to the group of generating rules that pays: Thompson sampling
        on each group's share of children better than their parent (paired), a group
        without a turn in STARVE episodes first, ties to the higher-ranked group."""
        groups = generating_groups(self)
        last = self.ledger.last_turn
        starving = [g for g in groups if eid - last.get(g, 0) > STARVE]
        draws = {}
        a, b = prior(self, groups)
        top = group_top(self, groups) if MEASURE == "top" else None
        for g in groups:
            _, tested, better, _ = group_yield(self, g)
            wins = better if top is None else min(top[g], tested)
            draws[g] = float(self.rng.beta(a + wins, b + tested - wins))
        if starving and len(groups) > 1:
            turn = min(starving, key=lambda g: (last.get(g, 0), -group_rank(self, g)))
            why = f"no turn in {eid - last.get(turn, 0) - 1} episodes"
        else:
            turn = max(groups, key=lambda g: (draws[g], group_rank(self, g)))
            why = "highest Thompson draw"
        last[turn] = eid
        self.change(ep, turn=turn)
        parts = []
        for g in groups:
            made, tested, better, gain = group_yield(self, g)
            tops = f", {top[g]} in the top third" if top is not None else ""
            parts.append(f"{g} {better}/{tested} better{tops} of {made} made, "
                         f"draw {draws[g]:.2f}")
        self.note(f"turn: {turn} ({why}); " + "; ".join(parts), episode=eid)
