"""What calibration can fit: the parameters, their realistic ranges, and the robot they make.

Every parameter is named by where it lives in the scenario file, with its unit:

* geometry: ``robot.segment_lengths[i]`` [mm] (fixed-arc robots; a disk chain's is
  ``robot.disk_half_spacing``), ``robot.cable_radius[i]`` [mm] and ``robot.hole_turn[i]``
  [deg] per segment, and the base's pose in the tracker's frame,
  ``calibration.base_position[0..2]`` [mm] and ``calibration.base_tilt[0..1]`` [deg] (a turn
  of the base about its own x, then y axis, after the file's ``base_rotation``);
* physics: ``physics.bending_stiffness`` [N mm^2], ``physics.cable_stiffness`` [N/mm],
  ``physics.pretension`` [N] and ``physics.cable_slack[c]`` [mm] per cable. The disk mass
  ``physics.disk_mass`` [kg] is reported but kept as the file has it: it is the unit of the
  forces (only the ratios of the weight, the stiffnesses and the pretension show in the
  tip).

Each has a *scale*, how far a real robot typically is from its drawing (2 % of a length,
5 % of a hole radius, 5 degrees of a hole's turn, a degree of tilt, 30 % of a stiffness or a
mass, half a millimetre of slack): the fit works in these units, and a parameter the data
pin down to no better than a good part of its scale is not identifiable. Bounds keep the
fit among robots the physics model can build.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from contiplan.errors import InputError
from contiplan.io.scenario import Calibration, Scenario
from contiplan.robot.kinematics import Robot
from contiplan.sim.options import PhysicsOptions
from contiplan.sim.run import physics_options

#: The groups ``--fit`` accepts.
GROUPS = ("geometry", "physics")
#: Why the disk mass is never fitted: scaling the mass, both stiffnesses and the pretension
#: by one factor leaves every rest pose as it is.
MASS_REASON = ("the tip shows the weight only against the stiffnesses and the pretension; "
               "they are fitted relative to the file's disk mass (weigh a disk)")  # fmt: skip

#: Why the pretension is never fitted: the drive holds every cable at the pretension beyond
#: what the pose needs, and a cable's slack lowers that by cable_stiffness * slack; the tip
#: shows only the difference, so the slacks are fitted against the file's pretension.
PRETENSION_REASON = ("the tip shows each cable's tension at rest, pretension - "
                     "cable_stiffness * cable_slack: the slacks are fitted relative to the "
                     "file's pretension")  # fmt: skip


@dataclass(frozen=True)
class Parameter:
    """One fitted quantity.

    Attributes:
        name: where it lives in the scenario file (``robot.segment_lengths[0]``, ...).
        group: ``"geometry"`` or ``"physics"``.
        unit: its unit, for messages.
        nominal: its value in the scenario file.
        scale: how far a real robot typically is from the file (the fit's unit).
        lower, upper: the bounds of the fit.
        moves_chain: whether it changes the chain's mechanics (False: only where the
            tracker sees the tip).
        fixed: why it is never fitted ("" when it is): the measurements cannot tell it
            from the others together (:data:`MASS_REASON`).
    """

    name: str
    group: str
    unit: str
    nominal: float
    scale: float
    lower: float
    upper: float
    moves_chain: bool = True
    fixed: str = ""


def parameters(scenario: Scenario, groups: Sequence[str] = GROUPS) -> tuple[Parameter, ...]:
    """The parameters of the scenario's robot in the groups asked for, in a fixed order."""
    for group in groups:
        if group not in GROUPS:
            raise InputError("--fit", group, f"must be one or more of {', '.join(GROUPS)}")
    robot = scenario.robot
    options = physics_options(scenario)
    out: list[Parameter] = []
    if "geometry" in groups:
        if robot.model == "disk-chain":
            assert robot.disk_half_spacing is not None
            spacing = float(robot.disk_half_spacing)
            out.append(Parameter("robot.disk_half_spacing", "geometry", "mm", spacing,
                                 0.02 * spacing, 0.8 * spacing, 1.2 * spacing))  # fmt: skip
        else:
            for i, length in enumerate(robot.segment_lengths):
                out.append(Parameter(f"robot.segment_lengths[{i}]", "geometry", "mm", length,
                                     0.02 * length, 0.8 * length, 1.2 * length))  # fmt: skip
        for i, radius in enumerate(robot.segment_cable_radii):
            r = float(radius)
            if r > 0:
                out.append(Parameter(f"robot.cable_radius[{i}]", "geometry", "mm", r,
                                     0.05 * r, 0.7 * r, 1.3 * r))  # fmt: skip
        turns = robot.hole_turn or (0.0,) * robot.n_segments
        for i, turn in enumerate(turns):
            out.append(Parameter(f"robot.hole_turn[{i}]", "geometry", "deg", turn, 5.0,
                                 turn - 30.0, turn + 30.0))  # fmt: skip
        frame = scenario.calibration or Calibration()
        for i, v in enumerate(frame.base_position):
            out.append(Parameter(f"calibration.base_position[{i}]", "geometry", "mm", v, 10.0,
                                 v - 1000.0, v + 1000.0, False))  # fmt: skip
        level = frame.level and any(options.gravity)
        for i in range(2):
            out.append(Parameter(f"calibration.base_tilt[{i}]", "geometry", "deg", 0.0, 1.0,
                                 -15.0, 15.0, level))  # fmt: skip
    if "physics" in groups:
        o = options
        for name, unit, value in (("bending_stiffness", "N mm^2", o.bending_stiffness),
                                  ("cable_stiffness", "N/mm", o.cable_stiffness)):  # fmt: skip
            out.append(Parameter(f"physics.{name}", "physics", unit, value, 0.3 * value,
                                 0.25 * value, 4.0 * value))  # fmt: skip
        if o.pretension > 0:
            top = min(4.0 * o.pretension, 0.95 * o.max_tension)
            out.append(Parameter("physics.pretension", "physics", "N", o.pretension,
                                 0.3 * o.pretension, 0.25 * o.pretension, top,
                                 fixed=PRETENSION_REASON))  # fmt: skip
        for c, slack in enumerate(o.slack_of(robot.n_cables)):
            out.append(Parameter(f"physics.cable_slack[{c}]", "physics", "mm", float(slack),
                                 0.5, float(slack) - 2.0, float(slack) + 3.0))  # fmt: skip
        if any(o.gravity):
            out.append(Parameter("physics.disk_mass", "physics", "kg", o.disk_mass,
                                 0.3 * o.disk_mass, 0.2 * o.disk_mass, 5.0 * o.disk_mass,
                                 fixed=MASS_REASON))  # fmt: skip
    return tuple(out)


