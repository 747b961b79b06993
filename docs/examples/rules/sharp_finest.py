"""My knowledge: on my cameras the finest channel works best at sigma = 1 px.

The worked example of docs/rules.md.  Put this file in a folder of your own
and run ``teacher tune --rules FOLDER``: the engine composes it with the
built-in rules, ``teacher rules --rules FOLDER`` lists it, and ``teacher why``
shows the candidates it made.
"""

from __future__ import annotations

from knowledge_base.expert import AS, MATCH, TEST, Rule
from knowledge_base.facts import Candidate, Episode, Proposal
from knowledge_base.ranks import rank
from knowledge_base.space import Params

FINEST_SIGMA = 1.0  # px


class SharpFinestChannel:
    @Rule(
        AS.ep << Episode(eid=MATCH.eid, step="widest", ref=MATCH.ref),
        Candidate(cid=MATCH.ref, well_tested=True, params=MATCH.params),
        TEST(lambda params: params.n_channels > 0
             and abs(params.channels[-1][0] - FINEST_SIGMA) >= 0.1),
        salience=rank("my_sharp_finest_channel", 71),
    )
    def my_sharp_finest_channel(self, ep, eid, ref, params):
        """My rule: the finest channel works best at sigma = 1 px on my cameras; propose C_ref
        with its finest channel there."""
        finest = (FINEST_SIGMA,) + tuple(params.channels[-1][1:])
        point = Params(params.channels[:-1] + (finest,), params.shared)
        if point in self.known_points():
            return  # tried already: leave the episode to Table 5.2's rules 4-7
        self.retract(ep)  # this episode's outcome is decided: no loop
        self.assert_fact(Proposal(
            eid=eid, params=point, parent=ref, rule="my_sharp_finest_channel",
            because=f"C{ref}'s finest channel has sigma {params.channels[-1][0]:g} px"))
        self.note(f"my rule: set C{ref}'s finest channel to sigma {FINEST_SIGMA:g} px",
                  cids=[ref], episode=eid)
