"""knowledge_base/transforms.py's SimilarTo answers exactly as ``similar`` and
``channel_similar`` asked one transform at a time (rule 7 asks it about every try)."""

from __future__ import annotations

import numpy as np

from engine.algorithms.registry import stereo_space
from knowledge_base import transforms as tf
from knowledge_base.space import Parameter, ParameterSpace


def _changes(space, rng, count):
    m, k = len(space.channel), 2
    out = []
    for _ in range(count):
        kind = tf.KINDS[int(rng.integers(len(tf.KINDS)))]
        # Few distinct directions and lengths, some zero, so that similar pairs occur.
        def vec(n):
            return tuple(float(x) for x in rng.choice([0.0, 0.5, 1.0, -1.0, 2.0], size=n))
        move = tuple(vec(m) for _ in range(k)) if kind == "move" or rng.random() < 0.3 else ()
        shared = vec(len(space.shared)) if space.shared and rng.random() < 0.5 else ()
        out.append(tf.Change(kind, move, shared, at=int(rng.integers(2)),
                             offset=vec(m) if kind != "move" and rng.random() < 0.7 else (),
                             offset2=vec(m) if kind == "split" else ()))
    return out


def test_similar_to_answers_as_similar_one_at_a_time():
    flat = ParameterSpace(name="flat", channel=(), shared=(Parameter("x", 0.0, 10.0),
                                                           Parameter("y", -1.0, 1.0)))
    for space in (stereo_space(), stereo_space(tune_matcher=True), flat):
        rng = np.random.default_rng(5)
        hits = misses = 0
        for _ in range(60):
            existing = _changes(space, rng, int(rng.integers(0, 12)))
            against = tf.SimilarTo(space, existing)
            for change in _changes(space, rng, 20):
                want = any(tf.similar(space, change, t) for t in existing)
                assert against.any(change) == want
                hits += want
                misses += not want
            if space.channel:
                for slot in range(2):
                    for deltas in (c.move[slot] for c in _changes(space, rng, 20)
                                   if len(c.move) == 2):
                        want = any(t.kind == "move" and len(t.move) == 2
                                   and tf.channel_similar(space, deltas, t.move[slot])
                                   for t in existing)
                        assert against.any_channel(deltas, slot, 2) == want
        assert hits > 20 and misses > 20
