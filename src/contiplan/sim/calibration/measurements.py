"""Measurement files: cable commands as sent and the tip a tracker measured, read and checked.

A measurement file is a CSV in the convention of ``contiplan export``: lines starting with
``#`` are comments; the first other line names the columns, each with its unit:

* ``t_s``: the command's time [s], increasing;
* ``dl_<segment>_<cable>_mm``: every cable's commanded length change [mm] as sent
  (+ = shortened), all nN of the scenario's robot;
* ``insertion_mm``: the insertion stage's s [mm], on a robot with a stage;
* ``tip_x_mm``, ``tip_y_mm``, ``tip_z_mm``: the measured tip [mm] in the tracker's frame,
  empty (or ``nan``) where it was not measured;
* optionally ``beta_<i>_rad``, ``gamma_<i>_rad``: the configuration the commands were made
  for (``contiplan export`` and ``contiplan excite`` write them), an annotation: used when
  it makes exactly the commands on the scenario's robot, else (columns made for another
  model of the robot, e.g. before a calibration changed a hole radius) worked out from the
  commands like a file without them (:func:`command_configurations`), with a note. What the
  robot was sent is the commands.

Other columns (``len_*_mm``, anything else) are ignored. A file that cannot be what it
claims is bad input naming the file, the column and, for a value, the line: a missing
column, a cable the scenario's robot does not have, a column in metres, a command that is
not a number, times that do not increase, tips that move a thousandth of what the commands
make the robot do. Files in other conventions (a lab's own columns) are read through a
recording map (:mod:`.recording_map`), which uses the checks here.
"""

from __future__ import annotations

import csv
import math
import os
import re
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from contiplan.control.command_files import INSERTION_COLUMN, column_names
from contiplan.errors import FileFormatError, InputError
from contiplan.robot.cables import cable_length_changes
from contiplan.robot.kinematics import Robot, tip

#: The measured tip's columns [mm], in the tracker's frame.
TIP_COLUMNS = ("tip_x_mm", "tip_y_mm", "tip_z_mm")
#: How long [s] the robot has rested on a recording's first command when it starts: the
#: model's replay of a recording settles this long first (a real robot is at rest when its
#: recording starts).
SETTLE_S = 5.0
#: The fewest measured tips a calibration accepts.
MIN_MEASURED = 10
#: The measured tip's spread and the commanded one's may differ by this factor at most
#: before the file is taken to be in other units (a metre is 1000 mm).
UNIT_FACTOR = 20.0
#: Below this spread [mm] of the commanded tip, the units of the measured one are not judged.
MIN_SPREAD_MM = 5.0
#: Gauss-Newton steps of :func:`command_configurations`, and its tolerance [mm].
INVERSE_STEPS = 30
INVERSE_TOLERANCE = 1e-9

_CABLE = re.compile(r"dl_(\d+)_(\d+)_(\w+)$")


@dataclass(frozen=True)
class Recording:
    """One measurement file.

    Attributes:
        path: where it was read from.
        t: command times [s], shape (n,).
        changes: commanded cable-length changes [mm], shape (n, nN), in the order of the columns.
        angles: the configuration each command was made for, shape (n, dof) (the file's
            beta/gamma columns, or worked out from the commands).
        tip: measured tip [mm] in the tracker's frame, shape (n, 3), NaN where not measured.
        angles_given: whether ``angles`` are the file's configuration columns (False: worked
            out from the commands).
        notes: what the reader noticed and worked around (configuration columns of another
            model of the robot), one line each.
    """

    path: str
    t: NDArray[np.float64]
    changes: NDArray[np.float64]
    angles: NDArray[np.float64]
    tip: NDArray[np.float64]
    angles_given: bool
    notes: tuple[str, ...] = ()

    @property
    def measured(self) -> NDArray[np.bool_]:
        """Rows whose tip was measured (all three coordinates), shape (n,)."""
        return np.all(np.isfinite(self.tip), axis=1)


def read_recording(path: str | os.PathLike[str], robot: Robot, tips: bool = True) -> Recording:
    """Read and check a measurement file for ``robot`` (see the module docstring).

    Args:
        path: the CSV file.
        robot: the scenario's robot (its cables and stage name the columns needed).
        tips: False reads a command file (``simulate --commands``): the tip columns are
            then optional.

    Raises:
        InputError: the file is missing, unreadable or not what it claims to be (the
            message names the file, the column and, for a value, the line).
    """
    label, header, rows, numbers = read_table(path)
    index = _columns(label, header, robot, tips)
    wanted = column_names(robot.n_segments, False, robot.cables_per_segment, robot.stage)
    commands = [c for c in wanted if c.startswith(("t_s", "dl_", INSERTION_COLUMN))]
    table = {name: column(label, name, index[name], rows, numbers, required=True)
             for name in commands}  # fmt: skip
    t = table["t_s"]
    check_times(label, "t_s", t, numbers)
    per = robot.cables_per_segment
    changes = np.column_stack([table[f"dl_{c // per + 1}_{c % per + 1}_mm"]
                               for c in range(robot.n_cables)])  # fmt: skip
    insertion = table[INSERTION_COLUMN] if robot.stage else None
    configuration = [c for c in wanted if c.startswith(("beta_", "gamma_"))]
    angles: NDArray[np.float64] | None = None
    notes: tuple[str, ...] = ()
    if all(c in index for c in configuration):
        bends = np.column_stack([column(label, c, index[c], rows, numbers, required=True)
                                 for c in configuration])  # fmt: skip
        lift = insertion[:, None] if insertion is not None else np.empty((len(t), 0))
        angles = np.hstack([lift, bends])
        mismatch = _commands_mismatch(label, robot, changes, angles)
        if mismatch:
            angles, notes = None, (mismatch,)
    given = angles is not None
    if angles is None:
        angles = command_configurations(robot, changes, insertion)
    tip_values = np.full((len(t), 3), np.nan)
    for axis, name in enumerate(TIP_COLUMNS):
        if name in index:
            tip_values[:, axis] = column(label, name, index[name], rows, numbers, False)
    recording = Recording(label, t, changes, angles, tip_values, given, notes)
    if tips:
        check_tip_units(label, robot, recording)
    return recording


