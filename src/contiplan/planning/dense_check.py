"""Independent re-checks of results: the body sampled densely, with numpy forward kinematics.

Nothing here shares code with the planners' collision model: no compiled kernel, no closed
form, no motion bound. A trajectory is sampled in time so that no joint moves more than
``joint_step`` [rad] between samples; at each sample the backbone is sampled along every
piece (:func:`contiplan.robot.backbone.backbone_samples`, forward kinematics only) and every
point's distance to every obstacle is taken. What it finds is evidence, not proof (a dense
grid has blind spots between its points); the certified check is the proof, and this is the
second opinion that a benchmark or a test quotes.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.planning.trajectory import joint_units
from contiplan.robot.backbone import backbone_samples
from contiplan.robot.kinematics import Robot, disk_centers
from contiplan.robot.shaft import shaft_points
from contiplan.scene.obstacles import Scene

#: Largest joint step [rad] between two re-checked configurations.
JOINT_STEP = 0.002
#: Points per piece (disk to disk) of the sampled backbone.
PER_PIECE = 8
#: Configurations per vectorised chunk (bounds the memory of a long trajectory).
CHUNK = 1000
#: Spacing [mm] of the samples along an insertion stage's shaft.
SHAFT_SPACING = 1.0


def sampled_clearance(robot: Robot, scene: Scene, q: ArrayLike) -> NDArray[np.float64]:
    """Clearance [mm], shape (n,), of configurations q (n, dof) from sampled points: the disk
    centres (``collision = "disks"``) or points along the whole backbone (``"body"``), and
    an insertion stage's shaft."""
    q = np.atleast_2d(robot.check_configuration(q))
    out = np.full(len(q), np.inf)
    if not (scene.obstacles or scene.shapes or robot.self_collision):
        return out
    for start in range(0, len(q), CHUNK):
        part = q[start : start + CHUNK]
        if robot.collision == "disks":
            points = disk_centers(robot, part)
        else:
            points = backbone_samples(robot, part, PER_PIECE)
        lowest = _gaps(scene, points).min(axis=1)
        if robot.self_collision:
            lowest = np.minimum(lowest, _self_gaps(robot, points) - robot.body_radius)
        out[start : start + CHUNK] = lowest - robot.body_radius
    if robot.stage:
        for i, s in enumerate(robot.insertion_of(q)):
            shaft = shaft_points(robot, float(s), SHAFT_SPACING)
            if len(shaft):
                out[i] = min(out[i], float(_gaps(scene, shaft[None])[0].min()) - robot.body_radius)
    return out


def _gaps(scene: Scene, points: NDArray) -> NDArray:
    """Distance [mm] from points (n, P, 3) to the nearest obstacle surface, shape (n, P)."""
    lowest = np.full(points.shape[:2], np.inf)
    if scene.obstacles:
        gaps = np.linalg.norm(points[:, :, None, :] - scene.centers, axis=-1) - scene.radii
        lowest = gaps.min(axis=2)
    for shape in scene.shapes:
        flat = shape.lower_distance(points.reshape(-1, 3)).reshape(points.shape[:2])
        lowest = np.minimum(lowest, flat)
    return lowest


