"""Tests on a Dask cluster in bursts: one ``client.map`` per burst, results as events.

Dask's own ``Client.get_executor()`` sends each test to the scheduler as a graph
of its own and fetches each result with a gather of its own (a round trip
through the scheduler to the worker and back): about 3.2 ms of driver CPU per
test, 0.85-1.3 ms when 16 tests go together (session 4 note).  Here a submission
only queues the test; the queue goes out as one graph (``client.map``) when the
runner next looks for results (the engine has decided all it can: after a wave
of results, the wave's next tests), or as soon as the oldest queued test has
waited FLUSH_DELAY, so that a long wave does not hold its first tests back.  Each
worker sends its test's result to the driver as an event (``log_event`` on a
topic this client subscribes to), which the scheduler forwards on the stream it
keeps to the client anyway, before it reports the test done: no gather (2.1-2.5
ms a test one at a time, 0.4-0.5 ms by 16).  A result whose event did not come
is gathered, one gather for all those reported done together.

Each test still has its own key (the runner asks the scheduler which workers run
it, to restart them past a timeout) and its own ``concurrent.futures.Future``,
with the semantics of Dask's executor: cancelling it cancels the test, a test
Dask lost (a lost scheduler) comes back cancelled, a test Dask failed (e.g.
KilledWorker after its retries) raises.
"""

from __future__ import annotations

import asyncio
import concurrent.futures as cf
import pickle
import threading
import time
import uuid
from dataclasses import dataclass, field
from typing import Any

# Seconds a decided test may wait for the burst it goes out with: the rules that
# decide the tests after a wave of results take a few ms each, so a wave's tests go
# out a few at a time rather than all only once the last is decided.
FLUSH_DELAY = 0.010


def reported(fn, topic: str, key: str, *args):
    """On the worker: run ``fn(*args)`` and send its value to the driver as an event,
    with the wall-clock times the call began and ended (for the driver's ``legs``)."""
    began = time.time()
    value = fn(*args)
    ended = time.time()
    try:
        from distributed import get_worker

        get_worker().log_event(topic, {"key": key, "value": pickle.dumps(value),
                                       "began": began, "ended": ended})
    except Exception:  # noqa: BLE001, S110 - the driver gathers the value instead
        pass
    return value


@dataclass(eq=False)
class _Test:
    key: str
    args: tuple
    future: cf.Future = field(default_factory=cf.Future)
    dask: Any = None  # the distributed.Future, once sent
    queued: float = 0.0  # wall-clock times: submitted, and sent in a burst
    sent: float = 0.0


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
        self.gathers = 0  # gathers made (results whose event did not come first)
        self.events = 0  # results that came as events
        self._by_key: dict[str, _Test] = {}
        # For each result that came as an event, the seconds of each leg of its trip
        # (wall clocks of one machine, or of hosts kept in step): "queued", waiting in
        # this driver for its burst; "out", from the burst's send until the worker
        # began it (the scheduler, the transport, the worker's own queue); "back", from
        # its end on the worker until its event reached this client.
        self.legs: dict[str, list[float]] = {"queued": [], "out": [], "back": []}
        self.topic = f"teacher-results-{uuid.uuid4().hex[:12]}"
        client.subscribe_topic(self.topic, self._event)

    def submit(self, *args, key: str) -> cf.Future:
        """Queue one test; it is sent with the others at the next :meth:`flush`, or now
        if the oldest queued test has waited ``delay`` seconds."""
        test = _Test(key, args, queued=time.time())
        now = time.perf_counter()
        with self._lock:
            if not self._queued:
                self._since = now
            self._queued.append(test)
            self._by_key[key] = test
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
            n = len(tests)
            keys = [t.key for t in tests]
            sent = time.time()
            for t in tests:
                t.sent = sent
            futures = self.client.map(reported, [self.fn] * n, [self.topic] * n, keys,
                                      *zip(*(t.args for t in tests)), key=keys, pure=False)
            for t, f in zip(tests, futures):
                t.dask = f
        self.bursts += 1
        self.client.loop.add_callback(self._track_all, tests)

    # ------------------------------------------------------ on the event loop

    def _track_all(self, tests: list[_Test]) -> None:
        for t in tests:
            asyncio.ensure_future(self._track(t))

    def _event(self, event) -> None:
        # A worker's result, forwarded by the scheduler (on the event loop).
        _, msg = event
        t = self._by_key.get(msg.get("key"))
        if t is None or t.future.done():
            return
        self.events += 1
        if "began" in msg:
            legs = self.legs
            legs["queued"].append(t.sent - t.queued)
            legs["out"].append(msg["began"] - t.sent)
            legs["back"].append(time.time() - msg["ended"])
        self._set(t, "finished", pickle.loads(msg["value"]))

    async def _track(self, t: _Test) -> None:
        dask = t.dask  # held here until Dask says the test is over
        if dask is None:
            return
        await dask._state.wait()
        if t.future.done():  # its event came first, or the driver cancelled it
            self._forget(t)
            return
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
        fine = [t for t in tests if t.dask is not None and t.dask.status == "finished"
                and not t.future.done()]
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
            await self._one(t)

    async def _one(self, t: _Test) -> None:
        # As distributed.cfexecutor._cascade_future: the outcome of one test.
        if t.future.done() or t.dask is None:
            self._forget(t)
            return
        result = await t.dask._result(raiseit=False)
        self._set(t, t.dask.status, result)

    def _set(self, t: _Test, status: str, result) -> None:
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
        self._forget(t)

    def _forget(self, t: _Test) -> None:
        t.dask = None  # releases the result on the cluster (once _track lets go too)
        self._by_key.pop(t.key, None)

    # ------------------------------------------------------ on the driver

    def close(self) -> None:
        """Stop listening for results (a long-lived cluster keeps the client's topics)."""
        self.client.unsubscribe_topic(self.topic)

    def _cancelled(self, t: _Test) -> None:
        if not t.future.cancelled():
            return
        with self._lock:
            dask = t.dask  # None: not sent yet, and flush() will skip it
            self._forget(t)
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

    def close(self) -> None:
        pass
