"""Well-tested: when a candidate's sample mean can be trusted (thesis 5.5).

Knowledge held here: only well-tested candidates are worthy of reference when
new candidates are generated, because the goodness of a barely tested one is
not yet stable.  A candidate is well-tested when the probability that its
sample mean lies within delta of its population mean (Student t, n-1 degrees
of freedom) reaches gamma; delta and gamma are the run's Policy.  The flag
comes down again if more tests widen the doubt clearly (below gamma minus a
margin, so that it does not flap from one test to the next).

Which mean and spread (READING): "raw", the candidate's sample mean and
variance over the images it has seen; or "residual", its score and the spread
of its qualities once the blocked design's image effects are removed
(engine/statistics/blocked.py: the quantity stage cuts, guidance and
selection compare), so that on tiles that differ widely a candidate is
well-tested when its score is known within the confidence, not its raw mean.

Also held here: when a candidate and the one it was made from are both
well-tested, the outcome of the transform between them is known (a
Transform fact, paired on their common tiles), which is what Table 5.2's
rules 4-7 and the turns of rules/turns.py reason from.
"""

from __future__ import annotations

import math

from knowledge_base import transforms as tf
from knowledge_base.confidence import is_well_tested, mean_confidence
from knowledge_base.expert import AS, MATCH, NOT, TEST, Rule
from knowledge_base.facts import (
    Candidate,
    CutChild,
    NewlyWellTested,
    Policy,
    Pool,
    Transform,
    Yield,
)
from knowledge_base.ranks import rank

# The flag comes down only when the confidence falls this far below gamma, so
# that one test more or less does not make it flap (each flap costs firings).
HYSTERESIS = 0.1
# Transform facts kept at most (experta's joins are unindexed: ../shared/EXPERTA.md).
MAX_TRANSFORMS = 64
# "raw" (sample mean and variance) or "residual" (score and residual variance).  Raw stays
# the default: in session 6's bench/peers.py arm teacher-wtres the residual reading ended
# the 2005 scenes' starvation (well-tested by test 9-20 in every seed) but lost, paired
# over seeds: 2005 scenes -0.0045 +- 0.0056 at 400 (10 seeds), +0.0015 +- 0.0098 at 800;
# 2001 split -0.0089 +- 0.0130 at 400, -0.0096 +- 0.0200 at 800 (5 seeds).  With delta
# relative to |score| and a residual sd far below the tiles' spread, a candidate is
# well-tested after 2-3 tests, and rules 1-6 then reason from 3-tile scores.
READING = "raw"


def reading(mean: float, var: float, score: float, rvar: float) -> tuple[float, float]:
    """The (mean, variance) the flag reads under READING (the raw ones while a residual
    reading has no score yet)."""
    if READING == "residual" and math.isfinite(score):
        return score, rvar
    return mean, var


def trusted(n: int, mean: float, var: float, score: float, rvar: float, delta: float,
            gamma: float) -> bool:
    return is_well_tested(n, *reading(mean, var, score, rvar), delta, gamma)


class WellTested:
    @Rule(
        AS.cand << Candidate(well_tested=False, n=MATCH.n, mean=MATCH.mean, var=MATCH.var),
        Policy(delta=MATCH.delta, gamma=MATCH.gamma),
        # score and rvar are read off the fact, not bound: a NaN never binds (experta)
        TEST(lambda cand, n, mean, var, delta, gamma:
             trusted(n, mean, var, cand["score"], cand["rvar"], delta, gamma)),
        salience=rank("raise_well_tested"),
    )
    def raise_well_tested(self, cand, n, mean, var, delta, gamma):
        """Raise the flag once the mean (READING) is within delta of the truth with
        confidence gamma."""
        self.change(cand, well_tested=True)
        self.assert_fact(NewlyWellTested(cid=cand["cid"]))
        score, rvar = cand["score"], cand["rvar"]
        conf = mean_confidence(n, *reading(mean, var, score, rvar), delta)
        of = (f"; x̄ = score {score:.4g}, image effects removed"
              if READING == "residual" and math.isfinite(score) else "")
        self.note(f"C{cand['cid']} well-tested after {n} tests "
                  f"(P(|x̄-μ| < {delta:g}|x̄|) = {conf:.2f} ≥ {gamma:g}{of})",
                  cids=[cand["cid"]])

    @Rule(
        AS.cand << Candidate(well_tested=True, n=MATCH.n, mean=MATCH.mean, var=MATCH.var),
        Policy(delta=MATCH.delta, gamma=MATCH.gamma),
        TEST(lambda cand, n, mean, var, delta, gamma:
             not trusted(n, mean, var, cand["score"], cand["rvar"], delta, gamma - HYSTERESIS)),
        salience=rank("lower_well_tested"),
    )
    def lower_well_tested(self, cand, n, mean, var, delta, gamma):
        """Lower the flag when further tests have widened the doubt about the mean."""
        self.change(cand, well_tested=False)
        self.note(f"C{cand['cid']} no longer well-tested after {n} tests", cids=[cand["cid"]])


