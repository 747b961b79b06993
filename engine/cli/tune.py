"""`teacher tune`, `teacher why`, `teacher rules`, `teacher runs`, `teacher show`."""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import sys
from pathlib import Path

from rich.console import Console
from rich.table import Table

from engine.algorithms import builder
from engine.algorithms.registry import ALGORITHMS, SLEEP
from engine.cli import options
from engine.cli.candidates import selected_cid
from engine.inference.loader import engine_class
from engine.report.live import observer_for
from engine.report.summary import print_report, run_report, why_tree
from engine.run.journal import Journal
from engine.run.tuning import (
    DEFAULT_DELTA,
    DEFAULT_GAMMA,
    DEFAULT_PLAN_NOISE,
    DEFAULT_RADIUS,
    DEFAULT_STRATEGY,
    PLAN_NOISES,
    TuneConfig,
    Tuner,
)
from engine.runners.executors import runner_for
from engine.statistics.guidance import DEFAULT_SELECTION, SELECTIONS
from knowledge_base.errors import TeacherError, UsageError
from knowledge_base.store import Store

DEFAULT_STORE = "teacher.db"


def _store_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--store", metavar="FILE", default=DEFAULT_STORE,
                   help=f"the SQLite knowledge base (default {DEFAULT_STORE} here)")


PIPED_WIDTH = 120


def _console(args=None) -> Console:
    """Standard output: on a terminal, its width; piped, $COLUMNS, else the width of the
    terminal standard error is on, else PIPED_WIDTH, with
    prose left unwrapped (soft wrap), so a line of text is one line for grep.  Tables
    lay themselves out for the width either way (engine/report/layout.py); the report prints
    its prose soft-wrapped off a terminal (engine/report/summary.py)."""
    probe = Console()
    if probe.is_terminal:
        return Console(highlight=False)
    try:
        width = int(os.environ.get("COLUMNS", "")) or 0
    except ValueError:
        width = 0
    if not width:
        # Piped into `less` or `head` on a terminal: the terminal's width, from stderr.
        try:
            width = os.get_terminal_size(sys.stderr.fileno()).columns
        except (OSError, ValueError):
            width = PIPED_WIDTH
    return Console(highlight=False, width=max(width, 40))


def _clean(obj):
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj


def algorithm_name(text: str) -> str:
    """--algorithm's value: one of ALGORITHMS or ``sleep:TIME[:SPREAD%]`` (argparse type)."""
    if text in ALGORITHMS or text.startswith(SLEEP):
        return text
    raise argparse.ArgumentTypeError(
        f"invalid choice: {text!r} (choose from {', '.join(ALGORITHMS)} or sleep:TIME)")


