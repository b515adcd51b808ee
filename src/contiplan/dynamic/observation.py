"""Observed positions of the scene's moving obstacles, from outside the planner.

A closed-loop planner runs at a control rate; each tick it asks a :class:`Tracker` where the
moving obstacles are, and the tracker is fed by a *feed* (:class:`UdpFeed`, :class:`LineFeed`,
or :func:`open_feed` from a command-line spec) that turns messages of a tracking system into
:class:`Observation` records.

Message format:
    One JSON object per message (a UDP datagram, or one line of a file or of stdin)::

        {"t": 1.25, "id": 2, "center": [150.0, -80.0, 420.0]}

    ``t`` is the observation time [s] on the run's clock (a number >= 0), ``id`` the
    obstacle's index in the scenario (a whole number in ``[0, n_obstacles)``, 0-based) and
    ``center`` the obstacle's centre [mm] in the robot's base frame (three numbers). Other
    keys (``"radius"``, ``"frame"``, ...) are allowed and ignored. The text is UTF-8 and
    standard JSON: the non-standard tokens ``NaN``, ``Infinity`` and ``-Infinity`` that
    Python's :mod:`json` would accept are rejected, and so are duplicate keys. Blank lines
    between messages are skipped.

Time base:
    A recording (a file, or stdin by default) is replayed on the run's *simulated* clock:
    the feed hands over lines as fast as it reads them, and the tracker holds each
    observation back until the clock passes its ``t`` (:meth:`Tracker.advance`). A UDP feed
    is *live* (``feed.live`` is True): its ``t`` are on the wall clock of the run, and the
    caller paces the run with the wall clock (``time.monotonic()`` minus the start) so that
    ``Tracker.advance(now)`` and the sender agree on "now".

Security stance:
    A UDP feed binds the loopback address unless the caller names another one explicitly.
    Every size is bounded: a message longer than ``max_bytes`` (:data:`MAX_MESSAGE` by
    default) is dropped without being parsed, and a line reader never buffers more than
    ``max_bytes`` of one line. Nothing received is ever evaluated: it is parsed as JSON data
    and checked field by field. A bad message is counted (:class:`DropCounts`, by kind) and
    dropped; :meth:`Feed.poll` never raises because of what it received.
"""

from __future__ import annotations

import contextlib
import errno
import heapq
import io
import json
import math
import os
import queue
import re
import select
import socket
import sys
import threading
from dataclasses import dataclass, fields
from types import TracebackType
from typing import IO, Any, Self

import numpy as np

import contiplan.validate as validate
from contiplan.errors import InputError

#: Longest message [bytes] a feed accepts (a datagram, or a line without its newline).
MAX_MESSAGE = 1024

#: Drop kinds: the message is not an observation (not JSON, not an object, a key missing or
#: of the wrong type, a boolean where a number belongs, ``center`` not three numbers, ``t``
#: negative, a duplicate key).
MALFORMED = "malformed"
#: The message is longer than ``max_bytes``; it was not parsed.
OVERSIZED = "oversized"
#: ``id`` is a whole number outside ``[0, n_obstacles)``.
UNKNOWN_ID = "unknown_id"
#: ``t`` or ``center`` is not finite, or the text holds ``NaN`` / ``Infinity`` tokens.
NON_FINITE = "non_finite"
#: An observation no newer than the latest of the same obstacle (counted by a tracker).
OUT_OF_ORDER = "out_of_order"
#: Every drop kind, in the order :meth:`DropCounts.as_dict` lists them.
KINDS = (MALFORMED, OVERSIZED, UNKNOWN_ID, NON_FINITE, OUT_OF_ORDER)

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


class Dropped(Exception):
    """A message is not a valid observation (internal: feeds count these, never raise them).

    Attributes:
        kind: one of :data:`MALFORMED`, :data:`OVERSIZED`, :data:`UNKNOWN_ID`,
            :data:`NON_FINITE`.
        detail: what was wrong, in words (never more than a short excerpt of the message).
    """

    def __init__(self, kind: str, detail: str) -> None:
        self.kind = kind
        self.detail = detail
        super().__init__(f"{kind}: {detail}")

    def __reduce__(self) -> tuple[object, ...]:
        return (type(self), (self.kind, self.detail))


