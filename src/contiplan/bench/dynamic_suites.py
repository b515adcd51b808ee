"""Suites with moving obstacles: the built-in ``dynamic-100``.

Each scenario is a random suite scenario (:mod:`contiplan.bench.suites`, a few standing spheres)
with 1-8 moving spheres at up to 100 mm/s. Its *static plan* is BAS-APF's path among the
standing spheres, run at the joint-speed limit from t = 0. Most moving spheres cross that
plan: each passes through a point of the robot's body at some instant of the plan, give or
take a fraction of a second, on a straight line at constant velocity; the others cross the
workspace at random. In some scenarios one sphere also flies to the goal, sits on it for a
while, and leaves (waypoints).

Every moving sphere keeps clear, at all times, of the start and the goal configuration's body (a
sphere sitting on the goal blocks the tip's goal, not the robot standing at it); and every scenario
is solvable by construction: some delay of the static plan is certified collision-free against the
true motions (:class:`contiplan.dynamic.spacetime_check.SpaceTime`), which :func:`certified_delay`
finds and a test checks for every shipped scenario.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from importlib import resources

import numpy as np

from contiplan.bench.suites import SuiteSpec, draw_scenario, read_jsonl
from contiplan.dynamic.spacetime_check import SpaceTime
from contiplan.dynamic.timed_path import TimedPath
from contiplan.errors import InputError
from contiplan.io.scenario import Scenario
from contiplan.io.scenario_files import obstacle_to_dict, scenario_from_dict, scenario_to_dict
from contiplan.planning.planners import get_planner
from contiplan.planning.problem import Problem
from contiplan.robot.backbone import backbone_samples
from contiplan.robot.kinematics import Robot
from contiplan.scene.obstacle_motion import ConstantVelocity, Waypoints
from contiplan.scene.obstacles import Obstacle


@dataclass(frozen=True)
class DynamicSuiteSpec:
    """What a dynamic suite is made of.

    Attributes:
        base: the static part (robot, start, goal, standing spheres).
        moving: (fewest, most) moving spheres per scenario.
        speed: (slowest, fastest) speed [mm/s].
        radius: (smallest, largest) radius D [mm] of a moving sphere.
        crossing: fraction of the moving spheres that cross the static plan.
        jitter: largest offset [s] of a crossing from the plan's passage there.
        goal_blocked: fraction of scenarios where a sphere sits on the goal for a while.
        block_time: (shortest, longest) time [s] it sits there.
        joint_speed: the robot's joint-speed limit [rad/s] the static plan is timed with.
        horizon: time [s] the moving spheres are kept clear of the start and goal bodies.
        max_delay: longest delay [s] of the static plan tried for the solvability proof.
        margin: clearance [mm] kept from the start and goal bodies.
    """

    base: SuiteSpec = SuiteSpec(obstacles=(0, 3), verify=False)
    moving: tuple[int, int] = (1, 8)
    speed: tuple[float, float] = (30.0, 100.0)
    radius: tuple[float, float] = (10.0, 25.0)
    crossing: float = 0.8
    jitter: float = 0.4
    goal_blocked: float = 0.1
    block_time: tuple[float, float] = (1.0, 3.0)
    joint_speed: float = 0.5
    horizon: float = 60.0
    max_delay: float = 20.0
    margin: float = 5.0


#: Built-in dynamic suites by name: (spec, count, seed).
DYNAMIC_SUITES: dict[str, tuple[DynamicSuiteSpec, int, int]] = {
    "dynamic-100": (DynamicSuiteSpec(), 100, 31),
}


def generate_dynamic(spec: DynamicSuiteSpec, count: int, seed: int) -> list[Scenario]:
    """``count`` scenarios drawn with ``numpy.random.default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    out: list[Scenario] = []
    while len(out) < count:
        name = f"dynamic-{seed}-{len(out):04d}"
        base = draw_scenario(spec.base, rng, name)
        if base is None:
            continue
        plan = static_plan(base, spec.joint_speed)
        if plan is None:
            continue
        scenario = _add_moving(base, plan, spec, rng)
        if scenario is not None and certified_delay(scenario, spec) is not None:
            out.append(scenario)
    return out


def static_plan(scenario: Scenario, joint_speed: float) -> TimedPath | None:
    """BAS-APF's path among the scenario's obstacles as they stand at t = 0, timed from 0."""
    planner = get_planner("bas-apf")
    problem = Problem.from_scenario(at_rest(scenario))
    result = planner.plan(problem, planner.make_options({}), np.random.default_rng(0))
    if not result.reached:
        return None
    return TimedPath.through(result.waypoints, 0.0, joint_speed)


def certified_delay(scenario: Scenario, spec: DynamicSuiteSpec) -> float | None:
    """The shortest delay [s] (in steps of 0.25 s, up to ``spec.max_delay``) after which the
    static plan is certified collision-free against the scenario's true motions; None."""
    plan = static_plan(scenario, spec.joint_speed)
    if plan is None:
        return None
    space = SpaceTime.from_scene(scenario.robot, scenario.scene, scenario.safety.margin)
    for delay in np.arange(0.0, spec.max_delay + 1e-9, 0.25):
        path = plan.delayed(float(delay))
        if space.first_unsafe(path.times, path.angles)[0] < 0:
            return float(delay)
    return None


