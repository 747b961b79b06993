"""Evaluation: running a subtest and folding its result into the candidate.

Knowledge held here: a decided test is carried out by handing the candidate
and its next image to the evaluator (the stereo matcher, or the user's
algorithm); the result comes back as a Result fact only after the store has
committed it, and is folded at once into the candidate's running statistics
(Welford's mean and variance) and the diagnostics it carries, then retracted, so working
memory holds summaries, never raw results.  A failed subtest counts as
quality 0, and the candidate's failure count goes up; a candidate that fails
on most of its images leaves the pool.  A test in flight is its Action(kind="test"),
which stays in working memory from the decision until its result is folded.
"""

from __future__ import annotations

import math

from knowledge_base.expert import AS, MATCH, TEST, Rule
from knowledge_base.facts import Action, Candidate, Result
from knowledge_base.ranks import rank

# A candidate whose tests failed on more than this share of at least
# FAILING_MIN_TESTS images is dropped: its statistics say nothing about its quality.
FAILING_SHARE = 0.5
FAILING_MIN_TESTS = 4


class Evaluation:
    @Rule(
        AS.action << Action(kind="test", cid=MATCH.cid, image=MATCH.image, seq=MATCH.seq),
        salience=rank("run_test"),
    )
    def run_test(self, action, cid, image, seq):
        """Hand the candidate and its next image to the evaluator.  The Action stays in
        working memory while the test is in flight, until its result is folded."""
        # The candidate is looked up by cid, not joined in the pattern: a join would
        # scan every candidate in working memory for every test.
        params = self.candidate(cid)["params"]
        self.tests.submit(cid=cid, params=params, image=image, seq=seq)

    @Rule(
        AS.result << Result(cid=MATCH.cid, image=MATCH.image, quality=MATCH.q, seq=MATCH.seq,
                            failure=MATCH.failure),
        AS.action << Action(kind="test", cid=MATCH.cid, seq=MATCH.seq),
        salience=rank("fold_result"),
    )
    def fold_result(self, result, action, cid, image, q, seq, failure):
        """Fold a committed result into its candidate's running mean and variance, and into
        the run's blocked score model (each candidate's quality on the average image,
        discounting which images it has seen: rules read it with pool_statistics).

        One change of the candidate, one of the Deadline (its counters, which wake the
        deciding rules), and the Result and the test's Action leave working memory."""
        cand = self.candidate(cid)
        n = cand["n"] + 1
        d = q - cand["mean"]
        mean = cand["mean"] + d / n
        m2 = cand["m2"] + d * (q - mean)
        var = m2 / (n - 1) if n >= 2 else math.nan
        diag = result["diagnostics"]
        self.retract(result)
        self.retract(action)
        self.sync_deadline()
        values = dict(cand["diagnostics"] or {})
        if diag and not failure:
            k = n - cand["failures"]
            for key, v in diag.items():
                old = values.get(key, v)
                values[key] = old + (v - old) / k
        self.scores.add(cid, image, q)
        score, rvar = self.scores.own(cid)  # read only: no refit (rules/well_tested.py)
        self.change(cand, n=n, mean=mean, m2=m2, var=var, score=score, rvar=rvar,
                    failures=cand["failures"] + (1 if failure else 0),
                    diagnostics=values or None, exhausted=n >= len(self.images))

    @Rule(
        AS.cand << Candidate(alive=True, n=MATCH.n, failures=MATCH.failures),
        TEST(lambda n, failures: n >= FAILING_MIN_TESTS and failures > FAILING_SHARE * n),
        salience=rank("drop_failing_candidate"),
    )
    def drop_failing_candidate(self, cand, n, failures):
        """A candidate that fails on most images is dropped from the pool, saying so."""
        self.retire(cand, f"its tests failed on {failures} of {n} images")
