"""``contiplan export``, ``contiplan stream`` and ``contiplan controller-sim``: driving a robot.

``export`` writes a plan's cable-length commands at a control rate, slowed down to respect
cable speed and acceleration limits (:mod:`contiplan.control.commands`), as a CSV or JSON file
(:mod:`contiplan.control.command_files`); ``stream`` sends them to a controller over a serial
port with the line protocol of ``docs/protocol.md`` (:mod:`contiplan.control.stream`);
``controller-sim`` is a simulated controller to stream to.

Exit statuses: 0 success; 2 bad arguments, an unreadable plan or a port that cannot be
opened (nothing was sent); 3 a stream that stopped safely (``stream``), or a simulated
session that did not end with END (``controller-sim``); 130 Ctrl-C (``stream`` sends STOP
first).
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any

import click

from contiplan.cli import interrupts
from contiplan.cli.common import (
    cable_limit_options,
    cable_limits,
    echo_json,
    force_option,
    key_values,
)
from contiplan.errors import InputError
from contiplan.io import outputs as files
from contiplan.validate import positive

if TYPE_CHECKING:
    from contiplan.control.stream import ControllerReport

#: Exit status of a stream that stopped before its end (safely: nothing more was sent).
EXIT_STOPPED = 3
#: How long the simulated controller waits for the host to hang up after a session [s].
LINGER_S = 1.0


def _positive(flag: str, value: float | None, unit: str) -> None:
    if value is not None:
        positive(flag, value, unit)


def _whole(flag: str, value: int | None) -> None:
    if value is not None and value < 0:
        raise InputError(flag, value, "must be a whole number >= 0")


def _rate(rate: float) -> float:
    from contiplan.control.commands import MAX_RATE_HZ

    positive("--rate", rate, "Hz")
    if rate > MAX_RATE_HZ:
        raise InputError("--rate", rate, f"must be <= {MAX_RATE_HZ:g} [Hz]")
    return rate


def _check_baud(baud: int) -> None:
    if baud <= 0:
        raise InputError("--baud", baud, "must be a whole number > 0")


def _open_port(device: str, baud: int, timeout: float) -> Any:
    """A pyserial port for a device path or a pyserial URL (``socket://host:port``, ...).

    InputError naming ``--port`` when it cannot be opened: nothing has been sent yet, so a
    missing or busy device is bad input (exit 2), not a stopped stream.
    """
    import serial

    _check_baud(baud)
    options: dict[str, Any] = {"baudrate": baud, "timeout": 0, "write_timeout": timeout}
    if "://" not in device:
        options["exclusive"] = True  # two streams to one robot must not interleave
    try:
        return serial.serial_for_url(device, **options)
    except (serial.SerialException, OSError, ValueError) as exc:
        errno = getattr(exc, "errno", None)
        why = os.strerror(errno) if isinstance(errno, int) and errno > 0 else str(exc)
        raise InputError("--port", device, f"cannot be opened ({why})") from None


# --------------------------------------------------------------------------------------------
# export
# --------------------------------------------------------------------------------------------


@click.command(name="export")
@click.argument("plan", metavar="PLAN.json")
@click.option("--rate", type=float, default=100.0, show_default=True,
              help="Control rate [Hz]: one command every 1/rate s.")  # fmt: skip
@click.option("--format", "fmt", type=click.Choice(["csv", "json"]), default="csv",
              show_default=True, help="CSV (comment, header, rows) or JSON.")  # fmt: skip
@cable_limit_options
@click.option("--lengths/--no-lengths", default=True, show_default=True,
              help="Also write absolute cable lengths [mm].")  # fmt: skip
@click.option("--allow-failed", is_flag=True,
              help="Export a plan that did not reach its goal (normally refused).")  # fmt: skip
@click.option("--compensate", is_flag=True,
              help="Correct the commands for the robot's sag under gravity with the physics "
                   "model (needs the optional mujoco; docs/compensation.md).")  # fmt: skip
@click.option("--physics", "physics", multiple=True, metavar="KEY=VALUE",
              help="With --compensate: a physics parameter (repeatable).")  # fmt: skip
@click.option("--out", default=None, metavar="FILE",
              help="Write to FILE (atomically) instead of stdout.")  # fmt: skip
@force_option
def export(
    plan: str,
    rate: float,
    fmt: str,
    max_cable_speed: float | None,
    max_cable_accel: float | None,
    lengths: bool,
    allow_failed: bool,
    compensate: bool,
    physics: tuple[str, ...],
    out: str | None,
    force: bool,
) -> None:
    """Write PLAN.json's cable-length commands at a control rate, within cable limits.

    PLAN.json is the output of `contiplan plan SCENARIO --json`. The smoothed trajectory is
    resampled every 1/rate s and uniformly time-scaled, t' = s t with
    s = max(1, v_peak/v_max, sqrt(a_peak/a_max)) from the analytic cable speeds and
    accelerations (dl/dt = (dl/dq) q', d2l/dt2 = (dl/dq) q'' + q'^T (d2l/dq2) q'), rounded
    up to whole control periods and verified on the resampled grid; it starts and ends at
    rest. Columns: t [s], the nN cable length changes [mm] (segment by segment, cables
    1..n), the absolute lengths [mm], the insertion stage's position insertion_mm [mm] (only
    for a robot on one), the attitude angles [rad]. See docs/protocol.md.
    """
    from contiplan.control.command_files import render
    from contiplan.control.commands import commands_from_plan

    limits = cable_limits(max_cable_speed, max_cable_accel)
    if physics and not compensate:
        raise InputError("--physics", physics[0], "only applies with --compensate")
    if compensate:
        from contiplan.sim.mujoco_import import require_mujoco

        require_mujoco()  # the install hint before any work
    if out is not None:
        files.check_file(out, "--out", force)  # before the work, not after
    commands = commands_from_plan(plan, _rate(rate), limits, allow_failed)
    if compensate:
        from contiplan.io.records import read_plan
        from contiplan.sim import compensate_export

        scenario = read_plan(plan)[0]
        overrides = key_values("--physics", physics)
        commands, run = compensate_export(scenario, commands, physics=overrides)
        click.echo(
            f"export: compensated for gravity; predicted max tip error "
            f"{commands.predicted_max_error_mm:.3f} mm, {run.contacts} contacts",
            err=True,
        )
    text = render(commands, fmt, lengths)
    if out is None:
        click.echo(text, nl=False)
        return
    try:
        files.write_text(out, text, "--out", force)
    except OSError as exc:
        raise InputError("--out", out, f"cannot be written ({exc.strerror or exc})") from None
    click.echo(
        f"wrote {len(commands.t)} commands to {out}: {commands.rate_hz:g} Hz, "
        f"time scale {commands.time_scale:.6g}, {commands.duration:g} s, peak cable speed "
        f"{commands.peak_speed:.4g} mm/s, acceleration {commands.peak_accel:.4g} mm/s^2",
        err=True,
    )


# --------------------------------------------------------------------------------------------
# stream
# --------------------------------------------------------------------------------------------


@click.command(name="stream")
@click.argument("plan", metavar="PLAN.json")
@click.option("--port", default=None, metavar="DEVICE",
              help="Serial device (/dev/ttyUSB0) or pyserial URL (socket://h:p).")  # fmt: skip
@click.option("--baud", type=int, default=115200, show_default=True, help="Baud rate.")
@click.option("--rate", type=float, default=100.0, show_default=True, help="Control rate [Hz].")
@click.option("--timeout", type=float, default=1.0, show_default=True,
              help="Longest wait for READY and each ACK [s]; then it stops.")  # fmt: skip
@click.option("--format", "template", default=None, metavar="TEMPLATE",
              help="Command line template with {seq}, {t}, {values}, {values_csv}, {n}, "
                   "{v0}.. (and {s}, {insertion} for a robot on an insertion stage); "
                   "default 'CMD {seq} {t:.6f} {values}', with a stage "
                   "'CMD {seq} {t:.6f} {values} {insertion}'.")  # fmt: skip
@click.option("--values", "kind", type=click.Choice(["changes", "lengths"]), default="changes",
              show_default=True, help="Send length changes or absolute lengths [mm].")  # fmt: skip
@cable_limit_options
@click.option("--realtime/--no-realtime", default=True, show_default=True,
              help="Pace at the control rate, or send each once ACKed.")  # fmt: skip
@click.option("--dry-run", is_flag=True, help="Print the lines instead of sending them.")
@click.option("--allow-failed", is_flag=True,
              help="Stream a plan that did not reach its goal (normally refused).")  # fmt: skip
def stream(
    plan: str,
    port: str | None,
    baud: int,
    rate: float,
    timeout: float,
    template: str | None,
    kind: str,
    max_cable_speed: float | None,
    max_cable_accel: float | None,
    realtime: bool,
    dry_run: bool,
    allow_failed: bool,
) -> None:
    """Stream PLAN.json's cable commands to a controller over a serial port.

    Protocol (docs/protocol.md): HELLO -> READY, then per tick `CMD seq t v1 .. vnN` ->
    `ACK seq` (a robot on an insertion stage: `STAGE 1` in HELLO and its s [mm] after the
    cable values), then END -> DONE. A missing ACK within --timeout, an ERR reply or a closed
    port stops the stream: no further command is sent, STOP is sent when the port still
    works, and the message names the last acknowledged command (exit status 3). A port
    that cannot be opened is exit status 2.
    """
    from contiplan.control.commands import commands_from_plan
    from contiplan.control.stream import (
        LineChannel,
        Streamer,
        StreamStatus,
        check_template,
        command_lines,
        default_template,
        greeting,
    )

    _positive("--timeout", timeout, "s")
    _check_baud(baud)  # even for --dry-run: a bad value is bad whatever else is asked
    if port is None and not dry_run:
        raise InputError("--port", None, "is required (or use --dry-run)")
    limits = cable_limits(max_cable_speed, max_cable_accel)
    commands = commands_from_plan(plan, _rate(rate), limits, allow_failed)
    template = default_template(commands.stage) if template is None else template
    check_template(template, commands.n_cables, "--format", commands.stage)
    values = commands.changes if kind == "changes" else commands.lengths
    lines = command_lines(commands.t, values, template, commands.insertion_mm)
    hello = greeting(commands.n_cables, commands.rate_hz, len(lines), kind,
                     commands.cables_per_segment, commands.stage)  # fmt: skip
    if dry_run:
        click.echo("\n".join([hello, *lines, f"END {len(lines)}"]))
        return
    assert port is not None
    device = _open_port(port, baud, timeout)
    channel = LineChannel(device)
    try:
        # Ctrl-C is the streamer's to answer: STOP goes out, then the command ends (130)
        with interrupts.raising():
            result = Streamer(channel, timeout, realtime).run(hello, lines, commands.t.tolist())
    finally:
        channel.close()
    if not result.completed:
        click.echo(f"contiplan: stream stopped {result.message()}", err=True)
        if result.status == StreamStatus.INTERRUPTED:
            interrupts.exit_interrupted()
        raise SystemExit(EXIT_STOPPED)
    lag = f", max lag {result.max_lag_s * 1e3:.2f} ms" if realtime else ""
    note = f"; note: {result.note}" if result.note else ""
    click.echo(
        f"contiplan: {result.message()} to {port} at {commands.rate_hz:g} Hz "
        f"(time scale {commands.time_scale:.6g}{lag}){note}",
        err=True,
    )


# --------------------------------------------------------------------------------------------
# controller-sim
# --------------------------------------------------------------------------------------------


@click.command(name="controller-sim")
@click.option("--port", default=None, metavar="DEVICE",
              help="Serial device or pyserial URL to serve on.")  # fmt: skip
@click.option("--pty", "make_pty", is_flag=True,
              help="Serve on a new pseudo-terminal; its path goes to stderr.")  # fmt: skip
@click.option("--baud", type=int, default=115200, show_default=True, help="Baud rate.")
@click.option("--time-constant", type=float, default=0.02, show_default=True,
              help="First-order lag of each cable drive [s]; 0 = ideal.")  # fmt: skip
@click.option("--max-speed", type=float, default=None, metavar="MM_S",
              help="Speed limit of each cable drive [mm/s] (rate-limited tracking).")  # fmt: skip
@click.option("--timeout", type=float, default=10.0, show_default=True,
              help="Longest silence of the host during a session [s].")  # fmt: skip
@click.option("--start-timeout", type=float, default=None,
              help="Longest wait for the host's greeting [s] (default: for ever).")  # fmt: skip
@click.option("--stop-acking-at", type=int, default=None, metavar="N",
              help="Misbehave: stop acknowledging from command N on.")  # fmt: skip
@click.option("--error-at", type=int, default=None, metavar="N",
              help="Misbehave: reply ERR to command N.")  # fmt: skip
@click.option("--close-at", type=int, default=None, metavar="N",
              help="Misbehave: close the port on receiving command N.")  # fmt: skip
@click.option("--json", "as_json", is_flag=True, help="Print the report as one JSON object.")
def controller_sim(
    port: str | None,
    make_pty: bool,
    baud: int,
    time_constant: float,
    max_speed: float | None,
    timeout: float,
    start_timeout: float | None,
    stop_acking_at: int | None,
    error_at: int | None,
    close_at: int | None,
    as_json: bool,
) -> None:
    """A simulated controller: serve one streaming session, then report the tracking error.

    Each cable drive follows its commands with a first-order lag (--time-constant),
    optionally rate-limited (--max-speed), integrated over the commanded times. At the end
    it prints, per cable, the max and RMS of |executed - commanded| length [mm]. Exit
    status 0 when the host ended the session with END, 3 otherwise.
    """
    from contiplan.control.stream import ActuatorModel, Faults, SimulatedController

    if (port is not None) == make_pty:
        raise InputError("--port", port, "give either --port DEVICE or --pty")
    if time_constant < 0 or not math.isfinite(time_constant):
        raise InputError("--time-constant", time_constant, "must be a finite number >= 0 [s]")
    _positive("--max-speed", max_speed, "mm/s")
    _positive("--timeout", timeout, "s")
    _positive("--start-timeout", start_timeout, "s")
    for flag, value in (("--stop-acking-at", stop_acking_at), ("--error-at", error_at),
                        ("--close-at", close_at)):  # fmt: skip
        _whole(flag, value)
    actuator = ActuatorModel(time_constant, max_speed)
    faults = Faults(stop_acking_at, error_at, close_at)
    with _serving_port(port, make_pty, baud, timeout) as (device, name, release):
        controller = SimulatedController(device, actuator, faults, timeout, start_timeout)
        report = controller.serve()
        if report.status != "port closed":
            release()
            controller.channel.drain(LINGER_S)
    if as_json:
        echo_json({"port": name, **report.to_dict()})
    else:
        click.echo(_report_text(report, name))
    if not report.completed:
        raise SystemExit(EXIT_STOPPED)


@contextlib.contextmanager
def _serving_port(
    port: str | None, make_pty: bool, baud: int, timeout: float
) -> Iterator[tuple[Any, str, Callable[[], None]]]:
    """(port object, its name, release) to serve on: the device, or the master of a new pty.

    ``release()`` lets go of the pty's slave once the session is over (no-op for devices).
    """
    if not make_pty:
        assert port is not None
        device = _open_port(port, baud, timeout)
        try:
            yield device, port, lambda: None
        finally:
            with contextlib.suppress(OSError):
                device.close()
        return
    import tty  # POSIX only, so imported here

    master, slave = os.openpty()
    # raw at once: no echo or newline translation even before the host opens the slave
    tty.setraw(slave)
    name = os.ttyname(slave)
    click.echo(f"controller-sim: listening on {name}", err=True)
    sys.stderr.flush()
    slave_open = True

    def release() -> None:
        # once the session is over the slave is closed here, so the master reads EOF as
        # soon as the host closes its end too (see LineChannel.drain)
        nonlocal slave_open
        if slave_open:
            os.close(slave)
            slave_open = False

    try:
        # until then the slave stays open so the master does not read EOF (EIO) before the
        # host has opened it
        with os.fdopen(master, "r+b", buffering=0) as device:
            yield device, name, release
    finally:
        release()


def _report_text(report: ControllerReport, name: str) -> str:
    actuator = report.actuator
    drive = f"first-order lag {actuator.time_constant_s * 1e3:g} ms"
    if actuator.max_speed_mm_s is not None:
        drive += f", max speed {actuator.max_speed_mm_s:g} mm/s"
    lines = [
        f"controller-sim on {name}: {report.status}"
        + (f" - {report.reason}" if report.reason else ""),
        f"  commands    {report.commands} received, {report.acknowledged} acknowledged, "
        f"{report.after_fault} after a fault; drives: {drive}",
    ]
    if report.max_error_mm:
        lines.append("  cable   max error [mm]   RMS error [mm]   final error [mm]")
        for j, (peak, rms, last) in enumerate(
            zip(report.max_error_mm, report.rms_error_mm, report.final_error_mm, strict=True)
        ):
            per = report.cables_per_segment
            cable = f"{j // per + 1}.{j % per + 1}"
            lines.append(f"  {cable:<5}   {peak:14.6f}   {rms:14.6f}   {last:16.6f}")
        if report.stage and report.insertion_max_error_mm is not None:
            lines.append(
                f"  stage   {report.insertion_max_error_mm:14.6f}   "
                f"{report.insertion_rms_error_mm:14.6f}   {report.insertion_final_error_mm:16.6f}"
                f"   (insertion s, last {report.last_insertion_mm:.6f} mm)"
            )
        summary = report.to_dict()
        lines.append(
            f"  overall max {summary['max_error_overall_mm']:.6f} mm, "
            f"RMS {summary['rms_error_overall_mm']:.6f} mm"
        )
    return "\n".join(lines)
