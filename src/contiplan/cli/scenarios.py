"""``contiplan scenarios``, ``show`` and ``fk``: the built-in scenarios, a scenario's
summary, and the forward kinematics of one configuration."""

from __future__ import annotations

import dataclasses
import functools
import math

import click
import numpy as np

from contiplan.cli.common import (
    ANGLES,
    EXIT_NOT_REACHED,
    SCENARIO,
    clearance_text,
    configuration,
    echo_json,
    num,
    outside_limits,
    vec,
)
from contiplan.io.scenario import Scenario
from contiplan.io.scenario_files import builtin_names, load_scenario
from contiplan.planning.problem import Problem, Status
from contiplan.robot.cables import cable_angles
from contiplan.robot.kinematics import Robot, tip
from contiplan.robot.workspace import closest_reach
from contiplan.scene.meshes import Mesh
from contiplan.scene.obstacles import Scene
from contiplan.scene.point_clouds import PointCloud
from contiplan.scene.shapes import Box, Capsule, Shape


@click.command()
def scenarios() -> None:
    """List the built-in scenarios."""
    loaded = [load_scenario(name) for name in builtin_names()]
    width = max((len(s.name) for s in loaded), default=0)
    for s in loaded:
        click.echo(f"{s.name:<{width}}  {s.description}".rstrip())


@click.command()
@click.argument("scenario", type=SCENARIO)
def show(scenario: Scenario) -> None:
    """Summarise SCENARIO: robot, obstacles (every shape with its size, and its clearance at
    the start and goal), goal, start and the straight robot.

    Before any planning it says whether the goal can be reached: within the robot's length,
    within the workspace its joint limits allow (a numerical search, obstacles not counted),
    outside every obstacle; and whether the start is free.
    """
    click.echo("\n".join(summary(scenario)))


#: What each collision model checks, for ``show``.
COLLISION_LABELS = {
    "body": "the whole body (tube of radius d around the backbone)",
    "disks": "the disk centres (paper eq. 8)",
}


def _radius(value: float | tuple[float, ...]) -> str:
    return vec(value) if isinstance(value, tuple) else num(value)


