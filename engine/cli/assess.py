"""Chapter 6 as commands on stored runs: ``teacher assess``, ``rescore`` and ``grid``.

    teacher assess [RUN] [--store FILE] [--workers N] [--top K] [--json]
    teacher rescore [RUN] --t0 10ms,30ms --emax 2.5,5 [--q 200] [--time work] [--json]
    teacher grid --t0 10ms,15ms --emax 2.5,5 --budget 200,400 [--assess] [-- TUNE OPTIONS]

``assess`` is table 6.4's full evaluation: every candidate of the run on every
tile of its database, then the selected candidate's true rank, the performance
loss (true best - selected) and the time gain (the run's tests against the
full evaluation's).  ``rescore`` is table 6.3: the recorded results under
other objectives, from their stored components, without running the matcher.
``grid`` is table 6.2: one run per t0 x e_max x budget into one store, and one
summary table.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import sys
from pathlib import Path

from rich.console import Console
from rich.table import Table

from engine.cli import options
from engine.cli.tune import cmd_tune
from engine.cli.tune import register as register_tune
from engine.report import assessment
from engine.report.summary import run_report
from knowledge_base.errors import UsageError
from knowledge_base.store import Store

DEFAULT_STORE = "teacher.db"


def _console() -> Console:
    probe = Console()
    return Console(highlight=False, width=None if probe.is_terminal else 80)


def _list(parse, what: str):
    def convert(text: str):
        items = [t.strip() for t in str(text).split(",") if t.strip()]
        if not items:
            raise argparse.ArgumentTypeError(f"{what} {text!r}: give one value or several "
                                             "separated by commas")
        try:
            return [parse(t) for t in items]
        except UsageError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    convert.__name__ = what
    return convert


def _budget(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise UsageError(f"budget {text!r} is not a whole number of tests") from None
    if value < 1:
        raise UsageError(f"budget {value} must be a positive number of tests")
    return value


def _store(path: str) -> Store:
    return Store.open(path, create=False)


def register(sub) -> None:
    p = sub.add_parser(
        "assess", help="every candidate of a run on every tile: true rank, loss, time gain "
                       "(table 6.4)",
        description="Table 6.4's full evaluation of a stored run: every candidate on every "
                    "tile of the run's database (cached in the store, resumable), then the "
                    "selected candidate's true rank, the performance loss (true best - "
                    "selected) and the time gain against the full evaluation.")
    p.add_argument("run", type=int, nargs="?", default=None, metavar="RUN",
                   help="run (default: the latest)")
    p.add_argument("--store", metavar="FILE", default=DEFAULT_STORE)
    p.add_argument("--workers", type=int, default=0, metavar="N",
                   help="measure in N processes (default 0: in this process)")
    g = p.add_argument_group("another database (held-out assessment; default: the run's own)")
    g.add_argument("--db", metavar="PATH", default=None,
                   help="assess on these scenes instead of the run's (e.g. held-back ones)")
    g.add_argument("--tile", "--tile-size", dest="tile_size", type=options._positive_int,
                   default=None, metavar="PX", help="tile size there (default: the run's)")
    g.add_argument("--tiles", type=options._positive_int, default=None, metavar="N",
                   help="use N of its tiles (default: all of them)")
    g.add_argument("--tile-seed", type=options._seed_int, default=None, metavar="S",
                   help="with --tiles: draw them at random with seed S")
    p.add_argument("--top", type=int, default=10, metavar="K",
                   help="candidates to list, best first (default 10; the selected one and "
                        "the best seed are always listed)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_assess)

    p = sub.add_parser(
        "rescore", help="a run's results under other t0 / e_max, without re-running (table 6.3)",
        description="Table 6.3's counterpart: re-score every recorded result of a run (and its "
                    "full assessment, if `teacher assess` made one) from the stored density, "
                    "error and time under each t0 x e_max, and show which candidate each "
                    "objective selects.")
    p.add_argument("run", type=int, nargs="?", default=None, metavar="RUN")
    p.add_argument("--store", metavar="FILE", default=DEFAULT_STORE)
    p.add_argument("--t0", type=_list(options.parse_duration, "t0"), default=None,
                   metavar="TIMES", help="time limits, e.g. 10ms,15ms,30ms (default: the run's)")
    p.add_argument("--emax", type=_list(options.parse_pixels, "e_max"), default=None,
                   metavar="PX", help="error cut-offs, e.g. 2.5,5,7.5 (default: the run's)")
    p.add_argument("--q", type=_list(options.parse_rate, "q"), default=None, metavar="RATE",
                   help="penalty steepness (default: the run's); one value")
    p.add_argument("--time", choices=("cpu", "wall", "work"), default=None,
                   help="charge this clock's recorded seconds (default: the run's own)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_rescore)

    p = sub.add_parser(
        "grid", help="runs over t0 x e_max x budget with one summary table (table 6.2)",
        description="Table 6.2's counterpart: one `teacher tune` run for every t0 x e_max x "
                    "budget into one store (cells already run are reused), then one table "
                    "of the selected candidates.  Options after `--` go to every tune run.")
    p.add_argument("--t0", type=_list(options.parse_duration, "t0"), required=True,
                   metavar="TIMES")
    p.add_argument("--emax", type=_list(options.parse_pixels, "e_max"), required=True,
                   metavar="PX")
    p.add_argument("--budget", type=_list(_budget, "budget"), required=True, metavar="N",
                   help="deadlines in tests, e.g. 200,400")
    p.add_argument("--store", metavar="FILE", default=DEFAULT_STORE)
    p.add_argument("--assess", action="store_true",
                   help="also assess every run fully and show each answer's true objective")
    p.add_argument("--workers", type=int, default=0, metavar="N",
                   help="processes for --assess (default 0)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("tune_args", nargs=argparse.REMAINDER, metavar="-- TUNE OPTIONS",
                   help="options for every run, e.g. -- --db ../shared/data --tile 64 "
                        "--time work")
    p.set_defaults(func=cmd_grid)


# ------------------------------------------------------------------ assess


def _fmt(v: float, spec: str = ".4f") -> str:
    return "–" if v is None or not math.isfinite(v) else format(v, spec)


def _json_clean(obj):
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _json_clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_clean(v) for v in obj]
    if hasattr(obj, "__dataclass_fields__"):
        return _json_clean(dict(vars(obj)))
    return obj


def cmd_assess(args) -> int:
    store = _store(args.store)
    if args.workers < 0:
        raise UsageError(f"--workers {args.workers}: give 0 (this process) or more")
    rec = assessment.resolve_run(store, args.run)
    overrides = database_overrides(args)

    def progress(done: int, total: int) -> None:
        if done == 0 and total and not args.json:
            print(f"assessing run {rec.run}: {total} candidates still to measure on every "
                  f"tile (cached in {args.store} as they finish)", file=sys.stderr)

    out = assessment.assess(store, rec.run, workers=args.workers, overrides=overrides,
                            progress=progress)
    store.close()
    if args.json:
        print(json.dumps(_json_clean(out), sort_keys=True))
        return 0
    print_assessment(_console(), out, top=args.top)
    return 0


def database_overrides(args) -> dict:
    """The run's evaluator options to replace: --db and its tile options, where given."""
    out: dict = {}
    if getattr(args, "db", None) is not None:
        out.update(db=str(Path(args.db).resolve()), tiles=None, tile_seed=None)
    for key in ("tile_size", "tiles", "tile_seed"):
        if getattr(args, key, None) is not None:
            out[key] = getattr(args, key)
    if out.get("tile_seed") is not None and out.get("tiles") is None:
        raise UsageError(f"--tile-seed {out['tile_seed']} draws a subset of tiles; give its "
                         "size with --tiles N as well")
    return out


