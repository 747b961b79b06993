"""rules/well_tested.py and rules/neighbourhoods.py on working memory built by hand: the
well-tested flag (thesis 5.5) goes up and, with hysteresis, down; a newly well-tested
candidate is linked to its well-tested neighbours of the same channel count within the
radius; a transform whose both ends are well-tested becomes known, paired on common tiles."""

from __future__ import annotations

import numpy as np
import pytest

from engine.algorithms.registry import stereo_space
from engine.inference.loader import engine_class
from engine.statistics.blocked import BlockedScores
from knowledge_base.facts import Candidate, Neighbor, Policy, Pool, Transform, Yield
from knowledge_base.host import Services

IMAGES = ["a", "b", "c", "d", "e", "f", "g", "h"]
OTHERS = ["domain", "evaluation", "generation", "scheduling", "turns"]


@pytest.fixture(scope="module")
def cls():
    return engine_class(exclude=OTHERS)[0]


def engine(cls):
    space = stereo_space()
    eng = cls()
    eng.use(Services(space=space, rng=np.random.default_rng(0), images=IMAGES,
                     scores=BlockedScores(IMAGES)))
    eng.reset()
    eng.assert_fact(Policy(delta=0.25, gamma=0.8, radius=1.5))
    eng.assert_fact(Pool(size=0, barren=0))
    return eng


def seen(eng, cid: int, text: str, qualities, *, parent: int = 0, origin: str = "seed",
         well_tested: bool = False):
    """Candidate ``cid`` with results ``qualities`` on the first images (model and fact)."""
    p = eng.space.parse(text)
    for image, q in zip(IMAGES, qualities):
        eng.scores.add(cid, image, q)
    n, mean = len(qualities), float(np.mean(qualities))
    var = float(np.var(qualities, ddof=1))
    eng.assert_fact(Candidate(cid=cid, params=p, text=eng.space.format(p), origin=origin,
                              parent=parent, n=n, mean=mean, m2=var * (n - 1), var=var,
                              well_tested=well_tested))


def test_the_flag_goes_up_when_the_mean_is_trusted_and_not_before(cls):
    eng = engine(cls)
    seen(eng, 1, "1.0-2.0-5.0", [0.50, 0.52, 0.49, 0.51, 0.50, 0.50])   # tight
    seen(eng, 2, "3.0-2.0-5.0", [0.10, 0.90, 0.20])                       # wide
    eng.run()
    assert eng.candidate(1)["well_tested"] and not eng.candidate(2)["well_tested"]


def test_the_flag_comes_down_only_when_the_doubt_widens_clearly(cls):
    eng = engine(cls)
    seen(eng, 1, "1.0-2.0-5.0", [0.10, 0.90, 0.20, 0.80], well_tested=True)
    seen(eng, 2, "3.0-2.0-5.0", [0.50, 0.52, 0.49, 0.51], well_tested=True)
    eng.run()
    assert not eng.candidate(1)["well_tested"] and eng.candidate(2)["well_tested"]


def test_a_newly_well_tested_candidate_is_linked_to_near_well_tested_ones(cls):
    eng = engine(cls)
    tight = [0.50, 0.52, 0.49, 0.51, 0.50, 0.50]
    seen(eng, 1, "1.0-2.0-5.0", tight)
    seen(eng, 2, "1.4-2.0-5.0", tight)                 # one scale away
    seen(eng, 3, "4.0-2.0-5.0", tight)                 # far
    seen(eng, 4, "1.0-2.0-5.0/1.0-2.0-5.0", tight)     # another channel count
    eng.run()
    links = sorted((f["a"], f["b"]) for f in eng.all_facts(Neighbor))
    assert links == [(1, 2), (2, 1)]
    assert next(iter(eng.all_facts(Neighbor)))["distance"] == pytest.approx(1.0)
    assert eng.one_fact(Pool)["news"] == 4  # each newly well-tested candidate is news


def test_a_transform_with_both_ends_well_tested_is_known_paired(cls):
    eng = engine(cls)
    eng.assert_fact(Yield(rule="rule7_random_transform", group="generation", made=1))
    seen(eng, 1, "1.0-2.0-5.0", [0.50, 0.52, 0.49, 0.51, 0.50, 0.50])
    seen(eng, 2, "1.4-2.0-5.0", [0.55, 0.56, 0.54, 0.57, 0.55, 0.56], parent=1,
         origin="rule7_random_transform")
    eng.run()
    (t,) = list(eng.all_facts(Transform))
    assert (t["parent"], t["child"], t["rule"], t["common"]) == (1, 2, "rule7_random_transform", 6)
    assert t["gain"] == pytest.approx(np.mean([0.05, 0.04, 0.05, 0.06, 0.05, 0.06]))
    assert t["kind"] == "move" and t["half"] > 0
    y = next(iter(eng.all_facts(Yield)))
    assert (y["tested"], y["better"]) == (1, 1) and y["gain"] == pytest.approx(t["gain"])


def _well_tested_globals(cls) -> dict:
    """The globals the loaded well-tested rules read (the loader's own copy of the file)."""
    wt = next(k for k in cls.__mro__ if k.__name__ == "WellTested")
    return wt.raise_well_tested._wrapped.__globals__


@pytest.mark.parametrize("reading, trusted", [("raw", False), ("residual", True)])
def test_the_residual_reading_trusts_a_score_known_despite_tiles_that_differ(
        cls, monkeypatch, reading, trusted):
    # The tiles differ widely (0.1 to 0.9 for C1 and C2); C3 sits 0.05 above C1 on each of
    # them, so its raw mean is uncertain but its score (image effects removed) is not.
    monkeypatch.setitem(_well_tested_globals(cls), "READING", reading)
    eng = engine(cls)
    tiles = [0.10, 0.90, 0.30, 0.70]
    for cid in (1, 2):
        for image, q in zip(IMAGES, tiles):
            eng.scores.add(cid, image, q + (0.01 if cid == 2 else 0.0))
    eng.scores.arrays([1, 2], [0.5, 0.5], [0.1, 0.1])   # the model fits the image effects
    p = eng.space.parse("1.0-2.0-5.0")
    cand = eng.assert_fact(Candidate(cid=3, params=p, text=eng.space.format(p),
                                     origin="seed"))
    for k, (image, q) in enumerate(zip(IMAGES, tiles), start=1):
        eng.scores.add(3, image, q + 0.05 + (0.002 if k % 2 else -0.002))
        score, rvar = eng.scores.own(3)
        got = np.array(tiles[:k]) + 0.05
        cand = eng.change(cand, n=k, mean=float(got.mean()),
                          var=float(got.var(ddof=1)) if k > 1 else float("nan"),
                          score=score, rvar=rvar)
    assert score == pytest.approx(0.55, abs=0.01) and rvar < 1e-4
    eng.run()
    assert eng.candidate(3)["well_tested"] is trusted
    if trusted:
        notes = " ".join(n for f in eng.firings for n in f.notes)
        assert "image effects removed" in notes