@dataclass(frozen=True)
class Candidate:
    """A robot as a parameter vector makes it: what the prediction needs.

    Attributes:
        robot: its geometry.
        options: its physics parameters (gravity in the base frame).
        frame: where its base is in the tracker's frame.
    """

    robot: Robot
    options: PhysicsOptions
    frame: Calibration


def candidate(scenario: Scenario, fitted: Sequence[Parameter], values: NDArray) -> Candidate:
    """The robot, physics and tracker frame of the scenario with ``fitted`` parameters set to
    ``values`` (the others as in the file)."""
    robot = scenario.robot
    options = physics_options(scenario)
    frame = scenario.calibration or Calibration()
    by_name = dict(zip((p.name for p in fitted), np.asarray(values, dtype=float), strict=True))
    lengths = list(robot.segment_lengths)
    radii = [float(r) for r in robot.segment_cable_radii]
    turns = list(robot.hole_turn or (0.0,) * robot.n_segments)
    spacing = robot.disk_half_spacing
    position = list(frame.base_position)
    tilt = [0.0, 0.0]
    physics: dict[str, Any] = {}
    slack = list(options.slack_of(robot.n_cables))
    for name, value in by_name.items():
        field, _, rest = name.partition(".")
        key, _, at = rest.partition("[")
        i = int(at[:-1]) if at else 0
        if name == "robot.disk_half_spacing":
            spacing = value
        elif key == "segment_lengths":
            lengths[i] = value
        elif key == "cable_radius":
            radii[i] = value
        elif key == "hole_turn":
            turns[i] = value
        elif key == "base_position":
            position[i] = value
        elif key == "base_tilt":
            tilt[i] = value
        elif key == "cable_slack":
            slack[i] = value
        else:
            physics[key] = value
    if robot.model == "disk-chain":
        assert spacing is not None
        lengths = [2 * robot.disks_per_segment * spacing] * robot.n_segments
    same_radius = all(r == robot.segment_cable_radii[0] for r in radii) and not isinstance(
        robot.cable_radius, tuple)  # fmt: skip
    built = replace(
        robot,
        segment_lengths=tuple(lengths),
        disk_half_spacing=spacing,
        cable_radius=robot.cable_radius if same_radius else tuple(radii),
        hole_turn=robot.hole_turn
        if all(t == 0 for t in turns) and robot.hole_turn is None
        else tuple(turns),
    )
    turn = tilt_rotation(tilt)
    rotation = quaternion_product(frame.base_rotation, turn)
    if frame.level:  # the base tilts against gravity: gravity turns the other way
        physics["gravity"] = tuple(rotation_matrix(turn).T @ np.asarray(options.gravity))
    if any(s != 0 for s in slack) or isinstance(options.cable_slack, tuple):
        physics["cable_slack"] = tuple(float(s) for s in slack)
    return Candidate(built, replace(options, **physics),
                     Calibration(tuple(position), rotation, frame.level))  # type: ignore[arg-type]  # fmt: skip


def tilt_rotation(tilt: Sequence[float]) -> tuple[float, float, float, float]:
    """The unit quaternion [w, x, y, z] of turning by ``tilt[0]`` [deg] about x, then by
    ``tilt[1]`` [deg] about the turned y axis."""
    ax, ay = (math.radians(v) / 2 for v in tilt)
    qx = (math.cos(ax), math.sin(ax), 0.0, 0.0)
    qy = (math.cos(ay), 0.0, math.sin(ay), 0.0)
    return quaternion_product(qx, qy)


def quaternion_product(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float, float]:
    """``a b`` for unit quaternions [w, x, y, z] (b applied first, in a's frame)."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return (w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2)  # fmt: skip


def rotation_matrix(q: Sequence[float]) -> NDArray[np.float64]:
    """The rotation matrix (3, 3) of a unit quaternion [w, x, y, z]."""
    return Calibration(base_rotation=tuple(q)).rotation  # type: ignore[arg-type]
