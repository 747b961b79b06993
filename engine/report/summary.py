"""Run reports: what a finished (or stopped) run found, read back from the store.

``run_report`` gathers the numbers as a plain dict (the ``--json`` form);
``print_report`` lays them out with rich; ``why_tree`` traces one candidate's
chain of rule firings back to the seeds.
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict

import numpy as np
from rich.console import Console
from rich.table import Table
from rich.tree import Tree

from engine.report.layout import Col, candidate_table, wrap_params
from engine.statistics.blocked import RESULT_ROUNDS, fit_results, score_half_width
from engine.statistics.guidance import probability_best
from knowledge_base.confidence import interval, is_well_tested
from knowledge_base.store import Store
from stereo.objective import Objective

# The objective's parts, in the order the report shows them (Eq 5.1-5.3).
COMPONENTS = ("density", "error", "accuracy", "time", "q")
# The report fits the additive model to convergence (the engine refits warm, a
# round or two after each result); what it prints is this one number per candidate.
REPORT_ROUNDS = RESULT_ROUNDS


def _stats(values: list[float]) -> tuple[int, float, float]:
    n = len(values)
    mean = float(np.mean(values)) if n else math.nan
    var = float(np.var(values, ddof=1)) if n >= 2 else math.nan
    return n, mean, var


def _add_scores(results, rows) -> None:
    """Each row's score: quality on the average image, from the additive model."""
    fit = fit_results(results, REPORT_ROUNDS)
    for row in rows:
        score = fit.score(row["cid"])
        row["score"] = score if math.isfinite(score) else row["mean"]
        # The interval of the score, from the pooled residual variance (so a candidate
        # with one test has one too); the sample mean's own interval where there is none.
        half = (score_half_width(fit.resid_var, fit.df, row["n"])
                if row["cid"] in fit.index else math.nan)
        if math.isfinite(half):
            row["ci95"] = half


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
    space = space_of(rec)
    for row in rows:
        _add_names(space, row)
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
    # image of the database (engine/statistics/blocked.py), what a full evaluation measures.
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
          "named": next((r.get("named") for r in rows if r["cid"] == cid), None),
          "tests": sum(c.values()), "by_stage": dict(sorted(c.items()))}
         for cid, c in by_stage.items()),
        key=lambda r: (-r["tests"], r["cid"]))
    direction = cfg.get("direction") or "quality"
    versus = [r for r in tested[:5]]
    if best_seed and all(r["cid"] != best_seed["cid"] for r in versus):
        versus.append(best_seed)
    versus_seed = []
    for r in versus:
        row = {"cid": r["cid"], "text": r["text"], "origin": r["origin"], "n": r["n"],
               "mean": r["mean"], "score": r["score"],
               "seed": bool(best_seed) and r["cid"] == best_seed["cid"],
               "selected": r["cid"] == rec.selected,
               "params": r.get("params"), "named": r.get("named"),
               "gain": r["score"] - best_seed["score"] if best_seed else math.nan,
               "vs_seed": relative_gain(r["score"], best_seed["score"], direction)
               if best_seed else math.nan}
        for k in COMPONENTS:
            row[k] = r["components"].get(k, math.nan)
        versus_seed.append(row)
    wall = summary.get("wall_seconds", math.nan)
    evaluation = summary.get("evaluation_seconds", math.nan)
    return {
        "run": run,
        "status": rec.status,
        "algorithm": rec.algorithm,
        "seed": rec.seed,
        "config": cfg,
        "clock": _clock(cfg),
        "tests": len(store.results(run)),
        "selected": selected["text"] if selected else None,
        "selected_cid": rec.selected,
        "params": selected.get("params") if selected else None,
        "selected_named": selected.get("named") if selected else None,
        "direction": direction,
        "space": space.name if space is not None else None,
        "gain_over_seed": (selected["score"] - best_seed["score"])
        if selected and best_seed else math.nan,
        "relative_gain_over_seed": relative_gain(selected["score"], best_seed["score"], direction)
        if selected and best_seed else math.nan,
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
        "stages": stages,
        "wall_seconds": wall,
        "evaluation_seconds": evaluation,
        "engine_seconds": _engine_seconds(summary, wall, evaluation),
        "engine_share": (_engine_seconds(summary, wall, evaluation) / wall
                         if math.isfinite(wall) and wall > 0 else math.nan),
        "firings": summary.get("firings"),
        "versus_seed": versus_seed,
        "per_candidate": per_candidate,
        "final_pool": [r["cid"] for r in final_pool],
        "yield": list(summary.get("yield") or []),
        "p_best": p_best,
        "selected_p_best": p_best.get(rec.selected, math.nan),
        "width_note": width_note(cfg, stages),
    }


