"""Test runners: where subtests run, behind one small interface.

A runner has ``width`` (tests it can run at once), ``ahead`` (how many tests per slot the
rules should decide by default when the budget allows, engine/run/tuning.py), ``submit(cid=, params=,
image=, seq=)``, ``completed(wait=, timeout=None)`` -> list of
:class:`Finished`, ``pending()`` (tests submitted and not yet handed back),
``cancel(reason)`` -> the tests in flight as failed :class:`Finished`,
``busy`` (summed wall seconds of tests) and ``close()``.

One runner, :class:`ExecutorRunner`, serves every place a test can run: it
drives a ``concurrent.futures.Executor`` supplied by a backend (in this
process; a local process pool; a Dask cluster, its tests sent and fetched in
bursts, engine/runners/dask_batch.py).  The evaluator is shipped to each worker
once (a pool initializer, or a Dask worker plugin), never with each test, and
opens its image database once per process.

Whatever goes wrong in a test becomes a value: an exception, a test longer
than the per-test timeout, a worker process that dies - each is a
``Finished`` whose Measurement is a failure with its reason, and the run goes
on.  Results are handed back in test order (``ordered``): a test that
finishes early waits for the tests issued before it, so the engine decides
on the same information whatever the timing, and a seeded run with the same
width repeats exactly.
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import multiprocessing
import os
import pickle
import signal
import threading
import time
import uuid
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

from knowledge_base.errors import TeacherError, UsageError
from knowledge_base.evaluator import Evaluator, Measurement
from knowledge_base.space import Params

# Seconds to wait for a Dask scheduler to answer before giving up (Dask retries a
# refused connection until then; a busy scheduler can take seconds to answer).
DASK_CONNECT_TIMEOUT = 10.0
CANCELLED_AT_DEADLINE = "cancelled at the deadline"
# A worker that does not answer HARD_LIMIT_FACTOR * timeout + HARD_LIMIT_GRACE
# seconds after a test was submitted is stopped, even if it should have
# interrupted the test itself.
HARD_LIMIT_FACTOR = 2.0
HARD_LIMIT_GRACE = 5.0
# Worker deaths in consecutive tests after which a run stops.
MAX_DEATHS_IN_A_ROW = 5


@dataclass(frozen=True)
class Finished:
    """A test that came back: its measurement and the wall seconds it took."""

    cid: int
    image: str
    seq: int
    measurement: Measurement
    wall: float


def expected_seconds(walls: Sequence[float]) -> float:
    """How long the next test will likely take: the 90th percentile of the recent ones.

    A high quantile rather than the mean, because a test that cannot finish before
    a duration deadline must not be started, and candidates differ in cost.
    """
    recent = sorted(walls[-50:])
    if not recent:
        return 0.0
    return float(recent[min(len(recent) - 1, int(0.9 * len(recent)))])


# --------------------------------------------------------------- worker side

_INSTALLED: dict[str, Evaluator] = {}


@dataclass(frozen=True)
class _Installed:
    """Names the evaluator a pool initializer installed in the worker process."""

    key: str


def _install(key: str, blob: bytes, driver: int | None = None) -> None:
    # Ctrl-C in a terminal reaches the whole process group: the driver ends the run and
    # closes the pool, and a worker left with Python's handler would print a traceback
    # from the middle of its test.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if driver is not None:
        _watch_driver(driver)
    _INSTALLED[key] = pickle.loads(blob)


def _watch_driver(pid: int, interval: float = 0.5) -> None:
    """End this worker as soon as the driver process ``pid`` is gone.

    A pool worker's parent is the forkserver, not the driver, and it holds the
    driver's inherited stdout and stderr: left alive after the driver is killed,
    it would keep a pipe reader waiting for ever.  A pidfd (Linux) wakes the
    watchdog the moment the driver dies; elsewhere it polls.
    """
    import select

    def end_if_gone() -> None:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            os._exit(1)
        except PermissionError:
            pass  # alive, owned by someone else

    try:
        fd = os.pidfd_open(pid)
    except (AttributeError, OSError):
        fd = None
        end_if_gone()

    def watch() -> None:
        while True:
            if fd is not None:
                poller = select.poll()
                poller.register(fd, select.POLLIN)
                if poller.poll(None):
                    os._exit(1)
            else:
                time.sleep(interval)
                end_if_gone()

    threading.Thread(target=watch, name="teacher-driver-watchdog", daemon=True).start()


# A worker process of the stereo matcher holds about this much memory (numpy,
# OpenCV, the image database); more workers than memory allows are not started.
WORKER_MEMORY_MB = 150
# Tests are CPU-bound: more than this many workers per core only queue for it.
WORKERS_PER_CORE = 8


def available_memory_mb() -> float | None:
    """Memory the system can still give (MemAvailable), in MB; None if unknown."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) / 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (ValueError, OSError, AttributeError):
        return None


