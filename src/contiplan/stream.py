"""The controller line protocol (``docs/protocol.md``): command lines, the host-side streamer
with its safe stop, and a simulated controller.

The protocol is ASCII lines ending in ``\\n`` (a ``\\r`` before it is ignored), stop-and-wait:

* host ``HELLO contiplan 1 CABLES <4N> RATE <Hz> COUNT <n> VALUES <changes|lengths>``,
  controller ``READY ...`` (or ``ERR <text>``);
* per control tick, host ``CMD <seq> <t> <v_1> ... <v_4N>`` (seq = 0, 1, ...; t [s]; values
  [mm], SPEC §3 order; the layout is a configurable template), controller ``ACK <seq>``;
  the host sends the next command only once this one is acknowledged;
* host ``END <n>``, controller ``DONE <n>``.

Controller lines starting with ``#`` are comments and are ignored. The stream stops safely on
a missing acknowledgement within the timeout, an ``ERR`` reply, an unexpected reply or a
closed port: no further command is sent, a best-effort ``STOP`` line tells the controller
to hold (unless the port is gone), and the result names the last acknowledged command.

Ports are anything with ``read``/``write`` (a pyserial port, a pseudo-terminal's master as
a file): :class:`LineChannel` frames lines and times out reads with ``select`` on the port's
file descriptor when it has one, else with the port's own ``timeout``.
"""

from __future__ import annotations

import contextlib
import enum
import math
import os
import select
import string
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.errors import InputError

#: Version number in the greeting; a controller refuses versions it does not speak.
PROTOCOL_VERSION = 1
#: The default command line: sequence number, time [s], the 4N values [mm].
DEFAULT_TEMPLATE = "CMD {seq} {t:.6f} {values}"
#: Decimals of the values in ``{values}`` and ``{values_csv}`` (1 nm).
VALUE_DECIMALS = 6
#: Longest line [bytes] a channel buffers before handing it over as it is.
MAX_LINE = 65536
#: Values a stream can carry: length changes (SPEC §3) or absolute lengths.
VALUE_KINDS = ("changes", "lengths")


class LinkClosed(Exception):
    """The other end closed the link, or the port failed (internal to this module)."""


# --------------------------------------------------------------------------------------------
# Lines over a byte stream
# --------------------------------------------------------------------------------------------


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
        self._fd = _fileno(port)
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
            raise LinkClosed(f"write failed: {_why(exc)}") from None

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
            raise LinkClosed(f"read failed: {_why(exc)}") from None
        if data:
            return bytes(data)
        if hasattr(self.port, "in_waiting"):
            return None  # a serial port's read timeout
        raise LinkClosed("end of stream")

    def _read_fd(self, timeout: float | None) -> bytes | None:
        try:
            ready, _, _ = select.select([self._fd], [], [], timeout)
            if not ready:
                return None
            data = os.read(self._fd, 4096)
        except BlockingIOError:
            return b""
        except (OSError, ValueError) as exc:
            raise LinkClosed(f"read failed: {_why(exc)}") from None
        if not data:
            raise LinkClosed("end of stream")
        return data


def _fileno(port: Any) -> int | None:
    try:
        return int(port.fileno())
    except (AttributeError, OSError, ValueError, TypeError):
        return None


def _why(exc: BaseException) -> str:
    errno = getattr(exc, "errno", None)
    if isinstance(errno, int) and errno > 0:
        return os.strerror(errno)
    return str(exc) or type(exc).__name__


# --------------------------------------------------------------------------------------------
# Line formats
# --------------------------------------------------------------------------------------------


def template_fields(n_values: int) -> list[str]:
    """The fields a command template may use: ``seq`` (int), ``t`` [s] (float), ``values``
    (space-separated, 6 decimals), ``values_csv`` (comma-separated), ``n`` (the count) and
    ``v0`` .. ``v<n-1>`` (floats [mm])."""
    return ["seq", "t", "values", "values_csv", "n", *(f"v{i}" for i in range(n_values))]


def check_template(template: str, n_values: int, name: str = "template") -> None:
    """Raise InputError naming ``name`` unless ``template`` formats a command line.

    Only the fields of :func:`template_fields` are allowed, by name (no positional fields,
    attributes or indexing); the line must be one line of ASCII.
    """
    allowed = set(template_fields(n_values))
    shown = f"seq, t, values, values_csv, n, v0..v{n_values - 1}"
    try:
        parsed = list(string.Formatter().parse(template))
    except ValueError as exc:
        raise InputError(name, template, f"is not a format template ({exc})") from None
    for _, field_name, _, _ in parsed:
        if field_name is not None and field_name not in allowed:
            raise InputError(name, template, f"unknown field {{{field_name}}} (fields: {shown})")
    try:
        line = command_line(template, 0, 0.0, np.zeros(n_values))
    except (KeyError, IndexError, ValueError, TypeError, AttributeError) as exc:
        raise InputError(name, template, f"cannot be formatted ({exc})") from None
    if "\n" in line or "\r" in line or not line.isascii():
        raise InputError(name, template, "must give one line of ASCII text")


