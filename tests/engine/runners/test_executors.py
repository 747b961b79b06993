"""Runners end to end: in-process and a local process pool (Dask: tests/engine/test_dask.py).

Every run uses the real engine, a real SQLite store and the analytic evaluator;
faults (a test that raises, one that hangs, a worker that dies) come from a
wrapper evaluator defined here, so worker processes can import it.
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import signal
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from engine.algorithms.analytic import AnalyticEvaluator
from engine.algorithms.registry import stereo_space
from engine.run.tuning import TuneConfig, Tuner
from engine.runners.executors import (
    CANCELLED_AT_DEADLINE,
    InlineRunner,
    expected_seconds,
    process_runner,
)
from knowledge_base.errors import UsageError
from knowledge_base.evaluator import Measurement
from tests.conformance import RunnerConformance

BUDGET = 60


@dataclass
class Faulty:
    """The analytic evaluator, with one fault on one image.

    raise_on  every test on this image raises
    hang_on   the first test on this image sleeps ``hang`` seconds
    stubborn_on  the first test on this image sleeps ``hang`` seconds deaf to the
              alarm (as a call stuck in C code would be)
    exit_on   the first test on this image ends its worker process (os._exit)
    slow      seconds every test sleeps (to make tests take time)
    ``marker`` is a file path that makes "the first test" hold across processes.
    """

    inner: AnalyticEvaluator
    marker: str = ""
    raise_on: str | None = None
    hang_on: str | None = None
    exit_on: str | None = None
    stubborn_on: str | None = None
    hang: float = 30.0
    slow: float = 0.0

    @property
    def space(self):
        return self.inner.space

    def images(self):
        return self.inner.images()

    def _first(self) -> bool:
        try:
            os.close(os.open(self.marker, os.O_CREAT | os.O_EXCL))
            return True
        except FileExistsError:
            return False

    def evaluate(self, params, image) -> Measurement:
        if self.slow:
            time.sleep(self.slow)
        if image == self.raise_on:
            raise RuntimeError(f"boom on {image}")
        if image == self.hang_on and self._first():
            time.sleep(self.hang)
        if image == self.stubborn_on and self._first():
            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGALRM})
            time.sleep(self.hang)
        if image == self.exit_on and self._first():
            os._exit(3)
        return self.inner.evaluate(params, image)


@pytest.fixture(scope="module")
def evaluator():
    return AnalyticEvaluator(stereo_space())


def _tune(evaluator, store, runner, **kw):
    cfg = TuneConfig(**{"budget": BUDGET, "seed": 3, **kw})
    tuner = Tuner(cfg, evaluator, store, runner=runner)
    return tuner, tuner.run()


def _image(evaluator, store, k: int) -> str:
    """The k-th image of the seeded run's common order: every candidate's k-th test."""
    return Tuner(TuneConfig(budget=BUDGET, seed=3), evaluator, store).images[k]


def _tests(store, run) -> list[tuple[int, int, str]]:
    return [(r.seq, r.cid, r.image) for r in store.results(run)]


def _assert_every_test_recorded_once(store, out) -> None:
    seqs = [r.seq for r in store.results(out.run)] + [c.seq for c in store.cancelled(out.run)]
    assert sorted(seqs) == list(range(1, out.tests + 1))
    assert store.run(out.run).status == "finished"


def test_a_test_that_raises_is_a_recorded_failure_and_the_run_completes(evaluator, store):
    bad = _image(evaluator, store, 1)
    faulty = Faulty(evaluator, raise_on=bad)
    _, out = _tune(faulty, store, process_runner(faulty, 2))
    failed = [r for r in store.results(out.run) if r.failure]
    assert failed and all(r.image == bad for r in failed)
    assert all("RuntimeError: boom on" in r.failure for r in failed)
    assert all(r.quality == 0 for r in failed)
    assert out.tests == BUDGET
    _assert_every_test_recorded_once(store, out)


def test_a_test_past_the_timeout_is_a_failure_and_the_others_carry_on(
        evaluator, store, tmp_path):
    hang = _image(evaluator, store, 2)
    faulty = Faulty(evaluator, marker=str(tmp_path / "hung"), hang_on=hang, hang=30.0)
    t0 = time.perf_counter()
    _, out = _tune(faulty, store, process_runner(faulty, 2, timeout=1.0))
    assert time.perf_counter() - t0 < 20
    failed = [r for r in store.results(out.run) if r.failure]
    assert len(failed) == 1
    assert failed[0].image == hang and "per-test timeout of 1 s" in failed[0].failure
    assert out.tests == BUDGET
    _assert_every_test_recorded_once(store, out)


def test_a_test_deaf_to_its_alarm_is_stopped_by_the_driver(evaluator, store, tmp_path):
    stuck = _image(evaluator, store, 2)
    faulty = Faulty(evaluator, marker=str(tmp_path / "stuck"), stubborn_on=stuck, hang=60.0)
    runner = process_runner(faulty, 2, timeout=0.5)
    assert runner.limit == pytest.approx(2 * 0.5 + 5)
    t0 = time.perf_counter()
    _, out = _tune(faulty, store, runner)
    assert time.perf_counter() - t0 < 30
    failed = [r for r in store.results(out.run) if r.failure]
    # the stuck test; the pool is killed to stop it, and the test beside it runs again
    assert [(r.image, "per-test timeout" in r.failure) for r in failed] == [(stuck, True)]
    _assert_every_test_recorded_once(store, out)


def test_a_worker_that_dies_loses_no_finished_result_and_the_run_completes(
        evaluator, store, tmp_path):
    victim = _image(evaluator, store, 1)
    faulty = Faulty(evaluator, marker=str(tmp_path / "died"), exit_on=victim)
    _, out = _tune(faulty, store, process_runner(faulty, 2))
    results = store.results(out.run)
    died = [r for r in results if r.failure]
    # The dying test, and at most the one that shared the pool with it.
    assert 1 <= len(died) <= 2
    assert all("worker process died" in r.failure for r in died)
    assert out.tests == BUDGET
    _assert_every_test_recorded_once(store, out)
    assert Path(faulty.marker).exists()


def test_at_a_duration_deadline_tests_still_running_are_cancelled_and_kept_apart(
        evaluator, store, tmp_path):
    hang = _image(evaluator, store, 1)
    faulty = Faulty(evaluator, marker=str(tmp_path / "late"), hang_on=hang, hang=20.0,
                    slow=0.01)
    tuner, out = _tune(faulty, store, process_runner(faulty, 2), budget=None,
                       deadline_seconds=3.0)
    assert out.wall < 3.0 + 1.5
    cancelled = store.cancelled(out.run)
    assert [c.image for c in cancelled] == [hang]
    assert cancelled[0].reason == CANCELLED_AT_DEADLINE
    # not a result: no statistic counts it
    assert all(r.seq != cancelled[0].seq for r in store.results(out.run))
    n = {c["cid"]: c["n"] for c in tuner.engine.candidates()}
    counted = {}
    for r in store.results(out.run):
        counted[r.cid] = counted.get(r.cid, 0) + 1
    assert all(n[cid] == counted.get(cid, 0) for cid in n)
    _assert_every_test_recorded_once(store, out)


def test_no_test_is_started_that_cannot_finish_before_the_deadline(evaluator, store):
    faulty = Faulty(evaluator, slow=0.25)
    _, out = _tune(faulty, store, InlineRunner(faulty), budget=None, deadline_seconds=2.0)
    # Inline tests cannot be cancelled: only the 90th-percentile rule keeps the run in time.
    assert out.wall < 2.0 + 0.5  # the last rule firings after the last test
    assert not store.cancelled(out.run)
    assert out.tests >= 4


def test_expected_seconds_is_a_high_quantile_of_recent_tests():
    assert expected_seconds([]) == 0.0
    assert expected_seconds([1.0] * 9 + [10.0]) == 10.0
    assert expected_seconds([1.0] * 48 + [10.0] * 2) == 1.0
    assert expected_seconds([1.0] * 40 + [10.0] * 10) == 10.0
    assert expected_seconds([10.0] + [1.0] * 60) == 1.0


def test_runner_for_honours_its_settings(evaluator):
    from engine.runners.executors import runner_for

    inline = runner_for(evaluator, workers=0, timeout=2.0)
    assert inline.width == 1 and inline.timeout == 2.0
    pool = runner_for(evaluator)
    assert pool.width == (os.cpu_count() or 1)
    pool.close()
    with pytest.raises(UsageError, match="not both"):
        runner_for(evaluator, workers=2, dask="local:2")


class TestInlineRunner(RunnerConformance):
    @pytest.fixture
    def analytic(self):
        return AnalyticEvaluator(stereo_space(), n_images=6)

    @pytest.fixture
    def runner(self, analytic):
        r = InlineRunner(analytic)
        yield r
        r.close()


class TestProcessRunner(RunnerConformance):
    @pytest.fixture(scope="class")
    def analytic(self):
        return AnalyticEvaluator(stereo_space(), n_images=6)

    @pytest.fixture(scope="class")
    def runner(self, analytic):
        r = process_runner(analytic, 2)
        yield r
        r.close()


class _HandBackend:
    """A backend whose tests end when the test says so (``finish(seq)``)."""

    name = "hand"
    interrupts = False
    width = 2
    generation = 0

    def __init__(self):
        self.futures: dict[int, cf.Future] = {}

    def submit(self, params, image, seq, timeout):
        self.futures[seq] = cf.Future()
        return self.futures[seq]

    def finish(self, seq: int, wall: float = 0.0) -> None:
        self.futures[seq].set_result((Measurement(quality=0.5, seconds=wall), wall))

    def stop(self, futures) -> bool:
        return False

    def reset(self) -> None:
        pass

    def close(self) -> None:
        pass


def test_the_runner_measures_each_result_s_hop_and_its_wait_for_test_order():
    from engine.runners.executors import ExecutorRunner

    backend = _HandBackend()
    runner = ExecutorRunner(backend)
    params = stereo_space().parse("seed5")
    runner.submit(cid=1, params=params, image="a", seq=1)
    runner.submit(cid=1, params=params, image="b", seq=2)
    backend.finish(2)
    assert runner.completed(wait=False) == []  # seq 2 waits for seq 1
    time.sleep(0.05)
    backend.finish(1)
    back = runner.completed(wait=True)
    assert [f.seq for f in back] == [1, 2]
    assert len(runner.hops) == 2 and min(runner.hops) >= 0.0  # the worker's wall was 0
    # seq 2 came back at least 50 ms before seq 1, and went back with it
    assert sorted(runner.holds)[-1] >= 0.05
