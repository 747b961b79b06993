"""Benchmark: does the domain knowledge pay?  Table 5.2 alone vs Table 5.2 + rules/domain.py.

    /work/venv/bin/python bench/knowledge.py [--scenes tsukuba venus Art bull]
        [--seeds 8] [--budget 150] [--tiles 12] [--time work] [--workers 2]
        [--tune-matcher] [--exclude-rule NAME ...]
    /work/venv/bin/python bench/knowledge.py --acceptance STORE...

``--acceptance`` reads finished runs (the latest of each store, e.g. of
``teacher tune --budget 400 --time work --seed S --store runS.db``) and prints
issue 12's table: in how many runs each of Table 5.2's rules fired, the share
of generated candidates that follow a remembered transform, and the yield of
every generating rule.

Both arms tune the edgel matcher from table 6.1's seeds with the same budget
(tests), the same run seeds (0..K-1) and the same tuning tiles (``--tiles``
spread over the scenes).  The only difference: the first arm is built with
``engine_class(exclude=["domain"])``.  Each run's selected candidate is then
evaluated on every tile of the scenes (not only the tuning tiles), and the
mean of that objective is the run's score.  Printed: per arm the mean score
over seeds with a 95% confidence interval (Student t), and the paired
difference (same seed) with its 95% interval; and which rules made the
selected candidates and their ancestors.

``--time work`` (default) charges the matcher's deterministic work count, so
a score does not depend on the machine's load and the intervals reflect the
seeds only.  Not a test: it takes minutes.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import os
import re
import statistics
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from scipy import stats

from engine.algorithms.stereo import DatabaseSpec
from engine.algorithms.stereo_matcher import MatcherStereoEvaluator
from engine.inference.loader import engine_class
from engine.run.tuning import TuneConfig, Tuner
from knowledge_base.store import Store
from stereo import Objective

DATA = ROOT.parent / "shared" / "data" / "middlebury"
ARMS = ("table 5.2 alone", "table 5.2 + domain")


def scene_folder(scenes: list[str]) -> str:
    """A folder of links to the chosen shared scenes (the database takes a folder of scenes)."""
    d = Path(tempfile.mkdtemp(prefix="teacher-knowledge-"))
    for s in scenes:
        src = DATA / s
        if not src.is_dir():
            sys.exit(f"bench/knowledge.py: no scene {src}; see ../shared/data/MANIFEST.md")
        (d / s).symlink_to(src)
    return str(d)


def lineage(store: Store, run: int, cid: int) -> list[str]:
    out = []
    while cid:
        rec = store.candidate(run, cid)
        out.append(rec.origin)
        cid = rec.parent
    return out


def one_run(job: dict) -> dict:
    """Tune once; return the selected candidate's text and how it came about."""
    evaluator = MatcherStereoEvaluator(DatabaseSpec(job["db"], limit=job["tiles"]),
                                       Objective(time=job["time"]),
                                       tune_matcher=job["tune_matcher"])
    config = TuneConfig(budget=job["budget"], seed=job["seed"])
    path = Path(job["store_dir"]) / f"{job['arm_index']}-{job['seed']}.db"
    store = Store.open(path)
    tuner = Tuner(config, evaluator, store, algorithm="stereo (bench/knowledge.py)")
    exclude = ["domain"] if job["arm_index"] == 0 else []
    tuner.cls, tuner.rules = engine_class((), exclude)
    if job["arm_index"] == 1 and job["exclude_rules"]:
        # Leave single domain rules out by overriding them with a rule-less attribute.
        tuner.cls = type("Ablated", (tuner.cls,), {n: None for n in job["exclude_rules"]})
        tuner.rules = [r for r in tuner.rules if r.name not in job["exclude_rules"]]
    t0 = time.perf_counter()
    outcome = tuner.run()
    origins: dict[str, int] = {}
    for c in tuner.engine.candidates():
        origins[c["origin"]] = origins.get(c["origin"], 0) + 1
    out = {"arm": job["arm_index"], "seed": job["seed"], "text": outcome.text,
           "lineage": lineage(store, outcome.run, outcome.selected) if outcome.selected else [],
           "origins": origins, "wall": time.perf_counter() - t0}
    store.close()
    return out