def command_line(template: str, seq: int, t: float, values: ArrayLike) -> str:
    """One command line: ``template`` filled with seq, t [s] and the values [mm]."""
    values = np.asarray(values, dtype=float)
    # rounding first, then + 0.0, prints a tiny negative value as 0.000000, not -0.000000
    text = [f"{round(float(v), VALUE_DECIMALS) + 0.0:.{VALUE_DECIMALS}f}" for v in values]
    fields: dict[str, Any] = {f"v{i}": float(v) for i, v in enumerate(values)}
    fields.update(seq=seq, t=float(t), values=" ".join(text), values_csv=",".join(text))
    fields["n"] = len(values)
    return template.format(**fields)


def command_lines(
    times: ArrayLike, values: ArrayLike, template: str = DEFAULT_TEMPLATE
) -> list[str]:
    """The command lines of a command trajectory: times (n,) [s], values (n, 4N) [mm]."""
    values = np.atleast_2d(np.asarray(values, dtype=float))
    check_template(template, values.shape[1])
    pairs = enumerate(zip(times, values, strict=True))
    return [command_line(template, j, t, v) for j, (t, v) in pairs]


def greeting(n_values: int, rate_hz: float, count: int, kind: str = "changes") -> str:
    """The host's first line: protocol version, number of cables, rate [Hz], command count,
    and which values the commands carry."""
    return (
        f"HELLO contiplan {PROTOCOL_VERSION} CABLES {n_values} RATE {rate_hz:.10g} "
        f"COUNT {count} VALUES {kind}"
    )


