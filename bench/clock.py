"""Benchmark: which clock repeats on a loaded machine, and does the default one mean seconds?

    nice /work/venv/bin/python bench/clock.py [--burners 2] [--calls 5] [--tiles 15]
        [--candidate seed5]
    nice /work/venv/bin/python bench/clock.py --fit     # refit the work model's weights

With ``--burners`` CPU-burning processes beside it (pure Python loops), the
same candidate is scored on the same tiles of the built-in database ``--calls``
times under each clock, exactly as ``teacher evaluate`` scores it (Eq 5.1-5.3,
t0 = 15 ms, q = 200/s), and the relative standard deviation of the objective
over the calls is printed:

* cpu      process CPU time of one match (the old default);
* thread   thread CPU time of one match after an untimed warm-up match;
* min3     the least thread CPU time of 3 matches;
* work     the deterministic work count x this machine's calibration
           (the default clock, stereo/clock.py).

The cost column is the CPU spent per test relative to one match.  Then, per
seed of table 6.1, the work clock's charged time is compared with the least
thread CPU time of 5 matches on the same tiles, measured now: the ratio says
how far a charged second is from a second of this machine under this load.
Exit status 1 if the default clock's spread exceeds 2% -- the issue 14 bar.

``--fit`` (no burners) instead measures the least thread CPU time of 5 matches
for 11 candidates (1-5 channels) on 8 built-in tiles and fits the WORK_PER_*
weights of stereo/matching.py to it (non-negative least squares on relative
error), printing the current model's and the fitted model's errors.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import statistics
import sys
import time
from pathlib import Path

import cv2

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from stereo import Database, Objective, match_pair  # noqa: E402
from stereo.clock import machine_calibration  # noqa: E402
from stereo.parameters import SEEDS  # noqa: E402


def _burn(stop) -> None:
    x = 0
    while not stop.is_set():
        for i in range(100_000):
            x += i * i


def _channels(text: str):
    text = SEEDS.get(text, text)
    return [tuple(float(v) for v in ch.split("-")) for ch in text.split("/")]


def score_once(views, channels, clock: str, objective: Objective) -> tuple[float, float]:
    """(objective over the tiles, CPU seconds spent) under ``clock``."""
    qs = []
    spent0 = time.thread_time()
    for v in views:
        def run(v=v):
            return match_pair(v.left, v.right, channels=channels, search=v.search,
                              roi=v.tile.roi)
        if clock == "cpu":
            c = time.process_time()
            r = run()
            t = time.process_time() - c
        elif clock == "thread":
            run()
            c = time.thread_time()
            r = run()
            t = time.thread_time() - c
        elif clock == "min3":
            t = float("inf")
            for _ in range(3):
                c = time.thread_time()
                r = run()
                t = min(t, time.thread_time() - c)
        else:
            r = run()
            t = r.work * objective.scale
        qs.append(objective.score(r, v.gt_tile, t, key=v.tile.id).quality)
    return statistics.fmean(qs), time.thread_time() - spent0


FIT_CANDIDATES = (*SEEDS.values(), "0.5-1.0-2.0", "3.5-4.0-9.0/0.8-0.5-3.0",
                  "1.2-10.0-30.0/0.3-2.0-5.0",
                  "2.0-3.0-8.0/1.0-3.0-8.0/0.6-3.0-8.0/0.4-3.0-8.0/0.3-3.0-8.0")


def fit() -> int:
    import numpy as np
    from scipy.optimize import nnls

    from stereo import matching

    db = Database.open(None, limit=8)
    views = [db.views(t) for t in db.ids()]
    rows, cpu, work = [], [], []
    for text in FIT_CANDIDATES:
        ch = _channels(text)
        for v in views:
            best = float("inf")
            for _ in range(5):
                c = time.thread_time()
                r = match_pair(v.left, v.right, channels=ch, search=v.search, roi=v.tile.roi)
                best = min(best, time.thread_time() - c)
            h, w = v.left.shape
            rows.append([2 * h * w * len(r.channels),
                         sum(c.edgels + c.right_edgels for c in r.channels),
                         sum(c.pairs for c in r.channels)])
            cpu.append(best)
            work.append(r.work)
    x, y, now = np.array(rows, float), np.array(cpu), np.array(work)
    scale = y.sum() / now.sum()
    err = np.abs(now * scale / y - 1)
    print(f"{len(y)} samples; current weights {matching.WORK_PER_PIXEL:.3g} /px, "
          f"{matching.WORK_PER_EDGEL:.3g} /edgel, {matching.WORK_PER_PAIR:.3g} /pair: "
          f"scale {scale:.3f}, |error| median {100 * np.median(err):.1f}% max {100 * err.max():.1f}%")
    coef, _ = nnls(x / y[:, None], np.ones(len(y)))
    err = np.abs(x @ coef / y - 1)
    print(f"fitted weights {coef[0]:.3g} /px, {coef[1]:.3g} /edgel, {coef[2]:.3g} /pair: "
          f"|error| median {100 * np.median(err):.1f}% max {100 * err.max():.1f}%")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--burners", type=int, default=2)
    ap.add_argument("--calls", type=int, default=5)
    ap.add_argument("--tiles", type=int, default=15)
    ap.add_argument("--candidate", default="seed5")
    ap.add_argument("--fit", action="store_true")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    if args.fit:
        return fit()
    cal = machine_calibration()
    objective = Objective(scale=cal.scale)
    db = Database.open(None, limit=args.tiles)
    views = [db.views(t) for t in db.ids()]
    channels = _channels(args.candidate)
    stop = mp.Event()
    burners = [mp.Process(target=_burn, args=(stop,), daemon=True) for _ in range(args.burners)]
    for p in burners:
        p.start()
    try:
        time.sleep(0.5)
        score_once(views, channels, "work", objective)  # warm up numpy and OpenCV
        print(f"{args.candidate} on {len(views)} built-in tiles, {args.calls} calls per clock, "
              f"{args.burners} CPU-burning processes beside; t0 15 ms, q 200/s")
        print(f"work clock: {cal.describe()}")
        print(f"{'clock':<8}{'O per call':<50}{'rel sd':>8}{'cost':>6}")
        spreads = {}
        base_cost = None
        for clock in ("work", "cpu", "thread", "min3"):
            got = [score_once(views, channels, clock, objective) for _ in range(args.calls)]
            os_ = [g[0] for g in got]
            cost = statistics.fmean(g[1] for g in got)
            base_cost = base_cost or cost
            spread = statistics.stdev(os_) / statistics.fmean(os_) if len(os_) > 1 else 0.0
            spreads[clock] = spread
            print(f"{clock:<8}{' '.join(f'{o:.4f}' for o in os_):<50}"
                  f"{100 * spread:>7.2f}%{cost / base_cost:>6.1f}")
        print()
        print("charged work time vs least thread CPU time of 5 matches, now (same tiles):")
        print(f"{'candidate':<10}{'channels':>9}{'work ms/tile':>13}{'cpu ms/tile':>12}"
              f"{'ratio':>7}")
        for name in SEEDS:
            ch = _channels(name)
            work = cpu = 0.0
            for v in views:
                best = float("inf")
                for _ in range(5):
                    c = time.thread_time()
                    r = match_pair(v.left, v.right, channels=ch, search=v.search,
                                   roi=v.tile.roi)
                    best = min(best, time.thread_time() - c)
                work += r.work * cal.scale
                cpu += best
            n = len(views)
            print(f"{name:<10}{len(ch):>9}{1e3 * work / n:>13.2f}{1e3 * cpu / n:>12.2f}"
                  f"{work / cpu:>7.2f}")
    finally:
        stop.set()
        for p in burners:
            p.join(timeout=5)
    ok = spreads["work"] <= 0.02
    print(f"\ndefault clock (work) spread {100 * spreads['work']:.2f}% "
          f"{'<=' if ok else '>'} 2%: {'pass' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
