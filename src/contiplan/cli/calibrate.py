"""``contiplan excite`` and ``contiplan calibrate``: fit the model to the robot you have.

``excite`` writes a certified, slow, workspace-covering motion's cable commands for the user
to run on the robot while a tracker records the tip (:mod:`contiplan.sim.calibration.excitation`);
``calibrate`` fits the scenario's geometry and physics to such recordings and writes the
calibrated scenario (:mod:`contiplan.sim.calibration`). See docs/calibration.md.

Exit statuses: 0 success; 2 bad input (a measurement file that is not what it claims, too
few samples, an option out of range, an output contiplan did not write), nothing written.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from contiplan.cli.common import (
    SCENARIO,
    cable_limit_options,
    cable_limits,
    echo_json,
    force_option,
    recording_option,
    step_bar,
)
from contiplan.errors import InputError
from contiplan.io import outputs as files
from contiplan.io.scenario import Scenario
from contiplan.validate import positive

if TYPE_CHECKING:
    from contiplan.sim.calibration.fit import CalibrationResult
    from contiplan.sim.calibration.measurements import Recording

#: ``calibrate --model arc``'s time limit [s] when none is given.
DEFAULT_TIME_LIMIT_S = 240.0
#: The scenario file's header line (its signature lets contiplan replace it later).
HEADER = "# contiplan scenario, calibrated by contiplan calibrate from {files}\n"


@click.command(name="excite")
@click.argument("scenario", type=SCENARIO)
@click.option("--duration", type=float, default=60.0, show_default=True, metavar="S",
              help="How long the motion lasts [s] (cable limits may make it longer).")  # fmt: skip
@click.option("--rate", type=float, default=100.0, show_default=True, metavar="HZ",
              help="Control rate of the commands [Hz].")  # fmt: skip
@cable_limit_options
@click.option("--margin", type=float, default=None, metavar="MM",
              help="Clearance kept from the obstacles beyond the scenario's margin [mm] "
                   "(default 10: an uncalibrated robot can be that far off).")  # fmt: skip
@click.option("--out", default=None, metavar="FILE",
              help="Write the commands (CSV) to FILE, atomically, instead of stdout.")  # fmt: skip
@click.option("--json", "as_json", is_flag=True,
              help="With --out: print a JSON summary of the motion.")  # fmt: skip
@force_option
def excite(
    scenario: Scenario,
    duration: float,
    rate: float,
    max_cable_speed: float | None,
    max_cable_accel: float | None,
    margin: float | None,
    out: str | None,
    as_json: bool,
    force: bool,
) -> None:
    """Write a slow excitation motion's cable commands for SCENARIO's robot.

    Every segment bends by small and large angles in every direction, in many
    combinations, starting and ending at the scenario's start. The motion is certified
    collision-free like any plan (clearing the obstacles by the margin), and its commands
    are those `contiplan export` would write (CSV: t_s, dl_<i>_<j>_mm, len_*, beta/gamma).
    Run them on the robot while recording the tip, add the measured tip as columns
    tip_x_mm, tip_y_mm, tip_z_mm, and give the file to `contiplan calibrate`.
    """
    from contiplan.control.command_files import to_csv
    from contiplan.sim.calibration.excitation import MARGIN_MM, excitation

    positive("--duration", duration, "s")
    positive("--rate", rate, "Hz")
    limits = cable_limits(max_cable_speed, max_cable_accel)
    if out is not None:
        files.check_file(out, "--out", force)
    made = excitation(scenario, duration, rate, limits, MARGIN_MM if margin is None else margin)
    text = to_csv(made.commands)
    if out is None:
        click.echo(text, nl=False)
        return
    target = files.write_text(out, text, "--out", force)
    summary = {
        "out": str(target),
        "scenario": scenario.name,
        "duration_s": made.commands.duration,
        "rate_hz": made.commands.rate_hz,
        "commands": len(made.commands.t),
        "margin_mm": made.margin_mm,
        "min_clearance_mm": made.min_clearance_mm,
        "waypoints": len(made.waypoints),
        "pulled_in_waypoints": made.shrunk,
        "peak_cable_speed_mm_s": made.commands.peak_speed,
        "peak_cable_accel_mm_s2": made.commands.peak_accel,
    }
    if as_json:
        echo_json(summary)
        return
    click.echo(
        f"{scenario.name}: excitation of {summary['duration_s']:.1f} s, "
        f"{summary['commands']} commands at {rate:g} Hz, certified clear of the obstacles by "
        f"{made.margin_mm:g} mm (lowest clearance {made.min_clearance_mm:.1f} mm); "
        f"written to {target}"
    )


@click.command(name="calibrate")
@click.argument("scenario", type=SCENARIO)
@click.argument("measurements", nargs=-1, required=True, metavar="MEASUREMENTS.csv...",
                type=click.Path(dir_okay=False, path_type=Path))  # fmt: skip
@click.option("--fit", "groups", default="geometry,physics", show_default=True,
              metavar="GROUPS",
              help="What to fit: geometry (lengths, hole radii and turns, the base's pose "
                   "in the tracker's frame), physics (stiffnesses, slack), or both.")  # fmt: skip
@recording_option
@click.option("--validate", "held_out", multiple=True, metavar="HELD_OUT.csv",
              type=click.Path(dir_okay=False, path_type=Path),
              help="Predict this file (repeat for more) instead of a tenth of the fitted "
                   "ones; every sample of MEASUREMENTS is then fitted.")  # fmt: skip
@click.option("--model", type=click.Choice(["chain", "arc"]), default="chain",
              show_default=True,
              help="chain: the physics model of disks on joints (--fit chooses its groups); "
                   "arc: constant-curvature segments bent by their cables, with friction "
                   "(fast; for a real robot's recording).")  # fmt: skip
@click.option("--skip-tips", "skip", default=None, metavar="COLUMN=REGEX",
              help="--model arc: rows whose COLUMN matches REGEX are replayed but their "
                   "tips not fitted (e.g. pattern_label=_tendon[0-9]+_).")  # fmt: skip
@click.option("--time-limit", type=float, default=None, metavar="S",
              help="--model arc: the fit stops after S seconds (then: exit 1, not "
                   "converged; default 240).")  # fmt: skip
@click.option("--tracker-noise", type=float, default=None, metavar="MM",
              help="--model arc: the tracker's noise [mm] for the calibrated margin "
                   "(default: bounded from the held-out residuals).")  # fmt: skip
@click.option("--out", default=None, metavar="CALIBRATED.toml",
              help="Write the calibrated scenario (.toml or .json), atomically.")  # fmt: skip
@click.option("--json", "as_json", is_flag=True,
              help="Print one JSON object: errors before and after, every parameter.")  # fmt: skip
@force_option
def calibrate(
    scenario: Scenario,
    measurements: tuple[Path, ...],
    groups: str,
    recording: Path | None,
    held_out: tuple[Path, ...],
    model: str,
    skip: str | None,
    time_limit: float | None,
    tracker_noise: float | None,
    out: str | None,
    as_json: bool,
    force: bool,
) -> None:
    """Fit SCENARIO's robot to MEASUREMENTS (cable commands and measured tips).

    Each file is a CSV with t_s, dl_<i>_<j>_mm for every cable (as sent), insertion_mm on
    a stage, and the measured tip tip_x_mm, tip_y_mm, tip_z_mm (empty where not measured),
    as `contiplan excite` writes it with the tip added. The physics model's quasi-static
    tip for the same commands is fitted by robust least squares; a tenth of the samples
    is kept out and only predicted. Reported: the tip errors before and after, on the
    fitted part and on the held-out part, every parameter with its standard error and the
    parameter it is most correlated with, and a warning for every one the measurements
    cannot identify (those stay near the file's value, moved only as far as the
    measurements ask). --out writes the calibrated scenario.

    --recording MAP.toml reads files in other columns (a lab's own: which column is which
    cable, its sign and unit, the time and tip columns); --validate HELD_OUT.csv predicts
    held-out files instead of a tenth of the fitted ones.

    --model arc fits the real-robot model instead (docs/calibration.md): every sample of
    MEASUREMENTS is fitted (but the --skip-tips rows), --validate files are predicted, and
    the calibrated scenario keeps it in [calibration.arc] with the held-out error's 99th
    percentile (for `[safety] margin = "calibrated"`). Exit 1 when its fit does not
    converge (nothing written).
    """
    from contiplan.sim.calibration.parameters import GROUPS
    from contiplan.sim.calibration.recording_map import load_recording, read_map
    from contiplan.sim.calibration.results import calibrated_scenario, calibration_record

    chosen = [g.strip() for g in groups.split(",") if g.strip()]
    for group in chosen:
        if group not in GROUPS:
            raise InputError("--fit", groups, f"must be one or more of {', '.join(GROUPS)}")
    if out is not None:
        suffix = Path(out).suffix.lower()
        if suffix not in (".toml", ".json"):
            raise InputError("--out", out, "must end in .toml or .json")
        files.check_file(out, "--out", force)
    mapping = None if recording is None else read_map(recording)
    recordings = [load_recording(path, scenario.robot, True, mapping) for path in measurements]
    checks = [load_recording(path, scenario.robot, True, mapping) for path in held_out]
    if model == "arc":
        limit = DEFAULT_TIME_LIMIT_S if time_limit is None else time_limit
        _calibrate_arc(scenario, measurements, recordings, checks, skip, limit,
                       tracker_noise, out, as_json, force, recording, held_out)  # fmt: skip
        return
    for flag, given in (
        ("--skip-tips", skip is not None),
        ("--tracker-noise", tracker_noise is not None),
        ("--time-limit", time_limit is not None),
    ):
        if given:
            raise InputError(flag, "with --model chain", "applies to --model arc")
    result = _fit_showing_progress(scenario, recordings, chosen, checks)
    calibrated, notes = calibrated_scenario(scenario, result)
    target = None
    if out is not None:
        target = files.write_text(out, _scenario_text(calibrated, measurements, out), "--out",
                                  force)  # fmt: skip
    record = {**calibration_record(result), "scenario": scenario.name,
              "files": [str(p) for p in measurements],
              "validation_files": [str(p) for p in held_out],
              "recording_map": None if recording is None else str(recording), "notes": notes,
              "out": None if target is None else str(target)}  # fmt: skip
    if as_json:
        echo_json(record)
    else:
        _print(record)
    read_notes = [n for r in [*recordings, *checks] for n in r.notes]
    for line in [*read_notes, *result.warnings, *notes]:
        click.echo(f"contiplan: warning: {line}", err=True)


def _calibrate_arc(
    scenario: Scenario,
    measurements: tuple[Path, ...],
    recordings: list[Recording],
    checks: list[Recording],
    skip: str | None,
    time_limit: float,
    tracker_noise: float | None,
    out: str | None,
    as_json: bool,
    force: bool,
    recording: Path | None,
    held_out: tuple[Path, ...],
) -> None:
    """``calibrate --model arc`` (:mod:`contiplan.cli.calibrate_arc`)."""
    from contiplan.cli.calibrate_arc import finish, run_arc, skip_rows, without_tips

    positive("--time-limit", time_limit, "s")
    if tracker_noise is not None and not tracker_noise >= 0:
        raise InputError("--tracker-noise", tracker_noise, "must be >= 0 [mm]")
    fitted = [without_tips(r, skip_rows(p, skip))
              for r, p in zip(recordings, measurements, strict=True)]  # fmt: skip
    calibrated, record = run_arc(scenario, fitted, checks, time_limit, tracker_noise)
    record.update({"scenario": scenario.name, "files": [str(p) for p in measurements],
                   "validation_files": [str(p) for p in held_out], "skip_tips": skip,
                   "recording_map": None if recording is None else str(recording)})  # fmt: skip
    text = None if out is None else _scenario_text(calibrated, measurements, out)
    finish(record, text, out, force, as_json)


def _scenario_text(scenario: Scenario, sources: tuple[Path, ...], out: str) -> str:
    """The calibrated scenario as TOML (a header naming the measurements) or JSON (one line
    whose first key names contiplan, so that it can be replaced later)."""
    from contiplan.io.scenario_files import scenario_to_dict
    from contiplan.io.toml_writer import to_toml

    data = scenario_to_dict(scenario)
    if Path(out).suffix.lower() == ".json":
        return json.dumps({"generator": "contiplan calibrate", **data}, allow_nan=False) + "\n"
    return HEADER.format(files=", ".join(p.name for p in sources)) + to_toml(data)


def _print(record: dict[str, Any]) -> None:
    fit, check = record["fit"], record["validation"]
    held = f" of {', '.join(record['validation_files'])}" if record["validation_files"] else ""
    lines = [
        f"{record['scenario']}: calibrated from {', '.join(record['files'])}",
        f"  tip error, fitted part   RMS {fit['rms_before_mm']:.3f} -> {fit['rms_after_mm']:.3f} "
        f"mm, max {fit['max_before_mm']:.3f} -> {fit['max_after_mm']:.3f} mm "
        f"({fit['samples']} samples)",
        f"  tip error, held out      RMS {check['rms_before_mm']:.3f} -> "
        f"{check['rms_after_mm']:.3f} mm, max {check['max_before_mm']:.3f} -> "
        f"{check['max_after_mm']:.3f} mm ({check['samples']} samples{held})",
        f"  mean offset removed      RMS {fit['rms_aligned_after_mm']:.3f} mm fitted, "
        f"{check['rms_aligned_after_mm']:.3f} mm held out",
        f"  residual spread          {record['noise_mm']:.3f} mm per coordinate",
        "  parameter                              before          after   std error",
    ]
    for name, p in record["parameters"].items():
        kept = "kept" if p["value"] == p["before"] else "moved little"
        mark = "" if p["identifiable"] else f"  (not identifiable: {kept})"
        lines.append(f"  {name:36s} {p['before']:12.6g} {p['value']:14.6g} {p['std']:11.3g} "
                     f"{p['unit']}{mark}")  # fmt: skip
    if record["out"]:
        lines.append(f"  saved                    {record['out']}")
    click.echo("\n".join(lines))


def _fit_showing_progress(
    scenario: Scenario,
    recordings: Sequence[Recording],
    groups: Sequence[str],
    held_out: Sequence[Recording] = (),
) -> CalibrationResult:
    """:func:`contiplan.sim.calibration.fit.calibrate` with a progress bar on stderr when it
    is a terminal (a calibration takes minutes)."""
    from rich.console import Console

    from contiplan.sim.calibration.fit import calibrate, calibration_steps

    if not Console(stderr=True).is_terminal:  # a log gets the result, not a bar's redraws
        return calibrate(scenario, recordings, groups, held_out=held_out)
    with step_bar(calibration_steps(scenario, groups), 56, transient=True) as step:
        return calibrate(scenario, recordings, groups, step, held_out)
