"""`teacher compare`, `teacher picture`, `teacher plots`: convince yourself the result is better.

    teacher compare A B [--db PATH] [objective options] [--store FILE --run RUN] [--json]
    teacher picture CANDIDATE [--vs OTHER] [--tile ID] [--out DIR] [--db PATH]
    teacher plots [RUN] [--store FILE] [--out DIR] [--t0 10ms --q 300]

A candidate is a seed name (``seed5``), a candidate string
(``2.4-2.0-5.0/1.7-2.0-5.0``) or ``C41``, a candidate of a run in the store
(the latest run unless ``--run`` is given).
"""

from __future__ import annotations

import json
import math

import numpy as np
from rich.console import Console
from rich.table import Table

from engine.algorithms.builder import describe
from engine.cli import options
from engine.cli.candidates import add_candidate_source, evaluator_for_candidates, resolve
from knowledge_base.errors import UsageError
from knowledge_base.store import Store

DEFAULT_STORE = "teacher.db"


def register(sub) -> None:
    p = sub.add_parser("compare", help="test two candidates on every tile; paired test",
                       description="Evaluate A and B on every tile of the database and print "
                                   "the per-tile difference of q with a paired t-test and a "
                                   "Wilcoxon signed-rank test.")
    p.add_argument("a", metavar="A", help="seed name, candidate string or C<id> from the store")
    p.add_argument("b", metavar="B", help="the other candidate")
    add_candidate_source(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    options.add_database_arguments(p)
    options.add_objective_arguments(p)
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("picture", help="pictures of what the matcher saw on one tile (6.1)",
                       description="Write PNGs of the stereo pair, the edge maps of every "
                                   "channel, the matched edgels by disparity, their error and "
                                   "the nearest-neighbour disparity map.")
    p.add_argument("candidate", metavar="CANDIDATE")
    p.add_argument("--vs", metavar="OTHER", default=None, help="draw another candidate beside it")
    p.add_argument("--tile", metavar="ID", default=None,
                   help="tile id, e.g. motorcycle@64,128 (default: the first; see `teacher db`)")
    p.add_argument("--out", metavar="DIR", default="pictures", help="output folder (default pictures)")
    add_candidate_source(p)
    options.add_database_arguments(p)
    options.add_objective_arguments(p)
    p.set_defaults(func=cmd_picture)

    p = sub.add_parser("plots", help="plots of a run: progress, budget, parameters, fig 4.6/4.7",
                       description="Write PNG plots of a run in the store: the incumbent, the "
                                   "budget, the time penalty (stereo objectives only), figs "
                                   "4.6-4.8 at deadlines around the run's budget, quality "
                                   "against each parameter, parameter importance and, for the "
                                   "edgel matcher, score by channel count.")
    p.add_argument("run", type=int, nargs="?", default=None, metavar="RUN")
    p.add_argument("--store", metavar="FILE", default=DEFAULT_STORE)
    p.add_argument("--out", metavar="DIR", default="plots", help="output folder (default plots)")
    p.add_argument("--replications", type=int, default=400,
                   help="Monte Carlo replications per point of the strategy plot (default 400)")
    options.add_objective_arguments(p)
    p.set_defaults(func=cmd_plots)


def paired_tests(a: np.ndarray, b: np.ndarray) -> dict:
    """Mean difference a - b with a paired t-test and a Wilcoxon signed-rank test."""
    from scipy import stats  # ~0.5 s to import: only the commands that test pairs pay it

    d = a - b
    out = {"pairs": int(d.size), "mean_difference": float(d.mean()) if d.size else math.nan,
           "t": math.nan, "t_p": math.nan, "wilcoxon": math.nan, "wilcoxon_p": math.nan}
    if d.size >= 2 and np.any(d != d[0]):
        t = stats.ttest_rel(a, b)
        out["t"], out["t_p"] = float(t.statistic), float(t.pvalue)
    if d.size >= 1 and np.any(d != 0):
        w = stats.wilcoxon(a, b)
        out["wilcoxon"], out["wilcoxon_p"] = float(w.statistic), float(w.pvalue)
    return out


def cmd_compare(args) -> int:
    evaluator = evaluator_for_candidates(args, (args.a, args.b))
    (la, pa), (lb, pb) = (resolve(args.a, evaluator.space, args),
                          resolve(args.b, evaluator.space, args))
    rows = []
    for tile in evaluator.images():
        ma, mb = evaluator.evaluate(pa, tile), evaluator.evaluate(pb, tile)
        rows.append({"tile": tile, "a": ma.quality, "b": mb.quality,
                     "difference": ma.quality - mb.quality,
                     "failure": ma.failure or mb.failure})
    qa = np.array([r["a"] for r in rows])
    qb = np.array([r["b"] for r in rows])
    test = paired_tests(qa, qb)
    if args.json:
        print(json.dumps(_clean({"a": la, "b": lb, "per_tile": rows, "objective_a": float(qa.mean()),
                                 "objective_b": float(qb.mean()), **test}), sort_keys=True))
        return 0
    console = Console(highlight=False)
    table = Table(title=f"A = {la}   B = {lb}")
    for col in ("tile", "q(A)", "q(B)", "A − B"):
        table.add_column(col, justify="left" if col == "tile" else "right")
    for r in rows:
        d = r["difference"]
        table.add_row(r["tile"], f"{r['a']:.4g}", f"{r['b']:.4g}", f"{d:+.4g}",
                      style="green" if d > 0 else ("red" if d < 0 else None))
    console.print(table)
    wins = int((qa > qb).sum())
    console.print(f"O(A) = {qa.mean():.4g}, O(B) = {qb.mean():.4g}; mean difference "
                  f"{test['mean_difference']:+.4g} over {test['pairs']} tiles "
                  f"(A better on {wins}, B on {int((qb > qa).sum())})")
    console.print(f"paired t-test: t = {_f(test['t'])}, p = {_f(test['t_p'])}; "
                  f"Wilcoxon signed-rank: W = {_f(test['wilcoxon'])}, p = {_f(test['wilcoxon_p'])}")
    return 0


def cmd_picture(args) -> int:
    from engine.report.pictures import tile_pictures

    evaluator = evaluator_for_candidates(args, (args.candidate, args.vs))
    if not hasattr(evaluator, "db"):
        raise UsageError(f"picture draws tiles of a stereo database; {describe(evaluator)} "
                         f"has none (use `teacher evaluate` or `teacher compare`)")
    chosen = [resolve(args.candidate, evaluator.space, args)]
    if args.vs:
        chosen.append(resolve(args.vs, evaluator.space, args))
    tiles = evaluator.images()
    tile = args.tile or tiles[0]
    if tile not in tiles:
        raise UsageError(f"no tile {tile!r} in this database; tiles: {', '.join(tiles[:6])}"
                         + (" …" if len(tiles) > 6 else ""))
    for path in tile_pictures(evaluator, tile, chosen, args.out):
        print(path)
    return 0


def cmd_plots(args) -> int:
    from engine.report import plots
    from engine.report.summary import run_report

    store = Store.open(args.store, create=False)
    try:
        run = args.run if args.run is not None else store.latest_run().run
        store.run(run)
        objective = options.objective_from_args(args)
        # The penalty curve only for the built-in stereo objectives; t0 and q as given.
        figs = plots.run_figures(store, run, args.out, rep=run_report(store, run),
                                 strategy_replications=args.replications,
                                 t0=objective.t0, q=objective.q)
    finally:
        store.close()
    for p, _caption in figs:
        print(p)
    return 0


def _f(v: float) -> str:
    return "–" if not math.isfinite(v) else f"{v:.3g}"


def _clean(obj):
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_clean(v) for v in obj]
    return obj
