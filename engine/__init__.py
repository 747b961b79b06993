"""TEACHER's inference host: builds the engine from rule files, drives it to the deadline,
guidance statistics, planning, simulation, executors, command line and reports.

From Python: ``from engine import tune`` (engine/api.py)."""

from __future__ import annotations


def __getattr__(name: str):
    # Lazy, so that `import engine.cli` does not import the whole run machinery.
    if name in ("tune", "TuneResult", "make_evaluator"):
        from engine import api

        return getattr(api, name)
    raise AttributeError(f"module 'engine' has no attribute {name!r}")


__all__ = ["tune", "TuneResult", "make_evaluator"]
