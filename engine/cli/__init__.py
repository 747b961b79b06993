"""The ``teacher`` command line.

Each subcommand lives in its own module (``engine/cli/<name>.py``) exposing
``register(subparsers)`` which adds its parser and sets ``func`` to a function
``(args) -> int``.  This module only assembles them and turns the errors a user
can cause into one line and an exit status: 2 for usage, 1 for runtime.
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sqlite3
import sys
import threading

from knowledge_base.errors import PENDING_SIGNALS, TeacherError, Terminated

# Subcommand modules, in the order `teacher --help` lists them.
COMMAND_MODULES = (
    "engine.cli.tune",
    "engine.cli.evaluate",
    "engine.cli.pictures",
    "engine.cli.simulate",
    "engine.cli.assess",
)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2, no usage dump
        self.exit(2, f"teacher: {message} (see `teacher {self.prog.split()[-1]} --help`)\n"
                  if " " in self.prog else f"teacher: {message} (see `teacher --help`)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="teacher",
        description="TEACHER: deadline-driven parameter tuning for vision algorithms.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def _starting(argv: list[str] | None) -> None:
    """A first line for `teacher tune` on a terminal while the engine imports (seconds on a
    busy machine); the live view draws over it (\r leaves the cursor at its start)."""
    args = sys.argv[1:] if argv is None else argv
    quiet = {"--plain", "--json", "--quiet", "-h", "--help"}
    if args[:1] == ["tune"] and sys.stderr.isatty() and not quiet & set(args):
        sys.stderr.write("teacher: starting, loading the engine …\r")
        sys.stderr.flush()


def _terminate(signum, frame) -> None:
    # A second signal of the same kind ends the process at once (a second Ctrl-C, say).
    signal.signal(signum, signal.SIG_DFL)
    PENDING_SIGNALS.append(signum)
    raise Terminated(signum)


def _on_signals() -> dict:
    previous = {}
    # SIGINT (Ctrl-C) too: Python's own handler raises KeyboardInterrupt where the signal
    # lands and records nothing, so code there that swallows the exception would let the
    # run go on; recorded, the run loop raises it again before its next step.
    for name in ("SIGTERM", "SIGHUP", "SIGINT"):
        sig = getattr(signal, name, None)
        if sig is not None and threading.current_thread() is threading.main_thread():
            previous[sig] = signal.signal(sig, _terminate)
    return previous


def main(argv: list[str] | None = None) -> int:
    _starting(argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    previous = _on_signals()
    try:
        return _run(args)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        PENDING_SIGNALS.clear()


def _run(args) -> int:
    try:
        return int(args.func(args) or 0)
    except TeacherError as exc:
        print(f"teacher: {exc}", file=sys.stderr)
        return exc.exit_status
    except sqlite3.Error as exc:
        # The store failed where no check caught it first: still one line, no traceback.
        where = getattr(args, "store", None) or "the store"
        print(f"teacher: store {where} failed ({str(exc).splitlines()[0] if str(exc) else exc!r});"
              " check it with `sqlite3 STORE 'PRAGMA integrity_check'` or give another --store",
              file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        signum = getattr(exc, "signum", signal.SIGINT)
        store = getattr(args, "store", None)
        hint = (f"; resume with `teacher tune --resume --store {store}`"
                if args.command == "tune" and store else "")
        print(f"teacher: interrupted by {signal.Signals(signum).name}; everything recorded so "
              f"far is in the store{hint}", file=sys.stderr)
        return 128 + int(signum)


if __name__ == "__main__":
    sys.exit(main())
