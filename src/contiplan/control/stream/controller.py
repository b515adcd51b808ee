"""A simulated controller: first-order cable drives behind the protocol, with faults to
order, for trying a stream without a robot.

A greeting with ``STAGE 1`` announces a robot on an insertion stage: each
command then carries the stage's position s [mm] after the cable values, and a simulated
stage drive (the same :class:`ActuatorModel`) follows it next to the cable drives.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from contiplan.control.stream.channel import LineChannel, LinkClosed
from contiplan.control.stream.protocol import PROTOCOL_VERSION, integer
from contiplan.errors import InputError
from contiplan.validate import non_negative, number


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
        non_negative("time_constant_s", self.time_constant_s, "s")
        number("max_speed_mm_s", self.max_speed_mm_s, "mm/s", 0.0, allow_none=True)

    def advance(self, x: NDArray, u: NDArray, dt: float) -> NDArray[np.float64]:
        """Drive positions [mm] (cable lengths, and the stage's s when there is one) after
        holding command u [mm] for dt [s] from x [mm]."""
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
            |executed - commanded| [mm], shape (nN,); executed = the drive's length when
            the command arrives.
        final_error_mm: per cable, the error at the last command [mm].
        actuator: the drive model.
        cables_per_segment: cables of each segment (the greeting's ``PER_SEGMENT``, else 4).
        stage: 1 when the greeting announced an insertion stage (``STAGE 1``), else 0.
        insertion_max_error_mm, insertion_rms_error_mm, insertion_final_error_mm: the same
            statistics for the stage drive's s [mm]; None without a stage.
        last_insertion_mm: the s [mm] of the last command executed; None without a stage.
        The stage's entries are left out of :meth:`to_dict` without a stage.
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
    cables_per_segment: int = 4
    stage: int = 0
    insertion_max_error_mm: float | None = None
    insertion_rms_error_mm: float | None = None
    insertion_final_error_mm: float | None = None
    last_insertion_mm: float | None = None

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
        if not self.stage:  # a session without a stage reports as it always did
            for key in _STAGE_KEYS:
                del out[key]
        return out


#: The report's entries about an insertion stage.
_STAGE_KEYS = (
    "stage",
    "insertion_max_error_mm",
    "insertion_rms_error_mm",
    "insertion_final_error_mm",
    "last_insertion_mm",
)


@dataclass(frozen=True)
class ReceivedCommand:
    """One command as the simulated controller parsed it.

    Attributes:
        seq: its sequence number.
        t: its time [s].
        values: the cable values [mm], shape (nN,).
        insertion: the insertion stage's s [mm], or None without a stage.
    """

    seq: int
    t: float
    values: NDArray[np.float64]
    insertion: float | None = None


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
        #: Every command executed, parsed (cable values and the stage's s), in order.
        self.executed: list[ReceivedCommand] = []
        self._cables = 0
        self._per_segment = 4
        self._stage = 0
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
        self._reply(f"READY CABLES {self._cables}" + (" STAGE 1" if self._stage else ""))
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
        if integer(words[2]) != PROTOCOL_VERSION:
            return f"unsupported protocol version {words[2]} (this controller speaks 1)"
        pairs = dict(zip(words[3::2], words[4::2], strict=False))  # a lone last word is ignored
        cables = integer(pairs.get("CABLES", ""))
        if cables is None or cables < 1:
            return "the greeting needs CABLES n with n >= 1"
        if "PER_SEGMENT" in pairs:
            per_segment = integer(pairs["PER_SEGMENT"])
            if per_segment is None or per_segment < 1 or cables % per_segment:
                return "PER_SEGMENT must be a whole number >= 1 that divides CABLES"
        else:  # the paper's four, or a count that is not in segments of four: one group
            per_segment = 4 if cables % 4 == 0 else cables
        stage = integer(pairs.get("STAGE", "0"))
        if stage not in (0, 1):
            return f"STAGE must be 0 or 1 (insertion stages), got {pairs['STAGE'][:20]!r}"
        self._cables, self._per_segment, self._stage = cables, per_segment, stage
        return ""

    def _command(self, line: str) -> ControllerReport | None:
        """Handle one CMD line; a report when the session ends with it."""
        words = line.split()
        seq = integer(words[1]) if len(words) > 1 else None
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
        t, u = parsed
        s = float(u[self._cables]) if self._stage else None
        self.executed.append(ReceivedCommand(seq, t, u[: self._cables].copy(), s))
        self._execute(t, u)
        if self.faults.stop_acking_at is not None and seq >= self.faults.stop_acking_at:
            self._fault = f"simulated fault: stopped acknowledging at command {seq}"
        else:
            self._reply(f"ACK {seq}")
            self._acknowledged += 1
        return None

    def _parse(self, words: list[str], seq: int | None) -> tuple[float, NDArray] | str:
        """(t, values) of a command, or what is wrong with it; the values are the nN cable
        values, then the stage's s when the greeting announced one."""
        expected = len(self._sequence)
        if seq is None:
            return "malformed command (no sequence number)"
        if seq != expected:
            return f"command {seq} out of order (expected {expected})"
        if len(words) != 3 + self._cables + self._stage:
            expected_values = f"{self._cables}" + (" and the stage's s" if self._stage else "")
            return f"command {seq} has {len(words) - 3} values, expected {expected_values}"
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
        stage: list[float | None] = [None, None, None]
        if self._stage and max_err:  # the stage drive is the last entry: split it off
            n = self._cables
            stage = [max_err[n], rms[n], last[n]]
            max_err, rms, last = max_err[:n], rms[:n], last[:n]
        return ControllerReport(
            status=status,
            reason=reason,
            cables=self._cables,
            cables_per_segment=self._per_segment,
            commands=len(self._sequence) - self._after_fault,
            acknowledged=self._acknowledged,
            after_fault=self._after_fault,
            sequence=list(self._sequence),
            max_error_mm=max_err,
            rms_error_mm=rms,
            final_error_mm=last,
            actuator=self.actuator,
            stage=self._stage,
            insertion_max_error_mm=stage[0],
            insertion_rms_error_mm=stage[1],
            insertion_final_error_mm=stage[2],
            last_insertion_mm=self.executed[-1].insertion if self.executed else None,
        )