# --------------------------------------------------------------------------------------------
# The host side
# --------------------------------------------------------------------------------------------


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
        clock, sleep: monotonic clock [s] and sleep, replaceable in tests.
    """

    def __init__(
        self,
        channel: LineChannel,
        timeout: float = 1.0,
        realtime: bool = True,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not (math.isfinite(timeout) and timeout > 0):
            raise InputError("timeout", timeout, "must be a finite number > 0 [s]")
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
            number = _int(rest[0]) if rest else None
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


def _int(text: str) -> int | None:
    try:
        return int(text)
    except ValueError:
        return None


# --------------------------------------------------------------------------------------------
# The simulated controller
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ActuatorModel:
    """How the simulated cable drives follow their commands.

    Each cable length x follows a first-order lag towards the command u, held constant
    between commands (zero-order hold): ``tau dx/dt = u - x``, integrated exactly over the
    commanded time step dt, ``x <- u + (x - u) exp(-dt / tau)``; then, when ``max_speed`` is
    set, the step is clipped to ``max_speed * dt`` (a rate-limited drive).

    Attributes:
        time_constant_s: the lag tau [s]; 0 makes the drive follow each command at once.
        max_speed_mm_s: the drive's speed limit [mm/s], or None.
    """

    time_constant_s: float = 0.02
    max_speed_mm_s: float | None = None

    def __post_init__(self) -> None:
        tau = self.time_constant_s
        if isinstance(tau, bool) or not (math.isfinite(tau) and tau >= 0):
            raise InputError("time_constant_s", tau, "must be a finite number >= 0 [s]")
        v = self.max_speed_mm_s
        if v is not None and not (math.isfinite(v) and v > 0):
            raise InputError("max_speed_mm_s", v, "must be a finite number > 0 [mm/s]")

    def advance(self, x: NDArray, u: NDArray, dt: float) -> NDArray[np.float64]:
        """Cable lengths [mm] after holding command u [mm] for dt [s] from x [mm], (4N,)."""
        if dt <= 0:
            return x
        tau = self.time_constant_s
        target = u if tau == 0 else u + (x - u) * math.exp(-dt / tau)
        if self.max_speed_mm_s is None:
            return target
        reach = self.max_speed_mm_s * dt
        return x + np.clip(target - x, -reach, reach)


@dataclass(frozen=True)
class Faults:
    """Ways the simulated controller can misbehave, for testing the host's safe stop.

    Attributes:
        stop_acking_at: from this sequence number on, commands are read but not acknowledged.
        error_at: reply ``ERR <seq> simulated fault`` to this command.
        close_at: close the port on receiving this command.
    """

    stop_acking_at: int | None = None
    error_at: int | None = None
    close_at: int | None = None

    def __post_init__(self) -> None:
        for name in ("stop_acking_at", "error_at", "close_at"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int)
                                      or value < 0):  # fmt: skip
                raise InputError(name, value, "must be a whole number >= 0")


@dataclass
class ControllerReport:
    """What the simulated controller saw and how well its drives tracked the commands.

    Attributes:
        status: ``completed`` (END received), ``stopped`` (STOP received), ``fault`` (a
            simulated fault happened and the host then stopped), ``host silent`` (no line
            within the timeout), ``port closed``, ``protocol error`` or ``no session``.
        reason: what happened, in words.
        cables: number of cables announced (0 before the greeting).
        commands: commands received in order up to a fault (the faulty one included).
        acknowledged: commands acknowledged.
        after_fault: commands received after a simulated fault (a safe host sends none).
        sequence: sequence numbers of the commands received, in order of arrival.
        max_error_mm, rms_error_mm: per cable, max and RMS over the command times of
            |executed - commanded| [mm], shape (4N,); executed = the drive's length when
            the command arrives.
        final_error_mm: per cable, the error at the last command [mm].
        actuator: the drive model.
    """

    status: str
    reason: str
    cables: int
    commands: int
    acknowledged: int
    after_fault: int
    sequence: list[int]
    max_error_mm: list[float]
    rms_error_mm: list[float]
    final_error_mm: list[float]
    actuator: ActuatorModel

    @property
    def completed(self) -> bool:
        """True when the host ended the session with END."""
        return self.status == "completed"

    def to_dict(self) -> dict[str, Any]:
        """The report as a JSON-able dict (``controller-sim --json``)."""
        out = asdict(self)
        # the sequence itself is long; what matters is whether it was 0, 1, 2, ... once each
        del out["sequence"]
        out["in_order"] = self.sequence == list(range(len(self.sequence)))
        out["max_error_overall_mm"] = max(self.max_error_mm, default=0.0)
        out["rms_error_overall_mm"] = (
            float(np.sqrt(np.mean(np.square(self.rms_error_mm)))) if self.rms_error_mm else 0.0
        )
        return out


@dataclass
class _Tracking:
    """Running error statistics of the simulated drives."""

    x: NDArray[np.float64]
    u: NDArray[np.float64]
    t: float
    max_abs: NDArray[np.float64]
    sum_sq: NDArray[np.float64]
    last: NDArray[np.float64]
    count: int = 0

    def add(self, error: NDArray[np.float64]) -> None:
        self.max_abs = np.maximum(self.max_abs, np.abs(error))
        self.sum_sq = self.sum_sq + error * error
        self.last = error
        self.count += 1


class SimulatedController:
    """A controller that speaks the protocol over any port and simulates its cable drives.

    ``serve()`` handles one session (greeting to END or STOP) and returns a
    :class:`ControllerReport`. Drives start at the first command (the robot is where the
    plan starts) and follow :class:`ActuatorModel` between the commanded times. It can run
    in a thread on one end of a pseudo-terminal pair while a :class:`Streamer` talks to the
    other.

    Args:
        port: a pyserial port, a file-like byte stream, or a :class:`LineChannel`.
        actuator: the drive model.
        faults: misbehaviour to simulate.
        timeout: the longest silence of the host during a session [s], or None.
        start_timeout: the longest wait for the greeting [s], or None (for ever).
    """

    def __init__(
        self,
        port: Any,
        actuator: ActuatorModel | None = None,
        faults: Faults | None = None,
        timeout: float | None = 10.0,
        start_timeout: float | None = None,
    ) -> None:
        self.channel = port if isinstance(port, LineChannel) else LineChannel(port)
        self.actuator = actuator or ActuatorModel()
        self.faults = faults or Faults()
        self.timeout = timeout
        self.start_timeout = start_timeout
        #: Every line received, in order (for tests and logs).
        self.received: list[str] = []
        self._cables = 0
        self._sequence: list[int] = []
        self._acknowledged = 0
        self._after_fault = 0
        self._fault = ""
        self._tracking: _Tracking | None = None

    def serve(self) -> ControllerReport:
        """Run one session and report on it."""
        try:
            return self._serve()
        except LinkClosed as exc:
            return self._report("port closed", f"the host's end closed ({exc})")

    def _serve(self) -> ControllerReport:
        line = self._next(self.start_timeout)
        if line is None:
            return self._report("no session", "no greeting from the host")
        problem = self._greet(line)
        if problem:
            self._reply(f"ERR {problem}")
            return self._report("protocol error", problem)
        self._reply(f"READY CABLES {self._cables}")
        while True:
            line = self._next(self.timeout)
            if line is None:
                return self._report("host silent", f"no line from the host in {self.timeout} s")
            head = line.split(maxsplit=1)[0].upper() if line else ""
            if head == "CMD":
                ended = self._command(line)
                if ended is not None:
                    return ended
            elif head == "END":
                self._reply(f"DONE {len(self._sequence)}")
                return self._report("completed", "")
            elif head == "STOP":
                status = "fault" if self._fault else "stopped"
                return self._report(status, self._fault or "the host sent STOP")
            elif line and not line.startswith("#"):
                self._reply(f"ERR unknown line {line[:40]!r}")
                return self._report("protocol error", f"unknown line {line[:40]!r}")

    def _next(self, timeout: float | None) -> str | None:
        line = self.channel.receive(timeout)
        if line is not None:
            self.received.append(line)
        return line

    def _reply(self, line: str) -> None:
        self.channel.send(line)

    def _greet(self, line: str) -> str:
        """Parse the greeting; the problem with it, or "" when it is fine."""
        words = line.split()
        if len(words) < 3 or words[0].upper() != "HELLO" or words[1] != "contiplan":
            return f"expected 'HELLO contiplan {PROTOCOL_VERSION} CABLES n', got {line[:40]!r}"
        if _int(words[2]) != PROTOCOL_VERSION:
            return f"unsupported protocol version {words[2]} (this controller speaks 1)"
        pairs = dict(zip(words[3::2], words[4::2], strict=False))  # a lone last word is ignored
        cables = _int(pairs.get("CABLES", ""))
        if cables is None or cables < 1:
            return "the greeting needs CABLES n with n >= 1"
        self._cables = cables
        return ""

    def _command(self, line: str) -> ControllerReport | None:
        """Handle one CMD line; a report when the session ends with it."""
        words = line.split()
        seq = _int(words[1]) if len(words) > 1 else None
        if self._fault:
            self._after_fault += 1
            self._sequence.append(-1 if seq is None else seq)
            return None
        parsed = self._parse(words, seq)
        if isinstance(parsed, str):
            self._reply(f"ERR {'' if seq is None else seq} {parsed}".replace("  ", " "))
            return self._report("protocol error", parsed)
        assert seq is not None
        self._sequence.append(seq)
        if seq == self.faults.close_at:
            self.channel.close()
            return self._report("fault", f"simulated fault: closed the port at command {seq}")
        if seq == self.faults.error_at:
            # a controller that refuses a command does not execute it
            self._fault = f"simulated fault: replied ERR to command {seq}"
            self._reply(f"ERR {seq} simulated fault")
            return None
        self._execute(*parsed)
        if self.faults.stop_acking_at is not None and seq >= self.faults.stop_acking_at:
            self._fault = f"simulated fault: stopped acknowledging at command {seq}"
        else:
            self._reply(f"ACK {seq}")
            self._acknowledged += 1
        return None

    def _parse(self, words: list[str], seq: int | None) -> tuple[float, NDArray] | str:
        """(t, values) of a command, or what is wrong with it."""
        expected = len(self._sequence)
        if seq is None:
            return "malformed command (no sequence number)"
        if seq != expected:
            return f"command {seq} out of order (expected {expected})"
        if len(words) != 3 + self._cables:
            return f"command {seq} has {len(words) - 3} values, expected {self._cables}"
        try:
            t = float(words[2])
            values = np.array([float(w) for w in words[3:]])
        except ValueError:
            return f"command {seq} has a value that is not a number"
        if not (math.isfinite(t) and np.all(np.isfinite(values))):
            return f"command {seq} has a value that is not finite"
        if self._tracking is not None and t < self._tracking.t:
            return f"command {seq} goes back in time (t = {t:g} s)"
        return t, values

    def _execute(self, t: float, u: NDArray[np.float64]) -> None:
        """Advance the drives to time t under the previous command, record the error, then
        take u as the new command."""
        track = self._tracking
        if track is None:
            zero = np.zeros_like(u)
            self._tracking = _Tracking(u.copy(), u.copy(), t, zero, zero.copy(), zero.copy())
            self._tracking.add(zero)
            return
        track.x = self.actuator.advance(track.x, track.u, t - track.t)
        track.add(track.x - u)
        track.u, track.t = u.copy(), t

    def _report(self, status: str, reason: str) -> ControllerReport:
        track = self._tracking
        max_err: list[float] = []
        rms: list[float] = []
        last: list[float] = []
        if track is not None and track.count:
            max_err = track.max_abs.tolist()
            rms = np.sqrt(track.sum_sq / track.count).tolist()
            last = np.abs(track.last).tolist()
        return ControllerReport(
            status=status,
            reason=reason,
            cables=self._cables,
            commands=len(self._sequence) - self._after_fault,
            acknowledged=self._acknowledged,
            after_fault=self._after_fault,
            sequence=list(self._sequence),
            max_error_mm=max_err,
            rms_error_mm=rms,
            final_error_mm=last,
            actuator=self.actuator,
        )
