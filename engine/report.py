"""Run reports: what a finished (or stopped) run found, read back from the store.

``run_report`` gathers the numbers as a plain dict (the ``--json`` form);
``print_report`` lays them out with rich; ``why_tree`` traces one candidate's
chain of rule firings back to the seeds.
"""

from __future__ import annotations

import math
import re
from collections import Counter, defaultdict

import numpy as np
from rich.console import Console
from rich.table import Table
from rich.tree import Tree

from engine.guidance import probability_best
from knowledge_base.confidence import interval, is_well_tested
from knowledge_base.store import Store

# The objective's parts, in the order the report shows them (Eq 5.1-5.3).
COMPONENTS = ("density", "error", "accuracy", "time", "q")
_LEAVES = re.compile(r"\bC(\d+) leaves the pool")


def _stats(values: list[float]) -> tuple[int, float, float]:
    n = len(values)
    mean = float(np.mean(values)) if n else math.nan
    var = float(np.var(values, ddof=1)) if n >= 2 else math.nan
    return n, mean, var


def _add_scores(results, rows) -> None:
    """Each row's score: quality on the average image, from the additive model."""
    from engine.blocked import fit_additive

    cids = sorted({r.cid for r in results})
    images = sorted({r.image for r in results})
    ci = {c: i for i, c in enumerate(cids)}
    ii = {m: i for i, m in enumerate(images)}
    mu = np.array([])
    if results:
        mu, _ = fit_additive(np.array([ci[r.cid] for r in results]),
                             np.array([ii[r.image] for r in results]),
                             np.array([r.quality for r in results]),
                             n_cand=len(cids), n_image=len(images))
    for row in rows:
        k = ci.get(row["cid"])
        row["score"] = float(mu[k]) if k is not None and np.isfinite(mu[k]) else row["mean"]


