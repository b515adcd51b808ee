"""The paper's figures, drawn from saved records (matplotlib, Agg; no display needed).

Every function takes the scenario and records (``pipeline.plan_record`` /
``pipeline.track_record`` dicts, or the JSON files they were saved to, loaded) and returns a
:class:`matplotlib.figure.Figure` built without pyplot, so nothing here opens a window or
touches the global backend. :func:`save` writes a figure as PNG and SVG.

========================  ==================================================================
function                  figure
========================  ==================================================================
:func:`scene_figure`      Fig. 6/9: obstacles, robot poses, tip paths of the planners (3-D)
:func:`attitude_figure`   Fig. 7/10: attitude angles vs planner iteration (step plot)
:func:`cable_figure`      Fig. 8/11: cable length changes vs planner iteration (step plot)
:func:`smoothed_figure`   Fig. 12: smoothed angles and cable changes vs time
:func:`tracking_figure`   Fig. 13: the tip following the line, and its error per axis
:func:`clearance_figure`  ours: clearance along the smoothed trajectories vs time
========================  ==================================================================

A robot on an insertion stage is drawn with its shaft, a tube from ``(0, 0, min)``
to the segments' base (:func:`contiplan.viz.shaft_outline`); the figures against iteration
and time give its insertion s [mm] a panel of its own, under the angles [rad].
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib as mpl
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import MultipleLocator
from numpy.typing import NDArray

from contiplan.io.records import trajectory_of
from contiplan.io.scenario import Scenario
from contiplan.planning.trajectory import Trajectory
from contiplan.robot.cables import cable_length_changes
from contiplan.robot.kinematics import Robot
from contiplan.viz import (
    backbone,
    disk_rings,
    edge_tip_path,
    planner_label,
    scene_bounds,
    shaft_outline,
    sphere,
)
from contiplan.viz.shapes import draw_matplotlib

Record = Mapping[str, Any]

#: Resolution [dots per inch] of the PNG files; with the sizes below, slide-sized pictures.
DPI = 120
#: Figure sizes [in].
SIZE_3D = (11.0, 8.0)
SIZE_WIDE = (12.0, 6.5)
SIZE_TALL = (12.0, 8.5)

#: Text and line sizes readable on a projected slide.
STYLE: Any = {  # Any: matplotlib types the rcParams keys as literals
    "font.size": 12,
    "axes.titlesize": 14,
    "axes.labelsize": 13,
    "legend.fontsize": 11,
    "xtick.labelsize": 11,
    "ytick.labelsize": 11,
    "lines.linewidth": 2.0,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "svg.fonttype": "none",  # SVG text stays text: smaller files, selectable labels
}

#: Label of the insertion stage's coordinate in the per-joint figures.
INSERTION_LABEL = "insertion s"

#: Colours: one per planner (first = the primary planner), obstacles, poses.
PLANNER_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:purple")
OBSTACLE_COLOR = "firebrick"
ROBOT_COLOR = "navy"
START_COLOR = "dimgray"
GOAL_COLOR = "gold"


def _figure(size: tuple[float, float]) -> Figure:
    """A new figure on an Agg canvas (no pyplot, no display) with constrained layout."""
    fig = Figure(figsize=size, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save(fig: Figure, stem: str | Path, formats: Sequence[str] = ("png", "svg")) -> list[Path]:
    """Write ``fig`` as ``stem.png`` and ``stem.svg`` (the formats given); the paths written.

    The PNG is exactly ``figsize * DPI`` pixels: no tight bounding box, the constrained
    layout keeps everything inside the canvas.
    """
    stem = Path(stem)
    written = []
    for fmt in formats:
        path = stem.with_suffix(f".{fmt}")
        fig.savefig(path, format=fmt, dpi=DPI)
        written.append(path)
    return written


def _status_text(record: Record) -> str:
    status = record.get("status", "?")
    iterations = record.get("iterations")
    text = f"{status}, {iterations} iterations" if iterations is not None else str(status)
    if status != "reached" and record.get("outcome"):
        text = f"{record['outcome']}, {iterations} iterations"
    return text


def _angle_labels(n_segments: int) -> list[str]:
    labels = []
    for i in range(1, n_segments + 1):
        labels += [rf"$\beta_{i}$", rf"$\gamma_{i}$"]
    return labels


def _cable_labels(robot: Robot) -> list[str]:
    per = robot.cables_per_segment
    return [f"segment {i}, cable {m}" for i in range(1, robot.n_segments + 1)
            for m in range(1, per + 1)]  # fmt: skip


def _cable_style(index: int, per: int) -> dict[str, Any]:
    """Cable ``index`` (segment-major, ``per`` a segment): colour by cable, style by segment."""
    segment, cable = divmod(index, per)
    styles = ("-", "--", ":", "-.")
    colors = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown",
              "tab:pink", "tab:gray", "tab:olive", "tab:cyan")  # fmt: skip
    return {"color": colors[cable % len(colors)], "linestyle": styles[segment % len(styles)]}


def _iteration_steps(record: Record) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(iteration stamps (n+1,), waypoints (n+1, dof)) for a step plot that holds the last
    waypoint until the planner's last iteration; waypoint index when there is no history."""
    waypoints = np.atleast_2d(np.asarray(record["waypoints"], dtype=float))
    stamps = np.asarray(record.get("history", {}).get("iteration", []), dtype=float)
    if len(stamps) != len(waypoints):
        stamps = np.arange(len(waypoints), dtype=float)
    end = max(float(record.get("iterations", stamps[-1])), float(stamps[-1]))
    return np.append(stamps, end), np.vstack([waypoints, waypoints[-1:]])