class KnownTransforms:
    @Rule(
        NewlyWellTested(cid=MATCH.cid),
        salience=rank("record_transform"),
    )
    def record_transform(self, cid):
        """When a candidate and its parent (or a child of it) are both well-tested, the
        outcome of the transform between them is known: assert a Transform fact with the
        step and the paired quality change on their common tiles, count it in the
        child's rule's yield, and tell generation that something new is known."""
        me = self.candidate(cid)
        pairs = [(me["parent"], cid)] if me["parent"] else []
        pairs += [(cid, c) for c in sorted(f["cid"] for f in
                                           self.facts_where(Candidate, "parent", cid))]
        known = {f["child"] for f in self.all_facts(Transform)}
        for parent, child in pairs:
            p, c = self.candidate(parent), self.candidate(child)
            if child in known or p is None or c is None \
                    or not (p["well_tested"] and c["well_tested"]):
                continue
            change = self.ledger.made_by.get(child) or tf.describe(self.space, p["params"], c["params"])
            diffs = self.scores.paired(parent, child) if self.scores is not None else []
            if change is None or len(diffs) == 0:
                continue
            gain, half, common = tf.paired_gain(diffs)
            self.assert_fact(Transform(parent=parent, child=child, rule=c["origin"],
                                       change=change, kind=change.kind,
                                       size=tf.size(self.space, change), gain=gain,
                                       half=half, common=common))
            y = next((f for f in self.all_facts(Yield) if f["rule"] == c["origin"]), None)
            if y is not None:
                self.change(y, tested=y["tested"] + 1, better=y["better"] + (gain > 0),
                            gain=y["gain"] + gain)
            pool = self.one_fact(Pool)
            if pool is not None:
                self.change(pool, news=pool["news"] + 1)
            self.note(f"transform C{parent} → C{child} ({c['origin']}) known: "
                      f"{change.text()}, Δ = {gain:+.4g} ± {half:.2g} paired on {common} tiles",
                      cids=[parent, child])
        self._bound_transforms()

    @Rule(
        Candidate(cid=MATCH.cid, alive=False, well_tested=False, parent=MATCH.parent,
                  origin=MATCH.origin, n=MATCH.n),
        TEST(lambda parent, n: parent > 0 and n > 0),
        NOT(CutChild(cid=MATCH.cid)),
        # counted already if its transform is known (it was well-tested, then its flag
        # came down before the cut)
        NOT(Transform(child=MATCH.cid)),
        salience=rank("judge_cut_child"),
    )
    def judge_cut_child(self, cid, parent, origin):
        """A child cut before it was well-tested has an outcome all the same: its paired
        gain over its parent on their common tiles counts in its rule's yield (known,
        and better when positive), so rules whose children are cut early lose turns."""
        diffs = self.scores.paired(parent, cid) if self.scores is not None else []
        gain, half, common = tf.paired_gain(diffs) if len(diffs) else (0.0, float("nan"), 0)
        self.assert_fact(CutChild(cid=cid, rule=origin, gain=float(gain), common=int(common)))
        y = next((f for f in self.all_facts(Yield) if f["rule"] == origin), None)
        if y is not None:
            self.change(y, tested=y["tested"] + 1, better=y["better"] + (gain > 0),
                        gain=y["gain"] + gain)
        self.note(f"C{cid} ({origin}) was cut before it was well-tested: "
                  f"Δ = {gain:+.4g} over C{parent} paired on {common} tiles", cids=[cid, parent])

    def _bound_transforms(self) -> None:
        """Keep at most MAX_TRANSFORMS Transform facts: drop the least informative
        (smallest |gain|) first, so rules that scan them stay cheap."""
        facts = list(self.all_facts(Transform))
        extra = len(facts) - MAX_TRANSFORMS
        if extra <= 0:
            return
        for f in sorted(facts, key=lambda f: (abs(f["gain"]), f["child"]))[:extra]:
            self.retract(f)