def worker_cap(*, cores: bool = True) -> tuple[int, str]:
    """The most worker processes this machine can run, and why: half the available
    memory at WORKER_MEMORY_MB a worker, and (``cores``) WORKERS_PER_CORE per core."""
    caps = []
    mem = available_memory_mb()
    if mem is not None:
        caps.append((max(1, int(mem / 2 / WORKER_MEMORY_MB)),
                     f"{mem / 1024:.1f} GB of memory free at about {WORKER_MEMORY_MB} MB "
                     "a worker, half of it for workers"))
    if cores:
        n = os.cpu_count() or 1
        caps.append((WORKERS_PER_CORE * n,
                     f"{n} core{'s' if n != 1 else ''} at most {WORKERS_PER_CORE} workers each"))
    if not caps:
        return 1 << 30, "no limit known"
    return min(caps)


class _TestTimeout(BaseException):
    """Raised in a test by its alarm; a BaseException, so ``except Exception`` in
    the algorithm under tuning does not swallow it."""


def _alarm(signum, frame):
    raise _TestTimeout


def timeout_failure(timeout: float, seconds: float = 0.0) -> Measurement:
    return Measurement.failed(f"exceeded the per-test timeout of {timeout:g} s", seconds)


def subtest(evaluator, params: Params, image: str,
            timeout: float | None = None) -> tuple[Measurement, float]:
    """Run one test where it lands; an exception becomes a failed Measurement.

    With ``timeout``, a test still running after that many seconds is interrupted
    by an alarm where the process's main thread runs it (a pool worker, or the
    driver itself); elsewhere (a Dask worker thread) the driver enforces it.
    """
    if isinstance(evaluator, _Installed):
        evaluator = _INSTALLED[evaluator.key]
    armed = (timeout is not None and hasattr(signal, "setitimer")
             and threading.current_thread() is threading.main_thread())
    t0 = time.perf_counter()
    previous = None
    try:
        if armed:
            previous = signal.signal(signal.SIGALRM, _alarm)
            signal.setitimer(signal.ITIMER_REAL, timeout)
        m = evaluator.evaluate(params, image)
        if not isinstance(m, Measurement):
            m = Measurement.failed(f"evaluator returned {type(m).__name__}, not a Measurement")
    except _TestTimeout:
        m = timeout_failure(timeout, time.perf_counter() - t0)
    except Exception as exc:  # noqa: BLE001 - the algorithm's fault, recorded, never fatal
        m = Measurement.failed(f"{type(exc).__name__}: {exc}".splitlines()[0])
    except SystemExit as exc:
        # An evaluator that calls exit() fails its test; it does not end the run.
        m = Measurement.failed(f"the evaluator called exit({exc.code!r})")
    finally:
        if armed:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, previous)
    # An evaluator with a direction (engine/algorithms/registry.py) maximises any real number.
    signed = (getattr(evaluator, "direction", None) or "quality") != "quality"
    return m.checked(signed=signed), time.perf_counter() - t0


# ------------------------------------------------------------------ backends


class InlineExecutor(cf.Executor):
    """Runs each call at once, in this process, inside ``submit``."""

    def submit(self, fn, /, *args, **kwargs):
        fut: cf.Future = cf.Future()
        fut.set_running_or_notify_cancel()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001 - the future carries it
            fut.set_exception(exc)
        return fut


