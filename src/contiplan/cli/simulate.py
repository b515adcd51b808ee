"""``contiplan simulate``: execute a saved plan on the simulated robot (MuJoCo, extra ``sim``).

The paper's experiment (§4.2, Figs. 16-17) in physics: the plan's cable-length commands,
at the control rate, drive a MuJoCo model of the robot (:mod:`contiplan.sim`); the executed
tip is compared with the planned one and every contact with an obstacle is counted.

Exit statuses: 0 the simulation ran (contacts or not: they are a result); 1 the integration
became unstable (the JSON is still printed); 2 bad input, or ``mujoco`` not installed
(``contiplan: error: simulate needs the optional 'mujoco' package: ...``).

This module imports neither ``mujoco`` nor matplotlib at import time: ``contiplan --help``
lists the command without them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from contiplan.cli.common import (
    cable_limit_options,
    cable_limits,
    echo_json,
    force_option,
    key_values,
    physics_option,
    recording_option,
)
from contiplan.io import outputs as files
from contiplan.validate import positive

#: Exit status when the integration blew up.
EXIT_DIVERGED = 1


@click.command(name="simulate")
@click.argument("plan_file", metavar="PLAN_JSON | SCENARIO",
                type=click.Path(dir_okay=False, path_type=Path))  # fmt: skip
@click.option("--commands", "commands_file", default=None, metavar="FILE.csv",
              type=click.Path(dir_okay=False, path_type=Path),
              help="Run the cable commands of FILE.csv (the export convention, e.g. "
                   "`contiplan excite`'s) on SCENARIO's robot instead of a plan, and "
                   "report the tip at the file's times (against its measured tip).")  # fmt: skip
@recording_option
@click.option("--gravity/--no-gravity", default=None,
              help="Gravity on or off (default: the plan scenario's [physics] table, "
                   "else on, along -z).")  # fmt: skip
@click.option("--rate", type=float, default=None, metavar="HZ",
              help="Control rate of the cable commands [Hz] (default 100).")  # fmt: skip
@cable_limit_options
@physics_option
@click.option("--compensate/--no-compensate", default=False,
              help="Correct the cable commands for the robot's sag under gravity with the "
                   "physics model first (docs/compensation.md).")  # fmt: skip
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Folder for simulate.json and the figures (written atomically).")  # fmt: skip
@click.option("--json", "as_json", is_flag=True,
              help="Print one JSON object with the tip series (docs/commands.md).")  # fmt: skip
@force_option
def simulate(
    plan_file: Path,
    commands_file: Path | None,
    recording: Path | None,
    gravity: bool | None,
    rate: float | None,
    max_cable_speed: float | None,
    max_cable_accel: float | None,
    physics: tuple[str, ...],
    compensate: bool,
    out: Path | None,
    as_json: bool,
    force: bool,
) -> None:
    """Execute PLAN_JSON (saved by `contiplan plan --json`) on the simulated robot.

    The cable commands of the plan drive a MuJoCo model of the robot (spacer disks on
    universal joints, an elastic backbone, position-controlled cables through the disks'
    holes; on an insertion stage, a slide driven to the plan's s) among the scenario's
    obstacles. Reported: the tip's error against the plan per axis, its maximum and its
    ratio to the robot's length (the paper's Figs. 16-17), the contacts with obstacles and
    the real-time factor (and the stage's error, on a stage).

    With --commands FILE.csv, the argument is a SCENARIO (file or built-in name) and the
    file's commands are run instead, at the file's rate: the replay to compare the model
    with a recording (docs/calibration.md); --recording MAP.toml reads a recording in a
    lab's own columns.

    Exit status 0 when the simulation ran (contacts are a result, not an error), 1 when
    it became unstable, 2 for bad input or when the optional mujoco is not installed.
    """
    from contiplan.io.records import read_plan
    from contiplan.sim.mujoco_import import require_mujoco

    require_mujoco()  # the one-line install hint before any work
    if commands_file is not None:
        _replay(str(plan_file), commands_file, recording, gravity, rate, physics, compensate,
                out, as_json, max_cable_speed, max_cable_accel)  # fmt: skip
        return
    if recording is not None:
        from contiplan.errors import InputError

        raise InputError("--recording", str(recording), "applies to --commands FILE.csv")
    if rate is not None:
        positive("--rate", rate, "Hz")
    limits = cable_limits(max_cable_speed, max_cable_accel)
    scenario, record, trajectory = read_plan(plan_file)
    from contiplan.sim import simulate_trajectory
    from contiplan.sim.report import result_record, write_simulation_report

    if out is not None:
        files.check_folder(out, "--out", force)  # before the simulation, not after
    overrides = key_values("--physics", physics)
    result = simulate_trajectory(scenario, trajectory, gravity, rate, overrides, limits,
                                 compensate)  # fmt: skip
    extra = {"plan": str(plan_file), "plan_status": record.get("status"),
             "scenario": scenario.name}  # fmt: skip
    folder = None if out is None else write_simulation_report(result, out, extra, force)
    if as_json:
        echo_json({**result_record(result, "tip"), **extra,
                   "out": None if folder is None else str(folder)})  # fmt: skip
    else:
        _print(result.summary(), extra, folder)
    if record.get("status") != "reached":
        click.echo(f"contiplan: warning: the plan did not reach its goal "
                   f"({record.get('reason') or 'no reason given'})", err=True)  # fmt: skip
    if result.status != "completed":
        raise SystemExit(EXIT_DIVERGED)


def _replay(
    scenario_name: str,
    commands_file: Path,
    recording: Path | None,
    gravity: bool | None,
    rate: float | None,
    physics: tuple[str, ...],
    compensate: bool,
    out: Path | None,
    as_json: bool,
    max_cable_speed: float | None,
    max_cable_accel: float | None,
) -> None:
    """``simulate --commands``: the file's commands on the scenario's robot."""
    from contiplan.errors import InputError
    from contiplan.io.scenario_files import load_scenario
    from contiplan.sim.calibration.recording_map import read_map
    from contiplan.sim.calibration.replay import replay, replay_record

    for flag, given in (("--compensate", compensate), ("--out", out is not None),
                        ("--rate", rate is not None), ("--max-cable-speed", max_cable_speed),
                        ("--max-cable-accel", max_cable_accel)):  # fmt: skip
        if given:
            raise InputError(flag, "with --commands",
                             "applies to a plan; the file's commands run as they are")  # fmt: skip
    scenario = load_scenario(scenario_name)
    mapping = None if recording is None else read_map(recording)
    done = replay(scenario, commands_file, gravity, key_values("--physics", physics), mapping)
    for note in done.notes:
        click.echo(f"contiplan: warning: {note}", err=True)
    record = {**replay_record(scenario, done), "commands": str(commands_file),
              "scenario": scenario.name}  # fmt: skip
    if as_json:
        echo_json(record)
    else:
        summary = done.result.summary()
        text = [f"{scenario.name}: {summary['status']} - {len(done.t)} commands of "
                f"{commands_file} run on the physics model (gravity "
                f"{'on' if any(summary['gravity_mm_s2']) else 'off'})",
                f"  tip vs the commands' configuration: max {summary['max_error_mm']:.3f} mm",
                f"  contacts          {summary['contacts']}"]  # fmt: skip
        if "measured" in record:
            m = record["measured"]
            text.append(f"  tip vs the file's measured tip: RMS {m['rms_error_mm']:.3f} mm, "
                        f"max {m['max_error_mm']:.3f} mm ({m['samples']} samples); mean "
                        f"offset removed {m['rms_aligned_mm']:.3f} mm")  # fmt: skip
            text.append(f"  the model at rest vs the measured tip: RMS "
                        f"{m['quasi_static_rms_error_mm']:.3f} mm, mean offset removed "
                        f"{m['quasi_static_rms_aligned_mm']:.3f} mm")  # fmt: skip
        click.echo("\n".join(text))
    if done.result.status != "completed":
        raise SystemExit(EXIT_DIVERGED)


def _print(summary: dict[str, Any], extra: dict[str, Any], folder: Path | None) -> None:
    axis = ", ".join(
        f"{a} {v:.2f}" for a, v in zip("xyz", summary["max_axis_error_mm"], strict=True)
    )
    low, high = summary["axis_error_range_mm"]
    spread = ", ".join(
        f"{a} [{lo:+.2f}, {hi:+.2f}]" for a, lo, hi in zip("xyz", low, high, strict=True)
    )
    gravity = "on" if any(summary["gravity_mm_s2"]) else "off"
    contacts = summary["contacts"]
    lines = [
        f"{extra['scenario']}: {summary['status']}"
        + (f" - {summary['reason']}" if summary["reason"] else "")
        + f" (gravity {gravity}; cable commands at {summary['command_rate_hz']:g} Hz as "
        f"`contiplan export` makes them{', compensated' if summary['compensated'] else ''}, "
        "plan time x "
        f"{summary['time_scale']:.4g})",
        f"  max tip error     {summary['max_error_mm']:.3f} mm at t = "
        f"{summary['max_error_time_s']:.2f} s; relative {100 * summary['relative_error']:.2f} % "
        f"of {summary['robot_length_mm']:g} mm",
        f"  per axis (max)    {axis} mm",
        f"  per axis (range)  {spread} mm",
        f"  start / final     {summary['start_error_mm']:.3f} mm / "
        f"{summary['final_error_mm']:.3f} mm",
        f"  contacts          {contacts} " + _contact_note(summary),
        f"  clearance         planned {_mm(summary['planned_min_clearance_mm'])}, executed "
        f"{_mm(summary['executed_min_clearance_mm'])} (disk centres); body tube "
        f"planned {_mm(summary['planned_min_body_clearance_mm'])}, executed "
        f"{_mm(summary['executed_min_body_clearance_mm'])}",
        f"  cable tension     {summary['min_tension_n']:.1f} .. {summary['max_tension_n']:.1f} N",
        f"  speed             {summary['sim_time_s']:.2f} s simulated in "
        f"{summary['wall_time_s']:.2f} s: real-time factor {summary['real_time_factor']:.1f}",
    ]
    if "stage_max_error_mm" in summary:  # a robot on an insertion stage
        lines.append(
            f"  insertion stage   final s {summary['final_insertion_mm']:.3f} mm (commanded "
            f"{summary['planned_final_insertion_mm']:.3f} mm); max error "
            f"{summary['stage_max_error_mm']:.3f} mm"
        )
    if folder is not None:
        lines.append(f"  saved             {folder}")
    click.echo("\n".join(lines))


def _contact_note(summary: dict[str, Any]) -> str:
    if summary["contacts"] == 0:
        return "(none: the planned clearance survived)"
    return f"({summary['contact_time_s']:.2f} s in contact)"


def _mm(value: float | None) -> str:
    return "n/a" if value is None or value == float("inf") else f"{value:.2f} mm"