def read_table(path: str | os.PathLike[str]) -> tuple[str, list[str], list[list[str]], list[int]]:
    """A CSV file's label (its path), header (stripped names), rows (cells) and each row's
    line number, comments (``#``) and blank lines left out.

    Raises:
        FileFormatError: the file is missing, unreadable, not UTF-8, without a header or
            without rows.
    """
    label = os.fspath(path)
    try:
        with open(path, encoding="utf-8-sig", newline="") as handle:
            lines = [(n, line) for n, line in enumerate(handle, 1)
                     if line.strip() and not line.lstrip().startswith("#")]  # fmt: skip
    except OSError as exc:
        raise FileFormatError(label, f"cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise FileFormatError(label, "not UTF-8 text") from None
    if not lines:
        raise FileFormatError(label, "no header row (a CSV with t_s, dl_<i>_<j>_mm, ...)")
    header = [name.strip() for name in next(csv.reader([lines[0][1]]))]
    rows = list(csv.reader(line for _, line in lines[1:]))
    if not rows:
        raise FileFormatError(label, "has a header but no rows")
    return label, header, rows, [n for n, _ in lines[1:]]


def check_times(label: str, name: str, t: NDArray[np.float64], numbers: list[int]) -> None:
    """Command times [s] must increase: InputError naming the line otherwise."""
    step = np.diff(t)
    if np.any(step <= 0):
        bad = int(np.argmax(step <= 0)) + 1
        raise InputError(f"{label}: line {numbers[bad]}: {name}", float(t[bad]),
                         f"must increase (the row before has {t[bad - 1]:g} s)")  # fmt: skip


def _columns(label: str, header: list[str], robot: Robot, tips: bool) -> dict[str, int]:
    """Column name -> index; InputError for a duplicate, a column in metres, a cable the
    robot does not have, or a missing column."""
    index: dict[str, int] = {}
    per, n = robot.cables_per_segment, robot.n_segments
    for i, name in enumerate(header):
        if name in index:
            raise InputError(f"{label}: column {name}", name, "appears twice")
        index[name] = i
        found = _CABLE.match(name)
        if found:
            segment, cable, unit = int(found[1]), int(found[2]), found[3]
            if unit != "mm":
                raise InputError(f"{label}: column {name}", name,
                                 f"cable changes are in mm (dl_{segment}_{cable}_mm)")  # fmt: skip
            if not (1 <= segment <= n and 1 <= cable <= per):
                raise InputError(
                    f"{label}: column {name}", name,
                    f"the scenario's robot has {n} segments of {per} cables "
                    f"(dl_1_1_mm .. dl_{n}_{per}_mm): the file is of another robot",
                )  # fmt: skip
        if name.startswith("tip_") and not name.endswith("_mm"):
            raise InputError(f"{label}: column {name}", name,
                             "the tip is in mm (tip_x_mm, tip_y_mm, tip_z_mm)")  # fmt: skip
    if "t_m" in index or "t_ms" in index:
        unit = "t_m" if "t_m" in index else "t_ms"
        raise InputError(f"{label}: column {unit}", unit, "times are in seconds (t_s)")
    wanted = column_names(n, False, per, robot.stage)
    needed = [c for c in wanted if c.startswith(("t_s", "dl_", INSERTION_COLUMN))]
    if tips:
        needed += list(TIP_COLUMNS)
    for name in needed:
        if name not in index:
            what = (
                "the measured tip [mm]"
                if name in TIP_COLUMNS
                else "the insertion stage's s [mm]"
                if name == INSERTION_COLUMN
                else "the command times [s]"
                if name == "t_s"
                else "a cable's change [mm]"
            )
            raise InputError(f"{label}: column {name}", None,
                             f"missing ({what}; the file has {', '.join(header)})")  # fmt: skip
    return index


def column(label: str, name: str, at: int, rows: list[list[str]], numbers: list[int],
            required: bool) -> NDArray[np.float64]:  # fmt: skip
    """One column as floats; a command that is not a finite number is InputError naming
    the line, a tip that is empty or ``nan`` is NaN (not measured)."""
    out = np.empty(len(rows))
    for r, row in enumerate(rows):
        text = row[at].strip() if at < len(row) else ""
        try:
            value = float(text) if text else math.nan
        except ValueError:
            raise InputError(f"{label}: line {numbers[r]}: {name}", text,
                             "must be a number") from None  # fmt: skip
        if required and not math.isfinite(value):
            raise InputError(f"{label}: line {numbers[r]}: {name}", text or "(empty)",
                             "a command must be a finite number")  # fmt: skip
        if not required and math.isinf(value):
            raise InputError(f"{label}: line {numbers[r]}: {name}", text,
                             "must be finite, or empty where not measured")  # fmt: skip
        out[r] = value
    return out


def _commands_mismatch(label: str, robot: Robot, changes: NDArray, angles: NDArray) -> str:
    """Why the file's configuration columns are not what its commands make on ``robot``
    ("" when they are): they were made for another model of the robot (or another robot),
    and are then left aside for the configuration the commands make on this one."""
    try:
        robot.check_configuration(angles, f"{label}: beta/gamma columns")
    except InputError as exc:
        return f"{exc}: worked out from the commands instead"
    made = cable_length_changes(robot, angles)
    gap = np.abs(made - changes).max(axis=0)
    worst = int(np.argmax(gap))
    if gap[worst] <= max(1e-3, 1e-3 * float(np.abs(made).max())):
        return ""
    per = robot.cables_per_segment
    name = f"dl_{worst // per + 1}_{worst % per + 1}_mm"
    return (
        f"{label}: the beta/gamma columns make {name} {gap[worst]:.4g} mm off the command "
        "on the scenario's robot (they were made for another model of it): the "
        "configurations were worked out from the commands instead"
    )


def check_tip_units(
    label: str, robot: Robot, recording: Recording, columns: tuple[str, ...] = TIP_COLUMNS
) -> None:
    """The measured tip must move about as much as the commands move the robot's tip."""
    seen = recording.measured
    if seen.sum() < 2:
        return
    planned = tip(robot, recording.angles[seen])
    measured = recording.tip[seen]
    commanded = float(np.linalg.norm(np.ptp(planned, axis=0)))
    spread = float(np.linalg.norm(np.ptp(measured, axis=0)))
    if commanded < MIN_SPREAD_MM:
        return
    if spread * UNIT_FACTOR < commanded or spread > UNIT_FACTOR * commanded:
        raise InputError(
            f"{label}: columns {', '.join(columns)}", f"spread {spread:.4g}",
            f"the measured tip moves over {spread:.4g} while the commands move the "
            f"robot's tip over about {commanded:.4g} mm: are the tips in mm?",
        )  # fmt: skip


def command_configurations(
    robot: Robot, changes: NDArray[np.float64], insertion: NDArray[np.float64] | None = None
) -> NDArray[np.float64]:
    """The configurations (n, dof) whose cable changes are ``changes`` (n, nN) [mm] for
    ``robot``, by Gauss-Newton on the bending vectors ``beta_i (cos gamma_i, sin gamma_i)``
    (the changes are smooth in them, straight included), from straight; in the least-squares
    sense when the changes are not exactly a configuration's. ``insertion`` (n,) is the
    stage's s [mm] on a robot with a stage."""
    changes = np.atleast_2d(np.asarray(changes, dtype=float))
    n, segments = len(changes), robot.n_segments
    bend = np.zeros((n, 2 * segments))
    lift = np.zeros((n, robot.stage)) if insertion is None else np.reshape(insertion, (n, -1))

    def configuration(b: NDArray) -> NDArray:
        pairs = b.reshape(n, segments, 2)
        beta = np.hypot(pairs[..., 0], pairs[..., 1])
        gamma = np.arctan2(pairs[..., 1], pairs[..., 0])
        angles = np.stack([beta, gamma], axis=-1).reshape(n, -1)
        return np.hstack([lift[:, : robot.stage], angles])

    h = 1e-7
    for _ in range(INVERSE_STEPS):
        q = configuration(bend)
        residual = cable_length_changes(robot, q) - changes
        if np.abs(residual).max(initial=0.0) < INVERSE_TOLERANCE:
            break
        jac = np.empty((n, robot.n_cables, 2 * segments))
        for j in range(2 * segments):
            step = np.zeros(2 * segments)
            step[j] = h
            plus = cable_length_changes(robot, configuration(bend + step))
            minus = cable_length_changes(robot, configuration(bend - step))
            jac[:, :, j] = (plus - minus) / (2 * h)
        bend = bend - _solve(jac, residual)
    return configuration(bend)


def _solve(jac: NDArray, residual: NDArray) -> NDArray[np.float64]:
    """Least-squares steps (n, k) of n systems jac (n, m, k) x = residual (n, m)."""
    normal = np.transpose(jac, (0, 2, 1)) @ jac
    normal += 1e-12 * np.eye(normal.shape[-1])
    return np.linalg.solve(normal, (np.transpose(jac, (0, 2, 1)) @ residual[..., None]))[..., 0]
