"""Streaming commands to a controller (`contiplan stream`, `contiplan controller-sim`): the
line protocol over a pseudo-terminal pair, every command once and in order, the safe stop,
line templates, the simulated drives, and bad arguments."""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import threading
import time
import tty

import numpy as np
import pytest
import serial

from contiplan.control.commands import commands_from_plan
from contiplan.control.stream import (
    ActuatorModel,
    Faults,
    LineChannel,
    SimulatedController,
    Streamer,
    StreamStatus,
    check_template,
    command_line,
    command_lines,
    greeting,
)
from tests.test_cli import invoke

RATE = 50.0  # paper-single: 541 commands


@contextlib.contextmanager
def pty_pair():
    """(controller end as a byte stream, the host end's device path) of a raw pty pair.

    The slave stays open here until the end, so the master does not read EOF before the
    host has opened the device.
    """
    master, slave = os.openpty()
    tty.setraw(slave)
    controller_end = os.fdopen(master, "r+b", buffering=0)
    try:
        yield controller_end, os.ttyname(slave)
    finally:
        with contextlib.suppress(OSError):
            controller_end.close()
        os.close(slave)


class SimThread:
    """A SimulatedController serving one session in a background thread."""

    def __init__(self, port, **options):
        self.controller = SimulatedController(port, timeout=5.0, start_timeout=20.0, **options)
        self.report = None
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        self.report = self.controller.serve()

    def join(self):
        self.thread.join(20)
        assert not self.thread.is_alive(), "the simulated controller did not finish"
        return self.report

    def commands(self):
        """Sequence numbers of the CMD lines the controller received, in order."""
        return [int(line.split()[1]) for line in self.controller.received if line.startswith("CMD")]


@pytest.fixture(scope="module")
def commands(plan_path):
    return commands_from_plan(plan_path, RATE)


def stream_over_pty(commands, faults=None, timeout=0.5, realtime=False, count=None):
    """Stream (the first ``count``) commands to a simulated controller over a pty pair."""
    lines = command_lines(commands.t, commands.changes)[:count]
    hello = greeting(commands.n_cables, commands.rate_hz, len(lines))
    with pty_pair() as (controller_end, device):
        sim = SimThread(controller_end, faults=faults)
        host = serial.Serial(device, timeout=0, write_timeout=1.0)
        try:
            result = Streamer(LineChannel(host), timeout, realtime).run(hello, lines, commands.t)
        finally:
            host.close()
        report = sim.join()
    return lines, result, report, sim


# --------------------------------------------------------------------------------------------
# Every command, once, in order
# --------------------------------------------------------------------------------------------


def test_every_command_arrives_exactly_once_and_in_order(commands):
    lines, result, report, sim = stream_over_pty(commands)
    assert result.completed and result.note == ""
    assert result.sent == result.acknowledged == len(lines) == len(commands.t)
    assert report.completed and report.cables == 8
    assert report.sequence == list(range(len(lines)))
    received = [line for line in sim.controller.received if line.startswith("CMD")]
    assert received == lines  # byte for byte, no duplicates, no gaps
    assert sim.controller.received[0].startswith("HELLO contiplan 1 CABLES 8 ")
    assert sim.controller.received[-1] == f"END {len(lines)}"
    values = np.array([[float(v) for v in line.split()[3:]] for line in received])
    np.testing.assert_allclose(values, commands.changes, rtol=0, atol=5e-7)


def test_stream_command_over_a_pty(plan_path):
    with pty_pair() as (controller_end, device):
        sim = SimThread(controller_end)
        result = invoke("stream", str(plan_path), "--port", device, "--rate", "40",
                        "--no-realtime", "--timeout", "0.5")  # fmt: skip
        report = sim.join()
    assert result.exit_code == 0, result.output
    assert "all acknowledged" in result.stderr and result.stdout == ""
    assert report.completed and report.sequence == list(range(report.commands))
    assert report.commands == len(commands_from_plan(plan_path, 40.0).t)


def test_realtime_streaming_keeps_the_control_rate(commands):
    count = 26  # 0.5 s at 50 Hz
    _, result, report, _ = stream_over_pty(commands, realtime=True, count=count)
    assert result.completed and report.sequence == list(range(count))
    due = commands.t[count - 1]
    assert due <= result.elapsed_s < due + 0.5
    assert result.max_lag_s < 0.1


# --------------------------------------------------------------------------------------------
# Safe stop
# --------------------------------------------------------------------------------------------

