"""The live ablation of chapter 4 (issue 13): guidance strategies, the planner, the selection rule.

    nice /work/venv/bin/python bench/guidance.py --budgets 400,800,1600 --seeds 5 --workers 2
    nice /work/venv/bin/python bench/guidance.py --budgets 400 --seeds 2 --arms rr,min-risk

The regime is the thesis's, not bench/peers.py's: many images and few tests
per candidate.  TEACHER tunes on every 64-px tile of seven shared scenes (the
tuning split, 164 tiles) and its answer is scored on every 64-px tile of the
seven others (the held-back split, 195 tiles), which no run sees.  At 400
subtests a candidate of stage 1 sees a few dozen of the 164 tiles, so no
candidate is "known exactly" and the allocation could matter.

Each arm is ``teacher tune`` with one thing changed (the problem, caches and
ledger are bench/_problem.py's: the work timer, every subtest charged):

    rr          --strategy round-robin (two-stage RR with the planned split)
    greedy      --strategy greedy
    min-risk    minimum-risk in the last stage (the default strategy)
    screening   --strategy screening
    f=0.5       the planner off: stage 1 gets half the tests (thesis ch. 6), n1, n2 for it
    (these five with --plan-noise raw: the stages planned with each candidate's raw
    sample variance, the thesis's and the default before session 3)
    rr/resid, min-risk/resid   rr and min-risk with --plan-noise residual (the default
                since session 3): the stages planned with the noise the blocked scores
                see (the image effects make the raw one ~3x larger here)
    min-risk/all  the default with the look-ahead over the whole pool instead of its
                128 contenders (MinimumRisk.contenders = None; issue 14)

The selection rule acts only once, at the end, on the last stage's pool, so
every run is also scored under each rule of ``engine.guidance.SELECTIONS``
(Eq 4.10 shrinkage = the default ``expected``, the best sample ``mean``, the
highest ``p-best`` of Eq 4.18) from the same final pool statistics the
terminate rule reads: the runs are identical up to that choice, so the
selection table needs no extra runs.  (``--selection`` in ``teacher tune``
runs a rule for real; a test checks that the run's choice equals the rule
applied to these statistics.)

The arms share seeds 0..S-1 (the seed fixes the image order and the rules'
random draws), so differences against ``rr`` are paired by (budget, seed).
Columns: test = mean over seeds of the answer's held-back objective ± the 95%
t half-width; Δ rr = mean paired difference against rr ± its 95% half-width
(and how many seeds were better / equal / worse).  The diagnostics table says
what the runs had to choose from: candidates in the pool, how many were
generated, the tests of the most-tested candidate, and the presample's
estimates (μ0, σ0, σ) that plan the stages, and the largest pool a minimum-risk
decision saw (above 128 it decides over its contenders).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench._problem import DATA, Problem, build_problem, mean_ci  # noqa: E402

TUNE_SCENES = ("tsukuba", "venus", "sawtooth", "map", "Art", "Books", "Dolls")
TEST_SCENES = ("barn1", "bull", "poster", "barn2", "Laundry", "Moebius", "Reindeer")
TILE = 64

# Each arm names its plan noise: the arms of session 2's logs planned with the raw noise
# (the default then), and their names keep that meaning now the default is residual.
ARMS: dict[str, dict] = {
    "rr": {"strategy": "round-robin", "plan_noise": "raw"},
    "greedy": {"strategy": "greedy", "plan_noise": "raw"},
    "min-risk": {"strategy": "minimum-risk", "plan_noise": "raw"},
    "screening": {"strategy": "screening", "plan_noise": "raw"},
    "f=0.5": {"split": 0.5, "plan_noise": "raw"},
    "rr/resid": {"strategy": "round-robin", "plan_noise": "residual"},
    "min-risk/resid": {"strategy": "minimum-risk", "plan_noise": "residual"},
    # the default with Eq 4.19 over the whole pool, not its 128 contenders (issue 14)
    "min-risk/all": {"strategy": "minimum-risk", "plan_noise": "residual", "contenders": None},
}
STRATEGY_ARMS = tuple(ARMS)


@dataclass
class Outcome:
    arm: str
    budget: int
    seed: int
    text: str
    test: float
    tune_score: float         # the run's own estimate of its answer (its sample mean)
    answer_tests: int
    candidates: int
    generated: int
    most_tests: int
    plan: str
    mu0: float
    sigma0: float
    sigma: float
    wall: float
    extra: dict = field(default_factory=dict)


_PROBLEM: Problem | None = None


def _problem() -> Problem:
    global _PROBLEM
    if _PROBLEM is None:
        data = Path(os.environ.get("TEACHER_BENCH_DATA", str(DATA)))
        _PROBLEM = build_problem(data=data, tune_scenes=TUNE_SCENES, test_scenes=TEST_SCENES,
                                 tile_size=TILE)
    return _PROBLEM


def run_arm(arm: str, budget: int, seed: int) -> Outcome:
    """One TEACHER run of ``arm`` on the shared problem, scored on the held-back tiles."""
    from engine.run.tuning import TuneConfig, Tuner
    from engine.statistics import planning
    from engine.statistics.guidance import MinimumRisk
    from knowledge_base.store import Store

    problem = _problem()
    ledger = problem.ledger(budget)
    settings = dict(ARMS[arm])
    k = settings.pop("contenders", MinimumRisk.contenders)
    cfg = TuneConfig(budget=budget, seed=seed, **settings)
    saved, inner = MinimumRisk.contenders, MinimumRisk._look_ahead
    largest = [0]

    def look_ahead(self, n, mean, var):
        largest[0] = max(largest[0], n.shape[-1])
        return inner(self, n, mean, var)

    MinimumRisk.contenders, MinimumRisk._look_ahead = k, look_ahead
    t0 = time.perf_counter()
    try:
        with tempfile.TemporaryDirectory(prefix="teacher-guidance-") as d:
            store = Store.open(os.path.join(d, "teacher.db"))
            tuner = Tuner(cfg, ledger, store)
            out = tuner.run()
            picks = selections(tuner)
            results = store.results(out.run)
            cands = store.candidates(out.run)
            store.close()
    finally:
        MinimumRisk.contenders, MinimumRisk._look_ahead = saved, inner
    wall = time.perf_counter() - t0
    if out.text is None:
        raise RuntimeError(f"{arm} budget {budget} seed {seed}: no candidate selected")
    by_cid: dict[int, list[float]] = {}
    pre: dict[int, list[float]] = {}
    for r in results:
        by_cid.setdefault(r.cid, []).append(r.quality)
        if r.stage == 0:
            pre.setdefault(r.cid, []).append(r.quality)
    ms = [(float(np.mean(v)), float(np.var(v, ddof=1))) for v in pre.values() if len(v) >= 2]
    mu0, s0, s2 = planning.presample_estimates(np.array([m for m, _ in ms]),
                                               np.array([v for _, v in ms]))
    plan = " ".join(f"{p['guidance'][:2]}{p['tests']}/{p['n']}" for p in out.summary["plan"])
    text = problem.space.format(problem.space.parse(out.text))
    mine = ledger.log.get(text, {})
    if picks[cfg.selection] != out.text:
        raise RuntimeError(f"{arm}: the post-hoc {cfg.selection} pick {picks[cfg.selection]} "
                           f"is not the run's {out.text}")
    extra = {"selection": {rule: {"text": t, "test": problem.test_score(t),
                                  "tests": len(ledger.log.get(
                                      problem.space.format(problem.space.parse(t)), {}))}
                           for rule, t in picks.items()},
             "lookahead_pool": largest[0]}
    return Outcome(
        arm=arm, budget=budget, seed=seed, text=text, test=problem.test_score(text),
        tune_score=float(np.mean(list(mine.values()))) if mine else math.nan,
        answer_tests=len(by_cid.get(out.selected, [])), candidates=len(cands),
        generated=sum(1 for c in cands if not c.origin.startswith("seed")),
        most_tests=max(len(v) for v in by_cid.values()), plan=plan,
        mu0=float(mu0), sigma0=math.sqrt(max(float(s0), 0.0)),
        sigma=math.sqrt(max(float(s2), 0.0)), wall=wall, extra=extra,
    )


def selections(tuner) -> dict[str, str]:
    """Each selection rule's pick from the last stage's pool, as carry_out_terminate sees it."""
    from engine.statistics.guidance import SELECTIONS

    eng = tuner.engine
    pool = [c for c in eng.candidates() if c["n"] > 0]
    alive = [c for c in pool if c["alive"]] or pool
    n = np.array([c["n"] for c in alive], dtype=int)
    mean, var = eng.pool_statistics(alive)
    return {rule: alive[int(fn(n, mean, var))]["text"] for rule, fn in SELECTIONS.items()}


def _job(args: tuple[str, int, int]) -> Outcome:
    return run_arm(*args)


def _fmt(mean: float, half: float, digits: int = 4) -> str:
    if math.isnan(half):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {half:.{digits}f}"


def paired(rows: list[Outcome], arm: str, base: str, budget: int) -> tuple[float, float, str]:
    a = {o.seed: o.test for o in rows if o.arm == arm and o.budget == budget}
    b = {o.seed: o.test for o in rows if o.arm == base and o.budget == budget}
    seeds = sorted(set(a) & set(b))
    d = [a[s] - b[s] for s in seeds]
    if not d:
        return math.nan, math.nan, ""
    m, h = mean_ci(d)
    wins = sum(x > 1e-12 for x in d)
    ties = sum(abs(x) <= 1e-12 for x in d)
    return m, h, f"{wins}/{ties}/{len(d) - wins - ties}"


def selection_rows(rows: list[Outcome], arm: str) -> list[Outcome]:
    """``arm``'s runs re-scored under each selection rule, as pseudo-arms named by the rule."""
    out = []
    for o in rows:
        if o.arm != arm:
            continue
        for rule, pick in o.extra["selection"].items():
            out.append(Outcome(rule, o.budget, o.seed, pick["text"], pick["test"], math.nan,
                               pick["tests"], o.candidates, o.generated, o.most_tests, o.plan,
                               o.mu0, o.sigma0, o.sigma, o.wall))
    return out