class InlineBackend:
    """Tests in the driver's own process: for tests and debugging."""

    name = "inline"
    interrupts = True  # the alarm of ``subtest`` stops a test; nothing else can

    def __init__(self, evaluator: Evaluator):
        self.evaluator = evaluator
        self.executor = InlineExecutor()
        self.width = 1
        self.generation = 0

    def submit(self, params: Params, image: str, seq: int, timeout: float | None) -> cf.Future:
        return self.executor.submit(subtest, self.evaluator, params, image, timeout)

    def stop(self, futures) -> bool:
        return False  # inline tests are over before anyone could stop them

    def reset(self) -> None:
        pass

    def close(self) -> None:
        pass


def _pool_context():
    # forkserver: workers start from a clean process, not from a copy of a driver
    # that may hold threads (a live display, a Dask client) and open files.
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


class ProcessBackend:
    """A local ``ProcessPoolExecutor`` of ``workers`` processes.

    The evaluator is pickled once and installed by the pool's initializer, so
    each worker receives it (and opens its database) once.  A pool whose
    worker died is replaced; a pool running a test past its timeout is killed
    and replaced (a running call cannot be interrupted otherwise).
    """

    name = "processes"
    interrupts = True

    def __init__(self, evaluator: Evaluator, workers: int):
        if workers < 1:
            raise UsageError(f"--workers {workers}: give at least 1 (or 0 to test in-process)")
        cap, why = worker_cap(cores=False)
        if workers > cap:
            raise UsageError(f"--workers {workers}: this machine can run at most {cap} "
                             f"({why}); give fewer")
        self.width = workers
        self.blob = pickle.dumps(evaluator)
        self.ref = _Installed(hashlib.sha1(self.blob).hexdigest())
        self.pool: cf.ProcessPoolExecutor | None = None
        self.generation = 0
        self._ensure()

    def _ensure(self) -> cf.ProcessPoolExecutor:
        if self.pool is None:
            pool = cf.ProcessPoolExecutor(
                max_workers=self.width, mp_context=_pool_context(),
                initializer=_install, initargs=(self.ref.key, self.blob, os.getpid()),
            )
            # Start every worker now, so that a test's clock (which starts when it is
            # submitted) does not include starting a process and importing numpy.
            cf.wait([pool.submit(time.sleep, 0.05) for _ in range(self.width)])
            self.pool = pool
        return self.pool

    def submit(self, params: Params, image: str, seq: int, timeout: float | None) -> cf.Future:
        try:
            return self._ensure().submit(subtest, self.ref, params, image, timeout)
        except cf.BrokenExecutor:
            # A worker died before any future told us; the tests in flight report it.
            self.reset()
            return self._ensure().submit(subtest, self.ref, params, image, timeout)

    def stop(self, futures) -> bool:
        """Kill the pool (no other way to stop a running call); every test in it is lost."""
        self.reset()
        return True

    def reset(self) -> None:
        pool, self.pool = self.pool, None
        self.generation += 1
        if pool is None:
            return
        for proc in list(getattr(pool, "_processes", {}).values()):
            if proc.is_alive():
                proc.kill()
        pool.shutdown(wait=False, cancel_futures=True)

    def close(self, grace: float = 2.0) -> None:
        """End the pool: idle workers exit at once; a worker still running a test (a run
        interrupted mid-test, whose tests in flight are not recorded and run again on
        resume) is given ``grace`` seconds, then killed."""
        pool, self.pool = self.pool, None
        if pool is None:
            return
        procs = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        end = time.monotonic() + grace
        for proc in procs:
            proc.join(max(0.0, end - time.monotonic()))
            if proc.is_alive():
                proc.kill()


def _parse_dask(target: str) -> tuple[str | None, int | None]:
    """``local:N`` / ``local`` -> (None, N); anything else is a scheduler address."""
    if target == "local" or target.startswith("local:"):
        count = target.partition(":")[2] or str(os.cpu_count() or 1)
        if not count.isdigit() or int(count) < 1:
            raise UsageError(f"--dask {target}: give local:N with N >= 1 workers, e.g. local:2")
        return None, int(count)
    if "://" not in target:
        target = "tcp://" + target
    return target, None


