"""Well-tested: when a candidate's sample mean can be trusted (thesis 5.5).

Knowledge held here: only well-tested candidates are worthy of reference when
new candidates are generated, because the goodness of a barely tested one is
not yet stable.  A candidate is well-tested when the probability that its
sample mean lies within delta of its population mean (Student t, n-1 degrees
of freedom) reaches gamma; delta and gamma are the run's Policy.  The flag
comes down again if more tests widen the doubt clearly (below gamma minus a
margin, so that it does not flap from one test to the next).
"""

from __future__ import annotations

from knowledge_base.confidence import is_well_tested, mean_confidence
from knowledge_base.expert import AS, MATCH, TEST, Rule
from knowledge_base.facts import Candidate, NewlyWellTested, Policy
from knowledge_base.ranks import rank

# The flag comes down only when the confidence falls this far below gamma, so
# that one test more or less does not make it flap (each flap costs firings).
HYSTERESIS = 0.1


class WellTested:
    @Rule(
        AS.cand << Candidate(well_tested=False, n=MATCH.n, mean=MATCH.mean, var=MATCH.var),
        Policy(delta=MATCH.delta, gamma=MATCH.gamma),
        TEST(lambda n, mean, var, delta, gamma: is_well_tested(n, mean, var, delta, gamma)),
        salience=rank("raise_well_tested"),
    )
    def raise_well_tested(self, cand, n, mean, var, delta, gamma):
        """Raise the flag once the sample mean is within delta of the truth with confidence gamma."""
        self.change(cand, well_tested=True)
        self.assert_fact(NewlyWellTested(cid=cand["cid"]))
        conf = mean_confidence(n, mean, var, delta)
        self.note(f"C{cand['cid']} well-tested after {n} tests "
                  f"(P(|x̄-μ| < {delta:g}|x̄|) = {conf:.2f} ≥ {gamma:g})", cids=[cand["cid"]])

    @Rule(
        AS.cand << Candidate(well_tested=True, n=MATCH.n, mean=MATCH.mean, var=MATCH.var),
        Policy(delta=MATCH.delta, gamma=MATCH.gamma),
        TEST(lambda n, mean, var, delta, gamma:
             not is_well_tested(n, mean, var, delta, gamma - HYSTERESIS)),
        salience=rank("lower_well_tested"),
    )
    def lower_well_tested(self, cand, n, mean, var, delta, gamma):
        """Lower the flag when further tests have widened the doubt about the mean."""
        self.change(cand, well_tested=False)
        self.note(f"C{cand['cid']} no longer well-tested after {n} tests", cids=[cand["cid"]])