@dataclass(frozen=True)
class Observation:
    """Where one obstacle was seen, and when.

    Attributes:
        t: observation time [s] on the run's clock, finite and >= 0.
        id: the obstacle's index in the scenario (0-based).
        center: the obstacle's centre [mm], three finite numbers (stored as floats).
    """

    t: float
    id: int
    center: tuple[float, float, float]

    def __post_init__(self) -> None:
        t = validate.non_negative("t", self.t, "s")
        index = validate.count("id", self.id, minimum=0)
        try:
            if isinstance(self.center, str | bytes):
                raise TypeError("text is not a point")
            values = [float(v) for v in self.center]
        except (TypeError, ValueError):
            raise InputError("center", self.center, "must be 3 finite numbers [mm]") from None
        if len(values) != 3 or not all(math.isfinite(v) for v in values):
            raise InputError("center", self.center, "must be 3 finite numbers [mm]")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "id", index)
        object.__setattr__(self, "center", (values[0], values[1], values[2]))


def _no_constants(name: str) -> Any:
    raise Dropped(NON_FINITE, f"non-standard JSON token {name}")


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise Dropped(MALFORMED, f"duplicate key {_excerpt(key)}")
        out[key] = value
    return out


_DECODER = json.JSONDecoder(parse_constant=_no_constants, object_pairs_hook=_unique_keys)


def parse_observation(
    message: bytes | str, n_obstacles: int, max_bytes: int = MAX_MESSAGE
) -> Observation:
    """The observation in one message (see the module docstring for the format).

    The checks run in this order, and the first that fails names the kind: the size
    (:data:`OVERSIZED`, before anything is parsed); UTF-8, JSON syntax, a standard token
    (:data:`NON_FINITE` for ``NaN`` / ``Infinity`` anywhere), an object with ``t``, ``id``,
    ``center`` of the right JSON types (:data:`MALFORMED`: an ``id`` that is a string, a
    boolean or ``2.0`` is malformed, not unknown); ``t`` and ``center`` finite
    (:data:`NON_FINITE`); ``t >= 0`` (:data:`MALFORMED`); ``id`` in range
    (:data:`UNKNOWN_ID`).

    Args:
        message: one JSON object, UTF-8 bytes or text; surrounding whitespace (a trailing
            newline) is allowed.
        n_obstacles: how many obstacles the scenario has; ``id`` must be below it.
        max_bytes: longest message [bytes] accepted, checked before parsing.

    Raises:
        Dropped: the message is not a valid observation; ``kind`` says why.
        InputError: ``n_obstacles`` or ``max_bytes`` is not a whole number >= 1.
    """
    validate.count("n_obstacles", n_obstacles)
    validate.count("max_bytes", max_bytes)
    if isinstance(message, str):
        size = (
            len(message)
            if len(message) > max_bytes
            else len(message.encode("utf-8", "surrogatepass"))
        )
    else:
        size = len(message)
    if size > max_bytes:
        raise Dropped(OVERSIZED, f"{size} bytes > {max_bytes}")
    if isinstance(message, str):
        text = message
    else:
        try:
            text = bytes(message).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise Dropped(MALFORMED, f"not UTF-8 ({exc.reason} at byte {exc.start})") from None
    try:
        value = _DECODER.decode(text)
    except (ValueError, RecursionError) as exc:  # JSONDecodeError is a ValueError
        raise Dropped(MALFORMED, f"not JSON ({_excerpt(str(exc))})") from None
    if not isinstance(value, dict):
        raise Dropped(MALFORMED, f"not a JSON object but {_json_type(value)}")
    for key in ("t", "id", "center"):
        if key not in value:
            raise Dropped(MALFORMED, f"missing key {key!r}")
    raw_t, raw_id, raw_center = value["t"], value["id"], value["center"]
    if not _is_number(raw_t):
        raise Dropped(MALFORMED, f"t is {_json_type(raw_t)}, not a number")
    if isinstance(raw_id, bool) or not isinstance(raw_id, int):
        raise Dropped(MALFORMED, f"id is {_json_type(raw_id)}, not a whole number")
    if not isinstance(raw_center, list) or len(raw_center) != 3:
        raise Dropped(MALFORMED, "center is not a list of 3 numbers")
    if not all(_is_number(v) for v in raw_center):
        raise Dropped(MALFORMED, "center is not a list of 3 numbers")
    t = _finite(raw_t, "t")
    center = (_finite(raw_center[0], "center"), _finite(raw_center[1], "center"),
              _finite(raw_center[2], "center"))  # fmt: skip
    if t < 0.0:
        raise Dropped(MALFORMED, f"t = {t:g} < 0")
    if not 0 <= raw_id < n_obstacles:
        shown = str(raw_id) if abs(raw_id) < 10**12 else "a large number"
        raise Dropped(UNKNOWN_ID, f"id {shown} not in [0, {n_obstacles})")
    return Observation(t, raw_id, center)


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _finite(value: int | float, name: str) -> float:
    try:
        out = float(value)
    except OverflowError:  # an integer beyond the float range
        raise Dropped(NON_FINITE, f"{name} beyond the float range") from None
    if not math.isfinite(out):
        raise Dropped(NON_FINITE, f"{name} is not finite")
    return out