def summary(scenario: Scenario) -> list[str]:
    """Lines of a readable summary of the scenario (the ``show`` command)."""
    robot, scene, goal = scenario.robot, scenario.scene, scenario.goal
    n = robot.n_segments
    title = f"{scenario.name}: {scenario.description}" if scenario.description else scenario.name
    lines = [title, f"  source     {scenario.source}"]

    model: str = robot.model
    if robot.disk_half_spacing is not None:
        model += f" (l = {num(robot.disk_half_spacing)} mm)"
    lines += [
        f"  robot      N = {n} segments, k = {robot.disks_per_segment} disks each, "
        f"L = {vec(robot.segment_lengths)} mm (total {num(robot.total_length)} mm)",
        f"             body radius d = {num(robot.body_radius)} mm, "
        f"cable radius r = {_radius(robot.cable_radius)} mm, model {model}"
        + ("" if robot.hole_turn is None else f", holes turned {vec(robot.hole_turn)} deg"),
        f"  collision  {COLLISION_LABELS[robot.collision]}"
        + ("; non-adjacent segments with each other" if robot.self_collision else "")
        + (f"; safety margin {num(scenario.safety.margin)} mm" if scenario.safety.margin else ""),
    ]
    if robot.insertion is not None:
        low, high = (num(v) for v in robot.insertion)
        lines.append(f"  stage      insertion s in [{low}, {high}] mm along z, first in a "
                     "configuration")  # fmt: skip
    for i in range(n):
        lo, hi = robot.angle_min, robot.angle_max
        assert lo is not None and hi is not None
        lines.append(
            f"  limits     segment {i + 1}: beta in [{num(lo[2 * i])}, {num(hi[2 * i])}], "
            f"gamma in [{num(lo[2 * i + 1])}, {num(hi[2 * i + 1])}] rad"
        )

    # what planners see: the same checks, the same tolerances as `contiplan plan`
    problem = Problem.from_scenario(scenario)
    if not scene.obstacles and not scene.shapes:
        lines.append("  obstacles  none")
    for j, o in enumerate(scene.obstacles):
        label = "obstacles " if j == 0 else "          "
        lines.append(f"  {label} {j + 1}: centre {vec(o.center)} mm, radius {num(o.radius)} mm")
    poses = {"start": np.asarray(scenario.start, dtype=float)}
    if goal.angles is not None:
        poses["goal"] = np.asarray(goal.angles, dtype=float)
    for j, shape in enumerate(scene.shapes, start=len(scene.obstacles)):
        label = "obstacles " if j == 0 else "          "
        lines.append(f"  {label} {j + 1}: {shape_text(shape)}")
        alone = shape_problem(problem, shape)
        clear = ", ".join(f"{name} {clearance_text(alone.clearance(q))}"
                          for name, q in poses.items())  # fmt: skip
        lines.append(f"             {' ' * len(str(j + 1))}  clearance of {clear} "
                     "(the body's distance to it)")  # fmt: skip

    distance = float(np.linalg.norm(np.asarray(goal.position)))
    lines.append(
        f"  goal       {vec(goal.position)} mm, tolerance {num(goal.tolerance)} mm; "
        f"{num(distance)} mm from the base (reach {num(robot.total_length)} mm)"
    )
    if robot.insertion is not None and problem.shaft_limit < robot.insertion[1]:
        lines.append(f"  shaft      free up to s = {num(problem.shaft_limit)} mm (the stage's "
                     "axis meets an obstacle above it)")  # fmt: skip
    reach = closest_reach(robot, goal.position, enough=goal.tolerance / 10)
    found = problem.findings()
    gap = f"{reach.distance_mm:.3f} mm"
    if reach.distance_mm <= goal.tolerance:
        lines += [f"  workspace  the goal is inside what the joint limits allow: a configuration "
                  f"within them puts the tip {gap} from it",
                  "             (a numerical search, obstacles not counted)"]  # fmt: skip
    else:
        lines += [f"  workspace  the goal is OUTSIDE what the joint limits allow: the closest tip "
                  f"found is {gap} from it",
                  f"             (tolerance {num(goal.tolerance)} mm; a numerical search within "
                  "the limits, obstacles not counted)"]  # fmt: skip
        if not any(status is Status.INVALID_GOAL and "reach" in why for status, why in found):
            found.append((Status.INVALID_GOAL, "goal is outside what the joint limits allow (the "
                          f"closest tip found is {gap} from it)"))  # fmt: skip
    if not found:
        lines.append("  verdict    no obstacle to planning found")
    for j, (status, reason) in enumerate(found):
        label = "verdict   " if j == 0 else "          "
        lines.append(f"  {label} cannot be solved: {status}: {reason}")
    if goal.angles is not None:
        lines.append(f"             goal angles (hint) {vec(goal.angles)} rad")

    start_clear = problem.clearance(scenario.start)
    unit = "(s [mm], then rad)" if robot.stage else "rad"
    lines.append(
        f"  start      {vec(scenario.start)} {unit}: "
        + ("free" if start_clear > 0 else "IN COLLISION")
        + f", clearance {clearance_text(start_clear)}"
    )
    straight = np.zeros(robot.dof)
    straight[: robot.stage] = robot.lower[: robot.stage]  # fully retracted
    lines.append(
        f"  straight   tip {vec(tip(robot, straight))} mm, "
        f"clearance {clearance_text(problem.clearance(straight))}"
    )

    f = scenario.field
    lines.append(
        f"  potential  k_a = {num(f.k_a)}, k_r = {num(f.k_r)}, d_att = {num(f.d_att)} mm, "
        f"d_0 = {num(f.d_0)} mm, attraction {f.attraction}"
    )
    if scenario.planner:
        options = ", ".join(f"{k} = {v!r}" for k, v in scenario.planner.items())
        lines.append(f"  planner    {options}")
    if scenario.tracking is not None:
        t = scenario.tracking
        lines.append(
            f"  tracking   direction {vec(t.direction)}, {t.steps} steps of "
            f"{num(t.step)} mm, {num(t.step_time)} s each"
        )
    return lines


def shape_problem(problem: Problem, shape: Shape) -> Problem:
    """The problem with ``shape`` as its only obstacle and no self-collision: its clearance
    is the clearance to that shape as the planners bound it from below (the body
    sampled every ``contiplan.scene.shapes.SHAPE_STEP``, a mesh or a cloud by its grid)."""
    robot = dataclasses.replace(problem.robot, self_collision=False)
    return dataclasses.replace(problem, robot=robot, scene=Scene((), (shape,)))


@functools.singledispatch
def shape_text(shape: Shape) -> str:
    """A shape's kind and key dimensions [mm], for ``show``."""
    return f"{shape.shape}: {shape.to_dict()}"


@shape_text.register
def _capsule_text(shape: Capsule) -> str:
    length = float(np.linalg.norm(np.subtract(shape.b, shape.a)))
    return (f"capsule from {vec(shape.a)} to {vec(shape.b)} mm, radius {num(shape.radius)} mm "
            f"(length {num(length)} mm)")  # fmt: skip


@shape_text.register
def _box_text(shape: Box) -> str:
    turned = "" if shape.rotation == (1.0, 0.0, 0.0, 0.0) else f", rotation {vec(shape.rotation)}"
    return (f"box centre {vec(shape.center)} mm, half extents {vec(shape.half_extents)} mm"
            + turned)  # fmt: skip


