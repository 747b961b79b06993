"""Benchmark: what deciding K tests ahead of their results costs in answer quality.

    nice /work/venv/bin/python bench/width.py [--widths 1,8,32,64] [--budgets 200]
        [--seeds 10] [--noise 0.15]

The analytic problem (engine/algorithms/analytic.py: a known quality landscape over
table 5.1's space, per-tile difficulty and per-test noise), tuned in process
with the same seed and budget at each width.  Width K means the rules decide K
tests before any of their results are back, as they do with K workers; the
tests run in this process and come back in test order, so a run is exactly the
run K workers would make.  For each run: the true quality of the selected
candidate (the landscape's value, no noise).  Regret of width K = true quality
at width 1 minus true quality at width K, paired over seeds (same seed, same
images order): mean with a 95% t interval, and how many seeds were worse,
equal or better.  Also: candidates generated, the largest share of the
in-flight tests one candidate held at a decision (does guidance spread
parallel decisions?), and the width as a share of the smallest stage budget.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from engine.algorithms.analytic import AnalyticEvaluator  # noqa: E402
from engine.algorithms.registry import stereo_space  # noqa: E402
from engine.run.tuning import TuneConfig, Tuner  # noqa: E402
from engine.runners.executors import InlineRunner  # noqa: E402
from knowledge_base.store import Store  # noqa: E402

# two-sided 95% Student t quantiles by degrees of freedom
_T95 = {1: 12.71, 2: 4.30, 3: 3.18, 4: 2.78, 5: 2.57, 6: 2.45, 7: 2.36, 8: 2.31, 9: 2.26,
        10: 2.23, 12: 2.18, 15: 2.13, 20: 2.09, 30: 2.04}


def t95(df: int) -> float:
    keys = [k for k in sorted(_T95) if k <= df]
    return _T95[keys[-1]] if keys else float("nan")


def interval(xs: list[float]) -> tuple[float, float]:
    m = statistics.fmean(xs)
    if len(xs) < 2:
        return m, float("nan")
    return m, t95(len(xs) - 1) * statistics.stdev(xs) / math.sqrt(len(xs))


class Watching(InlineRunner):
    """The inline runner, noting how many in-flight tests one candidate holds."""

    def __init__(self, evaluator):
        super().__init__(evaluator)
        self.held = 0  # most in-flight tests of one candidate at once
        self.live: dict[int, int] = {}

    def submit(self, *, cid, params, image, seq):
        self.live[seq] = cid
        per = {}
        for c in self.live.values():
            per[c] = per.get(c, 0) + 1
        self.held = max(self.held, max(per.values()))
        super().submit(cid=cid, params=params, image=image, seq=seq)

    def completed(self, *, wait, timeout=None):
        out = super().completed(wait=wait, timeout=timeout)
        for f in out:
            self.live.pop(f.seq, None)
        return out


def one(ev, store, budget, seed, width) -> dict:
    runner = Watching(ev)
    tuner = Tuner(TuneConfig(budget=budget, seed=seed, width=width), ev, store, runner=runner)
    out = tuner.run()
    params = ev.space.parse(out.text)
    stages = [p["tests"] for p in out.summary["plan"] if p["guidance"] != "round-robin"] or [0]
    return {"true": ev.true_quality(params), "text": out.text,
            "candidates": out.summary["candidates"], "held": runner.held,
            "min_stage": min(stages)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--widths", default="1,8,32,64")
    ap.add_argument("--budgets", default="200")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--noise", type=float, default=0.15)
    args = ap.parse_args(argv)
    widths = [int(x) for x in args.widths.split(",")]
    if widths[0] != 1:
        widths = [1, *widths]
    budgets = [int(x) for x in args.budgets.split(",")]
    ev = AnalyticEvaluator(stereo_space(), noise=args.noise)
    best = max(ev.channel_bonus)
    print(f"width: analytic problem ({len(ev.images())} tiles, noise {args.noise:.0%}), "
          f"in process, seeds 0..{args.seeds - 1}, budgets {budgets}; regret = true quality "
          f"at width 1 - at width K, paired by seed (landscape optimum {best:.4f})")
    t0 = time.perf_counter()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        store = Store.open(Path(tmp) / "width.db")
        for budget in budgets:
            runs = {w: [one(ev, store, budget, s, w) for s in range(args.seeds)] for w in widths}
            rows.append((budget, runs))
        store.close()
    print(f"{'budget':>6} {'width':>5} {'true q':>7} {'regret (95% CI)':>20} "
          f"{'rel':>6} {'worse/eq/better':>15} {'cands':>6} {'held':>5} {'K/stage':>8}")
    for budget, runs in rows:
        base = [r["true"] for r in runs[1]]
        for w in widths:
            q = [r["true"] for r in runs[w]]
            d = [b - x for b, x in zip(base, q)]
            m, h = interval(d)
            worse = sum(1 for x in d if x > 1e-12)
            better = sum(1 for x in d if x < -1e-12)
            share = w / max(1, min(r["min_stage"] for r in runs[w]))
            print(f"{budget:6d} {w:5d} {statistics.fmean(q):7.4f} "
                  f"{m:+9.4f} ± {h:8.4f} {m / statistics.fmean(base):+6.1%} "
                  f"{worse:>5}/{len(d) - worse - better}/{better:<5} "
                  f"{statistics.fmean(r['candidates'] for r in runs[w]):6.1f} "
                  f"{max(r['held'] for r in runs[w]):5d} {share:8.2f}")
    print("held = most in-flight tests one candidate held at once (max over seeds); K/stage "
          "= width / smallest planned budget of a stage whose guidance reads results; "
          f"{time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
