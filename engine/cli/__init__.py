"""The ``teacher`` command line.

Each subcommand lives in its own module (``engine/cli/<name>.py``) exposing
``register(subparsers)`` which adds its parser and sets ``func`` to a function
``(args) -> int``.  This module only assembles them and turns the errors a user
can cause into one line and an exit status: 2 for usage, 1 for runtime.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from knowledge_base.errors import TeacherError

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


def main(argv: list[str] | None = None) -> int:
    _starting(argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except TeacherError as exc:
        print(f"teacher: {exc}", file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt:
        print("teacher: interrupted; everything recorded so far is in the store", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
