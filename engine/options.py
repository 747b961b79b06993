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
import math
import re

from engine.evaluators import MATCHER_OPTIONS, DatabaseSpec, StereoEvaluator
from knowledge_base.errors import UsageError
from stereo import Objective, StereoInputError
from stereo.clock import machine_calibration
from stereo.database import TILE
from stereo.objective import TIME_MODES

DEFAULT_T0 = 0.015  # seconds
DEFAULT_Q = 200.0   # 1/second
DEFAULT_EMAX = 5.0  # pixels, table 6.2's first objective

_UNITS = {"us": 1e-6, "µs": 1e-6, "ms": 1e-3, "s": 1.0, "sec": 1.0, "min": 60.0, "m": 60.0,
          "h": 3600.0}
_NUMBER = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"


def parse_duration(text: str) -> float:
    """Seconds in ``text``: a number with an optional unit (us, ms, s, min, h); 30ms, 2s, 1.5min.

    A bare number is seconds.  Raises UsageError for anything else or a negative time.
    """
    m = re.fullmatch(rf"\s*({_NUMBER})\s*([a-zµ]*)\s*", str(text))
    if not m or m.group(2) not in ("", *_UNITS):
        raise UsageError(f"time {text!r} is not a duration; write e.g. 30ms, 2s or 1.5min")
    value = float(m.group(1)) * (_UNITS[m.group(2)] if m.group(2) else 1.0)
    if not math.isfinite(value) or value < 0:
        raise UsageError(f"time {text!r} must be a duration >= 0")
    return value


def parse_rate(text: str) -> float:
    """A rate in 1/second: ``300``, ``300/s``, ``0.3/ms``.  Must be > 0."""
    m = re.fullmatch(rf"\s*({_NUMBER})\s*(?:/\s*([a-zµ]+))?\s*", str(text))
    if not m or (m.group(2) and m.group(2) not in _UNITS):
        raise UsageError(f"q {text!r} is not a rate; write e.g. 300 (per second) or 0.3/ms")
    value = float(m.group(1)) / (_UNITS[m.group(2)] if m.group(2) else 1.0)
    if not math.isfinite(value) or value <= 0:
        raise UsageError(f"q {text!r} must be > 0 (the penalty's steepness, 1/second)")
    return value


def parse_pixels(text: str) -> float:
    """A positive number of pixels (``5``, ``2.5px``)."""
    m = re.fullmatch(rf"\s*({_NUMBER})\s*(?:px)?\s*", str(text))
    if not m:
        raise UsageError(f"e_max {text!r} is not a number of pixels; write e.g. 5 or 2.5px")
    value = float(m.group(1))
    if not math.isfinite(value) or value <= 0:
        raise UsageError(f"e_max {text!r} must be > 0 px")
    return value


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
    g.add_argument(*names, dest="tile_size", metavar="PX", type=_positive_int, default=TILE,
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


def database_from_args(args: argparse.Namespace) -> DatabaseSpec:
    """The database the options name (not yet opened)."""
    if getattr(args, "tile_seed", None) is not None and getattr(args, "tiles", None) is None:
        raise UsageError(f"--tile-seed {args.tile_seed} draws a subset of tiles; give its size "
                         "with --tiles N as well")
    return DatabaseSpec(
        path=getattr(args, "db", None),
        tile_size=getattr(args, "tile_size", TILE),
        limit=getattr(args, "tiles", None),
        sample_seed=getattr(args, "tile_seed", None),
    )


def objective_from_args(args: argparse.Namespace) -> Objective:
    """The objective the options name; UsageError for values out of range."""
    t0 = getattr(args, "t0", DEFAULT_T0)
    q = getattr(args, "q", DEFAULT_Q)
    e_max = getattr(args, "emax", DEFAULT_EMAX)
    t0 = parse_duration(t0) if isinstance(t0, str) else float(t0)
    q = parse_rate(q) if isinstance(q, str) else float(q)
    e_max = parse_pixels(e_max) if isinstance(e_max, str) else float(e_max)
    mode = getattr(args, "time", "work")
    try:
        scale = 1.0
        if mode == "work":
            # The run records the scale (cli_tune's evaluator options), so a resumed
            # or repeated run charges the same times as the first.
            scale = getattr(args, "work_scale", None)
            if scale is None:
                scale = machine_calibration().scale
                if isinstance(args, argparse.Namespace):
                    args.work_scale = scale
        return Objective(t0=t0, q=q, e_max=e_max, time=mode,
                         probes=int(getattr(args, "probes", 0) or 0), scale=float(scale))
    except StereoInputError as exc:
        raise UsageError(str(exc)) from None


def evaluator_from_args(args: argparse.Namespace, *, open_now: bool = True) -> StereoEvaluator:
    """The stereo evaluator the options describe.

    With ``open_now`` the database is read at once (and cached for this
    process), so a bad ``--db`` fails before any work starts.
    """
    matcher = {k: getattr(args, f"matcher_{k}") for k in MATCHER_OPTIONS
               if getattr(args, f"matcher_{k}", None) is not None}
    evaluator = StereoEvaluator(database_from_args(args), objective_from_args(args),
                                matcher=matcher)
    if open_now:
        evaluator.images()
    return evaluator
