"""Child processes of the service, talked to over a pipe from the event loop.

A :class:`Child` is a process started fresh (the ``spawn`` method: no state of the server is
inherited, no threads copied) with one end of a duplex pipe. Its messages are read by the
event loop as they arrive (:meth:`Child.receive`); its death, however it happens (a crash,
a kill, running out of memory), ends every wait on it with :class:`ChildDied` and a reason.
"""

from __future__ import annotations

import asyncio
import contextlib
import multiprocessing
import signal
import threading
from collections.abc import Callable
from typing import Any


class ChildDied(Exception):
    """The child process ended; ``reason`` says how."""

    def __init__(self, reason: str) -> None:
        self.reason = reason
        super().__init__(reason)


_DEATH = object()


class Child:
    """A spawned process running ``target(connection, *args)``; ``on_exit`` is called (in
    the event loop) when it has ended.

    Must be made inside a running event loop. A thread reads the pipe (blocking reads, so
    that a long message is read whole whatever the event loop does with descriptors) and
    hands each message to the loop; the pipe's end is the child's end.
    """

    def __init__(
        self,
        target: Callable[..., Any],
        args: tuple[Any, ...],
        name: str,
        on_exit: Callable[[], None] | None = None,
    ) -> None:
        context = multiprocessing.get_context("spawn")
        self._conn, theirs = context.Pipe(duplex=True)
        self.process = context.Process(target=target, args=(theirs, *args), name=name, daemon=True)
        self.process.start()
        theirs.close()
        self._loop = asyncio.get_running_loop()
        self._inbox: asyncio.Queue[Any] = asyncio.Queue()
        self._dead: str | None = None
        self._on_exit = on_exit
        self._reader = threading.Thread(target=self._read, name=f"{name}-reader", daemon=True)
        self._reader.start()

    @property
    def pid(self) -> int | None:
        return self.process.pid

    @property
    def alive(self) -> bool:
        return self._dead is None

    def send(self, message: Any) -> None:
        """Send a message (pickled); ChildDied if the pipe is closed."""
        if self._dead is not None:
            raise ChildDied(self._dead)
        try:
            self._conn.send(message)
        except (BrokenPipeError, ConnectionResetError, EOFError, OSError):
            raise ChildDied("its pipe closed") from None

    async def receive(self) -> Any:
        """The next message; ChildDied once the child has ended and its messages are read."""
        item = await self._inbox.get()
        if item is _DEATH:
            self._inbox.put_nowait(_DEATH)  # every later wait ends too
            raise ChildDied(self._dead or "it ended")
        return item

    def kill(self) -> None:
        """End the child at once (SIGKILL); waits on it then end with ChildDied."""
        if self.process.is_alive():
            with contextlib.suppress(ProcessLookupError, OSError):
                self.process.kill()

    async def stop(self, timeout: float) -> None:
        """Ask the child to end (``None`` on the pipe), kill it after ``timeout`` [s]."""
        with contextlib.suppress(ChildDied):
            self.send(None)
        deadline = self._loop.time() + timeout
        while self.process.is_alive() and self._loop.time() < deadline:
            await asyncio.sleep(0.02)
        self.kill()
        await asyncio.to_thread(self._reader.join, 5.0)

    def _read(self) -> None:
        """The reader thread: every message to the loop, then the child's end."""
        while True:
            try:
                message = self._conn.recv()
            except (EOFError, OSError):
                break
            self._loop.call_soon_threadsafe(self._inbox.put_nowait, message)
        self.process.join(5.0)
        if self.process.is_alive():  # the pipe broke, the process lingers: end it
            self.kill()
            self.process.join(5.0)
        reason = describe_exit(self.process.exitcode)
        with contextlib.suppress(RuntimeError):  # the loop may be closed at exit
            self._loop.call_soon_threadsafe(self._ended, reason)

    def _ended(self, reason: str) -> None:
        self._dead = reason
        self._conn.close()
        self._inbox.put_nowait(_DEATH)
        if self._on_exit is not None:
            self._on_exit()


def describe_exit(code: int | None) -> str:
    """How a process ended, in words: ``killed by SIGKILL``, ``exit status 1``."""
    if code is None:
        return "it stopped answering"
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit status {code}"