# --------------------------------------------------------------------------------------------
# 3-D drawing
# --------------------------------------------------------------------------------------------


def _draw_obstacles(ax: Any, scenario: Scenario) -> list[Any]:
    """Obstacles: spheres solid at radius D with their ``D + d`` envelopes as faint wire
    spheres, and the other shapes as :func:`contiplan.viz.shapes.draw_matplotlib` draws
    them; legend handles."""
    scene, d = scenario.scene, scenario.robot.body_radius
    for obstacle in scene.obstacles:
        ax.plot_surface(*sphere(obstacle.center, obstacle.radius, 28), color=OBSTACLE_COLOR,
                        alpha=0.85, linewidth=0, shade=True)  # fmt: skip
        ax.plot_wireframe(*sphere(obstacle.center, obstacle.radius + d, 20),
                          color=OBSTACLE_COLOR, alpha=0.12, linewidth=0.6)  # fmt: skip
    handles = []
    if scene.obstacles:
        handles += [
            Patch(color=OBSTACLE_COLOR, alpha=0.85, label="obstacle (radius D)"),
            Line2D([], [], color=OBSTACLE_COLOR, alpha=0.35, lw=1, label="envelope D + d"),
        ]
    return handles + draw_matplotlib(ax, scene.shapes, OBSTACLE_COLOR)


def _draw_robot(
    ax: Any, robot: Robot, q: NDArray, color: str, alpha: float = 1.0, lw: float = 3.0
) -> None:
    """The robot at configuration q (dof,): backbone curve and spacer-disk rings, and the
    shaft's wire tube on an insertion stage."""
    line = backbone(robot, q)
    ax.plot(line[:, 0], line[:, 1], line[:, 2], color=color, alpha=alpha, lw=lw)
    for ring in disk_rings(robot, q):
        ax.plot(ring[:, 0], ring[:, 1], ring[:, 2], color=color, alpha=alpha * 0.8, lw=1.2)
    for wall in shaft_outline(robot, q):
        ax.plot(wall[:, 0], wall[:, 1], wall[:, 2], color=color, alpha=alpha * 0.6, lw=1.0)


