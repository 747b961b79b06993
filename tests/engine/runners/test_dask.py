"""Dask on a real LocalCluster (worker processes, not threads): runs, faults and recovery.

Every test drives the real engine and a real SQLite store; tests sleep
(engine/algorithms/sleeping.py) so that eight workers fit on a small machine.  Faults are
real: SIGKILL of worker processes (Dask's nannies restart them), of a whole
``dask worker`` process tree (nanny and worker), of every worker with no nanny
to bring them back, and of the process that runs the scheduler.  Each kill test
then reads the store's results table: no test recorded twice, no test issued
and neither recorded nor (on a stop) left to the resume.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from engine.algorithms.analytic import AnalyticEvaluator
from engine.algorithms.registry import stereo_space
from engine.algorithms.sleeping import SleepingEvaluator
from engine.run.tuning import TuneConfig, Tuner
from engine.runners.executors import InlineRunner, RunnerLost, dask_runner, process_runner
from knowledge_base.store import Store

distributed = pytest.importorskip("distributed")

REPO = Path(__file__).resolve().parents[3]
ENV = {**os.environ, "PYTHONPATH": str(REPO)}
WORKERS = 8
BUDGET = 60


@pytest.fixture(scope="module")
def space():
    return stereo_space()


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=WORKERS, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None,
                                  silence_logs=logging.CRITICAL) as c:
        with distributed.Client(c) as client:
            yield c, client


def _workers(client, n=WORKERS) -> dict[str, int]:
    client.wait_for_workers(n, timeout=180)  # a nanny's restart is slow on a loaded machine
    return client.run(os.getpid)


def _tune(evaluator, store, runner, *, on_result=None, **kw):
    cfg = TuneConfig(**{"budget": BUDGET, "seed": 3, **kw})
    seen = []

    def event(kind, data):
        if kind == "result":
            seen.append(data)
            if on_result is not None:
                on_result(len(seen))

    tuner = Tuner(cfg, evaluator, store, runner=runner, on_event=event)
    return tuner, tuner.run()


def _check_results_table(store, run, issued) -> list:
    """Each test 1..issued recorded exactly once; every failure says why."""
    rows = store.conn.execute(
        "SELECT seq, cid, image, failure FROM results WHERE run=? ORDER BY seq", (run,)
    ).fetchall()
    assert [r[0] for r in rows] == list(range(1, issued + 1))
    pairs = [(r[1], r[2]) for r in rows]
    assert len(set(pairs)) == len(pairs), "a (candidate, tile) test recorded twice"
    assert not store.cancelled(run)
    failures = [r[3] for r in rows if r[3]]
    assert all("could not run" in f or "timeout" in f for f in failures), failures
    return failures


def _kill_after(k, pids):
    def kill(n):
        if n == k:
            for pid in pids:
                os.kill(pid, signal.SIGKILL)
    return kill


def test_a_tuning_run_on_the_cluster_matches_an_inline_and_a_pool_run(space, store, cluster):
    _, client = cluster
    ev = SleepingEvaluator(space, 0.02)
    _, inline = _tune(ev, store, InlineRunner(ev), width=2)
    _, pool = _tune(ev, store, process_runner(ev, 2))
    runner = dask_runner(ev, cluster[0].scheduler_address)
    assert runner.width == WORKERS
    assert runner.ahead == 2  # two tests a worker by default, where the budget allows
    _, dask = _tune(ev, store, runner, width=2)
    record = [(r.seq, r.cid, r.image) for r in store.results(inline.run)]
    assert [(r.seq, r.cid, r.image) for r in store.results(pool.run)] == record
    assert [(r.seq, r.cid, r.image) for r in store.results(dask.run)] == record
    assert inline.selected == pool.selected == dask.selected
    _check_results_table(store, dask.run, BUDGET)


def test_a_budget_of_16_tests_a_worker_gets_two_in_flight_a_worker_by_default(space, store,
                                                                            cluster):
    ev = SleepingEvaluator(space, 0.005)
    runner = dask_runner(ev, cluster[0].scheduler_address)
    _, short = _tune(ev, store, runner, budget=16 * WORKERS - 1)
    runner = dask_runner(ev, cluster[0].scheduler_address)
    _, long = _tune(ev, store, runner, budget=16 * WORKERS)
    assert store.run(short.run).config["width"] == WORKERS
    assert store.run(long.run).config["width"] == 2 * WORKERS


def test_a_worker_killed_mid_test_is_rerun_or_recorded_and_the_run_finishes(
        space, store, cluster):
    _, client = cluster
    victim = next(iter(_workers(client).values()))
    ev = SleepingEvaluator(space, 0.2)
    runner = dask_runner(ev, cluster[0].scheduler_address)
    _, out = _tune(ev, store, runner, on_result=_kill_after(10, [victim]))
    assert out.tests == BUDGET and store.run(out.run).status == "finished"
    _check_results_table(store, out.run, BUDGET)
    assert victim not in client.run(os.getpid).values()  # it was killed


def test_tests_sent_in_one_burst_come_back_each_to_its_own_future(cluster):
    # engine/runners/dask_batch.py: tests queue until a flush sends them as one graph;
    # each result (sent by its worker as an event), error and cancel reaches its own
    # future; a test cancelled while queued is never sent.
    import operator
    import uuid

    from engine.runners.dask_batch import BurstExecutor

    _, client = cluster
    tag = uuid.uuid4().hex[:8]
    ex = BurstExecutor(client, operator.truediv, delay=60.0)
    fine = [ex.submit(i, 2, key=f"burst-{tag}-{i}") for i in range(6)]
    bad = ex.submit(1, 0, key=f"burst-{tag}-bad")
    dropped = ex.submit(1, 1, key=f"burst-{tag}-dropped")
    assert dropped.cancel()
    assert ex.bursts == 0  # nothing is sent before the flush
    ex.flush()
    assert ex.bursts == 1
    assert [f.result(timeout=60) for f in fine] == [i / 2 for i in range(6)]
    with pytest.raises(ZeroDivisionError):
        bad.result(timeout=60)
    assert dropped.cancelled() and f"burst-{tag}-dropped" not in client.futures
    # the results came as the workers' events, before the scheduler said the tests were
    # done: nothing was gathered
    assert ex.events == 6 and ex.gathers == 0
    # each event's trip, by leg: one of each per event, none before its start (one
    # machine's wall clock)
    assert {leg: len(xs) for leg, xs in ex.legs.items()} == {"queued": 6, "out": 6, "back": 6}
    assert min(min(xs) for xs in ex.legs.values()) >= 0.0


def _worker_tree(address: str, n: int = 1) -> subprocess.Popen:
    """``dask worker`` (a nanny process and its worker) in its own process group."""
    return subprocess.Popen(
        [str(Path(sys.executable).with_name("dask")), "worker", address, "--nthreads", "1",
         "--nworkers", str(n), "--no-dashboard", "--death-timeout", "20"],
        env=ENV, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _kill_tree(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(timeout=10)


def test_a_whole_worker_process_tree_killed_mid_run(space, store, cluster):
    c, client = cluster
    _workers(client)
    tree = _worker_tree(c.scheduler_address)
    try:
        _workers(client, WORKERS + 1)
        ev = SleepingEvaluator(space, 0.2)
        runner = dask_runner(ev, c.scheduler_address)
        assert runner.width == WORKERS + 1
        _, out = _tune(ev, store, runner, on_result=lambda n: n == 10 and _kill_tree(tree))
        assert tree.poll() is not None
        assert store.run(out.run).status == "finished"
        _check_results_table(store, out.run, BUDGET)
    finally:
        _kill_tree(tree)


def test_no_worker_left_stops_the_run_resumably_and_new_workers_finish_it(space, store):
    ev = SleepingEvaluator(space, 0.1)
    with distributed.LocalCluster(n_workers=0, host="127.0.0.1", dashboard_address=None,
                                  silence_logs=logging.CRITICAL) as c:
        tree = _worker_tree(c.scheduler_address, 2)
        try:
            runner = dask_runner(ev, c.scheduler_address, worker_grace=60)
            runner.backend.worker_grace = 2.0
            t0 = time.perf_counter()
            with pytest.raises(RunnerLost) as lost:
                _tune(ev, store, runner, on_result=lambda n: n == 10 and _kill_tree(tree))
            assert time.perf_counter() - t0 < 120  # the grace is 2 s; a loaded machine is slow
        finally:
            _kill_tree(tree)
        text = str(lost.value)
        assert "no Dask worker has been left" in text and "--resume" in text
        run = store.latest_run()
        assert run.status == "interrupted"
        kept = store.count_results(run.run)
        assert 10 <= kept < BUDGET
        # workers come back (a new host, say): the run resumes and finishes
        tree = _worker_tree(c.scheduler_address, 2)
        try:
            tuner = Tuner(TuneConfig(budget=BUDGET, seed=3), ev, store,
                          runner=dask_runner(ev, c.scheduler_address), resume=run.run)
            out = tuner.run()
        finally:
            _kill_tree(tree)
    assert store.run(run.run).status == "finished"
    _check_results_table(store, run.run, BUDGET)
    assert out.tests == BUDGET


_SCHEDULER = """
import logging, sys, time
from distributed import LocalCluster
c = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                 dashboard_address=None, silence_logs=logging.CRITICAL)
print(c.scheduler_address, flush=True)
time.sleep(300)
"""


def test_the_scheduler_killed_gives_one_line_and_a_run_that_resumes(tmp_path, cluster):
    path = str(tmp_path / "s.db")
    cmd = [sys.executable, "-m", "engine.cli", "tune", "--algorithm", "sleep:50ms",
           "--budget", str(BUDGET), "--seed", "3", "--store", path, "--json"]
    sched = subprocess.Popen([sys.executable, "-c", _SCHEDULER], env=ENV, text=True,
                             start_new_session=True, stdout=subprocess.PIPE,
                             stderr=subprocess.DEVNULL)
    try:
        address = sched.stdout.readline().strip()
        assert address.startswith("tcp://")
        tune = subprocess.Popen([*cmd, "--dask", address], env=ENV, text=True, cwd=tmp_path,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        timer = threading.Timer(120, tune.kill)  # a hung driver fails the test, not CI
        timer.daemon = True  # nor keeps pytest alive for 120 s at its end
        timer.start()
        lines, results = [], 0
        for line in tune.stderr:
            lines.append(line.rstrip("\n"))
            if '"result"' in line:
                results += 1
                if results == 10:
                    os.kill(sched.pid, signal.SIGKILL)  # the process that runs the scheduler
        assert tune.wait(timeout=60) == 1
    finally:
        _kill_tree(sched)
    # Dask's own logging never reaches the --json stream: every line is an event,
    # but the last, which is the one-line stop.
    *events, last = [x for x in lines if x]
    assert all(json.loads(x) for x in events)
    assert last.startswith("teacher: the Dask scheduler at ") and "--resume" in last
    store = Store.open(path, create=False)
    run = store.latest_run()
    assert run.status == "interrupted"
    assert 10 <= store.count_results(run.run) < BUDGET
    store.close()
    # resumed on another cluster, it finishes with every test recorded once
    done = subprocess.run([*cmd, "--resume", "--dask", cluster[0].scheduler_address],
                          env=ENV, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-500:]
    assert all(json.loads(x) for x in done.stderr.splitlines() if x)
    store = Store.open(path, create=False)
    assert store.run(run.run).status == "finished"
    _check_results_table(store, run.run, BUDGET)
    store.close()


def _local_tune(tmp_path, results: int):
    """``teacher tune --dask local:2`` in a process group of its own, as a terminal would
    start it, once ``results`` results are in: the process and its descendants.  The
    budget is far more than the test waits for, so a loaded machine cannot finish the run
    before the signal comes (the callers stop it after ``results`` results)."""
    psutil = pytest.importorskip("psutil")
    cmd = [sys.executable, "-m", "engine.cli", "tune", "--algorithm", "sleep:100ms",
           "--budget", "5000", "--seed", "3", "--store", str(tmp_path / "l.db"),
           "--json", "--dask", "local:2"]
    tune = subprocess.Popen(cmd, env=ENV, text=True, cwd=tmp_path, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    timer = threading.Timer(120, tune.kill)  # a hung driver fails the test, not CI
    timer.daemon = True
    timer.start()
    seen = 0
    for line in tune.stderr:
        seen += '"result"' in line
        if seen == results:
            break
    kids = psutil.Process(tune.pid).children(recursive=True)
    # the cluster's process and its two workers, none of them in the driver's group
    assert len(kids) >= 3 and all(os.getpgid(k.pid) != tune.pid for k in kids)
    return tune, kids


def _gone(kids, within: float) -> list:
    end = time.monotonic() + within
    while time.monotonic() < end:
        alive = [k for k in kids if k.is_running() and k.status() != "zombie"]
        if not alive:
            return []
        time.sleep(0.1)
    return alive


def test_local_cluster_runs_apart_and_a_ctrl_c_ends_it_all(tmp_path):
    # local:N puts the scheduler in a process of its own (not the driver's), in a session
    # of its own: a Ctrl-C (SIGINT to the terminal's process group) reaches the driver
    # alone, which stops the run resumably and closes the cluster; nothing is left.
    tune, kids = _local_tune(tmp_path, 2)
    os.killpg(tune.pid, signal.SIGINT)
    err = tune.stderr.read()
    assert tune.wait(timeout=60) == 128 + signal.SIGINT, err[-1500:]
    assert "interrupted by SIGINT" in err.strip().splitlines()[-1], err[-500:]
    assert _gone(kids, 20) == []


def test_local_cluster_goes_when_its_driver_is_killed(tmp_path):
    tune, kids = _local_tune(tmp_path, 2)
    os.kill(tune.pid, signal.SIGKILL)
    tune.wait(timeout=10)
    assert _gone(kids, 30) == []  # the cluster's stdin closed with the driver


@dataclass
class Straggler:
    """Sleeping tests; the first test on ``image`` sleeps ``hang`` seconds (marker file)."""

    inner: SleepingEvaluator
    image: str
    marker: str
    hang: float = 60.0

    @property
    def space(self):
        return self.inner.space

    def images(self):
        return self.inner.images()

    def evaluate(self, params, image):
        if image == self.image:
            try:
                os.close(os.open(self.marker, os.O_CREAT | os.O_EXCL))
                time.sleep(self.hang)
            except FileExistsError:
                pass
        return self.inner.evaluate(params, image)


def test_a_straggler_past_the_timeout_fails_and_its_worker_is_restarted(
        space, store, cluster, tmp_path):
    c, client = cluster
    before = _workers(client)
    ev = SleepingEvaluator(space, 0.05)
    image = Tuner(TuneConfig(budget=BUDGET, seed=3), ev, store).images[1]
    slow = Straggler(ev, image, str(tmp_path / "hung"))
    runner = dask_runner(slow, c.scheduler_address, timeout=5.0)
    t0 = time.perf_counter()
    _, out = _tune(slow, store, runner)
    assert time.perf_counter() - t0 < 50  # not the straggler's 60 s
    failures = _check_results_table(store, out.run, BUDGET)
    assert failures == ["exceeded the per-test timeout of 5 s"]
    assert runner.backend.restarts == 1
    # the worker stuck in the straggler was restarted (a new process), the others not
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        after = _workers(client)
        if len(set(before.values()) - set(after.values())) == 1:
            break
        time.sleep(0.5)
    assert len(set(before.values()) - set(after.values())) == 1


def test_dask_at_an_address_where_nothing_listens_fails_fast(space, monkeypatch):
    from engine.runners import executors
    from knowledge_base.errors import UsageError

    monkeypatch.setattr(executors, "DASK_CONNECT_TIMEOUT", 3.0)

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.perf_counter()
    with pytest.raises(UsageError, match="no Dask scheduler answered"):
        dask_runner(AnalyticEvaluator(space), f"tcp://127.0.0.1:{port}")
    assert time.perf_counter() - t0 < 10


def test_every_worker_killed_at_once_ends_finished_or_resumable_never_silent(space, store,
                                                                           cluster):
    # Last in the file: it may leave the cluster without workers.  With the evaluator
    # scattered, this lost it for good and every later test failed as "cancelled".  Now
    # the nannies restart the workers and the worker plugin installs the evaluator on
    # each; on a machine too loaded for Dask to bring them all back, the run stops with
    # RunnerLost and resumes on new workers.  Either way every test is recorded once.
    c, client = cluster
    pids = list(_workers(client).values())
    ev = SleepingEvaluator(space, 0.2)
    runner = dask_runner(ev, c.scheduler_address)
    runner.backend.worker_grace = 15.0
    try:
        _, out = _tune(ev, store, runner, on_result=_kill_after(10, pids))
    except RunnerLost as exc:
        assert "--resume" in str(exc)
        run = store.latest_run().run
        assert store.run(run).status == "interrupted"
        tuner = Tuner(TuneConfig(budget=BUDGET, seed=3), ev, store,
                      runner=dask_runner(ev, "local:2"), resume=run)
        out = tuner.run()
    assert store.run(out.run).status == "finished"
    failures = _check_results_table(store, out.run, BUDGET)
    # each test killed on its worker was re-run (or failed, after Dask's retries)
    assert len(failures) <= WORKERS