FAULTS = {
    "no-ack": (Faults(stop_acking_at=7), StreamStatus.NO_ACK, "no ACK 7 from the controller"),
    "error": (Faults(error_at=7), StreamStatus.CONTROLLER_ERROR, "replied 'ERR 7 simulated"),
    "closed": (Faults(close_at=7), StreamStatus.PORT_CLOSED, "the port was closed"),
}


@pytest.mark.parametrize("case", FAULTS, ids=list(FAULTS))
def test_a_failing_controller_stops_the_stream_safely(commands, case):
    faults, status, reason = FAULTS[case]
    _, result, report, sim = stream_over_pty(commands, faults, timeout=0.3)
    assert result.status is status and reason in result.reason
    assert result.last_acknowledged == 6 and result.failed_at == 7
    assert result.sent == 8  # command 7 went out, nothing after it
    assert "last acknowledged command: 6 (t = 0.12 s)" in result.message()
    assert sim.commands() == list(range(8))
    assert report.after_fault == 0
    if case != "closed":  # the controller still listens: the host's last word is STOP
        assert sim.controller.received[-1] == "STOP" and report.status == "fault"


@pytest.mark.parametrize("case", FAULTS, ids=list(FAULTS))
def test_stream_command_exits_3_naming_the_last_acknowledged_command(plan_path, case):
    faults, _, reason = FAULTS[case]
    with pty_pair() as (controller_end, device):
        sim = SimThread(controller_end, faults=faults)
        result = invoke("stream", str(plan_path), "--port", device, "--rate", str(RATE),
                        "--no-realtime", "--timeout", "0.3")  # fmt: skip
        report = sim.join()
    assert result.exit_code == 3, result.output
    total = len(commands_from_plan(plan_path, RATE).t)
    assert result.stderr.startswith(f"contiplan: stream stopped at command 7 of {total}: ")
    assert reason in result.stderr and "last acknowledged command: 6" in result.stderr
    assert f"(8 of {total} sent)" in result.stderr and len(result.stderr.splitlines()) == 1
    assert "Traceback" not in result.output and isinstance(result.exception, SystemExit)
    assert sim.commands() == list(range(8)) and report.after_fault == 0