def equal_axes(ax: Any, low: NDArray, high: NDArray, zoom: float = 1.0) -> None:
    """Equal scales on the three axes: limits from the data box, box aspect from its sides,
    and one tick spacing for all three (so a short axis gets few ticks, not crowded ones)."""
    ax.set_xlim(low[0], high[0])
    ax.set_ylim(low[1], high[1])
    ax.set_zlim(low[2], high[2])
    ax.set_box_aspect(tuple(high - low), zoom=zoom)
    longest = float(np.max(high - low))
    step = next((s for s in (10, 20, 25, 50, 100, 200, 250, 500, 1000) if s >= longest / 8),
                longest / 8)  # fmt: skip
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MultipleLocator(step))
    ax.set_xlabel("x [mm]", labelpad=10)
    ax.set_ylabel("y [mm]", labelpad=10)
    ax.set_zlabel("z [mm]", labelpad=10)


def scene_figure(
    scenario: Scenario,
    plans: Sequence[Record],
    poses: int = 3,
    elev: float = 18.0,
    azim: float = -62.0,
) -> Figure:
    """Fig. 6/9: the scene in 3-D with the planners' tip paths and robot poses.

    Obstacles are drawn as spheres of radius D with their inflated ``D + d`` envelope as a
    faint wire sphere, and the other shapes (capsules, boxes, meshes, point clouds) as
    :mod:`contiplan.viz.shapes` draws them; the axes hold every shape's bounds. The robot
    (backbone and spacer disks) is drawn at the start, at the end of the first plan's
    smoothed trajectory and at ``poses`` evenly spaced times in between; a plan that did
    not reach the goal also gets its last configuration drawn, where it stopped. Each
    plan's tip path along its waypoints (edges included) is a line.

    Args:
        scenario: the scenario (robot, obstacles, goal).
        plans: plan records, the primary one (whose trajectory gives the poses) first.
        poses: intermediate poses drawn.
        elev, azim: viewing angles [deg].
    """
    robot = scenario.robot
    goal = np.asarray(scenario.goal.position, dtype=float)
    with mpl.rc_context(STYLE):
        fig = _figure(SIZE_3D)
        ax = fig.add_subplot(projection="3d")
        handles = _draw_obstacles(ax, scenario)
        clouds: list[NDArray] = [goal[None]]
        start = np.asarray(scenario.start, dtype=float)
        _draw_robot(ax, robot, start, START_COLOR, alpha=0.9)
        clouds.append(backbone(robot, start))
        handles.append(Line2D([], [], color=START_COLOR, lw=3, label="robot at start"))
        if plans:
            trajectory = trajectory_of(plans[0])
            times = trajectory.times(poses + 2)
            q = trajectory.angles(times)
            for k in range(1, poses + 1):
                _draw_robot(ax, robot, q[k], ROBOT_COLOR, alpha=0.3, lw=2.0)
            _draw_robot(ax, robot, q[-1], ROBOT_COLOR)
            clouds += [backbone(robot, q).reshape(-1, 3)]
            name = planner_label(plans[0]["planner"])
            handles.append(Line2D([], [], color=ROBOT_COLOR, alpha=0.3, lw=2,
                                  label=f"intermediate poses ({name})"))  # fmt: skip
            handles.append(Line2D([], [], color=ROBOT_COLOR, lw=3, label=f"final pose ({name})"))
        for j, record in enumerate(plans):
            color = PLANNER_COLORS[j % len(PLANNER_COLORS)]
            path = edge_tip_path(robot, record["waypoints"])
            clouds.append(path)
            style = "-" if j == 0 else "--"
            ax.plot(path[:, 0], path[:, 1], path[:, 2], color=color, lw=2.5, ls=style)
            label = f"tip path, {planner_label(record['planner'])} ({_status_text(record)})"
            handles.append(Line2D([], [], color=color, lw=2.5, ls=style, label=label))
            if j > 0 and record.get("status") != "reached":
                last = np.asarray(record["waypoints"][-1], dtype=float)
                _draw_robot(ax, robot, last, color, alpha=0.8, lw=2.0)
                stops = f"{planner_label(record['planner'])} stops here"
                handles.append(Line2D([], [], color=color, lw=2, alpha=0.8, label=stops))
        ax.scatter(*goal, marker="*", s=260, color=GOAL_COLOR, edgecolor="black", zorder=10,
                   depthshade=False)  # fmt: skip
        handles.append(Line2D([], [], marker="*", color="none", markerfacecolor=GOAL_COLOR,
                              markeredgecolor="black", markersize=15,
                              label="goal P_ta"))  # fmt: skip
        low, high = scene_bounds(robot, scenario.scene, *clouds)
        equal_axes(ax, low, high)
        ax.view_init(elev=elev, azim=azim)
        ax.set_title(f"{scenario.name}: planned paths")
        fig.legend(handles=handles, loc="outside right upper", frameon=True)
    return fig


