"""A scenario's parts as Python objects: :class:`Scenario`, :class:`Goal`, :class:`Tracking`,
:class:`Safety` (reading and writing them: :mod:`contiplan.io.scenario_files`).

A scenario is a TOML or JSON document with one structure::

    name = "paper-single"
    [robot]      segment_lengths, disks_per_segment, body_radius, cable_radius, model, ...
    [start]      angles                       # [rad], 2N values
    [goal]       position, tolerance, angles  # [mm], [mm], optional hint [rad]
    [[obstacles]] center, radius, motion      # [mm]; motion: velocity or waypoints (optional)
    [safety]     margin                       # [mm] (optional)
    [potential]  k_a, k_r, d_att, d_0, attraction       (optional)
    [planner]    name, seed, planner options             (optional, kept as given)
    [tracking]   direction, step, steps, step_time       (optional)
    [physics]    anything                                (optional, kept as given)
    [calibration] base_position, base_rotation, level   (optional: where the robot stands
                  held_out_p99_mm, tracker_noise_mm        in the frame its tip is measured in,
    [calibration.arc] the arc model's fitted values      how well the model predicted it)

Validation has two layers. pydantic checks structure and types (missing keys, wrong types,
unknown keys inside the tables, NaN and infinities); the dataclasses (:class:`Robot`,
:class:`Obstacle`, :class:`PotentialField`, :class:`Goal`, :class:`Tracking`,
:class:`Scenario`) check meaning in their ``__post_init__``, so a scenario built in Python is
held to the same rules as one read from a file. Either way the error is an
:class:`~contiplan.errors.InputError` whose one-line message names the full field path and the
value, e.g. ``robot.segment_lengths[1] = -5.0: must be > 0``. Unknown *top-level* keys are
ignored, so files can carry notes for other tools.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.errors import (
    InputError,
)
from contiplan.planning.potential import PotentialField
from contiplan.robot.kinematics import Robot, tip
from contiplan.scene.obstacles import Scene
from contiplan.validate import configuration_angles, non_negative, positive, vector

#: File suffixes a scenario can have, and so the formats :func:`save_scenario` writes.
SUFFIXES: tuple[str, ...] = (".toml", ".json")


# --------------------------------------------------------------------------------------------
# The scenario's parts
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Goal:
    """Where the tip has to go.

    Attributes:
        position: target point ``P_ta`` [mm], 3 finite numbers.
        tolerance: ``r_th`` [mm], > 0: the goal is reached when the tip is this close.
        angles: optional hint [rad], 2N values: a free configuration whose tip is at the goal
            (suite files write it; a planner that needs a goal configuration can use it).
    """

    position: tuple[float, float, float]
    tolerance: float = 0.5
    angles: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        position = vector("position", self.position)
        if len(position) != 3:
            raise InputError("position", list(position), "needs 3 values [mm]")
        object.__setattr__(self, "position", position)
        object.__setattr__(self, "tolerance", positive("tolerance", self.tolerance, "mm"))
        if self.angles is not None:
            object.__setattr__(self, "angles", vector("angles", self.angles))


@dataclass(frozen=True)
class Tracking:
    """A straight reference line for the tip to follow after reaching the goal.

    The reference is ``x_r(t) = P_ta + direction * step * t / step_time`` for
    ``t = 0 .. steps * step_time`` (paper eq. 21: direction -z, 2.85 mm a step, 70 steps).

    Attributes:
        direction: unit vector, 3 values; normalised here, the zero vector is an error.
        step: distance [mm] per reference step, > 0.
        steps: number of reference steps, >= 1.
        step_time: duration [s] of one reference step, > 0.
    """

    direction: tuple[float, float, float]
    step: float = 2.85
    steps: int = 70
    step_time: float = 1.0

    def __post_init__(self) -> None:
        direction = vector("direction", self.direction)
        if len(direction) != 3:
            raise InputError("direction", list(direction), "needs 3 values")
        norm = math.hypot(*direction)
        if norm == 0.0:
            raise InputError("direction", list(direction), "must not be the zero vector")
        # Renormalising an already unit vector can flip its last bit; leave those alone so
        # that saving and loading a scenario gives back exactly the same numbers.
        if abs(norm - 1.0) > 1e-12:
            direction = tuple(v / norm for v in direction)
        object.__setattr__(self, "direction", direction)
        object.__setattr__(self, "step", positive("step", self.step, "mm"))
        steps = self.steps
        if isinstance(steps, bool) or not isinstance(steps, int | np.integer) or steps < 1:
            raise InputError("steps", steps, "must be an integer >= 1")
        object.__setattr__(self, "steps", int(steps))
        object.__setattr__(self, "step_time", positive("step_time", self.step_time, "s"))


@dataclass(frozen=True)
class Safety:
    """How far the robot keeps from the obstacles.

    Attributes:
        margin: safety margin [mm], >= 0: every returned path and trajectory clears every
            obstacle's ``D + d`` by at least this much (0: merely free).
        source: "given" (a number in the file) or "calibrated" (``margin = "calibrated"``:
            the calibration's held-out error, :func:`calibrated_margin`).
    """

    margin: float = 0.0
    source: str = "given"

    def __post_init__(self) -> None:
        if self.source not in ("given", "calibrated"):
            raise InputError("source", self.source, 'must be "given" or "calibrated"')
        value = self.margin
        if isinstance(value, bool | np.bool_) or not isinstance(value, int | float | np.number):
            raise InputError("margin", value, "must be a number [mm]")
        if not math.isfinite(float(value)) or value < 0:
            raise InputError("margin", float(value), "must be a finite number >= 0 [mm]")
        object.__setattr__(self, "margin", float(value))


@dataclass(frozen=True)
class ArcCalibration:
    """The real-robot model fitted by ``contiplan calibrate --model arc``
    (``[calibration.arc]``: constant-curvature segments bent by their cables' tensions,
    with friction; docs/calibration.md).

    Attributes:
        hole_turn: per segment, its holes turned beyond the robot's layout [deg], N values.
        hole_offset: per cable, its hole's angle off its segment's layout [deg], nN values
            (empty: none).
        bending_stiffness: per segment, the moment per rad of bend [N mm/rad], in units of
            ``cable_stiffness``, N values > 0.
        cable_offset: per cable, its stretch at a zero command [mm], nN values.
        marker: the tracked point's distance beyond the last disk, along its axis [mm].
        friction: per segment, the play width of its bend [rad], N values >= 0.
        stiffening: per segment, c [1/rad^2] >= 0 of the moment K (1 + c beta^2) beta
            (empty: none).
        cable_stiffness: every cable's stiffness with its drive [N/mm] > 0 (the unit of the
            bending stiffnesses).
    """

    hole_turn: tuple[float, ...]
    bending_stiffness: tuple[float, ...]
    cable_offset: tuple[float, ...]
    friction: tuple[float, ...]
    marker: float = 0.0
    hole_offset: tuple[float, ...] = ()
    stiffening: tuple[float, ...] = ()
    cable_stiffness: float = 1.0

    def __post_init__(self) -> None:
        for name in ("hole_turn", "bending_stiffness", "cable_offset", "friction",
                     "hole_offset", "stiffening"):  # fmt: skip
            object.__setattr__(self, name, vector(name, getattr(self, name)))
        for name in ("bending_stiffness", "friction", "stiffening"):
            values = getattr(self, name)
            low = 0.0 if name != "bending_stiffness" else 1e-300
            for i, v in enumerate(values):
                if v < low:
                    raise InputError(f"{name}[{i}]", v, "must be > 0" if low else "must be >= 0")
        object.__setattr__(self, "marker", vector("marker", [self.marker])[0])
        positive("cable_stiffness", self.cable_stiffness, "N/mm")
        object.__setattr__(self, "cable_stiffness", float(self.cable_stiffness))

    def check(self, robot: Robot) -> None:
        """InputError unless each list has the robot's number of segments or cables."""
        n, c = robot.n_segments, robot.n_cables
        for name, size in (("hole_turn", n), ("bending_stiffness", n), ("friction", n),
                           ("cable_offset", c), ("hole_offset", c), ("stiffening", n)):  # fmt: skip
            values = getattr(self, name)
            if len(values) != size and not (name in ("hole_offset", "stiffening") and not values):
                what = "segment" if size == n else "cable"
                raise InputError(f"calibration.arc.{name}", list(values),
                                 f"needs {size} values (one per {what} of the robot)")  # fmt: skip


