"""Command-line options shared by every subcommand that tests candidates.

``teacher evaluate`` and ``teacher tune`` take the same database and objective
options, parsed and validated here once:

    --db PATH        a scene folder or a folder of scene folders (default: built-in)
    --tile-size PX   side of a test image (default 128, the thesis's); also --tile PX
                     where the command has no --tile ID of its own
    --tiles N        keep N tiles spread evenly over the database (default: all)
    --tile-seed S    with --tiles: draw the N tiles at random with seed S instead
                     (a fixed random subset; stored with a run, so a resume is exact)
    --t0 TIME        time limit of Eq 5.1 (default 15ms); 30ms, 2s, 1.5min, 500us
    --q RATE         steepness of Eq 5.1 in 1/second (default 200); 200, 200/s, 0.2/ms
    --emax PX        error at which accuracy reaches 0 (default 5 px)
    --time MODE      work (default; deterministic, seconds of this machine), cpu or wall
    --probes K       score K fixed probe points per tile instead of every match

Why t0 = 15 ms and q = 200/s: the thesis's runs (table 6.2) put t0 near the
time of a typical three-channel candidate (60 s at 20 s a channel) with
q t0 = 3, so the penalty trades speed against density instead of being 1 for
everyone.  Our matcher takes 1.5-3 ms per 128x128 tile and channel (seed 5: 6-8 ms
of CPU on the 2-vCPU development machine, 10 ms when it is busy), so t0 =
15 ms with q t0 = 3 keeps that shape: p = 0.92 at 5 ms, 0.87 at 7 ms, 0.77 at
10 ms, 0.52 at 15 ms, 0.13 at 25 ms -- a fifth channel has to buy its time
with density, and a busy CI machine does not zero everyone.  The default clock,
``--time work``, charges the matcher's deterministic work count in seconds of
this machine (stereo/clock.py): the same candidate on the same tile always costs
the same, however busy the machine is.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from engine.algorithms import builder
from engine.algorithms.stereo import DEFAULT_EMAX, DEFAULT_Q, DEFAULT_T0
from knowledge_base.errors import UsageError
from knowledge_base.units import parse_duration, parse_pixels, parse_rate
from stereo import Objective
from stereo.clock import machine_calibration
from stereo.database import TILE
from stereo.objective import TIME_MODES

# Re-exported: the options' defaults and parsers.
__all__ = ["DEFAULT_EMAX", "DEFAULT_Q", "DEFAULT_T0", "parse_duration", "parse_pixels", "parse_rate"]

def _argtype(fn):
    def convert(text: str):
        try:
            return fn(text)
        except UsageError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    convert.__name__ = fn.__name__.replace("parse_", "")
    return convert


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be at least 1")
    return value


def _seed_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be 0 or more")
    return value


# A test image smaller than this holds too few edgels to score; larger is no tile.
MIN_TILE, MAX_TILE = 16, 4096


def _tile_side(text: str) -> int:
    value = _positive_int(text)
    if not MIN_TILE <= value <= MAX_TILE:
        raise argparse.ArgumentTypeError(f"{text!r}: give a side from {MIN_TILE} to "
                                         f"{MAX_TILE} px")
    return value


def add_database_arguments(parser: argparse.ArgumentParser) -> None:
    """--db, --tile-size (or --tile), --tiles, --tile-seed."""
    g = parser.add_argument_group("image database")
    g.add_argument("--db", metavar="PATH", default=None,
                   help="a scene folder or a folder holding scene folders at any depth, e.g. "
                        "../shared/data for every shared scene (default: the built-in "
                        "motorcycle pair from scikit-image)")
    # `teacher picture` has a --tile ID of its own; elsewhere --tile PX is the size.
    names = ["--tile-size"] if "--tile" in parser._option_string_actions else \
        ["--tile-size", "--tile"]
    g.add_argument(*names, dest="tile_size", metavar="PX", type=_tile_side, default=TILE,
                   help=f"side of a test image in pixels, e.g. 64 (default {TILE})")
    g.add_argument("--tiles", metavar="N", type=_positive_int, default=None,
                   help="use only N tiles, spread evenly over the database (default: all)")
    g.add_argument("--tile-seed", metavar="S", type=_seed_int, default=None,
                   help="with --tiles N: draw the N tiles at random with seed S (a fixed "
                        "random subset, stored with the run)")


def add_objective_arguments(parser: argparse.ArgumentParser) -> None:
    """--t0, --q, --emax, --time, --probes (Eq 5.1-5.3)."""
    g = parser.add_argument_group("objective (Eq 5.1-5.3)")
    g.add_argument("--t0", metavar="TIME", type=_argtype(parse_duration), default=DEFAULT_T0,
                   help=f"time limit t0 of the penalty, e.g. 10ms, 2s "
                        f"(default {DEFAULT_T0 * 1e3:g}ms)")
    g.add_argument("--q", metavar="RATE", type=_argtype(parse_rate), default=DEFAULT_Q,
                   help=f"steepness q of the penalty in 1/second, or e.g. 0.3/ms "
                        f"(default {DEFAULT_Q:g})")
    g.add_argument("--emax", metavar="PX", type=_argtype(parse_pixels), default=DEFAULT_EMAX,
                   help=f"error in pixels at which accuracy reaches 0 (default {DEFAULT_EMAX:g})")
    g.add_argument("--time", choices=TIME_MODES, default="work",
                   help="time charged to a test: work (default: the matcher's deterministic "
                        "work count in seconds of this machine, calibrated once), process "
                        "CPU time, or wall clock (for I/O- or GPU-bound algorithms)")
    g.add_argument("--work-scale", metavar="S", type=float, default=None,
                   help="seconds per work-second for --time work (default: this machine's "
                        "calibration, measured once and stored with each run)")
    g.add_argument("--probes", metavar="K", type=int, default=0,
                   help="score K fixed probe points per tile from the dense map, as the thesis "
                        "did (default 0: every matched pixel with ground truth)")


def evaluator_settings(args: argparse.Namespace) -> dict:
    """The options that build the evaluator, JSON-able: what a run stores (builder.EVALUATOR_KEYS)."""
    if getattr(args, "tile_seed", None) is not None and getattr(args, "tiles", None) is None:
        raise UsageError(f"--tile-seed {args.tile_seed} draws a subset of tiles; give its size "
                         "with --tiles N as well")
    out = {}
    for k, v in vars(args).items():
        if k in builder.EVALUATOR_KEYS or k.startswith("matcher_"):
            if k == "db" and v:
                v = str(Path(v).resolve())
            if isinstance(v, (str, int, float, bool, type(None))):
                out[k] = v
    if out.get("time", "work") == "work" and out.get("work_scale") is None:
        # The run records the scale, so a resumed or repeated run charges the same
        # times as the first (stereo/clock.py).
        out["work_scale"] = machine_calibration().scale
    builder.check_database(out)
    return out


def objective_from_args(args: argparse.Namespace) -> Objective:
    """The objective the options name; UsageError for values out of range."""
    return builder.objective(evaluator_settings(args))


def evaluator_from_args(args: argparse.Namespace, *, open_now: bool = True):
    """The evaluator the options describe (builder.build_evaluator of the options)."""
    return builder.build_evaluator(evaluator_settings(args), open_now=open_now)