def full_score(job: tuple[str, str, str, bool]) -> tuple[str, float]:
    """The objective of candidate ``text`` over every tile of the database."""
    db, text, mode, tune_matcher = job
    evaluator = MatcherStereoEvaluator(DatabaseSpec(db), Objective(time=mode),
                                       tune_matcher=tune_matcher)
    params = evaluator.space.parse(text)
    qs = [evaluator.evaluate(params, im).quality for im in evaluator.images()]
    return text, statistics.fmean(qs)


def ci95(values: list[float]) -> tuple[float, float]:
    m = statistics.fmean(values)
    if len(values) < 2:
        return m, math.nan
    half = stats.t.ppf(0.975, len(values) - 1) * statistics.stdev(values) / math.sqrt(len(values))
    return m, half


TABLE_RULES = ("rule1_select_reference", "rule2_prefer_better_neighbour",
               "rule3_fall_back_to_incumbent", "rule4_widest_neighbour",
               "rule5_basis_transform", "rule6_follow_basis", "rule7_random_transform")


def acceptance(paths: list[str]) -> int:
    """Issue 12's acceptance table from finished runs' stores: in how many runs each of
    Table 5.2's rules fired, how many generated candidates follow a remembered
    transform (rule 6, or a structural change: a channel count other than the
    parent's), and every generating rule's yield (summed over the runs)."""
    fired: dict[str, int] = {r: 0 for r in TABLE_RULES}
    counts: dict[str, list[int]] = {r: [] for r in TABLE_RULES}
    generated = following = structural = rule6 = 0
    yields: dict[tuple[str, str], list[float]] = {}
    # wt@: the test at which the run's first candidate became well-tested (when rules
    # 1-6 got material to reason from; "-": never)
    print(f"{'store':<22}{'run':>4}{'wt@':>5}{'gen':>5}{'r6':>4}{'struct':>7}  "
          "firings of rules 1-7")
    for path in paths:
        store = Store.open(path, create=False)
        run = store.latest_run()
        per: dict[str, int] = {}
        first = store.firings(run.run, rule_prefix="raise_well_tested")
        wt_at = str(first[0].tests) if first else "-"
        for f in store.firings(run.run, rule_prefix="rule"):
            per[f.rule] = per.get(f.rule, 0) + 1
        cands = {c.cid: c for c in store.candidates(run.run)}
        gen = [c for c in cands.values() if not c.origin.startswith(("seed", "from:"))]
        r6 = sum(c.origin == "rule6_follow_basis" for c in gen)
        st = sum(c.origin != "rule6_follow_basis" and c.parent in cands
                 and cands[c.parent].channels != c.channels for c in gen)
        generated += len(gen)
        rule6 += r6
        structural += st
        following += r6 + st
        for r in TABLE_RULES:
            counts[r].append(per.get(r, 0))
            fired[r] += per.get(r, 0) > 0
        for y in (run.summary or {}).get("yield", []):
            acc = yields.setdefault((y["group"], y["rule"]), [0, 0, 0, 0.0])
            for i, k in enumerate(("made", "tested", "better", "gain")):
                acc[i] += y[k]
        print(f"{Path(path).name:<22}{run.run:>4}{wt_at:>5}{len(gen):>5}{r6:>4}{st:>7}  "
              + " ".join(f"{per.get(r, 0):>3}" for r in TABLE_RULES))
        store.close()
    n = len(paths)
    rule3_census(paths)
    print(f"\nTable 5.2 rules: runs (of {n}) in which each fired, and firings per run")
    for r in TABLE_RULES:
        ok = "ok" if fired[r] >= max(1, n - 1) else "MISSED"
        print(f"  {r:<32}{fired[r]:>2}/{n}  {' '.join(f'{c:>3}' for c in counts[r])}  {ok}")
    share = following / generated if generated else 0.0
    print(f"\ngenerated candidates {generated}: following a remembered transform {following} "
          f"({share:.0%}; rule 6 {rule6}, structural {structural}); target ≥ 25%: "
          f"{'ok' if share >= 0.25 else 'MISSED'}")
    print(f"\nyield over the {n} runs (better = child above parent, paired on common tiles)")
    print(f"  {'group':<16}{'rule':<34}{'made':>5}{'known':>6}{'better':>7}{'mean gain':>10}")
    for (g, r), (made, tested, better, gain) in sorted(yields.items()):
        mean = f"{gain / tested:+.4f}" if tested else "-"
        print(f"  {g:<16}{r:<34}{made:>5}{tested:>6}{better:>7}{mean:>10}")
    return 0


