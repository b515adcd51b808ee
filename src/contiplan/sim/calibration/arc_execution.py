"""A plan executed on a scenario's calibrated real-robot model (``[calibration.arc]``).

The planner plans configurations of the robot's arcs; the real robot is driven by cable
commands. :func:`compensated_commands` finds, for each planned configuration, the commands
under which the calibrated model rests exactly there (its cables all taut: the moments the
segments need, shared among their cables by a non-negative least squares over tensions on
top of a small floor). :func:`execute` then sends those commands to the model in order
(its friction lags behind them), and checks the body it predicts against the obstacles
independently of the planner: the backbone sampled along each arc, every sphere's distance
less its radius and the body's.

What the model does not know (its held-out error) is what the calibrated margin is for.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import nnls

from contiplan.errors import InputError
from contiplan.io.scenario import Scenario
from contiplan.robot.kinematics import Robot, segment_transform
from contiplan.sim.calibration.arc_model import hole_angles
from contiplan.sim.calibration.arc_scenario import held_shapes, scenario_parameters
from contiplan.sim.calibration.arc_statics import SOFT_MM, routing

#: Every cable's least stretch under the compensated commands [mm]: taut, beyond the
#: slack edge's blend.
FLOOR_MM = 4 * SOFT_MM
#: Backbone points per segment of the clearance check.
POINTS_PER_SEGMENT = 24


@dataclass(frozen=True)
class ArcExecution:
    """A plan's configurations executed on the calibrated model.

    Attributes:
        commands: the compensated cable commands [mm], (S, nN), + = shortened.
        held: the configurations the model holds [rad], (S, 2N), friction included.
        deviation_mm: per sample, the largest distance between the planned and the held
            backbone [mm], (S,).
        clearance_mm: per sample, the body's lowest clearance from the spheres [mm] (its
            radius subtracted; negative: in contact), (S,); inf without obstacles.
        contacts: samples in contact.
    """

    commands: NDArray[np.float64]
    held: NDArray[np.float64]
    deviation_mm: NDArray[np.float64]
    clearance_mm: NDArray[np.float64]
    contacts: int


def bends_of(q: NDArray) -> NDArray[np.float64]:
    """Bending vectors (S, 2N) [rad] of configurations (S, 2N) (beta_1, gamma_1, ...)."""
    b = np.empty_like(q)
    b[:, 0::2] = q[:, 0::2] * np.cos(q[:, 1::2])
    b[:, 1::2] = q[:, 0::2] * np.sin(q[:, 1::2])
    return b


def compensated_commands(scenario: Scenario, q: ArrayLike) -> NDArray[np.float64]:
    """Cable commands [mm] (S, nN) under which the scenario's calibrated model rests at the
    configurations ``q`` (S, 2N) [rad] (module docstring)."""
    robot = scenario.robot
    params = scenario_parameters(scenario)
    configurations = _configurations(robot, q)
    b = bends_of(configurations)
    routes = routing(robot, hole_angles(robot, params))
    n, k = robot.n_segments, params.cable_stiffness
    stiff = np.repeat(np.asarray(params.bending_stiffness), 2)
    extra = np.asarray(params.stiffening or (0.0,) * n) * np.asarray(params.bending_stiffness)
    square = (b.reshape(-1, n, 2) ** 2).sum(2)
    moments = stiff * b + np.repeat(extra * square, 2, axis=1) * b  # what the cables give
    floor = np.full(robot.n_cables, k * FLOOR_MM)
    tensions = np.empty((len(b), robot.n_cables))
    for s, m in enumerate(moments):
        more, _ = nnls(routes.T, m - routes.T @ floor)
        tensions[s] = floor + more
    return tensions / k + b @ routes.T - np.asarray(params.cable_offset)


def backbone(robot: Robot, q: NDArray, per_segment: int = POINTS_PER_SEGMENT) -> NDArray:
    """Backbone points [mm] of configurations (S, 2N) in the base frame, shape
    (S, N * per_segment + 1, 3): each arc sampled evenly, the base first."""
    points = [np.zeros((len(q), 1, 3))]
    frame = np.broadcast_to(np.eye(4), (len(q), 4, 4))
    for i in range(robot.n_segments):
        beta, gamma = q[:, 2 * i], q[:, 2 * i + 1]
        length = robot.straight_lengths[i]
        parts = [frame @ segment_transform(beta, gamma, length * f)
                 for f in np.linspace(0, 1, per_segment + 1)[1:]]  # fmt: skip
        points.append(np.stack([p[:, :3, 3] for p in parts], axis=1))
        frame = parts[-1]
    return np.concatenate(points, axis=1)


def sphere_clearance(scenario: Scenario, points: NDArray) -> NDArray[np.float64]:
    """Per sample, the body's lowest clearance [mm] from the scenario's spheres: points
    (S, P, 3) of its backbone, less each sphere's radius and the body's; inf without
    obstacles. InputError for moving spheres or other shapes (not checked here)."""
    scene = scenario.scene
    if scene.shapes or scene.moving:
        raise InputError("obstacles", scenario.name, "only fixed spheres are checked here")
    lowest = np.full(len(points), np.inf)
    for o in scene.obstacles:
        gap = np.linalg.norm(points - np.asarray(o.center), axis=2).min(axis=1)
        lowest = np.minimum(lowest, gap - o.radius - scenario.robot.body_radius)
    return lowest


def execute(scenario: Scenario, q: ArrayLike) -> ArcExecution:
    """Planned configurations (S, 2N) [rad], in their order, executed on the calibrated
    model with compensated commands, and its body checked (module docstring)."""
    robot = scenario.robot
    planned = _configurations(robot, q)
    commands = compensated_commands(scenario, planned)
    held = held_shapes(scenario, commands)
    wanted, got = backbone(robot, planned), backbone(robot, held)
    deviation = np.linalg.norm(wanted - got, axis=2).max(axis=1)
    clearance = sphere_clearance(scenario, got)
    return ArcExecution(commands, held, deviation, clearance, int((clearance < 0).sum()))


def _configurations(robot: Robot, q: ArrayLike) -> NDArray[np.float64]:
    """Configurations as a float array (S, 2N), or InputError (robots on a stage are not
    modelled here)."""
    if robot.stage:
        raise InputError("robot.insertion", list(robot.insertion or ()),
                         "the calibrated real-robot model has no insertion stage")  # fmt: skip
    out = np.asarray(q, dtype=float)
    if out.ndim != 2 or out.shape[1] != 2 * robot.n_segments or not np.isfinite(out).all():
        raise InputError("configurations", f"shape {out.shape}",
                         f"needs finite rows of {2 * robot.n_segments} angles [rad]")  # fmt: skip
    return out