@shape_text.register
def _mesh_text(shape: Mesh) -> str:
    lo, hi = shape.bounds()
    return (f"mesh {shape.source or '(no file)'}: {len(shape.faces):,} triangles, "
            f"{len(shape.vertices):,} vertices, {shape.sign}, "
            f"within {vec(lo)} to {vec(hi)} mm")  # fmt: skip


@shape_text.register
def _points_text(shape: PointCloud) -> str:
    lo, hi = shape.bounds()
    return (f"points {shape.source or '(no file)'}: {len(shape.points):,} points, radius "
            f"{num(shape.radius)} mm, within {vec(lo)} to {vec(hi)} mm")  # fmt: skip


@click.command()
@click.argument("scenario", type=SCENARIO)
@click.option(
    "--angles",
    "angles",
    type=ANGLES,
    required=True,
    help="Configuration [rad]: beta_1,gamma_1,...,beta_N,gamma_N (2N values).",
)
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def fk(scenario: Scenario, angles: tuple[float, ...], as_json: bool) -> None:
    """Forward kinematics of one configuration of SCENARIO's robot.

    Tip and disk centres [mm], cable-length changes [mm] (segment-major, positive =
    shortened) and clearance to the obstacles [mm] (of the whole body by default, to every
    obstacle shape and, with self-collision, between segments; the disk centres' alone to
    the obstacles as clearance_disks_mm), as planners see it.

    Exit status 0; 1 when the configuration is outside the robot's joint limits (the result
    is printed all the same, with within_limits false); 2 for bad input, such as an angle
    beyond +-2 pi (angles are in radians).
    """
    from contiplan.pipeline import fk_record

    robot = scenario.robot
    q = configuration(robot, angles)
    result = fk_record(scenario, q)
    if as_json:
        echo_json(result)
    else:
        _print_fk(robot, result["angles"], result["disk_centers"],
                  result["cable_length_changes"], result["clearance_mm"],
                  result["clearance_disks_mm"], result["within_limits"])  # fmt: skip
    outside = outside_limits(robot, q)
    if outside is not None:
        click.echo(f"contiplan: {outside}: a configuration the robot cannot take (the result "
                   "above is computed all the same)", err=True)  # fmt: skip
        raise SystemExit(EXIT_NOT_REACHED)


def _finite(value: float) -> float | None:
    """A clearance [mm], or None when there is nothing to clear (+inf)."""
    return float(value) if math.isfinite(value) else None


def _print_fk(
    robot: Robot,
    q: np.ndarray,
    centers: np.ndarray,
    changes: np.ndarray,
    clearance: float | None,
    disk_clearance: float | None,
    within: bool,
) -> None:
    from rich.console import Console
    from rich.table import Table

    # markup=False: "[mm]" in titles is a unit here, not a rich style tag.
    console = Console(highlight=False, markup=False)
    k = robot.disks_per_segment
    if robot.stage:
        console.print(f"insertion s = {q[0]:.6f} mm")
    config = Table(title="configuration [rad]")
    for column in ("segment", "beta", "gamma"):
        config.add_column(column, justify="right")
    bends = robot.angles(q)
    for i in range(robot.n_segments):
        config.add_row(str(i + 1), f"{bends[2 * i]:.6f}", f"{bends[2 * i + 1]:.6f}")
    console.print(config)
    if not within:
        console.print("outside the robot's joint limits")

    disks = Table(title="disk centres [mm]")
    for column in ("segment", "disk", "x", "y", "z"):
        disks.add_column(column, justify="right")
    for index, p in enumerate(centers):
        disks.add_row(str(index // k + 1), str(index % k + 1), *(f"{v:.5f}" for v in p))
    console.print(disks)

    psi = cable_angles(robot)
    per = robot.cables_per_segment
    cables = Table(title="cable length changes [mm] (+ = shortened)")
    for column in ("segment", "cable", "psi [rad]", "change"):
        cables.add_column(column, justify="right")
    for index, change in enumerate(changes):
        cables.add_row(
            str(index // per + 1), str(index % per + 1), f"{psi[index]:.4f}", f"{change:.5f}"
        )
    console.print(cables)

    console.print("tip [mm]: [" + ", ".join(f"{v:.5f}" for v in centers[-1]) + "]")
    if clearance is None:
        console.print("clearance: no obstacles")
    else:
        of_disks = "" if disk_clearance is None else f", disk centres {disk_clearance:.4f}"
        console.print(
            f"clearance [mm]: {clearance:.4f} ({'free' if clearance > 0 else 'in collision'}; "
            f"{robot.collision}){of_disks}"
        )
