"""Obstacle shapes beyond the sphere: the :class:`Shape` interface, its registry,
and the primitives: capsule, oriented box, tube.

Each shape is one class that knows its exact signed distance [mm] (negative inside) for
points, its bounds, its ``[[obstacles]]`` table (read with :meth:`Shape.from_table`, written
with :meth:`Shape.to_dict`), and how to pack itself for the compiled kernels
(:meth:`Shape.pack`). A class registers itself under its table name (``shape = "capsule"``)
when it is defined: :data:`SHAPES`. Primitives pack a few parameters that the kernels
evaluate in closed form under the class's ``kind`` code; every other shape packs
signed-distance grids (:mod:`contiplan.scene.sdf_grids`), sampled once from its own signed
distance, whose proven error the kernels subtract. Meshes and point clouds are in
:mod:`contiplan.scene.meshes` and :mod:`contiplan.scene.point_clouds`; spheres stay
:class:`contiplan.scene.obstacles.Obstacle`, with their own closed form.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.errors import InputError
from contiplan.robot.backbone import segment_distances, segment_pair_distances
from contiplan.validate import positive, vector

if TYPE_CHECKING:
    from contiplan.scene.sdf_grids import SdfGrid

#: Floats per shape in the packed parameter table.
PARAMS = 16
#: Sampling step [mm] of the body axis against shapes other than spheres (and against the
#: robot's own segments): every point of the axis is within half of it of a sample.
SHAPE_STEP = 5.0
#: The step [mm] in a scene with a tube: a lumen leaves the body a few mm of play, of which
#: the sampling would otherwise take up to half of SHAPE_STEP.
TUBE_STEP = 1.0
#: Every shape class by its table name, filled as the classes are defined (a class of a
#: program's own registers the same way: subclass :class:`Shape` and name it).
SHAPES: dict[str, type[Shape]] = {}


def quaternion_matrix(q: ArrayLike, name: str = "rotation") -> NDArray[np.float64]:
    """Rotation matrix (3, 3) of a unit quaternion [w, x, y, z] (normalised within 1e-6)."""
    v = vector(name, q, 4)
    norm = math.sqrt(sum(c * c for c in v))
    if abs(norm - 1.0) > 1e-6:
        raise InputError(name, list(v), f"must be a unit quaternion [w, x, y, z] (norm {norm:g})")
    w, x, y, z = (c / norm for c in v)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


class Shape:
    """An obstacle's geometry: exact signed distance, bounds, table form, packed form.

    Class attributes:
        shape: the table's ``shape`` name; a subclass that sets it is registered in
            :data:`SHAPES`, so scenario files can name it.
        kind: the compiled kernels' code for it. The kernels evaluate kinds 1 (capsule), 2
            (box) and 4 (tube) in closed form; 3, the default, is any shape packed as
            signed-distance grids.
        required, optional: the fields of its ``[[obstacles]]`` table.
        far_accuracy: how far below the truth [mm] :meth:`signed_distance` may be at
            points beyond ``EXACT_WITHIN`` of the shape (0: exact everywhere).
    """

    shape: ClassVar[str]
    kind: ClassVar[int] = 3
    far_accuracy: ClassVar[float] = 0.0
    required: ClassVar[tuple[str, ...]] = ()
    optional: ClassVar[tuple[str, ...]] = ()

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        name = cls.__dict__.get("shape")
        if isinstance(name, str):
            SHAPES[name] = cls

    @classmethod
    def from_table(cls, table: Mapping[str, Any], base: Path | None) -> Shape:
        """The shape of an ``[[obstacles]]`` table (its fields: :attr:`required` and
        :attr:`optional`); ``base`` is the folder relative file names start from."""
        raise NotImplementedError

    def _once(self, name: str, build: Callable[[], Any]) -> Any:
        """``build()`` the first time, then the same object (for what is dear to make: trees,
        grids); shapes with a ``_cache`` dict field keep them there, others build anew."""
        cache = getattr(self, "_cache", None)
        if cache is None:
            return build()
        if name not in cache:
            cache[name] = build()
        return cache[name]

    def signed_distance(self, points: ArrayLike) -> NDArray[np.float64]:
        """Signed distance [mm] from points (n, 3) to the shape, shape (n,); < 0 inside."""
        raise NotImplementedError

    def lower_distance(self, points: ArrayLike) -> NDArray[np.float64]:
        """A lower bound [mm] on the signed distance at points (n, 3), exact near the
        surface (what independent re-checks use); the exact distance by default."""
        return self.signed_distance(points)

    def segment_lower(
        self, a: NDArray[np.float64], b: NDArray[np.float64], bound: float
    ) -> NDArray[np.float64]:
        """A lower bound [mm] of the signed distance over each straight segment a-b (both
        (m, 3)), shape (m,): the lowest value along it where the shape knows it, -inf where
        it does not (the exact clearance then bounds the distance by its Lipschitz
        constant alone). ``bound`` [mm]: values above it need not be exact (a shape may
        return anything between the true value and ``bound`` there)."""
        return np.full(len(a), -np.inf)

    def bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Lower and upper corners [mm] of an axis-aligned box holding the shape."""
        raise NotImplementedError

    def grids(self) -> tuple[SdfGrid, ...]:
        """Signed-distance grids of the shape (for kind 3), sampled once from
        :meth:`signed_distance` at the default spacing."""
        from contiplan.scene.sdf_grids import DEFAULT_SPACING, distance_grids

        def distance(points: NDArray[np.float64], bound: float) -> NDArray[np.float64]:
            return np.abs(self.signed_distance(points))

        def inside(axes: list[NDArray[np.float64]]) -> NDArray[np.bool_]:
            grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
            return (self.signed_distance(grid.reshape(-1, 3)) < 0).reshape(grid.shape[:3])

        return self._once("grids", lambda: distance_grids(self.bounds(), DEFAULT_SPACING,
                                                          distance, inside, 0.0))  # fmt: skip

    def pack(self) -> tuple[int, NDArray[np.float64], tuple[SdfGrid, ...] | None]:
        """(kind code, parameters (PARAMS,), grids or None) for
        :mod:`contiplan.kernels`: by default the grids of :meth:`grids`."""
        return self.kind, np.zeros(PARAMS), self.grids()

    def to_dict(self) -> dict[str, Any]:
        """The ``[[obstacles]]`` table."""
        raise NotImplementedError


