"""Lines over a port: framing, timed reads, a closed link (:class:`LineChannel`); a port's file
descriptor (:func:`fileno`) and why it failed (:func:`error_text`), which the observation feeds
(:mod:`contiplan.dynamic.feeds`) share."""

from __future__ import annotations

import contextlib
import os
import select
import time
from typing import Any

#: Longest line [bytes] a channel buffers before handing it over as it is.
MAX_LINE = 65536


class LinkClosed(Exception):
    """The other end closed the link, or the port failed (internal to this module)."""


class LineChannel:
    """ASCII lines over a byte stream, with read timeouts.

    Args:
        port: a pyserial port or any object with ``read(n)`` and ``write(b)`` (e.g. a
            pseudo-terminal master opened with ``os.fdopen(fd, "r+b", buffering=0)``).
            With a ``fileno()`` reads wait with ``select``; without, the port's own
            ``timeout`` attribute is set to each wait (pyserial URL handlers).
    """

    def __init__(self, port: Any) -> None:
        self.port = port
        self._buffer = bytearray()
        self._fd = fileno(port)
        # pyserial writes go straight to the device, and its flush() waits until the output
        # is transmitted (tcdrain), which blocks past any timeout when the far end stalls
        self._flush = None if hasattr(port, "in_waiting") else getattr(port, "flush", None)

    def send(self, line: str) -> None:
        """Write ``line`` and a ``\\n``; LinkClosed when the port fails."""
        data = memoryview((line + "\n").encode("ascii"))
        try:
            while len(data):
                written = self.port.write(data)
                data = data[len(data) if written is None else written :]
            if self._flush is not None:
                self._flush()
        except (OSError, ValueError) as exc:
            raise LinkClosed(f"write failed: {error_text(exc)}") from None

    def receive(self, timeout: float | None) -> str | None:
        """The next line, stripped, or None when none is complete within ``timeout`` [s]
        (None: wait for ever). LinkClosed when the far end closes or the port fails."""
        deadline = None if timeout is None else time.monotonic() + max(timeout, 0.0)
        while True:
            end = self._buffer.find(b"\n")
            if end >= 0 or len(self._buffer) >= MAX_LINE:
                end = end if end >= 0 else len(self._buffer)
                raw = bytes(self._buffer[:end])
                del self._buffer[: end + 1]
                return raw.decode("ascii", "replace").strip()
            remaining = None if deadline is None else deadline - time.monotonic()
            if remaining is not None and remaining <= 0:
                return None
            chunk = self._read(remaining)
            if chunk is None:
                return None
            self._buffer += chunk

    def drain(self, timeout: float) -> None:
        """Read and discard until the far end closes or ``timeout`` [s] passes.

        Closing a pseudo-terminal's master discards what the slave has not read yet, so a
        controller that closes right after its last reply first waits here for the host.
        """
        deadline = time.monotonic() + timeout
        with contextlib.suppress(LinkClosed):
            while (remaining := deadline - time.monotonic()) > 0:
                self._buffer.clear()
                self._read(remaining)

    def close(self) -> None:
        """Close the port; errors while closing are ignored (it is going away anyway)."""
        with contextlib.suppress(OSError, ValueError):
            self.port.close()

    def _read(self, timeout: float | None) -> bytes | None:
        if self._fd is not None:
            return self._read_fd(timeout)
        if hasattr(self.port, "timeout"):
            self.port.timeout = timeout
        try:
            data = self.port.read(getattr(self.port, "in_waiting", 0) or 1)
        except (OSError, ValueError) as exc:
            raise LinkClosed(f"read failed: {error_text(exc)}") from None
        if data:
            return bytes(data)
        if hasattr(self.port, "in_waiting"):
            return None  # a serial port's read timeout
        raise LinkClosed("end of stream")

    def _read_fd(self, timeout: float | None) -> bytes | None:
        assert self._fd is not None
        try:
            ready, _, _ = select.select([self._fd], [], [], timeout)
            if not ready:
                return None
            data = os.read(self._fd, 4096)
        except BlockingIOError:
            return b""
        except (OSError, ValueError) as exc:
            raise LinkClosed(f"read failed: {error_text(exc)}") from None
        if not data:
            raise LinkClosed("end of stream")
        return data


def fileno(port: Any) -> int | None:
    """The file descriptor of a port or stream, or None when it has none (a pyserial URL
    handler, :class:`io.BytesIO`, a closed file)."""
    try:
        return int(port.fileno())
    except (AttributeError, OSError, ValueError, TypeError):
        return None


def error_text(exc: BaseException) -> str:
    """Why an operation on a port failed, in words: the system's message for the error's
    ``errno`` (``"Connection refused"``), else the exception's own text."""
    errno = getattr(exc, "errno", None)
    if isinstance(errno, int) and errno > 0:
        return os.strerror(errno)
    return str(exc) or type(exc).__name__
