"""``teacher evaluate`` and ``teacher db``: test one candidate, look at a database.

    teacher evaluate CANDIDATE [--db PATH] [--t0 10ms --q 300 --emax 5] [--json]
    teacher db [PATH] [--tile 128] [--json]

``evaluate`` runs the candidate (``seed5`` or ``2.4-2.0-5.0/1.7-2.0-5.0``) on
every tile and prints one row per tile and the objective O(P) of Eq 5.3;
``--json`` prints one object ``{"candidate", "database", "objective_params",
"objective", "tiles": [...]}`` instead.  ``db`` lists the scenes, their sizes,
disparity ranges, search ranges and tiles.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from rich.console import Console
from rich.table import Table

from engine.algorithms.builder import describe
from engine.algorithms.stereo import DatabaseSpec
from engine.cli.candidates import add_candidate_source, evaluator_for_candidates, resolve
from engine.cli.options import add_database_arguments, add_objective_arguments
from stereo.database import TILE
from stereo.objective import objective


def register(subparsers: argparse._SubParsersAction) -> None:
    ev = subparsers.add_parser(
        "evaluate", help="test one candidate on every tile and print the objective",
        description="Run the edgel matcher with CANDIDATE on every tile of the database and "
                    "print per-tile density, error, accuracy, time and q, and O(P) (Eq 5.3).",
    )
    ev.add_argument("candidate", metavar="CANDIDATE",
                    help="seed1..seed7, sigma-low-high per channel joined by '/', "
                         "e.g. 2.4-2.0-5.0/1.7-2.0-5.0/1.0-2.0-5.0, or C<id> of the store")
    add_candidate_source(ev)
    add_database_arguments(ev)
    add_objective_arguments(ev)
    ev.add_argument("--json", action="store_true", help="print one JSON object")
    ev.set_defaults(func=run_evaluate)

    db = subparsers.add_parser(
        "db", help="summarise an image database",
        description="List the scenes of a database (a scene folder or a folder of them; "
                    "default the built-in motorcycle pair) with sizes, disparity ranges and tiles.",
    )
    db.add_argument("path", metavar="PATH", nargs="?", default=None,
                    help="scene folder or folder of scene folders (default: built-in)")
    db.add_argument("--tile-size", "--tile", dest="tile_size", metavar="PX", type=int,
                    default=TILE,
                    help=f"side of a test image in pixels (default {TILE})")
    db.add_argument("--json", action="store_true", help="print one JSON object")
    db.set_defaults(func=run_db)


def _finite(value: float) -> float | None:
    return value if isinstance(value, (int, float)) and math.isfinite(value) else None


def _console() -> Console:
    return Console(width=None if sys.stdout.isatty() else 120, highlight=False)


def run_evaluate(args: argparse.Namespace) -> int:
    evaluator = evaluator_for_candidates(args, (args.candidate,), open_now=False)
    _, params = resolve(args.candidate, evaluator.space, args)  # fails before any reading
    text = evaluator.space.format(params)
    records = []
    for image in evaluator.images():
        m = evaluator.evaluate(params, image)
        c, d = m.components, m.diagnostics
        records.append({
            "tile": image,
            "edgels": int(d.get("edgels", 0)),
            "matched": int(d.get("matched_pixels", 0)),
            "ambiguous": int(d.get("ambiguous", 0)),
            "dissimilar": int(d.get("dissimilar", 0)),
            "density": c.get("density", 0.0),
            "error": _finite(c.get("error", math.inf)),
            "accuracy": c.get("accuracy", 0.0),
            "time": m.seconds,
            "penalty": c.get("penalty", 0.0),
            "q": m.quality,
            "failure": m.failure,
            "channels": [
                {k: int(d.get(f"ch{i}.{k}", 0)) for k in
                 ("edgels", "matched", "ambiguous", "dissimilar")}
                | {"seconds": d.get(f"ch{i}.seconds", 0.0)}
                for i in range(1, int(d.get("channels", 0)) + 1)
            ],
        })
    score = objective(r["q"] for r in records)
    obj = getattr(evaluator, "objective", None)
    if args.json:
        print(json.dumps({
            "candidate": text,
            "database": _describe(evaluator),
            "objective_params": None if obj is None else {
                "t0": obj.t0, "q": obj.q, "e_max": obj.e_max, "time": obj.time,
                "work_scale": obj.scale, "probes": obj.probes},
            "clock": None if obj is None else obj.clock(),
            "objective": score,
            "tiles": records,
        }, indent=None))
        return 0
    if obj is None:  # a user's algorithm: its own quality, no stereo objective
        return _print_user(evaluator, text, records, score)
    unit = "s" if obj.time != "work" else "s (work)"
    table = Table(title=f"{text} on {_describe(evaluator)}", title_justify="left")
    for name, justify in (("tile", "left"), ("edgels", "right"), ("matches", "right"),
                          ("ambig.", "right"), ("density", "right"), ("error px", "right"),
                          ("accuracy", "right"), (f"time ms ({obj.time})", "right"),
                          ("p(t)", "right"), ("q", "right")):
        table.add_column(name, justify=justify)
    for r in records:
        table.add_row(
            r["tile"], str(r["edgels"]), str(r["matched"]), str(r["ambiguous"]),
            f"{r['density']:.4f}", "-" if r["error"] is None else f"{r['error']:.2f}",
            f"{r['accuracy']:.3f}", f"{1e3 * r['time']:.2f}", f"{r['penalty']:.3f}",
            f"{r['q']:.5f}" if not r["failure"] else f"failed: {r['failure']}",
        )
    console = _console()
    console.print(table)
    console.print(
        f"objective O(P) = {score:.5f}  (mean q over {len(records)} tiles; "
        f"t0 = {1e3 * obj.t0:g}ms, q = {obj.q:g}/s, e_max = {obj.e_max:g}px, time = {obj.time}"
        f"{f', {obj.probes} probes' if obj.probes else ''}; time unit {unit})"
    )
    console.print(f"clock: {obj.clock()}")
    return 0


def _print_user(evaluator, text: str, records: list[dict], score: float) -> int:
    table = Table(title=f"{text} on {_describe(evaluator)}", title_justify="left")
    for name in ("image", "time ms", "q"):
        table.add_column(name, justify="left" if name == "image" else "right")
    for r in records:
        table.add_row(r["tile"], f"{1e3 * r['time']:.2f}",
                      f"{r['q']:.5f}" if not r["failure"] else f"failed: {r['failure']}")
    console = _console()
    console.print(table)
    console.print(f"objective = {score:.5f}  (mean quality over {len(records)} images)")
    return 0


def _describe(evaluator) -> str:
    db = getattr(evaluator, "database", None)
    if db is None:
        return describe(evaluator)
    return db.describe() if isinstance(db, DatabaseSpec) else "in-memory database"


def run_db(args: argparse.Namespace) -> int:
    spec = DatabaseSpec(path=args.path, tile_size=args.tile_size)
    db = spec.open()
    rows = []
    for s in db.scenes:
        lo, hi = s.disparity_range
        h, w = s.shape
        rows.append({
            "scene": s.name, "width": w, "height": h, "known": s.known_fraction,
            "disparity_min": lo, "disparity_max": hi, "search": s.search,
            "tiles": sum(1 for t in db.tiles if t.scene == s.name), "source": s.source,
        })
    if args.json:
        print(json.dumps({"database": spec.describe(), "tiles": len(db.tiles),
                          "tile_size": db.tile_size, "scenes": rows}))
        return 0
    table = Table(title=f"{spec.describe()}: {len(db.scenes)} scenes, {len(db.tiles)} tiles",
                  title_justify="left")
    for name in ("scene", "size", "known GT", "disparity px", "search px", "tiles", "ground truth"):
        table.add_column(name, justify="left" if name in ("scene", "ground truth") else "right")
    for r in rows:
        table.add_row(r["scene"], f"{r['width']}x{r['height']}", f"{100 * r['known']:.1f}%",
                      f"{r['disparity_min']:.1f}-{r['disparity_max']:.1f}", str(r["search"]),
                      str(r["tiles"]), r["source"])
    _console().print(table)
    return 0