class RunnerLost(TeacherError):
    """The place tests run is gone (the Dask scheduler, or every worker for too long).

    The run stops; the tests in flight are not recorded, so ``teacher tune
    --resume`` runs them again once the cluster is back.
    """


# Seconds a Dask cluster may have no worker at all before the run stops.
DASK_WORKER_GRACE = 30.0
# How often, at most, the driver asks the scheduler how many workers it has.
DASK_POLL = 1.0


def _quiet_dask() -> None:
    # Dask logs to stderr (nanny warnings, reconnect attempts); in this process that
    # would mix with the --json event stream and the live view.  What matters reaches
    # the run as recorded failures or a RunnerLost stop instead.
    import logging

    prefixes = ("distributed", "tornado", "bokeh")
    names = [n for n in list(logging.root.manager.loggerDict)
             if n.split(".")[0] in prefixes]
    for name in (*prefixes, *names):
        # Dask's logging config gives some children levels of their own.
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)


class DaskBackend:
    """A Dask cluster: an existing one, or a LocalCluster in a process of its own.

    ``target`` is a scheduler address (``tcp://host:8786``) or ``local:N``
    (N single-thread worker processes on this machine, loopback only, with
    their scheduler in a child process: engine/runners/dask_local.py).  Tests go
    out and come back in bursts (engine/runners/dask_batch.py).  The
    evaluator is installed on every worker by a worker plugin, which the
    scheduler also runs on each worker that joins later (a nanny's restart after
    a kill, a new host), so a cluster that loses workers and gets them back goes
    on.  A test whose worker died is re-run by Dask on another worker; after a
    few deaths it raises KilledWorker, recorded as the test's failure.  With the
    scheduler gone, or no worker at all for ``worker_grace`` seconds, the run
    stops (:class:`RunnerLost`) and can be resumed.
    """

    name = "dask"
    interrupts = False  # tests run in worker threads, where no alarm reaches them

    def __init__(self, evaluator: Evaluator, target: str, *,
                 worker_grace: float = DASK_WORKER_GRACE, burst: bool = True):
        try:
            from distributed import Client

            from engine.runners.dask_plugin import EvaluatorInstaller
        except ImportError:
            raise UsageError("--dask needs Dask: pip install 'teacher[distributed]'") from None
        _quiet_dask()
        address, local = _parse_dask(target)
        self.target = target
        self.worker_grace = worker_grace
        self.cluster = None
        if local is not None:
            # The cluster (scheduler, nannies) in a process of its own
            # (engine/runners/dask_local.py): in the driver's, its scheduler cost the
            # driver ~3x the CPU per test of the client alone.
            from engine.runners.dask_local import LocalClusterProcess

            self.cluster = LocalClusterProcess(local)
            address = self.cluster.address
        try:
            self.client = Client(address, timeout=DASK_CONNECT_TIMEOUT)
        except (OSError, TimeoutError) as exc:
            if self.cluster is not None:
                self.cluster.close()
            raise UsageError(
                f"--dask {target}: no Dask scheduler answered within "
                f"{DASK_CONNECT_TIMEOUT:g} s ({type(exc).__name__}); start one with "
                f"`dask scheduler` or check the address"
            ) from None
        except BaseException:
            if self.cluster is not None:
                self.cluster.close()
            raise
        self.address = self.client.scheduler.address
        blob = pickle.dumps(evaluator)
        self.ref = _Installed(hashlib.sha1(blob).hexdigest())
        try:
            self.client.wait_for_workers(1, timeout=worker_grace)
        except (TimeoutError, OSError):
            self.client.close()
            if self.cluster is not None:
                self.cluster.close()
            raise UsageError(
                f"--dask {target}: the scheduler at {self.address} has had no worker for "
                f"{worker_grace:g} s; start some with `dask worker {self.address}`") from None
        self.width = max(1, sum(self.client.nthreads().values()))
        # Two tests decided per worker thread by default (where the budget allows): a
        # test's round trip through the scheduler (~27 ms at 32 workers, bench/scaling.py)
        # otherwise leaves each worker idle between its tests; a second one waits in the
        # worker's queue instead.
        self.ahead = 2
        self.tag = uuid.uuid4().hex[:8]
        self._submitted = 0
        self.plugin = EvaluatorInstaller(self.ref.key, blob, _install, self.tag)
        self.client.register_plugin(self.plugin)
        # One client.map and one gather per burst of tests (engine/runners/dask_batch.py);
        # burst=False is Dask's own executor, a map and a gather per test (the baseline
        # of bench/scaling.py's dask-pertest).
        from engine.runners.dask_batch import BurstExecutor, PerTestExecutor

        self.executor = (BurstExecutor if burst else PerTestExecutor)(self.client, subtest)
        self.keys: dict[cf.Future, str] = {}
        self.generation = 0
        self._polled = 0.0
        self._empty_since: float | None = None
        self.restarts = 0

    def submit(self, params: Params, image: str, seq: int, timeout: float | None) -> cf.Future:
        self.check()
        # Unique per submission (a test run again after a restart gets a new key); a
        # counter, not uuid4, which reads the system's random source twice per test.
        self._submitted += 1
        key = f"teacher-subtest-{self.tag}-{seq}-{self._submitted}"
        fut = self.executor.submit(self.ref, params, image, None, key=key)
        self.keys[fut] = key
        fut.add_done_callback(lambda f: self.keys.pop(f, None))
        return fut

    def flush(self) -> None:
        """Send the tests decided since the last flush, in one burst."""
        self.check()
        self.executor.flush()

    def check(self, *, force: bool = False) -> None:
        """Raise RunnerLost if the scheduler is gone or no worker has been left for long."""
        if self.client.status != "running":
            raise RunnerLost(f"the Dask scheduler at {self.address} is gone "
                             f"(client {self.client.status})")
        now = time.monotonic()
        if now - self._polled < DASK_POLL and not force:
            return
        self._polled = now
        try:
            workers = len(self.client.nthreads())
        except (OSError, TimeoutError) as exc:
            raise RunnerLost(f"the Dask scheduler at {self.address} does not answer "
                             f"({type(exc).__name__})") from None
        if workers:
            self._empty_since = None
            return
        if self._empty_since is None:
            self._empty_since = now
        elif now - self._empty_since > self.worker_grace:
            raise RunnerLost(f"no Dask worker has been left at {self.address} for "
                             f"{self.worker_grace:g} s")

    def stop(self, futures) -> bool:
        """Cancel the tests and restart the workers running them; the others carry on.

        Which workers run them is asked before cancelling (the scheduler forgets a
        cancelled test), and the restart (public ``Client.restart_workers``, nanny
        workers only) runs in a thread so the driver goes on dispatching meanwhile.
        """
        keys = {self.keys.get(f) for f in futures} - {None}
        try:
            busy = [w for w, running in self.client.processing().items()
                    if keys & {str(k) for k in running}]
        except Exception:  # noqa: BLE001 - the scheduler is gone; check() says so next
            busy = []
        for f in futures:
            f.cancel()
        if busy:
            self.restarts += len(busy)
            threading.Thread(target=self._restart, args=(busy,), daemon=True).start()
        return False

    def _restart(self, workers) -> None:
        try:
            self.client.restart_workers(workers, timeout=30, raise_for_error=False)
        except Exception:  # noqa: BLE001, S110 - a worker without a nanny cannot be restarted
            pass

    def reset(self) -> None:
        pass

    def close(self) -> None:
        try:
            self.executor.close()
        except Exception:  # noqa: BLE001, S110 - cleanup only
            pass
        try:
            if self.client.status == "running" and self.cluster is None:
                # A long-lived cluster should not collect one plugin per run.
                self.client.unregister_worker_plugin(self.plugin.name)
        except Exception:  # noqa: BLE001, S110 - cleanup only
            pass
        try:
            self.client.close(timeout=5)
        except Exception:  # noqa: BLE001, S110 - a client of a lost scheduler
            pass
        finally:
            if self.cluster is not None:
                self.cluster.close(timeout=10)