def test_safe_stop_in_a_real_process(plan_path):
    with pty_pair() as (controller_end, device):
        sim = SimThread(controller_end, faults=Faults(error_at=3))
        done = subprocess.run(
            [sys.executable, "-m", "contiplan", "stream", str(plan_path), "--port", device,
             "--no-realtime", "--timeout", "0.5"],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        sim.join()
    assert done.returncode == 3, done.stderr
    assert "Traceback" not in done.stderr and done.stdout == ""
    assert "last acknowledged command: 2 (t = 0.02 s)" in done.stderr
    assert sim.commands() == [0, 1, 2, 3]


def test_a_silent_controller_fails_the_greeting(commands):
    lines = command_lines(commands.t, commands.changes)
    with pty_pair() as (_, device):
        host = serial.Serial(device, timeout=0, write_timeout=1.0)
        started = time.monotonic()
        result = Streamer(LineChannel(host), timeout=0.2).run("HELLO", lines, commands.t)
        host.close()
    assert result.status is StreamStatus.NOT_READY and result.sent == 0
    assert time.monotonic() - started < 2.0
    assert result.message().startswith("before the first command: no READY")
    assert "no command was acknowledged" in result.message()


def scripted_controller(port, replies):
    """A thread answering each line it receives with the next of ``replies`` (lines joined
    by newlines), until the host sends STOP."""
    channel = LineChannel(port)

    def run():
        with contextlib.suppress(Exception):
            for reply in replies:
                if channel.receive(5.0) in (None, "STOP"):
                    return
                channel.send(reply)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


@pytest.mark.parametrize(
    ("replies", "expected"),
    [
        (["READY", "ACK 0", "ACK 5"], "does not match command 1"),
        (["READY", "ACK 0", "HELLO contiplan 1"], "is the port echoing?"),
        (["READY", "# log line\n\nACK 0"], None),
    ],
    ids=["wrong-ack", "echo", "comment"],
)
def test_unexpected_replies_stop_the_stream(commands, replies, expected):
    lines = command_lines(commands.t, commands.changes)[:2]
    with pty_pair() as (controller_end, device):
        thread = scripted_controller(controller_end, replies + ["ACK 1", "DONE 2"])
        host = serial.Serial(device, timeout=0, write_timeout=1.0)
        result = Streamer(LineChannel(host), timeout=0.3).run("HELLO", lines, commands.t)
        host.close()
        thread.join(5)
    if expected is None:
        assert result.completed
    else:
        assert result.status is StreamStatus.PROTOCOL_ERROR and expected in result.reason
        assert result.last_acknowledged == 0 and result.sent == 2


# --------------------------------------------------------------------------------------------
# Line formats and the dry run
# --------------------------------------------------------------------------------------------


def test_dry_run_prints_the_protocol(plan_path):
    result = invoke("stream", str(plan_path), "--dry-run", "--rate", "10")
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    count = len(commands_from_plan(plan_path, 10.0).t)
    assert lines[0] == f"HELLO contiplan 1 CABLES 8 RATE 10 COUNT {count} VALUES changes"
    assert lines[-1] == f"END {count}" and len(lines) == count + 2
    assert [int(line.split()[1]) for line in lines[1:-1]] == list(range(count))
    assert lines[2].split()[:3] == ["CMD", "1", "0.100000"] and len(lines[2].split()) == 11


def test_custom_template_and_absolute_lengths(plan_path):
    result = invoke("stream", str(plan_path), "--dry-run", "--rate", "10", "--values",
                    "lengths", "--format", "C{seq};{t:.2f};{v0:.3f};{values_csv}")  # fmt: skip
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert lines[0].endswith("VALUES lengths")
    assert lines[1] == "C0;0.00;250.000;" + ",".join(["250.000000"] * 4 + ["500.000000"] * 4)


def test_command_line_fields():
    values = np.array([1.5, -2e-9, 3.25])
    assert command_line("CMD {seq} {t:.6f} {values}", 4, 0.5, values) == (
        "CMD 4 0.500000 1.500000 0.000000 3.250000"
    )
    assert command_line("{n}|{v2:.1f}|{values_csv}", 0, 0, values) == (
        "3|3.2|1.500000,0.000000,3.250000"
    )


@pytest.mark.parametrize(
    ("template", "problem"),
    [
        ("{seq} {x}", "unknown field {x}"),
        ("{} {seq}", "unknown field {}"),
        ("{v8}", "unknown field {v8}"),
        ("{t.real}", "unknown field {t.real}"),
        ("{seq:d", "is not a format template"),
        ("{values:.2f}", "cannot be formatted"),
        ("{seq}\n{t}", "one line of ASCII"),
    ],
)
def test_bad_templates_are_refused(template, problem):
    with pytest.raises(ValueError, match="--format") as info:
        check_template(template, 8, "--format")
    assert problem in str(info.value)


def test_bad_template_exits_2(plan_path):
    result = invoke("stream", str(plan_path), "--dry-run", "--format", "{seq} {speed}")
    assert result.exit_code == 2 and result.stdout == ""
    assert result.stderr.startswith("contiplan: error: --format = '{seq} {speed}': unknown")


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--port", "/dev/no-such-controller"], "--port = '/dev/no-such-controller': cannot be "
                                                "opened (No such file or directory)"),
        ([], "--port = None: is required"),
        (["--dry-run", "--rate", "-5"], "--rate = -5.0: must be"),
        (["--dry-run", "--timeout", "0"], "--timeout = 0.0: must be"),
        (["--port", "/dev/null", "--baud", "0"], "--baud = 0: must be"),
    ],
)  # fmt: skip
def test_bad_stream_arguments_exit_2(plan_path, args, message):
    result = invoke("stream", str(plan_path), *args)
    assert result.exit_code == 2, result.output
    assert result.stderr.startswith(f"contiplan: error: {message}")
    assert len(result.stderr.splitlines()) == 1 and "Traceback" not in result.output
    assert result.stdout == ""


# --------------------------------------------------------------------------------------------
# The simulated controller
# --------------------------------------------------------------------------------------------


def test_ideal_drives_lag_exactly_one_tick(commands):
    lines = command_lines(commands.t, commands.changes)
    hello = greeting(commands.n_cables, commands.rate_hz, len(lines))
    with pty_pair() as (controller_end, device):
        sim = SimThread(controller_end, actuator=ActuatorModel(time_constant_s=0.0))
        host = serial.Serial(device, timeout=0, write_timeout=1.0)
        Streamer(LineChannel(host), 0.5, realtime=False).run(hello, lines, commands.t)
        host.close()
        report = sim.join()
    # zero-order hold, no lag: the drive is at the previous command when the next arrives
    sent = np.array([[float(v) for v in line.split()[3:]] for line in lines])
    step = np.abs(np.diff(sent, axis=0))
    np.testing.assert_allclose(report.max_error_mm, step.max(axis=0), rtol=1e-9, atol=1e-12)
    rms = np.sqrt((step**2).sum(axis=0) / len(sent))
    np.testing.assert_allclose(report.rms_error_mm, rms, rtol=1e-9, atol=1e-12)


