"""Feeds of observations: the messages of a tracking system, received and parsed.

A feed (:class:`UdpFeed`, :class:`LineFeed`, or :func:`open_feed` from a command-line spec)
turns messages (:mod:`contiplan.dynamic.observations` gives their format) into
:class:`~contiplan.dynamic.observations.Observation` records for a
:class:`~contiplan.dynamic.tracker.Tracker`, which a closed-loop planner asks each tick where
the moving obstacles are.

Time base:
    A recording (a file, or stdin by default) is replayed on the run's *simulated* clock:
    the feed hands over lines as fast as it reads them, and the tracker holds each
    observation back until the clock passes its ``t``
    (:meth:`~contiplan.dynamic.tracker.Tracker.advance`). A UDP feed is *live* (``feed.live``
    is True): its ``t`` are on the wall clock of the run, and the caller paces the run with
    the wall clock (``time.monotonic()`` minus the start) so that ``Tracker.advance(now)``
    and the sender agree on "now".

Security stance:
    A UDP feed binds the loopback address unless the caller names another one explicitly.
    Every size is bounded: a message longer than ``max_bytes``
    (:data:`~contiplan.dynamic.observations.MAX_MESSAGE` by default) is dropped without being
    parsed, and a line reader never buffers more than ``max_bytes`` of one line. Nothing
    received is ever evaluated: it is parsed as JSON data and checked field by field. A bad
    message is counted (:class:`~contiplan.dynamic.observations.DropCounts`, by kind) and
    dropped; :meth:`Feed.poll` never raises because of what it received.
"""

from __future__ import annotations

import contextlib
import errno
import os
import queue
import re
import select
import socket
import sys
import threading
from types import TracebackType
from typing import IO, Self

import contiplan.validate as validate
from contiplan.control.stream.channel import error_text, fileno
from contiplan.dynamic.observations import (
    MALFORMED,
    MAX_MESSAGE,
    OVERSIZED,
    DropCounts,
    Dropped,
    Observation,
    parse_observation,
)
from contiplan.errors import InputError

#: The longest a line reader waits [s] before it looks whether it was closed.
_WAKE = 0.05
#: Lines a line reader reads ahead of :meth:`LineFeed.poll` (then it waits for a poll).
_READ_AHEAD = 10_000
#: Datagrams one :meth:`UdpFeed.poll` reads at most; under a flood the rest wait in the
#: socket's buffer for the next poll, so a poll always returns.
_MAX_DATAGRAMS = 10_000
#: Bytes one read of a line reader's file descriptor asks for.
_CHUNK = 65536
_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://")
_PORT = re.compile(r"[0-9]{1,5}")


class Feed:
    """What every feed has: counted drops, ``poll``, ``close``, and a context manager.

    Attributes:
        n_obstacles: how many obstacles the scenario has (valid ids are below it).
        max_bytes: longest message [bytes] accepted.
        drops: messages dropped so far, by kind.
        last_drop: the most recent drop (kind and detail), or None; for diagnostics.
        live: True when the run must be paced by the wall clock (UDP), False for a
            recording replayed on the simulated clock.
    """

    live: bool = False

    def __init__(self, n_obstacles: int, max_bytes: int = MAX_MESSAGE) -> None:
        self.n_obstacles = validate.count("n_obstacles", n_obstacles)
        self.max_bytes = validate.count("max_bytes", max_bytes)
        self.drops = DropCounts()
        self.last_drop: Dropped | None = None
        self.closed = False

    def poll(self) -> list[Observation]:
        """Every valid observation that arrived since the last poll, in arrival order.

        Never blocks and never raises because of a message: bad ones are counted in
        :attr:`drops` and left out. A closed feed returns ``[]``.
        """
        raise NotImplementedError

    def close(self) -> None:
        """Stop receiving; further polls return ``[]``. Closing twice is harmless."""
        self.closed = True

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def _drop(self, dropped: Dropped) -> None:
        self.drops.record(dropped.kind)
        self.last_drop = dropped

    def _take(self, line: bytes, out: list[Observation]) -> None:
        try:
            out.append(parse_observation(line, self.n_obstacles, self.max_bytes))
        except Dropped as dropped:
            self._drop(dropped)


