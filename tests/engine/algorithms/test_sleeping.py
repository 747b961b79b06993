"""The sleeping evaluator: wall time without CPU, deterministic answers, a CLI spec."""

from __future__ import annotations

import time

import pytest

from engine.algorithms.analytic import AnalyticEvaluator
from engine.algorithms.builder import build_evaluator
from engine.algorithms.sleeping import SleepingEvaluator, sleeping_from_spec
from engine.cli.tune import algorithm_name
from knowledge_base.errors import UsageError


def test_a_test_sleeps_its_time_without_cpu_and_answers_like_the_analytic_one(space):
    ev = SleepingEvaluator(space, 0.05)
    p = space.parse("seed5")
    image = ev.images()[3]
    wall0, cpu0 = time.perf_counter(), time.process_time()
    m = ev.evaluate(p, image)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    assert wall >= 0.05
    assert cpu < 0.03
    assert m.seconds == pytest.approx(0.05)
    assert m.quality == AnalyticEvaluator(space).evaluate(p, image).quality
    assert ev.evaluate(p, image) == m


def test_the_spread_is_deterministic_per_candidate_and_tile(space):
    ev = SleepingEvaluator(space, 1.0, spread=0.2)
    p, q = space.parse("seed5"), space.parse("seed6")
    times = [ev.duration(c, i) for c in (p, q) for i in ev.images()]
    assert times == [ev.duration(c, i) for c in (p, q) for i in ev.images()]
    assert 0.1 < (max(times) - min(times))
    assert all(t >= 0 for t in times)
    assert 0.9 < sum(times) / len(times) < 1.1


def test_the_command_line_spec(space):
    from argparse import ArgumentTypeError

    ev = sleeping_from_spec("sleep:500ms:20%", space)
    assert (ev.seconds, ev.spread, ev.algorithm) == (0.5, 0.2, "sleep:500ms:20%")
    assert algorithm_name("sleep:50ms") == "sleep:50ms"
    built = build_evaluator({"algorithm": "sleep:50ms"})
    assert isinstance(built, SleepingEvaluator) and built.seconds == 0.05
    with pytest.raises(ArgumentTypeError):
        algorithm_name("slep")
    for bad in ("sleep:", "sleep:fast", "sleep:5ms:x%", "sleep:2h"):
        with pytest.raises(UsageError, match="--algorithm"):
            sleeping_from_spec(bad, space)
