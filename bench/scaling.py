"""Benchmark: how many workers one driver keeps busy (tests that sleep, so no CPU load).

    nice /work/venv/bin/python bench/scaling.py [--workers 1,2,4,8,16,32,64]
        [--times 50ms,500ms] [--runners inline,threads,processes,dask[,dask-inproc]]
        [--per-worker 6] [--min-tests 60] [--spread 0] [--width-factor F] [--seed 0]

Every test is the sleeping evaluator (engine/algorithms/sleeping.py): it sleeps the
chosen time (``--spread``: relative spread, deterministic per candidate and
tile) and returns the analytic evaluator's deterministic quality.  Workers
use no CPU, so this 2-core machine can host 64 of them and what is measured
is the driver alone: the engine's rules, the store, the runner and, for Dask,
the client (``--dask local:N`` runs its LocalCluster, scheduler included, in a
process of its own, as a real cluster's scheduler is elsewhere; ``dask-inproc``
builds the LocalCluster in the driver's process, as before, so that its
scheduler's CPU counts as the driver's: the baseline of that change).

Runners: ``virtual`` (N simulated workers on a virtual clock, the driver
costing nothing: what the width alone allows -- ordered hand-back and stage
barriers; its gap column is the time a worker sat idle before its next test,
its CPU/test the engine's real cost), ``inline`` (the test runs in the driver,
1 worker), ``threads`` (a
thread pool in the driver: the engine's own limit, no inter-process cost),
``processes`` (the local process pool of ``--workers N``), ``dask`` (what
``--dask local:N`` runs: a LocalCluster of N single-thread worker processes,
built in a child process, engine/runners/dask_local.py), ``dask-inproc``
(optional: the same LocalCluster built in the driver's process, its scheduler
on the driver's threads, and each test sent and fetched on its own: the runner
before session 4), ``dask-defaults`` (optional: ``local:N`` with Dask's default
configuration, not engine/runners/dask_local.py's CONFIG, which turns off the
workers' profiler and slows the monitors that cost CPU when idle),
``dask-pertest`` (optional: ``local:N``, each test sent and
fetched on its own, engine/runners/dask_batch.py's baseline), ``dask-sub``
(optional: Dask's SubprocessCluster, scheduler and N workers each in a process
of its own).  Each configuration is one
seeded tuning run of max(min-tests, per-worker x N) tests at the width
``teacher tune`` would give it (N, or 2N on Dask with at least 8 tests a slot:
engine/run/tuning.py's default_width), or ``width-factor x N`` when given (the
rules decide that many tests ahead of their results).

Columns: tests/s (tests over the run's wall time; starting the pool or cluster is
not counted, nor is closing it: the run's wall ends with its summary, and the close
that follows is printed per run); ideal = workers / mean test time; eff = tests/s /
ideal; CPU/test = the driver process's CPU seconds per test (split by thread at the
end: the engine's thread, and the runner's threads); core = the share of one core
the driver got (CPU over wall: far below 100% on a loaded machine); gap = median
(p90) time from a result's arrival in the driver to the next submission; same = the
run recorded the same tests as the threads run of that width; a second table splits
a test's time outside its evaluator into hop (submission to arrival less the
worker's own wall: what Dask's scheduler and the transport cost, against a pool's
pipe; for Dask also by leg: queued in the driver for its burst, out to the worker's
start, back from its end) and hold (arrival to hand-back, waiting for an earlier
test); plan = the wall time of the plan search at the presample's barrier, every
worker idle meanwhile (the planning caches are emptied before each run, as in a
fresh process). From CPU/test, the driver saturates at about (test time) / (CPU per
test) workers: that is printed per runner and test time. Not a test: the numbers
depend on the machine and its other load, which is printed before and after.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from engine.algorithms.registry import stereo_space  # noqa: E402
from engine.algorithms.sleeping import SleepingEvaluator  # noqa: E402
from engine.cli.options import parse_duration  # noqa: E402
from engine.run.tuning import TuneConfig, Tuner, default_width  # noqa: E402
from engine.runners.executors import (  # noqa: E402
    ExecutorRunner,
    InlineRunner,
    dask_runner,
    process_runner,
    subtest,
)
from knowledge_base.store import Store  # noqa: E402


class ThreadBackend:
    """N threads of the driver's process run the tests (they sleep, so the GIL is free)."""

    name = "threads"
    interrupts = False

    def __init__(self, evaluator, workers: int):
        self.evaluator = evaluator
        self.width = workers
        self.executor = cf.ThreadPoolExecutor(max_workers=workers)
        self.generation = 0

    def submit(self, params, image, seq, timeout):
        return self.executor.submit(subtest, self.evaluator, params, image, None)

    def stop(self, futures) -> bool:
        return False

    def reset(self) -> None:
        pass

    def close(self) -> None:
        self.executor.shutdown(wait=True)


