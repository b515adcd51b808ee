"""The artificial potential field (paper eq. 9-12).

``U = U_att + U_rep``. The attraction acts on the tip's distance ``rho`` to the target; the
repulsion acts on every spacer disk (``robot.collision = "disks"``, eq. 11) or on the nearest
point of every piece of the body axis between two disks (``"body"``), and every
obstacle, and is summed over them.

A shape other than a sphere, and with self-collision a non-adjacent segment, repels each
piece as a sphere would that touched it where the piece comes closest: the piece's gap to it
(the lowest over samples of the piece, spaced as the compiled kernels sample them, less
their half spacing) is turned into a distance ``gap + d`` from the body's axis (``gap + 2 d``
for a segment) and repels by eq. 11. This module is the numpy reference of
:mod:`contiplan.kernels.potential` and :mod:`contiplan.kernels.shapes`, held to them by the
tests.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.errors import InputError
from contiplan.robot.backbone import piece_distances, segment_bases
from contiplan.robot.kinematics import Robot, disk_centers, disk_frames, segment_transform
from contiplan.scene.body_clearance import piece_clearance
from contiplan.scene.obstacles import Scene
from contiplan.scene.sdf_grids import lower_bound
from contiplan.scene.shapes import SHAPE_STEP, TUBE_STEP, Shape, Tube
from contiplan.validate import positive

Attraction = Literal["continuous", "paper"]


@dataclass(frozen=True)
class PotentialField:
    """Gains and ranges of the potential field.

    Attributes:
        k_a: attractive gain (paper: 10).
        k_r: repulsive gain [mm] (paper: 1).
        d_att: distance [mm] where the attraction turns from quadratic to conic.
        d_0: influence range [mm] of the repulsion, measured from the obstacle centre to a
            disk centre or to the body's axis (paper: 60).
        attraction: ``"continuous"`` (default): ``k_a rho^2`` inside ``d_att`` and
            ``k_a (2 d_att rho - d_att^2)`` outside, continuous with a continuous slope;
            ``"paper"``: eq. 10 as printed, ``k_a rho^2`` inside and ``k_a rho`` outside,
            discontinuous at ``d_att`` unless ``d_att = 1``.
    """

    k_a: float = 10.0
    k_r: float = 1.0
    d_att: float = 10.0
    d_0: float = 60.0
    attraction: Attraction = "continuous"

    def __post_init__(self) -> None:
        for name in ("k_a", "k_r", "d_att", "d_0"):
            positive(name, getattr(self, name))
        if self.attraction not in ("continuous", "paper"):
            raise InputError("attraction", self.attraction, "must be 'continuous' or 'paper'")

    def attractive(self, rho: ArrayLike) -> NDArray[np.float64]:
        """Attractive potential (eq. 10) of tip distances rho [mm], same shape."""
        rho = np.asarray(rho, dtype=float)
        near = self.k_a * rho**2
        if self.attraction == "paper":
            far = self.k_a * rho
        else:
            far = self.k_a * (2 * self.d_att * rho - self.d_att**2)
        return np.where(rho <= self.d_att, near, far)

    def repulsive(self, distance: ArrayLike, limit: ArrayLike) -> NDArray[np.float64]:
        """Repulsive potential (eq. 11) of centre distances [mm] against ``limit = D + d``.

        +inf inside the limit, ``k_r (1/distance - 1/d_0)`` up to ``d_0``, 0 beyond.
        """
        distance = np.asarray(distance, dtype=float)
        with np.errstate(divide="ignore"):
            inside = self.k_r * (1.0 / distance - 1.0 / self.d_0)
        out = np.where(distance > self.d_0, 0.0, inside)
        return np.where(distance <= limit, np.inf, out)

    def potential(
        self, robot: Robot, scene: Scene, target: ArrayLike, q: ArrayLike
    ) -> NDArray[np.float64] | float:
        """Total potential U(q) (eq. 9, 12), shape (...,), for q (..., 2N); target [mm] (3,)."""
        q = robot.check_configuration(q)
        p = disk_centers(robot, q)  # (..., N*k, 3); the last disk is the tip
        rho = np.linalg.norm(p[..., -1, :] - np.asarray(target, dtype=float), axis=-1)
        total = self.attractive(rho)
        if scene.obstacles:
            if robot.collision == "disks":
                gap = np.linalg.norm(p[..., :, None, :] - scene.centers, axis=-1)
            else:
                gap = piece_distances(robot, q, scene.centers)
            rep = self.repulsive(gap, scene.radii + robot.body_radius)
            total = total + rep.sum(axis=(-2, -1))
        if scene.shapes or robot.self_collision:
            flat = q.reshape(-1, q.shape[-1])
            extra = np.array([self._shape_repulsion(robot, scene, one) for one in flat])
            total = total + extra.reshape(q.shape[:-1])
        return float(total) if np.ndim(total) == 0 else total

    def _shape_repulsion(
        self, robot: Robot, scene: Scene, q: NDArray[np.float64], refined_shift: float = 0.0
    ) -> float:
        """The shapes' and the self-collision's repulsion of one configuration q (dof,).

        A piece of the whole body whose sampled gap shows no clearance has its gap computed
        exactly (:func:`~contiplan.scene.body_clearance.piece_clearance`), as the compiled
        kernels refine it, so that only a true contact makes U infinite; those refined
        gaps are lowered by ``refined_shift`` [mm] (the compiled refinement reports a lower
        bound at most its tolerance below the true gap: a shift of that tolerance brackets
        its potential from above)."""
        d = robot.body_radius
        whole = robot.collision == "body"
        total = 0.0
        pieces: dict[int, int] = {}
        for i, points, slack in piece_samples(robot, scene, q):
            j = pieces[i] = pieces.get(i, -1) + 1
            terms = []
            if scene.shapes:
                gaps = [shape_lower_distance(shape, points) for shape in scene.shapes]
                gap = float(np.min(gaps)) - d - slack
                if whole and gap <= 0.0:
                    alone = Scene([], scene.shapes)
                    shapes_only = dataclasses.replace(robot, self_collision=False)
                    gap = piece_clearance(shapes_only, alone, q, i, j) - refined_shift
                terms.append((gap, d))
            if robot.self_collision and i + 2 < robot.n_segments:
                k = robot.disks_per_segment
                outer = piece_distances(robot, q, points)[(i + 2) * k :]
                gap = float(outer.min()) - 2.0 * d - slack
                if whole and gap <= 0.0:
                    gap = piece_clearance(robot, Scene([]), q, i, j) - refined_shift
                terms.append((gap, 2.0 * d))
            for gap, limit in terms:
                if gap <= 0.0:
                    return np.inf
                if gap + limit <= self.d_0:
                    total += self.k_r * (1.0 / (gap + limit) - 1.0 / self.d_0)
        return total


def shape_lower_distance(shape: Shape, points: NDArray[np.float64]) -> NDArray[np.float64]:
    """The lower bound [mm] of a shape's signed distance at points (n, 3) that the compiled
    kernels use: its grids' for a shape packed as grids, else its exact signed distance."""
    grids = shape.pack()[2]
    if grids:
        return lower_bound(grids, points)
    return shape.signed_distance(points)


