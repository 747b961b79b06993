"""One builder of the evaluator a run tunes: --evaluator, --algorithm, --tune-matcher.

Every command that tests candidates (tune, evaluate, compare, picture) builds
its evaluator here, so a stored run's candidates can be tested again by the
algorithm that produced them.
"""

from __future__ import annotations

from engine.algorithms.registry import ALGORITHMS, SLEEP, load_evaluator, stereo_space
from engine.algorithms.sgbm import SgbmEvaluator
from engine.algorithms.sleeping import sleeping_from_spec
from engine.algorithms.stereo_matcher import MatcherStereoEvaluator
from engine.cli import options
from knowledge_base.errors import UsageError


def evaluator_for(args):
    """The evaluator ``teacher tune``'s options ask for: --evaluator, --algorithm, --tune-matcher."""
    spec = getattr(args, "evaluator", None)
    algorithm = getattr(args, "algorithm", None) or "stereo"
    tune_matcher = bool(getattr(args, "tune_matcher", False))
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
        evaluator = SgbmEvaluator(options.database_from_args(args),
                                  options.objective_from_args(args))
        evaluator.images()
        return evaluator
    if algorithm != "stereo":
        raise UsageError(f"--algorithm {algorithm}: choose one of {', '.join(ALGORITHMS)}")
    return MatcherStereoEvaluator.wrapping(options.evaluator_from_args(args),
                                           tune_matcher=tune_matcher)


def describe(evaluator) -> str:
    """One line naming the algorithm and its database, for the run record."""
    db = getattr(evaluator, "database", None)
    kind = getattr(evaluator, "algorithm", None) or getattr(evaluator, "name", None) or "stereo"
    if hasattr(db, "describe"):
        return f"{kind} ({db.describe()})"
    return str(kind)
