"""Working memory built by hand for rule tests: an engine with its services and policy."""

from __future__ import annotations

import numpy as np

from knowledge_base.facts import Candidate, Episode, Policy, Pool, Shape
from knowledge_base.host import Services


def bare_engine(cls, space, *, seed: int = 0, radius: float = 1.5, pool: int = 0):
    """A reset engine of rule class ``cls`` with a Policy, the space's Shape and a Pool, and no store."""
    eng = cls()
    eng.use(Services(space=space, rng=np.random.default_rng(seed), images=["a"]))
    eng.reset()
    eng.assert_fact(Policy(delta=0.25, gamma=0.8, radius=radius))
    eng.assert_fact(Shape.of(space))
    eng.assert_fact(Pool(size=pool, barren=0))
    return eng


def candidate_seen(eng, space, cid: int, text: str, score: float, *, var: float,
                     well_tested: bool = True, n: int = 8, parent: int = 0):
    """Assert candidate ``cid`` as if tested ``n`` times with sample mean = score (made
    from ``parent`` by rule 7 when given, else a seed)."""
    p = space.parse(text)
    return eng.assert_fact(Candidate(cid=cid, params=p, text=space.format(p),
                                     origin="rule7_random_transform" if parent else "seed",
                                     parent=parent, n=n, mean=score, m2=(n - 1) * var,
                                     var=var, well_tested=well_tested))


def turns_drawn(eng, episodes: int) -> list[tuple[str, object]]:
    """Open ``episodes`` episodes one after another and let the turns rule give each its
    turn: (the turn, the firing that gave it) per episode."""
    out = []
    for eid in range(1, episodes + 1):
        eng.assert_fact(Episode(eid=eid, step="select"))
        eng.run(steps=1)
        ep = next(f for f in eng.all_facts(Episode))
        out.append((ep["turn"], eng.firings[-1]))
        eng.retract(ep)
    return out
