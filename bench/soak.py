"""Soak: a long run with the fast analytic evaluator; does anything grow?

Runs one seeded tuning run of --tests subtests (default 20,000) with
engine/analytic.AnalyticEvaluator, in process, and prints, for the first and
the last chunk of tests: working-memory size, resident memory, and the
engine's own time per test (decision + bookkeeping; the analytic evaluator
costs microseconds), plus the store's size on disk.  The engine time of the
last chunk is printed as a ratio to the first one, measured in the same
process.

    python bench/soak.py --tests 20000
    python bench/soak.py --tests 20000 --workers 2   # tests in 2 worker processes

With ``--workers`` the tests run in a process pool and the engine's measure
is the driver's CPU time per test (its wall time includes waiting for the
workers); resident memory is the driver's.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from engine.algorithms.analytic import AnalyticEvaluator  # noqa: E402
from engine.algorithms.registry import stereo_space  # noqa: E402
from engine.run.tuning import TuneConfig, Tuner  # noqa: E402
from knowledge_base.store import Store  # noqa: E402


def rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        pages = int(fh.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tests", type=int, default=20_000)
    ap.add_argument("--chunk", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=0,
                    help="test in N worker processes (default 0: in process)")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="teacher-soak-"))
    store = Store.open(tmp / "soak.db")
    ev = AnalyticEvaluator(stereo_space(), n_images=200)
    chunks: list[dict] = []
    state = {"t": time.perf_counter(), "cpu": time.process_time()}
    tuner: Tuner

    def on_event(kind: str, data: dict) -> None:
        if kind != "result" or data["seq"] % args.chunk:
            return
        now, cpu = time.perf_counter(), time.process_time()
        eng = tuner.engine
        chunks.append({
            "tests": data["seq"], "ms_per_test": 1e3 * (now - state["t"]) / args.chunk,
            "cpu_ms_per_test": 1e3 * (cpu - state["cpu"]) / args.chunk,
            "wm": len(eng.facts), "candidates": len(eng.candidates()),
            "alive": len(eng.candidates(alive=True)), "rss": rss_mb(),
        })
        state["t"], state["cpu"] = now, cpu
        print(f"  {data['seq']:>6} tests  {chunks[-1]['ms_per_test']:6.2f} ms/test "
              f"({chunks[-1]['cpu_ms_per_test']:5.2f} CPU)  "
              f"WM {chunks[-1]['wm']:>5} facts  {chunks[-1]['candidates']:>5} candidates "
              f"({chunks[-1]['alive']} alive)  RSS {chunks[-1]['rss']:.0f} MB", flush=True)

    runner = None
    if args.workers:
        from engine.executors import process_runner

        runner = process_runner(ev, args.workers)
    tuner = Tuner(TuneConfig(budget=args.tests, seed=args.seed), ev, store, on_event=on_event,
                  runner=runner)
    t0 = time.perf_counter()
    out = tuner.run()
    wall = time.perf_counter() - t0
    store.close()
    size = sum(p.stat().st_size for p in tmp.iterdir()) / 2**20
    first, last = chunks[0], chunks[-1]
    where = f"{args.workers} worker processes" if args.workers else "in process"
    print(f"\nsoak: one seeded run of {out.tests} tests, analytic evaluator, {where}; "
          f"chunks of {args.chunk} tests, first vs last measured in the same process")
    print(f"  wall {wall:.1f}s, {out.summary['firings']} firings, "
          f"{out.summary['candidates']} candidates")
    for name, key, unit in (("wall time per test", "ms_per_test", "ms"),
                            ("driver CPU per test", "cpu_ms_per_test", "ms"),
                            ("working memory", "wm", "facts"),
                            ("candidates in memory", "candidates", ""),
                            ("resident memory", "rss", "MB")):
        ratio = last[key] / first[key] if first[key] else float("nan")
        print(f"  {name:<22} first {first[key]:>9.2f} {unit:<5} last {last[key]:>9.2f} "
              f"{unit:<5} ratio {ratio:.2f}")
    print(f"  store on disk {size:.1f} MB ({tmp})")
    print(f"  max RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
