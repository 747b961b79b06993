"""The Dask worker plugin that installs the evaluator on every worker, now and later.

Kept apart from engine/executors.py so that nothing imports Dask unless
``--dask`` is given.  A plugin registered with the scheduler is also run on
every worker that joins afterwards: one a nanny restarted after a kill, or one
started later on another host.  So the evaluator is shipped again whenever
workers come back, where a scattered evaluator is lost for good once every
worker holding it has died.
"""

from __future__ import annotations

from distributed.diagnostics.plugin import WorkerPlugin

from engine import executors


class EvaluatorInstaller(WorkerPlugin):
    """Unpickles the evaluator ``blob`` under ``key`` in the worker's process."""

    def __init__(self, key: str, blob: bytes):
        self.key = key
        self.blob = blob
        self.name = f"teacher-evaluator-{key[:12]}"

    def setup(self, worker) -> None:
        executors._install(self.key, self.blob)
