"""TEACHER from Python: ``tune``, ``Tuner``, ``TuneConfig`` (docs/architecture.md).

    from engine import tune                    # tune a callable (engine/api.py)
    from engine import Tuner, TuneConfig       # drive one run yourself (engine/run/tuning.py)

Inside, the rooms are packages: cli (the command line), inference (the experta
host), run (one run from seeds to Selected), runners (where tests run),
algorithms (what is tuned, one evaluator builder), statistics (pure maths) and
report (readers of a stored run).
"""

from __future__ import annotations

_API = {"tune": "engine.api", "TuneResult": "engine.api", "make_evaluator": "engine.api",
        "Tuner": "engine.run.tuning", "TuneConfig": "engine.run.tuning"}


def __getattr__(name: str):
    # Lazy, so that `import engine.cli` does not import the whole run machinery.
    if name in _API:
        import importlib

        return getattr(importlib.import_module(_API[name]), name)
    raise AttributeError(f"module 'engine' has no attribute {name!r}")


__all__ = sorted(_API)
