"""The host side: a :class:`Streamer` sends commands stop-and-wait and stops safely."""

from __future__ import annotations

import contextlib
import enum
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from contiplan.control.stream.channel import LineChannel, LinkClosed
from contiplan.control.stream.protocol import (
    integer,
)
from contiplan.validate import positive


class StreamStatus(enum.Enum):
    """How a stream ended."""

    COMPLETED = "completed"
    NOT_READY = "no READY"
    NO_ACK = "no acknowledgement"
    CONTROLLER_ERROR = "controller error"
    PROTOCOL_ERROR = "protocol error"
    PORT_CLOSED = "port closed"
    INTERRUPTED = "interrupted"

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class StreamResult:
    """The outcome of a stream; a failure is a result, not an exception.

    Attributes:
        status: how it ended.
        reason: what happened, in words ("" when completed).
        total: commands to send; sent: commands sent; acknowledged: commands acknowledged.
        last_acknowledged: sequence number of the last acknowledged command, or None.
        last_acknowledged_t: its time [s], or None.
        failed_at: sequence number of the command being waited for when it stopped, or None.
        elapsed_s: wall time from the greeting to the end [s].
        max_lag_s: how far the commands fell behind their schedule [s] (0 when not paced).
        note: remarks that do not make it a failure (e.g. no DONE after END).
    """

    status: StreamStatus
    reason: str
    total: int
    sent: int
    acknowledged: int
    last_acknowledged: int | None
    last_acknowledged_t: float | None
    failed_at: int | None
    elapsed_s: float
    max_lag_s: float
    note: str = ""

    @property
    def completed(self) -> bool:
        """True when every command was acknowledged."""
        return self.status is StreamStatus.COMPLETED

    def message(self) -> str:
        """One line for the user: what stopped the stream and the last acknowledged command."""
        if self.completed:
            return f"streamed {self.sent} commands, all acknowledged, in {self.elapsed_s:.3f} s"
        if self.last_acknowledged is None:
            last = "no command was acknowledged"
        else:
            last = (
                f"last acknowledged command: {self.last_acknowledged} "
                f"(t = {self.last_acknowledged_t:.6g} s)"
            )
        if self.failed_at is None:
            where = "before the first command"
        else:
            where = f"at command {self.failed_at} of {self.total}"
        return (
            f"{where}: {self.reason}; {last}; no further commands were sent "
            f"({self.sent} of {self.total} sent)"
        )