@dataclass(frozen=True)
class Capsule(Shape):
    """The segment a-b [mm] swept by a ball of ``radius`` [mm]."""

    shape: ClassVar[str] = "capsule"
    kind: ClassVar[int] = 1
    required: ClassVar[tuple[str, ...]] = ("a", "b", "radius")
    #: Offsets in its packed parameters (:meth:`pack`): the ends a and b (3 each), the radius.
    A: ClassVar[int] = 0
    B: ClassVar[int] = 3
    RADIUS: ClassVar[int] = 6
    a: tuple[float, float, float]
    b: tuple[float, float, float]
    radius: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "a", vector("a", self.a, 3))
        object.__setattr__(self, "b", vector("b", self.b, 3))
        object.__setattr__(self, "radius", positive("radius", self.radius))

    @classmethod
    def from_table(cls, table: Mapping[str, Any], base: Path | None) -> Capsule:
        return cls(tuple(table["a"]), tuple(table["b"]), table["radius"])

    def signed_distance(self, points: ArrayLike) -> NDArray[np.float64]:
        p = as_points(points)
        a, b = np.asarray(self.a), np.asarray(self.b)
        ab = b - a
        length2 = float(ab @ ab)
        s = np.zeros(len(p)) if length2 == 0 else np.clip((p - a) @ ab / length2, 0.0, 1.0)
        return np.linalg.norm(p - (a + s[:, None] * ab), axis=1) - self.radius

    def segment_lower(
        self, a: NDArray[np.float64], b: NDArray[np.float64], bound: float
    ) -> NDArray[np.float64]:
        """Exact: the distance between the two segments, less the radius."""
        a_c, b_c = np.asarray(self.a), np.asarray(self.b)
        return segment_pair_distances(a, b, a_c, b_c) - self.radius

    def bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        ends = np.array([self.a, self.b])
        return ends.min(axis=0) - self.radius, ends.max(axis=0) + self.radius

    def pack(self) -> tuple[int, NDArray[np.float64], tuple[SdfGrid, ...] | None]:
        params = np.zeros(PARAMS)
        params[self.A : self.A + 3], params[self.B : self.B + 3] = self.a, self.b
        params[self.RADIUS] = self.radius
        return self.kind, params, None

    def to_dict(self) -> dict[str, Any]:
        return {"shape": "capsule", "a": list(self.a), "b": list(self.b), "radius": self.radius}


