"""Benchmark: the same seeded tuning run on 1 and 2 local workers and a 2-worker Dask cluster.

    /work/venv/bin/python bench/scaling.py [--budget 200] [--repeats 2] [--seed 0]
        [--workers 1,2] [--dask 2] [--unordered]

The stereo evaluator on the built-in motorcycle database, with the objective's
deterministic work time (``--time work``), so that every configuration makes
the same decisions and selects the same candidate (the charged CPU time of a
test would differ from run to run and steer the search).  For each
configuration: tests per second of the run (the Tuner's wall clock; starting
the pool or cluster is not counted), the ratio to 1 worker, the driver's own
CPU share (``time.process_time`` of this process over the wall time: the
engine's reasoning, the store and the result hand-back), the summed wall time
of tests per second of run (how busy the workers were), and whether the tests
and the selected candidate equal those of 1 worker.  The best of ``--repeats``
runs is reported, with every run's rate beside it.  Not a test: numbers depend
on the machine and its other load, which is printed.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from engine.algorithms.stereo import StereoEvaluator
from engine.run.tuning import TuneConfig, Tuner
from engine.runners.executors import dask_runner, process_runner
from knowledge_base.store import Store
from stereo import Objective


def one_run(make_runner, evaluator, store, budget: int, seed: int,
            width: int | None = None) -> dict:
    runner = make_runner()
    tuner = Tuner(TuneConfig(budget=budget, seed=seed, width=width), evaluator, store,
                  runner=runner)
    cpu0, t0 = time.process_time(), time.perf_counter()
    out = tuner.run()
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    tests = [(r.seq, r.cid, r.image) for r in store.results(out.run)]
    return {"rate": out.tests / wall, "wall": wall, "driver": cpu / wall,
            "busy": out.summary["evaluation_seconds"] / wall, "tests": tests,
            "selected": out.text, "failures": sum(1 for r in store.results(out.run)
                                                   if r.failure)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", default="1,2", help="local pool sizes, comma-separated")
    ap.add_argument("--dask", type=int, default=2, help="LocalCluster workers (0: skip)")
    ap.add_argument("--width", type=int, default=None,
                    help="pin the tests decided ahead of results for every configuration "
                         "(default: each runner's own number of workers)")
    ap.add_argument("--unordered", action="store_true",
                    help="also run the largest pool with results handed back as they come")
    args = ap.parse_args(argv)

    evaluator = StereoEvaluator(None, Objective(time="work"))
    images = len(evaluator.images())
    configs = [(f"{w} local worker{'s' if w > 1 else ''}",
                lambda w=w: process_runner(evaluator, w)) for w in
               (int(x) for x in args.workers.split(","))]
    if args.unordered:
        w = max(int(x) for x in args.workers.split(","))
        configs.append((f"{w} local workers, unordered",
                        lambda: process_runner(evaluator, w, ordered=False)))
    if args.dask:
        cluster_runner = None

        def make_dask():
            nonlocal cluster_runner
            cluster_runner = dask_runner(evaluator, f"local:{args.dask}")
            return cluster_runner
        configs.append((f"Dask LocalCluster, {args.dask} workers", make_dask))

    print(f"scaling: budget {args.budget} tests, seed {args.seed}, stereo evaluator on the "
          f"built-in database ({images} tiles), objective time = work; "
          f"{os.cpu_count()} cores; load average before {os.getloadavg()[0]:.2f}; "
          f"best of {args.repeats} runs each")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        store = Store.open(Path(tmp) / "scaling.db")
        for name, make in configs:
            runs = [one_run(make, evaluator, store, args.budget, args.seed, args.width)
                    for _ in range(args.repeats)]
            rows.append((name, max(runs, key=lambda r: r["rate"]), runs))
        store.close()
    base = rows[0][1]
    print(f"{'configuration':34} {'tests/s':>8} {'×1':>6} {'driver CPU':>10} "
          f"{'busy':>6} {'same tests':>10} {'same pick':>9}  runs (tests/s)")
    for name, best, runs in rows:
        print(f"{name:34} {best['rate']:8.2f} {best['rate'] / base['rate']:6.2f} "
              f"{best['driver']:10.0%} {best['busy']:6.2f} "
              f"{best['tests'] == base['tests']!s:>10} "
              f"{best['selected'] == base['selected']!s:>9}  "
              + ", ".join(f"{r['rate']:.2f}" for r in runs))
    print(f"selected by 1 worker: {base['selected']}; failures per run: "
          + ", ".join(str(best["failures"]) for _, best, _ in rows))
    print(f"load average after {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