@dataclass(frozen=True)
class Calibration:
    """Where the robot stands in the frame its tip is measured in (``[calibration]``).

    A tracker (optical, electromagnetic) measures the tip in a frame of its own; planning,
    obstacles and the physics model stay in the robot's base frame. A point ``p`` of the
    base frame is at ``R p + base_position`` in the measuring frame, ``R`` the rotation of
    ``base_rotation``. ``contiplan calibrate`` fits the position and the base's tilt (the
    rotation about the base's x and y axes); the turn about its z axis is taken as given,
    since turning every segment's holes (``robot.hole_turn``) looks the same to a tracker.

    Attributes:
        base_position: the base frame's origin in the measuring frame [mm], 3 values.
        base_rotation: the base frame's orientation in the measuring frame, a unit
            quaternion [w, x, y, z] (normalised here).
        level: True when the measuring frame's z axis points straight up: then a tilt of
            the base is a tilt against gravity too, and calibration turns
            ``physics.gravity`` (given in the base frame) with it. False (the default):
            the measuring frame's orientation says nothing about gravity.
        arc: the real-robot model ``calibrate --model arc`` fitted, or None.
        held_out_p99_mm: the 99th percentile of the calibrated model's tip error on the
            held-out recordings [mm] (what ``[safety] margin = "calibrated"`` builds on), or
            None.
        tracker_noise_mm: the tracker's noise [mm] (per tip, as a distance), or None.
    """

    base_position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    base_rotation: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    level: bool = False
    arc: ArcCalibration | None = None
    held_out_p99_mm: float | None = None
    tracker_noise_mm: float | None = None

    def __post_init__(self) -> None:
        position = vector("base_position", self.base_position)
        if len(position) != 3:
            raise InputError("base_position", list(position), "needs 3 values [mm]")
        object.__setattr__(self, "base_position", position)
        rotation = vector("base_rotation", self.base_rotation)
        norm = math.sqrt(sum(v * v for v in rotation))
        if len(rotation) != 4 or abs(norm - 1.0) > 1e-6:
            raise InputError("base_rotation", list(rotation),
                             "must be a unit quaternion [w, x, y, z]")  # fmt: skip
        if abs(norm - 1.0) > 1e-12:
            rotation = tuple(v / norm for v in rotation)
        object.__setattr__(self, "base_rotation", rotation)
        if not isinstance(self.level, bool | np.bool_):
            raise InputError("level", self.level, "must be true or false")
        object.__setattr__(self, "level", bool(self.level))
        if self.arc is not None and not isinstance(self.arc, ArcCalibration):
            raise InputError("arc", self.arc, "must be an ArcCalibration or None")
        for name in ("held_out_p99_mm", "tracker_noise_mm"):
            value = getattr(self, name)
            if value is not None:
                value = vector(name, [value])[0]
                if value < 0:
                    raise InputError(name, value, "must be >= 0 [mm]")
                object.__setattr__(self, name, value)

    @property
    def rotation(self) -> NDArray[np.float64]:
        """``R``, the base frame's axes in the measuring frame, shape (3, 3)."""
        w, x, y, z = self.base_rotation
        return np.array([
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ])  # fmt: skip

    def to_measuring(self, points: ArrayLike) -> NDArray[np.float64]:
        """Points [mm] of the base frame, shape (..., 3), in the measuring frame."""
        return np.asarray(points, dtype=float) @ self.rotation.T + np.asarray(self.base_position)


