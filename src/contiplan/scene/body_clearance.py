"""The exact clearance of the robot's body to a scene: every point of the backbone, not samples.

The body is the tube of radius d around the backbone (and around an insertion stage's shaft),
so its clearance is the lowest signed distance of a backbone point to an obstacle, minus d.
Along each piece of the backbone (an arc between two disks, a link of the disk chain, the
shaft) that distance is minimised by branch and bound on the arc length: an interval of
the piece is discarded once a lower bound on the distance over it is no lower than the best
value found (less the tolerance), and split in two otherwise. Two lower bounds are used,
whichever is higher:

- **Lipschitz**: a signed distance changes by at most the arc length travelled, so over an
  interval of length w whose ends have distances f_a, f_b the distance is at least
  ``(f_a + f_b - w) / 2``;
- **chord**: every point of a sub-arc lies within its sagitta ``h = (1 - cos(kappa w / 2)) /
  kappa`` of the chord between its ends, so the distance over the sub-arc is at least the
  lowest distance over the chord, less h. A shape that knows its lowest distance over a
  straight segment (:meth:`~contiplan.scene.shapes.Shape.segment_lower`) gives it: closed
  forms for spheres and capsules, a convex minimisation for boxes, candidates near the
  segment for meshes and point clouds. On a straight body beside a flat wall this bound is
  exact at once, where the Lipschitz bound would need ever smaller intervals.

The result is within ``tolerance`` [mm] above the true clearance (the true value lies in
``[result - tolerance, result]``). Non-adjacent segments of a robot with self-collision are
obstacles of one another (distance between the axes, less 2 d), bounded the Lipschitz way.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from contiplan.robot.backbone import piece_distances, segment_bases, segment_distances
from contiplan.robot.kinematics import Robot, disk_frames
from contiplan.scene.meshes import EXACT_WITHIN

if TYPE_CHECKING:  # read by attribute: obstacles.Scene.clearance calls this module
    from contiplan.scene.obstacles import Scene

#: Default tolerance [mm] of the exact clearance.
TOLERANCE = 1e-3
#: The most intervals kept at once, and the most rounds of splitting: past them the lowest
#: lower bound left is returned (still a lower bound, less tight than the tolerance).
MAX_INTERVALS = 200_000
MAX_ROUNDS = 64


@dataclass(frozen=True)
class Pieces:
    """The backbone of one configuration as pieces parametrised by arc length.

    A piece starts at ``origin`` (n, 3) [mm] with frame ``rotation`` (n, 3, 3), bends with
    curvature ``kappa`` (n,) [1/mm] in the direction ``(cos gamma, sin gamma)`` of its frame,
    starts ``offset`` (n,) [mm] into its arc and is ``length`` (n,) [mm] long; ``segment``
    (n,) is its segment's index (-1 for the shaft).
    """

    origin: NDArray[np.float64]
    rotation: NDArray[np.float64]
    cos_gamma: NDArray[np.float64]
    sin_gamma: NDArray[np.float64]
    kappa: NDArray[np.float64]
    offset: NDArray[np.float64]
    length: NDArray[np.float64]
    segment: NDArray[np.int64]

    def at(self, index: NDArray[np.int64], s: NDArray[np.float64]) -> NDArray[np.float64]:
        """Points [mm] (m, 3) at arc lengths s (m,) [mm] from the start of pieces ``index``."""
        kappa = self.kappa[index]
        arc = self.offset[index] + s
        b = kappa * arc
        small = np.abs(b) < 1e-8
        safe = np.where(small, 1.0, kappa)
        u = np.where(small, 0.5 * b * arc, 2.0 * np.sin(0.5 * b) ** 2 / safe)
        w = np.where(small, arc * (1.0 - b * b / 6.0), np.sin(b) / safe)
        local = np.stack([u * self.cos_gamma[index], u * self.sin_gamma[index], w], axis=1)
        return self.origin[index] + np.einsum("mij,mj->mi", self.rotation[index], local)

    def sagitta(self, index: NDArray[np.int64], width: NDArray[np.float64]) -> NDArray[np.float64]:
        """The farthest [mm] a sub-arc of length ``width`` of pieces ``index`` strays from its
        chord."""
        kappa = np.abs(self.kappa[index])
        safe = np.where(kappa > 0, kappa, 1.0)
        return np.where(kappa > 0, 2.0 * np.sin(0.25 * kappa * width) ** 2 / safe, 0.0)


def backbone_pieces(robot: Robot, q: NDArray[np.float64]) -> Pieces:
    """The :class:`Pieces` of configuration q (dof,): each segment's k arcs (the disk
    chain's 2 k links), and the shaft of an insertion stage when it shows."""
    k = robot.disks_per_segment
    bases = segment_bases(robot, q)
    frames = disk_frames(robot, q)
    parts: list[tuple] = []
    if robot.stage and q[0] > robot.insertion[0]:  # type: ignore[index]
        parts.append(_straight(np.array([0.0, 0.0, robot.insertion[0]]),  # type: ignore[index]
                               bases[0, :3, 3], -1))  # fmt: skip
    if robot.model == "disk-chain":
        assert robot.disk_half_spacing is not None
        for i in range(robot.n_segments):
            for j in range(k):
                lower = bases[i] if j == 0 else frames[i * k + j - 1]
                joint = lower[:3, 3] + robot.disk_half_spacing * lower[:3, 2]
                parts.append(_straight(lower[:3, 3], joint, i))
                parts.append(_straight(joint, frames[i * k + j, :3, 3], i))
    else:
        angles = robot.angles(q)
        arcs = robot.arc_lengths(q)
        for i in range(robot.n_segments):
            beta, gamma, arc = angles[2 * i], angles[2 * i + 1], arcs[i]
            for j in range(k):
                parts.append((bases[i, :3, 3], bases[i, :3, :3], math.cos(gamma),
                              math.sin(gamma), beta / arc, j * arc / k, arc / k, i))  # fmt: skip
    origin, rotation, cos_g, sin_g, kappa, offset, length, segment = zip(*parts, strict=True)
    return Pieces(np.array(origin, dtype=float), np.array(rotation, dtype=float),
                  np.array(cos_g, dtype=float), np.array(sin_g, dtype=float),
                  np.array(kappa, dtype=float), np.array(offset, dtype=float),
                  np.array(length, dtype=float), np.array(segment, dtype=np.int64))  # fmt: skip