def print_assessment(console: Console, out: dict, *, top: int = 10) -> None:
    rows = out["rows"]
    sel, best, seed = out["selected"], out["best"], out["best_seed"]
    keep = rows[:max(top, 0)]
    for extra in (sel, seed):
        if extra is not None and extra not in keep:
            keep.append(extra)
    where = f" on {out['database']}" if out.get("database") else ""
    table = Table(title=f"Table 6.4's full evaluation: run {out['run']}, "
                        f"{out['candidates']} candidates x {out['tiles']} tiles{where}",
                  title_justify="left")
    for name, justify in (("rank", "right"), ("cid", "right"), ("tests", "right"),
                          ("in run", "right"), ("truth", "right"), ("candidate", "left")):
        table.add_column(name, justify=justify, overflow="fold",
                         no_wrap=name != "candidate")
    for r in keep:
        mark = " selected" if sel is not None and r.cid == sel.cid else ""
        mark += " (best seed)" if seed is not None and r.cid == seed.cid else ""
        table.add_row(str(r.rank), f"C{r.cid}", str(r.tests), _fmt(r.in_run), _fmt(r.truth),
                      r.text + mark)
    console.print(table)
    if sel is None:
        console.print(f"run {out['run']} selected no candidate ({out['status']}); nothing "
                      "to judge")
        return
    lines = [
        f"selected C{sel.cid}: true rank {sel.rank} of {out['candidates']} candidates "
        f"(truth {_fmt(sel.truth)}; true best C{best.cid} {_fmt(best.truth)})",
        f"performance loss (true best - selected): {_fmt(out['loss'])} "
        f"({_fmt(100 * out['loss_share'], '.1f')}% of the best)",
        f"time gain: {out['tests']} tests against {out['full_tests']:,} for the full "
        f"evaluation ({_fmt(100 * out['time_gain'], '.1f')}% saved, "
        f"{_fmt(out['speedup'], '.1f')}x fewer)",
        f"in-run estimate {_fmt(sel.in_run)} vs truth {_fmt(sel.truth)} "
        f"(error {_fmt(out['estimate_error'], '+.4f')}); Spearman rank correlation, in-run "
        f"score vs truth over {out['spearman_over']} candidates with 2+ tests: "
        f"{_fmt(out['spearman'], '.2f')}",
    ]
    if seed is not None:
        lines.append(f"best seed by truth: C{seed.cid} {_fmt(seed.truth)} (rank {seed.rank}); "
                     f"selected vs it: {_fmt(sel.truth - seed.truth, '+.4f')}")
    for line in lines:
        console.print(line)