def register(sub) -> None:
    p = sub.add_parser("tune", help="tune the algorithm's parameters to a deadline",
                       description="Generate and test candidates until the deadline; report the best.")
    limit = p.add_mutually_exclusive_group()
    limit.add_argument("--budget", type=int, metavar="N", default=None,
                       help="deadline as a number of tests (default 200)")
    limit.add_argument("--deadline", metavar="DURATION", default=None,
                       help="deadline as a duration, e.g. 90s, 5min")
    p.add_argument("--seeds", metavar="NAMES", default=None,
                   help="comma-separated seed names (seed1..seed7) or candidate strings "
                        "(default: all of table 6.1); separate strings with ','")
    p.add_argument("--seed", type=int, default=0, metavar="K", help="random seed (default 0)")
    p.add_argument("--strategy", default=DEFAULT_STRATEGY,
                   help=f"guidance of the last stage (default {DEFAULT_STRATEGY})")
    p.add_argument("--stages", type=int, default=2, help="stages after the presample (default 2)")
    p.add_argument("--split", type=float, default=None, metavar="F",
                   help="give stage 1 of 2 a fixed share F of the tests, as the thesis's "
                        "chapter 6 did with 0.5 (default: planned from the presample)")
    p.add_argument("--plan-noise", choices=PLAN_NOISES, default=DEFAULT_PLAN_NOISE,
                   help="the test noise the stage plan assumes: the residual left after the "
                        "blocked design's image effects (default; the noise the scores "
                        "compare) or each candidate's raw sample variance (the thesis's)")
    p.add_argument("--selection", default=DEFAULT_SELECTION, metavar="RULE",
                   help=f"how the last stage selects: {', '.join(SELECTIONS)} "
                        f"(default {DEFAULT_SELECTION}: Eq 4.10's shrunk means)")
    p.add_argument("--delta", type=float, default=DEFAULT_DELTA,
                   help=f"well-tested tolerance, relative to the mean (default {DEFAULT_DELTA})")
    p.add_argument("--gamma", type=float, default=DEFAULT_GAMMA,
                   help=f"well-tested confidence (default {DEFAULT_GAMMA})")
    p.add_argument("--radius", type=float, default=DEFAULT_RADIUS,
                   help=f"neighbourhood radius in parameter scales (default {DEFAULT_RADIUS})")
    p.add_argument("--rules", metavar="DIR", action="append", default=[],
                   help="also load the rule files in DIR (repeatable)")
    p.add_argument("--rules-off", metavar="NAME", action="append", default=[],
                   help="leave a built-in rule file out (repeatable): domain and prune for "
                        "Table 5.2 alone, turns for no yield meta-rule")
    p.add_argument("--from", dest="from_run", type=int, metavar="RUN", default=None,
                   help="also seed with the best candidates of an earlier run in the store")
    p.add_argument("--workers", type=int, metavar="N", default=None,
                   help="test in N local processes (default: this machine's cores; "
                        "0 = in this process)")
    p.add_argument("--dask", metavar="ADDRESS", default=None,
                   help="test on a Dask cluster: a scheduler address (tcp://host:8786) or "
                        "local:N to start N single-thread workers here")
    p.add_argument("--test-timeout", metavar="DURATION", default=None,
                   help="a test longer than this (e.g. 2min) is recorded as failed")
    p.add_argument("--width", type=int, default=None, metavar="K",
                   help="tests decided ahead of their results (default: the number of "
                        "workers; with --dask twice that, when --budget is at least 16 tests "
                        "a worker); the same --seed and --width give the same tests whatever "
                        "runs them, e.g. --workers 0 --width 2 repeats a 2-worker run")
    p.add_argument("--resume", nargs="?", type=int, const=-1, default=None, metavar="RUN",
                   help="go on with an unfinished run of the store (default: the latest one); "
                        "its configuration, seed and database are the run's own")
    p.add_argument("--json", action="store_true",
                   help="events as JSON lines on stderr; end with one JSON object")
    p.add_argument("--quiet", action="store_true", help="print only the result")
    p.add_argument("--plain", action="store_true",
                   help="one line per event instead of the live view on a terminal")
    p.add_argument("--names", action="store_true",
                   help="show parameters as name=value pairs in the live view and report")
    p.add_argument("--report", metavar="DIR", default=None,
                   help="also write the report as a self-contained HTML page in DIR")
    _store_arg(p)
    options.add_database_arguments(p)
    options.add_objective_arguments(p)
    g = p.add_argument_group("algorithm under tuning (engine/algorithms/registry.py)")
    g.add_argument("--algorithm", type=algorithm_name, default="stereo",
                   help="built-in algorithm: the edgel matcher (default), OpenCV StereoSGBM "
                        "(sgbm), or sleep:TIME[:SPREAD%%] (tests that only sleep, for "
                        "benchmarks of the runners)")
    g.add_argument("--evaluator", metavar="MODULE:OBJECT", default=None,
                   help="tune your own algorithm: package.module:object or file.py:object "
                        "(see docs/rules.md)")
    g.add_argument("--tune-matcher", action="store_true",
                   help="also tune the matcher's similarity thresholds and search window "
                        "(shared parameters :gradient=,orientation=,vertical=,window=)")
    p.set_defaults(func=cmd_tune)

    p = sub.add_parser("why", help="why a candidate exists, was tested, was (not) selected")
    p.add_argument("cid", metavar="CID",
                   help="candidate id, e.g. C41 or 41, or `selected` for the run's answer")
    p.add_argument("--run", type=int, default=None, help="run (default: the latest)")
    p.add_argument("--names", action="store_true",
                   help="show the parameters as name=value pairs")
    _store_arg(p)
    p.set_defaults(func=cmd_why)

    p = sub.add_parser("rules", help="list every loaded rule: file, rank, docstring")
    p.add_argument("--rules", metavar="DIR", action="append", default=[])
    p.add_argument("--facts", action="store_true",
                   help="print the facts a rule can match (generated from knowledge_base/facts.py)")
    p.set_defaults(func=cmd_rules)

    p = sub.add_parser("runs", help="list the runs in a store")
    _store_arg(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_runs)

    p = sub.add_parser("show", help="re-print a run's report from the store",
                       description="Print a run's report (the one `teacher tune` ends with) "
                                   "from the store, laid out for the terminal's width.")
    p.add_argument("run", type=int, nargs="?", default=None, metavar="RUN",
                   help="run number, as `teacher runs` lists them (default: the latest)")
    p.add_argument("--json", action="store_true",
                   help="print the report as one JSON object (with a params object of "
                        "name -> value for the selected candidate)")
    p.add_argument("--names", action="store_true",
                   help="show the parameters as name=value pairs")
    _store_arg(p)
    p.set_defaults(func=cmd_show)

    p = sub.add_parser("best", help="write the selected candidate's parameters by name",
                       description="Write the selected candidate's parameters of RUN as "
                                   "name -> value (JSON by default) for a program to load, "
                                   "e.g. `teacher best 1 > params.json`.")
    p.add_argument("run", type=int, nargs="?", default=None, metavar="RUN",
                   help="run number (default: the latest)")
    fmt = p.add_mutually_exclusive_group()
    fmt.add_argument("--json", action="store_true", help="JSON object (the default)")
    fmt.add_argument("--yaml", action="store_true", help="YAML mapping")
    p.add_argument("--output", "-o", metavar="FILE", default=None,
                   help="write to FILE instead of standard output")
    _store_arg(p)
    p.set_defaults(func=cmd_best)