class Streamer:
    """Sends command lines to a controller, one per tick, each only after the previous one
    was acknowledged, and stops safely on the first failure.

    Args:
        channel: the link to the controller.
        timeout: the longest wait for ``READY``, for each ``ACK`` and for ``DONE`` [s].
        realtime: pace command j at ``start + t_j`` (the control rate); else send each as
            soon as the previous one is acknowledged.
        clock: monotonic clock [s], replaceable in tests.
        sleep: sleep [s], replaceable in tests.
    """

    def __init__(
        self,
        channel: LineChannel,
        timeout: float = 1.0,
        realtime: bool = True,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        positive("timeout", timeout, "s")
        self.channel = channel
        self.timeout = timeout
        self.realtime = realtime
        self.clock = clock
        self.sleep = sleep

    def run(self, hello: str, lines: Sequence[str], times: Sequence[float]) -> StreamResult:
        """Greet, stream ``lines`` (scheduled at ``times`` [s]), end; see :class:`StreamResult`."""
        state = _Progress(total=len(lines), started=self.clock())
        try:
            self._stream(state, hello, lines, times)
        except LinkClosed as exc:
            state.fail(StreamStatus.PORT_CLOSED, f"the port was closed ({exc})")
        except KeyboardInterrupt:
            # Ctrl-C is a stop like any other: STOP goes out, the last ACK is reported
            state.fail(StreamStatus.INTERRUPTED, "interrupted by the user")
        if state.failed and state.status is not StreamStatus.PORT_CLOSED:
            self._send_stop()
        elif not state.failed:
            self._finish(state)
        return state.result(self.clock(), times)

    def _stream(
        self, state: _Progress, hello: str, lines: Sequence[str], times: Sequence[float]
    ) -> None:
        self.channel.send(hello)
        kind, text = self._await("READY")
        if kind != "ok":
            status = StreamStatus.NOT_READY if kind == "timeout" else _STATUS[kind]
            state.fail(status, _explain(kind, text, "READY", self.timeout))
            return
        start = self.clock()
        for seq, line in enumerate(lines):
            state.failed_at = seq
            if self.realtime:
                state.max_lag = max(state.max_lag, self._pace(start + float(times[seq])))
            self.channel.send(line)
            state.sent += 1
            kind, text = self._await("ACK", seq)
            if kind != "ok":
                state.fail(_STATUS[kind], _explain(kind, text, f"ACK {seq}", self.timeout))
                return
            state.last_acknowledged = seq

    def _finish(self, state: _Progress) -> None:
        """END after the last acknowledgement; a missing DONE is noted, not a failure (every
        command was already acknowledged)."""
        try:
            self.channel.send(f"END {state.total}")
            kind, text = self._await("DONE")
        except LinkClosed as exc:
            kind, text = "protocol", f"the port was closed ({exc})"
        if kind != "ok":
            state.note = f"the controller did not confirm END: {_explain(kind, text, 'DONE')}"

    def _pace(self, due: float) -> float:
        """Sleep until ``due``; how late [s] the command goes out."""
        now = self.clock()
        if now < due:
            self.sleep(due - now)
            now = self.clock()
        return max(0.0, now - due)

    def _await(self, word: str, seq: int | None = None) -> tuple[str, str]:
        """Wait for the reply ``word`` (with sequence number ``seq`` for ACK).

        Returns ``("ok", line)``, ``("timeout", "")``, ``("error", line)`` for an ERR reply
        or ``("protocol", what)`` for a reply that does not fit. Comments (``#``), blank
        lines and repeated acknowledgements of earlier commands are skipped.
        """
        deadline = self.clock() + self.timeout
        while True:
            line = self.channel.receive(max(0.0, deadline - self.clock()))
            if line is None:
                return "timeout", ""
            if not line or line.startswith("#"):
                continue
            head, *rest = line.split()
            head = head.upper()
            if head == "ERR":
                return "error", line
            if head != word:
                echoed = " (is the port echoing?)" if head in ("HELLO", "CMD", "END") else ""
                return "protocol", f"unexpected reply {line!r}{echoed}"
            if seq is None:
                return "ok", line
            number = integer(rest[0]) if rest else None
            if number == seq:
                return "ok", line
            if number is not None and number < seq:
                continue  # a repeated acknowledgement of an earlier command is harmless
            return "protocol", f"acknowledgement {line!r} does not match command {seq}"

    def _send_stop(self) -> None:
        with contextlib.suppress(LinkClosed):
            self.channel.send("STOP")


@dataclass
class _Progress:
    """What a stream has done so far (mutable while it runs)."""

    total: int
    started: float
    status: StreamStatus = StreamStatus.COMPLETED  # unless fail() says otherwise
    reason: str = ""
    sent: int = 0
    last_acknowledged: int | None = None
    failed_at: int | None = None
    max_lag: float = 0.0
    note: str = ""
    failed: bool = False

    def fail(self, status: StreamStatus, reason: str) -> None:
        if not self.failed:  # the first failure is the one to report
            self.status, self.reason, self.failed = status, reason, True

    def result(self, now: float, times: Sequence[float]) -> StreamResult:
        last = self.last_acknowledged
        return StreamResult(
            status=self.status,
            reason=self.reason,
            total=self.total,
            sent=self.sent,
            acknowledged=0 if last is None else last + 1,
            last_acknowledged=last,
            last_acknowledged_t=None if last is None else float(times[last]),
            failed_at=self.failed_at if self.failed else None,
            elapsed_s=now - self.started,
            max_lag_s=self.max_lag,
            note=self.note,
        )


_STATUS = {
    "timeout": StreamStatus.NO_ACK,
    "error": StreamStatus.CONTROLLER_ERROR,
    "protocol": StreamStatus.PROTOCOL_ERROR,
}


def _explain(kind: str, text: str, wanted: str, timeout: float | None = None) -> str:
    if kind == "timeout":
        within = f" within {timeout:g} s" if timeout is not None else ""
        return f"no {wanted} from the controller{within}"
    if kind == "error":
        return f"the controller replied {text!r}"
    return text
