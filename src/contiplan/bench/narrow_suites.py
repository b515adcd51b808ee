"""Narrow-passage suites: the built-in ``narrow-100``, solvable only with exact clearances.

Each scenario is a robot of 2 or 3 segments with a free start and goal configuration, and a
*witness*: the straight joint-space motion from the start to the goal configuration (kept
as ``goal.angles``). Boxes and capsules are placed beside the body along the witness, each
at a known clearance of 0.3 to 2 mm from it: an obstacle is put beside a point of the body
at some instant of the witness, facing it, then moved along its facing direction until the
witness's lowest clearance to it is the drawn one (to 0.005 mm, by the compiled path scan,
every gap refined). So every scenario is solvable by construction, by a motion that clears
every obstacle by at least 0.3 mm; a checker that gives away a few millimetres (samples of
the body less their spacing) cannot certify it, and may not even call its start free.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from contiplan.bench.suites import read_jsonl
from contiplan.io.scenario import Scenario
from contiplan.io.scenario_files import scenario_from_dict
from contiplan.planning.potential import PotentialField
from contiplan.planning.problem import Problem
from contiplan.robot.backbone import backbone_samples
from contiplan.robot.kinematics import Robot, tip
from contiplan.scene.obstacles import Scene
from contiplan.scene.shapes import Box, Capsule, Shape


@dataclass(frozen=True)
class NarrowSpec:
    """What a narrow-passage suite is made of.

    Attributes:
        segments: the segment counts N to draw from.
        obstacles: (fewest, most) obstacles per scenario.
        gap: (smallest, largest) clearance [mm] of each obstacle from the witness motion.
        segment_length, body_radius, cable_radius: L_i, d and r [mm].
        disks_per_segment: k.
        max_bend: largest |beta| [rad] of the goal configuration.
        tolerance: goal tolerance [mm].
    """

    segments: tuple[int, ...] = (2, 3)
    obstacles: tuple[int, int] = (2, 5)
    gap: tuple[float, float] = (0.3, 2.0)
    segment_length: float = 250.0
    body_radius: float = 20.0
    cable_radius: float = 15.0
    disks_per_segment: int = 5
    max_bend: float = 1.0
    tolerance: float = 0.5


#: Built-in narrow-passage suites by name: (spec, count, seed).
NARROW_SUITES: dict[str, tuple[NarrowSpec, int, int]] = {
    "narrow-100": (NarrowSpec(), 100, 41),
}


def generate_narrow(spec: NarrowSpec, count: int, seed: int) -> list[Scenario]:
    """``count`` scenarios drawn with ``numpy.random.default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    out: list[Scenario] = []
    while len(out) < count:
        scenario = _draw(spec, rng, f"narrow-{seed}-{len(out):04d}")
        if scenario is not None:
            out.append(scenario)
    return out


def narrow_suite(name: str) -> list[Scenario]:
    """A built-in narrow-passage suite by name, read from its shipped file."""
    from importlib import resources

    resource = resources.files("contiplan").joinpath("data", "suites", f"{name}.jsonl")
    with resources.as_file(resource) as path:
        return read_jsonl(path)


def draw_narrow(name: str, count: int | None = None) -> list[Scenario]:
    """The first ``count`` scenarios (default all) of a built-in narrow suite, drawn from its
    definition: how the shipped file is made, and how a test checks it."""
    spec, total, seed = NARROW_SUITES[name]
    return generate_narrow(spec, total if count is None else min(count, total), seed)


def witness_clearance(scenario: Scenario) -> float:
    """The lowest clearance [mm] of the scenario's witness motion (start to goal.angles)."""
    assert scenario.goal.angles is not None
    problem = _problem(scenario.robot, scenario.scene)
    path = np.stack([np.asarray(scenario.start), np.asarray(scenario.goal.angles)])
    return problem.path_clearance(path)


def _problem(robot: Robot, scene: Scene) -> Problem:
    return Problem(robot, scene, PotentialField(), np.zeros(robot.dof), np.zeros(3))


