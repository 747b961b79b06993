"""The Dask worker plugin that installs the evaluator on every worker, now and later.

Kept apart from engine/runners/executors.py so that nothing imports Dask unless
``--dask`` is given.  A plugin registered with the scheduler is also run on
every worker that joins afterwards: one a nanny restarted after a kill, or one
started later on another host.  So the evaluator is shipped again whenever
workers come back, where a scattered evaluator is lost for good once every
worker holding it has died.
"""

from __future__ import annotations

from collections.abc import Callable

from distributed.diagnostics.plugin import WorkerPlugin


class EvaluatorInstaller(WorkerPlugin):
    """Calls ``install(key, blob)`` in the worker's process: it unpickles the evaluator.

    ``install`` is executors._install, handed in (and pickled by name) so that
    this module imports nothing of ours and executors imports it only for --dask.
    """

    def __init__(self, key: str, blob: bytes, install: Callable[[str, bytes], None],
                 tag: str = ""):
        self.key = key
        self.blob = blob
        self.install = install
        # One name per run: a run that ends unregisters its own plugin only.
        self.name = f"teacher-evaluator-{key[:12]}-{tag}"

    def setup(self, worker) -> None:
        self.install(self.key, self.blob)
