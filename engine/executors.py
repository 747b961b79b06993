"""Test runners: where subtests run.

A runner has ``width`` (tests it can run at once), ``submit(cid=, params=,
image=, seq=)``, ``completed(wait=)`` -> list of engine.tuning.Finished,
``pending()``, ``busy`` (seconds spent evaluating) and ``close()``.
"""

from __future__ import annotations

from engine.tuning import InlineRunner


def runner_for(args, evaluator):
    """The runner the command line asks for (in-process for now)."""
    return InlineRunner(evaluator)