def _engine_seconds(summary: dict, wall: float, evaluation: float) -> float:
    """The driver's own seconds (rules and store); never negative, never above wall."""
    engine = summary.get("engine_seconds")
    if engine is None:
        engine = wall - evaluation if math.isfinite(wall) and math.isfinite(evaluation) \
            else math.nan
    return min(max(0.0, engine), wall) if math.isfinite(engine) else math.nan


def _clock(cfg: dict) -> str | None:
    """What the run's charged time was (stereo objective's --time), or None if not known."""
    ev = cfg.get("evaluator") or {}
    mode = ev.get("time")
    if mode not in ("work", "cpu", "wall"):
        return None
    scale = ev.get("work_scale") or 1.0
    return Objective(time=mode, scale=float(scale)).clock()


def yield_table(rows: list[dict]) -> Table:
    """Each generating rule's yield (rules/turns.py gives turns by it): children made,
    children whose outcome is known, those better than their parent (paired on common
    tiles) and their mean paired gain."""
    table = Table(title="Yield of the generating rules (paired child - parent)")
    for col, just in (("group", "left"), ("rule", "left"), ("made", "right"),
                      ("known", "right"), ("better", "right"), ("gain", "right")):
        # Names fold rather than being cut; numbers never wrap.
        table.add_column(col, justify=just, no_wrap=just == "right", overflow="fold")
    for r in rows:
        gain = f"{r['gain'] / r['tested']:+.4f}" if r["tested"] else "–"
        table.add_row(r["group"], r["rule"], str(r["made"]), str(r["tested"]),
                      str(r["better"]), gain)
    return table


def _add_names(space, row: dict) -> None:
    """``params`` (name -> value) and ``named`` (name=value text) of a row, if the space reads it."""
    if space is None:
        return
    try:
        point = space.parse(row["text"])
    except ValueError:
        return
    row["params"] = space.by_name(point)
    row["named"] = space.named_text(point)


def width_note(cfg: dict, stages: list[dict]) -> str | None:
    """A line when the decision width is a sizeable share of a stage's tests, else None.

    With width K the rules decide K tests before any of their results are back; a stage
    whose guidance reads results (not round-robin) and that spent fewer than 2K tests
    was allocated mostly without its own results (bench/width.py measures what that
    costs on the analytic problem).
    """
    width = int(cfg.get("width") or 1)
    if width < 2:
        return None
    blind = [s for s in stages if s.get("guidance") != "round-robin"
             and 0 < s.get("spent", 0) < 2 * width]
    if not blind:
        return None
    names = ", ".join(f"{s['name']} ({s['spent']} tests)" for s in blind)
    return (f"Width {width}: {names} spent fewer than twice the width, so most of its tests "
            f"were decided before its own results came back; the answer may be worse than "
            f"at a smaller --width or a larger budget")


def _final_pool(store: Store, run: int, tested: list[dict]) -> list[dict]:
    """The tested candidates still in the pool at the end: those no rule retired."""
    gone = fates(store, run)
    return [r for r in tested if r["cid"] not in gone]


def fates(store: Store, run: int) -> dict[int, dict]:
    """Each retired candidate's fate: ``{"stage": s, "name": ..., "rank": k, "kept": n}``
    for a stage cut (rank k by score among the pool, only the top n kept) or
    ``{"failed": True, "tests": t}`` for a candidate dropped for failing.

    Read from the stored events (kind ``dropped``), never from notes: a stage cut
    retires in rank order (rules/scheduling.py ``carry_out_advance``).
    """
    out: dict[int, dict] = {}
    names = {s[0]: s[1] for s in store.stages(run)}
    kept_n = {s[0]: s[4] for s in store.stages(run)}
    rank_in_cut: dict[int, int] = {}
    for ev in store.events(run, "dropped"):
        if ev.rule == "drop_failing_candidate":
            out.setdefault(ev.cid, {"failed": True, "tests": ev.tests})
        elif ev.rule == "carry_out_advance":
            n = kept_n.get(ev.stage + 1, 0)
            k = rank_in_cut[ev.fire] = rank_in_cut.get(ev.fire, 0) + 1
            out.setdefault(ev.cid, {
                "stage": ev.stage, "name": names.get(ev.stage, f"stage {ev.stage}"),
                "rank": n + k, "kept": n, "tests": ev.tests})
    return out


