"""Model proposals: a new candidate drawn from a model of the tested ones.

Knowledge held here: where the good candidates of a run lie, and where the
others lie, says where the next good one is likely to be.  This is the idea
of Bergstra et al.'s tree-structured Parzen estimator (Optuna's TPE): split
the tested candidates by score into the good (the top quarter) and the rest,
put a kernel density l(x) over the good and g(x) over the rest -- the
channel count as a smoothed categorical, the channel values in normalised
coordinates (value / Parameter.scale), each density mixed with a uniform
prior over the space -- draw a few dozen points from l, and propose the one
with the greatest ratio l(x)/g(x) that lies in unexplored space (the model
is knowledge_base/parzen.py).

Table 5.2's rules move from one reference candidate by transforms; this rule
can jump to a channel count or a region (one channel with low, equal
thresholds, say) that no short transform of a seed reaches.

How it takes part in a generation episode without disturbing Table 5.2's
order: in the episodes rules/turns.py gives this file by its yield (without
turns, every EVERY-th episode), once MIN_SCORED candidates have a score,
it takes the episode at its first step (``select``, rank above rule 1) and
proposes; when the model has too little to go on or every draw lands on
explored ground it says so and leaves the episode to rule 1 as if it had
never looked.

Built in since session 10, with rule 7's lean and sweeps (rules/generation.py's
LEAN and SWEEP_SHARE): see the measurement at EVERY below.  ``teacher tune
--rules-off model_proposals`` leaves this file out (bench/peers.py arm
teacher-leansweep).
"""

from __future__ import annotations

import math

from knowledge_base.expert import AS, MATCH, TEST, Rule
from knowledge_base.facts import Episode, Policy, Proposal
from knowledge_base.parzen import model_proposal, nearest, split_good
from knowledge_base.ranks import rank

# Without turns (--rules-off turns) the rule takes every EVERY-th generation episode
# (the others stay Table 5.2's), once this many candidates have been tested.
# Measured before it was built in (session 9, bench/peers.py, --time work, paired over
# seeds at 800 subtests): alone, by turns, against the default of then, 2001 split
# -0.0001 +- 0.0027, 2005 scenes +0.0019 +- 0.0024 (30 seeds); with rule 7's lean and
# sweeps, over eight cells (two splits; 400 and 800 subtests; t0 10 ms and q 300/s;
# e_max 2.5 px), 170 pairs, +0.0016 +- 0.0010 against the default and +0.0035 +- 0.0012
# against optuna-sha.  Each proposal costs about 10 ms of CPU (48 draws, two densities).
EVERY = 2
MIN_SCORED = 10
# A point is unexplored when no candidate lies within this share of the radius
# (the same test Table 5.2's rules 6 and 7 use).
UNEXPLORED_SHARE = 0.25


# ---------------------------------------------------------------- rules

class ModelProposals:
    @Rule(
        AS.ep << Episode(eid=MATCH.eid, step="select", turn=MATCH.turn),
        TEST(lambda eid, turn: turn == "model_proposals" or (turn == "" and eid % EVERY == 0)),
        Policy(radius=MATCH.radius),
        salience=rank("model_propose_from_good_density"),
    )
    def model_propose_from_good_density(self, ep, eid, turn, radius):
        """In this file's turns (rules/turns.py; without turns, every other episode),
        propose where the good candidates are dense and the others sparse: draw from a
        density over the top quarter by score and keep the unexplored draw with the
        greatest ratio to the density over the rest (TPE).  With too few tested
        candidates, or no unexplored draw, Table 5.2's rule 1 takes the episode."""
        tested = [c for c in self.candidates() if c["n"] > 0]
        score = self.pool_statistics(tested)[0] if tested else []
        scored = [(float(s), c["cid"], c["params"]) for s, c in zip(score, tested)
                  if math.isfinite(s)]
        if len(scored) < MIN_SCORED:
            return  # too early for a model; said nowhere, it would repeat every episode
        good, others = split_good(scored)
        found = model_proposal(self.space, [p for *_, p in good], [p for *_, p in others],
                               self.known_points(), UNEXPLORED_SHARE * radius, self.rng)
        if found is None:
            self.note(f"model: no draw from the density of {len(good)} good candidates "
                      f"reached unexplored space; Table 5.2 continues", episode=eid)
            return
        point, ratio = found
        parent = nearest(self.space, point, good)
        because = (f"model: l(x)/g(x) = {ratio:.3g} over {len(good)} good / {len(others)} "
                   f"others; nearest good C{parent}")
        self.retract(ep)
        self.assert_fact(Proposal(eid=eid, params=point, parent=parent,
                                  rule="model_propose_from_good_density", because=because))
        self.note(f"{because}; propose {self.space.format(point)}", cids=[parent], episode=eid)
