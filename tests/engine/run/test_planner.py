"""engine/run/planner.py: the tests per candidate a non-final stage plans for, so that its
leaders can become well-tested (the floor), read from the presample's results in turn."""

from __future__ import annotations

import numpy as np

from engine.run import planner
from engine.run.planner import MAX_TESTS_PER_CANDIDATE, MIN_TESTS_PER_CANDIDATE
from engine.statistics import planning
from engine.statistics.blocked import BlockedScores
from knowledge_base.confidence import is_well_tested

IMAGES = ["a", "b", "c", "d"]


def _pool(results: dict[int, list[float]]):
    scores = BlockedScores(IMAGES)
    pool = []
    for cid, qs in results.items():
        for image, q in reversed(list(zip(IMAGES, qs))):  # arrival order does not matter
            scores.add(cid, image, q)
        pool.append({"cid": cid, "n": len(qs), "mean": float(np.mean(qs)),
                     "var": float(np.var(qs, ddof=1))})
    return pool, scores


def test_tests_to_well_tested_is_the_first_prefix_the_flag_would_rise_at():
    q = [0.05, 0.10, 0.065, 0.07]
    k = planning.tests_to_well_tested(q, delta=0.25, gamma=0.8, most=12)
    assert k == 4
    head = np.array(q[:k])
    assert is_well_tested(k, head.mean(), head.var(ddof=1), 0.25, 0.8)
    for j in range(2, k):
        h = np.array(q[:j])
        assert not is_well_tested(j, h.mean(), h.var(ddof=1), 0.25, 0.8)
    # past the results, their mean and variance are held; never: ``most``
    assert 5 == planning.tests_to_well_tested([0.04, 0.09, 0.05, 0.07], delta=0.25,
                                             gamma=0.8, most=12)
    assert planning.tests_to_well_tested([0.0, 1.0, 0.0, 1.0], delta=0.01, gamma=0.99,
                                         most=7) is None


def test_an_image_order_that_trusts_two_tests_keeps_the_plain_floor():
    pool, scores = _pool({1: [0.10, 0.101, 0.2, 0.05], 2: [0.08, 0.081, 0.2, 0.05],
                          3: [0.02, 0.03, 0.01, 0.05]})
    assert planner.well_tested_floor(pool, scores.results, delta=0.25, gamma=0.8) \
        == (MIN_TESTS_PER_CANDIDATE, 2)


def test_an_image_order_that_starts_with_an_outlier_raises_the_floor():
    # every leader's second image is far easier: nobody is trusted before several tests
    pool, scores = _pool({1: [0.03, 0.08, 0.04, 0.035], 2: [0.04, 0.09, 0.05, 0.06],
                          3: [0.01, 0.02, 0.01, 0.02]})
    floor, quickest = planner.well_tested_floor(pool, scores.results, delta=0.25, gamma=0.8)
    assert MIN_TESTS_PER_CANDIDATE < floor == quickest <= MAX_TESTS_PER_CANDIDATE
    # the quickest of the top third sets it
    need = [planning.tests_to_well_tested(scores.results(c), delta=0.25, gamma=0.8,
                                          most=MAX_TESTS_PER_CANDIDATE) for c in (2,)]
    assert floor == max(MIN_TESTS_PER_CANDIDATE, min(need))


def test_leaders_out_of_reach_keep_the_plain_floor():
    # spread over images as wide as the mean: no leader is trusted within the cap
    pool, scores = _pool({1: [0.02, 0.12, 0.03, 0.10], 2: [0.01, 0.09, 0.02, 0.08],
                          3: [0.01, 0.02, 0.01, 0.02]})
    assert planner.well_tested_floor(pool, scores.results, delta=0.25, gamma=0.8) \
        == (MIN_TESTS_PER_CANDIDATE, None)


def test_results_come_back_in_image_order():
    scores = BlockedScores(IMAGES)
    for image, q in (("c", 3.0), ("a", 1.0), ("b", 2.0)):
        scores.add(7, image, q)
    assert scores.results(7).tolist() == [1.0, 2.0, 3.0]
    assert scores.results(8).size == 0
