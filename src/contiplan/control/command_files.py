"""The files of cable-length command trajectories: CSV and JSON text, and reading CSV back.

Two formats: CSV (a ``# `` comment line with units, rate and the scaling factor, then a header row,
then one row per command) or JSON (one object with named column arrays); see
``docs/protocol.md``. A robot on an insertion stage gets the stage's position as
one more column, ``insertion_mm`` (JSON: an array of that name), and its range and peak
speed in the metadata; the cable lengths do not depend on it, and the time scaling is by the
cable limits alone. A robot whose holes are not the paper's four (``cable_angles``) gets
``cable_angles_deg`` in the metadata. Files of other robots are as they always were.
Numbers are written in the shortest form that reads back exactly.

This module makes the text and reads files back; it writes no file itself. A command file is
written with :func:`contiplan.io.outputs.write_text`, as every file contiplan writes
(``contiplan export --out`` does): atomically, a temporary file beside the target renamed over
it, and an existing file replaced only when contiplan wrote it (unless ``--force``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from contiplan.control.commands import CommandTrajectory
from contiplan.errors import InputError
from contiplan.robot.cables import cable_angles
from contiplan.robot.kinematics import DEFAULT_CABLES

#: Format name and version written into JSON command files.
FORMAT_NAME = "contiplan-cable-commands"
FORMAT_VERSION = 1
#: The paper's hole angles [deg]; other layouts are named in the file's metadata.
DEFAULT_HOLES_DEG = (0.0, 90.0, 180.0, 270.0)
#: Name of the insertion stage's column (CSV) and array (JSON) [mm], only with a stage.
INSERTION_COLUMN = "insertion_mm"


def column_names(
    n_segments: int,
    with_lengths: bool = True,
    cables_per_segment: int = DEFAULT_CABLES,
    stage: int = 0,
) -> list[str]:
    """CSV column names, each ending in its unit (the convention of every contiplan CSV):
    ``t_s``, ``dl_<segment>_<cable>_mm`` (nN, cable 1..n), ``len_<segment>_<cable>_mm`` (nN,
    when ``with_lengths``), ``insertion_mm`` (only when ``stage``: the insertion stage's s),
    then ``beta_<i>_rad``, ``gamma_<i>_rad`` (2N)."""
    per = cables_per_segment
    cables = [f"{i}_{m}" for i in range(1, n_segments + 1) for m in range(1, per + 1)]
    names = ["t_s", *(f"dl_{c}_mm" for c in cables)]
    if with_lengths:
        names += [f"len_{c}_mm" for c in cables]
    if stage:
        names.append(INSERTION_COLUMN)
    for i in range(1, n_segments + 1):
        names += [f"beta_{i}_rad", f"gamma_{i}_rad"]
    return names


def rows(commands: CommandTrajectory, with_lengths: bool = True) -> NDArray[np.float64]:
    """The commands as one table, shape (n, columns), in :func:`column_names` order."""
    parts = [commands.t[:, None], commands.changes]
    if with_lengths:
        parts.append(commands.lengths)
    parts.append(commands.angles)  # s (with a stage), then the angles: the columns' order
    return np.hstack(parts)


def header(commands: CommandTrajectory) -> dict[str, Any]:
    """The metadata of a command file: rate, scaling, limits, peaks, units; with an
    insertion stage also ``insertion_min_mm``, ``insertion_max_mm`` and
    ``peak_insertion_speed_mm_s``, and for holes other than the paper's four
    ``cable_angles_deg`` (segment 1's). Without either, the keys are as always."""
    limits = commands.limits
    out: dict[str, Any] = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "scenario": commands.name,
        "rate_hz": commands.rate_hz,
        "time_scale": commands.time_scale,
        "duration_s": commands.duration,
        "source_duration_s": commands.source_duration_s,
        "commands": len(commands.t),
        "max_cable_speed_mm_s": limits.max_speed,
        "max_cable_accel_mm_s2": limits.max_accel,
        "peak_cable_speed_mm_s": commands.peak_speed,
        "peak_cable_accel_mm_s2": commands.peak_accel,
        "compensated": commands.compensated,
        "predicted_max_tip_error_mm": commands.predicted_max_error_mm,
    }
    holes = commands.cable_angles
    if holes is not None and tuple(float(h) for h in holes) != DEFAULT_HOLES_DEG:
        out["cable_angles_deg"] = [float(h) for h in holes]
    if commands.insertion is not None:
        out["insertion_min_mm"] = float(commands.insertion[0])
        out["insertion_max_mm"] = float(commands.insertion[1])
        out["peak_insertion_speed_mm_s"] = commands.peak_insertion_speed
    return out


def _num(value: float) -> str:
    # repr is the shortest decimal that reads back as the same double
    return repr(float(value))


def to_csv(commands: CommandTrajectory, with_lengths: bool = True) -> str:
    """The commands as CSV text: a ``# `` comment line, a header row, one row per command.

    The comment gives the units (t [s], dl_* and len_* [mm], insertion_mm [mm] with a stage,
    beta_*/gamma_* [rad]), the rate, the time scale and the limits as ``key=value`` pairs
    (a list, such as ``cable_angles_deg``, comma-separated).
    """
    meta = header(commands)
    pairs = " ".join(f"{k}={_meta(v)}" for k, v in meta.items() if k not in ("format",))
    units = (
        "units in the column names: t_s time; dl_<segment>_<cable>_mm cable length change "
        "(+ = shortened; segment by segment, cables 1..n)"
        + ("; len_<segment>_<cable>_mm absolute cable length" if with_lengths else "")
        + (f"; {INSERTION_COLUMN} insertion stage position s" if commands.stage else "")
        + "; beta_<i>_rad, gamma_<i>_rad attitude angles"
    )
    names = column_names(
        commands.n_segments, with_lengths, commands.cables_per_segment, commands.stage
    )
    lines = [f"# {FORMAT_NAME} {pairs}; {units}", ",".join(names)]
    table = rows(commands, with_lengths)
    lines += [",".join(_num(v) for v in row) for row in table]
    return "\n".join(lines) + "\n"


def _meta(value: object) -> str:
    if value is None:
        return "none"
    if isinstance(value, float):
        return _num(value)
    if isinstance(value, list | tuple):
        return ",".join(_num(v) for v in value)
    return str(value).replace(" ", "_") or "-"


def to_json(commands: CommandTrajectory, with_lengths: bool = True) -> dict[str, Any]:
    """The commands as one JSON object: :func:`header`'s keys, ``units``, ``cables`` and the
    column arrays ``t`` (n), ``cable_length_changes`` (n x nN), ``cable_lengths`` (n x nN,
    when ``with_lengths``), ``insertion_mm`` (n, only with an insertion stage) and
    ``angles`` (n x 2N, the attitude angles [rad] alone, as the CSV's beta/gamma columns)."""
    per = commands.cables_per_segment
    psi = cable_angles(commands.n_segments, commands.cable_angles)
    out: dict[str, Any] = header(commands)
    out["units"] = {
        "t": "s",
        "cable_length_changes": "mm",
        "cable_lengths": "mm",
        "angles": "rad",
        "rate_hz": "Hz",
    }
    if commands.stage:
        out["units"][INSERTION_COLUMN] = "mm"
    out["cables"] = [
        {"segment": j // per + 1, "cable": j % per + 1, "psi_rad": float(psi[j])}
        for j in range(len(psi))
    ]
    out["t"] = commands.t.tolist()
    out["cable_length_changes"] = commands.changes.tolist()
    if with_lengths:
        out["cable_lengths"] = commands.lengths.tolist()
    insertion = commands.insertion_mm
    if insertion is not None:
        out[INSERTION_COLUMN] = insertion.tolist()
    out["angles"] = commands.attitude.tolist()
    return out


def render(commands: CommandTrajectory, fmt: str, with_lengths: bool = True) -> str:
    """The commands as ``"csv"`` or ``"json"`` text (JSON: one object on one line)."""
    if fmt == "csv":
        return to_csv(commands, with_lengths)
    if fmt == "json":
        return json.dumps(to_json(commands, with_lengths), allow_nan=False) + "\n"
    raise InputError("format", fmt, "must be csv or json")


def read_csv(path: str | os.PathLike) -> tuple[str, list[str], NDArray[np.float64]]:
    """(comment line, column names, table) of a CSV command file, for checks and tools."""
    with open(path, encoding="utf-8") as handle:
        comment = handle.readline().rstrip("\n")
        names = handle.readline().rstrip("\n").split(",")
        table = np.loadtxt(handle, delimiter=",", ndmin=2)
    return comment, names, table


def meta_from_comment(comment: str) -> Mapping[str, str]:
    """The ``key=value`` pairs of a CSV command file's comment line."""
    head = comment.split(";", 1)[0]
    return dict(part.split("=", 1) for part in head.split() if "=" in part)