@dataclass(frozen=True)
class Scenario:
    """A complete planning scenario: robot, start, goal, obstacles and settings.

    Attributes:
        name: the scenario's name (used in reports and benchmark tables).
        robot: the robot.
        start: start configuration [rad], 2N values inside the robot's limits. A start in
            collision is allowed here: planners report it as a failure, not as bad input.
        goal: the goal.
        scene: the obstacles.
        field: gains of the potential field (``[potential]``; defaults of
            :class:`PotentialField` when absent).
        planner: the ``[planner]`` table as given (``name``, ``seed``, planner options);
            ``{}`` when absent.
        tracking: the ``[tracking]`` reference line, or None.
        physics: the ``[physics]`` table as given; ``{}`` when absent.
        source: the file path, or the built-in scenario's name, or ``"<dict>"``.
        description: an optional one-line description.
        safety: the ``[safety]`` table (the safety margin).
        calibration: the ``[calibration]`` table (where the robot stands in the frame its
            tip is measured in), or None.
    """

    name: str
    robot: Robot
    start: tuple[float, ...]
    goal: Goal
    scene: Scene
    field: PotentialField
    planner: dict[str, Any]
    tracking: Tracking | None
    physics: dict[str, Any]
    source: str
    description: str = ""
    safety: Safety = Safety()
    calibration: Calibration | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise InputError("name", self.name, "must be a non-empty string")
        for attr, kind in (
            ("robot", Robot),
            ("goal", Goal),
            ("scene", Scene),
            ("field", PotentialField),
            ("safety", Safety),
        ):
            if not isinstance(getattr(self, attr), kind):
                raise InputError(attr, getattr(self, attr), f"must be a {kind.__name__}")
        if self.tracking is not None and not isinstance(self.tracking, Tracking):
            raise InputError("tracking", self.tracking, "must be a Tracking or None")
        if self.calibration is not None and not isinstance(self.calibration, Calibration):
            raise InputError("calibration", self.calibration, "must be a Calibration or None")
        if self.calibration is not None and self.calibration.arc is not None:
            self.calibration.arc.check(self.robot)
        start = self._configuration("start.angles", self.start)
        object.__setattr__(self, "start", start)
        if self.goal.angles is not None:
            angles = self._configuration("goal.angles", self.goal.angles)
            reached = np.asarray(tip(self.robot, angles))
            miss = float(np.linalg.norm(reached - np.asarray(self.goal.position)))
            if miss > self.goal.tolerance:
                raise InputError(
                    "goal.angles",
                    list(angles),
                    f"their tip {_fmt_point(reached)} is {miss:.4g} mm from goal.position, "
                    f"more than goal.tolerance = {self.goal.tolerance:g}",
                )
        for attr in ("planner", "physics"):
            table = getattr(self, attr)
            if not isinstance(table, Mapping):
                raise InputError(attr, table, "must be a table")
            # Own copies: the dataclass is frozen, so its tables should not change under it.
            object.__setattr__(self, attr, copy.deepcopy(dict(table)))
        if not isinstance(self.description, str):
            raise InputError("description", self.description, "must be a string")

    def _configuration(self, name: str, values: object) -> tuple[float, ...]:
        """``values`` as a configuration (dof finite values) inside the robot's limits, or
        InputError."""
        q = self.robot.check_configuration(vector(name, values), name)
        configuration_angles(name, q, self.robot.stage)  # the stage's s [mm] is no angle
        for j, (v, lo, hi) in enumerate(zip(q, self.robot.lower, self.robot.upper, strict=True)):
            if not lo <= v <= hi:
                raise InputError(f"{name}[{j}]", float(v), f"outside the limits [{lo}, {hi}]")
        return tuple(float(v) for v in q)