@dataclass(frozen=True)
class Box(Shape):
    """An oriented box: ``center`` [mm], ``half_extents`` [mm] (all > 0) along its axes, and
    ``rotation`` (unit quaternion [w, x, y, z]) from its axes to the world's."""

    shape: ClassVar[str] = "box"
    kind: ClassVar[int] = 2
    required: ClassVar[tuple[str, ...]] = ("center", "half_extents")
    #: Offsets in its packed parameters (:meth:`pack`): the centre and the half extents (3
    #: each), the rotation (9, row by row).
    CENTER: ClassVar[int] = 0
    HALF: ClassVar[int] = 3
    ROTATION: ClassVar[int] = 6
    optional: ClassVar[tuple[str, ...]] = ("rotation",)
    center: tuple[float, float, float]
    half_extents: tuple[float, float, float]
    rotation: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", vector("center", self.center, 3))
        half = vector("half_extents", self.half_extents, 3)
        for i, h in enumerate(half):
            if h <= 0:
                raise InputError(f"half_extents[{i}]", h, "must be > 0 (a box has volume)")
        object.__setattr__(self, "half_extents", half)
        quaternion_matrix(self.rotation)
        object.__setattr__(self, "rotation", vector("rotation", self.rotation, 4))

    @classmethod
    def from_table(cls, table: Mapping[str, Any], base: Path | None) -> Box:
        return cls(tuple(table["center"]), tuple(table["half_extents"]),
                   tuple(table.get("rotation", (1.0, 0.0, 0.0, 0.0))))  # fmt: skip

    @property
    def matrix(self) -> NDArray[np.float64]:
        """Rotation (3, 3) from the box's axes to the world's."""
        return quaternion_matrix(self.rotation)

    def signed_distance(self, points: ArrayLike) -> NDArray[np.float64]:
        local = (as_points(points) - np.asarray(self.center)) @ self.matrix  # R^T (p - c)
        q = np.abs(local) - np.asarray(self.half_extents)
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        return outside + np.minimum(q.max(axis=1), 0.0)

    def segment_lower(
        self, a: NDArray[np.float64], b: NDArray[np.float64], bound: float
    ) -> NDArray[np.float64]:
        """The lowest signed distance along each segment: a box's signed distance is convex,
        so golden-section search along the segment finds it (to 1e-9 of its length)."""
        return convex_segment_minimum(self.signed_distance, a, b)

    def bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        reach = np.abs(self.matrix) @ np.asarray(self.half_extents)
        c = np.asarray(self.center)
        return c - reach, c + reach

    def pack(self) -> tuple[int, NDArray[np.float64], tuple[SdfGrid, ...] | None]:
        params = np.zeros(PARAMS)
        params[self.CENTER : self.CENTER + 3] = self.center
        params[self.HALF : self.HALF + 3] = self.half_extents
        params[self.ROTATION : self.ROTATION + 9] = self.matrix.ravel()
        return self.kind, params, None

    def to_dict(self) -> dict[str, Any]:
        return {"shape": "box", "center": list(self.center),
                "half_extents": list(self.half_extents),
                "rotation": list(self.rotation)}  # fmt: skip


