"""``contiplan wiring``: which column of a lab's recording drives which cable, from single pulls.

Reads a pull recording (one cable at a time pulled and released, the tip tracked) through
a partial recording map (its time, tip, units and ignored columns; ``[cables]`` may be
empty) and identifies every other column's segment, cable and sign, and the holes' angles
(:mod:`contiplan.sim.calibration.wiring`); ``--out`` writes the complete map for
``calibrate --recording`` and ``simulate --recording``. See docs/calibration.md.

Exit statuses: 0 identified; 1 the recording cannot tell (the JSON says which column and
why; nothing written); 2 bad input (a map that does not fit the file, a column count that
is not the robot's cables, a given ``[cables]`` entry the recording contradicts).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click
import numpy as np

from contiplan.cli.common import SCENARIO, echo_json, force_option
from contiplan.errors import InputError
from contiplan.io import outputs as files
from contiplan.io.scenario import Scenario

if TYPE_CHECKING:
    from contiplan.sim.calibration.recording_map import RecordingMap
    from contiplan.sim.calibration.wiring import Wiring

#: Exit status when the recording cannot tell the wiring.
EXIT_UNCLEAR = 1


@click.command(name="wiring")
@click.argument("scenario", type=SCENARIO)
@click.argument("pulls", metavar="PULLS.csv", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--recording", required=True, metavar="PARTIAL.toml",
              type=click.Path(dir_okay=False, path_type=Path),
              help="The recording map's time, tip, units and ignored columns; its [cables] "
                   "may be empty (entries given are checked against the recording).")  # fmt: skip
@click.option("--out", default=None, metavar="MAP.toml",
              help="Write the complete recording map, atomically.")  # fmt: skip
@click.option(
    "--json",
    "as_json",
    is_flag=True,
    help="Print one JSON object: cables, confidence, hole angles, each pull.",
)
@force_option
def wiring(
    scenario: Scenario,
    pulls: Path,
    recording: Path,
    out: str | None,
    as_json: bool,
    force: bool,
) -> None:
    """Identify which column of PULLS.csv drives which cable of SCENARIO's robot.

    PULLS.csv is a recording in which one cable at a time is pulled and released (the
    others still) while a tracker records the tip. From the motion alone: a column's
    pull bends the robot towards its cable's hole (the direction of the tip's deflection
    gives the hole's angle), a proximal segment's cable moves the tip more per mm than a
    distal one's, and a pull lowers the tip (its sign). The columns are matched to the
    robot's cables by those, each with a confidence (0..1).

    Exit status 0 when every column is told, 1 when the recording cannot tell (a column
    that never moves alone, moves the tip too little, or fits another cable about as
    well), 2 for bad input.
    """
    from contiplan.sim.calibration.recording_map import map_toml, read_map
    from contiplan.sim.calibration.wiring import Unclear, identify

    partial = read_map(recording)
    if out is not None:
        files.check_file(out, "--out", force)
    columns, tips = _pull_table(scenario, pulls, partial)
    try:
        found = identify(scenario, columns, tips)
    except Unclear as exc:
        record = {**_record(scenario, pulls, exc.partial), "status": "unclear",
                  "column": exc.column, "reason": str(exc), "out": None}  # fmt: skip
        _report(record, as_json)
        click.echo(f"contiplan: wiring: {pulls}: {exc}", err=True)
        raise SystemExit(EXIT_UNCLEAR) from None
    _check_given(partial, found)
    complete = dataclasses.replace(partial, path="", cables=found.cables)
    target = None
    if out is not None:
        note = (
            f"identified by contiplan wiring from {pulls.name} for {scenario.name}\n"
            "hole angles [deg] per segment: "
            + "; ".join(", ".join(f"{a:g}" for a in s) for s in found.hole_angles_deg)
        )
        target = files.write_text(out, map_toml(complete, note), "--out", force)
    record = {**_record(scenario, pulls, found), "status": "identified", "column": None,
              "reason": None, "out": None if target is None else str(target)}  # fmt: skip
    _report(record, as_json)


def _pull_table(
    scenario: Scenario, path: Path, partial: RecordingMap
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The command columns [mm] (every column the map does not name as time, tip,
    insertion or ignored) and the measured tips [mm] of the pull recording."""
    from contiplan.sim.calibration.measurements import column, read_table
    from contiplan.sim.calibration.recording_map import UNITS

    label, header, rows, numbers = read_table(path)
    if partial.tip is None:
        raise InputError(partial.field("tip"), None, "missing (the measured tip's three columns)")
    fixed = [partial.time, *partial.tip, *partial.ignore]
    fixed += [partial.insertion] if partial.insertion else []
    for name in [*fixed, *partial.cables]:
        if name not in header:
            raise InputError(f"{label}: column {name}", None,
                             f"missing: the map {partial.path} names it (the file has "
                             f"{', '.join(header)})")  # fmt: skip
    index = {name: i for i, name in enumerate(header)}
    commands = [name for name in header if name not in fixed]
    if len(commands) != scenario.robot.n_cables:
        raise InputError(f"{label}: command columns", ", ".join(commands),
                         f"{len(commands)} columns for a robot of {scenario.robot.n_cables} "
                         "cables: list the columns that are not commands in the map's "
                         "ignore")  # fmt: skip
    scale = UNITS[partial.command_unit]
    columns = {name: scale * column(label, name, index[name], rows, numbers, True)
               for name in commands}  # fmt: skip
    tips = np.column_stack([column(label, name, index[name], rows, numbers, False)
                            for name in partial.tip]) * UNITS[partial.tip_unit]  # fmt: skip
    return columns, tips


