"""Engine overhead: what the rules, the matcher of facts and the store cost per test.

For each evaluator and each budget, one seeded `teacher tune` run in process
(``--workers 0``), then, side by side in the same process, an evaluation-only
run: a fresh evaluator of the same kind evaluates exactly the (candidate,
image) pairs the tuner asked for, in the same order, with no engine.  CPU time
of this process (``time.process_time``), never wall time, so that the other
processes on a loaded machine do not enter the numbers:

* engine ms/test: the run's CPU minus the CPU spent inside ``evaluate``, per
  test (rules, Rete matching, guidance, planning, the store);
* last ms/test: the same over the run's last tenth of tests (is it flat?);
* share: engine CPU / run CPU;
* efficiency: tuner tests/s / evaluation-only tests/s (= evaluation-only CPU /
  run CPU); 1.0 would be an engine that costs nothing;
* firings, match passes and fact changes (declared + retracted facts handed
  to the Rete network) per test; growth of resident memory per 1,000 tests.

Evaluators: ``zero``, the analytic evaluator (engine/analytic.py: a known
landscape, microseconds per test, 60 images), and ``matcher``, the built-in
edgel matcher on the built-in database with the deterministic work clock
(as ``teacher tune --workers 0 --time work``).  Each row is the median of
``--repeats`` runs (seeds 0, 1, ...).

    nice python bench/engine.py                      # 200 and 2,000 tests
    nice python bench/engine.py --big                # and 20,000 (zero-cost only)
    nice python bench/engine.py --evaluators zero --tests 200,2000,20000
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from engine.algorithms.analytic import AnalyticEvaluator  # noqa: E402
from engine.algorithms.registry import stereo_space  # noqa: E402
from engine.algorithms.stereo import StereoEvaluator  # noqa: E402
from engine.run.tuning import TuneConfig, Tuner  # noqa: E402
from knowledge_base.store import Store  # noqa: E402
from stereo import Objective  # noqa: E402


def rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        pages = int(fh.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


class Timed:
    """An evaluator that adds up the CPU spent inside ``evaluate`` and logs its calls."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.cpu = 0.0
        self.calls: list = []

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def evaluate(self, params, image):
        t0 = time.process_time()
        try:
            return self.inner.evaluate(params, image)
        finally:
            self.cpu += time.process_time() - t0
            self.calls.append((params, image))


def make_evaluator(kind: str):
    if kind == "zero":
        return AnalyticEvaluator(stereo_space(), n_images=60)
    if kind == "matcher":
        ev = StereoEvaluator(None, Objective(time="work"))
        ev.images()
        return ev
    raise SystemExit(f"--evaluators: unknown evaluator {kind!r}; give zero or matcher")


