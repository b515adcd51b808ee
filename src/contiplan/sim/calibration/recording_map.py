"""Recording maps: how a CSV that contiplan did not write maps onto a scenario's robot.

A lab records in its own columns (``timestamp`` in epoch seconds, ``servo_4_mm`` in the
order of its hardware, ``tip_x`` without a unit). A recording map is a small TOML file that
says what each column is::

    time = "timestamp"                  # the time column [s]; epoch seconds allowed
    tip = ["tip_x", "tip_y", "tip_z"]   # the measured tip's columns
    tip_unit = "mm"                     # "mm" or "m"
    command_unit = "mm"                 # the cable columns' unit: "mm" or "m"
    ignore = ["pattern_label"]          # columns that are neither commands nor the tip
    insertion = "stage_mm"              # a robot on a stage: its s, in command_unit
    [cables]                            # column = [segment, cable, sign]
    servo_4_mm = [1, 1, 1]              # +1: a positive value shortens (pulls) the cable

Cables are numbered as in the export convention (``dl_<segment>_<cable>_mm``, from 1);
sign -1 is a column whose positive value lengthens its cable. The map turns the file into
the same :class:`~.measurements.Recording` a file in the export convention gives: times
relative to the first row, commands in mm with + = shortened, tips in mm.

Refused (InputError naming the map's field or the file's column): a map that is not this
form (an unknown key, a unit other than mm or m, a sign other than +1 or -1, a segment or
cable the robot does not have, two columns on one cable, a column named twice), a robot's
cable no column drives, a column the file lacks, and a file column the map does not
account for (neither time, tip, insertion, a cable nor ignored: a cable's column left out
of the map by mistake would otherwise go unnoticed).
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from contiplan.errors import FileFormatError, InputError
from contiplan.robot.kinematics import Robot
from contiplan.sim.calibration.measurements import (
    Recording,
    check_times,
    check_tip_units,
    column,
    command_configurations,
    read_recording,
    read_table,
)

#: Millimetres per unit a map may give.
UNITS = {"mm": 1.0, "m": 1000.0}
#: The keys a map may have.
KEYS = ("time", "tip", "tip_unit", "command_unit", "ignore", "insertion", "cables")


@dataclass(frozen=True)
class RecordingMap:
    """A recording map (module docstring).

    Attributes:
        path: the map's file ("" when made in memory).
        time: the time column [s].
        tip: the measured tip's three columns, or None (a command file).
        tip_unit, command_unit: "mm" or "m".
        ignore: the columns that are neither commands nor the tip.
        cables: column -> (segment, cable, sign), segment and cable from 1, sign +1 or -1.
        insertion: a stage's column, or None.
    """

    path: str
    time: str
    tip: tuple[str, str, str] | None
    tip_unit: str = "mm"
    command_unit: str = "mm"
    ignore: tuple[str, ...] = ()
    cables: Mapping[str, tuple[int, int, int]] = dataclasses.field(default_factory=dict)
    insertion: str | None = None

    def field(self, name: str) -> str:
        """A field's name in messages: the map's file and the key."""
        return f"{self.path}: {name}" if self.path else name

    def named(self) -> list[str]:
        """Every column the map accounts for."""
        tip = list(self.tip or ())
        stage = [self.insertion] if self.insertion else []
        return [self.time, *tip, *stage, *self.cables, *self.ignore]


def read_map(path: str | os.PathLike[str]) -> RecordingMap:
    """Read and check a recording map's own form (not yet against a robot or a file).

    Raises:
        InputError: the file cannot be read, is not TOML, or is not a map (the message
            names the key).
    """
    label = os.fspath(path)
    try:
        with open(path, "rb") as handle:
            data = tomllib.load(handle)
    except OSError as exc:
        raise FileFormatError(label, f"cannot read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise FileFormatError(label, f"invalid TOML: {exc}") from None
    return map_from_dict(data, label)


def map_from_dict(data: Mapping[str, Any], label: str = "") -> RecordingMap:
    """A :class:`RecordingMap` from a parsed TOML document (see :func:`read_map`)."""
    at = RecordingMap(label, "", None).field
    for key in data:
        if key not in KEYS:
            raise InputError(
                at(key), data[key], f"not a key of a recording map ({', '.join(KEYS)})"
            )
    if "time" not in data:
        raise InputError(at("time"), None, "missing (the name of the time column [s])")
    time = _name(at("time"), data["time"])
    tip = None
    if "tip" in data:
        given = data["tip"]
        if not isinstance(given, list) or len(given) != 3:
            raise InputError(at("tip"), given, "must be a list of the three tip columns [x, y, z]")
        names = [_name(f"{at('tip')}[{i}]", v) for i, v in enumerate(given)]
        tip = (names[0], names[1], names[2])
    units = {}
    for key in ("tip_unit", "command_unit"):
        units[key] = data.get(key, "mm")
        if units[key] not in UNITS:
            raise InputError(at(key), units[key], 'must be "mm" or "m"')
    ignore = data.get("ignore", [])
    if not isinstance(ignore, list):
        raise InputError(at("ignore"), ignore, "must be a list of column names")
    ignored = tuple(_name(f"{at('ignore')}[{i}]", v) for i, v in enumerate(ignore))
    insertion = _name(at("insertion"), data["insertion"]) if "insertion" in data else None
    table = data.get("cables", {})
    if not isinstance(table, dict):
        raise InputError(at("cables"), table, "must be a table: column = [segment, cable, sign]")
    cables = {name: _cable(at(f"cables.{name}"), value) for name, value in table.items()}
    made = RecordingMap(label, time, tip, units["tip_unit"], units["command_unit"], ignored,
                        cables, insertion)  # fmt: skip
    _check_distinct(made)
    return made


def _name(field: str, value: object) -> str:
    if not isinstance(value, str) or not value.strip():
        raise InputError(field, value, "must be a column's name (a string)")
    return value.strip()


def _cable(field: str, value: object) -> tuple[int, int, int]:
    """[segment, cable, sign] checked for form: whole numbers >= 1, a sign of +1 or -1."""
    if not isinstance(value, list) or len(value) != 3:
        raise InputError(field, value, "must be [segment, cable, sign]")
    for v in value:
        if isinstance(v, bool) or not isinstance(v, int | float) or v != int(v):
            raise InputError(field, value, "[segment, cable, sign] are whole numbers")
    segment, cable, sign = (int(v) for v in value)
    if sign not in (1, -1):
        raise InputError(field, value, f"sign {sign}: must be 1 (a positive value shortens the "
                         "cable) or -1 (it lengthens it)")  # fmt: skip
    if segment < 1 or cable < 1:
        raise InputError(field, value, "segments and cables are numbered from 1")
    return segment, cable, sign


def _check_distinct(made: RecordingMap) -> None:
    """No column named twice, no cable driven by two columns."""
    seen: set[str] = set()
    for name in made.named():
        if name in seen:
            raise InputError(made.field(name), name, "is named twice in the map")
        seen.add(name)
    driven: dict[tuple[int, int], str] = {}
    for name, (segment, cable, _) in made.cables.items():
        if (segment, cable) in driven:
            raise InputError(made.field(f"cables.{name}"), [segment, cable],
                             f"cable dl_{segment}_{cable} is already driven by column "
                             f"{driven[segment, cable]}")  # fmt: skip
        driven[segment, cable] = name


def check_map(made: RecordingMap, robot: Robot, header: Sequence[str], label: str,
              tips: bool) -> None:  # fmt: skip
    """The map against the scenario's robot and the file's header.

    Raises:
        InputError: a cable out of the robot's range or driven by no column, a stage's
            column missing or given without a stage, a column the file lacks, a column
            the map does not account for, or (``tips``) no tip columns.
    """
    n, per = robot.n_segments, robot.cables_per_segment
    for name, (segment, cable, _) in made.cables.items():
        if segment > n or cable > per:
            raise InputError(made.field(f"cables.{name}"), [segment, cable],
                             f"the scenario's robot has {n} segments of {per} cables "
                             f"(dl_1_1 .. dl_{n}_{per})")  # fmt: skip
    driven = {(s, c) for s, c, _ in made.cables.values()}
    unmapped = [f"dl_{s}_{c}" for s in range(1, n + 1) for c in range(1, per + 1)
                if (s, c) not in driven]  # fmt: skip
    if unmapped:
        raise InputError(made.field("cables"), ", ".join(unmapped),
                         "no column drives these cables of the scenario's robot (contiplan "
                         "wiring finds them from a recording of single pulls)")  # fmt: skip
    if robot.stage and made.insertion is None:
        raise InputError(made.field("insertion"), None,
                         "missing: the scenario's robot has an insertion stage")  # fmt: skip
    if not robot.stage and made.insertion is not None:
        raise InputError(made.field("insertion"), made.insertion,
                         "the scenario's robot has no insertion stage")  # fmt: skip
    if tips and made.tip is None:
        raise InputError(made.field("tip"), None, "missing (the measured tip's three columns)")
    present = set(header)
    for name in made.named():
        if name not in present:
            raise InputError(f"{label}: column {name}", None,
                             f"missing: the map {made.path or ''} names it (the file has "
                             f"{', '.join(header)})")  # fmt: skip
    accounted = set(made.named())
    for name in header:
        if name not in accounted:
            raise InputError(f"{label}: column {name}", name,
                             "the recording map does not say what it is: map it under "
                             "[cables] or list it in ignore")  # fmt: skip


def read_mapped(path: str | os.PathLike[str], made: RecordingMap, robot: Robot,
                tips: bool = True) -> Recording:  # fmt: skip
    """Read a recording through a map (module docstring) for ``robot``.

    Args:
        path: the CSV file.
        made: the map (:func:`read_map`).
        robot: the scenario's robot.
        tips: False reads a command file: the tip columns are then optional.

    Raises:
        InputError: the map does not fit the robot or the file, a command is not a finite
            number, times do not increase, or the tips are not in the map's unit.
    """
    label, header, rows, numbers = read_table(path)
    for name in header:
        if header.count(name) > 1:
            raise InputError(f"{label}: column {name}", name, "appears twice")
    check_map(made, robot, header, label, tips)
    index = {name: i for i, name in enumerate(header)}

    def values(name: str, required: bool = True) -> np.ndarray:
        return column(label, name, index[name], rows, numbers, required)

    t = values(made.time)
    check_times(label, made.time, t, numbers)
    scale = UNITS[made.command_unit]
    per = robot.cables_per_segment
    changes = np.empty((len(t), robot.n_cables))
    for name, (segment, cable, sign) in made.cables.items():
        changes[:, (segment - 1) * per + cable - 1] = sign * scale * values(name)
    insertion = None if made.insertion is None else scale * values(made.insertion)
    angles = command_configurations(robot, changes, insertion)
    tip = np.full((len(t), 3), math.nan)
    if made.tip is not None:
        tip = np.column_stack([values(name, False) for name in made.tip]) * UNITS[made.tip_unit]
    recording = Recording(label, t - t[0], changes, angles, tip, False)
    if tips and made.tip is not None:
        check_tip_units(label, robot, recording, made.tip)
    return recording


def load_recording(path: str | os.PathLike[str], robot: Robot, tips: bool = True,
                   made: RecordingMap | None = None) -> Recording:  # fmt: skip
    """A recording in the export convention (``made`` None, :func:`.read_recording`) or
    through a map (:func:`read_mapped`)."""
    if made is None:
        return read_recording(path, robot, tips)
    return read_mapped(path, made, robot, tips)


def map_toml(made: RecordingMap, comment: str = "") -> str:
    """A map as TOML text that :func:`read_map` reads back equal, after a first line
    naming contiplan (so that it can be replaced later) and ``comment`` lines."""
    lines = ["# contiplan recording map"]
    lines += [f"# {line}" for line in comment.splitlines()]
    lines.append(f"time = {_quote(made.time)}")
    if made.tip is not None:
        lines.append(f"tip = [{', '.join(_quote(n) for n in made.tip)}]")
    lines.append(f"tip_unit = {_quote(made.tip_unit)}")
    lines.append(f"command_unit = {_quote(made.command_unit)}")
    lines.append(f"ignore = [{', '.join(_quote(n) for n in made.ignore)}]")
    if made.insertion is not None:
        lines.append(f"insertion = {_quote(made.insertion)}")
    lines.append("")
    lines.append("[cables]  # column = [segment, cable, sign]")
    for name, (segment, cable, sign) in made.cables.items():
        lines.append(f"{_quote(name)} = [{segment}, {cable}, {sign}]")
    return "\n".join(lines) + "\n"


def _quote(text: str) -> str:
    """A TOML basic string."""
    escaped = text.replace("\\", "\\\\").replace('"', '\\"')
    return f'"{escaped}"'
