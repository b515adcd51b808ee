"""Figures, animation and the interactive viewer of saved results (imported lazily).

Everything here draws *records*: the JSON objects of :func:`contiplan.io.records.plan_record`
and :func:`contiplan.io.records.track_record` (or the files they were saved to) and the
trajectory rebuilt from them; nothing here plans. The drawing modules are

* :mod:`contiplan.viz.figures` — matplotlib figures, the equivalents of the paper's
  Fig. 6-13 and a clearance plot;
* :mod:`contiplan.viz.animation` — the robot moving along its trajectory (GIF, MP4);
* :mod:`contiplan.viz.viewer` — a self-contained interactive HTML page (plotly);
* :mod:`contiplan.viz.shapes` — how each obstacle shape beyond the sphere is drawn, for
  both matplotlib and plotly.

This module holds what they share and imports neither matplotlib nor plotly: the robot's drawable
geometry (backbone curve, spacer-disk rings, sphere meshes) computed with the library's own
kinematics (:func:`contiplan.robot.kinematics.disk_frames`), and the motion samples that the
animation and the viewer both show.

Configurations are the robot's own, ``(..., dof)``: on an insertion stage they
start with s [mm], the backbone starts at the shaft's foot ``(0, 0, min)`` and the shaft is
drawn as a tube of radius d up to the segments' base (:func:`shaft_outline`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.planning.dense_check import dense_path
from contiplan.planning.trajectory import Trajectory, joint_units
from contiplan.robot.kinematics import Robot, disk_centers, disk_frames, tip
from contiplan.scene.obstacles import Scene

#: Points per segment of the drawn backbone curve of a fixed-arc robot.
BACKBONE_POINTS = 24
#: Points on each drawn spacer-disk ring.
RING_POINTS = 25

#: Planner names as figure legends show them.
PLANNER_LABELS = {
    "bas-apf": "BAS-APF",
    "bas-apf-paper": "BAS-APF (paper's rule)",
    "apf-traverse": "traversal APF",
    "rrt-connect": "RRT-Connect",
}


def planner_label(name: str) -> str:
    """The legend name of a planner (its registry name when it has none)."""
    return PLANNER_LABELS.get(name, name)


def backbone(robot: Robot, q: ArrayLike) -> NDArray[np.float64]:
    """Points of the robot's backbone [mm], shape (..., P, 3), base first, tip last.

    On an insertion stage the first two points are the shaft's foot ``(0, 0, min)`` and the
    segments' base ``(0, 0, s)`` (the shaft is straight), so P grows by one. A fixed-arc
    segment is a circular arc, so it is drawn through ``BACKBONE_POINTS`` points
    per segment: the same robot with that many disks gives them, by the same kinematics. A
    disk-chain robot is drawn as the polyline through its disk centres (its links are
    straight), since more disks would change its arc length.
    """
    q = robot.check_configuration(q)
    if robot.model == "fixed-arc":
        fine = dataclasses.replace(robot, disks_per_segment=BACKBONE_POINTS)
        points = disk_centers(fine, q)
    else:
        points = disk_centers(robot, q)
    base = robot.root_frames(q)[..., None, :3, 3]  # (..., 1, 3): the segments' base
    if robot.insertion is not None:
        foot = np.zeros_like(base)
        foot[..., 2] = robot.insertion[0]
        base = np.concatenate([foot, base], axis=-2)
    return np.concatenate([base, points], axis=-2)


#: Straight lines along the drawn shaft's wall (besides its two end rings).
SHAFT_LINES = 4


def shaft_outline(robot: Robot, q: ArrayLike, radius: float | None = None) -> NDArray[np.float64]:
    """The insertion stage's shaft as a wire tube [mm], shape
    (..., 2 + SHAFT_LINES, RING_POINTS, 3): the rings of radius ``radius`` (default the
    body radius d) at its foot ``(0, 0, min)`` and at the segments' base ``(0, 0, s)``,
    then SHAFT_LINES straight lines along its wall from one to the other. Shape
    (..., 0, RING_POINTS, 3) for a robot without a stage: nothing to draw."""
    q = robot.check_configuration(q)
    lead = q.shape[:-1]
    if robot.insertion is None:
        return np.empty(lead + (0, RING_POINTS, 3))
    r = robot.body_radius if radius is None else radius
    low, s = robot.insertion[0], robot.insertion_of(q)
    angle = np.linspace(0.0, 2.0 * np.pi, RING_POINTS)
    ring = np.stack([r * np.cos(angle), r * np.sin(angle), np.zeros_like(angle)], axis=-1)
    out = np.empty(lead + (2 + SHAFT_LINES, RING_POINTS, 3))
    out[..., 0, :, :] = ring + [0.0, 0.0, low]
    out[..., 1, :, :] = ring
    out[..., 1, :, 2] = s[..., None]
    along = np.linspace(0.0, 1.0, RING_POINTS)
    for j in range(SHAFT_LINES):
        a = 2.0 * np.pi * j / SHAFT_LINES
        out[..., 2 + j, :, 0] = r * np.cos(a)
        out[..., 2 + j, :, 1] = r * np.sin(a)
        out[..., 2 + j, :, 2] = low + along * (s[..., None] - low)
    return out


def disk_rings(robot: Robot, q: ArrayLike, radius: float | None = None) -> NDArray[np.float64]:
    """Rings of the spacer disks [mm], shape (..., N*k, RING_POINTS, 3), closed (last = first).

    Each ring lies in its disk's x-y plane with radius ``radius``,
    by default the body radius d.
    """
    q = robot.check_configuration(q)
    r = robot.body_radius if radius is None else radius
    frames = disk_frames(robot, q)  # (..., N*k, 4, 4)
    angle = np.linspace(0.0, 2.0 * np.pi, RING_POINTS)
    local = r * np.stack([np.cos(angle), np.sin(angle), np.zeros_like(angle)], axis=-1)
    rot, origin = frames[..., :3, :3], frames[..., :3, 3]
    return origin[..., None, :] + np.einsum("...ij,pj->...pi", rot, local)


def sphere(center: ArrayLike, radius: float, n: int = 24) -> tuple[NDArray, NDArray, NDArray]:
    """Grid (x, y, z) [mm] of a sphere's surface, each of shape (n, n), for surface plots."""
    c = np.asarray(center, dtype=float)
    u = np.linspace(0.0, 2.0 * np.pi, n)
    v = np.linspace(0.0, np.pi, n)
    x = c[0] + radius * np.outer(np.cos(u), np.sin(v))
    y = c[1] + radius * np.outer(np.sin(u), np.sin(v))
    z = c[2] + radius * np.outer(np.ones_like(u), np.cos(v))
    return x, y, z