def _json_type(value: object) -> str:
    names = {bool: "a boolean", int: "an integer", float: "a number", str: "a string",
             list: "an array", dict: "an object", type(None): "null"}  # fmt: skip
    return names.get(type(value), type(value).__name__)


def _excerpt(text: str, limit: int = 80) -> str:
    shown = repr(text)
    return shown if len(shown) <= limit else shown[: limit - 3] + "..."


@dataclass
class DropCounts:
    """How many messages a feed (or a tracker) dropped, by kind.

    Attributes:
        malformed: not an observation (:data:`MALFORMED`).
        oversized: longer than the size limit (:data:`OVERSIZED`).
        unknown_id: ``id`` outside the scenario's obstacles (:data:`UNKNOWN_ID`).
        non_finite: NaN or infinity in ``t`` or ``center`` (:data:`NON_FINITE`).
        out_of_order: no newer than the latest of the same obstacle (:data:`OUT_OF_ORDER`).
    """

    malformed: int = 0
    oversized: int = 0
    unknown_id: int = 0
    non_finite: int = 0
    out_of_order: int = 0

    def record(self, kind: str, n: int = 1) -> None:
        """Count ``n`` more drops of ``kind`` (one of :data:`KINDS`)."""
        if kind not in KINDS:
            raise InputError("kind", kind, f"must be one of {', '.join(KINDS)}")
        setattr(self, kind, getattr(self, kind) + validate.count("n", n, minimum=0))

    @property
    def total(self) -> int:
        """Drops of every kind together."""
        return sum(getattr(self, f.name) for f in fields(self))

    def as_dict(self) -> dict[str, int]:
        """``{"malformed": ..., "oversized": ..., "unknown_id": ..., "non_finite": ...,
        "out_of_order": ...}``, ready for JSON."""
        return {kind: int(getattr(self, kind)) for kind in KINDS}

    def __add__(self, other: DropCounts) -> DropCounts:
        if not isinstance(other, DropCounts):
            return NotImplemented
        return DropCounts(**{k: getattr(self, k) + getattr(other, k) for k in KINDS})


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
            raise InputError("host", host, f"cannot resolve: {_why(exc)}") from None
        family, kind, proto, _, where = found[0]
        sock = socket.socket(family, kind, proto)
        try:
            sock.bind(where)
            sock.setblocking(False)
        except OSError as exc:
            sock.close()
            raise InputError("address", f"{host}:{port}", f"cannot bind: {_why(exc)}") from None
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
        self._fd = _fileno(stream)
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
            self.error = f"read failed: {_why(exc)}"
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
        if stream is None or _fileno(stream) is None:
            raise InputError(flag, spec, "there is no standard input to read")
        return LineFeed(stream, n_obstacles, max_bytes, owns_stream=False)
    try:
        stream = open(spec, "rb")  # noqa: SIM115 - the feed owns and closes it
    except FileNotFoundError:
        raise InputError(flag, spec, "no such file") from None
    except IsADirectoryError:
        raise InputError(flag, spec, "is a directory, not a recording") from None
    except OSError as exc:
        raise InputError(flag, spec, f"cannot open: {_why(exc)}") from None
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