# --------------------------------------------------------------------------------------------
# Against iteration
# --------------------------------------------------------------------------------------------


def _per_plan_axes(fig: Figure, count: int) -> list[Any]:
    axes = fig.subplots(max(count, 1), 1, sharey=True, squeeze=False)[:, 0]
    return list(axes)


def _per_plan_stage_axes(fig: Figure, count: int) -> tuple[list[Any], list[Any]]:
    """Per plan an angle panel [rad] over a lower insertion panel [mm]: the
    angle panels share their y axis, the insertion panels theirs."""
    count = max(count, 1)
    grid = fig.add_gridspec(2 * count, 1, height_ratios=(2.0, 1.0) * count)
    angles: list[Any] = []
    stage: list[Any] = []
    for i in range(count):
        top = fig.add_subplot(grid[2 * i], sharey=angles[0] if angles else None)
        angles.append(top)
        stage.append(fig.add_subplot(grid[2 * i + 1], sharex=top,
                                     sharey=stage[0] if stage else None))  # fmt: skip
        top.tick_params(labelbottom=False)
    return angles, stage


def _plot_insertion(ax: Any, robot: Robot, x: NDArray, q: NDArray, step: bool = False) -> None:
    """The insertion s [mm] of configurations q (n, dof) against x (n,), on its own axes."""
    s = robot.insertion_of(q)
    if step:
        ax.step(x, s, where="post", color="black", label=INSERTION_LABEL)
    else:
        ax.plot(x, s, color="black", label=INSERTION_LABEL)
    assert robot.insertion is not None
    low, high = robot.insertion
    ax.set_ylim(low - 0.05 * (high - low), high + 0.05 * (high - low))
    ax.set_ylabel("insertion s [mm]")


def attitude_figure(scenario: Scenario, plans: Sequence[Record]) -> Figure:
    """Fig. 7/10: attitude angles [rad] of the accepted waypoints vs planner iteration.

    One panel per plan (on an insertion stage, with the insertion s [mm] under it). The
    planner's ``history["iteration"]`` stamps say at which iteration each waypoint was
    accepted, so the angles are a step plot: they hold between accepted moves, and the last
    one holds until the planner stopped.
    """
    robot = scenario.robot
    labels = _angle_labels(robot.n_segments)
    with mpl.rc_context(STYLE):
        fig = _figure(SIZE_TALL if len(plans) > 1 or robot.stage else SIZE_WIDE)
        if robot.stage:
            axes, stage_axes = _per_plan_stage_axes(fig, len(plans))
        else:
            axes, stage_axes = _per_plan_axes(fig, len(plans)), []
        for i, (ax, record) in enumerate(zip(axes, plans, strict=False)):
            stamps, q = _iteration_steps(record)
            angles = robot.angles(q)
            for j, label in enumerate(labels):
                style = "-" if j % 2 == 0 else "--"
                ax.step(stamps, angles[:, j], where="post", label=label, ls=style)
            ax.set_title(f"{planner_label(record['planner'])} ({_status_text(record)})")
            ax.set_ylabel("attitude angle [rad]")
            ax.set_xlim(0, max(stamps[-1], 1.0))
            if stage_axes:
                _plot_insertion(stage_axes[i], robot, stamps, q, step=True)
        (stage_axes or axes)[-1].set_xlabel("iteration")
        handles, names = axes[0].get_legend_handles_labels()
        if stage_axes:
            more = stage_axes[0].get_legend_handles_labels()
            handles, names = handles + more[0], names + more[1]
        fig.legend(handles, names, loc="outside right upper")
        fig.suptitle(f"{scenario.name}: attitude angles during planning")
    return fig