def run_report(store: Store, run: int, *, top: int = 10) -> dict:
    rec = store.run(run)
    cfg = rec.config
    cands = {c.cid: c for c in store.candidates(run)}
    per: dict[int, list[float]] = defaultdict(list)
    failures: Counter = Counter()
    comps: dict[int, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for r in store.results(run):
        per[r.cid].append(r.quality)
        if r.failure:
            failures[r.cid] += 1
        for k, v in r.components.items():
            if isinstance(v, (int, float)) and v is not None and math.isfinite(v):
                comps[r.cid][k].append(float(v))
    rows = []
    for cid, c in cands.items():
        n, mean, var = _stats(per.get(cid, []))
        rows.append({
            "cid": cid, "text": c.text, "origin": c.origin, "parent": c.parent, "n": n,
            "mean": mean, "ci95": interval(n, mean, var) if n >= 2 else math.nan,
            "well_tested": bool(n >= 2 and is_well_tested(n, mean, var, cfg.get("delta", 0.25),
                                                          cfg.get("gamma", 0.8))),
            "failures": failures.get(cid, 0),
            "components": {k: float(np.mean(v)) for k, v in comps[cid].items()},
        })
    _add_scores(store.results(run), rows)
    tested = [r for r in rows if r["n"] > 0]
    tested.sort(key=lambda r: (-r["score"], r["cid"]))
    seeds = [r for r in tested if r["origin"].startswith(("seed", "from:"))]
    best_seed = max(seeds, key=lambda r: (r["score"], r["n"])) if seeds else None
    selected = next((r for r in rows if r["cid"] == rec.selected), None)
    summary = rec.summary or {}
    generated = Counter(r["origin"] for r in rows if not r["origin"].startswith(("seed", "from:")))
    spent = Counter()
    for r in store.results(run):
        spent[r.stage] += 1
    stages = [{"index": s[0], "name": s[1], "guidance": s[2], "tests": s[3], "n": s[4],
               "spent": spent.get(s[0], 0)} for s in store.stages(run)]
    # The estimate is the selected candidate's score: its quality on the average
    # image of the database (engine/blocked.py), what a full evaluation measures.
    estimate = selected["score"] if selected else math.nan
    shrunk = math.nan
    if selected and len(tested) >= 3:
        means = np.array([r["score"] for r in tested])
        vars_ = np.array([np.var(per[r["cid"]], ddof=1) if r["n"] >= 2 else np.nan
                          for r in tested])
        mu0, s0 = float(np.mean(means)), float(np.var(means, ddof=1))
        mv = float(np.nanmean(vars_)) if np.isfinite(vars_).any() else 0.0
        # Eq 4.10: the posterior mean of the winner's population mean given its sample mean.
        noise = mv / max(selected["n"], 1)
        shrunk = (s0 * estimate + noise * mu0) / (s0 + noise) if s0 + noise > 0 else estimate
    final_pool = _final_pool(store, run, tested)
    p_best = {}
    if final_pool:
        n_ = np.array([r["n"] for r in final_pool], dtype=float)
        m_ = np.array([r["score"] for r in final_pool])
        v_ = np.array([np.var(per[r["cid"]], ddof=1) if r["n"] >= 2 else np.nan
                       for r in final_pool])
        p = probability_best(n_, m_, v_)
        p_best = {r["cid"]: float(pi) for r, pi in zip(final_pool, p)}
    by_stage: dict[int, Counter] = defaultdict(Counter)
    for r in store.results(run):
        by_stage[r.cid][r.stage] += 1
    per_candidate = sorted(
        ({"cid": cid, "text": cands[cid].text if cid in cands else "?",
          "tests": sum(c.values()), "by_stage": dict(sorted(c.items()))}
         for cid, c in by_stage.items()),
        key=lambda r: (-r["tests"], r["cid"]))
    versus = [r for r in tested[:5]]
    if best_seed and all(r["cid"] != best_seed["cid"] for r in versus):
        versus.append(best_seed)
    versus_seed = []
    for r in versus:
        row = {"cid": r["cid"], "text": r["text"], "origin": r["origin"], "n": r["n"],
               "mean": r["mean"], "score": r["score"],
               "seed": bool(best_seed) and r["cid"] == best_seed["cid"],
               "selected": r["cid"] == rec.selected,
               "vs_seed": (r["score"] / best_seed["score"] - 1)
               if best_seed and best_seed["score"] else math.nan}
        for k in COMPONENTS:
            row[k] = r["components"].get(k, r["mean"] if k == "q" else math.nan)
        versus_seed.append(row)
    wall = summary.get("wall_seconds", math.nan)
    evaluation = summary.get("evaluation_seconds", math.nan)
    return {
        "run": run,
        "status": rec.status,
        "algorithm": rec.algorithm,
        "seed": rec.seed,
        "config": cfg,
        "tests": len(store.results(run)),
        "selected": selected["text"] if selected else None,
        "selected_cid": rec.selected,
        "selected_reason": summary.get("selected_reason"),
        "estimate": estimate,
        "sample_mean": selected["mean"] if selected else math.nan,
        "estimate_ci95": selected["ci95"] if selected else math.nan,
        "estimate_tests": selected["n"] if selected else 0,
        "shrunk_estimate": shrunk,
        "best_seed": best_seed,
        "top": tested[:top],
        "candidates": len(rows),
        "generated": dict(generated),
        "yield": list(summary.get("yield") or []),
        "stages": stages,
        "wall_seconds": wall,
        "evaluation_seconds": evaluation,
        "engine_share": (1 - evaluation / wall) if math.isfinite(wall) and wall > 0 else math.nan,
        "firings": summary.get("firings"),
        "versus_seed": versus_seed,
        "per_candidate": per_candidate,
        "final_pool": [r["cid"] for r in final_pool],
        "p_best": p_best,
        "selected_p_best": p_best.get(rec.selected, math.nan),
    }


def yield_table(rows: list[dict]) -> Table:
    """Each generating rule's yield (rules/turns.py gives turns by it): children made,
    children whose outcome is known, those better than their parent (paired on common
    tiles) and their mean paired gain."""
    table = Table(title="Yield of the generating rules (paired child - parent)")
    for col, just in (("group", "left"), ("rule", "left"), ("made", "right"),
                      ("known", "right"), ("better", "right"), ("gain", "right")):
        table.add_column(col, justify=just)
    for r in rows:
        gain = f"{r['gain'] / r['tested']:+.4f}" if r["tested"] else "–"
        table.add_row(r["group"], r["rule"], str(r["made"]), str(r["tested"]),
                      str(r["better"]), gain)
    return table


def _final_pool(store: Store, run: int, tested: list[dict]) -> list[dict]:
    """The tested candidates still in the pool at the end: those no rule retired."""
    gone: set[int] = set()
    for f in store.firings(run):
        if f.note and "leaves the pool" in f.note:
            gone.update(int(m.group(1)) for m in _LEAVES.finditer(f.note))
    return [r for r in tested if r["cid"] not in gone]


def _fmt(v: float, spec: str = ".4g") -> str:
    return "–" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def _pct(v: float) -> str:
    return "–" if v is None or not math.isfinite(v) else f"{100 * v:+.1f}%"


def print_report(console: Console, rep: dict) -> None:
    sel = rep["selected"]
    console.print(f"[bold]Run {rep['run']}[/] ({rep['status']}, {rep['algorithm']}, seed "
                  f"{rep['seed']}): {rep['tests']} tests, {rep['candidates']} candidates")
    if sel:
        console.print(
            f"[bold green]Selected C{rep['selected_cid']}[/] {sel}: score "
            f"{_fmt(rep['estimate'])} ± {_fmt(rep['estimate_ci95'], '.2g')} (95%, "
            f"{rep['estimate_tests']} tests; sample mean {_fmt(rep['sample_mean'])}); "
            f"shrunk estimate (Eq 4.10) {_fmt(rep['shrunk_estimate'])}"
        )
        if rep.get("selected_reason"):
            console.print(f"  why: {rep['selected_reason']}")
        pb = rep.get("selected_p_best", math.nan)
        if math.isfinite(pb) and rep.get("final_pool"):
            console.print(f"  confidence it is the best of the {len(rep['final_pool'])} "
                          f"candidates of the last stage: P = {pb:.2f} (Eq 4.18)")
    else:
        console.print("[bold red]No candidate selected[/]")
    bs = rep["best_seed"]
    if bs:
        ratio = rep["estimate"] / bs["score"] if bs["score"] else math.nan
        console.print(f"Best seed: C{bs['cid']} {bs['text']} ({bs['origin']}) score "
                      f"{_fmt(bs['score'])} over {bs['n']} tests; selected/seed = {_fmt(ratio, '.3f')}")
    console.print("  (score: quality on the average test image, from a candidate + image "
                  "model of all results; sample means depend on which images a candidate saw)")
    table = Table(title="Top of the pool", show_lines=False)
    for col in ("cid", "candidate", "origin", "tests", "score", "mean", "±95%", "well-tested",
                "density", "error", "time"):
        table.add_column(col, justify="right" if col not in ("candidate", "origin") else "left")
    for r in rep["top"]:
        c = r["components"]
        table.add_row(f"C{r['cid']}", r["text"], r["origin"], str(r["n"]), _fmt(r["score"]),
                      _fmt(r["mean"]),
                      _fmt(r["ci95"], ".2g"), "yes" if r["well_tested"] else "",
                      _fmt(c.get("density")), _fmt(c.get("error")), _fmt(c.get("time")))
    console.print(table)
    if rep.get("versus_seed"):
        vs = Table(title="Best candidates against the best seed")
        for col in ("cid", "candidate", "tests", "score", "vs seed", *COMPONENTS):
            vs.add_column(col, justify="left" if col == "candidate" else "right")
        for r in rep["versus_seed"]:
            mark = " (seed)" if r["seed"] else (" (selected)" if r["selected"] else "")
            vs.add_row(f"C{r['cid']}", r["text"] + mark, str(r["n"]), _fmt(r["score"]),
                       _pct(r["vs_seed"]), *(_fmt(r[k]) for k in COMPONENTS),
                       style="bold" if r["selected"] else None)
        console.print(vs)
    if rep["stages"]:
        st = Table(title="Stages")
        for col in ("stage", "guidance", "planned tests", "spent", "n"):
            st.add_column(col)
        for s in rep["stages"]:
            st.add_row(s["name"], s["guidance"], str(s["tests"] if s["tests"] < 10**8 else "∞"),
                       str(s["spent"]), str(s["n"]))
        console.print(st)
    if rep.get("per_candidate"):
        names = {s["index"]: s["name"] for s in rep["stages"]}
        idx = sorted({k for r in rep["per_candidate"] for k in r["by_stage"]})
        pc = Table(title="Budget per candidate (tests in each stage)")
        pc.add_column("cid", justify="right")
        pc.add_column("candidate")
        pc.add_column("tests", justify="right")
        for k in idx:
            pc.add_column(names.get(k, str(k)), justify="right")
        pc.add_column("P(best)", justify="right")
        rows = rep["per_candidate"]
        for r in rows[:15]:
            p = rep.get("p_best", {}).get(r["cid"])
            pc.add_row(f"C{r['cid']}", r["text"], str(r["tests"]),
                       *(str(r["by_stage"].get(k, "")) for k in idx),
                       "" if p is None else f"{p:.2f}")
        if len(rows) > 15:
            pc.caption = f"{len(rows) - 15} more candidates with fewer tests"
        console.print(pc)
    if rep["generated"]:
        console.print("Generated per rule: " + ", ".join(
            f"{k} ×{v}" for k, v in sorted(rep["generated"].items(), key=lambda kv: -kv[1])))
    else:
        console.print("Generated per rule: none")
    if rep.get("yield"):
        console.print(yield_table(rep["yield"]))
    wall, busy = rep["wall_seconds"], rep["evaluation_seconds"]
    if math.isfinite(wall) and wall:
        if busy > wall:  # parallel workers: their busy time overlaps the driver's
            console.print(f"Wall time {wall:.2f}s; the workers were busy {busy:.2f}s in all "
                          f"({busy / wall:.1f} at once on average), {rep['firings']} rule firings")
        else:
            console.print(f"Wall time {wall:.2f}s: evaluation {busy:.2f}s, engine and store "
                          f"{wall - busy:.2f}s ({100 * rep['engine_share']:.1f}%), "
                          f"{rep['firings']} rule firings")


def why_tree(store: Store, run: int, cid: int) -> Tree:
    cand = store.candidate(run, cid)
    results = store.results(run, cid)
    n, mean, _ = _stats([r.quality for r in results])
    root = Tree(f"[bold]C{cid}[/] {cand.text}: {n} tests, mean {_fmt(mean)} "
                f"(run {run})")
    _origin(store, run, cand, root, depth=0)
    tests = root.add("[bold]why it was tested as often as it was[/]")
    per_stage: Counter = Counter()
    for f in store.firings(run, cid=cid, rule_prefix="decide_test"):
        stage = next((d for d in f.facts if d.get("fact") == "Stage"), {})
        per_stage[(stage.get("name", "?"), stage.get("guidance", "?"))] += 1
    for (name, guidance), k in per_stage.items():
        tests.add(f"{k} test(s) in {name}, chosen by {guidance} guidance")
    if not per_stage:
        tests.add("never chosen for a test")
    fate = root.add("[bold]fate[/]")
    rec = store.run(run)
    for f in store.firings(run, cid=cid):
        if f.rule in ("carry_out_advance", "raise_well_tested", "lower_well_tested",
                      "carry_out_terminate", "drop_failing_candidate") and f.note:
            for sentence in f.note.split("; ") if f.rule != "carry_out_advance" else [f.note]:
                if f"C{cid}" in sentence or f.rule == "carry_out_advance":
                    fate.add(f"{f.rule} (after {f.tests} tests): {sentence}")
                    break
    if rec.selected == cid:
        fate.add(f"[green]selected[/]: {(rec.summary or {}).get('selected_reason', '')}")
    elif rec.selected:
        sel = store.candidate(run, rec.selected)
        fate.add(f"not selected: C{rec.selected} ({sel.text}) scored higher by the goodness "
                 "function" if n else "not selected: never tested")
    return root


def _origin(store: Store, run: int, cand, node: Tree, depth: int) -> None:
    if cand.origin.startswith("seed"):
        node.add(f"seed candidate ({cand.origin}), given by the user")
        return
    if cand.origin.startswith("from:"):
        node.add(f"carried over from an earlier run ({cand.origin})")
        return
    gen = node.add(f"generated by [bold]{cand.origin}[/] in episode {cand.episode} "
                   f"after {cand.created_seq} tests, from C{cand.parent}")
    for f in store.firings(run, episode=cand.episode):
        if f.note:
            gen.add(f"{f.rule}: {f.note}")
    if cand.parent and depth < 12:
        parent = store.candidate(run, cand.parent)
        sub = node.add(f"parent C{parent.cid} {parent.text}")
        _origin(store, run, parent, sub, depth + 1)
