"""PointSet (knowledge_base/space.py): the matrix geometry gives exactly the scalar
methods' answers and distances, keeps its order through take/put, and holds each
channel count apart."""

from __future__ import annotations

import numpy as np

from engine.algorithms.registry import stereo_space
from knowledge_base.space import Params, PointSet, Transform


def _points(space, rng, k: int) -> list[Params]:
    out = []
    while len(out) < k:
        n = int(rng.integers(1, 4))
        chans = []
        for _ in range(n):
            s = rng.uniform(0.5, 4.0)
            lo = rng.uniform(0.5, 6.0)
            chans.append((s, lo, lo + rng.uniform(0.0, 6.0)))
        p = space.repair(Params(tuple(chans)))
        if p not in out:
            out.append(p)
    return out


def test_point_set_answers_exactly_as_the_scalar_methods():
    space = stereo_space()
    rng = np.random.default_rng(3)
    pts = _points(space, rng, 300)
    known = PointSet(space)
    for i, p in enumerate(pts):
        known.put(i, p)
    assert list(known) == pts and len(known) == len(pts) and pts[7] in known
    for centre in pts[:40]:
        same = [p for p in pts if p.n_channels == centre.n_channels]
        # the distance to another point as the radius: a comparison on the edge
        for radius in (0.0, 0.5, 1.5, 3.0, space.distance(centre, same[-1])):
            want = [(space.distance(centre, p), i) for i, p in enumerate(pts)
                    if space.distance(centre, p) <= radius]
            assert known.within(centre, radius) == want
            assert known.unexplored(centre, radius) == space.unexplored(centre, pts, radius)
            assert space.unexplored(centre, known, radius) == space.unexplored(centre, pts, radius)
        other = pts[int(rng.integers(len(pts)))]
        if other.n_channels == centre.n_channels and other != centre:
            t = space.transform(centre, other)
            for reach, cone in ((1.5, 0.9), (3.0, 0.5)):
                assert space.in_direction(centre, t, known, reach=reach, cone=cone) == \
                    space.in_direction(centre, t, pts, reach=reach, cone=cone)
    zero = Transform(tuple((0.0, 0.0, 0.0) for _ in pts[0].channels))
    assert space.in_direction(pts[0], zero, known) == []


def test_take_and_put_keep_the_place_and_a_moved_point_is_found_where_it_went():
    space = stereo_space()
    a, b, c = space.parse("1.0-2.0-5.0"), space.parse("1.2-2.0-5.0"), space.parse("3.0-2.0-5.0")
    known = PointSet(space, [a, b])
    known.take(0)
    assert list(known) == [b] and a not in known and known.within(a, 0.5) == \
        [(space.distance(a, b), 1)]
    known.put(0, a)
    assert list(known) == [a, b]
    known.put(1, c)          # the point under key 1 moves
    assert list(known) == [a, c] and b not in known and c in known
    assert known.within(c, 0.1) == [(0.0, 1)]
    assert known.within(space.parse("1.0-2.0-5.0/1.0-2.0-5.0"), 10.0) == []
