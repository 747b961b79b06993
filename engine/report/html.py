"""A run's report as one self-contained HTML page, for sharing.

``write_html_report(out_dir, store, run, evaluator=...)`` writes
``run<N>.html`` into ``out_dir``: the terminal report (engine.report.summary, exported
by rich with inline styles), the plots of engine.report.plots and, for a stereo
evaluator, the section-6.1 pictures of the best seed against the selected
candidate on one tile (engine.report.pictures).  Every image is embedded as a base64
data URI, so the page can be mailed or attached as it is; the PNG files are
left beside it as well.
"""

from __future__ import annotations

import base64
import html
import io
import math
from pathlib import Path

from rich.console import Console

from engine.report import plots
from engine.report.summary import print_report, run_report
from knowledge_base.store import Store

_STYLE = """
body { font-family: sans-serif; margin: 2em auto; max-width: 1200px; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.15em; margin-top: 2em; }
figure { margin: 1em 0; } figcaption { font-size: 0.9em; color: #555; }
img { max-width: 100%; border: 1px solid #ddd; }
.report pre { font-size: 12px; line-height: 1.25; overflow-x: auto; }
"""


def _img(path: Path, caption: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return (f'<figure><img alt="{html.escape(caption)}" src="data:image/png;base64,{data}">'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>")


def write_html_report(out_dir: str | Path, store: Store, run: int, *, evaluator=None,
                      tile: str | None = None, strategy_replications: int = 400,
                      strategy_deadlines=(20, 40, 80), strategy_r: float | None = None) -> Path:
    """Write ``run<run>.html`` (and its PNGs) into ``out_dir``; return the page's path.

    ``evaluator`` supplies t0 and q for the penalty plot and, when it is a
    stereo evaluator, the tile pictures (``tile`` defaults to the first tile).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rep = run_report(store, run)
    console = Console(record=True, width=150, file=io.StringIO(), force_terminal=True,
                      color_system="truecolor")
    print_report(console, rep)
    report_html = console.export_html(inline_styles=True, code_format="<pre>{code}</pre>")

    sections: list[tuple[str, list[str]]] = []
    figs = [
        _img(plots.plot_progress(store, run, out / f"run{run}_progress.png"),
             "Best sample mean in the pool against tests spent; dashed: the best seed; "
             "dotted: stage boundaries."),
        _img(plots.plot_budget(store, run, out / f"run{run}_budget.png"),
             "Each candidate's tests over time, coloured by the stage that spent them."),
    ]
    objective = getattr(evaluator, "objective", None)
    if objective is not None and hasattr(objective, "t0"):
        shown = rep["versus_seed"]
        figs.append(_img(plots.plot_penalty(
            objective.t0, objective.q, out / f"run{run}_penalty.png",
            times=[r["time"] for r in shown], labels=[f"C{r['cid']}" for r in shown]),
            f"Time penalty p(t) of Eq 5.1 for t0 = {objective.t0:g} s, q = {objective.q:g}/s "
            "(fig 5.2), with the best candidates' mean charged time."))
    figs.append(_img(plots.plot_distribution(store, run, out / f"run{run}_distribution.png"),
                     "Empirical c.d.f. of the candidates' sample means and standard deviations "
                     "with normal fits (fig 4.7)."))
    pool = plots.pool_from_run(store, run)
    figs.append(_img(plots.plot_strategies(
        out / f"run{run}_strategies.png", pool, deadlines=strategy_deadlines,
        replications=strategy_replications, r=strategy_r),
        "Monte Carlo comparison of guidance strategies over deadlines "
        + ("for a normal model fitted to this run's candidates (fig 4.8)." if pool else
           "for f_mu = N(0, 1), sigma = 1 (fig 4.6).")))
    sections.append(("Plots", figs))

    if evaluator is not None and hasattr(evaluator, "db") and rep["selected"]:
        from engine.report.pictures import tile_pictures

        tile = tile or evaluator.images()[0]
        chosen = []
        bs = rep["best_seed"]
        if bs and bs["cid"] != rep["selected_cid"]:
            chosen.append((f"best seed C{bs['cid']} {bs['text']}", evaluator.space.parse(bs["text"])))
        chosen.append((f"selected C{rep['selected_cid']} {rep['selected']}",
                       evaluator.space.parse(rep["selected"])))
        pics = tile_pictures(evaluator, tile, chosen, out)
        names = ("The stereo pair (right view on the left) and the ground truth.",
                 "Left and right edge maps of every channel.",
                 ("Matched edgels by disparity, their error against ground truth, and the "
                  "nearest-neighbour disparity map."))
        sections.append((f"What the matcher saw on tile {tile}",
                         [_img(p, f"tile {tile}: {c}") for p, c in zip(pics, names)]))

    title = f"TEACHER run {run}"
    est = rep["estimate"]
    headline = (f"Selected C{rep['selected_cid']} {rep['selected']}, mean "
                f"{est:.4g}" if rep["selected"] and math.isfinite(est) else "No candidate selected")
    body = [f"<h1>{html.escape(title)}</h1>", f"<p>{html.escape(headline)}</p>",
            '<h2>Report</h2><div class="report">', _inner(report_html), "</div>"]
    for name, items in sections:
        body.append(f"<h2>{html.escape(name)}</h2>")
        body.extend(items)
    page = (f"<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>{html.escape(title)}"
            f"</title><style>{_STYLE}</style></head><body>\n" + "\n".join(body)
            + "\n</body></html>\n")
    path = out / f"run{run}.html"
    path.write_text(page, encoding="utf-8")
    return path


def _inner(page: str) -> str:
    """The body of a page rich exported (its own html/head dropped)."""
    start = page.find("<body>")
    end = page.rfind("</body>")
    return page[start + 6:end] if start >= 0 and end > start else page
