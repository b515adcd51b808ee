"""A robot, a scene and a potential field packed for the compiled code, and the entry points
Python calls.

:class:`Kernel` packs the model once (:class:`~contiplan.kernels.model.Model`) and calls the
compiled evaluation, FK and motion checks for one configuration at a time. Compiled planner
loops take ``kernel.wired`` and read it back with
:func:`~contiplan.kernels.model.model_of`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.kernels.forward import disk_centers_into
from contiplan.kernels.model import (
    Body,
    Gains,
    Model,
    Shapes,
    Spheres,
    Work,
    jit,
    model_of,
    new_work,
    wire,
)
from contiplan.kernels.motion import (
    PATH_TOLERANCE,
    first_failing_chord,
    motion_check,
    path_lowest,
    segment_clearances_at,
)
from contiplan.kernels.potential import evaluate
from contiplan.kernels.shapes import COUNT, FIRST, LIMIT
from contiplan.robot.kinematics import Robot
from contiplan.scene.obstacles import Scene
from contiplan.scene.shapes import SHAPE_STEP, TUBE_STEP

if TYPE_CHECKING:  # its gains are read by attribute: the kernels need no planning code
    from contiplan.planning.potential import PotentialField


# The entry points take the model as :func:`~contiplan.kernels.model.wire` makes it.


@jit
def _evaluate_py(q, disks, segs, joints, wired):
    model = model_of(wired)
    return evaluate(q, model, model.target, Work(disks, segs, joints))


@jit
def _motion_check_py(qa, qb, resolution, stop_early, extra_margin, disks, segs, joints, wired):
    return motion_check(qa, qb, resolution, model_of(wired), Work(disks, segs, joints),
                        stop_early, extra_margin)  # fmt: skip


@jit
def _clearance_py(q, disks, segs, joints, wired):
    model = model_of(wired)
    clear = np.empty(model.body.lengths.shape[0])
    return segment_clearances_at(q, model, Work(disks, segs, joints), clear, np.inf)


@jit
def _clearances_py(qs, disks, segs, joints, wired):
    model = model_of(wired)
    work = Work(disks, segs, joints)
    clear = np.empty(model.body.lengths.shape[0])
    out = np.empty(qs.shape[0])
    for row in range(qs.shape[0]):
        out[row] = segment_clearances_at(qs[row], model, work, clear, np.inf)
    return out


@jit
def _path_lowest_py(qs, tolerance, disks, segs, joints, wired):
    return path_lowest(qs, tolerance, model_of(wired), Work(disks, segs, joints))


@jit
def _first_failing_chord_py(qs, extras, resolution, disks, segs, joints, wired):
    return first_failing_chord(qs, extras, resolution, model_of(wired),
                               Work(disks, segs, joints))  # fmt: skip


_parallel: Any = numba.njit(cache=True, nogil=True, parallel=True)


@_parallel
def _evaluate_batch(qs, out, body, spheres, shapes, gains, target):
    """(U, rho, clearance) of every configuration qs (n, 2N) into out (n, 3), in parallel.
    The wired model comes as its parts (``*wired``): numba's parallel loops pass a tuple of
    arrays and numbers into their threads, not a tuple of tuples."""
    n = qs.shape[0]
    chunks = min(n, 256)
    for chunk in numba.prange(chunks):
        model = model_of((body, spheres, shapes, gains, target))
        work = new_work(model.body.lengths, model.body.k)  # per chunk: allocation is dearer
        for i in range(chunk * n // chunks, (chunk + 1) * n // chunks):
            u, rho, clear = evaluate(qs[i], model, model.target, work)
            out[i, 0] = u
            out[i, 1] = rho
            out[i, 2] = clear


#: Set once the Python entry points are loaded in this process (:meth:`Kernel.warm`).
_WARM = False


def pack_shapes(scene: Scene, robot: Robot, margin: float = 0.0) -> Shapes:
    """The scene's shapes and the robot's self-collision packed for the compiled code (see
    :class:`~contiplan.kernels.model.Shapes`)."""
    from contiplan.scene.shapes import PARAMS

    kinds: list[int] = []
    params: list[NDArray] = []
    polylines: list[NDArray] = []
    points = 0
    meta: list[list[float]] = []
    starts: list[int] = []
    chunks: list[NDArray] = []
    offset = 0
    limit = robot.body_radius + margin
    for shape in scene.shapes:
        kind, p, grids = shape.pack()
        p = p.copy()
        if grids:
            p[FIRST], p[COUNT] = len(meta), len(grids)
            for g in grids:
                nx, ny, nz = g.values.shape
                meta.append([*g.origin, g.spacing, nx, ny, nz, g.error, g.outside])
                starts.append(offset)
                chunks.append(g.values.ravel())
                offset += g.values.size
        line = getattr(shape, "centerline", None)
        if line is not None:  # a tube: its centerline among the packed polylines
            p[FIRST], p[COUNT] = points, len(line)
            polylines.append(np.asarray(line, dtype=np.float64))
            points += len(line)
        p[LIMIT] = limit
        kinds.append(kind)
        params.append(p)
    values = np.concatenate(chunks).astype(np.float32) if chunks else np.zeros(1, np.float32)
    # -1: no self-collision (a body of radius 0 without margin has a limit of 0, not none)
    self_limit = 2.0 * robot.body_radius + margin if robot.self_collision else -1.0
    return Shapes(
        kinds=np.asarray(kinds, dtype=np.int64),
        params=np.asarray(params, dtype=np.float64).reshape(-1, PARAMS),
        grid_meta=np.asarray(meta, dtype=np.float64).reshape(-1, 9),
        grid_start=np.asarray(starts, dtype=np.int64),
        grid_values=values,
        step=TUBE_STEP if polylines else SHAPE_STEP,
        self_limit=self_limit,
        shape_limit=limit,
        polylines=np.ascontiguousarray(np.concatenate(polylines) if polylines
                                       else np.zeros((1, 3))),
    )  # fmt: skip


@dataclass(frozen=True)
class Kernel:
    """A robot, scene and potential field packed for the compiled functions.

    Attributes:
        model: the packed :class:`~contiplan.kernels.model.Model`, read by field.
        work: FK work arrays for the methods' calls.
        wired: the model as the entry points and compiled planner loops take it
            (:func:`~contiplan.kernels.model.wire`).

    Its methods call the compiled functions for one configuration q of shape (2N,) [rad].
    """

    model: Model
    work: Work
    wired: tuple

    @classmethod
    def pack(
        cls,
        robot: Robot,
        scene: Scene,
        field: PotentialField,
        target: ArrayLike,
        margin: float = 0.0,
    ) -> Kernel:
        """Pack a model; target is the goal position [mm], shape (3,); ``margin`` [mm] is
        added to every obstacle's ``D + d``, so the clearances are beyond the margin."""
        lengths = np.ascontiguousarray(robot.straight_lengths, dtype=np.float64)
        k = robot.disks_per_segment
        body = Body(lengths, k, robot.model == "disk-chain",
                    float(robot.disk_half_spacing or 0.0), robot.collision == "body")  # fmt: skip
        spheres = Spheres(
            np.ascontiguousarray(scene.centers, dtype=np.float64),
            np.ascontiguousarray(scene.radii + robot.body_radius + margin, dtype=np.float64),
        )
        gains = Gains(float(field.k_a), float(field.k_r), float(field.d_att), float(field.d_0),
                      float(field.attraction == "paper"))  # fmt: skip
        model = Model(body, spheres, pack_shapes(scene, robot, margin), gains,
                      np.ascontiguousarray(target, dtype=np.float64))  # fmt: skip
        return cls(model, new_work(lengths, k), wire(model))

    def warm(self) -> None:
        """Load (or compile) the entry points Python calls, once per process, so that the
        first plan's timings do not include it."""
        global _WARM
        if _WARM:
            return
        q = np.zeros(self.model.body.lengths.shape[0] * 2)
        self.evaluate(q)
        self.clearance(q)
        self.motion_check(q, q, 1.0)
        self.motion_check(q, q, 1.0, stop_early=False)
        self.path_lowest(np.stack([q, q]))
        self.first_failing_chord(np.stack([q, q]), np.zeros(1), 1.0)
        _WARM = True

    def evaluate(self, q: NDArray[np.float64]) -> tuple[float, float, float]:
        """(U, rho [mm], clearance [mm]) of one configuration q (2N,)."""
        return _evaluate_py(q, *self.work, self.wired)

    def clearance(self, q: NDArray[np.float64]) -> float:
        """The clearance [mm] of one configuration q (2N,), beyond the margin: every gap to
        a shape refined (within 0.001 mm of the true one for closed-form shapes, within a
        grid's error for shapes packed as grids)."""
        return float(_clearance_py(q, *self.work, self.wired))

    def clearances(self, qs: NDArray[np.float64]) -> NDArray[np.float64]:
        """:meth:`clearance` of each configuration of qs (n, 2N), shape (n,), in one call."""
        qs = np.ascontiguousarray(qs, dtype=np.float64)
        return _clearances_py(qs, *self.work, self.wired)

    def evaluate_batch(self, qs: NDArray[np.float64]) -> NDArray[np.float64]:
        """(U, rho [mm], clearance [mm]) of configurations qs (n, 2N), shape (n, 3)."""
        qs = np.ascontiguousarray(qs, dtype=np.float64)
        out = np.empty((qs.shape[0], 3))
        _evaluate_batch(qs, out, *self.wired)
        return out

    def disk_centers(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """Disk centres [mm], shape (N*k, 3), of one configuration q (2N,)."""
        body = self.model.body
        out = np.empty((body.lengths.shape[0] * body.k, 3))
        disk_centers_into(q, body.lengths, body.k, body.chain, out)
        return out

    def motion_check(
        self,
        qa: NDArray,
        qb: NDArray,
        resolution: float,
        stop_early: bool = True,
        extra_margin: float = 0.0,
    ) -> tuple[bool, float]:
        """(certified free?, lowest sampled clearance [mm]) of the motion qa -> qb."""
        return _motion_check_py(qa, qb, resolution, stop_early, extra_margin, *self.work,
                                self.wired)  # fmt: skip

    def path_lowest(self, qs: NDArray, tolerance: float = PATH_TOLERANCE) -> float:
        """The lowest clearance [mm] beyond the margin along the path qs (n, 2N), at most
        ``tolerance`` [mm] above the true one (see
        :func:`contiplan.kernels.motion.path_lowest`)."""
        qs = np.ascontiguousarray(qs, dtype=np.float64)
        return float(_path_lowest_py(qs, tolerance, *self.work, self.wired))

    def first_failing_chord(self, qs: NDArray, extras: NDArray, resolution: float) -> int:
        """Index of the first motion qs[s] -> qs[s+1] (qs (n, 2N)) not certified free with
        ``extras[s]`` [mm] of extra margin, or -1."""
        qs = np.ascontiguousarray(qs, dtype=np.float64)
        extras = np.ascontiguousarray(extras, dtype=np.float64)
        return int(_first_failing_chord_py(qs, extras, resolution, *self.work, self.wired))