def cable_figure(scenario: Scenario, plans: Sequence[Record]) -> Figure:
    """Fig. 8/11: length changes [mm] of all 4N cables at the accepted waypoints vs iteration.

    Positive = shortened. Colour by cable, line style by segment; step plot as in
    :func:`attitude_figure`.
    """
    robot = scenario.robot
    labels = _cable_labels(robot)
    per = robot.cables_per_segment
    with mpl.rc_context(STYLE):
        fig = _figure(SIZE_TALL if len(plans) > 1 else SIZE_WIDE)
        axes = _per_plan_axes(fig, len(plans))
        for ax, record in zip(axes, plans, strict=False):
            stamps, q = _iteration_steps(record)
            changes = cable_length_changes(robot, q)
            for c, label in enumerate(labels):
                ax.step(stamps, changes[:, c], where="post", label=label, **_cable_style(c, per))
            ax.set_title(f"{planner_label(record['planner'])} ({_status_text(record)})")
            ax.set_ylabel("cable length change [mm]")
            ax.set_xlim(0, max(stamps[-1], 1.0))
        axes[-1].set_xlabel("iteration")
        fig.legend(*axes[0].get_legend_handles_labels(), loc="outside right upper",
                   title="+ = shortened")  # fmt: skip
        fig.suptitle(f"{scenario.name}: cable length changes during planning")
    return fig


# --------------------------------------------------------------------------------------------
# Against time
# --------------------------------------------------------------------------------------------


def smoothed_figure(
    scenario: Scenario, record: Record, trajectory: Trajectory | None = None, samples: int = 400
) -> Figure:
    """Fig. 12: the smoothed trajectory's angles [rad] and cable changes [mm] vs time [s]
    (and, on an insertion stage, its s [mm] in a panel between them).

    Args:
        scenario: the scenario.
        record: the plan record.
        trajectory: its trajectory (rebuilt from the record when not given).
        samples: time samples drawn.
    """
    robot = scenario.robot
    trajectory = trajectory_of(record) if trajectory is None else trajectory
    t = trajectory.times(samples)
    q = trajectory.angles(t)
    changes = cable_length_changes(robot, q)
    knot_q = trajectory.angles(trajectory.knots)
    with mpl.rc_context(STYLE):
        fig = _figure(SIZE_TALL)
        if robot.stage:
            top, middle, bottom = fig.subplots(3, 1, sharex=True, height_ratios=(2, 1, 2))
        else:
            top, bottom = fig.subplots(2, 1, sharex=True)
        angles, knot_angles = robot.angles(q), robot.angles(knot_q)
        for j, label in enumerate(_angle_labels(robot.n_segments)):
            style = "-" if j % 2 == 0 else "--"
            (line,) = top.plot(t, angles[:, j], label=label, ls=style)
            top.plot(trajectory.knots, knot_angles[:, j], "o", color=line.get_color(), ms=4)
        top.plot([], [], "o", color="gray", ms=4, label="knots")
        top.set_ylabel("attitude angle [rad]")
        top.legend(loc="center left", bbox_to_anchor=(1.01, 0.5))
        if robot.stage:
            _plot_insertion(middle, robot, t, q)
            middle.plot(trajectory.knots, robot.insertion_of(knot_q), "o", color="black", ms=4)
            middle.legend(loc="center left", bbox_to_anchor=(1.01, 0.5))
        per = robot.cables_per_segment
        for c, label in enumerate(_cable_labels(robot)):
            bottom.plot(t, changes[:, c], label=label, **_cable_style(c, per))
        bottom.set_ylabel("cable length change [mm]")
        bottom.set_xlabel("time [s]")
        bottom.set_xlim(0, trajectory.duration)
        bottom.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), title="+ = shortened")
        fig.suptitle(
            f"{scenario.name}: smoothed trajectory ({planner_label(record['planner'])}, "
            f"{trajectory.method}, {trajectory.duration:.1f} s)"
        )
    return fig