class VirtualRunner:
    """N simulated workers on a virtual clock: the driver costs nothing, a test its sleep.

    A test submitted at virtual time t starts on the first free worker and ends its
    sleep later; results are handed back in test order, as the real runners do, and
    the engine's next decisions happen at the virtual time of that hand-back.  The
    efficiency of such a run is what the width (ordered hand-back, stage barriers)
    allows a driver of zero cost: the ceiling of every real runner.
    """

    name = "virtual"

    def __init__(self, evaluator, workers: int):
        self.evaluator = evaluator
        self.width = workers
        self.free = [0.0] * workers  # when each worker is next free
        self.now = 0.0
        self.flight: dict[int, tuple[float, object]] = {}  # seq -> (end, Finished)
        self.busy = 0.0
        self.gaps: list[float] = []

    def submit(self, *, cid, params, image, seq):
        import dataclasses

        from engine.runners.executors import Finished

        d = self.evaluator.duration(params, image)
        m = dataclasses.replace(self.evaluator.inner.evaluate(params, image), seconds=d)
        k = min(range(self.width), key=self.free.__getitem__)
        start = max(self.now, self.free[k])
        self.gaps.append(max(0.0, self.now - self.free[k]))
        self.free[k] = start + d
        self.busy += d
        self.flight[seq] = (start + d, Finished(cid, image, seq, m, d))

    def pending(self) -> int:
        return len(self.flight)

    def completed(self, *, wait, timeout=None):
        if not self.flight:
            return []
        first = min(self.flight)
        end, f = self.flight[first]
        if end > self.now and not wait:
            return []
        self.now = max(self.now, end)
        out = []
        for seq in sorted(self.flight):
            e, g = self.flight[seq]
            if e > self.now:
                break
            out.append(g)
            del self.flight[seq]
        return out

    def cancel(self, reason=""):
        return []

    def close(self) -> None:
        pass

    @property
    def makespan(self) -> float:
        return max([self.now, *self.free])


