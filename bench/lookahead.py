"""The minimum-risk look-ahead over the contenders against over the whole pool.

    nice /work/venv/bin/python bench/lookahead.py --budgets 5000,10000 --seeds 10 --workers 2
    nice /work/venv/bin/python bench/lookahead.py --budgets 2000 --seeds 3 --contenders 64,128

The analytic problem (engine/algorithms/analytic.py: a known quality landscape over
table 5.1's space, 60 tiles with their own difficulty, 15% per-test noise; the
evaluator knows the landscape's optimum) is tuned in process with ``--workers 0``,
once per seed for each arm:

    all        Eq 4.19 over every alive candidate (``MinimumRisk.contenders = None``)
    top K      the look-ahead over the K candidates with the highest upper bounds, the
               others' c.d.f. taken as 1 (``MinimumRisk.contenders = K``; 128 is the default)

The last stage's pool grows with the budget (about 28 candidates at 2,000 tests, 290
at 5,000, 1,800 at 20,000), so the arms differ only where it is larger than K.  Per
run: regret = the landscape's optimum minus the true quality (no noise) of the
selected candidate, and the CPU time of the run's minimum-risk decisions per test.
Differences against ``all`` are paired by seed (the seed fixes the image order and
the rules' random draws): mean with its 95% t interval, and how many seeds were
better / equal / worse.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench._problem import mean_ci  # noqa: E402


def run(args: tuple[int | None, int, int]) -> dict:
    """One seeded run with ``MinimumRisk.contenders = k``: its regret and decision CPU."""
    from engine.algorithms.analytic import AnalyticEvaluator
    from engine.algorithms.registry import stereo_space
    from engine.run.tuning import TuneConfig, Tuner
    from engine.statistics.guidance import MinimumRisk
    from knowledge_base.store import Store

    k, budget, seed = args
    ev = AnalyticEvaluator(stereo_space(), n_images=60)
    best = max(ev.channel_bonus)
    saved = MinimumRisk.contenders
    inner = MinimumRisk._look_ahead
    spent = {"cpu": 0.0, "calls": 0, "pool": 0}

    def timed(self, n, mean, var):
        t0 = time.thread_time()
        try:
            return inner(self, n, mean, var)
        finally:
            spent["cpu"] += time.thread_time() - t0
            spent["calls"] += 1
            spent["pool"] = max(spent["pool"], n.shape[-1])

    MinimumRisk.contenders = k
    MinimumRisk._look_ahead = timed
    try:
        with tempfile.TemporaryDirectory(prefix="teacher-lookahead-") as tmp:
            store = Store.open(Path(tmp) / "run.db")
            t0 = time.process_time()
            out = Tuner(TuneConfig(budget=budget, seed=seed, workers=0), ev, store).run()
            cpu = time.process_time() - t0
            store.close()
    finally:
        MinimumRisk.contenders = saved
        MinimumRisk._look_ahead = inner
    true = ev.true_quality(ev.space.parse(out.text))
    return {"k": k, "budget": budget, "seed": seed, "text": out.text, "regret": best - true,
            "decide_ms": 1e3 * spent["cpu"] / max(out.tests, 1), "decisions": spent["calls"],
            "pool": spent["pool"], "cpu_ms": 1e3 * cpu / max(out.tests, 1)}


def _label(k: int | None) -> str:
    return "all" if k is None else f"top {k}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budgets", default="5000", help="comma-separated test budgets")
    ap.add_argument("--seeds", type=int, default=10, help="seeds 0..S-1 (default 10)")
    ap.add_argument("--contenders", default="128",
                    help="values of K against all (default 128; '' for all alone)")
    ap.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    ap.add_argument("--log", default=None, metavar="FILE",
                    help="append each run (arm, budget, seed, answer, regret) to FILE as a "
                         "JSON line as it finishes")
    args = ap.parse_args(argv)
    budgets = [int(x) for x in args.budgets.split(",")]
    ks: list[int | None] = [None, *(int(x) for x in args.contenders.split(",") if x)]
    jobs = [(k, b, s) for b in budgets for s in range(args.seeds) for k in ks]
    print(f"lookahead: analytic problem (60 tiles, 15% noise), --workers 0 runs in "
          f"{args.workers} processes, seeds 0..{args.seeds - 1}; regret = optimum - true "
          "quality of the answer; Δ = regret of the arm - regret of all, paired by seed",
          flush=True)
    t0 = time.perf_counter()
    rows = []
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        for r in pool.map(run, jobs):
            rows.append(r)
            print(f"  {_label(r['k'])} {r['budget']} seed {r['seed']}: regret "
                  f"{r['regret']:.4f} {r['text']}", flush=True)
            if args.log:
                with open(args.log, "a") as fh:
                    fh.write(json.dumps(r) + "\n")
    print(f"{'budget':>6} {'arm':>8} {'pool':>5} {'regret (95% CI)':>20} "
          f"{'Δ all (95% CI)':>22} {'+/=/-':>8} {'decide ms/test':>14} {'run ms/test':>11}")
    for b in budgets:
        base = {r["seed"]: r["regret"] for r in rows if r["budget"] == b and r["k"] is None}
        for k in ks:
            mine = [r for r in rows if r["budget"] == b and r["k"] == k]
            m, h = mean_ci([r["regret"] for r in mine])
            line = (f"{b:>6} {_label(k):>8} {max(r['pool'] for r in mine):>5} "
                    f"{m:>9.4f} ± {h:<8.4f}")
            if k is None:
                line += f" {'':>22} {'':>8}"
            else:
                d = [r["regret"] - base[r["seed"]] for r in mine]
                dm, dh = mean_ci(d)
                better = sum(x < -1e-12 for x in d)
                worse = sum(x > 1e-12 for x in d)
                line += (f" {dm:>+10.4f} ± {dh:<9.4f} "
                         f"{better:>2}/{len(d) - better - worse}/{worse:<2}")
            line += (f" {statistics.fmean(r['decide_ms'] for r in mine):>14.3f}"
                     f" {statistics.fmean(r['cpu_ms'] for r in mine):>11.2f}")
            print(line)
    print("+/=/- = seeds where the arm's answer is better / equal / worse than all's; "
          "pool = the largest pool a minimum-risk decision saw; decide = thread CPU of "
          f"those decisions; {time.perf_counter() - t0:.0f} s")
    for r in rows:
        if math.isnan(r["regret"]):
            raise SystemExit("a run selected nothing")
    return 0


if __name__ == "__main__":
    sys.exit(main())
