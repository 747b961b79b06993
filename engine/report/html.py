"""A run's report as one self-contained HTML page, for sharing.

``write_html_report(out_dir, store, run, evaluator=...)`` writes
``run<N>.html`` into ``out_dir``: the report of engine.report.summary as real HTML
tables (full parameter strings, columns sortable by a click on their header,
a few lines of inline JavaScript), the plots of engine.report.plots and, for a stereo
evaluator, the section-6.1 pictures of the best seed against the selected
candidate on one tile (engine.report.pictures).  Every image is embedded as a base64
data URI, so the page can be mailed or attached as it is; the PNG files are
left beside it as well.
"""

from __future__ import annotations

import base64
import html
import math
from pathlib import Path

from engine.report import plots
from engine.report.summary import COMPONENTS, _fmt, _Orient, _pct, run_report
from knowledge_base.store import Store

_STYLE = """
body { font-family: sans-serif; margin: 2em auto; max-width: 1200px; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.15em; margin-top: 2em; }
figure { margin: 1em 0; } figcaption { font-size: 0.9em; color: #555; }
img { max-width: 100%; border: 1px solid #ddd; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; font-size: 13px; }
th, td { border: 1px solid #ccc; padding: 2px 8px; }
th { background: #f0f0f0; cursor: pointer; user-select: none; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
td.txt { text-align: left; font-family: monospace; }
tr.selected { font-weight: bold; background: #eaf6ea; }
tr.seed { background: #f3f3fb; }
code.params { font-size: 1.05em; }
.legend { color: #555; font-size: 0.9em; }
"""