# -------------------------------------------------------------------- runner


@dataclass
class _InFlight:
    cid: int
    params: Params
    image: str
    seq: int
    started: float
    future: cf.Future
    generation: int
    submitted: float  # perf_counter before the backend's submit (for hops)


class ExecutorRunner:
    """Runs tests on a backend's executor and hands them back as :class:`Finished`.

    timeout  seconds a test may take (wall, from submission); None = no limit
    ordered  hand results back in test order (reproducible decisions)
    """

    def __init__(self, backend, *, timeout: float | None = None, ordered: bool = True):
        if timeout is not None and timeout <= 0:
            raise UsageError("--test-timeout must be a positive duration such as 30s")
        self.backend = backend
        self.width = backend.width
        self.ahead = getattr(backend, "ahead", 1)
        self.timeout = timeout
        # Where the worker interrupts a test itself, the driver waits longer before it
        # stops the worker (a call stuck in C code ignores the alarm); the clock starts
        # at submission, which includes starting a worker process.
        self.limit = None if timeout is None else (
            HARD_LIMIT_FACTOR * timeout + HARD_LIMIT_GRACE if backend.interrupts else timeout)
        self.ordered = ordered
        self.busy = 0.0
        # Tests in a row whose worker process died: an evaluator that ends its
        # process would otherwise restart the pool once per test for the whole budget.
        self.deaths_in_a_row = 0
        self._flight: dict[int, _InFlight] = {}
        self._ready: dict[int, Finished] = {}
        # When each result arrived back from its worker (stamped by the future's
        # callback), and for each submission after one, the seconds since the oldest
        # arrival not yet followed by a submission: how long a freed worker waited
        # for the driver to give it the next test (bench/scaling.py reads ``gaps``).
        self._arrivals: deque[float] = deque()
        # Futures done, in the order they came back (their done-callback appends them
        # and wakes the driver): a look at what is back handles just those, in one
        # pass, however many tests are in flight.
        self._back: deque[tuple[cf.Future, float]] = deque()
        self._seq_of: dict[cf.Future, int] = {}
        # For each test that came back: ``hops``, its seconds in flight outside the
        # evaluator (from submission to arrival, less the wall the worker measured: the
        # way out, the queue and the way back), and ``holds``, the seconds it then waited
        # for an earlier test so that results go back in test order (bench/scaling.py).
        self.hops: list[float] = []
        self.holds: list[float] = []
        self._arrived_at: dict[int, float] = {}
        self._wake = threading.Event()
        # CPU seconds the driver's thread spent in submit() and completed() (waiting
        # excluded): the runner's own share of the driver's cost per test.
        self.cpu = 0.0
        self.gaps: list[float] = []

    def __repr__(self) -> str:
        return f"ExecutorRunner({self.backend.name}, width={self.width})"

    def submit(self, *, cid: int, params: Params, image: str, seq: int) -> None:
        t0 = time.thread_time()
        self._flight[seq] = self._start(cid, params, image, seq)
        self.cpu += time.thread_time() - t0

    def _start(self, cid, params, image, seq) -> _InFlight:
        now = time.perf_counter()
        fut = self.backend.submit(params, image, seq, self.timeout)
        if self._arrivals:
            self.gaps.append(now - self._arrivals.popleft())
        self._seq_of[fut] = seq
        fut.add_done_callback(self._arrived)
        # The test's clock (timeouts, a failure's wall) starts once the backend has it
        # (a pool started for it is not the test's time); its hop counts from ``now``.
        return _InFlight(cid, params, image, seq, time.perf_counter(), fut,
                         self.backend.generation, now)

    def _arrived(self, future) -> None:
        # In the thread that finished the future (a pool's manager, Dask's event loop).
        now = time.perf_counter()
        self._arrivals.append(now)
        self._back.append((future, now))
        self._wake.set()

    def pending(self) -> int:
        return len(self._flight) + len(self._ready)

    def completed(self, *, wait: bool, timeout: float | None = None) -> list[Finished]:
        """Tests back so far; with ``wait``, block until one is (or ``timeout`` s pass)."""
        t0 = time.thread_time()
        try:
            return self._completed(wait, timeout)
        finally:
            self.cpu += time.thread_time() - t0

    def _completed(self, wait: bool, timeout: float | None) -> list[Finished]:
        end = None if timeout is None else time.perf_counter() + max(0.0, timeout)
        flush = getattr(self.backend, "flush", None)
        if flush is not None:
            # The engine has decided what it can: the tests queued since the last
            # look go out together (Dask: one graph for the burst).
            flush()
        while True:
            self._wake.clear()  # before the look: an arrival after it wakes the wait
            self._harvest()
            out = self._release()
            if out or not wait or not self._flight:
                return out
            now = time.perf_counter()
            limit = None if end is None else end - now
            if limit is not None and limit <= 0:
                return out
            if self.limit is not None:
                first = min(f.started for f in self._flight.values()) + self.limit - now
                limit = first if limit is None else min(limit, first)
            check = getattr(self.backend, "check", None)
            if check is not None:
                # A backend that can lose its workers is asked while the driver waits.
                check()
                limit = DASK_POLL if limit is None else min(limit, DASK_POLL)
            self._wake.wait(None if limit is None else max(limit, 0.0) + 1e-3)

    def cancel(self, reason: str = CANCELLED_AT_DEADLINE) -> list[Finished]:
        """Stop every test in flight; each comes back as a failure with ``reason``.

        Tests already back (an inline test is back when submit returns) are
        results, handed back by the next ``completed()``, not stopped tests."""
        self._harvest()
        if not self._flight:
            return []
        now = time.perf_counter()
        flights = list(self._flight.values())
        self._flight.clear()
        self.backend.stop([f.future for f in flights])
        out = []
        for f in sorted(flights, key=lambda f: f.seq):
            wall = now - f.started
            self.busy += wall
            out.append(Finished(f.cid, f.image, f.seq, Measurement.failed(reason), wall))
        return out

    def close(self) -> None:
        if self._flight:
            self.backend.stop([f.future for f in self._flight.values()])
            self._flight.clear()
        self.backend.close()

    # -------------------------------------------------------------- inside

    def _harvest(self) -> None:
        now = time.perf_counter()
        broken = False
        while self._back:
            fut, arrival = self._back.popleft()
            seq = self._seq_of.pop(fut, None)
            f = self._flight.get(seq)
            if f is None or f.future is not fut:
                continue  # cancelled, timed out or run again: handled already
            del self._flight[seq]
            self._arrived_at[seq] = arrival
            try:
                m, wall = f.future.result()
                self.hops.append(arrival - f.submitted - wall)
            except cf.BrokenExecutor:
                broken = broken or f.generation == self.backend.generation
                m, wall = (Measurement.failed("the worker process died during the test"),
                           now - f.started)
                self.deaths_in_a_row += 1
            except cf.CancelledError:
                # Cancelled by Dask because the scheduler went away: stop the run,
                # leaving this test unrecorded, to be run again on resume.
                check = getattr(self.backend, "check", None)
                if check is not None:
                    self._flight[seq] = f
                    check(force=True)
                    del self._flight[seq]
                m, wall = Measurement.failed("the test was cancelled"), now - f.started
            except Exception as exc:  # noqa: BLE001 - KilledWorker, unpicklable results...
                text = f"{type(exc).__name__}: {exc}".splitlines()[0]
                m, wall = Measurement.failed(f"the test could not run: {text}"), now - f.started
            else:
                self.deaths_in_a_row = 0
            self._finish(f, m, wall)
        expired = [] if self.limit is None else [
            f for f in self._flight.values() if now - f.started > self.limit]
        if expired:
            for f in expired:
                del self._flight[f.seq]
                self._finish(f, timeout_failure(self.timeout), now - f.started)
            if self.backend.stop([f.future for f in expired]):
                self._resubmit()
        elif broken:
            if self.deaths_in_a_row >= MAX_DEATHS_IN_A_ROW:
                raise TeacherError(
                    f"the worker processes died in {self.deaths_in_a_row} tests in a row (does "
                    "the evaluator end its process?); the run stopped with its results kept")
            self.backend.reset()
            # Tests in flight when a worker died are failures (BrokenProcessPool says
            # nothing about which test killed it); their futures report it on the next look.

    def _resubmit(self) -> None:
        """After the backend dropped its workers, run the innocent tests in flight again."""
        for seq, f in list(self._flight.items()):
            if f.generation != self.backend.generation:
                self._flight[seq] = self._start(f.cid, f.params, f.image, f.seq)

    def _finish(self, f: _InFlight, m: Measurement, wall: float) -> None:
        if self.timeout is not None and wall > self.timeout and m.failure is None:
            m = timeout_failure(self.timeout, m.seconds)
        self.busy += wall
        self._ready[f.seq] = Finished(f.cid, f.image, f.seq, m, wall)

    def _release(self) -> list[Finished]:
        if not self._ready:
            return []
        if self.ordered and self._flight:
            first = min(self._flight)
            seqs = sorted(s for s in self._ready if s < first)
        else:
            seqs = sorted(self._ready)
        if seqs:
            now = time.perf_counter()
            arrived = self._arrived_at
            self.holds.extend(now - arrived.pop(s, now) for s in seqs)
        return [self._ready.pop(s) for s in seqs]


