"""Tests on a Dask cluster in bursts: one ``client.map`` per burst, one gather per burst.

Dask's own ``Client.get_executor()`` sends each test to the scheduler as a graph
of its own and fetches each result with a gather of its own, so the client pays
a round of messages per test: about 2.6-3.2 ms of driver CPU per test, against
0.5 ms when 16 tests go out in one ``map`` and come back in one ``gather``
(measured in the session 4 note).  Here a submission only queues the test; the
queue goes out as one graph when the runner next looks for results (the engine
has decided all it can: after a wave of results, the wave's next tests), or as
soon as the oldest queued test has waited FLUSH_DELAY, so that a long wave does
not hold its first tests back.  Results that the scheduler reports done together
(it reports in batches) are fetched by one gather.

Each test still has its own key (the runner asks the scheduler which workers run
it, to restart them past a timeout) and its own ``concurrent.futures.Future``,
with the semantics of Dask's executor: cancelling it cancels the test, a test
Dask lost (a lost scheduler) comes back cancelled, a test Dask failed (e.g.
KilledWorker after its retries) raises.
"""

from __future__ import annotations

import asyncio
import concurrent.futures as cf
import threading
import time
from dataclasses import dataclass, field
from typing import Any

# Seconds a decided test may wait for the burst it goes out with: the rules that
# decide the tests after a wave of results take a few ms each, so a wave's tests go
# out a few at a time rather than all only once the last is decided.
FLUSH_DELAY = 0.010


@dataclass(eq=False)
class _Test:
    key: str
    args: tuple
    future: cf.Future = field(default_factory=cf.Future)
    dask: Any = None  # the distributed.Future, once sent


class BurstExecutor:
    """Runs ``fn(*args)`` on ``client``'s cluster; ``submit(args, key=)`` -> a cf.Future."""

    def __init__(self, client, fn, *, delay: float = FLUSH_DELAY):
        self.client = client
        self.fn = fn
        self.delay = delay
        self._lock = threading.Lock()
        self._queued: list[_Test] = []
        self._since = 0.0
        self._done: list[_Test] = []
        self._gathering = False
        self.bursts = 0  # maps sent
        self.gathers = 0  # gathers made

    def submit(self, *args, key: str) -> cf.Future:
        """Queue one test; it is sent with the others at the next :meth:`flush`, or now
        if the oldest queued test has waited ``delay`` seconds."""
        test = _Test(key, args)
        now = time.perf_counter()
        with self._lock:
            if not self._queued:
                self._since = now
            self._queued.append(test)
        test.future.add_done_callback(lambda f, t=test: self._cancelled(t))
        if now - self._since >= self.delay:
            self.flush()
        return test.future

    def flush(self) -> None:
        """Send every queued test to the scheduler, as one graph (the driver's thread)."""
        with self._lock:
            tests = [t for t in self._queued if not t.future.cancelled()]
            self._queued = []
            if not tests:
                return
            futures = self.client.map(self.fn, *zip(*(t.args for t in tests)),
                                      key=[t.key for t in tests], pure=False)
            for t, f in zip(tests, futures):
                t.dask = f
        self.bursts += 1
        self.client.loop.add_callback(self._track_all, tests)

    # ------------------------------------------------------ on the event loop

    def _track_all(self, tests: list[_Test]) -> None:
        for t in tests:
            asyncio.ensure_future(self._track(t))

    async def _track(self, t: _Test) -> None:
        await t.dask._state.wait()
        self._done.append(t)
        if not self._gathering:
            # One gather for every test reported done by the time the loop gets to
            # it (the scheduler reports in batches); a gather already in flight is
            # not waited for, so no result waits behind another's round trip.
            self._gathering = True
            self.client.loop.add_callback(self._gather)

    async def _gather(self) -> None:
        self._gathering = False
        tests, self._done = self._done, []
        fine = [t for t in tests if t.dask is not None and t.dask.status == "finished"]
        if fine:
            self.gathers += 1
            try:
                values = await self.client._gather([t.dask for t in fine])
            except Exception:  # noqa: BLE001, S110 - one went wrong: each on its own below
                pass
            else:
                for t, v in zip(fine, values):
                    self._set(t, "finished", v)
        for t in tests:
            if t.dask is not None:
                await self._one(t)

    async def _one(self, t: _Test) -> None:
        # As distributed.cfexecutor._cascade_future: the outcome of one test.
        if t.future.done():  # cancelled by the driver
            t.dask = None
            return
        result = await t.dask._result(raiseit=False)
        self._set(t, t.dask.status, result)

    @staticmethod
    def _set(t: _Test, status: str, result) -> None:
        fut = t.future
        try:
            if status == "finished":
                fut.set_result(result)
            elif status == "cancelled":
                fut.cancel()
                fut.set_running_or_notify_cancel()  # wakes wait() and as_completed()
            else:
                _, exc, tb = result
                fut.set_exception(exc.with_traceback(tb))
        except (cf.InvalidStateError, RuntimeError):
            pass  # cancelled by the driver meanwhile
        t.dask = None  # releases the result on the cluster

    # ------------------------------------------------------ on the driver

    def _cancelled(self, t: _Test) -> None:
        if not t.future.cancelled():
            return
        with self._lock:
            dask = t.dask  # None: not sent yet, and _flush will skip it
        if dask is not None and dask.status != "cancelled":
            dask.cancel()


class PerTestExecutor:
    """Dask's own executor behind the same ``submit(*args, key=)``: a graph and a gather
    per test.  Kept as the baseline the bursts are measured against."""

    def __init__(self, client, fn):
        self.fn = fn
        self.executor = client.get_executor(pure=False)

    def submit(self, *args, key: str) -> cf.Future:
        return self.executor.submit(self.fn, *args, key=key)

    def flush(self) -> None:
        pass