class IdleLedger:
    """``--why``: where the workers' idle time went, by what the driver was doing.

    While the run goes, every stretch of the driver's thread is stamped with what it
    was: a rule's firing (the cheap rules of the test cycle by name, the rest as
    generation and bookkeeping), the match after it, the run loop's store and fold
    calls, or waiting in the runner.  Each stretch is charged the worker-seconds idle
    during it (width minus tests in flight, a test in flight from its submission to
    its arrival back in the driver).  Idle while the driver waits is the width's
    share (a stage's last round, ordered hand-back); idle while a rule runs is that
    rule's.  The stamps cost the driver a little time themselves.
    """

    CYCLE = {"fold_result", "decide_test", "run_test", "carry_out_advance", "decide_generate"}

    def __init__(self, runner):
        from engine.inference import host
        from engine.run import tuning

        self.runner, self.host, self.tuning = runner, host, tuning
        self.stretches: list[tuple[float, float, str]] = []
        self.flight: list[tuple[float, int]] = []
        self._saved = []
        self._last = "loop"

    def __enter__(self):
        pc, stretches, ledger = time.perf_counter, self.stretches, self
        engine, tuner = self.host.TeacherEngine, self.tuning.Tuner

        def patch(owner, name, make):
            self._saved.append((owner, name, owner.__dict__[name]))
            setattr(owner, name, make(owner.__dict__[name]))

        def fire(orig):
            def _fire(eng, activation):
                name = activation.rule._wrapped.__name__
                name = name if name in self.CYCLE else "generation, bookkeeping"
                t = pc()
                try:
                    return orig(eng, activation)
                finally:
                    stretches.append((t, pc(), name))
                    ledger._last = name
            return _fire

        def timed(label):
            def make(orig):
                def call(*args, **kw):
                    t = pc()
                    try:
                        return orig(*args, **kw)
                    finally:
                        stretches.append((t, pc(), label() if callable(label) else label))
                return call
            return make

        patch(engine, "_fire", fire)
        patch(engine, "get_activations", timed(lambda: "match after " + ledger._last))
        patch(tuner, "_record", timed("store the results (loop)"))
        patch(tuner, "_commit", timed("assert a Result (loop)"))
        patch(type(self.runner), "completed", timed("runner: waiting, hand-back"))
        start, arrived = type(self.runner)._start, type(self.runner)._arrived

        def _start(run, *args):
            out = start(run, *args)
            self.flight.append((pc(), 1))
            return out

        def _arrived(run, future):
            self.flight.append((pc(), -1))
            return arrived(run, future)

        self._saved += [(type(self.runner), "_start", start),
                        (type(self.runner), "_arrived", arrived)]
        type(self.runner)._start, type(self.runner)._arrived = _start, _arrived
        self.t0 = pc()
        return self

    def __exit__(self, *exc):
        self.t1 = time.perf_counter()
        for owner, name, orig in reversed(self._saved):
            setattr(owner, name, orig)

    def table(self, width: int, start: float, end: float) -> list[tuple[str, float, float]]:
        """(what the driver did, worker-seconds idle meanwhile, driver seconds), most idle
        first, over the run from ``start`` to ``end`` (perf_counter: the run's clock, up to
        its last result)."""
        import bisect

        flight = sorted(self.flight)
        times = [t for t, _ in flight]
        level, n = [], 0
        for _, d in flight:
            n += d
            level.append(n)

        def idle(a: float, b: float) -> float:
            i = bisect.bisect_right(times, a)
            n, t, tot = (level[i - 1] if i else 0), a, 0.0
            while i < len(times) and times[i] < b:
                tot += (width - n) * (times[i] - t)
                t, n = times[i], level[i]
                i += 1
            return tot + (width - n) * (b - t)

        lost: dict[str, list[float]] = {}
        t = start
        if flight and flight[0][0] > start:
            lost["setting up, to the first test"] = [idle(start, flight[0][0]),
                                                     flight[0][0] - start]
            t = flight[0][0]
        for a, b, label in sorted(self.stretches):
            a, b = max(a, t), min(b, end)
            if b <= a:
                continue
            if a > t:
                row = lost.setdefault("run loop, other", [0.0, 0.0])
                row[0] += idle(t, a)
                row[1] += a - t
            row = lost.setdefault(label, [0.0, 0.0])
            row[0] += idle(a, b)
            row[1] += b - a
            t = b
        return sorted(((k, v[0], v[1]) for k, v in lost.items()), key=lambda r: -r[1])


class PlanTimer:
    """The plan search at the presample's barrier (engine/run/planner.py): its wall and
    thread CPU seconds.  On entry the planning module's caches are emptied, so that
    every run pays what a fresh process pays: a run of the same budget and seed after
    another (50 ms tests, then 500 ms) would otherwise find its plan cached."""

    def __enter__(self):
        from engine.run import planner
        from engine.statistics import planning

        for f in vars(planning).values():
            if callable(getattr(f, "cache_clear", None)):  # the functools.lru_cache ones
                f.cache_clear()
        self.owner, self.orig = planner.StagePlanner, planner.StagePlanner._plan_after_presample
        self.wall = self.cpu = 0.0
        orig, timer = self.orig, self

        def timed(planner_, *args):
            w, c = time.perf_counter(), time.thread_time()
            try:
                return orig(planner_, *args)
            finally:
                timer.wall += time.perf_counter() - w
                timer.cpu += time.thread_time() - c

        self.owner._plan_after_presample = timed
        return self

    def __exit__(self, *exc):
        self.owner._plan_after_presample = self.orig