def _check_given(partial: RecordingMap, found: Wiring) -> None:
    """A ``[cables]`` entry of the partial map must be what the recording shows."""
    for name, given in partial.cables.items():
        seen = found.cables.get(name)
        if seen is not None and tuple(given) != tuple(seen):
            raise InputError(partial.field(f"cables.{name}"), list(given),
                             f"the pull recording shows column {name} driving "
                             f"[segment, cable, sign] = {list(seen)} (confidence "
                             f"{found.confidence[name]:.2f})")  # fmt: skip


def _record(scenario: Scenario, pulls: Path, found: Wiring | None) -> dict[str, Any]:
    if found is None:
        return {"scenario": scenario.name, "recording": str(pulls), "cables": None,
                "confidence": None, "hole_angles_deg": None, "gain_factor": None,
                "pulls": None}  # fmt: skip
    return {
        "scenario": scenario.name,
        "recording": str(pulls),
        "cables": {name: list(v) for name, v in found.cables.items()},
        "confidence": found.confidence,
        "hole_angles_deg": found.hole_angles_deg,
        "gain_factor": found.gain_factor,
        "pulls": {name: {"direction_deg": p.direction_deg, "gain_mm_per_mm": p.gain,
                         "deflection_mm": p.deflection_mm, "steps": p.steps,
                         "sign_consistency": p.sign_consistency}
                  for name, p in found.pulls.items()},
    }  # fmt: skip


def _report(record: dict[str, Any], as_json: bool) -> None:
    if as_json:
        echo_json(record)
        return
    lines = [f"{record['scenario']}: wiring of {record['recording']}: {record['status']}"]
    if record["cables"]:
        lines.append("  column           segment cable sign  confidence  direction  mm/mm")
        for name, (segment, cable, sign) in record["cables"].items():
            p = record["pulls"][name]
            lines.append(f"  {name:16s} {segment:7d} {cable:5d} {sign:+4d}  "
                         f"{record['confidence'][name]:10.3f}  {p['direction_deg']:8.1f}  "
                         f"{p['gain_mm_per_mm']:6.2f}")  # fmt: skip
    if record["out"]:
        lines.append(f"  saved            {record['out']}")
    click.echo("\n".join(lines))