class UdpFeed(Feed):
    """Observations arriving as UDP datagrams (live: pace the run with the wall clock).

    Each datagram holds one message, or several separated by newlines. A datagram longer
    than ``max_bytes`` is dropped whole as :data:`OVERSIZED`. Datagrams the operating
    system drops (its receive buffer full) are lost without being counted.

    Args:
        host: address to bind; the loopback ``"127.0.0.1"`` unless given. Binding any
            other address (``"0.0.0.0"``) accepts datagrams from other machines.
        port: UDP port to bind, 0-65535; 0 picks a free one (see :attr:`address`).
        n_obstacles: how many obstacles the scenario has.
        max_bytes: longest datagram [bytes] accepted.

    Raises:
        InputError: a bad host or port, or the address cannot be bound (in use, not local).
    """

    live = True

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 0,
        *,
        n_obstacles: int,
        max_bytes: int = MAX_MESSAGE,
    ) -> None:
        super().__init__(n_obstacles, max_bytes)
        if not isinstance(host, str) or not host.strip() or host != host.strip():
            raise InputError("host", host, "must be a non-empty address without spaces")
        port = validate.count("port", port, minimum=0)
        if port > 65535:
            raise InputError("port", port, "must be a whole number in 0-65535")
        try:
            found = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
        except (OSError, UnicodeError) as exc:
            raise InputError("host", host, f"cannot resolve: {error_text(exc)}") from None
        family, kind, proto, _, where = found[0]
        sock = socket.socket(family, kind, proto)
        try:
            sock.bind(where)
            sock.setblocking(False)
        except OSError as exc:
            sock.close()
            raise InputError(
                "address", f"{host}:{port}", f"cannot bind: {error_text(exc)}"
            ) from None
        self._sock = sock

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) actually bound; the port is the one picked when 0 was asked for."""
        name = self._sock.getsockname()
        return str(name[0]), int(name[1])

    def poll(self) -> list[Observation]:
        """Every valid observation in the datagrams received since the last poll."""
        out: list[Observation] = []
        if self.closed:
            return out
        for _ in range(_MAX_DATAGRAMS):
            try:
                # one byte more than the limit: a longer datagram comes back truncated to
                # max_bytes + 1, and is recognised as oversized
                data = self._sock.recv(self.max_bytes + 1)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                if exc.errno == getattr(errno, "EMSGSIZE", None):  # Windows truncation
                    self._drop(Dropped(OVERSIZED, f"datagram > {self.max_bytes} bytes"))
                    continue
                break  # a transient socket error: nothing more to read now
            if len(data) > self.max_bytes:
                self._drop(Dropped(OVERSIZED, f"datagram > {self.max_bytes} bytes"))
                continue
            lines = [line for line in data.split(b"\n") if line.strip()]
            if not lines:
                self._drop(Dropped(MALFORMED, "empty datagram"))
            for line in lines:
                self._take(line, out)
        return out

    def close(self) -> None:
        """Close the socket."""
        super().close()
        with contextlib.suppress(OSError):
            self._sock.close()


_EOF = object()  # queue item: the stream ended (after its last line)
_LONG = object()  # queue item: a line longer than max_bytes was skipped


class _Framer:
    """Cuts a byte stream into lines of at most ``max_bytes`` (without the newline); a
    longer line becomes one ``_LONG`` item and is skipped up to its newline, so no more
    than ``max_bytes`` of a line is ever held."""

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = max_bytes
        self.pending = bytearray()
        self.skipping = False

    def feed(self, chunk: bytes) -> list[object]:
        out: list[object] = []
        start = 0
        while True:
            end = chunk.find(b"\n", start)
            piece = chunk[start : len(chunk) if end < 0 else end]
            if not self.skipping:
                if len(self.pending) + len(piece) > self.max_bytes:
                    out.append(_LONG)
                    self.pending.clear()
                    self.skipping = True
                else:
                    self.pending += piece
            if end < 0:
                return out
            if not self.skipping:
                out.append(bytes(self.pending))
            self.pending.clear()
            self.skipping = False
            start = end + 1

    def finish(self) -> list[object]:
        last: list[object] = [] if self.skipping or not self.pending else [bytes(self.pending)]
        self.pending.clear()
        self.skipping = False
        return last


class LineFeed(Feed):
    """Observations read as lines from a binary stream (a recording, or stdin).

    A daemon thread reads the stream into a queue, so :meth:`poll` never waits for the
    stream. With a file descriptor (files, pipes, stdin) the thread reads the descriptor
    directly, waking every 50 ms to see whether the feed was closed (so bytes already
    buffered inside the stream object are not seen: pass a freshly opened stream); without
    one (:class:`io.BytesIO`) it calls ``readline(max_bytes + 1)``.

    Args:
        stream: a stream opened in binary mode.
        n_obstacles: how many obstacles the scenario has.
        max_bytes: longest line [bytes], without its newline; a longer line is dropped as
            :data:`OVERSIZED` and never held whole.
        owns_stream: close ``stream`` when the feed is closed.
        live: whether the writer is live (paced by the wall clock); False for recordings.

    Attributes:
        exhausted: True once the stream ended and every line was handed over by a poll.
        error: why reading stopped early (a read error), or None.
    """

    def __init__(
        self,
        stream: IO[bytes],
        n_obstacles: int,
        max_bytes: int = MAX_MESSAGE,
        *,
        owns_stream: bool = False,
        live: bool = False,
    ) -> None:
        super().__init__(n_obstacles, max_bytes)
        self.live = bool(live)
        self.exhausted = False
        self.error: str | None = None
        self._stream = stream
        self._owns = owns_stream
        self._lines: queue.Queue[object] = queue.Queue(maxsize=_READ_AHEAD)
        self._stop = threading.Event()
        self._fd = fileno(stream)
        self._thread = threading.Thread(target=self._read, name="contiplan-line-feed", daemon=True)
        self._thread.start()

    def poll(self) -> list[Observation]:
        """Every valid observation in the lines read since the last poll."""
        out: list[Observation] = []
        if self.closed or self.exhausted:
            return out
        for _ in range(_READ_AHEAD):
            try:
                item = self._lines.get_nowait()
            except queue.Empty:
                break
            if item is _EOF:
                self.exhausted = True
                break
            if item is _LONG:
                self._drop(Dropped(OVERSIZED, f"line > {self.max_bytes} bytes"))
            elif isinstance(item, bytes) and item.strip():
                self._take(item, out)
        return out

    def close(self) -> None:
        """Stop the reader thread; close the stream if the feed owns it."""
        if self.closed:
            return
        super().close()
        self._stop.set()
        self._thread.join(timeout=1.0)
        if self._owns and not self._thread.is_alive():
            with contextlib.suppress(OSError, ValueError):
                self._stream.close()

    def _read(self) -> None:
        framer = _Framer(self.max_bytes)
        try:
            while not self._stop.is_set():
                chunk = self._next_chunk()
                if chunk is None:
                    continue
                if not chunk:
                    break
                for item in framer.feed(chunk):
                    if not self._put(item):
                        return
            else:
                return  # closed: nobody is listening
        except (OSError, ValueError, TypeError) as exc:
            self.error = f"read failed: {error_text(exc)}"
        for item in framer.finish():
            self._put(item)
        self._put(_EOF)

    def _next_chunk(self) -> bytes | None:
        """The next bytes (b"" at the end), or None when none came within the wake time."""
        if self._fd is None:
            return bytes(self._stream.readline(self.max_bytes + 1))
        try:
            ready, _, _ = select.select([self._fd], [], [], _WAKE)
            return os.read(self._fd, _CHUNK) if ready else None
        except (BlockingIOError, InterruptedError):
            return None

    def _put(self, item: object) -> bool:
        while not self._stop.is_set():
            try:
                self._lines.put(item, timeout=_WAKE)
                return True
            except queue.Full:
                continue
        return False


def open_feed(spec: str, n_obstacles: int, max_bytes: int = MAX_MESSAGE) -> UdpFeed | LineFeed:
    """The feed a command-line spec names (the value of ``--observations``).

    Args:
        spec: ``"udp://HOST:PORT"`` (an IPv6 host in brackets, ``udp://[::1]:9000``; port
            0 picks a free one), ``"-"`` for stdin, or the path of a recording.
        n_obstacles: how many obstacles the scenario has.
        max_bytes: longest message [bytes] accepted.

    Raises:
        InputError: field ``--observations``: a bad spec, a file that cannot be opened, or
            an address that cannot be bound.
    """
    flag = "--observations"
    if not isinstance(spec, str) or not spec:
        raise InputError(flag, spec, "must be udp://HOST:PORT, '-' (stdin) or a file path")
    if spec[:6].lower() == "udp://":
        host, port = _udp_address(spec)
        try:
            return UdpFeed(host, port, n_obstacles=n_obstacles, max_bytes=max_bytes)
        except InputError as exc:
            raise InputError(flag, spec, f"{exc.field} {exc.problem}") from None
    if _SCHEME.match(spec):
        raise InputError(flag, spec, "unsupported scheme (udp://HOST:PORT is the one known)")
    if spec == "-":
        stdin = sys.stdin
        stream = getattr(stdin, "buffer", None) if stdin is not None else None
        if stream is None or fileno(stream) is None:
            raise InputError(flag, spec, "there is no standard input to read")
        return LineFeed(stream, n_obstacles, max_bytes, owns_stream=False)
    try:
        stream = open(spec, "rb")  # noqa: SIM115 - the feed owns and closes it
    except FileNotFoundError:
        raise InputError(flag, spec, "no such file") from None
    except IsADirectoryError:
        raise InputError(flag, spec, "is a directory, not a recording") from None
    except OSError as exc:
        raise InputError(flag, spec, f"cannot open: {error_text(exc)}") from None
    return LineFeed(stream, n_obstacles, max_bytes, owns_stream=True)


def _udp_address(spec: str) -> tuple[str, int]:
    """(host, port) of ``udp://HOST:PORT``; InputError naming ``--observations`` if bad."""
    flag, rest = "--observations", spec[6:]
    usage = "must be udp://HOST:PORT (port 0-65535)"
    if rest.startswith("["):
        host, bracket, tail = rest[1:].partition("]")
        if not bracket or not tail.startswith(":"):
            raise InputError(flag, spec, f"{usage}: unclosed '[' in the host")
        port_text = tail[1:]
    else:
        host, colon, port_text = rest.rpartition(":")
        if not colon:
            raise InputError(flag, spec, f"{usage}: no port")
        if ":" in host:
            raise InputError(flag, spec, f"{usage}: put an IPv6 host in brackets, [::1]")
    if not host or any(c.isspace() or c in "/?#@[]" for c in host) or not host.isprintable():
        raise InputError(flag, spec, f"{usage}: the host is empty or not an address")
    if not _PORT.fullmatch(port_text) or int(port_text) > 65535:
        raise InputError(flag, spec, f"{usage}: port {port_text!r} is not a number in 0-65535")
    return host, int(port_text)


__all__ = [
    "Feed",
    "LineFeed",
    "UdpFeed",
    "open_feed",
]
