"""Geometry and forward kinematics of an N-segment cable-driven continuum robot.

A configuration ``q = [beta_1, gamma_1, ..., beta_N, gamma_N]`` [rad] has shape ``(..., 2N)``;
every function here is batched over the leading axes. A robot on an insertion stage
has one more coordinate in front, ``q = [s, beta_1, gamma_1, ...]``: the stage pushes the
segments' base to ``(0, 0, s)`` [mm] along the base's z axis; ``dof`` is then 2N + 1 and
:meth:`Robot.angles` / :meth:`Robot.insertion_of` split a configuration.

Each segment is a constant-curvature arc (paper eq. 4-5, with the typo of entry (2,1)
corrected) carrying ``k`` spacer disks at arc fractions ``j/k``; the last disk closes it.

The trigonometry is exact for every bend: ``1 - cos b`` is computed as ``2 sin^2(b/2)`` so no
precision is lost for small bends, and only for ``|b| < 1e-8`` (where the exact quotient is
0/0-prone) the quotients fall back to their leading series terms, which are exact there to
machine precision.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.errors import InputError, UnitWarning
from contiplan.validate import METRES_HINT, configuration_angles, non_negative, positive
from contiplan.validate import length as check_length

Model = Literal["fixed-arc", "disk-chain"]
MODELS: tuple[str, ...] = ("fixed-arc", "disk-chain")
Collision = Literal["body", "disks"]
COLLISIONS: tuple[str, ...] = ("body", "disks")

#: Below this |bend| [rad] the arc quotients use their series (see module docstring).
SERIES_BELOW = 1e-8
#: Cables per segment when ``cable_angles`` is not given (holes at 0, 90, 180, 270 deg).
DEFAULT_CABLES = 4
#: Two hole angles closer than this [deg] (modulo 360) are the same hole.
SAME_HOLE_DEG = 1e-9


@dataclass(frozen=True)
class Robot:
    """A cable-driven continuum robot.

    Attributes:
        segment_lengths: arc length ``L_i`` of each segment [mm]; N = its length. In the
            disk-chain model this is the straight length ``2 k l`` and is set from
            ``disk_half_spacing`` when omitted.
        disks_per_segment: spacer disks ``k`` per segment (the last closes the segment).
        body_radius: radius ``d`` of the tubular body [mm], added to each obstacle.
        cable_radius: distance ``r`` of the cable holes from the disk centre [mm]: one
            number for every cable, or N numbers, ``r_i`` for the cables of segment i (which
            run at that radius through every disk they pass).
        model: ``"fixed-arc"`` (constant arc length) or ``"disk-chain"`` (paper eq. 1-3: the
            arc length varies with the bend, ``L(beta) = beta l / tan(beta / 2k)``).
        disk_half_spacing: ``l`` [mm], half the distance between adjacent disks; required by
            the disk-chain model.
        angle_min, angle_max: per-coordinate limits [rad], shape (2N,). Default: beta in
            [-pi/2, pi/2], gamma in [-pi, pi].
        collision: what must clear the obstacles: ``"body"`` (the default), the
            tube of radius d around the whole backbone (every point of every arc; for the
            disk-chain model the links through the joints, see :mod:`contiplan.robot.backbone`);
            ``"disks"``, the paper's eq. 8, only the disk centres.
        self_collision: when True, non-adjacent segments' bodies (tubes of radius d) must
            not meet: part of the clearance, the certified check and the
            potential.
        cable_angles: angles [deg] of segment 1's cable holes, measured like gamma; their
            number is the cables per segment n, and segment i's holes are turned by
            ``(i - 1) 360 / (n N)``. Stored in [0, 360), in the given order.
            None (the default) means the paper's four, ``[0, 90, 180, 270]``.
        insertion: ``(min, max)`` [mm] of a prismatic insertion stage along the base's z
            axis, in front of the segments: the configuration then starts with
            ``s``, and the rigid shaft from ``(0, 0, min)`` to the segments' base
            ``(0, 0, s)`` is part of the body. None (the default): no stage.
        hole_turn: N angles [deg], ``tau_i``: the holes of segment i's cables are turned by
            ``tau_i`` about the disk axis from where ``cable_angles`` puts them (a robot
            whose holes were drilled or assembled a few degrees off; measured by
            calibration). None (the default) means no turn.
    """

    segment_lengths: tuple[float, ...]
    disks_per_segment: int
    body_radius: float
    cable_radius: float | tuple[float, ...]
    model: Model = "fixed-arc"
    disk_half_spacing: float | None = None
    angle_min: tuple[float, ...] | None = field(default=None)
    angle_max: tuple[float, ...] | None = field(default=None)
    collision: Collision = "body"
    self_collision: bool = False
    cable_angles: tuple[float, ...] | None = None
    insertion: tuple[float, float] | None = None
    hole_turn: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        lengths = _float_tuple("segment_lengths", self.segment_lengths)
        if not lengths:
            raise InputError("segment_lengths", list(lengths), "needs at least one segment")
        for i, length in enumerate(lengths):
            check_length(f"segment_lengths[{i}]", length)
        object.__setattr__(self, "segment_lengths", lengths)
        k = self.disks_per_segment
        if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1:
            raise InputError("disks_per_segment", k, "must be an integer >= 1")
        object.__setattr__(self, "disks_per_segment", int(k))
        radius = non_negative("body_radius", self.body_radius, "mm")
        object.__setattr__(self, "cable_radius", _radii(self.cable_radius, len(lengths)))
        if radius > min(lengths):
            warnings.warn(f"robot.body_radius = {radius:g} mm is larger than the shortest "
                          f"segment ({min(lengths):g} mm): {METRES_HINT}", UnitWarning,
                          stacklevel=3)  # fmt: skip
        if self.model not in MODELS:
            raise InputError("model", self.model, f"must be one of {', '.join(MODELS)}")
        if not isinstance(self.self_collision, bool | np.bool_):
            raise InputError("self_collision", self.self_collision, "must be true or false")
        if self.collision not in COLLISIONS:
            raise InputError("collision", self.collision, f"must be one of {', '.join(COLLISIONS)}")
        if self.model == "disk-chain":
            if self.disk_half_spacing is None:
                raise InputError("disk_half_spacing", None, "required by the disk-chain model")
            positive("disk_half_spacing", self.disk_half_spacing, "mm")
        n = len(lengths)
        lo = _limits("angle_min", self.angle_min, n, (-math.pi / 2, -math.pi))
        hi = _limits("angle_max", self.angle_max, n, (math.pi / 2, math.pi))
        for j, (a, b) in enumerate(zip(lo, hi, strict=True)):
            if a > b:
                raise InputError(f"angle_min[{j}]", a, f"must be <= angle_max[{j}] = {b}")
        if self.model == "disk-chain":
            # x = beta / 2k must stay below pi/2 or the chain's arc length turns negative
            bound = math.pi * int(k)
            for j in range(0, 2 * n, 2):
                for name, v in (("angle_min", lo[j]), ("angle_max", hi[j])):
                    if abs(v) >= bound:
                        raise InputError(
                            f"{name}[{j}]", v, f"disk-chain bends need |beta| < k*pi = {bound:.4f}"
                        )
        object.__setattr__(self, "angle_min", lo)
        object.__setattr__(self, "angle_max", hi)
        if self.cable_angles is not None:
            given = _hole_angles(self.cable_angles)
            spread = max(abs(float(v)) for v in self.cable_angles)
            if len(given) > 1 and spread <= 2 * math.pi + 1e-9:
                warnings.warn(f"robot.cable_angles = {list(self.cable_angles)} puts every hole "
                              f"within {spread:.3g} deg of 0: cable angles are in degrees: did "
                              "you give radians?", UnitWarning, stacklevel=3)  # fmt: skip
            object.__setattr__(self, "cable_angles", given)
        if self.insertion is not None:
            object.__setattr__(self, "insertion", _stage_range(self.insertion))
        if self.hole_turn is not None:
            object.__setattr__(self, "hole_turn", _per_segment("hole_turn", self.hole_turn, n))

    @property
    def segment_cable_radii(self) -> NDArray[np.float64]:
        """The hole radius ``r_i`` [mm] of each segment's cables, shape (N,)."""
        return np.broadcast_to(np.asarray(self.cable_radius, dtype=float), (self.n_segments,))

    @property
    def n_segments(self) -> int:
        """N, the number of segments."""
        return len(self.segment_lengths)

    @property
    def stage(self) -> int:
        """1 when the robot stands on an insertion stage (``q[0]`` is s), else 0."""
        return 0 if self.insertion is None else 1

    @property
    def dof(self) -> int:
        """The length of a configuration: 2N, or 2N + 1 with an insertion stage."""
        return self.stage + 2 * self.n_segments

    def angles(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """The bending angles [rad] of configurations q (..., dof), shape (..., 2N)."""
        return q[..., self.stage :]

    def insertion_of(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """The insertion s [mm] of configurations q (..., dof), shape (...): 0 without a
        stage."""
        return q[..., 0] if self.stage else np.zeros(q.shape[:-1])

    def root_frames(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """The segments' base frame, shape (..., 4, 4): the identity moved by s along z."""
        frames = np.broadcast_to(np.eye(4), q.shape[:-1] + (4, 4)).copy()
        frames[..., 2, 3] = self.insertion_of(q)
        return frames

    @property
    def n_disks(self) -> int:
        """N*k, the number of spacer disks (the collision control points)."""
        return self.n_segments * self.disks_per_segment

    @property
    def cables_per_segment(self) -> int:
        """n, the number of cables of each segment (4 unless ``cable_angles`` says otherwise)."""
        return DEFAULT_CABLES if self.cable_angles is None else len(self.cable_angles)

    @property
    def n_cables(self) -> int:
        """n N, the number of cables."""
        return self.cables_per_segment * self.n_segments

    @property
    def lower(self) -> NDArray[np.float64]:
        """Lower joint limits, shape (dof,): the stage's min [mm] first, then [rad]."""
        stage = () if self.insertion is None else self.insertion[:1]
        return np.asarray(stage + self.angle_min, dtype=float)  # type: ignore[operator]

    @property
    def upper(self) -> NDArray[np.float64]:
        """Upper joint limits, shape (dof,): the stage's max [mm] first, then [rad]."""
        stage = () if self.insertion is None else self.insertion[1:]
        return np.asarray(stage + self.angle_max, dtype=float)  # type: ignore[operator]

    @property
    def straight_lengths(self) -> NDArray[np.float64]:
        """Arc length of each straight segment [mm], shape (N,): ``L_i``, or ``2 k l``."""
        if self.model == "disk-chain":
            assert self.disk_half_spacing is not None
            return np.full(self.n_segments, 2 * self.disks_per_segment * self.disk_half_spacing)
        return np.asarray(self.segment_lengths, dtype=float)

    @property
    def total_length(self) -> float:
        """Length of the straight robot [mm]."""
        return float(self.straight_lengths.sum())

    def arc_lengths(self, q: ArrayLike) -> NDArray[np.float64]:
        """Arc length of each segment [mm], shape (..., N), at configurations q (..., dof).

        Constant in the fixed-arc model; ``beta l / tan(beta/2k)`` in the disk-chain model
        (paper eq. 3), which is ``2 k l`` at ``beta = 0``.
        """
        q = self.check_configuration(q)
        beta = self.angles(q)[..., 0::2]
        if self.model == "fixed-arc":
            return np.broadcast_to(self.straight_lengths, beta.shape).copy()
        x = beta / (2 * self.disks_per_segment)
        return self.straight_lengths * _x_over_tan(x)

    def check_configuration(self, q: ArrayLike, name: str = "angles") -> NDArray[np.float64]:
        """``q`` as a float array of shape (..., dof); raises InputError if it is not one."""
        arr = np.asarray(q, dtype=float)
        if arr.ndim == 0 or arr.shape[-1] != self.dof:
            stage = "the insertion s, then " if self.stage else ""
            raise InputError(
                name,
                _short(q),
                f"needs {self.dof} values ({stage}2 per segment, N = {self.n_segments})",
            )
        return arr


def segment_transform(beta: ArrayLike, gamma: ArrayLike, length: ArrayLike) -> NDArray:
    """Homogeneous transform of one constant-curvature arc (paper eq. 4, corrected).

    Args:
        beta: bending angle [rad], any shape S.
        gamma: direction of bending about the segment's base z axis [rad], shape S.
        length: arc length [mm], broadcastable to S.

    Returns:
        Transforms of shape S + (4, 4): rotation ``Rz(gamma) Ry(beta) Rz(-gamma)`` and
        position ``L [cos g (1-cos b)/b, sin g (1-cos b)/b, sin b / b]`` [mm].
    """
    b, g, length = np.broadcast_arrays(
        np.asarray(beta, float), np.asarray(gamma, float), np.asarray(length, float)
    )
    cb, sb = np.cos(b), np.sin(b)
    cg, sg = np.cos(g), np.sin(g)
    vers = 2.0 * np.sin(0.5 * b) ** 2  # 1 - cos b, without cancellation
    f, h = _arc_quotients(b)
    out = np.zeros(b.shape + (4, 4))
    out[..., 0, 0] = 1.0 - cg * cg * vers
    out[..., 0, 1] = -cg * sg * vers
    out[..., 0, 2] = cg * sb
    out[..., 1, 0] = -cg * sg * vers
    out[..., 1, 1] = 1.0 - sg * sg * vers
    out[..., 1, 2] = sg * sb
    out[..., 2, 0] = -cg * sb
    out[..., 2, 1] = -sg * sb
    out[..., 2, 2] = cb
    out[..., 0, 3] = length * cg * f
    out[..., 1, 3] = length * sg * f
    out[..., 2, 3] = length * h
    out[..., 3, 3] = 1.0
    return out


def segment_end_frames(robot: Robot, q: ArrayLike) -> NDArray[np.float64]:
    """Frames ``0T_i`` at the end of each segment, shape (..., N, 4, 4) (paper eq. 5)."""
    q = robot.check_configuration(q)
    angles = robot.angles(q)
    local = segment_transform(angles[..., 0::2], angles[..., 1::2], robot.arc_lengths(q))
    frames = np.empty_like(local)
    current = robot.root_frames(q)
    for i in range(robot.n_segments):
        current = current @ local[..., i, :, :]
        frames[..., i, :, :] = current
    return frames


def disk_frames(robot: Robot, q: ArrayLike) -> NDArray[np.float64]:
    """Frames of every spacer disk, shape (..., N*k, 4, 4), segment by segment.

    Disk j (1..k) of segment i is ``0T_{i-1} T(j beta_i / k, gamma_i, j L_i / k)``;
    disk k of segment i is the segment's end frame.
    """
    q = robot.check_configuration(q)
    k = robot.disks_per_segment
    frac = np.arange(1, k + 1) / k  # (k,)
    lengths = robot.arc_lengths(q)
    base = robot.root_frames(q)
    angles = robot.angles(q)
    frames = []
    for i in range(robot.n_segments):
        beta, gamma = angles[..., 2 * i, None], angles[..., 2 * i + 1, None]
        local = segment_transform(beta * frac, gamma, lengths[..., i, None] * frac)
        disks = base[..., None, :, :] @ local  # (..., k, 4, 4)
        frames.append(disks)
        base = disks[..., -1, :, :]
    return np.concatenate(frames, axis=-3)


def disk_centers(robot: Robot, q: ArrayLike) -> NDArray[np.float64]:
    """Disk centres [mm], shape (..., N*k, 3), for configurations q of shape (..., dof)."""
    return disk_frames(robot, q)[..., :3, 3]


def tip(robot: Robot, q: ArrayLike) -> NDArray[np.float64]:
    """Tip position [mm], shape (..., 3): the centre of the last disk (paper eq. 5)."""
    return segment_end_frames(robot, q)[..., -1, :3, 3]


def motion_bound(robot: Robot, q_from: ArrayLike, q_to: ArrayLike) -> float:
    """Upper bound [mm] on how far any point of the body's axis moves on the straight
    joint-space motion from q_from to q_to (both shape (dof,)).

    The insertion s moves every point by exactly its own change (rate 1 mm/mm).
    With ``S_i`` the straight length from the base of segment i to the tip,
    ``|dP/d beta_i| <= S_i`` (plus ``pi l / 2`` for the disk-chain arc length, whose
    derivative is bounded by that) and ``|dP/d gamma_i| <= |beta_i| S_i``: gamma turns the
    bending plane about the segment's base axis, moving the segment's end by at most
    ``L_i |beta_i| / 2`` and turning the distal frame by ``2 |sin(beta_i / 2)|``. Along the
    motion ``|beta_i|`` is at most its larger end value, so the sum of these rates times the
    joint steps bounds every disk's displacement. Tests check it against finite differences.

    The disk chain's body runs through its joints, each ``l`` along a disk's axis from the
    disk; that axis turns at most 1 rad per rad of ``beta_i`` and ``|beta_i|`` per rad of
    ``gamma_i``, so with ``collision = "body"`` the rates grow by ``l`` and ``|beta_i| l``.
    """
    a = robot.check_configuration(q_from)
    b = robot.check_configuration(q_to)
    return float(np.dot(motion_rates(robot, a, b), np.abs(b - a)))


def motion_rates(robot: Robot, q_from: NDArray, q_to: NDArray) -> NDArray[np.float64]:
    """Per-coordinate displacement rates [mm/rad, mm/mm for s], shape (..., dof), of the
    motions q_from -> q_to (..., dof), used by :func:`motion_bound`."""
    reach = np.cumsum(robot.straight_lengths[::-1])[::-1]  # S_i
    rate_beta = reach.copy()
    rate_gamma = reach.copy()
    if robot.model == "disk-chain":
        assert robot.disk_half_spacing is not None
        rate_beta += 0.5 * math.pi * robot.disk_half_spacing
        if robot.collision == "body":
            rate_beta += robot.disk_half_spacing
            rate_gamma += robot.disk_half_spacing
    a, b = robot.angles(q_from), robot.angles(q_to)
    beta_max = np.maximum(np.abs(a[..., 0::2]), np.abs(b[..., 0::2]))
    rates = np.empty(beta_max.shape[:-1] + (robot.dof,))
    rates[..., 0] = 1.0  # the stage's s, overwritten by beta_1 without one
    bends = robot.angles(rates)
    bends[..., 0::2] = rate_beta
    bends[..., 1::2] = beta_max * rate_gamma
    return rates


def _arc_quotients(b: NDArray) -> tuple[NDArray, NDArray]:
    """``(1 - cos b)/b`` and ``sin b / b``, exact, finite through b = 0."""
    small = np.abs(b) < SERIES_BELOW
    safe = np.where(small, 1.0, b)
    f = np.where(small, 0.5 * b, 2.0 * np.sin(0.5 * safe) ** 2 / safe)
    h = np.where(small, 1.0 - b * b / 6.0, np.sin(safe) / safe)
    return f, h


def _x_over_tan(x: NDArray) -> NDArray:
    """``x / tan x``, finite through x = 0."""
    small = np.abs(x) < SERIES_BELOW
    safe = np.where(small, 1.0, x)
    return np.where(small, 1.0 - x * x / 3.0, safe * np.cos(safe) / np.sin(safe))


def _float_tuple(name: str, values: object) -> tuple[float, ...]:
    try:
        items = tuple(float(v) for v in values)  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        raise InputError(name, values, "must be a list of numbers") from None
    for i, v in enumerate(items):
        if not math.isfinite(v):
            raise InputError(f"{name}[{i}]", v, "must be finite")
    return items


def _hole_angles(values: object) -> tuple[float, ...]:
    """``cable_angles`` [deg] as finite, distinct angles in [0, 360), or InputError."""
    if isinstance(values, str | bytes) or not hasattr(values, "__iter__"):
        raise InputError("cable_angles", values, "must be a list of angles [deg]")
    items = _float_tuple("cable_angles", values)
    if not items:
        raise InputError("cable_angles", [], "needs at least one hole angle [deg]")
    # -0.0 % 360 is 0.0; a tiny negative angle rounds up to 360.0, which is 0
    normal = tuple(0.0 if v % 360.0 == 360.0 else v % 360.0 for v in items)
    for j, a in enumerate(normal):
        for i in range(j):
            gap = abs(a - normal[i])
            if min(gap, 360.0 - gap) < SAME_HOLE_DEG:
                raise InputError(
                    f"cable_angles[{j}]",
                    items[j],
                    f"is the same hole as cable_angles[{i}] = {items[i]:g} (modulo 360)",
                )
    return normal


def _radii(values: object, n: int) -> float | tuple[float, ...]:
    """``cable_radius`` as a number >= 0 [mm], or as N of them, or InputError."""
    if isinstance(values, str | bytes) or not hasattr(values, "__iter__"):
        non_negative("cable_radius", values, "mm")
        return values  # type: ignore[return-value]  # a number, kept as given
    items = _per_segment("cable_radius", values, n)
    for i, v in enumerate(items):
        non_negative(f"cable_radius[{i}]", v, "mm")
    return items


def _per_segment(name: str, values: object, n: int) -> tuple[float, ...]:
    """N finite numbers, one per segment, or InputError naming ``name``."""
    if isinstance(values, str | bytes) or not hasattr(values, "__iter__"):
        raise InputError(name, values, f"must be a list of {n} numbers (one per segment)")
    items = _float_tuple(name, values)
    if len(items) != n:
        raise InputError(name, list(items), f"needs {n} values (one per segment, N = {n})")
    return items


def _stage_range(values: object) -> tuple[float, float]:
    """``insertion`` as (min, max) [mm] with min < max, or InputError."""
    if isinstance(values, str | bytes) or not hasattr(values, "__iter__"):
        raise InputError("insertion", values, "must be [min, max] [mm]")
    items = _float_tuple("insertion", values)
    if len(items) != 2:
        raise InputError("insertion", list(items), "needs 2 values: [min, max] [mm]")
    if not items[0] < items[1]:
        raise InputError("insertion", list(items), "needs min < max [mm]")
    return items[0], items[1]


def _limits(name: str, values: object, n: int, default: tuple[float, float]) -> tuple[float, ...]:
    if values is None:
        return default * n
    items = _float_tuple(name, values)
    if len(items) != 2 * n:
        raise InputError(name, list(items), f"needs {2 * n} values (2 per segment, N = {n})")
    configuration_angles(name, items)
    return items


def _short(q: object) -> object:
    try:
        return np.asarray(q).tolist()
    except Exception:  # an object numpy cannot convert: show it as it is
        return q