def clearance_figure(scenario: Scenario, plans: Sequence[Record], samples: int = 800) -> Figure:
    """Clearance [mm] along each plan's smoothed trajectory vs time [s].

    Solid: the clearance (min over the robot's body, or its disks, and the obstacles); for the
    first plan and more than one obstacle, a thin line per obstacle too. The dotted line
    marks where the repulsion starts (``|p - Q| = d_0``), the red one contact.

    The curves are the clearance to the spheres; the other shapes of the scene
    are not included (their exact distance is too slow to sample this densely), and the
    figure says so: the records' ``min_clearance_mm`` covers them.
    """
    robot, scene = scenario.robot, scenario.scene
    shapes = f"{len(scene.shapes)} non-sphere shape{'s' if len(scene.shapes) > 1 else ''}"
    with mpl.rc_context(STYLE):
        fig = _figure(SIZE_WIDE)
        ax = fig.add_subplot()
        if not scene.obstacles:
            text = "no obstacles: clearance is infinite"
            if scene.shapes:
                text = f"clearance to the {shapes} not drawn (see min_clearance_mm)"
            ax.text(0.5, 0.5, text, ha="center", transform=ax.transAxes)
        lowest = np.inf
        for j, record in enumerate(plans if scene.obstacles else ()):
            color = PLANNER_COLORS[j % len(PLANNER_COLORS)]
            trajectory = trajectory_of(record)
            t = trajectory.times(samples)
            per_obstacle = scene.distances(robot, trajectory.angles(t)).min(axis=-2)
            clearance = per_obstacle.min(axis=-1)
            name = planner_label(record["planner"])
            ax.plot(t, clearance, color=color, label=f"{name} (min {clearance.min():.2f} mm)")
            if j == 0 and per_obstacle.shape[1] > 1:
                for m in range(per_obstacle.shape[1]):
                    ax.plot(t, per_obstacle[:, m], color=color, lw=1.4, alpha=0.8,
                            ls=(0, (1 + m, 2)), label=f"{name}, obstacle {m + 1}")  # fmt: skip
            k = int(np.argmin(clearance))
            ax.plot(t[k], clearance[k], "v", color=color, ms=9)
            lowest = min(lowest, float(clearance.min()))
        ax.axhline(0.0, color="red", lw=1.5, label="contact (clearance 0)")
        if scene.obstacles:
            start_rep = scenario.field.d_0 - (scene.radii.min() + robot.body_radius)
            if start_rep > 0:
                label = f"repulsion acts below (|p - Q| < d_0 = {scenario.field.d_0:g} mm)"
                ax.axhline(start_rep, color="gray", lw=1.2, ls=":", label=label)
            ax.set_ylim(min(-2.0, lowest - 2.0), None)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("clearance [mm]")
        ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5),
                  title=f"spheres only, {shapes} not included" if scene.shapes
                  else None)  # fmt: skip
        ax.set_title(f"{scenario.name}: clearance along the smoothed trajectories")
    return fig