def fate_line(fate: dict | None, *, selected: bool) -> str:
    """One line: kept (and selected), or dropped at stage s with rank k."""
    if fate is None:
        return "selected" if selected else "kept to the end of the run (in the last stage's pool)"
    if fate.get("failed"):
        return f"dropped after {fate['tests']} tests: its tests failed on most images"
    return (f"dropped at the end of {fate['name']} (after {fate['tests']} tests) with rank "
            f"{fate['rank']} by score; the top {fate['kept']} were kept")


def _fmt(v: float, spec: str = ".4g") -> str:
    return "–" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def _pct(v: float) -> str:
    return "–" if v is None or not math.isfinite(v) else f"{100 * v:+.1f}%"


class _Orient:
    """How a run's values read: a quality to maximise, or a value with a direction."""

    def __init__(self, direction: str | None):
        self.direction = direction or "quality"
        self.sign = -1.0 if self.direction == "minimize" else 1.0
        minimise = self.direction == "minimize"
        self.score = "cost" if minimise else "score"
        self.mean = "mean cost" if minimise else "mean"
        self.what = "cost" if minimise else ("value" if self.direction == "maximize" else "quality")

    def v(self, x: float) -> float:
        return self.sign * x + 0.0 if x is not None and math.isfinite(x) else math.nan

    def legend(self) -> str:
        return (f"{self.score}: {self.what} on the average test image, from a candidate + "
                f"image model of all results; {self.mean}: the sample mean over the images "
                "the candidate happened to see")


def relative_gain(score: float, seed: float, direction: str = "quality") -> float:
    """score / seed - 1, only where that ratio means something: a quality >= 0 with
    a seed clearly above zero (nan otherwise; show the difference instead)."""
    if direction != "quality" or not (math.isfinite(score) and math.isfinite(seed)):
        return math.nan
    if seed <= 0 or score < 0 or seed < 0.05 * max(abs(score), abs(seed)):
        return math.nan
    return score / seed - 1


def _params_text(r: dict, names: bool) -> str:
    return r.get("named") if names and r.get("named") else r["text"]


