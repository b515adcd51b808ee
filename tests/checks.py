"""Independent checks of planner output: numpy FK, dense sampling, no compiled kernels and no
closed-form distances (the body is sampled along its axis, SPEC §11)."""

from __future__ import annotations

import numpy as np

from contiplan import Robot, Scene, disk_centers, tip
from contiplan.backbone import backbone_samples

#: Largest joint step [rad] between two checked configurations of an edge.
JOINT_STEP = 0.002
#: Points per piece (disk to disk) of the sampled backbone.
PER_PIECE = 8


def dense(path: np.ndarray, step: float = JOINT_STEP) -> np.ndarray:
    """The path's straight edges sampled so no joint moves more than ``step`` [rad]."""
    path = np.atleast_2d(path)
    pieces = []
    for a, b in zip(path[:-1], path[1:], strict=True):
        count = max(1, int(np.ceil(np.abs(b - a).max() / step)))
        pieces.append(a + np.linspace(0.0, 1.0, count + 1)[:-1, None] * (b - a))
    pieces.append(path[-1:])
    return np.concatenate(pieces)


def sampled_clearance(robot: Robot, scene: Scene, q: np.ndarray) -> np.ndarray:
    """Clearance [mm], shape (n,), of configurations q (n, 2N): of the disk centres, or of
    points along the whole backbone for the body model."""
    if not scene.obstacles:
        return np.full(len(q), np.inf)
    if robot.collision == "disks":
        points = disk_centers(robot, q)
    else:
        points = backbone_samples(robot, q, PER_PIECE)
    out = np.empty(len(q))
    for start in range(0, len(q), 2000):  # in chunks, to keep memory bounded
        chunk = points[start : start + 2000]
        gaps = np.linalg.norm(chunk[:, :, None, :] - scene.centers, axis=-1) - scene.radii
        out[start : start + 2000] = gaps.min(axis=(1, 2)) - robot.body_radius
    return out


def path_min_clearance(robot: Robot, scene: Scene, path: np.ndarray) -> float:
    """Lowest clearance [mm] over a dense sampling of the path's edges (numpy FK)."""
    return float(np.min(sampled_clearance(robot, scene, dense(path))))


def assert_path_free(robot: Robot, scene: Scene, path: np.ndarray) -> None:
    """The path stays within the joint limits and clear of every obstacle, edges included."""
    path = np.atleast_2d(path)
    assert np.all(path >= robot.lower - 1e-12) and np.all(path <= robot.upper + 1e-12)
    assert path_min_clearance(robot, scene, path) > 0.0


def assert_reaches(robot: Robot, goal: np.ndarray, q: np.ndarray, tolerance: float) -> None:
    assert np.linalg.norm(tip(robot, q) - goal) <= tolerance