def piece_samples(
    robot: Robot, scene: Scene, q: NDArray[np.float64]
) -> Iterator[tuple[int, NDArray[np.float64], float]]:
    """(segment i, the sample points (m, 3) [mm] of one of its pieces, their half spacing
    [mm]) for every piece of configuration q (dof,), as the compiled kernels sample the body
    against shapes: midpoints of m equal parts of the piece's arc (or of each of its two
    links), or the disk centre alone with ``collision = "disks"``."""
    step = TUBE_STEP if any(isinstance(s, Tube) for s in scene.shapes) else SHAPE_STEP
    k = robot.disks_per_segment
    frames = disk_frames(robot, q)
    bases = segment_bases(robot, q)
    angles = robot.angles(q)
    arcs = robot.arc_lengths(q)
    for i in range(robot.n_segments):
        for j in range(k):
            row = i * k + j
            if robot.collision == "disks":
                yield i, frames[row, :3, 3][None, :], 0.0
                continue
            if robot.model == "disk-chain":
                assert robot.disk_half_spacing is not None
                half = max(1, math.ceil(arcs[i] / (2.0 * k * step)))
                lower = bases[i] if j == 0 else frames[row - 1]
                a, b = lower[:3, 3], frames[row, :3, 3]
                joint = a + robot.disk_half_spacing * lower[:3, 2]
                f = ((np.arange(half) + 0.5) / half)[:, None]
                points = np.concatenate([a + f * (joint - a), joint + f * (b - joint)])
                yield i, points, 0.5 * step
                continue
            piece = arcs[i] / k
            m = max(1, math.ceil(piece / step))
            t = (j + (np.arange(m) + 0.5) / m) / k  # fractions of the segment's arc
            local = segment_transform(angles[2 * i] * t, angles[2 * i + 1], arcs[i] * t)
            yield i, (bases[i] @ local)[:, :3, 3], 0.5 * piece / m
