"""Follow-the-leader deployment suites: the built-in ``deploy-120``.

Every scenario is a robot on an insertion stage, fully retracted and straight at the start
(s = min = -L, the segments in the straight entry of a lumen below z = 0), to be deployed
along a curve through a tube around it until its tip is at the curve's end. The
curve runs straight up the z axis to the entry at the origin, then bends over a length of
0.8-1.0 L (what the segments can hold: the rigid shaft cannot bend), in one of three
classes, as many of each:

* ``planar``: a curve in one plane whose curvature varies linearly between random values
  of one sign at four knots (radius of curvature down to ``min_radius``);
* ``3d``: the same curvature, with the bending plane turning at a random rate of up to
  ``max_twist`` along the curve;
* ``sbend``: two arcs of opposite curvature in one plane, meeting at 35-65 % of the
  curved length.

The lumen leaves ``play`` mm around the body (tube radius d + play). Nothing is filtered:
the suite is what the seed draws, solvable or not. Bend directions gamma may turn through
+-4 pi (the robot's ``angle_min``/``angle_max``): gamma is periodic in the robot's geometry
and its cables, and the wide range lets a bending plane that turns along a 3-D curve turn
continuously instead of wrapping at +-pi.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from contiplan.io.scenario import Scenario
from contiplan.io.scenario_files import scenario_from_dict

CLASSES: tuple[str, ...] = ("planar", "3d", "sbend")


@dataclass(frozen=True)
class DeploySpec:
    """What a deployment suite is made of.

    Attributes:
        segments: the segment counts N to draw from.
        segment_length: (shortest, longest) L_i [mm].
        disks_per_segment: k.
        body_radius, cable_radius: d and r [mm].
        play: lumen radius minus d [mm].
        min_radius: smallest radius of curvature [mm] of a curve.
        max_twist: fastest turn of the bending plane [rad/mm] (class ``3d``).
        spacing: distance [mm] between the centerline's points.
        tolerance: goal tolerance [mm].
    """

    segments: tuple[int, ...] = (3, 4)
    segment_length: tuple[float, float] = (45.0, 70.0)
    disks_per_segment: int = 5
    body_radius: float = 3.0
    cable_radius: float = 2.5
    play: float = 5.0
    min_radius: float = 90.0
    max_twist: float = 1.0 / 60.0
    spacing: float = 2.0
    tolerance: float = 0.5


#: Built-in deployment suites: (spec, count, seed).
DEPLOY_SUITES: dict[str, tuple[DeploySpec, int, int]] = {
    "deploy-120": (DeploySpec(), 120, 15),
}


def draw_deploy(spec: DeploySpec, count: int, seed: int) -> list[Scenario]:
    """``count`` scenarios, the classes in turn (planar, 3d, sbend, planar, ...)."""
    rng = np.random.default_rng(seed)
    return [_scenario(spec, CLASSES[i % len(CLASSES)], rng, i) for i in range(count)]


def deploy_suite(name: str) -> list[Scenario]:
    """A built-in deployment suite by name."""
    spec, count, seed = DEPLOY_SUITES[name]
    return draw_deploy(spec, count, seed)


def scenario_class(scenario: Scenario) -> str:
    """The class of a suite scenario, from its name (``deploy-sbend-007``)."""
    return scenario.name.split("-")[1]


def _scenario(spec: DeploySpec, kind: str, rng: np.random.Generator, index: int) -> Scenario:
    n = int(rng.choice(spec.segments))
    lengths = [round(float(v), 1) for v in rng.uniform(*spec.segment_length, n)]
    total = sum(lengths)
    curved = float(rng.uniform(0.8, 1.0)) * total
    curve = _curve(spec, kind, rng, curved)
    entry = np.array([[0.0, 0.0, -total - 10.0]])
    centerline = np.vstack([entry, _resample(curve, spec.spacing)])
    turn = 4.0 * math.pi
    name = f"deploy-{kind}-{index:03d}"
    doc: dict[str, Any] = {
        "name": name,
        "description": f"follow-the-leader deployment through a {kind} tube",
        "robot": {
            "segment_lengths": lengths,
            "disks_per_segment": spec.disks_per_segment,
            "body_radius": spec.body_radius,
            "cable_radius": spec.cable_radius,
            "insertion": [-total, 20.0],
            "angle_min": [-math.pi / 2, -turn] * n,
            "angle_max": [math.pi / 2, turn] * n,
        },
        "start": {"angles": [-total] + [0.0] * (2 * n)},
        "goal": {"position": centerline[-1].tolist(), "tolerance": spec.tolerance},
        "obstacles": [
            {
                "shape": "tube",
                "centerline": centerline.tolist(),
                "radius": spec.body_radius + spec.play,
            }
        ],  # fmt: skip
        "planner": {"name": "follow-the-leader"},
    }
    return scenario_from_dict(doc, source=name)


def _curve(spec: DeploySpec, kind: str, rng: np.random.Generator, length: float) -> NDArray:
    """Points [mm] of a curve from the origin, leaving it along z, ``length`` mm long."""
    top = 1.0 / spec.min_radius
    knots = np.linspace(0.0, length, 4)
    if kind == "sbend":
        split = float(rng.uniform(0.35, 0.65)) * length
        first, second = rng.uniform(0.5, 1.0, 2) * top

        def kappa(s: float) -> float:
            return float(first if s < split else -second)

        def phi(s: float) -> float:
            return 0.0
    else:
        values = rng.uniform(0.3, 1.0, 4) * top
        twist = float(rng.uniform(-1.0, 1.0)) * spec.max_twist if kind == "3d" else 0.0

        def kappa(s: float) -> float:
            return float(np.interp(s, knots, values))

        def phi(s: float) -> float:
            return twist * s

    plane = float(rng.uniform(-math.pi, math.pi))
    return _integrate(kappa, phi, plane, length)


def _integrate(kappa, phi, plane: float, length: float, h: float = 0.1) -> NDArray:
    """A curve of curvature kappa(s) [1/mm] bending towards the direction phi(s) + plane
    [rad] (about the tangent, from the frame's x axis), integrated in steps of h [mm]:
    each step turns the frame by kappa h about the axis normal to the bending direction."""
    count = math.ceil(length / h)
    h = length / count
    frame = np.eye(3)
    point = np.zeros(3)
    points = [point.copy()]
    for i in range(count):
        s = (i + 0.5) * h
        direction = phi(s) + plane
        axis = frame @ np.array([-math.sin(direction), math.cos(direction), 0.0])
        frame = _rotation(axis, kappa(s) * h) @ frame
        point = point + frame[:, 2] * h
        points.append(point.copy())
    return np.array(points)


def _rotation(axis: NDArray, angle: float) -> NDArray:
    """Rotation matrix of ``angle`` [rad] about the unit ``axis`` (Rodrigues)."""
    x, y, z = axis
    cross = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + math.sin(angle) * cross + (1.0 - math.cos(angle)) * cross @ cross


def _resample(points: NDArray, spacing: float) -> NDArray:
    """Every point about ``spacing`` mm of arc apart, the last one kept."""
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    sigma = np.concatenate([[0.0], np.cumsum(steps)])
    marks = np.arange(0.0, sigma[-1], spacing)
    keep = np.searchsorted(sigma, marks)
    if sigma[-1] - sigma[keep[-1]] > 1e-9:
        keep = np.append(keep, len(points) - 1)
    return points[keep]
