"""Independent checks of planner output: numpy FK, dense sampling, no compiled kernels and no
closed-form distances (:mod:`contiplan.audit`: the body sampled along its axis, SPEC §11)."""

from __future__ import annotations

import numpy as np

from contiplan import Robot, Scene, tip
from contiplan.audit import path_clearance as path_min_clearance
from contiplan.audit import sampled_clearance

__all__ = ["assert_path_free", "assert_reaches", "path_min_clearance", "sampled_clearance"]


def assert_path_free(robot: Robot, scene: Scene, path: np.ndarray) -> None:
    """The path stays within the joint limits and clear of every obstacle, edges included."""
    path = np.atleast_2d(path)
    assert np.all(path >= robot.lower - 1e-12) and np.all(path <= robot.upper + 1e-12)
    assert path_min_clearance(robot, scene, path) > 0.0


def assert_reaches(robot: Robot, goal: np.ndarray, q: np.ndarray, tolerance: float) -> None:
    assert np.linalg.norm(tip(robot, q) - goal) <= tolerance