def _self_gaps(robot: Robot, points: NDArray) -> NDArray:
    """Per configuration, the smallest distance [mm] between sampled backbone points of
    segments two or more apart, shape (n,) (points (n, P, 3) as backbone_samples gives,
    base first, the same count per segment)."""
    n_seg = robot.n_segments
    per = (points.shape[1] - 1) // n_seg
    segment = np.minimum(np.arange(points.shape[1]) // per, n_seg - 1)
    best = np.full(points.shape[0], np.inf)
    for i in range(n_seg):
        for o in range(i + 2, n_seg):
            a, b = points[:, segment == i], points[:, segment == o]
            gap = np.linalg.norm(a[:, :, None, :] - b[:, None, :, :], axis=-1).min(axis=(1, 2))
            best = np.minimum(best, gap)
    return best


def dense_path(
    path: ArrayLike, step: float = JOINT_STEP, units: ArrayLike | None = None
) -> NDArray[np.float64]:
    """A waypoint path (n, dof) with its straight edges cut so no joint moves more than
    ``step`` [rad] between consecutive configurations (a coordinate counted in its
    ``units``, :func:`contiplan.planning.trajectory.joint_units`: a stage's s in robot lengths)."""
    path = np.atleast_2d(np.asarray(path, dtype=float))
    scale = 1.0 if units is None else np.asarray(units, dtype=float)
    edges = np.diff(path, axis=0)  # (n - 1, dof)
    if not len(edges):
        return path.copy()
    moves = (np.abs(edges) / scale).max(axis=1)
    counts = np.maximum(1, np.ceil(moves / step)).astype(np.intp)
    edge = np.repeat(np.arange(len(edges)), counts)
    first = np.cumsum(counts) - counts  # each edge's first row
    # i / count as np.linspace(0, 1, count + 1) has it: i * (1 / count)
    fraction = (np.arange(len(edge)) - first[edge]) * (1.0 / counts[edge])
    inner = path[:-1][edge] + fraction[:, None] * edges[edge]
    return np.concatenate([inner, path[-1:]])


def dense_times(
    trajectory, step: float = JOINT_STEP, units: ArrayLike | None = None
) -> NDArray[np.float64]:
    """Times [s] along a trajectory (anything with ``times``, ``velocity`` and ``duration``)
    so that no joint moves more than about ``step`` [rad] between them (``units`` as for
    :func:`dense_path`)."""
    scale = 1.0 if units is None else np.asarray(units, dtype=float)
    speed = float((np.abs(trajectory.velocity(trajectory.times(400))) / scale).max())
    count = max(2, math.ceil(1.25 * speed * trajectory.duration / step) + 1)
    return trajectory.times(count)


def path_clearance(robot: Robot, scene: Scene, path: ArrayLike) -> float:
    """Lowest sampled clearance [mm] along a waypoint path's straight edges."""
    return float(sampled_clearance(robot, scene, dense_path(path, units=joint_units(robot))).min())


def trajectory_clearance(robot: Robot, scene: Scene, trajectory) -> float:
    """Lowest sampled clearance [mm] along a timed trajectory."""
    q = trajectory.angles(dense_times(trajectory, units=joint_units(robot)))
    return float(sampled_clearance(robot, scene, q).min())


def timed_clearance(
    robot: Robot,
    scene: Scene,
    times: ArrayLike,
    angles: ArrayLike,
    joint_step: float = JOINT_STEP,
    travel: float = 0.25,
) -> float:
    """Lowest sampled clearance [mm] of a timed motion among moving obstacles.

    The motion is ``angles`` (n, dof) at ``times`` (n,) [s], straight in joint space in
    between (as a robot following those commands moves). Each step is cut so that no joint
    moves more than ``joint_step`` [rad] (a stage's s in robot lengths) and no obstacle more
    than ``travel`` [mm] between samples, and each sample, an insertion stage's shaft
    included, is taken against the obstacles where they truly are then.
    """
    t = np.asarray(times, dtype=float).reshape(-1)
    q = np.atleast_2d(np.asarray(angles, dtype=float))
    speed = scene.max_speed
    units = joint_units(robot)
    scale = 1.0 if units is None else units
    dense_t, dense_q = [t[:1]], [q[:1]]
    for i in range(len(t) - 1):
        dq = float((np.abs(q[i + 1] - q[i]) / scale).max())
        count = max(1, math.ceil(dq / joint_step), math.ceil(speed * (t[i + 1] - t[i]) / travel))
        w = np.linspace(0.0, 1.0, count + 1)[1:]
        dense_t.append(t[i] + w * (t[i + 1] - t[i]))
        dense_q.append(q[i] + w[:, None] * (q[i + 1] - q[i]))
    all_t, all_q = np.concatenate(dense_t), np.concatenate(dense_q)
    if not scene.obstacles:
        return math.inf
    lowest = math.inf
    for start in range(0, len(all_t), CHUNK):
        part_t, part_q = all_t[start : start + CHUNK], all_q[start : start + CHUNK]
        if robot.collision == "disks":
            points = disk_centers(robot, part_q)
        else:
            points = backbone_samples(robot, part_q, PER_PIECE)
        centers = np.stack([_true_centers(o, part_t) for o in scene.obstacles], axis=1)
        gaps = np.linalg.norm(points[:, :, None, :] - centers[:, None, :, :], axis=-1)
        gaps -= scene.radii + robot.body_radius
        lowest = min(lowest, float(gaps.min()))
        for s, at in zip(robot.insertion_of(part_q), centers, strict=True):  # the shafts
            shaft = shaft_points(robot, float(s), SHAFT_SPACING)
            if len(shaft):
                gap = np.linalg.norm(shaft[:, None, :] - at[None], axis=-1) - scene.radii
                lowest = min(lowest, float(gap.min()) - robot.body_radius)
    return lowest


def _true_centers(obstacle, t: NDArray) -> NDArray:
    """The obstacle's centre [mm], shape (n, 3), at times t (n,) [s]."""
    if obstacle.motion is None:
        return np.broadcast_to(np.asarray(obstacle.center, dtype=float), (len(t), 3))
    return obstacle.motion.position(obstacle.center, t)