@dataclass(frozen=True, eq=False)
class Tube(Shape):
    """A free corridor: the lumen of ``radius`` [mm] around the polyline
    ``centerline`` (n, 3) [mm]; the robot's body must stay inside it. Everything outside the
    lumen is obstacle: the "signed distance" is ``radius`` minus the distance to the
    centerline (positive inside, where the robot may be)."""

    shape: ClassVar[str] = "tube"
    kind: ClassVar[int] = 4
    required: ClassVar[tuple[str, ...]] = ("centerline", "radius")
    #: Offset of its radius in its packed parameters (:meth:`pack`; the two before it are
    #: where its points start in the packed polylines and how many, filled at packing).
    RADIUS: ClassVar[int] = 2
    centerline: NDArray[np.float64]
    radius: float
    _cache: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        c = np.asarray(self.centerline, dtype=float)
        if c.ndim != 2 or c.shape[1] != 3 or len(c) < 2:
            raise InputError("centerline", np.asarray(self.centerline).tolist(),
                             "must be a list of at least two [x, y, z] points")  # fmt: skip
        bad = np.argwhere(~np.isfinite(c))
        if len(bad):
            i, j = bad[0]
            raise InputError(f"centerline[{i}][{j}]", float(c[i, j]), "must be finite")
        steps = np.linalg.norm(np.diff(c, axis=0), axis=1)
        if np.any(steps == 0):
            i = int(np.flatnonzero(steps == 0)[0]) + 1
            raise InputError(f"centerline[{i}]", c[i].tolist(), "repeats the point before it")
        object.__setattr__(self, "centerline", c)
        object.__setattr__(self, "radius", positive("radius", self.radius))

    @classmethod
    def from_table(cls, table: Mapping[str, Any], base: Path | None) -> Tube:
        return cls(np.asarray(table["centerline"], dtype=float), table["radius"])

    def signed_distance(self, points: ArrayLike) -> NDArray[np.float64]:
        p = as_points(points)
        a, b = self.centerline[:-1], self.centerline[1:]
        ab = b - a
        t = np.clip(np.einsum("nmk,mk->nm", p[:, None, :] - a, ab) / np.sum(ab * ab, axis=1),
                    0.0, 1.0)  # fmt: skip
        nearest = a + t[..., None] * ab
        return self.radius - np.linalg.norm(p[:, None, :] - nearest, axis=2).min(axis=1)

    def lower_distance(self, points: ArrayLike) -> NDArray[np.float64]:
        """Radius minus the distance to the centerline's vertex nearest each point (a k-d
        tree) or to a piece beside it: each is the distance to some point of the centerline,
        at least the true one, so this is a lower bound of the signed distance, and exact
        where the nearest point lies on a piece beside the nearest vertex (always, for the
        points of a body a few mm inside a smooth lumen)."""
        from scipy.spatial import cKDTree

        p = as_points(points)
        line = self.centerline
        tree = self._once("tree", lambda: cKDTree(line))
        _, j = tree.query(p)
        best = np.linalg.norm(line[j] - p, axis=1)
        for a in (np.maximum(j - 1, 0), np.minimum(j, len(line) - 2)):
            best = np.minimum(best, segment_distances(p, line[a], line[a + 1]))
        return self.radius - best

    def segment_lower(
        self, a: NDArray[np.float64], b: NDArray[np.float64], bound: float
    ) -> NDArray[np.float64]:
        """Every point of a segment is at most max(dist(a, sigma), dist(b, sigma)) from any
        piece sigma of the centerline (a distance to a segment is convex), so the signed
        distance ``radius - dist(p, centerline)`` is at least the radius less the lowest
        such maximum: exact on a segment that runs along a straight stretch of the lumen."""
        line = self.centerline
        reach_a = segment_distances(a[:, None, :], line[None, :-1], line[None, 1:])
        reach_b = segment_distances(b[:, None, :], line[None, :-1], line[None, 1:])
        return self.radius - np.maximum(reach_a, reach_b).min(axis=1)

    def bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return self.centerline.min(axis=0) - self.radius, self.centerline.max(axis=0) + self.radius

    def pack(self) -> tuple[int, NDArray[np.float64], tuple[SdfGrid, ...] | None]:
        params = np.zeros(PARAMS)
        params[self.RADIUS] = self.radius
        return self.kind, params, None

    def to_dict(self) -> dict[str, Any]:
        return {"shape": "tube", "centerline": self.centerline.tolist(), "radius": self.radius}


def as_points(points: ArrayLike) -> NDArray[np.float64]:
    """Points as a float array of shape (n, 3) [mm]."""
    return np.asarray(points, dtype=float).reshape(-1, 3)


def convex_segment_minimum(
    function: Callable[[NDArray[np.float64]], NDArray[np.float64]],
    a: NDArray[np.float64],
    b: NDArray[np.float64],
    rounds: int = 48,
) -> NDArray[np.float64]:
    """The lowest value of a convex function of points along each segment a-b (both (m, 3)),
    shape (m,), by golden-section search on every segment at once (the bracket shrinks to
    0.618^rounds of the segment), less 1e-9 mm for what the search leaves."""
    ratio = (math.sqrt(5.0) - 1.0) / 2.0
    lo, hi = np.zeros(len(a)), np.ones(len(a))
    d = b - a

    def value(t: NDArray[np.float64]) -> NDArray[np.float64]:
        return function(a + t[:, None] * d)

    x1, x2 = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
    f1, f2 = value(x1), value(x2)
    for _ in range(rounds):
        left = f1 <= f2  # the minimum is in [lo, x2]
        hi = np.where(left, x2, hi)
        lo = np.where(left, lo, x1)
        x_new = np.where(left, hi - ratio * (hi - lo), lo + ratio * (hi - lo))
        f_new = value(x_new)
        x1, x2 = np.where(left, x_new, x2), np.where(left, x1, x_new)
        f1, f2 = np.where(left, f_new, f2), np.where(left, f1, f_new)
    ends = np.minimum(value(np.zeros(len(a))), value(np.ones(len(a))))
    return np.minimum(np.minimum(f1, f2), ends) - 1e-9
