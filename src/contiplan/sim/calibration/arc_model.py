"""A real robot's model for calibration: its parameters and the tips it predicts.

The mechanics are :mod:`.arc_statics`' (constant-curvature segments bent by the cables'
tensions, friction as a play on each segment's bend); what a tracker sees is the tip of
the arcs (:func:`contiplan.robot.kinematics.segment_transform`), a marker ``marker`` [mm]
further along the last disk's axis, in the tracker's frame: a point p of the base frame is
at ``R p + base_position`` there, R the base's tilt (a turn about x, then about the turned
y, as ``[calibration] base_tilt`` of :mod:`.parameters`). The turn about the base's axis is
not a parameter: turning every hole by one angle looks the same to a tracker, so
``hole_turn`` carries it.

Only the ratio of the stiffnesses shows in the tip: the cables' ``cable_stiffness`` is the
unit the bending stiffnesses are fitted in (1 N/mm unless the drive's is known).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.errors import InputError
from contiplan.robot.cables import cable_angles
from contiplan.robot.kinematics import Robot, segment_transform
from contiplan.sim.calibration.arc_statics import Rest, hysteresis, rest_bends, routing
from contiplan.sim.calibration.parameters import rotation_matrix, tilt_rotation

#: The fields of :class:`ArcParameters` that hold several values.
VECTORS = ("base_position", "base_tilt", "hole_turn", "bending_stiffness", "cable_offset",
           "friction", "hole_offset", "stiffening")  # fmt: skip


@dataclass(frozen=True)
class ArcParameters:
    """The fitted quantities of the model (module docstring).

    Attributes:
        base_position: the base's origin in the tracker's frame [mm], 3 values.
        base_tilt: the base's tilt [deg] about its x, then its y axis, 2 values.
        hole_turn: per segment, how far its cables' holes are turned from the robot's
            ``cable_angles`` layout [deg], N values.
        bending_stiffness: per segment, K_i [N mm/rad] (the moment per rad of bend; the
            backbone's EI is ``K_i L_i`` [N mm^2]), N values > 0.
        cable_offset: per cable, its stretch at a zero command [mm] (pretension over the
            cable stiffness, less its slack), nN values in the cables' order.
        marker: the tracked point's distance beyond the last disk's centre, along its
            axis [mm].
        friction: per segment, the play width of its bending vector [rad], N values >= 0.
        hole_offset: per cable, its hole's angle off its segment's layout [deg], nN values
            (holes drilled or threaded unevenly; empty: none).
        stiffening: per segment, c_i [1/rad^2] >= 0 of the moment ``K (1 + c beta^2) beta``
            (empty: none, a linear backbone).
        cable_stiffness: k of every cable with its drive [N/mm], > 0: the unit of the
            bending stiffnesses (not fitted).
    """

    base_position: tuple[float, ...]
    base_tilt: tuple[float, ...]
    hole_turn: tuple[float, ...]
    bending_stiffness: tuple[float, ...]
    cable_offset: tuple[float, ...]
    marker: float
    friction: tuple[float, ...]
    hole_offset: tuple[float, ...] = ()
    stiffening: tuple[float, ...] = ()
    cable_stiffness: float = field(default=1.0)

    def __post_init__(self) -> None:
        for name in VECTORS:
            values = tuple(float(v) for v in getattr(self, name))
            if not all(np.isfinite(values)):
                raise InputError(name, list(values), "must be finite numbers")
            object.__setattr__(self, name, values)
        if len(self.base_position) != 3 or len(self.base_tilt) != 2:
            raise InputError("base_position, base_tilt",
                             [list(self.base_position), list(self.base_tilt)],
                             "need 3 and 2 values")  # fmt: skip
        if min(self.bending_stiffness, default=1.0) <= 0:
            raise InputError("bending_stiffness", list(self.bending_stiffness), "must be > 0")
        for name in ("friction", "stiffening"):
            if min(getattr(self, name), default=0.0) < 0:
                raise InputError(name, list(getattr(self, name)), "must be >= 0")
        if not self.cable_stiffness > 0:
            raise InputError("cable_stiffness", self.cable_stiffness, "must be > 0 [N/mm]")

    @classmethod
    def nominal(cls, robot: Robot, cable_stiffness: float = 1.0) -> ArcParameters:
        """A start for a fit: the base at the tracker's origin, holes as drawn, cables
        just taut, no friction, each segment as stiff as one taut cable's lever pair."""
        n = robot.n_segments
        lever = cable_stiffness * robot.segment_cable_radii**2
        return cls(base_position=(0.0, 0.0, 0.0), base_tilt=(0.0, 0.0), hole_turn=(0.0,) * n,
                   bending_stiffness=tuple(lever), cable_offset=(0.0,) * robot.n_cables,
                   marker=0.0, friction=(0.0,) * n, cable_stiffness=cable_stiffness)  # fmt: skip

    def check(self, robot: Robot) -> None:
        """InputError unless the parameters have the robot's number of segments and cables."""
        n = robot.n_segments
        for name, size in (("hole_turn", n), ("bending_stiffness", n), ("friction", n),
                           ("cable_offset", robot.n_cables), ("hole_offset", robot.n_cables),
                           ("stiffening", n)):  # fmt: skip
            if len(getattr(self, name)) != size and not (
                name in ("hole_offset", "stiffening") and not getattr(self, name)
            ):
                raise InputError(name, list(getattr(self, name)),
                                 f"needs {size} values for this robot")  # fmt: skip

    @property
    def rotation(self) -> NDArray[np.float64]:
        """R, the base's orientation in the tracker's frame, shape (3, 3)."""
        return rotation_matrix(tilt_rotation(self.base_tilt))


def hole_angles(robot: Robot, params: ArcParameters) -> NDArray[np.float64]:
    """Every cable's hole angle [rad], shape (nN,): the robot's, each segment's turned by
    ``hole_turn``, each cable's by its ``hole_offset``."""
    turn = np.repeat(np.asarray(params.hole_turn), robot.cables_per_segment)
    if params.hole_offset:
        turn = turn + np.asarray(params.hole_offset)
    return cable_angles(robot) + np.radians(turn)


def rest(robot: Robot, params: ArcParameters, commands: ArrayLike,
         start: NDArray[np.float64] | None = None) -> Rest:  # fmt: skip
    """The segments' bending vectors at rest [rad], (S, 2N), for commands (S, nN) [mm]."""
    params.check(robot)
    u = check_commands(robot, commands)
    routes = routing(robot, hole_angles(robot, params))
    offsets = np.asarray(params.cable_offset)
    stiffening = np.asarray(params.stiffening) if params.stiffening else None
    return rest_bends(routes, np.asarray(params.bending_stiffness), params.cable_stiffness,
                      offsets, u, start, stiffening)  # fmt: skip


def held_bends(params: ArcParameters, bends: NDArray[np.float64]) -> NDArray[np.float64]:
    """The bending vectors [rad] (S, 2N) the robot holds, friction included, for rest
    poses in the order commanded."""
    if not any(params.friction):
        return bends
    return hysteresis(bends, np.asarray(params.friction))


def tips_of_bends(robot: Robot, params: ArcParameters, bends: NDArray[np.float64]) -> NDArray:
    """The tracked point [mm] in the tracker's frame, shape (S, 3), of bending vectors
    (S, 2N) [rad]."""
    bx, by = bends[:, 0::2], bends[:, 1::2]
    local = segment_transform(np.hypot(bx, by), np.arctan2(by, bx), robot.straight_lengths)
    frame = local[:, 0]
    for i in range(1, robot.n_segments):
        frame = frame @ local[:, i]
    point = frame[:, :3, 3] + frame[:, :3, 2] * params.marker
    return point @ params.rotation.T + np.asarray(params.base_position)


def predict(robot: Robot, params: ArcParameters, commands: ArrayLike) -> NDArray[np.float64]:
    """The tracked tip [mm] in the tracker's frame, shape (S, 3), for cable commands
    (S, nN) [mm] in the cables' order (+ = shortened), given in the order they were sent
    (friction depends on it). Raises RuntimeError when a rest pose does not converge."""
    settled = rest(robot, params, commands)
    if not settled.converged.all():
        bad = int(np.flatnonzero(~settled.converged)[0])
        raise RuntimeError(f"the rest pose of command row {bad} did not converge")
    return tips_of_bends(robot, params, held_bends(params, settled.bends))


def check_commands(robot: Robot, commands: ArrayLike) -> NDArray[np.float64]:
    """The commands as a finite float array (S, nN), or InputError naming the problem."""
    u = np.asarray(commands, dtype=float)
    if u.ndim != 2 or u.shape[1] != robot.n_cables:
        need = f"needs shape (samples, {robot.n_cables}): one column per cable"
        raise InputError("commands", f"shape {u.shape}", need)
    bad = np.argwhere(~np.isfinite(u))
    if len(bad):
        row, col = bad[0]
        raise InputError(f"commands[{row}, {col}]", u[row, col], "must be a finite number [mm]")
    return u