def _quantiles(xs) -> tuple[float, float]:
    """The median and the 90th percentile of ``xs`` (nan for none)."""
    xs = sorted(xs) or [float("nan")]
    return xs[len(xs) // 2], xs[min(len(xs) - 1, int(0.9 * len(xs)))]


def one_run(runner, evaluator, store, tests: int, width: int, seed: int,
            why: bool = False) -> dict:
    tuner = Tuner(TuneConfig(budget=tests, seed=seed, width=width), evaluator, store,
                  runner=runner)
    ledger = IdleLedger(runner) if why and isinstance(runner, ExecutorRunner) else None
    cpu0, main0 = time.process_time(), time.thread_time()
    with PlanTimer() as plan:
        if ledger is not None:
            with ledger:
                out = tuner.run()
        else:
            out = tuner.run()
    cpu, main = time.process_time() - cpu0, time.thread_time() - main0
    results = store.results(out.run)
    mean_t = statistics.fmean(r.seconds for r in results if not r.failure)
    gap50, gap90 = _quantiles(runner.gaps)
    # The run's wall time up to its last result, as the run's summary records it: the
    # runner's close after it (a pool's shutdown; a local cluster's, seconds long) is
    # not counted, as starting it is not.
    wall = (runner.makespan if isinstance(runner, VirtualRunner)
            else out.summary["wall_seconds"])
    return {
        "tests": out.tests, "wall": wall, "rate": out.tests / wall,
        "close": out.wall - out.summary["wall_seconds"],
        "ideal": runner.width / mean_t, "cpu_per_test": cpu / out.tests,
        # the engine's thread; the rest of the process is the runner's threads (for Dask:
        # the client's IO loop, and a LocalCluster's scheduler, which runs in this process)
        "main_per_test": main / out.tests,
        # of which the runner's submit() and completed() (waits excluded)
        "runner_per_test": getattr(runner, "cpu", float("nan")) / out.tests,
        # Dask: tests per graph sent and per gather (engine/runners/dask_batch.py)
        "bursts": getattr(getattr(getattr(runner, "backend", None), "executor", None),
                          "bursts", 0),
        "gathers": getattr(getattr(getattr(runner, "backend", None), "executor", None),
                           "gathers", 0),
        "events": getattr(getattr(getattr(runner, "backend", None), "executor", None),
                          "events", 0),
        "gap50": gap50, "gap90": gap90,
        "hops": list(getattr(runner, "hops", ())), "holds": list(getattr(runner, "holds", ())),
        "mean_test": mean_t,
        "legs": getattr(getattr(getattr(runner, "backend", None), "executor", None), "legs", None),
        "record": [(r.seq, r.cid, r.image) for r in results],
        "failures": sum(1 for r in results if r.failure), "selected": out.text,
        # the plan search at the presample's barrier, while every worker waits
        "plan_wall": plan.wall, "plan_cpu": plan.cpu,
        "why": None if ledger is None else ledger.table(
            runner.width, tuner.started, tuner.started + out.summary["wall_seconds"]),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", default="1,2,4,8,16,32,64")
    ap.add_argument("--times", default="50ms,500ms", help="mean test times, comma-separated")
    ap.add_argument("--runners", default="inline,threads,processes,dask")
    ap.add_argument("--per-worker", type=int, default=6, help="tests per worker in a run")
    ap.add_argument("--min-tests", type=int, default=60, help="fewest tests in a run")
    ap.add_argument("--spread", type=float, default=0.0,
                    help="relative spread of a test's time (0.2 = 20%%)")
    ap.add_argument("--width-factor", type=float, default=None,
                    help="width = factor x workers (tests decided ahead of results); default: "
                         "what `teacher tune` would use (engine/run/tuning.py default_width)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--why", action="store_true",
                    help="print where the workers' idle time went, by what the driver did")
    args = ap.parse_args(argv)
    counts = [int(x) for x in args.workers.split(",")]
    times = [parse_duration(x) for x in args.times.split(",")]
    runners = args.runners.split(",")
    space = stereo_space()
    # A LocalCluster of dozens of workers being born on a busy machine answers slowly.
    from engine.runners import executors

    executors.DASK_CONNECT_TIMEOUT = 60.0

    width_text = ("as teacher tune gives it" if args.width_factor is None
                  else f"{args.width_factor:g} x workers")
    print(f"scaling: sleeping tests (spread {args.spread:.0%}), analytic quality, seed "
          f"{args.seed}; a run = max({args.min_tests}, {args.per_worker} x workers) tests at "
          f"width {width_text}; {os.cpu_count()} cores; load average "
          f"before {os.getloadavg()[0]:.2f}; one run per configuration")
    rows: list[tuple[str, int, float, dict]] = []
    with tempfile.TemporaryDirectory() as tmp:
        store = Store.open(Path(tmp) / "scaling.db")
        for name in runners:
            for w in counts if name != "inline" else [1]:
                cluster = None
                if name == "dask-inproc":
                    from distributed import LocalCluster

                    cluster = LocalCluster(n_workers=w, threads_per_worker=1, processes=True,
                                           host="127.0.0.1", dashboard_address=None,
                                           silence_logs=50)
                elif name == "dask-sub":
                    from distributed.deploy.subprocess import SubprocessCluster

                    cluster = SubprocessCluster(n_workers=w, threads_per_worker=1,
                                                dashboard_address=None, silence_logs=50,
                                                worker_class="distributed.Worker")
                if cluster is not None:
                    from distributed import Client

                    with Client(cluster) as c:  # the run's width is the workers it finds
                        c.wait_for_workers(w, timeout=300)
                try:
                    for t in times:
                        ev = SleepingEvaluator(space, t, args.spread)
                        if name == "inline":
                            runner = InlineRunner(ev)
                        elif name == "virtual":
                            runner = VirtualRunner(ev, w)
                        elif name == "threads":
                            runner = ExecutorRunner(ThreadBackend(ev, w))
                        elif name == "processes":
                            runner = process_runner(ev, w)
                        elif name == "dask":
                            runner = dask_runner(ev, f"local:{w}")
                        elif name == "dask-defaults":
                            # local:N with Dask's own configuration, not dask_local.CONFIG
                            os.environ["TEACHER_DASK_DEFAULTS"] = "1"
                            try:
                                runner = dask_runner(ev, f"local:{w}")
                            finally:
                                del os.environ["TEACHER_DASK_DEFAULTS"]
                        elif name == "dask-pertest":
                            runner = dask_runner(ev, f"local:{w}", burst=False)
                        else:
                            runner = dask_runner(ev, cluster.scheduler_address,
                                                 burst=name != "dask-inproc")
                        tests = max(args.min_tests, args.per_worker * w)
                        width = (default_width(runner.width, getattr(runner, "ahead", 1), tests)
                                 if args.width_factor is None
                                 else max(1, round(args.width_factor * w)))
                        r = one_run(runner, ev, store, tests, width, args.seed, args.why)
                        rows.append((name, w, t, r))
                        print(f"  {name} {w} workers {t * 1e3:g} ms, width {width}: "
                              f"{r['rate']:.1f} tests/s, "
                              f"eff {r['rate'] / r['ideal']:.2f}, CPU/test "
                              f"{r['cpu_per_test'] * 1e3:.2f} ms (engine thread "
                              f"{r['main_per_test'] * 1e3:.2f}, of which runner "
                              f"{r['runner_per_test'] * 1e3:.2f}), plan search "
                              f"{r['plan_wall'] * 1e3:.0f} ms (CPU {r['plan_cpu'] * 1e3:.0f}), "
                              "driver got "
                              f"{r['cpu_per_test'] * r['rate']:.0%} of a core, close "
                              f"{r['close']:.1f} s"
                              + (f", {r['tests'] / r['bursts']:.1f} tests a burst, "
                                 f"{r['events']} results as events, {r['gathers']} "
                                 "gathers" if r["bursts"] else "") + ", load "
                              f"{os.getloadavg()[0]:.1f}", flush=True)
                finally:
                    if cluster is not None:
                        cluster.close()
        store.close()

    threads = {(w, t): r for n, w, t, r in rows if n == "threads"}
    print()
    print(f"{'runner':11} {'workers':>7} {'test':>6} {'tests':>5} {'tests/s':>8} {'ideal':>7} "
          f"{'eff':>5} {'CPU/test':>9} {'core':>5} {'gap p50 (p90)':>15} {'plan':>6} "
          f"{'same':>5}")
    for name, w, t, r in rows:
        ref = threads.get((w, t))
        same = "-" if ref is None or name == "threads" else str(r["record"] == ref["record"])
        print(f"{name:11} {w:7d} {t * 1e3:4g}ms {r['tests']:5d} {r['rate']:8.1f} "
              f"{r['ideal']:7.1f} {r['rate'] / r['ideal']:5.2f} "
              f"{r['cpu_per_test'] * 1e3:7.2f}ms {r['cpu_per_test'] * r['rate']:5.0%} "
              f"{r['gap50'] * 1e3:6.1f} ({r['gap90'] * 1e3:5.1f})ms "
              f"{r['plan_wall'] * 1e3:4.0f}ms {same:>5}")
    print()
    print("a test's time outside its evaluator: hop = submission to arrival, less the wall "
          "the worker measured (the way out, the queue, the way back); hold = arrival to "
          "hand-back (waiting for an earlier test, as results go back in test order); "
          "mean hop as a share of the mean test time")
    print(f"{'runner':11} {'workers':>7} {'test':>6} {'hop p50 (p90)':>17} {'hold p50 (p90)':>17} "
          f"{'hop/test':>8}")
    for name, w, t, r in rows:
        if not r["hops"]:
            continue
        (h50, h90), (k50, k90) = _quantiles(r["hops"]), _quantiles(r["holds"])
        share = statistics.fmean(r["hops"]) / r["mean_test"]
        print(f"{name:11} {w:7d} {t * 1e3:4g}ms {h50 * 1e3:7.1f} ({h90 * 1e3:6.1f})ms "
              f"{k50 * 1e3:7.1f} ({k90 * 1e3:6.1f})ms {share:8.1%}")
        if r["legs"] and r["legs"]["out"]:
            # Dask's hop by leg: in the driver's burst queue, out to the worker, back
            print(" " * 26 + "  ".join(
                f"{leg} {_quantiles(xs)[0] * 1e3:.1f} ({_quantiles(xs)[1] * 1e3:.1f})ms"
                for leg, xs in r["legs"].items()))
    print()
    print("driver saturation: workers = test time / driver CPU per test "
          "(median over the runner's configurations of that test time)")
    for name in runners:
        for t in times:
            costs = [r["cpu_per_test"] for n, _, tt, r in rows if n == name and tt == t]
            if costs:
                c = statistics.median(costs)
                print(f"  {name:11} {t * 1e3:5g} ms tests: {c * 1e3:6.2f} ms CPU per test -> "
                      f"saturates at about {t / c:6.0f} workers")
    print()
    print("driver CPU per test by thread: the engine's thread (rules, store, submitting) and "
          "the rest of the process (runner threads; for dask the client's IO loop, and for "
          "dask-inproc also the LocalCluster's scheduler)")
    for name in runners:
        mine = [r for n, _, _, r in rows if n == name]
        if mine:
            main = statistics.median(r["main_per_test"] for r in mine) * 1e3
            rest = statistics.median(r["cpu_per_test"] - r["main_per_test"] for r in mine) * 1e3
            own = statistics.median(r["runner_per_test"] for r in mine) * 1e3
            print(f"  {name:11} engine thread {main:6.2f} ms (runner calls {own:5.2f}), "
                  f"other threads {rest:6.2f} ms")
    if args.why:
        print()
        print("workers' idle time by what the driver did meanwhile (--why): share of all "
              "worker time, and the driver's seconds")
        for name, w, t, r in rows:
            if not r["why"]:
                continue
            total = w * r["wall"]
            idle = sum(x for _, x, _ in r["why"])
            print(f"  {name} {w} x {t * 1e3:g} ms: idle {idle / total:.1%} of worker time")
            for label, x, secs in r["why"]:
                if x / total >= 0.001:
                    print(f"    {label:34} {x / total:6.1%}   driver {secs:6.2f} s")
    fails = sum(r["failures"] for *_, r in rows)
    print(f"failed tests in all runs: {fails}; load average after {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
