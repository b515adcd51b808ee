"""Independent checks of planner output: numpy FK, dense sampling, no compiled kernels."""

from __future__ import annotations

import numpy as np

from contiplan import Robot, Scene, tip

#: Largest joint step [rad] between two checked configurations of an edge.
JOINT_STEP = 0.002


def dense(path: np.ndarray, step: float = JOINT_STEP) -> np.ndarray:
    """The path's straight edges sampled so no joint moves more than ``step`` [rad]."""
    path = np.atleast_2d(path)
    pieces = []
    for a, b in zip(path[:-1], path[1:], strict=True):
        count = max(1, int(np.ceil(np.abs(b - a).max() / step)))
        pieces.append(a + np.linspace(0.0, 1.0, count + 1)[:-1, None] * (b - a))
    pieces.append(path[-1:])
    return np.concatenate(pieces)


def path_min_clearance(robot: Robot, scene: Scene, path: np.ndarray) -> float:
    """Lowest clearance [mm] over a dense sampling of the path's edges (numpy FK)."""
    samples = dense(path)
    return float(np.min(scene.clearance(robot, samples))) if scene.obstacles else np.inf


def assert_path_free(robot: Robot, scene: Scene, path: np.ndarray) -> None:
    """The path stays within the joint limits and clear of every obstacle, edges included."""
    path = np.atleast_2d(path)
    assert np.all(path >= robot.lower - 1e-12) and np.all(path <= robot.upper + 1e-12)
    assert path_min_clearance(robot, scene, path) > 0.0


def assert_reaches(robot: Robot, goal: np.ndarray, q: np.ndarray, tolerance: float) -> None:
    assert np.linalg.norm(tip(robot, q) - goal) <= tolerance