def _straight(a: NDArray[np.float64], b: NDArray[np.float64], segment: int) -> tuple:
    """A straight piece from a to b: a frame whose z axis points along it."""
    axis = b - a
    length = float(np.linalg.norm(axis))
    z = axis / length if length > 0 else np.array([0.0, 0.0, 1.0])
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    frame = np.column_stack([x, np.cross(z, x), z])
    return a, frame, 1.0, 0.0, 0.0, 0.0, length, segment


def body_clearance(
    robot: Robot, scene: Scene, q: NDArray[np.float64], tolerance: float = TOLERANCE
) -> float:
    """The clearance [mm] of configuration q (dof,): the lowest distance of the body to any
    obstacle (negative inside one), within ``tolerance`` above the true value; +inf with no
    obstacle."""
    q = robot.check_configuration(q).reshape(-1)
    if not (scene.obstacles or scene.shapes or robot.self_collision):
        return math.inf
    if robot.collision == "disks":
        return _disk_clearance(robot, scene, q)
    pieces = backbone_pieces(robot, q)
    terms = _Terms(robot, scene, q, pieces)
    return _minimise(pieces, terms, tolerance) - robot.body_radius


def piece_clearance(
    robot: Robot,
    scene: Scene,
    q: NDArray[np.float64],
    segment: int,
    piece: int,
    tolerance: float = TOLERANCE,
) -> float:
    """The clearance [mm] of one piece of the body of configuration q (dof,), as
    :func:`body_clearance` gives the whole body's: the arc between disks ``piece`` - 1 and
    ``piece`` of ``segment`` (0-based; the disk chain's two links there), to the scene's
    obstacles and, with self-collision, to the segments from ``segment`` + 2 on."""
    q = robot.check_configuration(q).reshape(-1)
    pieces = backbone_pieces(robot, q)
    per_disk = 2 if robot.model == "disk-chain" else 1
    first = np.flatnonzero(pieces.segment == segment)[0] + per_disk * piece
    chosen = np.arange(first, first + per_disk)
    one = Pieces(*(getattr(pieces, f.name)[chosen] for f in dataclasses.fields(Pieces)))
    terms = _Terms(robot, scene, q, one)
    return _minimise(one, terms, tolerance) - robot.body_radius


def _disk_clearance(robot: Robot, scene: Scene, q: NDArray[np.float64]) -> float:
    """The paper's model: the disk centres alone (no branch and bound: points are exact)."""
    centers = disk_frames(robot, q)[:, :3, 3]
    lowest = math.inf
    if scene.obstacles:
        gaps = np.linalg.norm(centers[:, None, :] - scene.centers, axis=2) - scene.radii
        lowest = float(gaps.min())
    for shape in scene.shapes:
        lowest = min(lowest, float(shape.signed_distance(centers).min()))
    if robot.self_collision:
        k = robot.disks_per_segment
        for i in range(robot.n_segments - 2):
            outer = piece_distances(robot, q, centers[i * k : (i + 1) * k])[(i + 2) * k :]
            lowest = min(lowest, float(outer.min()) - robot.body_radius)
    return lowest - robot.body_radius


