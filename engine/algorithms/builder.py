"""One builder of the evaluator a run tunes: --evaluator, --algorithm, --tune-matcher.

Every command that tests candidates (tune, evaluate, compare, picture) builds
its evaluator here, from one mapping of *evaluator settings* -- the same
mapping a run stores with its configuration (``TuneConfig.evaluator``) -- so a
stored run's candidates are tested again by the algorithm, space, database and
objective that produced them.  The settings, all optional:

    evaluator     "module:object" or "file.py:object": a user's algorithm
    algorithm     "stereo" (default), "sgbm" or "sleep:TIME[:SPREAD%]"
    tune_matcher  True: the matcher's thresholds and window are tuned too
    db            scene folder or folder of scene folders (None: built-in pair)
    tile_size     side of a test image in px (default 128)
    tiles         keep this many tiles, spread evenly (None: all)
    tile_seed     with tiles: draw them at random with this seed instead
    t0, q, emax   the objective of Eq 5.1-5.3 (seconds, 1/second, px)
    time          "work" (default: the matcher's work count in seconds of this machine),
                  "cpu" or "wall"
    work_scale    seconds per work-second (None: this machine's calibration, stereo/clock.py)
    probes        score K probe points per tile (0: every matched pixel)
    matcher_<o>   a fixed match_pair option <o> of the run (MATCHER_OPTIONS)

``build_evaluator(settings, db=None)`` returns the evaluator; ``db`` tests
the same algorithm on another database.
"""

from __future__ import annotations

from collections.abc import Mapping

from engine.algorithms.registry import ALGORITHMS, SLEEP, load_evaluator, stereo_space
from engine.algorithms.sgbm import SgbmEvaluator
from engine.algorithms.sleeping import sleeping_from_spec
from engine.algorithms.stereo import (
    DEFAULT_EMAX,
    DEFAULT_Q,
    DEFAULT_T0,
    MATCHER_OPTIONS,
    DatabaseSpec,
)
from engine.algorithms.stereo_matcher import MatcherStereoEvaluator
from knowledge_base.errors import UsageError
from stereo import Objective, StereoInputError
from stereo.clock import machine_calibration
from stereo.database import TILE

# The settings that say how an evaluator is built (besides matcher_<option>).
EVALUATOR_KEYS = ("evaluator", "algorithm", "tune_matcher", "db", "tile_size", "tiles",
                  "tile_seed", "t0", "q", "emax", "time", "work_scale", "probes")


def database_spec(settings: Mapping) -> DatabaseSpec:
    """The database the settings name (not yet opened)."""
    return DatabaseSpec(path=settings.get("db"), tile_size=int(settings.get("tile_size") or TILE),
                        limit=settings.get("tiles"), sample_seed=settings.get("tile_seed"))


def objective(settings: Mapping) -> Objective:
    """The objective the settings name; UsageError for values out of range."""
    def num(key, default):
        v = settings.get(key)
        return float(default if v is None else v)
    mode = settings.get("time") or "work"
    scale = settings.get("work_scale")
    if scale is None:
        scale = machine_calibration().scale if mode == "work" else 1.0
    try:
        return Objective(t0=num("t0", DEFAULT_T0), q=num("q", DEFAULT_Q),
                         e_max=num("emax", DEFAULT_EMAX), time=mode,
                         probes=int(settings.get("probes") or 0), scale=float(scale))
    except StereoInputError as exc:
        raise UsageError(str(exc)) from None


def reads_no_database(settings: Mapping) -> str | None:
    """What tests its own images instead of a scene database (a user's algorithm, sleep), or None."""
    if settings.get("evaluator"):
        return f"the user algorithm {settings['evaluator']}"
    algorithm = str(settings.get("algorithm") or "stereo")
    if algorithm.startswith(SLEEP):
        return f"--algorithm {algorithm}"
    return None


def check_database(settings: Mapping, db: str | None = None) -> None:
    """UsageError if a database is given to an algorithm that tests its own images.

    Such an algorithm would silently ignore it, and a held-out score would be its own
    images' score under another name.
    """
    db = db if db is not None else settings.get("db")
    what = reads_no_database(settings)
    if db is not None and what is not None:
        raise UsageError(f"--db {db}: {what} tests its own images, not a scene database; "
                         "--db is for --algorithm stereo or sgbm")


def build_evaluator(settings=None, db: str | None = None, *, open_now: bool = True):
    """The evaluator ``settings`` describe (a mapping as above, or a TuneConfig).

    ``db`` replaces the settings' database.  With ``open_now`` the database is
    read at once (cached for this process), so a bad one fails before any work.
    """
    s = dict(getattr(settings, "evaluator", settings) or {})
    if db is not None:
        check_database(s, db)
        s["db"] = db
    spec = s.get("evaluator")
    algorithm = s.get("algorithm") or "stereo"
    tune_matcher = bool(s.get("tune_matcher"))
    if spec:
        if tune_matcher or algorithm != "stereo":
            raise UsageError("--evaluator replaces --algorithm and --tune-matcher; give one")
        return load_evaluator(spec)
    if algorithm.startswith(SLEEP):
        if tune_matcher:
            raise UsageError("--tune-matcher tunes the edgel matcher; drop it for --algorithm sleep")
        return sleeping_from_spec(algorithm, stereo_space())
    if algorithm == "sgbm":
        if tune_matcher:
            raise UsageError("--tune-matcher tunes the edgel matcher; drop it for --algorithm sgbm")
        evaluator = SgbmEvaluator(database_spec(s), objective(s))
    elif algorithm == "stereo":
        matcher = {k: s[f"matcher_{k}"] for k in MATCHER_OPTIONS
                   if s.get(f"matcher_{k}") is not None}
        evaluator = MatcherStereoEvaluator(database_spec(s), objective(s), matcher=matcher,
                                           tune_matcher=tune_matcher)
    else:
        raise UsageError(f"--algorithm {algorithm}: choose one of {', '.join(ALGORITHMS)}")
    if open_now:
        evaluator.images()
    return evaluator


def describe(evaluator) -> str:
    """One line naming the algorithm and its database, for the run record."""
    db = getattr(evaluator, "database", None)
    kind = getattr(evaluator, "algorithm", None) or getattr(evaluator, "name", None) or "stereo"
    if hasattr(db, "describe"):
        return f"{kind} ({db.describe()})"
    return str(kind)
