"""Independent checks of planner output: numpy FK, dense sampling, no compiled kernels and no
closed-form distances (:mod:`contiplan.planning.dense_check`: the body sampled along its axis, SPEC
§11)."""

from __future__ import annotations

import numpy as np

from contiplan import Robot, Scene, tip
from contiplan.planning.dense_check import path_clearance as path_min_clearance
from contiplan.planning.dense_check import sampled_clearance

__all__ = [
    "assert_path_free",
    "assert_reaches",
    "assert_same_data",
    "insertion_demo",
    "path_min_clearance",
    "sampled_clearance",
]


def assert_path_free(robot: Robot, scene: Scene, path: np.ndarray) -> None:
    """The path stays within the joint limits and clear of every obstacle, edges included."""
    path = np.atleast_2d(path)
    assert np.all(path >= robot.lower - 1e-12) and np.all(path <= robot.upper + 1e-12)
    assert path_min_clearance(robot, scene, path) > 0.0


def assert_reaches(robot: Robot, goal: np.ndarray, q: np.ndarray, tolerance: float) -> None:
    assert np.linalg.norm(tip(robot, q) - goal) <= tolerance


def assert_same_data(made: object, shipped: object, atol: float, where: str = "") -> None:
    """``made`` and ``shipped`` (JSON-like: dicts, lists, strings, numbers) have the same
    structure, the same strings and integers, and floats within ``atol``.

    Shipped data is checked against a fresh draw of its definition this way, not byte for
    byte: numpy's results may differ in the last bits from one CPU (its SIMD paths) or build
    to another, and what must hold is that the draw is the same one, not the same bits.
    """
    if isinstance(made, dict) and isinstance(shipped, dict):
        assert made.keys() == shipped.keys(), (where, sorted(made), sorted(shipped))
        for key in made:
            assert_same_data(made[key], shipped[key], atol, f"{where}.{key}")
    elif isinstance(made, list | tuple) and isinstance(shipped, list | tuple):
        assert len(made) == len(shipped), (where, len(made), len(shipped))
        for i, (a, b) in enumerate(zip(made, shipped, strict=True)):
            assert_same_data(a, b, atol, f"{where}[{i}]")
    elif isinstance(made, float) or isinstance(shipped, float):
        assert abs(float(made) - float(shipped)) <= atol, (where, made, shipped)
    else:
        assert made == shipped, (where, made, shipped)


def insertion_demo(low: float = 0.0) -> str:
    """A scenario (TOML) of a robot on an insertion stage [low, 150] mm: two 100 mm segments
    straight at s = 0, a goal 300 mm up (beyond the segments' reach: only the stage gets
    there) and one sphere beside the way."""
    return f"""\
name = "insertion-demo"
[robot]
segment_lengths = [100.0, 100.0]
disks_per_segment = 5
body_radius = 5.0
cable_radius = 4.0
insertion = [{low}, 150.0]
[start]
angles = [0.0, 0.0, 0.0, 0.0, 0.0]
[goal]
position = [80.0, 0.0, 300.0]
[[obstacles]]
center = [40.0, 0.0, 200.0]
radius = 10.0
"""