def print_report(console: Console, rep: dict, *, names: bool = False) -> None:
    """The report, laid out for ``console.width`` (never cutting a number or parameter)."""
    width = console.width

    def say(*objects, **kw):
        # Off a terminal a sentence stays one line (for grep); tables fit the width.
        if not console.is_terminal and all(isinstance(x, str) for x in objects):
            kw.setdefault("soft_wrap", True)
        console.print(*objects, **kw)

    o = _Orient(rep.get("direction"))
    sel = rep["selected"]
    say(f"[bold]Run {rep['run']}[/] ({rep['status']}, {rep['algorithm']}, seed "
                  f"{rep['seed']}): {rep['tests']} tests, {rep['candidates']} candidates")
    if sel:
        shown = rep.get("selected_named") if names and rep.get("selected_named") else sel
        head = f"Selected C{rep['selected_cid']} "
        pieces = wrap_params(shown, width - len(head))
        say(f"[bold green]{head}[/]" + pieces[0])
        for piece in pieces[1:]:
            say(" " * len(head) + piece)
        say(
            f"  {o.score} {_fmt(o.v(rep['estimate']))} ± {_fmt(rep['estimate_ci95'], '.2g')} "
            f"(95%, {rep['estimate_tests']} tests); {o.mean} {_fmt(o.v(rep['sample_mean']))}; "
            f"shrunk (Eq 4.10) {_fmt(o.v(rep['shrunk_estimate']))}")
        pool = rep.get("final_pool") or []
        pb = rep.get("selected_p_best", math.nan)
        say(f"  chosen by the goodness function (Eq 4.10: the "
            f"{'lowest' if o.sign < 0 else 'highest'} expected {o.what}) among the "
            f"{len(pool)} candidates of the last stage")
        if math.isfinite(pb) and pool:
            say(f"  confidence it is the best of the {len(pool)} candidates of the "
                          f"last stage: P = {pb:.2f} (Eq 4.18)")
    else:
        say("[bold red]No candidate selected[/]")
    bs = rep["best_seed"]
    if bs and not sel:
        say(f"Best seed C{bs['cid']} ({bs['origin']}): {o.score} {_fmt(o.v(bs['score']))} "
            f"over {bs['n']} tests")
    elif bs and bs["cid"] == rep["selected_cid"]:
        say(f"The selected is the best seed, C{bs['cid']} ({bs['origin']}): no generated "
            f"candidate did better")
    elif bs:
        gain = rep.get("gain_over_seed", math.nan)
        rel = rep.get("relative_gain_over_seed", math.nan)
        better = "lower" if o.direction == "minimize" else "higher"
        line = (f"Best seed C{bs['cid']} ({bs['origin']}): {o.score} {_fmt(o.v(bs['score']))} "
                f"over {bs['n']} tests; the selected is {_fmt(abs(gain), '.3g')} "
                f"{better if gain >= 0 else ('higher' if better == 'lower' else 'lower')}")
        if math.isfinite(rel):
            line += f" ({_pct(rel)})"
        say(line)
    say(f"  ({o.legend()})", style="dim")
    _top_table(console, rep, o, names, width)
    _versus_table(console, rep, o, names, width)
    if rep["stages"]:
        st = Table(title="Stages")
        for col in ("stage", "guidance", "planned tests", "spent", "n"):
            st.add_column(col, no_wrap=True)
        for s in rep["stages"]:
            st.add_row(s["name"], s["guidance"], str(s["tests"] if s["tests"] < 10**8 else "∞"),
                       str(s["spent"]), str(s["n"]))
        say(st)
    _budget_table(console, rep, names, width)
    if rep.get("yield"):
        say(yield_table(rep["yield"]))
    if rep["generated"]:
        say("Generated per rule: " + ", ".join(
            f"{k} ×{v}" for k, v in sorted(rep["generated"].items(), key=lambda kv: -kv[1])))
    else:
        say("Generated per rule: none")
    wall, busy = rep["wall_seconds"], rep["evaluation_seconds"]
    if math.isfinite(wall) and wall:
        engine = rep["engine_seconds"]
        if busy > wall:  # parallel workers: their busy time overlaps the driver's
            say(f"Wall time {wall:.2f}s; the workers were busy {busy:.2f}s in all "
                          f"({busy / wall:.1f} at once on average); engine and store "
                          f"{engine:.2f}s ({100 * rep['engine_share']:.1f}%), "
                          f"{rep['firings']} rule firings")
        else:
            say(f"Wall time {wall:.2f}s: evaluation {busy:.2f}s, engine and store "
                          f"{engine:.2f}s ({100 * rep['engine_share']:.1f}%), "
                          f"{rep['firings']} rule firings")
    if rep.get("clock"):
        say(f"Clock: {rep['clock']}")
    if rep.get("width_note"):
        say(rep["width_note"])


def _top_table(console, rep, o, names, width) -> None:
    cols = [Col("cid"), Col("origin", right=False, drop=4), Col("tests"), Col(o.score),
            Col("±95%"), Col(o.mean), Col("well-tested", right=False, drop=1)]
    comp = [k for k in ("density", "error", "time")
            if any(k in r["components"] for r in rep["top"])]
    cols += [Col(k, drop=3) for k in comp]
    rows, params, styles = [], [], []
    for r in rep["top"]:
        c = r["components"]
        rows.append([f"C{r['cid']}", r["origin"], str(r["n"]), _fmt(o.v(r["score"])),
                     _fmt(r["ci95"], ".2g"), _fmt(o.v(r["mean"])),
                     "yes" if r["well_tested"] else "", *(_fmt(c.get(k)) for k in comp)])
        mark = " (selected)" if r["cid"] == rep["selected_cid"] else ""
        params.append(_params_text(r, names) + mark)
        styles.append("bold" if mark else None)
    console.print(candidate_table("Top of the pool", cols, rows, params, width=width,
                                  styles=styles))


def _versus_table(console, rep, o, names, width) -> None:
    if not rep.get("versus_seed"):
        return
    comp = [k for k in COMPONENTS if any(math.isfinite(r.get(k, math.nan))
                                         for r in rep["versus_seed"])]
    cols = [Col("cid"), Col("tests"), Col(o.score), Col("vs seed"),
            *(Col(k, drop=1) for k in comp)]
    rows, params, styles = [], [], []
    for r in rep["versus_seed"]:
        mark = " (seed)" if r["seed"] else (" (selected)" if r["selected"] else "")
        rel = r.get("vs_seed", math.nan)
        gain = r.get("gain", math.nan)
        vs = _pct(rel) if math.isfinite(rel) else _fmt(o.v(gain), "+.3g")
        rows.append([f"C{r['cid']}", str(r["n"]), _fmt(o.v(r["score"])), vs,
                     *(_fmt(r[k]) for k in comp)])
        params.append(_params_text(r, names) + mark)
        styles.append("bold" if r["selected"] else None)
    console.print(candidate_table("Best candidates against the best seed", cols, rows, params,
                                  width=width, styles=styles))


