"""Random scenario suites of controlled difficulty, for success rates and benchmarks.

A suite scenario has N segments (from a given set), a free start and a free goal
configuration; the goal position is the goal configuration's tip, and the configuration is
kept as the ``goal.angles`` hint. Obstacles are spheres placed across the body's sweep along
the straight joint-space motion from start to goal, so that they get in the way of the
obvious motion, and (``near_goal``) beside the goal configuration's body; every obstacle
keeps the start and the goal configuration's whole body clear by ``margin``.
With ``verify`` each scenario is kept only once RRT-Connect, which owes nothing to the
potential field, has found a certified path: the suite is then solvable by construction.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from importlib import resources

import numpy as np

from contiplan.errors import ContiplanError, FileFormatError
from contiplan.io.scenario import Scenario
from contiplan.io.scenario_files import scenario_from_dict, scenario_to_dict
from contiplan.planning.planners import get_planner
from contiplan.planning.problem import Problem
from contiplan.robot.backbone import backbone_samples, piece_distances
from contiplan.robot.kinematics import Robot, tip
from contiplan.scene.obstacles import Obstacle


@dataclass(frozen=True)
class SuiteSpec:
    """What a suite is made of.

    Attributes:
        segments: the segment counts N to draw from.
        obstacles: (fewest, most) obstacles per scenario.
        disks_per_segment: k.
        segment_length: L_i [mm] of every segment.
        body_radius, cable_radius: d and r [mm].
        obstacle_radius: (smallest, largest) D [mm].
        max_bend: largest |beta| [rad] of the goal configuration.
        margin: clearance [mm] kept at the start and goal configurations.
        tolerance: goal tolerance [mm].
        verify: keep only scenarios RRT-Connect solves.
        near_goal: fraction of the obstacles placed beside the goal configuration's body
            (their surface between ``margin`` and ``margin + d`` from it) rather than across
            the straight joint-space motion.
        verify_iterations: RRT-Connect's iteration budget for ``verify`` (an iteration
            budget, not a time limit, so that a suite is the same on any machine).
    """

    segments: tuple[int, ...] = (2, 3)
    obstacles: tuple[int, int] = (1, 5)
    disks_per_segment: int = 5
    segment_length: float = 250.0
    body_radius: float = 20.0
    cable_radius: float = 15.0
    obstacle_radius: tuple[float, float] = (10.0, 30.0)
    max_bend: float = 1.2
    margin: float = 3.0
    tolerance: float = 0.5
    verify: bool = True
    near_goal: float = 0.0
    verify_iterations: int = 5000


#: Built-in suites by name: (spec, count, seed). The generator's seed is part of the
#: definition: the same name is the same scenarios everywhere.
BUILTIN_SUITES: dict[str, tuple[SuiteSpec, int, int]] = {
    "random-100": (SuiteSpec(), 100, 0),
    "random-200": (SuiteSpec(), 200, 1),
    "random-2seg": (SuiteSpec(segments=(2,)), 100, 2),
    "random-3seg": (SuiteSpec(segments=(3,)), 100, 3),
    # clutter across the straight motion and beside the goal, 2-4 segments
    "cluttered-200": (
        SuiteSpec(segments=(2, 3, 4), obstacles=(5, 12), near_goal=0.3, verify_iterations=20000),
        200,
        21,
    ),  # fmt: skip
    # long robots in clutter
    "long-100": (
        SuiteSpec(segments=(5, 6), obstacles=(10, 20), verify_iterations=20000),
        100,
        22,
    ),
}

#: Built-in suites shipped as files (``contiplan/data/suites/NAME.jsonl``, written by
#: :func:`generate` from their definition above): their verification takes minutes.
SHIPPED = ("cluttered-200", "long-100")


def generate(spec: SuiteSpec, count: int, seed: int) -> list[Scenario]:
    """``count`` scenarios, attempt a drawn with ``numpy.random.default_rng([seed, a])``."""
    return list(_scenarios(spec, count, seed))


def _scenarios(spec: SuiteSpec, count: int, seed: int) -> Iterator[Scenario]:
    # Every attempt draws from a generator of its own, (seed, attempt): what one attempt's
    # verification consumes cannot change the next attempt's scenario, so a change in the
    # verifier changes which scenarios are kept, not what the others are.
    made, attempt = 0, 0
    while made < count:
        rng = np.random.default_rng([seed, attempt])
        attempt += 1
        scenario = draw_scenario(spec, rng, f"suite-{seed}-{made:04d}")
        if scenario is None:
            continue
        if spec.verify and not _solvable(scenario, spec, rng):
            continue
        made += 1
        yield scenario


def draw_scenario(spec: SuiteSpec, rng: np.random.Generator, name: str) -> Scenario | None:
    """One scenario drawn as the module docstring says (not yet verified solvable); None
    when too few obstacles could be placed."""
    n = int(rng.choice(spec.segments))
    robot = Robot((spec.segment_length,) * n, spec.disks_per_segment, spec.body_radius,
                  spec.cable_radius)  # fmt: skip
    start = np.zeros(robot.dof)
    start[0::2] = rng.uniform(-0.2, 0.2, n)
    start[1::2] = rng.uniform(-np.pi, np.pi, n)
    goal = np.zeros(robot.dof)
    goal[0::2] = rng.uniform(0.3, spec.max_bend, n) * rng.choice([-1, 1], n)
    goal[1::2] = rng.uniform(-np.pi, np.pi, n)
    t = np.linspace(0.0, 1.0, 41)[:, None]
    sweep = backbone_samples(robot, start + t * (goal - start), 2).reshape(-1, 3)
    beside_goal = backbone_samples(robot, goal, 2)
    ends = np.stack([start, goal])
    obstacles: list[Obstacle] = []
    wanted = int(rng.integers(spec.obstacles[0], spec.obstacles[1] + 1))
    for _ in range(20 * wanted):
        if len(obstacles) == wanted:
            break
        radius = float(rng.uniform(*spec.obstacle_radius))
        envelope = radius + spec.body_radius
        offset = rng.normal(size=3)
        offset /= np.linalg.norm(offset)
        if rng.random() < spec.near_goal:
            # beside the goal's body: its surface within a body radius beyond the margin
            near = beside_goal[rng.integers(len(beside_goal))]
            offset *= envelope + spec.margin + rng.uniform(0.0, spec.body_radius)
        else:
            # up to one envelope radius off the swept body: in the way, or close to it
            near = sweep[rng.integers(len(sweep))]
            offset *= rng.uniform(0.0, envelope)
        center = near + offset
        if piece_distances(robot, ends, center[None, :]).min() - envelope < spec.margin:
            continue
        obstacles.append(Obstacle(tuple(center.tolist()), radius))
    if len(obstacles) < spec.obstacles[0]:
        return None
    data = {
        "name": name,
        "description": f"random suite scenario, N = {n}, {len(obstacles)} obstacles",
        "robot": {
            "segment_lengths": list(robot.segment_lengths),
            "disks_per_segment": robot.disks_per_segment,
            "body_radius": robot.body_radius,
            "cable_radius": robot.cable_radius,
            "model": "fixed-arc",
            "angle_min": robot.lower.tolist(),
            "angle_max": robot.upper.tolist(),
        },
        "start": {"angles": start.tolist()},
        "goal": {
            "position": tip(robot, goal).tolist(),
            "tolerance": spec.tolerance,
            "angles": goal.tolist(),
        },  # fmt: skip
        "obstacles": [{"center": list(o.center), "radius": o.radius} for o in obstacles],
    }
    return scenario_from_dict(data, source=name)


def _solvable(scenario: Scenario, spec: SuiteSpec, rng: np.random.Generator) -> bool:
    planner = get_planner("rrt-connect")
    options = planner.make_options({"max_iterations": spec.verify_iterations,
                                    "time_limit": 600.0})  # fmt: skip
    return planner.plan(Problem.from_scenario(scenario), options, rng).reached


def builtin_suite(name: str) -> list[Scenario]:
    """A built-in suite by name (see BUILTIN_SUITES): read from its shipped file, or drawn."""
    if name in SHIPPED:
        resource = resources.files("contiplan").joinpath("data", "suites", f"{name}.jsonl")
        with resources.as_file(resource) as path:
            return read_jsonl(path)
    return draw_builtin(name)


def draw_builtin(name: str, count: int | None = None) -> list[Scenario]:
    """The first ``count`` scenarios (default all) of a built-in suite, drawn from its
    definition: how the shipped files are made, and how a test checks them."""
    spec, total, seed = BUILTIN_SUITES[name]
    return generate(spec, total if count is None else min(count, total), seed)


def write_jsonl(scenarios: Iterable[Scenario], path: str | os.PathLike) -> None:
    """One scenario object a line, after a ``# contiplan suite`` comment line
    (comment lines are skipped on reading; the line tells contiplan's files from others)."""
    items = list(scenarios)
    with open(path, "w", encoding="utf-8") as out:
        out.write(f"# contiplan suite: {len(items)} scenarios, one scenario (as JSON) a line\n")
        for scenario in items:
            out.write(json.dumps(scenario_to_dict(scenario)) + "\n")


def read_jsonl(path: str | os.PathLike) -> list[Scenario]:
    """The scenarios of a JSON-lines file (blank lines and ``#`` comment lines skipped).

    Raises FileFormatError naming the file and line for a line that is not a JSON object,
    and the scenario's own error, prefixed with the file and line, for a bad scenario.
    """
    out = []
    try:
        with open(path, encoding="utf-8") as lines:
            for number, line in enumerate(lines, 1):
                if line.strip() and not line.lstrip().startswith("#"):
                    out.append(_scenario_line(f"{path}:{number}", line))
    except OSError as exc:
        raise FileFormatError(str(path), f"cannot be read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise FileFormatError(str(path), "is not UTF-8 text") from None
    return out


def _scenario_line(where: str, line: str) -> Scenario:
    try:
        data = json.loads(line)
    except json.JSONDecodeError as exc:
        raise FileFormatError(where, f"not JSON ({exc.msg})") from None
    if not isinstance(data, dict):
        raise FileFormatError(where, "each line must be one scenario object")
    try:
        return scenario_from_dict(data, source=where)
    except ContiplanError as exc:
        raise FileFormatError(where, str(exc)) from None