# ----------------------------------------------------------------- rescore


def cmd_rescore(args) -> int:
    store = _store(args.store)
    rec = assessment.resolve_run(store, args.run)
    ev = rec.config.get("evaluator") or {}
    t0s = args.t0 or [float(ev.get("t0", options.DEFAULT_T0))]
    emaxs = args.emax or [float(ev.get("emax", options.DEFAULT_EMAX))]
    qs = args.q or [float(ev.get("q", options.DEFAULT_Q))]
    if len(qs) != 1:
        raise UsageError("--q takes one value: the grid is t0 x e_max")
    grid = [(t0, qs[0], e) for t0 in t0s for e in emaxs]
    out = assessment.rescore_run(store, rec.run, grid, time=args.time)
    store.close()
    if args.json:
        cells = [{k: v for k, v in c.items() if k != "values"} for c in out["cells"]]
        print(json.dumps(_json_clean({**out, "cells": cells}), sort_keys=True))
        return 0
    console = _console()
    full = out["assessed_tiles"]
    table = Table(title=f"Table 6.3's counterpart: run {out['run']} re-scored "
                        f"({out['tests']} tests{f', {full} assessed tiles' if full else ''}; "
                        f"time {out['time']}, q {qs[0]:g}/s)", title_justify="left")
    table.add_column("t0", justify="right")
    for e in emaxs:
        table.add_column(f"e_max {e:g}", overflow="fold")
    by = {(c["t0"], c["e_max"]): c for c in out["cells"]}
    for t0 in t0s:
        row = [f"{1e3 * t0:g}ms"]
        for e in emaxs:
            c = by[(t0, e)]
            text = f"C{c['selected']} {c['selected_score']:.4f}"
            if "true_best" in c:
                text += (f" (truth {c['selected_truth']:.4f}, rank {c['true_rank']}; "
                         f"best C{c['true_best']} {c['true_best_value']:.4f})")
            row.append(text + f"\n{c['selected_text']}")
        table.add_row(*row)
    console.print(table)
    rule = _RULES.get(out["selection"], out["selection"])
    console.print(f"Each cell: the run's pick under that objective -- {rule} among the "
                  f"{out['pool']} candidates of its last stage, by their blocked scores "
                  "(quality on the average image) of the re-scored tests -- and that score"
                  + ("; truth = over every assessed tile." if full else
                     "; `teacher assess` first adds the truth."))
    return 0


_RULES = {"expected": "the highest expected quality (Eq 4.10)",
          "mean": "the best score", "p-best": "the highest P(best) (Eq 4.18)"}


# -------------------------------------------------------------------- grid


# Evaluator settings a run fills in when they are not given (the work clock's scale).
_FILLED = ("work_scale",)