@dataclass(frozen=True)
class MarginChoice:
    """The safety margin a plan uses and where it comes from.

    Attributes:
        value: the margin [mm], or None for the scenario's ``[safety]`` margin as it is.
        source: "option" (given to the command), "scenario" (the file's number) or
            "calibrated" (the calibration's held-out error and the tracker's noise).
        basis: for "calibrated", its parts [mm] (``held_out_p99_mm``, ``tracker_noise_mm``);
            None otherwise.
    """

    value: float | None
    source: str
    basis: dict[str, float] | None = None


def choose_margin(scenario: Scenario, given: str | float | None, field: str) -> MarginChoice:
    """The margin ``given`` asks for (a number [mm], "calibrated", or None: the scenario's);
    InputError naming ``field`` for anything else."""
    calibrated = given == "calibrated" or (given is None and scenario.safety.source == "calibrated")
    if calibrated:
        c = scenario.calibration
        value = calibrated_margin(c, field if given is not None else "safety.margin")
        assert c is not None and c.held_out_p99_mm is not None and c.tracker_noise_mm is not None
        basis = {"held_out_p99_mm": c.held_out_p99_mm, "tracker_noise_mm": c.tracker_noise_mm}
        return MarginChoice(value, "calibrated", basis)
    if given is None:
        return MarginChoice(None, "scenario")
    if isinstance(given, bool):
        raise InputError(field, given, 'must be a number [mm] or "calibrated"')
    try:
        value = float(given)
    except ValueError:
        raise InputError(field, given, 'must be a number [mm] or "calibrated"') from None
    return MarginChoice(non_negative(field, value, "mm"), "option")


def calibrated_margin(calibration: Calibration | None, field: str = "safety.margin") -> float:
    """The margin [mm] a calibration measured: its held-out 99th-percentile tip error plus
    the tracker's noise (a prediction that far off on held-out data, measured by a tracker
    that far off). InputError naming ``field`` when the calibration does not say."""
    held = None if calibration is None else calibration.held_out_p99_mm
    noise = None if calibration is None else calibration.tracker_noise_mm
    if held is None or noise is None:
        raise InputError(field, "calibrated",
                         "needs [calibration] held_out_p99_mm and tracker_noise_mm: "
                         "calibrate with `contiplan calibrate --model arc --validate "
                         "HELD_OUT.csv`")  # fmt: skip
    return held + noise


def _fmt_point(p: np.ndarray) -> str:
    return "[" + ", ".join(f"{float(v):.4f}" for v in p) + "]"