def at_rest(scenario: Scenario) -> Scenario:
    """The scenario with only its standing obstacles."""
    data = scenario_to_dict(scenario)
    data["obstacles"] = [o for o in data["obstacles"] if "motion" not in o]
    return scenario_from_dict(data, source=scenario.source)


def _add_moving(
    base: Scenario, plan: TimedPath, spec: DynamicSuiteSpec, rng: np.random.Generator
) -> Scenario | None:
    robot = base.robot
    goal = np.asarray(base.goal.angles)
    keep_clear = np.concatenate([backbone_samples(robot, base.start, 4),
                                 backbone_samples(robot, goal, 4)])  # fmt: skip
    reach = float(sum(robot.segment_lengths))
    blocked = rng.random() < spec.goal_blocked
    wanted = max(1, int(rng.integers(spec.moving[0], spec.moving[1] + 1)) - int(blocked))
    moving: list[Obstacle] = []
    for _ in range(50 * wanted):
        if len(moving) == wanted:
            break
        radius = float(rng.uniform(*spec.radius))
        speed = float(rng.uniform(*spec.speed))
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        if rng.random() < spec.crossing:
            when = float(rng.uniform(0.1, 0.9)) * plan.end
            body = backbone_samples(robot, plan.at(when), 2)
            through = body[rng.integers(1, len(body))]
            when += float(rng.uniform(-spec.jitter, spec.jitter))
        else:
            through = rng.uniform([-reach, -reach, 0.0], [reach, reach, reach])
            when = float(rng.uniform(0.0, max(plan.end, 1.0)))
        velocity = speed * direction
        center = through - velocity * when
        obstacle = Obstacle(tuple(center.tolist()), radius, ConstantVelocity(tuple(velocity)))
        if _keeps_clear(obstacle, keep_clear, robot, spec):
            moving.append(obstacle)
    if len(moving) < spec.moving[0]:
        return None
    if blocked:
        blocker = _goal_blocker(base, plan, spec, rng, keep_clear)
        if blocker is not None:
            moving.append(blocker)
    data = scenario_to_dict(base)
    data["obstacles"] += [obstacle_to_dict(o) for o in moving]
    data["description"] = (f"dynamic suite scenario, N = {robot.n_segments}, "
                           f"{len(base.scene.obstacles)} standing and {len(moving)} moving "
                           "spheres")  # fmt: skip
    return scenario_from_dict(data, source=base.source)


def _keeps_clear(obstacle: Obstacle, points: np.ndarray, robot: Robot,
                 spec: DynamicSuiteSpec) -> bool:  # fmt: skip
    """True when the obstacle, over [0, horizon], stays clear of the given body points."""
    assert obstacle.motion is not None
    speed = max(obstacle.motion.max_speed, 1.0)
    times = np.arange(0.0, spec.horizon, 2.0 / speed)  # every 2 mm of its travel
    centers = obstacle.motion.position(obstacle.center, times)
    gap = np.linalg.norm(centers[:, None, :] - points[None, :, :], axis=-1).min()
    return bool(gap - obstacle.radius - robot.body_radius > spec.margin + 1.0)


def _goal_blocker(base: Scenario, plan: TimedPath, spec: DynamicSuiteSpec,
                  rng: np.random.Generator, start_body: np.ndarray) -> Obstacle | None:  # fmt: skip
    """A sphere that flies to the goal, sits on it, and flies off (waypoints)."""
    goal = np.asarray(base.goal.position, dtype=float)
    start_only = start_body[: len(start_body) // 2]
    for _ in range(50):
        speed = float(rng.uniform(*spec.speed))
        radius = float(rng.uniform(*spec.radius))
        come, leave = rng.normal(size=3), rng.normal(size=3)
        come, leave = come / np.linalg.norm(come), leave / np.linalg.norm(leave)
        arrive = float(rng.uniform(0.3, 0.9)) * plan.end
        stay = float(rng.uniform(*spec.block_time))
        far = 400.0
        a, b = goal + far * come, goal + far * leave
        rows = ((0.0, *a), (arrive, *goal), (arrive + stay, *goal),
                (arrive + stay + far / speed, *b))  # fmt: skip
        if arrive < far / speed:
            rows = ((0.0, *(goal + come * speed * arrive)),) + rows[1:]
        track = Waypoints(tuple(tuple(float(v) for v in r) for r in rows))
        obstacle = Obstacle(tuple(track.position(rows[0][1:], 0.0)), radius, track)
        if _keeps_clear(obstacle, start_only, base.robot, spec):
            return obstacle
    return None


def draw_dynamic(name: str, count: int | None = None) -> list[Scenario]:
    """The first ``count`` scenarios (default all) of a built-in dynamic suite, drawn from
    its definition: how the shipped file is made, and how a test checks it."""
    spec, total, seed = DYNAMIC_SUITES[name]
    return generate_dynamic(spec, total if count is None else min(count, total), seed)


def load_dynamic_suite(name_or_path: str) -> list[Scenario]:
    """A built-in dynamic suite by name (its shipped file), or a JSON-lines file."""
    if name_or_path in DYNAMIC_SUITES:
        resource = resources.files("contiplan").joinpath("data", "suites", f"{name_or_path}.jsonl")
        with resources.as_file(resource) as path:
            return read_jsonl(path)
    if not os.path.exists(name_or_path):
        known = ", ".join(DYNAMIC_SUITES)
        raise InputError("SUITE", name_or_path, f"is neither a file nor a built-in dynamic "
                         f"suite ({known})")  # fmt: skip
    return read_jsonl(name_or_path)
