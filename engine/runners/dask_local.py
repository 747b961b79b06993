"""``--dask local:N``: a LocalCluster in a process of its own, not in the driver's.

A LocalCluster built in the driver runs its scheduler (and the workers' nannies)
on the driver's own event loop: at 4 workers x 50 ms tests that cost the driver
about 10.6 ms of CPU per test on other threads, against 3.1 ms with the scheduler
elsewhere (bench/scaling.py, session 3), and the driver is what limits how many
workers a run keeps busy.  So the driver starts this module as a child process
(``python -m engine.runners.dask_local N``), in a session of its own so that a
Ctrl-C at the terminal reaches the driver alone, which closes the cluster.  The
child prints one JSON line with the scheduler's address once all N workers are up,
then waits on its stdin: when the driver closes it, or dies (the pipe closes with
it), the child ends the cluster (its workers killed: they hold nothing the run
needs) and exits.  The driver connects to the address
like to any remote scheduler, so ``local:N`` and ``tcp://...`` share one path.
"""

from __future__ import annotations

import json
import logging
import os
import selectors
import signal
import subprocess
import sys
import tempfile
import time

from knowledge_base.errors import UsageError

# Seconds the cluster may take to start all its workers (a busy machine is slow).
START_TIMEOUT = 120.0
# Dask's defaults that cost CPU in every worker and nanny all the time, idle or not, which
# on a small machine is CPU the scheduler, the workers' event loops and the driver wait
# for (an idle local:16 took 63-66% of a core here; with these, 5%):
# - each worker's statistical profiler samples its threads every 10 ms (only a
#   dashboard reads it, and local:N runs none);
# - each worker and nanny checks its process's memory every 100 ms (1 s still stops a
#   worker that outgrows its memory limit);
# - each server ticks its event loop's health check every 20 ms and samples the
#   system every 500 ms (both only for warnings and the dashboard).
# TEACHER_DASK_DEFAULTS=1 keeps Dask's defaults (bench/scaling.py's dask-defaults arm).
CONFIG = {} if os.environ.get("TEACHER_DASK_DEFAULTS") else {
    "distributed.worker.profile.enabled": False,
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
}
# Seconds the child may take to end its cluster before the driver kills it.
CLOSE_TIMEOUT = 10.0


class LocalClusterProcess:
    """A LocalCluster of ``workers`` single-thread worker processes, in a child process.

    ``address`` is its scheduler's; ``close()`` ends the child and every process
    it started, waiting at most ``timeout`` seconds before killing them.
    """

    def __init__(self, workers: int, *, start_timeout: float = START_TIMEOUT):
        # The workers unpickle the evaluator and our functions by reference: they
        # need the driver's import path (a user's evaluator module included).
        path = [p or os.getcwd() for p in sys.path]
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(dict.fromkeys(path))}
        self._log = tempfile.TemporaryFile()
        self.proc: subprocess.Popen | None = subprocess.Popen(
            [sys.executable, "-m", "engine.runners.dask_local", str(workers)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._log, env=env,
            start_new_session=True)
        try:
            self.address = self._read_address(workers, start_timeout)
        except BaseException:
            self.close(timeout=0)
            raise

    def _read_address(self, workers: int, timeout: float) -> str:
        proc = self.proc
        sel = selectors.DefaultSelector()
        sel.register(proc.stdout, selectors.EVENT_READ)
        end = time.monotonic() + timeout
        line = b""
        try:
            while not line.endswith(b"\n"):
                left = end - time.monotonic()
                if left <= 0 or not sel.select(left):
                    raise UsageError(f"--dask local:{workers}: the local cluster did not start "
                                     f"within {timeout:g} s; give fewer workers")
                chunk = os.read(proc.stdout.fileno(), 4096)
                if not chunk:
                    raise UsageError(f"--dask local:{workers}: the local cluster did not start "
                                     f"({self._last_error()})")
                line += chunk
        finally:
            sel.close()
        return json.loads(line)["address"]

    def _last_error(self) -> str:
        self._log.seek(0)
        lines = [x.strip() for x in self._log.read().decode(errors="replace").splitlines()]
        lines = [x for x in lines if x]
        return lines[-1] if lines else f"exit status {self.proc.poll()}"

    def close(self, timeout: float | None = CLOSE_TIMEOUT) -> None:
        proc, self.proc = self.proc, None
        if proc is None:
            return
        try:
            if proc.stdin is not None:
                proc.stdin.close()  # the child's signal to close its cluster
            proc.wait(timeout=timeout)
        except BaseException:  # TimeoutExpired, or a second Ctrl-C: stop it now
            self._kill(proc)
            if not isinstance(sys.exc_info()[1], subprocess.TimeoutExpired):
                raise
        finally:
            self._kill(proc)  # anything of its session that outlived it
            if proc.stdout is not None:
                proc.stdout.close()
            self._log.close()

    @staticmethod
    def _kill(proc: subprocess.Popen) -> None:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        proc.wait()


# ------------------------------------------------------------------ the child


def _serve(workers: int) -> int:
    # Ctrl-C belongs to the driver (this is a session of its own anyway); a SIGTERM
    # ends the cluster like the end of stdin does.
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def stop(signum, frame):
        raise SystemExit(0)

    signal.signal(signal.SIGTERM, stop)
    import warnings

    import dask
    from distributed import LocalCluster

    dask.config.set(CONFIG)

    # The workers' scratch space is this cluster's own, so that ending it leaves nothing.
    local = tempfile.mkdtemp(prefix="teacher-dask-")
    cluster = None
    try:
        with warnings.catch_warnings():  # e.g. "Port 8787 is already in use"
            warnings.simplefilter("ignore")
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   host="127.0.0.1", dashboard_address=None,
                                   local_directory=local, silence_logs=logging.CRITICAL + 1)
        sys.stdout.write(json.dumps({"address": cluster.scheduler_address}) + "\n")
        sys.stdout.flush()
        while sys.stdin.buffer.read(4096):
            pass  # the driver writes nothing; EOF is its close (or its death)
    finally:
        _end(cluster, local)
    return 0


def _end(cluster, local: str) -> None:
    """End the cluster at once: its workers, its scratch space, then this process and
    anything else of its process group.

    The driver has closed its client (or died) by now, and the cluster holds nothing
    worth keeping: a graceful ``cluster.close()`` took 2-4.5 s at 16 workers on a
    loaded 2-core machine (bench/scaling.py counted it in the run's wall time), this
    takes a few ms.  The process group goes last, with this process in it, so that a
    worker a nanny restarted meanwhile does not outlive it."""
    import shutil

    for nanny in list(getattr(cluster, "workers", {}).values()):
        pid = getattr(nanny, "pid", None)
        if pid:
            try:
                os.kill(pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
    shutil.rmtree(local, ignore_errors=True)
    sys.stdout.flush()
    if os.getpgid(0) == os.getpid():  # the group the driver made for it, nobody else's
        os.killpg(0, signal.SIGKILL)
    os._exit(0)


if __name__ == "__main__":
    sys.exit(_serve(int(sys.argv[1])))