def edge_tip_path(robot: Robot, waypoints: ArrayLike, step: float = 0.01) -> NDArray[np.float64]:
    """The tip's path [mm], shape (n, 3), along the straight joint-space edges of a path.

    Each edge (waypoints (m, dof)) is cut so no joint moves more than ``step`` [rad] (the
    insertion s, if any, no more than ``step`` times the robot's length [mm]: its tip
    moves about as much), as :func:`contiplan.planning.measures.tip_path_length` measures it.
    """
    path = np.atleast_2d(np.asarray(waypoints, dtype=float))
    if len(path) < 2:
        return tip(robot, path)
    return tip(robot, dense_path(path, step, joint_units(robot)))


@dataclass(frozen=True)
class Motion:
    """The configurations the animation and the viewer show, one per frame.

    Attributes:
        t: time of each frame [s], shape (F,), increasing; the tracking phase continues the
            approach's clock.
        angles: configurations, shape (F, dof) (s [mm] first on an insertion stage).
        phase: ``"approach"`` or ``"tracking"`` per frame, length F.
    """

    t: NDArray[np.float64]
    angles: NDArray[np.float64]
    phase: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.t)


def motion_samples(
    trajectory: Trajectory, tracking: Mapping[str, Any] | None = None, frames: int = 60
) -> Motion:
    """``frames`` samples of the approach trajectory, then of the tracking motion if any.

    Args:
        trajectory: the smoothed approach (rebuilt from a plan record).
        tracking: a track record (``pipeline.track_record``); its sampled ``trajectory`` is
            used as stored, at evenly spaced sample indices, so no frame is interpolated.
        frames: total frames F >= 2. With tracking, two thirds go to the approach (it is
            where the robot goes around the obstacles) and the rest to the tracking line.
    """
    frames = max(int(frames), 2)
    track_t = track_q = None
    if tracking is not None and "trajectory" in tracking and frames >= 4:
        track_t = np.asarray(tracking["trajectory"]["t"], dtype=float)
        track_q = np.asarray(tracking["trajectory"]["angles"], dtype=float)
        if len(track_t) < 2:
            track_t = track_q = None
    n_track = 0 if track_t is None else frames // 3
    n_approach = frames - n_track
    t = trajectory.times(n_approach)
    q = trajectory.angles(t)
    phase = ["approach"] * n_approach
    if track_t is not None and track_q is not None and n_track:
        index = np.linspace(0, len(track_t) - 1, n_track + 1).round().astype(int)[1:]
        t = np.concatenate([t, trajectory.duration + track_t[index]])
        q = np.concatenate([q, track_q[index]])
        phase += ["tracking"] * n_track
    return Motion(t, q, tuple(phase))


def scene_bounds(
    robot: Robot, scene: Scene, *point_sets: ArrayLike, margin: float = 20.0
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(low, high) corners [mm], shape (3,) each, of a box that holds the base, the given
    robot points (n, 3) grown by the body radius (the disks stick out of the backbone by d),
    the spheres' ``D + d`` envelopes and the other shapes' bounds (``Shape.bounds``), with
    ``margin`` [mm] around."""
    low = np.zeros(3)
    high = np.zeros(3)
    for points in point_sets:
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        if len(p):
            low = np.minimum(low, p.min(axis=0) - robot.body_radius)
            high = np.maximum(high, p.max(axis=0) + robot.body_radius)
    if scene.obstacles:
        envelope = (scene.radii + robot.body_radius)[:, None]
        low = np.minimum(low, (scene.centers - envelope).min(axis=0))
        high = np.maximum(high, (scene.centers + envelope).max(axis=0))
    for shape in scene.shapes:
        lo, hi = shape.bounds()
        low, high = np.minimum(low, lo), np.maximum(high, hi)
    return low - margin, high + margin
