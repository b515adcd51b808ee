"""Obstacles and the collision model (paper eq. 8, and the whole body).

The body radius d is added to each obstacle. With ``robot.collision = "body"`` (the default)
the whole backbone must stay farther than ``D + d`` from every obstacle centre (the tube of
radius d around it clears the sphere); with ``"disks"`` only the disk centres (the paper's
eq. 8). Clearance is ``min |p - Q| - (D + d)`` over those points and the obstacles [mm]; > 0 is
free.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.errors import InputError
from contiplan.robot.backbone import piece_distances
from contiplan.robot.kinematics import Robot, disk_centers, motion_bound
from contiplan.scene.obstacle_motion import Motion, Waypoints
from contiplan.scene.shapes import Shape
from contiplan.validate import positive


@dataclass(frozen=True)
class Obstacle:
    """A sphere: centre [mm], shape (3,), and radius D [mm]; with a ``motion``
    the centre is its position at t = 0."""

    center: tuple[float, float, float]
    radius: float
    motion: Motion | None = None

    def __post_init__(self) -> None:
        try:
            c = tuple(float(v) for v in self.center)
        except (TypeError, ValueError):
            raise InputError("center", self.center, "must be 3 numbers") from None
        if len(c) != 3:
            raise InputError("center", list(c), "must be 3 numbers [mm]")
        for i, v in enumerate(c):
            if not math.isfinite(v):
                raise InputError(f"center[{i}]", v, "must be finite")
        r = positive("radius", self.radius, "mm")
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "radius", r)
        if self.motion is not None and not isinstance(self.motion, Motion):
            raise InputError(
                "motion", self.motion, "must be a contiplan.scene.obstacle_motion.Motion"
            )
        if isinstance(self.motion, Waypoints):
            self.motion.check_center(c)

    @property
    def moving(self) -> bool:
        """True when the obstacle moves at some time."""
        return self.motion is not None and self.motion.max_speed > 0

    def center_at(self, t: float) -> tuple[float, float, float]:
        """Centre [mm] at time t [s]."""
        if self.motion is None:
            return self.center
        x, y, z = self.motion.position(self.center, t)
        return float(x), float(y), float(z)


@dataclass(frozen=True)
class Scene:
    """The obstacles around the robot: spheres (:class:`Obstacle`, which may move) and
    other shapes (:mod:`contiplan.scene.shapes`: capsules, boxes, meshes, point clouds)."""

    obstacles: tuple[Obstacle, ...] = ()
    shapes: tuple[Shape, ...] = ()

    def __init__(self, obstacles: Iterable[Obstacle] = (), shapes: Iterable[Shape] = ()) -> None:
        object.__setattr__(self, "obstacles", tuple(obstacles))
        object.__setattr__(self, "shapes", tuple(shapes))

    @property
    def moving(self) -> bool:
        """True when some obstacle moves."""
        return any(o.moving for o in self.obstacles)

    @property
    def max_speed(self) -> float:
        """The fastest any obstacle moves [mm/s]."""
        return max((o.motion.max_speed for o in self.obstacles if o.motion), default=0.0)

    def at(self, t: float) -> Scene:
        """The obstacles standing where they are at time t [s] (no motion)."""
        return Scene((Obstacle(o.center_at(t), o.radius) for o in self.obstacles), self.shapes)

    @property
    def centers(self) -> NDArray[np.float64]:
        """Obstacle centres [mm], shape (M, 3)."""
        return np.array([o.center for o in self.obstacles], dtype=float).reshape(-1, 3)

    @property
    def radii(self) -> NDArray[np.float64]:
        """Obstacle radii D [mm], shape (M,)."""
        return np.array([o.radius for o in self.obstacles], dtype=float)

    def disk_distances(self, robot: Robot, q: ArrayLike) -> NDArray[np.float64]:
        """``|p_i - Q_m| - (D_m + d)`` [mm], shape (..., N*k, M), for q of shape (..., 2N)."""
        p = disk_centers(robot, q)
        gap = np.linalg.norm(p[..., :, None, :] - self.centers, axis=-1)
        return gap - (self.radii + robot.body_radius)

    def distances(self, robot: Robot, q: ArrayLike) -> NDArray[np.float64]:
        """Gaps [mm] of the robot's collision model, shape (..., N*k, M): of each disk centre
        (``"disks"``) or of each piece of the body axis between two disks (``"body"``), to
        each obstacle's ``D + d``."""
        if robot.collision == "disks":
            return self.disk_distances(robot, q)
        return piece_distances(robot, q, self.centers) - (self.radii + robot.body_radius)

    def clearance(self, robot: Robot, q: ArrayLike) -> NDArray[np.float64] | float:
        """Clearance [mm], shape (...,), for configurations q (..., 2N); +inf with no obstacle.

        The true distance of the body to the obstacles (negative inside one): in closed form
        for spheres alone; with other shapes, self-collision or an insertion stage's shaft,
        minimised along the backbone within 0.001 mm
        (:func:`contiplan.scene.body_clearance.body_clearance`)."""
        q = robot.check_configuration(q)
        if self.shapes or robot.self_collision or robot.stage:
            from contiplan.scene.body_clearance import body_clearance

            flat = q.reshape(-1, q.shape[-1])
            out = np.array([body_clearance(robot, self, one) for one in flat]).reshape(
                q.shape[:-1])  # fmt: skip
        elif not self.obstacles:
            out = np.full(q.shape[:-1], np.inf)
        else:
            out = self.distances(robot, q).min(axis=(-2, -1))
        return float(out) if out.ndim == 0 else out

    def is_free(self, robot: Robot, q: ArrayLike) -> NDArray[np.bool_] | bool:
        """True where the configuration is collision-free (clearance > 0), shape (...,)."""
        free = np.asarray(self.clearance(robot, q)) > 0
        return bool(free) if free.ndim == 0 else free

    def motion_clearance(
        self, robot: Robot, q_from: ArrayLike, q_to: ArrayLike, resolution: float = 1.0
    ) -> float:
        """Lowest clearance [mm] on the straight joint-space motion from q_from to q_to.

        The motion is sampled so that no point moves more than ``resolution`` [mm] between
        consecutive samples (see :func:`contiplan.robot.kinematics.motion_bound`). Every
        configuration in between is within ``resolution / 2`` of a sample, so the true minimum is at
        least the returned value minus ``resolution / 2``.
        """
        return float(self.motion_samples_clearance(robot, q_from, q_to, resolution).min())

    def motion_is_free(
        self, robot: Robot, q_from: ArrayLike, q_to: ArrayLike, resolution: float = 1.0
    ) -> bool:
        """True if the straight joint-space motion is provably collision-free.

        Certified, not merely sampled: every sample must have clearance above
        ``resolution / 2``, and no configuration of the motion is farther than that (in
        displacement of the robot's points) from a sample, so the clearance stays > 0 along
        the whole motion.
        """
        clear = self.motion_samples_clearance(robot, q_from, q_to, resolution)
        return bool(np.all(clear > resolution / 2))

    def motion_samples_clearance(
        self, robot: Robot, q_from: ArrayLike, q_to: ArrayLike, resolution: float
    ) -> NDArray[np.float64]:
        """Clearance [mm] at the samples of the motion, shape (n,), endpoints included."""
        positive("resolution", resolution, "mm")
        a = robot.check_configuration(q_from)
        b = robot.check_configuration(q_to)
        steps = max(1, math.ceil(motion_bound(robot, a, b) / resolution))
        t = np.linspace(0.0, 1.0, steps + 1)[:, None]
        return np.asarray(self.clearance(robot, a + t * (b - a)))

    def path_clearance(self, robot: Robot, waypoints: ArrayLike, resolution: float = 1.0) -> float:
        """Lowest sampled clearance [mm] along a waypoint path, edges included."""
        path = np.atleast_2d(robot.check_configuration(waypoints))
        if len(path) == 1:
            return float(self.clearance(robot, path[0]))
        return min(
            self.motion_clearance(robot, a, b, resolution)
            for a, b in zip(path[:-1], path[1:], strict=True)
        )