def tracking_errors(track: Record) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(t [s] (n,), tip - reference [mm] (n, 3)) of a track record's sampled motion.

    The reference ``x_r(t)`` is a straight line travelled at constant speed (paper eq. 21),
    so interpolating its points linearly in time is exact.
    """
    t = np.asarray(track["trajectory"]["t"], dtype=float)
    tips = np.asarray(track["trajectory"]["tip"], dtype=float)
    ref_t = np.asarray(track["reference"]["t"], dtype=float)
    ref = np.asarray(track["reference"]["points"], dtype=float)
    reference = np.stack([np.interp(t, ref_t, ref[:, a]) for a in range(3)], axis=-1)
    return t, tips - reference


def tracking_figure(scenario: Scenario, track: Record, poses: int = 4) -> Figure:
    """Fig. 13: the tip following the line (3-D, robot poses) and the tip error per axis.

    Args:
        scenario: the scenario.
        track: a track record that has a ``trajectory`` (the goal was reached).
        poses: robot poses drawn along the line (plus the first and last).
    """
    robot = scenario.robot
    t, error = tracking_errors(track)
    q = np.asarray(track["trajectory"]["angles"], dtype=float)
    tips = np.asarray(track["trajectory"]["tip"], dtype=float)
    ref = np.asarray(track["reference"]["points"], dtype=float)
    bound = float(track.get("bound_mm", 0.2))
    with mpl.rc_context(STYLE):
        fig = _figure((14.0, 7.5))
        grid = fig.add_gridspec(1, 2, width_ratios=(1.1, 1.0))
        ax = fig.add_subplot(grid[0], projection="3d")
        handles = _draw_obstacles(ax, scenario)
        index = np.linspace(0, len(q) - 1, poses + 2).round().astype(int)
        for k, i in enumerate(index):
            last = k == len(index) - 1
            _draw_robot(ax, robot, q[i], ROBOT_COLOR, alpha=1.0 if last or k == 0 else 0.3,
                        lw=2.5 if last or k == 0 else 1.8)  # fmt: skip
        ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], color="black", ls="--", lw=1.5)
        ax.plot(tips[:, 0], tips[:, 1], tips[:, 2], color="tab:green", lw=2.5)
        handles += [
            Line2D([], [], color=ROBOT_COLOR, lw=2.5, label="robot, first and last pose"),
            Line2D([], [], color="black", ls="--", lw=1.5, label="reference line x_r(t)"),
            Line2D([], [], color="tab:green", lw=2.5, label="tip"),
        ]
        clouds = [backbone(robot, q[index]).reshape(-1, 3), ref]
        low, high = scene_bounds(robot, scenario.scene, *clouds)
        # zoomed out a little: the axis labels of a 3-D box reach outside the box that the
        # layout engine reserves for it, and the legend sits just below
        equal_axes(ax, low, high, zoom=0.9)
        ax.view_init(elev=15.0, azim=-70.0)
        ax.set_title("tip following the line")
        # one row when it fits (a scene with shapes has more, and longer, entries)
        fig.legend(handles=handles, loc="outside lower center",
                   ncols=len(handles) if len(handles) <= 5 else 3)  # fmt: skip

        axe = fig.add_subplot(grid[1])
        for a, (name, color) in enumerate(zip("xyz", ("tab:blue", "tab:orange", "tab:green"),
                                              strict=True)):  # fmt: skip
            axe.plot(t, error[:, a], color=color, label=f"{name} error")
        norm = np.linalg.norm(error, axis=1)
        axe.plot(t, norm, color="black", lw=1.2, alpha=0.7, label="|error|")
        axe.axhline(bound, color="red", ls="--", lw=1.2, label=f"bound ±{bound:g} mm")
        axe.axhline(-bound, color="red", ls="--", lw=1.2)
        axe.set_xlabel("time [s]")
        axe.set_ylabel("tip error [mm]")
        axe.set_xlim(t[0], t[-1])
        span = max(bound, float(np.abs(error).max()))
        axe.set_ylim(-1.3 * span, 1.3 * span)
        axe.legend(loc="lower right", ncols=3)
        axe.set_title(f"tip error (max |error| {track['max_error_mm']:.3f} mm)")
        fig.suptitle(f"{scenario.name}: tracking the line (paper eq. 21)")
    return fig