RULE3_CASES = (("fired", "C_ref = incumbent"), ("C_ref is the incumbent", "is the incumbent"),
               ("no neighbour to judge", "no neighbourhood to judge"),
               ("a neighbour in the top 2/3", "is in the top two thirds"))
_PLACE = re.compile(r"the best is no\. (\d+) of the (\d+) well-tested")


def rule3_census(paths: list[str]) -> None:
    """Rule 3's turns in the runs, by what held (its notes and those of the step it passes),
    and where the best neighbour of C_ref stood among the pool's well-tested by score:
    rule 3 fires only when it stands below the top two thirds."""
    cases = {c: 0 for c, _ in RULE3_CASES}
    places: list[float] = []
    for path in paths:
        store = Store.open(path, create=False)
        run = store.latest_run().run
        for f in store.firings(run, rule_prefix="rule3") + [
                f for f in store.firings(run, rule_prefix="episode_step_passes")
                if f.note.startswith("rule 3")]:
            case = next((c for c, says in RULE3_CASES if says in f.note), None)
            if case is not None:
                cases[case] += 1
            m = _PLACE.search(f.note)
            if m and case in ("fired", "a neighbour in the top 2/3"):
                places.append((int(m[1]) - 1) / int(m[2]))
        store.close()
    print(f"\nrule 3's turns: {sum(cases.values())}; "
          + ", ".join(f"{c} {k}" for c, k in cases.items()))
    if places:
        thirds = [sum(lo <= p < hi for p in places) for lo, hi in
                  ((0, 1 / 3), (1 / 3, 2 / 3), (2 / 3, 2))]
        qs = statistics.quantiles(places, n=10, method="inclusive") if len(places) > 1 \
            else places * 9
        print(f"  best neighbour's place among the well-tested (share above it; 0 = top), "
              f"{len(places)} turns judged: top third {thirds[0]}, middle {thirds[1]}, "
              f"bottom {thirds[2]}; median {statistics.median(places):.2f}, "
              f"90th percentile {qs[8]:.2f}, max {max(places):.2f}")