def _draw(spec: NarrowSpec, rng: np.random.Generator, name: str) -> Scenario | None:
    n = int(rng.choice(spec.segments))
    robot = Robot((spec.segment_length,) * n, spec.disks_per_segment, spec.body_radius,
                  spec.cable_radius)  # fmt: skip
    start = np.zeros(robot.dof)
    start[0::2] = rng.uniform(-0.2, 0.2, n)
    start[1::2] = rng.uniform(-math.pi, math.pi, n)
    goal = np.zeros(robot.dof)
    goal[0::2] = rng.uniform(0.3, spec.max_bend, n) * rng.choice([-1, 1], n)
    goal[1::2] = rng.uniform(-math.pi, math.pi, n)
    wanted = int(rng.integers(spec.obstacles[0], spec.obstacles[1] + 1))
    shapes: list[Shape] = []
    for _ in range(4 * wanted):
        if len(shapes) == wanted:
            break
        placed = _place(spec, robot, start, goal, rng)
        if placed is not None:
            shapes.append(placed)
    if len(shapes) < spec.obstacles[0]:
        return None
    if not _problem(robot, Scene([], shapes)).path_is_free(np.stack([start, goal])):
        return None
    data = {
        "name": name,
        "description": f"narrow passage, N = {n}, {len(shapes)} obstacles 0.3-2 mm from the "
        "straight motion to goal.angles",
        "robot": {"segment_lengths": list(robot.segment_lengths),
                  "disks_per_segment": robot.disks_per_segment,
                  "body_radius": robot.body_radius, "cable_radius": robot.cable_radius},
        "start": {"angles": start.tolist()},
        "goal": {"position": tip(robot, goal).tolist(), "tolerance": spec.tolerance,
                 "angles": goal.tolist()},
        "obstacles": [s.to_dict() for s in shapes],
    }  # fmt: skip
    return scenario_from_dict(data, source=name)


def _place(
    spec: NarrowSpec, robot: Robot, start: NDArray, goal: NDArray, rng: np.random.Generator
) -> Shape | None:
    """An obstacle beside the witness, at a drawn clearance from it; None when the drawn one
    cannot be met (the obstacle would touch another part of the witness first)."""
    t = float(rng.uniform(0.0, 1.0))
    points = backbone_samples(robot, start + t * (goal - start), 4)
    i = int(rng.integers(4, len(points) - 1))  # a point of the body off its base
    p, tangent = points[i], points[i + 1] - points[i - 1]
    tangent /= np.linalg.norm(tangent)
    normal = _perpendicular(tangent, rng.normal(size=3))
    design = _design(rng)
    gap = float(rng.uniform(*spec.gap))
    path = np.stack([start, goal])
    offset = robot.body_radius + gap
    for _ in range(8):
        shape = _shape(p + normal * offset, normal, design)
        clear = _problem(robot, Scene([], [shape])).path_clearance(path)
        if abs(clear - gap) <= 0.005:
            return shape
        offset += gap - clear  # move it along its normal by what is missing
    return None


def _design(rng: np.random.Generator) -> dict:
    """A box's half extents or a capsule's radius and length [mm], and its turn [rad] about
    the direction it faces."""
    if rng.random() < 0.5:
        return {"kind": "box", "half": tuple(rng.uniform(3.0, 60.0, 3).tolist()),
                "spin": float(rng.uniform(0.0, math.pi))}  # fmt: skip
    radius, length = float(rng.uniform(3.0, 20.0)), float(rng.uniform(10.0, 80.0))
    return {"kind": "capsule", "radius": radius, "length": length,
            "spin": float(rng.uniform(0.0, math.pi))}  # fmt: skip


def _shape(surface: NDArray, normal: NDArray, design: dict) -> Shape:
    """The obstacle of ``design`` whose point nearest the body is ``surface`` [mm], facing
    along ``normal`` (a box's face, a capsule's side)."""
    u = _perpendicular(normal, np.array([0.31, -0.57, 0.76]))
    v = np.cross(normal, u)
    along = math.cos(design["spin"]) * u + math.sin(design["spin"]) * v
    if design["kind"] == "capsule":
        radius, length = design["radius"], design["length"]
        center = surface + normal * radius
        return Capsule(tuple(center - along * length / 2), tuple(center + along * length / 2),
                       radius)  # fmt: skip
    half = design["half"]
    frame = np.column_stack([normal, along, np.cross(normal, along)])
    x, y, z, w = Rotation.from_matrix(frame).as_quat()
    return Box(tuple(surface + normal * half[0]), half, (w, x, y, z))


def _perpendicular(axis: NDArray, helper: NDArray) -> NDArray:
    """The unit vector square to ``axis`` in the plane of ``axis`` and ``helper``'s cross."""
    out = np.cross(axis, helper)
    norm = float(np.linalg.norm(out))
    if norm < 1e-9:
        out = np.cross(axis, [1.0, 0.0, 0.0])
        norm = float(np.linalg.norm(out))
    return out / norm