def _seeds(text: str | None) -> list[str]:
    if not text:
        return []
    return [s.strip() for s in text.split(",") if s.strip()]


def _resume(args) -> int:
    store = Store.open(args.store, create=False)
    store.lock()
    if args.resume == -1:
        unfinished = store.unfinished_runs()
        if not unfinished:
            # Resuming whatever was cut short is safe to ask for at any time.
            print(f"teacher: nothing to resume: every run in {args.store} has finished "
                  f"(`teacher runs --store {args.store}` lists them)", file=sys.stderr)
            store.close()
            return 0
        run = unfinished[-1]
    else:
        run = store.run(args.resume)
    if run.status == "finished":
        raise UsageError(f"run {run.run} is finished; there is nothing to resume "
                         f"(`teacher show {run.run}` prints its report)")
    config = TuneConfig.from_stored(run.config)
    evaluator = builder.build_evaluator(config)
    if not (args.json or args.quiet):
        recorded = store.count_results(run.run)
        print(f"teacher: resuming run {run.run} of {args.store} ({run.status}): replaying its "
              f"{recorded} recorded results through the rules, then going on", file=sys.stderr)
    return _drive(args, config, evaluator, store, resume=run.run)


@contextlib.contextmanager
def _results_only_on_stdout(active: bool):
    """With --json or --quiet, stdout carries the result alone: whatever a rule file or
    a user's evaluator prints (here or in a worker, which inherits the descriptor)
    goes to stderr, and the result to the original stdout."""
    try:
        real_fd = active and sys.stdout.fileno() == 1
    except (AttributeError, ValueError, OSError, io.UnsupportedOperation):
        real_fd = False
    if not real_fd:
        yield sys.stdout
        return
    sys.stdout.flush()
    saved = os.dup(1)
    out = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)
    try:
        yield out
    finally:
        try:
            out.flush()
        finally:
            sys.stdout.flush()
            os.dup2(saved, 1)
            os.close(saved)
            out.close()


