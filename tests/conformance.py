"""Conformance suites: inherit one for every implementation of a protocol.

``EvaluatorConformance`` is the evaluator contract of knowledge_base/evaluator.py.
A subclass named ``Test...`` gives two fixtures: ``evaluator`` (the
implementation under test) and ``bad`` (a point of its space its evaluate must
report as a failed Measurement, never raise; None if it has none).
"""

from __future__ import annotations

import math
import pickle

import pytest

from knowledge_base.evaluator import Evaluator, Measurement


class EvaluatorConformance:
    @pytest.fixture
    def seed(self, evaluator):
        return evaluator.space.parse(next(iter(evaluator.space.named)))

    def test_is_an_evaluator_with_stable_string_images(self, evaluator):
        assert isinstance(evaluator, Evaluator)
        images = list(evaluator.images())
        assert images and all(isinstance(i, str) for i in images)
        assert list(evaluator.images()) == images

    def test_a_named_seed_measures_a_quality(self, evaluator, seed):
        m = evaluator.evaluate(seed, list(evaluator.images())[0])
        assert isinstance(m, Measurement) and m.failure is None
        assert math.isfinite(m.quality) and m.quality >= 0 and m.seconds >= 0

    def test_a_pickled_twin_measures_the_same(self, evaluator, seed):
        image = list(evaluator.images())[0]
        twin = pickle.loads(pickle.dumps(evaluator))
        assert list(twin.images()) == list(evaluator.images())
        assert twin.evaluate(seed, image).quality == pytest.approx(
            evaluator.evaluate(seed, image).quality)

    def test_a_bad_point_is_a_failed_measurement(self, evaluator, bad):
        if bad is None:
            pytest.skip("every point of this space can be evaluated")
        failed = evaluator.evaluate(bad, list(evaluator.images())[0])
        assert isinstance(failed, Measurement) and failed.failure and failed.quality == 0


class RunnerConformance:
    """The runner contract (engine/runners/executors.py): a subclass named ``Test...``
    gives ``runner`` (built on ``analytic``, an AnalyticEvaluator fixture, closed by the
    fixture) and ``analytic``."""

    def _points(self, analytic, k: int):
        seeds = [analytic.space.parse(t) for t in analytic.space.named.values()]
        images = list(analytic.images())
        return [(i + 1, seeds[i % len(seeds)], images[i % len(images)]) for i in range(k)]

    def test_results_come_back_in_test_order_as_measured_here(self, runner, analytic):
        points = self._points(analytic, 2 * runner.width + 1)
        for seq, params, image in points:
            runner.submit(cid=seq, params=params, image=image, seq=seq)
        assert runner.pending() == len(points)
        back = []
        while len(back) < len(points):
            back += runner.completed(wait=True, timeout=120)
        assert [f.seq for f in back] == [seq for seq, _, _ in points]
        assert runner.pending() == 0
        for f, (seq, params, image) in zip(back, points):
            assert f.cid == seq and f.image == image and f.wall >= 0
            assert f.measurement.quality == analytic.evaluate(params, image).quality

    def test_nothing_in_flight_completes_empty(self, runner):
        assert runner.completed(wait=True, timeout=0.1) == [] and runner.cancel() == []
