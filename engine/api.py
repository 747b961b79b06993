"""TEACHER from Python: ``tune(evaluate, space, budget=...)`` and its result.

    from engine import tune

    def cost(params, image):               # any callable (params dict, image id)
        ...
        return value

    result = tune(cost, [{"name": "x", "low": -2, "high": 2}], images=["a", "b"],
                  budget=120, direction="minimize", store="runs.db")
    result.params     # {"x": 0.31}: the selected candidate, name -> value
    result.score      # its value on the average image (a cost here), the report's number
    result.interval   # (low, high): its 95% confidence interval
    result.run        # the run in the store: `teacher show RUN --store runs.db`

The same run as ``teacher tune --evaluator module:object``: the same rules,
store and report; only the way in differs.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

from knowledge_base.errors import UsageError
from knowledge_base.space import Parameter, ParameterSpace
from knowledge_base.store import Store


@dataclass(frozen=True)
class TuneResult:
    """What a run found.  ``score`` and ``interval`` are in the evaluator's own units
    (a cost for ``direction="minimize"``)."""

    params: dict
    score: float
    interval: tuple[float, float]
    run: int
    text: str | None
    tests: int
    store: str
    report: dict = field(repr=False, default_factory=dict)


def _parameters(space) -> list:
    """A user's space as the parameter descriptions engine/algorithms/registry.py reads."""
    if isinstance(space, Mapping):
        out = []
        for name, spec in space.items():
            if isinstance(spec, Parameter):
                out.append(spec)
            elif isinstance(spec, Mapping):
                out.append({"name": name, **spec})
            elif isinstance(spec, (list, tuple)) and spec and all(isinstance(c, str) for c in spec):
                out.append({"name": name, "choices": list(spec)})
            elif isinstance(spec, tuple) and len(spec) == 2:
                low, high = spec
                whole = isinstance(low, int) and isinstance(high, int)
                out.append({"name": name, "low": low, "high": high, "integer": whole})
            else:
                raise UsageError(f"space: parameter {name!r}: give (low, high), a list of "
                                 "choices or a dict with low/high or choices")
        return out
    return list(space)


def _one_argument(fn) -> bool:
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return False
    positional = [p for p in sig.parameters.values()
                  if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    return len(positional) == 1 and not any(p.kind == p.VAR_POSITIONAL
                                            for p in sig.parameters.values())


def make_evaluator(evaluator, space=None, *, images: Sequence[str] | None = None,
                   direction: str | None = None, seeds=None, name: str | None = None):
    """An Evaluator (knowledge_base/evaluator.py) from what a user hands to :func:`tune`.

    ``evaluator`` is an Evaluator (has ``space``, ``images()``, ``evaluate``), an
    object with ``parameters``/``images``/``evaluate`` (as for ``--evaluator``), or
    a callable ``f(params, image)`` (or ``f(params)``, tested on one image) with
    ``space`` given here.
    """
    from engine.algorithms.registry import CallableEvaluator

    if isinstance(getattr(evaluator, "space", None), ParameterSpace) and space is None:
        return evaluator
    if space is None and hasattr(evaluator, "parameters") and hasattr(evaluator, "evaluate"):
        return CallableEvaluator(evaluator)
    if not callable(evaluator):
        raise UsageError(f"tune: {evaluator!r} is neither a callable nor an evaluator")
    if space is None:
        raise UsageError("tune: give the space (the parameters to tune) with a callable")
    fn: Callable = evaluator
    if _one_argument(fn):
        def call(params, image, _fn=fn):
            return _fn(params)
        images = list(images or ["all"])
    else:
        call = fn
        if not images:
            raise UsageError("tune: a callable f(params, image) needs images=[...] "
                             "(the ids it is called with)")
    target = SimpleNamespace(parameters=_parameters(space), images=[str(i) for i in images],
                             evaluate=call, direction=direction, seeds=seeds,
                             name=name or getattr(fn, "__name__", "user"))
    return CallableEvaluator(target)


def tune(evaluator, space=None, *, budget: int | None = None, deadline: float | str | None = None,
         store: str | Path | Store = "teacher.db", images: Sequence[str] | None = None,
         direction: str | None = None, seeds=None, seed: int = 0, workers: int = 0,
         name: str | None = None, **config) -> TuneResult:
    """Tune ``evaluator`` over ``space`` to a budget of tests or a deadline.

    Parameters
    ----------
    evaluator : callable or object
        ``f(params, image) -> value`` (``params`` a dict name -> value), ``f(params)``,
        an object with ``parameters``, ``images`` and ``evaluate``, or a full Evaluator.
    space : mapping or sequence, optional
        The parameters: ``{"x": (-1.0, 1.0), "k": (1, 9), "lr": {"low": 1e-4,
        "high": 1e-1, "log": True}, "kind": ["a", "b"]}`` (a pair of ints is an
        integer parameter, a list of names a categorical one), or a list of
        parameter dicts / ``knowledge_base.space.Parameter``.
    budget : int, optional
        Number of tests (default 200 when no deadline is given).
    deadline : seconds or a duration such as "90s", optional
    store : path or Store
        The SQLite knowledge base the run is recorded in (default teacher.db).
    images : sequence of ids
        What ``f`` is called with as ``image``; a blocked design tests every
        candidate on the same sequence of them.
    direction : "maximize", "minimize" or None
        None: the value is a quality >= 0 to maximise.
    seeds : dict name -> dict of values, optional
        Starting candidates (default: every parameter's default, else its midpoint).
    workers : int
        0 (default) tests in this process; N > 0 in N local processes (the
        evaluator must then pickle).
    config
        Further TuneConfig fields: strategy, stages, delta, gamma, radius, width.
    """
    from engine.algorithms.builder import describe
    from engine.report.summary import run_report
    from engine.run.tuning import TuneConfig, Tuner
    from engine.runners.executors import runner_for
    from knowledge_base.units import parse_duration

    ev = make_evaluator(evaluator, space, images=images, direction=direction, seeds=seeds,
                        name=name)
    seconds = parse_duration(deadline) if isinstance(deadline, str) else deadline
    if budget is None and seconds is None:
        budget = 200
    cfg = TuneConfig(budget=budget, deadline_seconds=seconds, seed=seed, **config)
    cfg.check()
    own = not isinstance(store, Store)
    db = Store.open(store) if own else store
    try:
        db.lock()
        tuner = Tuner(cfg, ev, db, algorithm=describe(ev))
        tuner.runner = runner_for(ev, workers=workers)
        outcome = tuner.run()
        rep = run_report(db, outcome.run)
    finally:
        if own:
            db.close()
    sign = -1.0 if rep.get("direction") == "minimize" else 1.0
    est, half = rep["estimate"], rep["estimate_ci95"]
    lo, hi = sign * (est - half), sign * (est + half)
    return TuneResult(
        params=dict(rep.get("params") or {}), score=sign * est if math.isfinite(est) else est,
        interval=(min(lo, hi), max(lo, hi)), run=outcome.run, text=rep["selected"],
        tests=rep["tests"], store=str(db.path), report=rep)