class _Terms:
    """The distances the body's pieces are minimised over: each obstacle's signed distance
    (d not yet subtracted) and, with self-collision, the distance to the outer segments'
    axes less d (so that subtracting d once more gives the gap between the two tubes)."""

    def __init__(self, robot: Robot, scene: Scene, q: NDArray[np.float64], pieces: Pieces):
        self.robot, self.scene, self.q, self.pieces = robot, scene, q, pieces
        #: per term, how far below the truth its values may be far from it (see
        #: Shape.far_accuracy): there the search need not go finer
        self.far = np.array([0.0] * len(scene.obstacles)
                            + [s.far_accuracy for s in scene.shapes]
                            + [0.0] * robot.self_collision)  # fmt: skip

    def values(self, index: NDArray[np.int64], points: NDArray[np.float64]) -> NDArray:
        """Distances (m, T) [mm] of points (m, 3) of pieces ``index``, one column a term."""
        columns = []
        scene = self.scene
        if scene.obstacles:
            columns.append(np.linalg.norm(points[:, None, :] - scene.centers, axis=2)
                           - scene.radii)  # fmt: skip
        for shape in scene.shapes:
            columns.append(shape.signed_distance(points)[:, None])
        if self.robot.self_collision:
            columns.append(self._self(index, points)[:, None])
        return np.concatenate(columns, axis=1)

    def _self(self, index: NDArray[np.int64], points: NDArray[np.float64]) -> NDArray:
        robot = self.robot
        k = robot.disks_per_segment
        segment = self.pieces.segment[index]
        out = np.full(len(points), np.inf)
        for i in range(robot.n_segments - 2):
            mine = segment == i
            if mine.any():
                outer = piece_distances(robot, self.q, points[mine])[(i + 2) * k :]
                out[mine] = outer.min(axis=0) - robot.body_radius
        return out

    def chord_lower(self, a: NDArray[np.float64], b: NDArray[np.float64], bound: float):
        """Per term, a lower bound (m, T) of the distance over the straight segments a-b (m,
        3), or -inf where a term has none; ``bound`` [mm] is the best value found so far
        (terms may stop looking beyond it)."""
        columns = []
        scene = self.scene
        if scene.obstacles:
            columns.append(segment_distances(scene.centers, a[:, None, :], b[:, None, :])
                           - scene.radii)  # fmt: skip
        for shape in scene.shapes:
            columns.append(shape.segment_lower(a, b, bound)[:, None])
        if self.robot.self_collision:
            columns.append(np.full((len(a), 1), -np.inf))
        return np.concatenate(columns, axis=1)


def _minimise(pieces: Pieces, terms: _Terms, tolerance: float) -> float:
    """Branch and bound over every piece at once (see the module docstring): the lowest
    value of any term along the backbone, within ``tolerance``."""
    index = np.arange(len(pieces.length))
    lo, hi = np.zeros(len(index)), pieces.length.copy()
    f_lo = terms.values(index, pieces.at(index, lo))
    f_hi = terms.values(index, pieces.at(index, hi))
    best = float(min(f_lo.min(), f_hi.min()))
    for _ in range(MAX_ROUNDS):
        width = hi - lo
        lower = _lower(pieces, terms, index, lo, hi, f_lo, f_hi, width, best)
        # a term need not be searched finer than it is accurate: far from a shape whose far
        # values are approximate (EXACT_WITHIN), to its far accuracy
        slack = np.where(best > EXACT_WITHIN, np.maximum(terms.far, tolerance), tolerance)
        keep = (lower < best - slack).any(axis=1)
        if not keep.any():
            return best
        if keep.sum() > MAX_INTERVALS:
            return float(min(best, lower.min()))
        index, lo, hi, f_lo, f_hi = index[keep], lo[keep], hi[keep], f_lo[keep], f_hi[keep]
        mid = 0.5 * (lo + hi)
        f_mid = terms.values(index, pieces.at(index, mid))
        best = min(best, float(f_mid.min()))
        index = np.concatenate([index, index])
        lo, hi = np.concatenate([lo, mid]), np.concatenate([mid, hi])
        f_lo, f_hi = np.concatenate([f_lo, f_mid]), np.concatenate([f_mid, f_hi])
    width = hi - lo
    return float(min(best, _lower(pieces, terms, index, lo, hi, f_lo, f_hi, width, best).min()))


def _lower(pieces, terms, index, lo, hi, f_lo, f_hi, width, best):
    """Each term's better lower bound over each interval, shape (m, T) (the chord bound only
    where the Lipschitz one would not discard the interval)."""
    lower = 0.5 * (f_lo + f_hi - width[:, None])
    open_ = np.flatnonzero(lower.min(axis=1) < best)
    if len(open_):
        sub = index[open_]
        a, b = pieces.at(sub, lo[open_]), pieces.at(sub, hi[open_])
        chord = terms.chord_lower(a, b, best) - pieces.sagitta(sub, width[open_])[:, None]
        lower[open_] = np.maximum(lower[open_], chord)
    return lower
