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

A group's rules take part only in their own turn (they match
``Episode(turn=...)``); Table 5.2's rules 1-7 carry every episode that no
other group's rule takes, whatever the turn.  Leave this file out
(``teacher tune --rules-off turns``) and every group acts in every episode,
as before turns existed.
"""

from __future__ import annotations

from knowledge_base.expert import AS, MATCH, Rule
from knowledge_base.facts import Episode, Yield
from knowledge_base.ranks import rank

# A group that has had no turn for this many episodes gets the next one.
STARVE = 8
# The prior of every group's share of better children: "uniform" is Beta(1, 1); "pooled"
# centres it on the share over all groups (PRIOR_WEIGHT children's worth, plus one better
# and one worse), so a group without evidence draws around what children usually do,
# not around one half, and earns its turns from there.
PRIOR = "uniform"
PRIOR_WEIGHT = 4.0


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
        for g in groups:
            _, tested, better, _ = group_yield(self, g)
            draws[g] = float(self.rng.beta(a + better, b + tested - better))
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
            parts.append(f"{g} {better}/{tested} better of {made} made, draw {draws[g]:.2f}")
        self.note(f"turn: {turn} ({why}); " + "; ".join(parts), episode=eid)