def _same_run(rec, budget: int, cfg_evaluator: dict, ns) -> bool:
    c = rec.config
    stored = c.get("evaluator") or {}
    same_evaluator = all(stored.get(k) == v for k, v in cfg_evaluator.items()
                         if not (v is None and k in _FILLED))
    return (rec.status == "finished" and c.get("budget") == budget
            and c.get("seed") == ns.seed and c.get("strategy") == ns.strategy
            and c.get("stages") == ns.stages and same_evaluator
            and c.get("split") == ns.split and c.get("selection", "expected") == ns.selection
            and c.get("plan_noise", "raw") == ns.plan_noise)


def _tune_parser() -> argparse.ArgumentParser:
    """A parser of `teacher tune`'s options alone, for the grid's cells."""
    parser = argparse.ArgumentParser(prog="teacher")
    register_tune(parser.add_subparsers(dest="command"))
    return parser


def cmd_grid(args) -> int:
    rest = list(args.tune_args)
    if rest[:1] == ["--"]:
        rest = rest[1:]
    for bad in ("--t0", "--emax", "--budget", "--deadline", "--store", "--resume"):
        if any(a == bad or a.startswith(bad + "=") for a in rest):
            raise UsageError(f"{bad} is the grid's own option; give it before `--`")
    parser = _tune_parser()
    cells = []
    for t0 in args.t0:
        for e in args.emax:
            for b in args.budget:
                argv = ["tune", "--quiet", "--budget", str(b), "--t0", f"{t0}", "--emax",
                        f"{e}", "--store", args.store, *rest]
                said = io.StringIO()
                try:
                    with contextlib.redirect_stderr(said):
                        ns = parser.parse_args(argv)
                except SystemExit:
                    why = said.getvalue().strip().splitlines()
                    why = why[0].removeprefix("teacher: ").split(" (see ")[0] if why else ""
                    raise UsageError(f"grid: the tune options {' '.join(rest)!r} are not "
                                     f"valid for `teacher tune` ({why})") from None
                wanted = options.evaluator_settings(ns)
                run = None
                try:
                    with Store.open(args.store, create=False) as s:
                        run = next((r.run for r in reversed(s.runs())
                                    if _same_run(r, b, wanted, ns)), None)
                except UsageError:
                    run = None  # no store yet
                except Exception:  # noqa: BLE001 -- a damaged store is reported by tune below
                    run = None
                if run is None:
                    with contextlib.redirect_stdout(io.StringIO()):
                        cmd_tune(ns)
                    with Store.open(args.store, create=False) as s:
                        run = s.latest_run().run
                cells.append({"t0": t0, "e_max": e, "budget": b, "run": run})
    with Store.open(args.store, create=False) as s:
        for c in cells:
            rep = run_report(s, c["run"])
            c.update(selected=rep["selected_cid"], text=rep["selected"],
                     estimate=rep["estimate"], generated_order=rep["selected_cid"])
            if args.assess:
                out = assessment.assess(s, c["run"], workers=args.workers)
                sel = out["selected"]
                c.update(truth=sel.truth if sel else math.nan,
                         true_rank=sel.rank if sel else None, candidates=out["candidates"])
    if args.json:
        print(json.dumps(_json_clean({"store": args.store, "cells": cells}), sort_keys=True))
        return 0
    console = _console()
    table = Table(title=f"Table 6.2's counterpart: {len(cells)} runs in {args.store}",
                  title_justify="left")
    table.add_column("objective", no_wrap=True)
    for b in args.budget:
        table.add_column(f"{b} tests", overflow="fold")
    by = {(c["t0"], c["e_max"], c["budget"]): c for c in cells}
    for t0 in args.t0:
        for e in args.emax:
            row = [f"t0 {1e3 * t0:g}ms\ne_max {e:g}"]
            for b in args.budget:
                c = by[(t0, e, b)]
                head = f"run {c['run']}: C{c['selected']} {_fmt(c['estimate'])}"
                if args.assess:
                    head += f" (truth {_fmt(c['truth'])}, rank {c['true_rank']})"
                row.append(f"{head}\n{c['text']}")
            table.add_row(*row)
    console.print(table)
    console.print("Each cell: the run, its selected candidate (Cn: the n-th candidate of the "
                  "run, as the thesis's (n)) and its in-run estimate"
                  + ("; truth = its objective over every tile." if args.assess else "."))
    return 0
