"""Export a plan's cable commands and stream them to the simulated controller.

    python3 examples/export_and_stream.py [OUT_DIR]

Plans paper-single, writes the commands at 50 Hz (cable speed limited to 5 mm/s) as CSV to
OUT_DIR/commands.csv, then streams them over a pseudo-terminal, as to a serial port, to
contiplan's simulated controller (first-order cable drives) with the line protocol of
docs/protocol.md, and prints how closely the drives followed.
"""

from __future__ import annotations

import os
import sys
import threading
import tty
from pathlib import Path

import serial

from contiplan import load_scenario
from contiplan.control.command_files import render
from contiplan.control.commands import CableLimits, command_trajectory
from contiplan.control.stream import (
    ActuatorModel,
    LineChannel,
    SimulatedController,
    Streamer,
    command_lines,
    greeting,
)
from contiplan.io.outputs import write_text
from contiplan.pipeline import plan_scenario

RATE = 50.0  # [Hz]


def main(out: str) -> None:
    scenario = load_scenario("paper-single")
    outcome = plan_scenario(scenario, seed=0)
    commands = command_trajectory(scenario.robot, outcome.trajectory, RATE,
                                  CableLimits(max_speed=5.0), scenario.name)  # fmt: skip
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    path = write_text(folder / "commands.csv", render(commands, "csv"))
    print(f"wrote {len(commands.t)} commands ({commands.duration:.1f} s) to {path}")

    # the controller on one end of a raw pty, the host on the device of the other end
    controller_fd, device_fd = os.openpty()
    tty.setraw(device_fd)
    controller = SimulatedController(os.fdopen(controller_fd, "r+b", buffering=0),
                                     ActuatorModel(time_constant_s=0.02, max_speed_mm_s=20.0),
                                     start_timeout=10.0)  # fmt: skip
    served: dict = {}
    thread = threading.Thread(target=lambda: served.update(report=controller.serve()))
    thread.start()
    port = serial.serial_for_url(os.ttyname(device_fd), timeout=0)
    channel = LineChannel(port)
    try:
        lines = command_lines(commands.t, commands.changes)
        hello = greeting(commands.n_cables, RATE, len(lines))
        stream = Streamer(channel, timeout=2.0, realtime=False)
        result = stream.run(hello, lines, commands.t.tolist())
    finally:
        thread.join(timeout=30)
        channel.close()
        os.close(device_fd)
    report = served["report"]
    print(f"stream: {result.status}, {result.acknowledged} of {result.total} commands "
          f"acknowledged")  # fmt: skip
    print(f"controller: {report.status}, max tracking error "
          f"{max(report.max_error_mm):.3f} mm over {report.commands} commands")  # fmt: skip
    if str(result.status) != "completed":
        raise SystemExit(1)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "stream-example")