def test_first_order_lag_and_rate_limit():
    lag = ActuatorModel(time_constant_s=0.1)
    x = np.zeros(2)
    u = np.array([1.0, -2.0])
    for _ in range(50):
        x = lag.advance(x, u, 0.002)
    np.testing.assert_allclose(x, u * (1 - np.exp(-1.0)), rtol=1e-12)  # 0.1 s = one tau
    limited = ActuatorModel(time_constant_s=0.0, max_speed_mm_s=5.0)
    np.testing.assert_allclose(limited.advance(np.zeros(2), u, 0.1), [0.5, -0.5])
    with pytest.raises(ValueError, match="time_constant_s"):
        ActuatorModel(time_constant_s=-1.0)


def test_controller_refuses_commands_out_of_order():
    with pty_pair() as (controller_end, device):
        sim = SimThread(controller_end)
        host = LineChannel(serial.Serial(device, timeout=0, write_timeout=1.0))
        host.send("HELLO contiplan 1 CABLES 2 RATE 10")
        assert host.receive(5.0) == "READY CABLES 2"
        host.send("CMD 0 0.0 1.0 2.0")
        assert host.receive(5.0) == "ACK 0"
        host.send("CMD 2 0.1 1.0 2.0")
        assert host.receive(5.0) == "ERR 2 command 2 out of order (expected 1)"
        report = sim.join()
        host.close()
    assert report.status == "protocol error" and report.sequence == [0]


def test_controller_sim_command_with_a_pty(plan_path):
    sim = subprocess.Popen(
        [sys.executable, "-m", "contiplan", "controller-sim", "--pty", "--json",
         "--start-timeout", "60", "--time-constant", "0.01"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        line = sim.stderr.readline()
        assert line.startswith("controller-sim: listening on /dev/"), line
        device = line.rsplit(" ", 1)[1].strip()
        result = invoke("stream", str(plan_path), "--port", device, "--rate", "25",
                        "--no-realtime", "--timeout", "2")  # fmt: skip
        out, err = sim.communicate(timeout=60)
    finally:
        sim.kill()
    assert result.exit_code == 0, result.output
    assert sim.returncode == 0, err
    report = json.loads(out)
    assert report["status"] == "completed" and report["in_order"] is True
    count = len(commands_from_plan(plan_path, 25.0).t)
    assert report["commands"] == report["acknowledged"] == count
    assert len(report["max_error_mm"]) == 8 and 0 < report["max_error_overall_mm"] < 1.0
    assert report["actuator"]["time_constant_s"] == 0.01


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ([], "give either --port DEVICE or --pty"),
        (["--pty", "--port", "/dev/null"], "give either"),
        (["--port", "/dev/no-such-port"], "--port = '/dev/no-such-port': cannot be opened"),
        (["--pty", "--time-constant", "-1"], "--time-constant = -1.0"),
        (["--pty", "--error-at", "-2"], "--error-at = -2: must be a whole number >= 0"),
    ],
)
def test_bad_controller_sim_arguments_exit_2(args, message):
    result = invoke("controller-sim", *args)
    assert result.exit_code == 2, result.output
    assert message in result.stderr and "Traceback" not in result.output


def test_the_controller_takes_the_cables_per_segment_from_the_greeting():
    """A 3-cable robot's stream says PER_SEGMENT 3: the report numbers its cables by segment;
    a count that does not divide CABLES is a protocol error."""
    with pty_pair() as (controller_end, device):
        sim = SimThread(controller_end)
        host = LineChannel(serial.Serial(device, timeout=0, write_timeout=1.0))
        host.send("HELLO contiplan 1 CABLES 6 RATE 10 PER_SEGMENT 3")
        assert host.receive(5.0) == "READY CABLES 6"
        host.send("CMD 0 0.0 1 2 3 4 5 6")
        assert host.receive(5.0) == "ACK 0"
        host.send("END")
        report = sim.join()
        host.close()
    assert report.cables_per_segment == 3
    from contiplan.cli.control import _report_text

    rows = [line.split()[0] for line in _report_text(report, "pty").splitlines()[3:9]]
    assert rows == ["1.1", "1.2", "1.3", "2.1", "2.2", "2.3"]
    with pty_pair() as (controller_end, device):
        sim = SimThread(controller_end)
        host = LineChannel(serial.Serial(device, timeout=0, write_timeout=1.0))
        host.send("HELLO contiplan 1 CABLES 6 RATE 10 PER_SEGMENT 4")
        reply = host.receive(5.0)
        report = sim.join()
        host.close()
    assert reply is not None and "PER_SEGMENT" in reply
    assert report.status == "protocol error"
