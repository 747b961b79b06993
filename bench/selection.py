"""Selection quality benchmark: strategies against the upper bound (thesis fig 4.6), and peers.

For f_mu = N(0, 1), sigma = 1 and deadlines T = 100..500 this prints, in one run,
E[mu(selected)] with its standard error and its ratio to the expected upper
bound (Eq 4.7) for:

- single-stage round-robin, n planned by the binary search of 4.3.3 (Eq 4.11);
- two-stage round-robin, r, n1, n2 planned by binary search (Eq 4.14);
- three-stage round-robin, planned by coordinate search on Eq 4.13 (beyond the thesis);
- RR/greedy and RR/minimum-risk with the two-stage r, n1, n2 (the thesis's heuristic);
- the best successive halving (Optuna's and Hyperband's pruning rule) found by a
  grid over eta in {2, 3, 4} and the initial n, chosen on pilot runs and then
  measured afresh (so its number carries no winner's-curse bonus);
- screening (ours), given the pool's parameters as the planners are, and again
  with them estimated from a 10% presample, as a live run would.

Then the time of one minimum-risk decision over pools of 50 and 200 candidates.
Run: ``python bench/selection.py [--reps 10000] [--seed 0]``.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from engine.statistics import planning
from engine.statistics.guidance import MinimumRisk
from engine.statistics.planning import StageSpec, upper_bound_expectation
from engine.statistics.simulation import simulate, successive_halving_plan

DEADLINES = (100, 200, 300, 400, 500)


def _sh_grid(T: int) -> list[tuple[int, int]]:
    configs = []
    for eta in (2, 3, 4):
        for n0 in sorted({round(f * T) for f in np.linspace(0.1, 1.0, 19)}):
            if successive_halving_plan(T, eta, n0) is not None:
                configs.append((eta, n0))
    return configs


def best_successive_halving(T: int, *, pilot: int, seed: int) -> tuple[int, int, float]:
    """The (eta, n0) with the best pilot E[mu(selected)]."""
    scored = []
    for k, (eta, n0) in enumerate(_sh_grid(T)):
        res = simulate(successive_halving_plan(T, eta, n0), replications=pilot, seed=seed + k)
        scored.append((res.mean, eta, n0))
    mean, eta, n0 = max(scored)
    return eta, n0, mean


def plans(T: int) -> dict[str, tuple[list[StageSpec], tuple | None]]:
    n = planning.best_single_stage(T)
    r, n1, n2 = planning.best_two_stage(T)
    t1 = round(r * T)
    fr, sizes = planning.best_multistage(T, 3)
    tests3 = [round(f * T) for f in fr[:-1]]
    tests3.append(T - sum(tests3))

    def two(second: str) -> list[StageSpec]:
        return [StageSpec("stage 1", "round-robin", t1, n1), StageSpec("stage 2", second, T - t1, n2)]

    pre = planning.presample_plan(T)
    known = (0.0, 1.0, 1.0)
    return {
        f"single RR n={n}": ([StageSpec("stage 1", "round-robin", T, n)], None),
        f"two-stage RR r={r:.2f} n1={n1} n2={n2}": (two("round-robin"), None),
        "three-stage RR " + "/".join(f"{t}:{k}" for t, k in zip(tests3, sizes)): (
            [StageSpec(f"stage {i + 1}", "round-robin", t, k)
             for i, (t, k) in enumerate(zip(tests3, sizes))], None),
        "RR/greedy (same r, n1, n2)": (two("greedy"), None),
        "RR/minimum-risk (same r, n1, n2)": (two("minimum-risk"), None),
        "screening (ours), known pool": ([StageSpec("stage 1", "screening", T, T)], known),
        "screening (ours), presample": (
            [pre, StageSpec("stage 1", "screening", T - pre.tests, T)], None),
    }


def decision_time(m: int, repeats: int = 300) -> float:
    rng = np.random.default_rng(m)
    n = rng.integers(4, 30, m)
    mean = rng.normal(0.0, 1.0, m)
    var = rng.uniform(0.5, 2.0, m)
    mr = MinimumRisk()
    mr.choose(n, mean, var, rng=rng, remaining=10)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        mr.choose(n, mean, var, rng=rng, remaining=10)
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--reps", type=int, default=10_000, help="replications per value (>= 10^4)")
    ap.add_argument("--pilot", type=int, default=2000, help="replications per SH grid point")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--deadlines", default=",".join(map(str, DEADLINES)))
    args = ap.parse_args(argv)
    deadlines = [int(t) for t in args.deadlines.split(",")]
    started = time.perf_counter()
    print(f"Selection benchmark: f_mu = N(0, 1), sigma = 1, random image per test; "
          f"{args.reps} replications per value, seed {args.seed}; successive halving: grid "
          f"eta in {{2, 3, 4}} x initial n in 10%..100% of T, {args.pilot} pilot replications "
          f"per grid point, the best re-measured with {args.reps}")
    results: dict[int, dict[str, tuple[float, float]]] = {}
    for T in deadlines:
        ub = upper_bound_expectation(T)
        row: dict[str, tuple[float, float]] = {}
        t0 = time.perf_counter()
        for k, (name, (plan, prior)) in enumerate(plans(T).items()):
            res = simulate(plan, replications=args.reps, seed=args.seed + 100 * T + k,
                           prior=prior)
            row[name] = (res.mean, res.stderr)
        eta, n0, _ = best_successive_halving(T, pilot=args.pilot, seed=args.seed + 7 * T)
        sh = simulate(successive_halving_plan(T, eta, n0), replications=args.reps,
                      seed=args.seed + 100 * T + 50)
        rungs = "/".join(str(s.n) for s in successive_halving_plan(T, eta, n0))
        row[f"best successive halving eta={eta} n0={n0} ({rungs})"] = (sh.mean, sh.stderr)
        results[T] = row
        print(f"\nT = {T}: expected upper bound (Eq 4.7) {ub:.4f}   "
              f"({time.perf_counter() - t0:.0f} s)")
        width = max(len(name) for name in row)
        for name, (mean, se) in row.items():
            print(f"  {name:<{width}}  {mean:.4f} ± {se:.4f}   ratio {mean / ub:.3f} "
                  f"± {se / ub:.3f}")
        sys.stdout.flush()

    print("\nRatio to the upper bound")
    short = ["single RR", "two-stage RR", "three-stage RR", "RR/greedy", "RR/minimum-risk",
             "screening (ours), known pool", "screening (ours), presample",
             "best successive halving"]
    print("   T  " + "  ".join(f"{s[:14]:>14}" for s in short))
    for T, row in results.items():
        ub = upper_bound_expectation(T)
        cells = []
        for s in short:
            mean = next(v[0] for k, v in row.items() if k.startswith(s))
            cells.append(f"{mean / ub:14.3f}")
        print(f"{T:>4}  " + "  ".join(cells))

    print("\nClaims")
    for T, row in results.items():
        ub = upper_bound_expectation(T)

        def get(prefix: str, row: dict = row) -> tuple[float, float]:
            return next(v for k, v in row.items() if k.startswith(prefix))

        def beats(a: str, b: str, ub: float = ub) -> str:
            (ma, sa), (mb, sb) = get(a), get(b)
            z = (ma - mb) / np.hypot(sa, sb)
            verdict = "yes" if z > 3 else ("no" if z < -3 else "within 3 se")
            return f"{verdict} ({(ma - mb) / ub:+.3f} of bound, z={z:+.1f})"

        ours, _ = get("screening (ours), known pool")
        print(f"  T={T}: two-stage > single: {beats('two-stage RR', 'single RR')}; "
              f"RR/greedy > two-stage: {beats('RR/greedy', 'two-stage RR')}; "
              f"RR/min-risk > two-stage: {beats('RR/minimum-risk', 'two-stage RR')}; "
              f"screening > best SH: {beats('screening (ours), known pool', 'best successive')}; "
              f"screening >= 0.92 of bound: {'yes' if ours / ub >= 0.92 else 'no'} "
              f"({ours / ub:.3f})")

    print("\nOne minimum-risk decision (Eq 4.15-4.19, median of 300 calls)")
    for m in (50, 200):
        print(f"  {m:>3} candidates: {decision_time(m) * 1e3:.3f} ms")
    print(f"\n(total {time.perf_counter() - started:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
