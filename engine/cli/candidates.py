"""Candidates named on the command line, and the evaluator that tests them.

``teacher evaluate``, ``compare`` and ``picture`` take a candidate as a seed
name (``seed5``), a candidate string, ``C41`` (a candidate of a run in the
store) or ``selected`` (the run's answer).  When a candidate is ``C<id>`` or
``selected``, or ``--store`` is given, the candidates are tested as their run
tested them: the evaluator is rebuilt from the run's stored settings (its
algorithm -- stereo, ``--tune-matcher``, sgbm or a user's ``--evaluator`` --,
space, database and objective) by engine/algorithms/builder.py; ``--db`` then
tests them on another database.  Otherwise the command's own options describe
the (stereo) evaluator.

``--evaluator MODULE:OBJECT`` tests the candidates with that algorithm instead:
held-out validation of your own algorithm, whose images are its own (so
``--db`` cannot move it), is the same algorithm written over other images.  A
stored candidate must fit it: the run's parameters, by name and in order, and
values inside its ranges.
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Mapping

from engine.algorithms import builder
from engine.cli import options
from knowledge_base.errors import UsageError
from knowledge_base.space import Params, SpaceError
from knowledge_base.store import Store

DEFAULT_STORE = "teacher.db"
SELECTED = "selected"
_CID = re.compile(r"^[Cc](\d+)$")


def add_candidate_source(p: argparse.ArgumentParser) -> None:
    """--store and --run: where C<id> candidates, and a run's evaluator, come from."""
    p.add_argument("--store", metavar="FILE", default=None,
                   help=f"test the candidates as this store's run tested them, and look up "
                        f"C<id> there (default {DEFAULT_STORE} for C<id>)")
    p.add_argument("--run", type=int, default=None, help="run of the store (default: the latest)")
    p.add_argument("--evaluator", metavar="MODULE:OBJECT", default=None,
                   help="test with this algorithm (package.module:object or file.py:object, "
                        "as for tune) instead of the run's: held-out validation of your own "
                        "algorithm on images it was not tuned on; its parameters must be "
                        "the run's")


def _store_path(args) -> str:
    return getattr(args, "store", None) or DEFAULT_STORE


def stored_settings(args) -> dict:
    """The evaluator settings the run of ``--store``/``--run`` was tuned with."""
    store = Store.open(_store_path(args), create=False)
    try:
        rec = store.run(args.run) if args.run is not None else store.latest_run()
        return dict(rec.config.get("evaluator") or {})
    finally:
        store.close()


def _stored(text) -> bool:
    """Whether ``text`` names a candidate of a stored run (C<id> or ``selected``)."""
    t = str(text).strip()
    return bool(_CID.match(t)) or t.lower() == SELECTED


def selected_cid(run) -> int:
    """The candidate a stored run selected (``selected`` on the command line)."""
    if run.selected is None:
        raise UsageError(f"run {run.run} has selected no candidate yet ({run.status}); "
                         f"name one as C<id> (see `teacher show {run.run}`)")
    return int(run.selected)


def _parameter_names(space_or_config) -> tuple[list[str], list[str]]:
    """(channel names, shared names) of a ParameterSpace or of a run's stored space."""
    if isinstance(space_or_config, Mapping):
        return ([str(p.get("name")) for p in space_or_config.get("channel") or []],
                [str(p.get("name")) for p in space_or_config.get("shared") or []])
    return ([p.name for p in space_or_config.channel], [p.name for p in space_or_config.shared])


def other_evaluator(args, texts, spec: str, *, open_now: bool = True):
    """The algorithm ``--evaluator spec`` names, checked against the run of stored candidates.

    One line (UsageError) for a module that does not load or is no algorithm (the
    loader's messages), ``--db`` beside it, or a run whose parameters it does not take.
    """
    db = getattr(args, "db", None)
    if db is not None:
        raise UsageError(f"--db {db}: --evaluator {spec} tests its own images, not a scene "
                         "database; write the held-out images into the algorithm you give")
    evaluator = builder.build_evaluator({"evaluator": spec}, open_now=open_now)
    if getattr(args, "store", None) or any(_stored(t) for t in texts if t):
        store = Store.open(_store_path(args), create=False)
        try:
            rec = store.run(args.run) if args.run is not None else store.latest_run()
        finally:
            store.close()
        stored = rec.config.get("space")
        if stored:
            theirs, mine = _parameter_names(stored), _parameter_names(evaluator.space)
            if theirs != mine:
                def show(names):
                    return ", ".join(names[0] + [f":{n}" for n in names[1]]) or "none"
                raise UsageError(
                    f"--evaluator {spec}: its parameters ({show(mine)}) are not those of "
                    f"run {rec.run} ({show(theirs)}); its candidates do not fit it")
    return evaluator


def evaluator_for_candidates(args, texts, *, open_now: bool = True):
    """The evaluator that tests the candidates ``texts`` (see the module's docstring)."""
    spec = getattr(args, "evaluator", None)
    if spec:
        return other_evaluator(args, texts, spec, open_now=open_now)
    if getattr(args, "store", None) or any(_stored(t) for t in texts if t):
        settings = stored_settings(args)
        if getattr(args, "db", None) is not None:
            # Held out: the run's tile subset named tiles of its own database; take every
            # tile of the other one unless --tiles says otherwise.
            settings["tiles"] = getattr(args, "tiles", None)
            settings["tile_seed"] = getattr(args, "tile_seed", None)
        return builder.build_evaluator(settings, db=getattr(args, "db", None),
                                       open_now=open_now)
    return options.evaluator_from_args(args, open_now=open_now)


def resolve(text: str, space, args) -> tuple[str, Params]:
    """A label and the point for ``text``: a seed name, a candidate string, C<id>, or
    ``selected`` (the run's answer)."""
    m = _CID.match(text.strip())
    if m or text.strip().lower() == SELECTED:
        store = Store.open(_store_path(args), create=False)
        try:
            rec = store.run(args.run) if args.run is not None else store.latest_run()
            cid = int(m.group(1)) if m else selected_cid(rec)
            cand = store.candidate(rec.run, cid)
        finally:
            store.close()
        try:
            params = space.parse(cand.text)
        except SpaceError as exc:
            raise UsageError(f"C{cand.cid} of run {rec.run} ({cand.text}) does not fit "
                             f"{space.name}: {exc}") from None
        return f"C{cand.cid} {cand.text}", params
    params = space.parse(text)
    return text if text in space.named else space.format(params), params
