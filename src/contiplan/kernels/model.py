"""The model as compiled code sees it: named tuples of plain arrays and numbers.

numba compiles a ``NamedTuple`` like a tuple, so the compiled functions and the planners'
compiled loops take one :class:`Model` and read it by field, never by position:

- :class:`Body`: the robot's segments (straight lengths, disks per segment, the disk-chain
  model and its half spacing) and whether its whole body or only its disk centres must
  clear the obstacles;
- :class:`Spheres`: the spheres' centres and their limits ``D + d + margin``;
- :class:`Shapes`: every other shape packed for :mod:`contiplan.kernels.shapes`, and the
  robot's self-collision limit;
- :class:`Gains`: the potential field's gains;
- ``target``: the point the potential pulls the tip to.

Python hands a record to compiled code as :func:`wire` makes it (the same values as plain
nested tuples), and compiled code reads it back with its classes (:func:`model_of`): numba
types a plain tuple in C at every call, a ``NamedTuple`` in Python, about 10 us for the
model.

Forward kinematics writes into a :class:`Work` (:func:`new_work`): the disk centres, one
record per segment (its base frame, curvature, arc length and base point, at the ``SEG_*``
offsets) and the disk chain's joints.

Compiled code is cached on disk per source file (numba ``cache=True``). Numba does not see
that compiled callers in other modules (the planners) inlined these functions: after
editing a kernel in a working copy, delete the ``*.nbi``/``*.nbc`` files under ``src/``.
Installed releases replace every file, which renews every cache.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numba
import numba.core.event
import numpy as np
from numpy.typing import NDArray

from contiplan.kernels import compile_listeners


class _CompileNotice(numba.core.event.Listener):
    """Calls :data:`contiplan.kernels.compile_listeners` when numba starts compiling."""

    def on_start(self, event: numba.core.event.Event) -> None:
        while compile_listeners:
            compile_listeners.pop(0)()

    def on_end(self, event: numba.core.event.Event) -> None:
        pass


numba.core.event.register("numba:compile", _CompileNotice())

# Typed as Any: numba's dispatchers take whatever their compiled signatures take.
jit: Any = numba.njit(cache=True, fastmath=False, nogil=True)
#: Small functions called in the hottest loops with arrays or tuples of arrays: inlined into
#: their callers, which saves the reference counting of every array at each call.
inline: Any = numba.njit(cache=True, fastmath=False, nogil=True, inline="always")


class Body(NamedTuple):
    """The robot's segments.

    Attributes:
        lengths: straight arc length of each segment [mm], shape (N,).
        k: spacer disks per segment.
        chain: True for the disk-chain model.
        half: the disk chain's half spacing l [mm] (0 for the fixed-arc model).
        whole: True when the whole body (every point of the backbone) must clear the
            obstacles, False for the disk centres alone (the paper's eq. 8).
    """

    lengths: NDArray[np.float64]
    k: int
    chain: bool
    half: float
    whole: bool


class Spheres(NamedTuple):
    """Spherical obstacles: ``centers`` (M, 3) [mm] and ``limits`` (M,) [mm], each
    ``D + d`` plus the safety margin."""

    centers: NDArray[np.float64]
    limits: NDArray[np.float64]


class Shapes(NamedTuple):
    """Every shape but the sphere, packed (see :mod:`contiplan.kernels.shapes`).

    Attributes:
        kinds: each shape's kind code, shape (S,).
        params: each shape's parameters, shape (S, PARAMS); ``params[s, LIMIT]`` is its
            limit ``d + margin``, a grid shape's ``params[s, FIRST:FIRST + 2]`` the first of
            its grids and their count, a tube's where its points start in ``polylines`` and
            how many.
        grid_meta: per grid, its origin (3), spacing, counts (3), error and outside bound,
            shape (G, 9).
        grid_start: where each grid's values start in ``grid_values``, shape (G,).
        grid_values: every grid's values, flat, float32.
        step: sampling step [mm] of the body axis against these shapes.
        self_limit: ``2 d + margin`` [mm] when non-adjacent segments must clear each other
            (0 for a body of radius 0 without margin), else -1.
        shape_limit: ``d + margin`` [mm].
        polylines: the tubes' centerlines one after another, shape (P, 3).
    """

    kinds: NDArray[np.int64]
    params: NDArray[np.float64]
    grid_meta: NDArray[np.float64]
    grid_start: NDArray[np.int64]
    grid_values: NDArray[np.float32]
    step: float
    self_limit: float
    shape_limit: float
    polylines: NDArray[np.float64]


class Gains(NamedTuple):
    """The potential field's gains: ``k_a``, ``k_r``, ``d_att`` [mm], ``d_0`` [mm], and
    ``paper`` 1.0 for the paper's (discontinuous) attraction, 0.0 for the continuous one."""

    k_a: float
    k_r: float
    d_att: float
    d_0: float
    paper: float


class Model(NamedTuple):
    """Everything a compiled evaluation needs: robot, obstacles, field and its target (3,)."""

    body: Body
    spheres: Spheres
    shapes: Shapes
    gains: Gains
    target: NDArray[np.float64]


def wire(record: tuple) -> tuple:
    """``record`` (a ``NamedTuple``, its fields records in turn) as plain nested tuples of the
    same values in the same order: what Python passes to compiled code."""
    return tuple(wire(value) if isinstance(value, tuple) else value for value in record)


@jit
def model_of(wired: tuple) -> Model:
    """The :class:`Model` that :func:`wire` made ``wired`` of, read back by its classes."""
    body, spheres, shapes, gains, target = wired
    return Model(Body(*body), Spheres(*spheres), Shapes(*shapes), Gains(*gains), target)


class Work(NamedTuple):
    """Arrays forward kinematics writes into: ``disks`` (N*k, 3) the disk centres [mm],
    ``segs`` (N, SEG_FIELDS) one record per segment, ``joints`` (N*k, 3) the disk chain's
    joint below every disk [mm]."""

    disks: NDArray[np.float64]
    segs: NDArray[np.float64]
    joints: NDArray[np.float64]


#: Offsets in a segment's record: its base frame's rotation (9 floats, row by row), cos and
#: sin of gamma, the curvature [1/mm], the arc length [mm] and the base point [mm] (3).
SEG_ROTATION, SEG_COS_GAMMA, SEG_SIN_GAMMA, SEG_CURVATURE, SEG_ARC, SEG_BASE = 0, 9, 10, 11, 12, 13
SEG_FIELDS = 16


@jit
def new_work(lengths: NDArray, k: int) -> Work:
    """Fresh work arrays for a robot of N = len(lengths) segments and k disks each."""
    n = lengths.shape[0]
    return Work(np.empty((n * k, 3)), np.empty((n, SEG_FIELDS)), np.empty((n * k, 3)))
