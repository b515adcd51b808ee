"""The planning workers: N processes, a bounded queue, and the rules that share them.

- **Bounded queue.** At most ``queue`` requests wait for a worker; one more is refused at
  once (:class:`QueueFull`, answered 503 with ``Retry-After``).
- **Quick requests first.** The pool learns how long the requests of each scene take (a
  moving average per key). The waiting request expected to be quickest goes first, unless
  one has waited for :data:`AGING` seconds (or :data:`AGING_FACTOR` times its expected
  duration): overdue requests go first, in order of arrival, so none waits for ever. While
  quick requests keep coming (one in the last :data:`RESERVE_WINDOW` seconds), slow ones
  never hold every worker: one is kept for the quick ones, who would otherwise wait behind
  seconds of planning.
- **Cancellation.** A request whose caller goes away is dropped from the queue, or, if a
  worker has it, the worker is stopped and replaced (planning cannot be interrupted
  otherwise).
- **Failures.** A worker that dies (a crash, running out of memory, killed) is replaced; its
  request is answered 500 with the reason (:class:`WorkerFailed`). A worker that overruns
  its deadline is stopped the same way.
- **Draining.** :meth:`WorkerPool.close` answers the requests in flight, then stops the
  workers.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import math
import os
import sys
import time
from collections import Counter, OrderedDict
from dataclasses import dataclass, field
from typing import Any

from contiplan.service.children import Child, ChildDied
from contiplan.service.jobs import Answer, Job

#: Expected duration [s] of a request of a key never seen.
UNKNOWN = 0.25
#: A request expected to take at most this [s] is quick.
QUICK = 0.05
#: How recent [s] a quick request must be for a worker to be kept for quick ones.
RESERVE_WINDOW = 1.0
#: A request that has waited this long [s], or this many times its expected duration, is
#: taken before the others, in order of arrival.
AGING = 1.0
AGING_FACTOR = 10.0
#: Weight of the newest duration in a key's moving average.
LEARNING = 0.3
#: Keys whose durations are remembered.
KEYS_KEPT = 4096
#: Environment variables that set the threads of the workers' numerical libraries.
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                    "NUMBA_NUM_THREADS")  # fmt: skip
#: Time [s] a worker has to stop when asked, before it is killed.
STOP_TIMEOUT = 5.0


class QueueFull(Exception):
    """The queue is full; ``retry_after`` [s] is when to try again."""

    def __init__(self, retry_after: int) -> None:
        self.retry_after = retry_after
        super().__init__(f"the service is busy: its queue is full; retry in {retry_after} s")


class WorkerFailed(Exception):
    """The worker computing a request ended before answering."""


@dataclass(eq=False)
class _Request:
    job: Job
    key: str
    expected: float
    deadline: float
    arrived: float
    future: asyncio.Future[Answer]

    @property
    def quick(self) -> bool:
        return self.expected <= QUICK


@dataclass(eq=False)
class _Slot:
    index: int
    child: Child | None = None
    warm: bool = False
    request: _Request | None = None
    task: asyncio.Task[None] | None = None
    kill_reason: str = ""
    served: int = 0
    pids: list[int] = field(default_factory=list)


class WorkerPool:
    """``size`` worker processes sharing one queue of at most ``queue`` waiting requests.

    Args:
        size: worker processes.
        queue: waiting requests at most.
        warm: have each worker plan a built-in scenario before it takes requests.
    """

    def __init__(self, size: int, queue: int, warm: bool = True) -> None:
        self.size = size
        self.queue = queue
        self.warm = warm
        self._slots = [_Slot(i) for i in range(size)]
        self._waiting: list[_Request] = []
        self._estimates: OrderedDict[str, float] = OrderedDict()
        self._last_quick = -math.inf
        self._wake: asyncio.Condition | None = None
        self._closing = False
        self._timer: asyncio.TimerHandle | None = None
        #: Events by kind: "crashed", "cancelled", "overran", "rejected", "answered".
        self.events: Counter[str] = Counter()

    # ---------------------------------------------------------------- lifecycle

    async def start(self) -> None:
        """Start every worker (each warms up in the background; see :attr:`ready`).

        N single-threaded workers share N cores best: unless told otherwise, the workers'
        numerical libraries (BLAS, OpenMP, numba's parallel loops) run one thread each.
        """
        for name in THREAD_VARIABLES:
            os.environ.setdefault(name, "1")
        self._wake = asyncio.Condition()
        for slot in self._slots:
            slot.task = asyncio.create_task(self._serve(slot), name=f"worker-{slot.index}")

    @property
    def ready(self) -> bool:
        """True when at least one worker is warm and the pool is not closing."""
        return not self._closing and any(s.warm for s in self._slots)

    @property
    def warm_workers(self) -> int:
        return sum(s.warm for s in self._slots)

    @property
    def busy_workers(self) -> int:
        return sum(s.request is not None for s in self._slots)

    @property
    def waiting(self) -> int:
        """Requests waiting for a worker."""
        return len(self._waiting)

    @property
    def pids(self) -> list[int]:
        """Process ids of the live workers."""
        return [s.child.pid for s in self._slots if s.child is not None and s.child.pid]

    async def close(self, timeout: float = 60.0) -> None:
        """Answer the requests in flight and waiting (for ``timeout`` [s] at most), then stop
        the workers."""
        self._closing = True
        deadline = time.monotonic() + timeout
        while (self._waiting or self.busy_workers) and time.monotonic() < deadline:
            await asyncio.sleep(0.02)
        for slot in self._slots:
            if slot.task is not None:
                slot.task.cancel()
        for slot in self._slots:
            if slot.task is not None:
                with contextlib.suppress(asyncio.CancelledError):
                    await slot.task
        await asyncio.gather(
            *(s.child.stop(STOP_TIMEOUT) for s in self._slots if s.child is not None)
        )
        for request in self._waiting:
            if not request.future.done():
                request.future.set_exception(WorkerFailed("the service stopped"))

    # ---------------------------------------------------------------- requests

    async def submit(self, job: Job, key: str, deadline: float) -> Answer:
        """Queue a job and wait for its answer.

        Args:
            job: the work.
            key: what its duration depends on (its scene); the pool learns per key.
            deadline: the longest [s] its worker may take.

        Raises:
            QueueFull: ``queue`` requests are waiting already.
            WorkerFailed: the worker died, or overran the deadline, before answering.
        """
        assert self._wake is not None, "start() the pool first"
        if self._closing:
            raise WorkerFailed("the service is stopping")
        if len(self._waiting) >= self.queue:
            self.events["rejected"] += 1
            raise QueueFull(self.retry_after())
        expected = self._estimates.get(key, UNKNOWN)
        loop = asyncio.get_running_loop()
        request = _Request(job, key, expected, deadline, loop.time(), loop.create_future())
        if request.quick:
            self._last_quick = request.arrived
        self._waiting.append(request)
        await self._notify()
        try:
            return await asyncio.shield(request.future)
        except asyncio.CancelledError:
            self._cancel(request)
            raise

    def retry_after(self) -> int:
        """Seconds until the queue has room, about (at least 1)."""
        work = sum(r.expected for r in self._waiting)
        return max(1, math.ceil(work / max(1, self.warm_workers)))

    def _cancel(self, request: _Request) -> None:
        """The caller went away: drop the request, or stop the worker computing it."""
        self.events["cancelled"] += 1
        request.future.cancel()
        if request in self._waiting:
            self._waiting.remove(request)
            return
        for slot in self._slots:
            if slot.request is request and slot.child is not None:
                slot.kill_reason = "cancelled"
                slot.child.kill()

    # ---------------------------------------------------------------- scheduling

    async def _notify(self) -> None:
        assert self._wake is not None
        async with self._wake:
            self._wake.notify_all()

    def _notify_soon(self) -> None:
        asyncio.ensure_future(self._notify())

    def _pick(self, slot: _Slot) -> _Request | None:
        """The request ``slot`` should take now, or None (see the module's rules)."""
        if not self._waiting:
            return None
        now = asyncio.get_running_loop().time()

        def order(r: _Request) -> tuple[int, float]:
            overdue = now - r.arrived > max(AGING, AGING_FACTOR * r.expected)
            return (0, r.arrived) if overdue else (1, r.expected + 1e-3 * (r.arrived - now))

        ordered = sorted(self._waiting, key=order)
        best = ordered[0]
        if best.quick or self.size == 1 or now - self._last_quick > RESERVE_WINDOW:
            return best
        others_free_for_quick = sum(
            1
            for s in self._slots
            if s is not slot and s.warm and (s.request is None or s.request.quick)
        )
        if others_free_for_quick > 0:
            return best
        quick = next((r for r in ordered if r.quick), None)
        if quick is None:
            self._wake_at(self._last_quick + RESERVE_WINDOW)
        return quick

    def _wake_at(self, when: float) -> None:
        """Look at the queue again at loop time ``when`` (the reservation's end)."""
        loop = asyncio.get_running_loop()
        if self._timer is not None and self._timer.when() <= when:
            return
        if self._timer is not None:
            self._timer.cancel()

        def wake() -> None:
            self._timer = None
            asyncio.ensure_future(self._notify())

        self._timer = loop.call_at(when + 0.001, wake)

    def _learn(self, key: str, seconds: float) -> None:
        old = self._estimates.pop(key, None)
        self._estimates[key] = seconds if old is None else old + LEARNING * (seconds - old)
        while len(self._estimates) > KEYS_KEPT:
            self._estimates.popitem(last=False)

    # ---------------------------------------------------------------- workers

    async def _serve(self, slot: _Slot) -> None:
        """One worker's slot: start the process, feed it requests, replace it when it dies."""
        from contiplan.service.worker import main

        assert self._wake is not None
        failures = 0
        while True:
            slot.child = Child(
                main,
                (self.warm,),
                f"contiplan-worker-{slot.index}",
                on_exit=self._notify_soon,
            )
            slot.pids.append(slot.child.pid or 0)
            child = slot.child
            try:
                await child.receive()  # ("ready", seconds)
                slot.warm, failures = True, 0
                await self._notify()
                while True:
                    async with self._wake:
                        await self._wake.wait_for(
                            lambda c=child: (
                                not c.alive  # type: ignore[misc]
                                or self._pick(slot) is not None
                            )
                        )
                        if not child.alive:
                            await child.receive()  # raises ChildDied
                        request = self._pick(slot)
                        assert request is not None
                        self._waiting.remove(request)
                        slot.request = request
                    await self._run(slot, request)
                    slot.request = None
                    await self._notify()
            except ChildDied as died:
                failures += not slot.warm
                slot.warm = False
                self._failed(slot, died.reason)
                await self._notify()
                if self._closing:
                    return
                if failures:  # it died warming up: do not start one every instant
                    await asyncio.sleep(min(30.0, 2.0**failures))
            except asyncio.CancelledError:
                if slot.request is not None and not slot.request.future.done():
                    slot.request.future.set_exception(WorkerFailed("the service stopped"))
                raise

    async def _run(self, slot: _Slot, request: _Request) -> None:
        assert slot.child is not None
        waited = asyncio.get_running_loop().time() - request.arrived
        slot.child.send(("job", request.job))
        try:
            _, answer = await asyncio.wait_for(slot.child.receive(), request.deadline)
        except TimeoutError:
            slot.kill_reason = f"it overran its deadline of {request.deadline:g} s"
            slot.child.kill()
            await slot.child.receive()  # raises ChildDied
            raise AssertionError("unreachable") from None
        slot.served += 1
        self._learn(request.key, answer.seconds)
        self.events["answered"] += 1
        if not request.future.done():
            request.future.set_result(dataclasses.replace(answer, waited=waited))

    def _failed(self, slot: _Slot, reason: str) -> None:
        """A worker ended: answer its request, count it, say so on stderr."""
        request, slot.request = slot.request, None
        why, slot.kill_reason = slot.kill_reason, ""
        if why == "cancelled":
            return
        kind = "overran" if why else "crashed"
        self.events[kind] += 1
        message = f"the worker computing this request stopped ({why or reason}); it was replaced"
        print(
            f"contiplan serve: worker {slot.index} stopped ({why or reason}); starting another",
            file=sys.stderr,
            flush=True,
        )
        if request is not None:
            if not why:
                self._learn(request.key, max(request.expected, UNKNOWN))
            if not request.future.done():
                request.future.set_exception(WorkerFailed(message))

    def stats(self) -> dict[str, Any]:
        """What the metrics show of the pool."""
        return {
            "workers": self.size,
            "warm": self.warm_workers,
            "busy": self.busy_workers,
            "waiting": self.waiting,
            "events": dict(self.events),
        }