class Tracker:
    """The latest observation of each moving obstacle, and a constant-velocity prediction.

    The tracker has a clock (:attr:`now` [s], starting at 0). An observation is *applied*
    (becomes the obstacle's latest) once the clock reaches its ``t``; one from the future is
    held back until :meth:`advance` moves the clock past it. For each obstacle the velocity
    [mm/s] is the finite difference of its last two applied observations (zero until there
    are two), and :meth:`position` extrapolates the latest centre with it.

    Args:
        n_obstacles: how many moving obstacles (ids ``0 .. n_obstacles - 1``).
        stale_after: age [s] beyond which an obstacle counts as stale (:meth:`stale`).
        max_pending: most observations held back for the future; one more is dropped and
            counted in :attr:`overflowed` (a bound on memory against a flood).

    Attributes:
        out_of_order: observations dropped because they were no newer than the latest (or a
            held-back one) of the same obstacle.
        overflowed: future observations dropped because ``max_pending`` were held already.

    Raises:
        InputError: ``n_obstacles`` not a whole number >= 1, ``stale_after`` not finite > 0.
    """

    def __init__(
        self, n_obstacles: int, stale_after: float, *, max_pending: int = 1_000_000
    ) -> None:
        self.n_obstacles = validate.count("n_obstacles", n_obstacles)
        self.stale_after = validate.positive("stale_after", stale_after, "s")
        self.max_pending = validate.count("max_pending", max_pending, minimum=0)
        self.out_of_order = 0
        self.overflowed = 0
        m = self.n_obstacles
        self._now = 0.0
        self._t = np.full(m, -np.inf)
        self._center = np.full((m, 3), np.nan)
        self._velocity = np.zeros((m, 3))
        self._pending: list[tuple[float, int, Observation]] = []
        self._pending_keys: set[tuple[int, float]] = set()
        self._arrivals = 0

    @property
    def now(self) -> float:
        """The tracker's clock [s]: observations up to this time are applied."""
        return self._now

    @property
    def pending(self) -> int:
        """How many observations are held back for the future."""
        return len(self._pending)

    def add(self, obs: Observation) -> bool:
        """Take ``obs``: apply it now if ``obs.t <= now``, else hold it back.

        Returns False (and counts it in :attr:`out_of_order`) when ``obs.t`` is not strictly
        greater than the latest ``t`` of the same obstacle, applied or held back with the
        same ``t``; also False when the hold-back buffer is full (:attr:`overflowed`).

        Raises:
            InputError: ``obs.id`` is not below ``n_obstacles``.
        """
        index = self._index(obs.id)
        if obs.t <= self._t[index] or (index, obs.t) in self._pending_keys:
            self.out_of_order += 1
            return False
        if obs.t <= self._now:
            self._apply(obs)
            return True
        if len(self._pending) >= self.max_pending:
            self.overflowed += 1
            return False
        self._arrivals += 1
        heapq.heappush(self._pending, (obs.t, self._arrivals, obs))
        self._pending_keys.add((index, obs.t))
        return True

    def advance(self, now: float) -> None:
        """Move the clock to ``now`` [s] and apply the held-back observations with
        ``t <= now``, in order of ``t``.

        Raises:
            InputError: ``now`` not finite, or earlier than the clock.
        """
        value = validate.number("now", now, "s")
        assert value is not None
        if value < self._now:
            raise InputError("now", now, f"must be >= the tracker's clock {self._now:g} [s]")
        self._now = value
        while self._pending and self._pending[0][0] <= value:
            _, _, obs = heapq.heappop(self._pending)
            self._pending_keys.discard((obs.id, obs.t))
            if obs.t > self._t[obs.id]:
                self._apply(obs)
            else:  # cannot happen by construction; kept so the latest never goes back
                self.out_of_order += 1

    def observed(self, id: int) -> bool:
        """Whether obstacle ``id`` has an applied observation."""
        return bool(np.isfinite(self._t[self._index(id)]))

    @property
    def observed_all(self) -> bool:
        """Whether every obstacle has an applied observation."""
        return bool(np.isfinite(self._t).all())

    def position(self, id: int, t: float) -> np.ndarray:
        """Predicted centre [mm], shape (3,), of obstacle ``id`` at time ``t`` [s]: the
        latest centre plus velocity times the time since it.

        Raises:
            InputError: a bad ``id``, or obstacle ``id`` was never observed.
        """
        index = self._index(id)
        if not np.isfinite(self._t[index]):
            raise InputError("id", id, "not observed yet (see Tracker.observed)")
        return self._center[index] + self._velocity[index] * (float(t) - self._t[index])

    def velocity(self, id: int) -> np.ndarray:
        """Velocity estimate [mm/s], shape (3,), of obstacle ``id`` (zero until it has been
        observed twice)."""
        return self._velocity[self._index(id)].copy()

    def age(self, id: int, now: float) -> float:
        """``now`` minus the time of the latest observation of ``id`` [s]; inf if never
        observed."""
        return float(now) - float(self._t[self._index(id)])

    def stale(self, now: float) -> list[int]:
        """Ids whose age at ``now`` [s] exceeds ``stale_after`` (never observed included),
        ascending."""
        ages = float(now) - self._t
        return [int(i) for i in np.flatnonzero(ages > self.stale_after)]

    def state(self, now: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What the planner needs at ``now`` [s]; the clock is advanced to ``now`` first.

        Returns:
            ``(centers, times, velocities)``: the latest centres [mm], shape (M, 3) (NaN for
            an obstacle never observed), their times [s], shape (M,) (``-inf`` when never
            observed), and the velocity estimates [mm/s], shape (M, 3). Copies: the caller
            may change them.
        """
        self.advance(now)
        return self._center.copy(), self._t.copy(), self._velocity.copy()

    def _apply(self, obs: Observation) -> None:
        index = obs.id
        center = np.asarray(obs.center, dtype=float)
        if np.isfinite(self._t[index]):
            self._velocity[index] = (center - self._center[index]) / (obs.t - self._t[index])
        self._t[index] = obs.t
        self._center[index] = center

    def _index(self, id: int) -> int:
        if isinstance(id, bool) or not isinstance(id, int | np.integer):
            raise InputError("id", id, f"must be a whole number in [0, {self.n_obstacles})")
        if not 0 <= id < self.n_obstacles:
            raise InputError("id", id, f"must be a whole number in [0, {self.n_obstacles})")
        return int(id)


def _fileno(stream: object) -> int | None:
    try:
        return int(stream.fileno())  # type: ignore[attr-defined]
    except (AttributeError, OSError, ValueError, TypeError, io.UnsupportedOperation):
        return None


def _why(exc: BaseException) -> str:
    code = getattr(exc, "errno", None)
    if isinstance(code, int) and code > 0:
        return os.strerror(code)
    return str(exc) or type(exc).__name__


__all__ = [
    "KINDS",
    "MALFORMED",
    "MAX_MESSAGE",
    "NON_FINITE",
    "OUT_OF_ORDER",
    "OVERSIZED",
    "UNKNOWN_ID",
    "DropCounts",
    "Dropped",
    "Feed",
    "LineFeed",
    "Observation",
    "Tracker",
    "UdpFeed",
    "open_feed",
    "parse_observation",
]