def cmd_tune(args) -> int:
    with _results_only_on_stdout(bool(args.json or args.quiet)) as out:
        args.result_stream = out
        if args.resume is not None:
            return _resume(args)
        return _tune(args)


def config_from_args(args) -> TuneConfig:
    """The run's configuration from `teacher tune`'s options, checked (UsageError)."""
    budget = args.budget
    deadline = options.parse_duration(args.deadline) if args.deadline else None
    if budget is None and deadline is None:
        budget = 200
    config = TuneConfig(budget=budget, deadline_seconds=deadline, seeds=_seeds(args.seeds),
                        seed=args.seed, strategy=args.strategy, stages=args.stages,
                        split=args.split, selection=args.selection,
                        plan_noise=args.plan_noise,
                        delta=args.delta, gamma=args.gamma, radius=args.radius,
                        rules_dirs=list(args.rules), from_run=args.from_run,
                        width=args.width, evaluator=options.evaluator_settings(args),
                        rules_off=[n for a in args.rules_off for n in a.split(",") if n])
    config.check()
    if args.test_timeout:
        timeout = options.parse_duration(args.test_timeout)
        if timeout <= 0:
            raise UsageError(f"--test-timeout {args.test_timeout}: give a positive duration "
                             "such as 30s")
    if args.workers is not None and args.workers < 0:
        raise UsageError(f"--workers {args.workers}: give 0 (in-process) or more")
    return config


def _tune(args) -> int:
    config = config_from_args(args)
    evaluator = builder.build_evaluator(config)
    store = Store.open(args.store)
    store.lock()
    waiting = store.unfinished_runs()
    if waiting and not (args.quiet or args.json):
        print(f"teacher: store {args.store} holds unfinished run {waiting[-1].run}; resume it "
              f"with `teacher tune --resume {waiting[-1].run} --store {args.store}`",
              file=sys.stderr)
    return _drive(args, config, evaluator, store)


def _drive(args, config, evaluator, store, resume: int | None = None) -> int:
    console = _console(args)
    observer = observer_for(quiet=args.quiet, json=args.json, plain=args.plain,
                            delta=config.delta, gamma=config.gamma,
                            names=bool(getattr(args, "names", False)), space=evaluator.space,
                            direction=str(getattr(evaluator, "direction", None) or "quality"))
    begin = getattr(observer, "begin", None)
    if begin is not None:
        begin()  # the live panel shows the setup, rather than a blank screen
    try:
        tuner = Tuner(config, evaluator, store, on_event=observer,
                      algorithm=builder.describe(evaluator), resume=resume)
        # Worker processes start only once the run's setup is known to be sound.
        timeout = options.parse_duration(args.test_timeout) if args.test_timeout else None
        tuner.runner = runner_for(evaluator, workers=args.workers, dask=args.dask,
                                  timeout=timeout, json_events=bool(args.json))
        try:
            outcome = tuner.run()
        except TeacherError:
            _refuse_if_every_test_failed(store, getattr(tuner, "run_id", None))
            raise
    finally:
        observer.close()
    _refuse_if_every_test_failed(store, outcome.run)
    rep = run_report(store, outcome.run)
    page = None
    if args.report:
        from engine.report.html import write_html_report

        page = write_html_report(args.report, store, outcome.run, evaluator=evaluator)
    store.close()
    out = getattr(args, "result_stream", None) or sys.stdout
    if args.json:
        print(json.dumps(_clean(rep), sort_keys=True), file=out)
    elif args.quiet:
        print(f"{rep['selected']}\t{rep['estimate']:.6g}", file=out)
    else:
        print_report(console, rep, names=getattr(args, "names", False))
        console.print(f"Trace a candidate: teacher why C{rep['selected_cid']} --store {args.store}")
    if page is not None and not args.quiet:
        print(f"report: {page}", file=sys.stderr)
    return 0