def _budget_table(console, rep, names, width) -> None:
    if not rep.get("per_candidate"):
        return
    stage_names = {s["index"]: s["name"] for s in rep["stages"]}
    idx = sorted({k for r in rep["per_candidate"] for k in r["by_stage"]})
    cols = [Col("cid"), Col("tests"), *(Col(stage_names.get(k, str(k))) for k in idx),
            Col("P(best)")]
    rows, params = [], []
    shown = rep["per_candidate"][:15]
    for r in shown:
        p = rep.get("p_best", {}).get(r["cid"])
        rows.append([f"C{r['cid']}", str(r["tests"]),
                     *(str(r["by_stage"].get(k, "")) for k in idx),
                     "" if p is None else f"{p:.2f}"])
        params.append(_params_text(r, names))
    more = len(rep["per_candidate"]) - len(shown)
    console.print(candidate_table(
        "Budget per candidate (tests in each stage)", cols, rows, params, width=width,
        caption=f"{more} more candidates with fewer tests" if more > 0 else None))


def why_tree(store: Store, run: int, cid: int, *, names: bool = False) -> Tree:
    cand = store.candidate(run, cid)
    results = store.results(run, cid)
    n, mean, _ = _stats([r.quality for r in results])
    rec = store.run(run)
    o = _Orient(rec.config.get("direction"))
    space = space_of(rec)
    shown = cand.text
    if names and space is not None:
        shown = space.named_text(space.parse(cand.text))
    root = Tree(f"[bold]C{cid}[/] {shown}: {n} tests, {o.mean} {_fmt(o.v(mean))} "
                f"(run {run})")
    _origin(store, run, cand, root, depth=0)
    tests = root.add("[bold]why it was tested as often as it was[/]")
    per_stage: Counter = Counter()
    chosen = store.events(run, "chosen")
    if chosen:
        # One ``chosen`` event per test decided (engine/inference/host.py issue_test).
        stages = {s[0]: (s[1], s[2]) for s in store.stages(run)}
        for ev in chosen:
            if ev.cid == cid:
                per_stage[stages.get(ev.stage, (f"stage {ev.stage}", "?"))] += 1
    else:
        # A run stored before chosen events: the firings of the test decision.
        for f in store.firings(run, cid=cid, rule_prefix="decide_test"):
            stage = next((d for d in f.facts if d.get("fact") == "Stage"), {})
            per_stage[(stage.get("name", "?"), stage.get("guidance", "?"))] += 1
    for (name, guidance), k in per_stage.items():
        tests.add(f"{k} test(s) in {name}, chosen by {guidance} guidance")
    if not per_stage:
        tests.add("never chosen for a test")
    fate = fates(store, run).get(cid)
    line = fate_line(fate, selected=rec.selected == cid) if n else "never tested"
    if rec.selected == cid:
        rep = run_report(store, run)
        line += (f" by the goodness function (Eq 4.10) among the {len(rep['final_pool'])} "
                 f"candidates of the last stage: {o.score} {_fmt(o.v(rep['estimate']))} ± "
                 f"{_fmt(rep['estimate_ci95'], '.2g')} over {n} tests")
    if rec.selected and rec.selected != cid and n:
        line += f"; C{rec.selected} was selected"
    root.add(f"[bold]fate[/]: {line}")
    return root


def space_of(rec):
    """The run's parameter space: stored with the run, else the built-in one it names."""
    from knowledge_base.space import ParameterSpace

    desc = (rec.config or {}).get("space")
    if desc:
        try:
            return ParameterSpace.from_dict(desc)
        except (TypeError, ValueError, KeyError):
            return None
    algo = (rec.algorithm or "").split(" ")[0]
    ev = (rec.config or {}).get("evaluator", {})
    if algo == "sgbm":
        from engine.algorithms.sgbm import sgbm_space

        return sgbm_space()
    if algo in ("stereo", "edgel-stereo") or algo.startswith("edgel"):
        from engine.algorithms.registry import stereo_space

        return stereo_space(tune_matcher=bool(ev.get("tune_matcher")))
    return None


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