def main() -> int:
    if len(sys.argv) > 1 and sys.argv[1] == "--acceptance":
        return acceptance(sys.argv[2:])
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", nargs="+", default=["tsukuba", "venus", "Art", "bull"])
    ap.add_argument("--seeds", type=int, default=8, help="run seeds 0..K-1 (default 8)")
    ap.add_argument("--budget", type=int, default=150, help="tests per run (default 150)")
    ap.add_argument("--tiles", type=int, default=12, help="tuning tiles (default 12)")
    ap.add_argument("--time", default="work", choices=("work", "cpu", "wall"))
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--tune-matcher", action="store_true",
                    help="tune the similarity thresholds and search window too")
    ap.add_argument("--exclude-rule", action="append", default=[], metavar="NAME",
                    help="leave one domain rule out of the second arm (repeatable)")
    args = ap.parse_args()
    db = scene_folder(args.scenes)
    store_dir = tempfile.mkdtemp(prefix="teacher-knowledge-store-", dir="/dev/shm"
                                 if Path("/dev/shm").is_dir() else None)
    n_tiles = len(MatcherStereoEvaluator(DatabaseSpec(db)).images())
    print(f"compared: {ARMS[0]!r} (engine_class(exclude=['domain'])) vs {ARMS[1]!r}"
          + (f" without {', '.join(args.exclude_rule)}" if args.exclude_rule else ""))
    print(f"scenes {', '.join(args.scenes)}: tuned on {args.tiles} tiles, scored on all "
          f"{n_tiles} tiles; budget {args.budget} tests; seeds 0..{args.seeds - 1} "
          f"({args.seeds} repeats per arm); objective {Objective(time=args.time)}; "
          f"space: table 5.1{' + matcher thresholds/window' if args.tune_matcher else ''}; "
          f"seeds of table 6.1")
    jobs = [dict(arm_index=a, seed=s, db=db, tiles=args.tiles, budget=args.budget,
                 time=args.time, tune_matcher=args.tune_matcher, store_dir=store_dir,
                 exclude_rules=args.exclude_rule)
            for s in range(args.seeds) for a in range(len(ARMS))]
    t0 = time.perf_counter()
    # spawn, not fork: a forked child inherits OpenCV's and SQLite's locks mid-state.
    with ProcessPoolExecutor(args.workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        runs = list(pool.map(one_run, jobs))
        texts = sorted({r["text"] for r in runs if r["text"]})
        scores = dict(pool.map(full_score, [(db, t, args.time, args.tune_matcher)
                                            for t in texts]))
    by_arm: dict[int, dict[int, float]] = {0: {}, 1: {}}
    for r in runs:
        by_arm[r["arm"]][r["seed"]] = scores.get(r["text"], 0.0)
    print(f"\n{'seed':>4}  {'alone: selected':<44}{'score':>9}   {'+domain: selected':<44}"
          f"{'score':>9}")
    for s in range(args.seeds):
        a = next(r for r in runs if r["arm"] == 0 and r["seed"] == s)
        b = next(r for r in runs if r["arm"] == 1 and r["seed"] == s)
        print(f"{s:>4}  {a['text'] or '-':<44}{by_arm[0][s]:>9.5f}   {b['text'] or '-':<44}"
              f"{by_arm[1][s]:>9.5f}")
    print()
    for i, arm in enumerate(ARMS):
        m, h = ci95(list(by_arm[i].values()))
        print(f"{arm:<22} mean selected objective {m:.5f} ± {h:.5f} (95% CI, n={args.seeds})")
    diffs = [by_arm[1][s] - by_arm[0][s] for s in range(args.seeds)]
    m, h = ci95(diffs)
    wins = sum(d > 0 for d in diffs)
    ties = sum(d == 0 for d in diffs)
    print(f"{'paired difference':<22} domain - alone {m:+.5f} ± {h:.5f} (95% CI); "
          f"domain better in {wins}, equal in {ties}, worse in {args.seeds - wins - ties} "
          f"of {args.seeds} seeds")
    made: dict[str, int] = {}
    ancestry: dict[str, int] = {}
    for r in runs:
        if r["arm"] != 1:
            continue
        for k, v in r["origins"].items():
            if k.startswith("domain_"):
                made[k] = made.get(k, 0) + v
        for k in set(r["lineage"]):
            if k.startswith("domain_"):
                ancestry[k] = ancestry.get(k, 0) + 1
    print("\ndomain rules in the second arm: candidates made (all runs) / runs whose selected "
          "candidate descends from one")
    for k in sorted(set(made) | set(ancestry)):
        print(f"  {k:<34}{made.get(k, 0):>5} / {ancestry.get(k, 0)}")
    print(f"\n{len(runs)} runs + {len(texts)} full evaluations in "
          f"{time.perf_counter() - t0:.0f}s on {args.workers} workers")
    return 0


if __name__ == "__main__":
    sys.exit(main())