def _refuse_if_every_test_failed(store: Store, run: int | None) -> None:
    """A run none of whose tests succeeded has no answer: say so, exit 1, keep it stored."""
    if run is None or store.broken is not None:
        return  # a store that failed a write has told the user already
    results = store.results(run)
    if not results or any(r.failure is None for r in results):
        return
    rec = store.run(run)
    if rec.status != "failed":
        Journal(store, run).finish(status="failed", selected=None, summary=rec.summary or {})
    first = results[0].failure or "?"
    first = first if len(first) <= 80 else first[:77] + "..."
    raise TeacherError(f"run {run}: all {len(results)} tests failed, so there is no answer "
                       f"(the first: {first}); fix the algorithm or its database and run again")


def _latest(store: Store, run: int | None) -> int:
    return store.run(run).run if run is not None else store.latest_run().run


def _cid(text: str) -> int:
    t = text.strip().upper().lstrip("C")
    if not t.isdigit() or int(t) >= 2**63:
        raise UsageError(f"candidate id {text!r} is not like C41; see `teacher show`")
    return int(t)


def cmd_why(args) -> int:
    store = Store.open(args.store, create=False)
    run = _latest(store, args.run)
    cid = (selected_cid(store.run(run)) if args.cid.strip().lower() == "selected"
           else _cid(args.cid))
    tree = why_tree(store, run, cid, names=getattr(args, "names", False))
    _console().print(tree)
    return 0


def cmd_rules(args) -> int:
    if getattr(args, "facts", False):
        from engine.cli.facts_doc import facts_text

        sys.stdout.write(facts_text())
        return 0
    _, infos = engine_class(args.rules)
    table = Table(title=f"{len(infos)} rules, highest rank fires first")
    for col in ("rank", "rule", "file", "what it knows"):
        table.add_column(col)
    for r in infos:
        table.add_row(str(r.salience), r.name, r.file.rsplit("/", 1)[-1],
                      " ".join(r.doc.split()))
    _console().print(table)
    return 0


def cmd_runs(args) -> int:
    store = Store.open(args.store, create=False)
    runs = store.runs()
    if args.json:
        print(json.dumps([{"run": r.run, "status": r.status, "seed": r.seed,
                           "algorithm": r.algorithm, "selected": r.selected,
                           "tests": store.count_results(r.run)} for r in runs]))
        return 0
    from engine.report.layout import Col, candidate_table

    cols = [Col("run"), Col("status", right=False), Col("seed"), Col("tests"),
            Col("selected", right=False), Col("algorithm", right=False, drop=1, tag=True)]
    rows, params = [], []
    for r in runs:
        rows.append([str(r.run), r.status, str(r.seed), str(store.count_results(r.run)),
                     f"C{r.selected}" if r.selected else "–", r.algorithm])
        params.append(store.candidate(r.run, r.selected).text if r.selected else "–")
    console = _console()
    console.print(candidate_table(f"runs in {args.store}", cols, rows, params,
                                  width=console.width, params_after=5))
    return 0


def cmd_show(args) -> int:
    store = Store.open(args.store, create=False)
    run = _latest(store, args.run)
    rep = run_report(store, run)
    if args.json:
        print(json.dumps(_clean(rep), sort_keys=True))
    else:
        print_report(_console(), rep, names=getattr(args, "names", False))
    return 0


def cmd_best(args) -> int:
    from engine.report.export import best_parameters, to_yaml

    store = Store.open(args.store, create=False)
    run = _latest(store, args.run)
    params = best_parameters(store, run)
    text = to_yaml(params) if args.yaml else json.dumps(params, indent=2) + "\n"
    if args.output:
        Path(args.output).write_text(text, encoding="utf-8")
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(0)
