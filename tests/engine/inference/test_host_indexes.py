"""The host's indexes (engine/inference/host.py): facts_where and known_points answer as
a scan of working memory would, through declares, changes and retracts."""

from __future__ import annotations

from engine.algorithms.registry import stereo_space
from engine.inference.host import TeacherEngine
from knowledge_base.facts import Neighbor
from tests.rules.working_memory import bare_engine, candidate_seen


class _Bare(TeacherEngine):
    pass


def _scan(eng, cls, field, value):
    return [f for f in eng.all_facts(cls) if f.get(field) == value]


def test_facts_where_and_known_points_follow_every_change():
    space = stereo_space()
    eng = bare_engine(_Bare, space)
    texts = ["1.0-2.0-5.0", "1.5-2.0-5.0", "2.0-2.0-5.0", "1.0-2.0-5.0/1.0-2.0-5.0"]
    cands = [candidate_seen(eng, space, cid, t, 0.5, var=0.01) for cid, t in enumerate(texts, 1)]
    eng.assert_fact(Neighbor(a=1, b=2, distance=1.0))
    assert eng.facts_where(Neighbor, "a", 1) == _scan(eng, Neighbor, "a", 1)  # index built
    eng.assert_fact(Neighbor(a=2, b=1, distance=1.0))
    eng.assert_fact(Neighbor(a=1, b=3, distance=2.0))
    for value in (1, 2, 3, 9):
        assert eng.facts_where(Neighbor, "a", value) == _scan(eng, Neighbor, "a", value)
        assert eng.facts_where(Neighbor, "b", value) == _scan(eng, Neighbor, "b", value)
    eng.retract(eng.facts_where(Neighbor, "a", 1)[0])
    assert eng.facts_where(Neighbor, "a", 1) == _scan(eng, Neighbor, "a", 1) != []
    moved = eng.change(cands[0], n=9)   # a change: retract, then declare
    assert eng.facts_where(type(moved), "n", 9) == [moved]
    assert list(eng.known_points()) == [space.parse(t) for t in texts]
    eng.retract(eng.candidate(3))
    assert list(eng.known_points()) == [space.parse(t) for t in (texts[0], texts[1], texts[3])]
    assert [d for d, _ in eng.known_points().within(space.parse(texts[0]), 10.0)] == [
        0.0, space.distance(space.parse(texts[0]), space.parse(texts[1]))]


def test_alive_arrays_are_the_alive_candidates_statistics_in_cid_order():
    space = stereo_space()
    eng = bare_engine(_Bare, space)
    for cid, (t, n) in enumerate([("1.0-2.0-5.0", 1), ("1.5-2.0-5.0", 5), ("2.0-2.0-5.0", 3)], 1):
        candidate_seen(eng, space, cid, t, 0.1 * cid, var=0.02, n=n)
    eng.change(eng.candidate(2), alive=False)
    eng.change(eng.candidate(3), n=4, mean=0.7)

    def scan():
        alive = eng.candidates(alive=True)
        return ([c["cid"] for c in alive], [c["n"] for c in alive], [c["mean"] for c in alive],
                [c["var"] if c["n"] >= 2 else None for c in alive])

    cids, n, mean, var = eng.alive_arrays()
    assert [cids.tolist(), n.tolist(), mean.tolist(),
            [None if v != v else v for v in var.tolist()]] == list(scan())
    assert cids.tolist() == [1, 3] and var[0] != var[0]   # one test: no variance yet