def _img(path: Path, caption: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return (f'<figure><img alt="{html.escape(caption)}" src="data:image/png;base64,{data}">'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>")


def write_html_report(out_dir: str | Path, store: Store, run: int, *, evaluator=None,
                      tile: str | None = None, strategy_replications: int = 400,
                      strategy_deadlines=None, strategy_r: float | None = None) -> Path:
    """Write ``run<run>.html`` (and its PNGs) into ``out_dir``; return the page's path.

    ``evaluator`` supplies t0 and q for the penalty plot and, when it is a
    stereo evaluator, the tile pictures (``tile`` defaults to the first tile).
    ``strategy_deadlines`` default to deadlines around the run's own budget.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rep = run_report(store, run)
    o = _Orient(rep.get("direction"))

    figs = [_img(p, c) for p, c in plots.run_figures(
        store, run, out, evaluator=evaluator, rep=rep, strategy_deadlines=strategy_deadlines,
        strategy_replications=strategy_replications, strategy_r=strategy_r)]
    sections: list[tuple[str, list[str]]] = [("Plots", figs)]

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
    body = [f"<h1>{_e(title)}</h1>", _summary(rep, o)]
    body += _tables(rep, o)
    for name, items in sections:
        body.append(f"<h2>{_e(name)}</h2>")
        body.extend(items)
    page = (f"<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>{_e(title)}"
            f"</title><style>{_STYLE}</style></head><body>\n" + "\n".join(body)
            + f"\n<script>{_SORT_JS}</script>\n</body></html>\n")
    path = out / f"run{run}.html"
    path.write_text(page, encoding="utf-8")
    return path


def _e(x) -> str:
    return html.escape(str(x))


def _summary(rep: dict, o: _Orient) -> str:
    parts = [f"<p>{_e(rep['status'])} run of {_e(rep['algorithm'])}, seed {_e(rep['seed'])}: "
             f"{rep['tests']} tests, {rep['candidates']} candidates.</p>"]
    if rep["selected"]:
        parts.append(
            f'<p class="headline">Selected <b>C{rep["selected_cid"]}</b> '
            f'<code class="params">{_e(rep["selected"])}</code>: {o.score} '
            f"<b>{_fmt(o.v(rep['estimate']))}</b> ± {_fmt(rep['estimate_ci95'], '.2g')} "
            f"(95%, {rep['estimate_tests']} tests); {o.mean} {_fmt(o.v(rep['sample_mean']))}; "
            f"shrunk (Eq 4.10) {_fmt(o.v(rep['shrunk_estimate']))}.</p>")
        if rep.get("params"):
            rows = _flat(rep["params"])
            parts.append('<table class="byname"><thead><tr><th>parameter</th><th>value</th>'
                         "</tr></thead><tbody>" + "".join(
                             f"<tr><td>{_e(k)}</td><td>{_e(v)}</td></tr>" for k, v in rows)
                         + "</tbody></table>")
        pb = rep.get("selected_p_best", math.nan)
        if math.isfinite(pb) and rep.get("final_pool"):
            parts.append(f"<p>Confidence it is the best of the {len(rep['final_pool'])} "
                         f"candidates of the last stage: P = {pb:.2f} (Eq 4.18).</p>")
    else:
        parts.append("<p><b>No candidate selected.</b></p>")
    bs = rep["best_seed"]
    if bs:
        rel = rep.get("relative_gain_over_seed", math.nan)
        gain = rep.get("gain_over_seed", math.nan)
        parts.append(f"<p>Best seed C{bs['cid']} <code>{_e(bs['text'])}</code> ({_e(bs['origin'])}):"
                     f" {o.score} {_fmt(o.v(bs['score']))} over {bs['n']} tests; the selected "
                     f"differs by {_fmt(o.v(gain), '+.3g')}"
                     + (f" ({_pct(rel)})" if math.isfinite(rel) else "") + ".</p>")
    parts.append(f'<p class="legend">{_e(o.legend())}.</p>')
    return "\n".join(parts)


def _flat(params: dict) -> list[tuple[str, object]]:
    out = []
    for k, v in params.items():
        if k == "channels":
            for i, ch in enumerate(v, 1):
                out.extend((f"channel {i} {name}", x) for name, x in ch.items())
        else:
            out.append((k, v))
    return out


def _table(title: str, header: list[str], rows: list[list], *, mark: list[str] | None = None,
           caption: str | None = None) -> str:
    numeric = [all(_is_num(r[k]) for r in rows if r[k] not in ("", "–")) for k in range(len(header))]
    head = "".join(f'<th data-num="{int(n)}" title="sort by {_e(h)}">{_e(h)}</th>'
                   for h, n in zip(header, numeric))
    body = []
    for i, r in enumerate(rows):
        cls = f' class="{mark[i]}"' if mark and mark[i] else ""
        cells = "".join(f'<td class="{"num" if numeric[k] else "txt"}">{_e(c)}</td>'
                        for k, c in enumerate(r))
        body.append(f"<tr{cls}>{cells}</tr>")
    cap = f"<caption>{_e(caption)}</caption>" if caption else ""
    return (f"<h2>{_e(title)}</h2>\n<table class=\"sortable\">{cap}<thead><tr>{head}</tr></thead>"
            f"<tbody>{''.join(body)}</tbody></table>")


def _is_num(x) -> bool:
    try:
        float(str(x).rstrip("%"))
        return True
    except ValueError:
        return False


def _tables(rep: dict, o: _Orient) -> list[str]:
    out = []
    comp = [k for k in ("density", "error", "accuracy", "time")
            if any(k in r["components"] for r in rep["top"])]
    rows, mark = [], []
    for r in rep["top"]:
        c = r["components"]
        rows.append([f"C{r['cid']}", r["text"], r["origin"], r["n"], _fmt(o.v(r["score"])),
                     _fmt(r["ci95"], ".2g"), _fmt(o.v(r["mean"])),
                     "yes" if r["well_tested"] else "", *(_fmt(c.get(k)) for k in comp)])
        mark.append("selected" if r["cid"] == rep["selected_cid"] else "")
    out.append(_table("Top of the pool", ["cid", "parameters", "origin", "tests", o.score,
                                          "±95%", o.mean, "well-tested", *comp], rows, mark=mark))
    if rep.get("versus_seed"):
        comp = [k for k in COMPONENTS if any(math.isfinite(r.get(k, math.nan))
                                             for r in rep["versus_seed"])]
        rows, mark = [], []
        for r in rep["versus_seed"]:
            rel = r.get("vs_seed", math.nan)
            vs = _pct(rel) if math.isfinite(rel) else _fmt(o.v(r.get("gain", math.nan)), "+.3g")
            rows.append([f"C{r['cid']}", r["text"], r["n"], _fmt(o.v(r["score"])), vs,
                         *(_fmt(r[k]) for k in comp)])
            mark.append("selected" if r["selected"] else ("seed" if r["seed"] else ""))
        out.append(_table("Best candidates against the best seed",
                          ["cid", "parameters", "tests", o.score, "vs seed", *comp], rows,
                          mark=mark))
    if rep["stages"]:
        out.append(_table("Stages", ["stage", "guidance", "planned tests", "spent", "n"], [
            [s["name"], s["guidance"], s["tests"] if s["tests"] < 10**8 else "∞", s["spent"],
             s["n"]] for s in rep["stages"]]))
    if rep.get("per_candidate"):
        names = {s["index"]: s["name"] for s in rep["stages"]}
        idx = sorted({k for r in rep["per_candidate"] for k in r["by_stage"]})
        rows = []
        for r in rep["per_candidate"]:
            p = rep.get("p_best", {}).get(r["cid"])
            rows.append([f"C{r['cid']}", r["text"], r["tests"],
                         *(r["by_stage"].get(k, "") for k in idx),
                         "" if p is None else f"{p:.2f}"])
        out.append(_table("Budget per candidate (tests in each stage)",
                          ["cid", "parameters", "tests", *(names.get(k, str(k)) for k in idx),
                           "P(best)"], rows))
    if rep["generated"]:
        out.append("<p>Generated per rule: " + _e(", ".join(
            f"{k} ×{v}" for k, v in sorted(rep["generated"].items(), key=lambda kv: -kv[1])))
            + "</p>")
    return out


# Click a header to sort its table by that column; again to reverse.
_SORT_JS = """
document.querySelectorAll('table.sortable').forEach(function (table) {
  table.querySelectorAll('th').forEach(function (th, col) {
    th.addEventListener('click', function () {
      var body = table.tBodies[0];
      var rows = Array.prototype.slice.call(body.rows);
      var num = th.dataset.num === '1';
      var dir = th.dataset.dir === 'asc' ? -1 : 1;
      th.dataset.dir = dir === 1 ? 'asc' : 'desc';
      function key(row) {
        var t = row.cells[col].textContent.replace('%', '');
        if (!num) return t;
        var v = parseFloat(t);
        return isNaN(v) ? -Infinity : v;
      }
      rows.sort(function (a, b) {
        var x = key(a), y = key(b);
        return (x < y ? -1 : x > y ? 1 : 0) * dir;
      });
      rows.forEach(function (r) { body.appendChild(r); });
    });
  });
});
"""