def table(rows: list[Outcome], arms, base: str, title: str) -> str:
    budgets = sorted({o.budget for o in rows})
    lines = [f"## {title}", "",
             "| arm | " + " | ".join(f"{b}: test | {b}: Δ {base} (+/=/−)" for b in budgets) + " |",
             "|---|" + "---|---|" * len(budgets)]
    for arm in arms:
        cells = []
        for b in budgets:
            vals = [o.test for o in rows if o.arm == arm and o.budget == b]
            if not vals:
                cells += ["–", "–"]
                continue
            m, h = mean_ci(vals)
            cells.append(_fmt(m, h))
            if arm == base:
                cells.append("(baseline)")
            else:
                dm, dh, counts = paired(rows, arm, base, b)
                sign = "+" if dm >= 0 else ""
                cells.append(f"{sign}{_fmt(dm, dh)} ({counts})")
        lines.append(f"| {arm} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def diagnostics(rows: list[Outcome]) -> str:
    lines = ["## What the runs had to choose from (means over seeds)", "",
             "| arm | budget | cands | generated | most tests | answer tests | distinct answers"
             " | plan (first seed) | μ0 | σ0 | σ | look-ahead pool | wall s |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for arm in ARMS:
        for b in sorted({o.budget for o in rows}):
            rs = [o for o in rows if o.arm == arm and o.budget == b]
            if not rs:
                continue
            rs.sort(key=lambda o: o.seed)
            lines.append(
                f"| {arm} | {b} | {np.mean([o.candidates for o in rs]):.1f} | "
                f"{np.mean([o.generated for o in rs]):.1f} | "
                f"{np.mean([o.most_tests for o in rs]):.0f} | "
                f"{np.mean([o.answer_tests for o in rs]):.0f} | {len({o.text for o in rs})} | "
                f"{rs[0].plan} | {np.mean([o.mu0 for o in rs]):.4f} | "
                f"{np.mean([o.sigma0 for o in rs]):.4f} | {np.mean([o.sigma for o in rs]):.4f} | "
                f"{max(o.extra.get('lookahead_pool', 0) for o in rs)} | "
                f"{np.mean([o.wall for o in rs]):.1f} |")
    return "\n".join(lines)


def answers(rows: list[Outcome]) -> str:
    lines = ["## Answers", "",
             "| arm | budget | seed | test | in-run | tests | candidate | mean pick | p-best pick |",
             "|---|---|---|---|---|---|---|---|---|"]
    for o in sorted(rows, key=lambda o: (o.budget, o.seed, list(ARMS).index(o.arm))):
        sel = o.extra.get("selection", {})
        other = [f"{sel[r]['test']:.4f} ({sel[r]['tests']})" if r in sel else "–"
                 for r in ("mean", "p-best")]
        lines.append(f"| {o.arm} | {o.budget} | {o.seed} | {o.test:.4f} | {o.tune_score:.4f} | "
                     f"{o.answer_tests} | {o.text} | {other[0]} | {other[1]} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budgets", default="400,800,1600", help="comma-separated subtest budgets")
    ap.add_argument("--seeds", type=int, default=5, help="seeds 0..S-1 (default 5)")
    ap.add_argument("--first-seed", type=int, default=0, metavar="K",
                    help="start at seed K (K..S-1): add seeds to a logged grid")
    ap.add_argument("--arms", default=",".join(ARMS), help=f"subset of {','.join(ARMS)}")
    ap.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    ap.add_argument("--base", default="rr", help="the arm the Δ column is paired against")
    ap.add_argument("--data", default=None, metavar="DIR",
                    help=f"the shared scenes (default {DATA})")
    ap.add_argument("--out", default=None, help="also write the tables (Markdown) here")
    ap.add_argument("--log", default=None, metavar="FILE",
                    help="append each run's outcome to FILE as a JSON line as it finishes")
    ap.add_argument("--from-log", default=None, metavar="FILE",
                    help="print the tables from the outcomes logged in FILE (no runs); "
                         "several files separated by commas")
    args = ap.parse_args(argv)
    budgets = [int(b) for b in args.budgets.split(",") if b]
    arms = [a for a in args.arms.split(",") if a]
    unknown = set(arms) - set(ARMS)
    if unknown:
        ap.error(f"unknown arm(s) {sorted(unknown)}; choose from {','.join(ARMS)}")
    if args.data:
        os.environ["TEACHER_BENCH_DATA"] = str(Path(args.data).resolve())
    # Budget-major, then seed: if the grid is cut short, whole (budget, seed) blocks are done.
    jobs = [(a, b, s) for b in budgets for s in range(args.first_seed, args.seeds) for a in arms]
    started = time.perf_counter()
    problem = _problem()
    print(f"tuning tiles: {len(problem.tune_tiles)} ({TILE} px, {', '.join(TUNE_SCENES)}); "
          f"held-back tiles: {len(problem.test_tiles)} ({', '.join(TEST_SCENES)}); "
          f"{len(jobs)} runs on {args.workers} processes", flush=True)
    rows: list[Outcome] = []

    def done(j, o: Outcome) -> None:
        rows.append(o)
        print(f"  {j}: {o.test:.4f} {o.text} ({o.wall:.0f} s)", flush=True)
        if args.log:
            with open(args.log, "a") as fh:
                fh.write(json.dumps(asdict(o)) + "\n")

    if args.from_log:
        rows = [Outcome(**json.loads(line)) for log in args.from_log.split(",") if log
                for line in Path(log).read_text().splitlines() if line.strip()]
        # one outcome per (arm, budget, seed): a run logged twice (a grid restarted) once
        rows = list({(o.arm, o.budget, o.seed): o for o in rows
                     if o.arm in arms and o.budget in budgets}.values())
        args.seeds = max(o.seed for o in rows) + 1
        args.first_seed = min(o.seed for o in rows)
    elif args.workers <= 1:
        for j in jobs:
            done(j, _job(j))
    else:
        # spawn, not fork: a forked child of a process that has used OpenCV can hang
        import multiprocessing

        with ProcessPoolExecutor(args.workers,
                                 mp_context=multiprocessing.get_context("spawn")) as pool:
            for j, o in zip(jobs, pool.map(_job, jobs)):
                done(j, o)
    from engine.statistics.guidance import SELECTIONS

    seeds = problem.seeds
    base = max(problem.test_score(t) for t in seeds.values())
    best_seed = max(seeds, key=lambda k: problem.test_score(seeds[k]))
    parts = [
        f"{len(problem.tune_tiles)} tuning tiles, {len(problem.test_tiles)} held-back tiles, "
        f"seeds {args.first_seed}..{args.seeds - 1}, work timer; best table 6.1 seed on the held-back tiles: "
        f"{best_seed} {base:.4f}; {time.perf_counter() - started:.0f} s wall",
        "",
        table(rows, [a for a in STRATEGY_ARMS if a in arms], args.base,
              "Guidance strategies and the planner (held-back objective)"),
        "",
        "\n\n".join(
            table(selection_rows(rows, a), list(SELECTIONS), "expected",
                  f"Selection rule on the runs of {a} (held-back objective)")
            for a in arms),
        "",
        diagnostics(rows),
        "",
        answers(rows),
    ]
    text = "\n".join(parts)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
