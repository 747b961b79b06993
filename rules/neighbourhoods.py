"""Neighbourhoods: which well-tested candidates are close to which.

Knowledge held here: generation follows the transforms between nearby
candidates (thesis 5.5), so when a candidate becomes well-tested it is linked
to the nearest well-tested candidates of the same channel count within the
run's radius (normalised distance, knowledge_base.space), at most
MAX_NEIGHBOURS of them.  Only these pairs are kept, never the full
candidates-squared relation: working memory grows with the candidates, not
with their square.
"""

from __future__ import annotations

from knowledge_base.expert import AS, MATCH, Rule
from knowledge_base.facts import Neighbor, NewlyWellTested, Policy, Pool
from knowledge_base.ranks import rank

MAX_NEIGHBOURS = 8


class Neighbourhoods:
    @Rule(
        AS.news << NewlyWellTested(cid=MATCH.cid),
        Policy(radius=MATCH.radius),
        salience=rank("link_neighbourhood"),
    )
    def link_neighbourhood(self, news, cid, radius):
        """Link a newly well-tested candidate to its nearest well-tested neighbours, and tell
        generation that something new is known."""
        self.retract(news)
        pool = self.one_fact(Pool)
        if pool is not None:
            self.change(pool, news=pool["news"] + 1)
        me = self.candidate(cid)
        linked = {(f["a"], f["b"]) for side in ("a", "b")
                  for f in self.facts_where(Neighbor, side, cid)}
        near = []
        # Every candidate within the radius (one array pass: knowledge_base/space.py's
        # PointSet), then the well-tested ones among them.
        for d, o in self.known_points().within(me["params"], radius):
            if o != cid and self.candidate(o)["well_tested"]:
                near.append((d, o))
        near.sort()
        found = [o for _, o in near[:MAX_NEIGHBOURS]]
        for d, o in near[:MAX_NEIGHBOURS]:
            for a, b in ((cid, o), (o, cid)):
                if (a, b) not in linked:
                    self.assert_fact(Neighbor(a=a, b=b, distance=float(d)))
        if found:
            self.note(f"C{cid} neighbours: " + ", ".join(f"C{o}" for o in found),
                      cids=[cid, *found])