def one_run(kind: str, tests: int, seed: int) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="teacher-bench-engine-"))
    store = Store.open(tmp / "bench.db")
    ev = Timed(make_evaluator(kind))
    if kind == "matcher":
        # Warm the database and the matcher's imports outside the measurement, as the
        # evaluation-only run below is warmed too.
        ev.inner.evaluate(stereo_space().parse("seed5"), ev.inner.images()[0])
    tuner = Tuner(TuneConfig(budget=tests, seed=seed, workers=0), ev, store)
    counts = {"passes": 0, "changes": 0}
    cls = tuner.cls
    base = cls.get_activations

    def counted(self):
        # FactList.changes hands over (and forgets) what changed since the last pass;
        # peek at the lists it is about to hand over.
        counts["passes"] += 1
        counts["changes"] += len(self.facts.added) + len(self.facts.removed)
        return base(self)

    cls.get_activations = counted
    mark = max(1, tests // 10)
    state: dict = {}

    def on_event(kind_: str, data: dict) -> None:
        if kind_ == "start":
            state["rss0"] = rss_mb()
        if kind_ == "result" and data["seq"] == tests - mark:
            state["late"] = (time.process_time(), ev.cpu, data["seq"])

    tuner.on_event = on_event
    cpu0 = time.process_time()
    try:
        out = tuner.run()
    finally:
        cls.get_activations = base
    cpu = time.process_time() - cpu0
    rss1 = rss_mb()
    store.close()
    n = out.tests
    engine_cpu = cpu - ev.cpu
    late = float("nan")
    if "late" in state:
        c, e, seq = state["late"]
        late = ((time.process_time() - c) - (ev.cpu - e)) / max(1, n - seq)
    # Evaluation only: a fresh evaluator, the same pairs in the same order.
    fresh = make_evaluator(kind)
    if kind == "matcher":
        fresh.evaluate(stereo_space().parse("seed5"), fresh.images()[0])
    e0 = time.process_time()
    for params, image in ev.calls:
        fresh.evaluate(params, image)
    eval_only = time.process_time() - e0
    return {
        "tests": n, "cpu": cpu, "engine_ms": 1e3 * engine_cpu / n, "late_ms": 1e3 * late,
        "share": engine_cpu / cpu, "efficiency": eval_only / cpu,
        "firings": out.summary["firings"] / n, "passes": counts["passes"] / n,
        "changes": counts["changes"] / n,
        "rss_per_1000": 1000 * (rss1 - state.get("rss0", rss1)) / n,
        "eval_ms": 1e3 * ev.cpu / n, "eval_only_ms": 1e3 * eval_only / n,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tests", default=None,
                    help="budgets, comma-separated (default 200,2000; --big adds 20000)")
    ap.add_argument("--big", action="store_true", help="also 20,000 tests (zero-cost only)")
    ap.add_argument("--evaluators", default="zero,matcher")
    ap.add_argument("--matcher-tests", default="200",
                    help="budgets for the matcher (default 200: the acceptance run)")
    ap.add_argument("--repeats", type=int, default=1)
    args = ap.parse_args(argv)
    budgets = [int(x) for x in (args.tests or "200,2000").split(",")]
    if args.big and 20000 not in budgets:
        budgets.append(20000)
    rows = []
    print(f"engine overhead: one in-process run per row and repeat (seeds 0..{args.repeats - 1}), "
          f"median of {args.repeats}; CPU time of this process; evaluation-only run of the same "
          "pairs side by side, fresh evaluator", flush=True)
    header = (f"{'evaluator':<9} {'tests':>6} {'engine ms/test':>14} {'last 10%':>8} "
              f"{'share':>6} {'effic.':>6} {'eval ms':>7} {'firings':>7} {'passes':>6} "
              f"{'changes':>7} {'MB/1k':>6}")
    print(header)
    for kind in args.evaluators.split(","):
        mine = budgets if kind == "zero" else [int(x) for x in args.matcher_tests.split(",")]
        for tests in mine:
            runs = [one_run(kind, tests, seed) for seed in range(args.repeats)]

            def med(key: str, runs=runs) -> float:
                return statistics.median(r[key] for r in runs)

            row = {k: med(k) for k in runs[0]}
            rows.append((kind, row))
            print(f"{kind:<9} {row['tests']:>6.0f} {row['engine_ms']:>14.2f} "
                  f"{row['late_ms']:>8.2f} {row['share']:>6.1%} {row['efficiency']:>6.3f} "
                  f"{row['eval_ms']:>7.2f} {row['firings']:>7.2f} {row['passes']:>6.2f} "
                  f"{row['changes']:>7.2f} {row['rss_per_1000']:>6.2f}", flush=True)
    zero = {int(r["tests"]): r for k, r in rows if k == "zero"}
    if 2000 in zero and 20000 in zero:
        print(f"zero-cost engine ms/test, 20,000 vs 2,000 tests: "
              f"{zero[20000]['engine_ms'] / zero[2000]['engine_ms']:.2f}× "
              f"(last tenth of 20,000: {zero[20000]['late_ms']:.2f} ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