# ------------------------------------------------------------------ makers


class InlineRunner(ExecutorRunner):
    """Tests in this process, each run at once when it is submitted."""

    def __init__(self, evaluator: Evaluator, *, timeout: float | None = None):
        super().__init__(InlineBackend(evaluator), timeout=timeout)
        self.evaluator = evaluator


def process_runner(evaluator: Evaluator, workers: int | None = None, *,
                   timeout: float | None = None, ordered: bool = True) -> ExecutorRunner:
    """A local pool of ``workers`` processes (default: this machine's cores)."""
    return ExecutorRunner(ProcessBackend(evaluator, workers or os.cpu_count() or 1),
                          timeout=timeout, ordered=ordered)


def dask_runner(evaluator: Evaluator, target: str, *, timeout: float | None = None,
                ordered: bool = True, worker_grace: float = DASK_WORKER_GRACE,
                burst: bool = True) -> ExecutorRunner:
    """A Dask cluster: ``tcp://host:8786`` or ``local:N``."""
    return ExecutorRunner(DaskBackend(evaluator, target, worker_grace=worker_grace,
                                      burst=burst),
                          timeout=timeout, ordered=ordered)


def runner_for(evaluator: Evaluator, *, workers: int | None = None, dask: str | None = None,
               timeout: float | None = None, json_events: bool = False) -> ExecutorRunner:
    """The runner asked for: ``dask`` (an address or local:N), else ``workers`` processes.

    ``workers`` None means this machine's cores, 0 this process; ``timeout``
    seconds after which a test is recorded as failed (None: no limit).
    """
    target = dask
    if target:
        if workers is not None:
            raise UsageError("give --workers N (local processes) or --dask ADDRESS, not both")
        return dask_runner(evaluator, target, timeout=timeout)
    if workers is None:
        workers = os.cpu_count() or 1
    if workers < 0:
        raise UsageError(f"--workers {workers}: give 0 (in-process) or more")
    if workers == 0:
        return InlineRunner(evaluator, timeout=timeout)
    return process_runner(evaluator, capped_workers(workers, json_events=json_events),
                          timeout=timeout)


def capped_workers(workers: int, *, json_events: bool = False) -> int:
    """``workers``, or the machine's cap with one line on stderr saying so."""
    import json
    import sys

    cap, why = worker_cap()
    if workers <= cap:
        return workers
    if json_events:
        print(json.dumps({"event": "workers_capped", "requested": workers, "workers": cap,
                          "reason": why}, sort_keys=True), file=sys.stderr)
    else:
        print(f"teacher: --workers {workers} is more than this machine runs well ({why}); "
              f"using {cap}", file=sys.stderr)
    return cap
