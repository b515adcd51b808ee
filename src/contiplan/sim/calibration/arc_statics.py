"""Quasi-static mechanics of a cable-driven robot of constant-curvature segments.

Each segment i bends as one arc, described by its *bending vector*
``b_i = beta_i (cos gamma_i, sin gamma_i)`` [rad] (the configuration's bend and direction).
A cable c at radius r and hole angle psi_c runs through segments 1..s(c); bending shortens
its path by ``sum_{i <= s(c)} r e_c . b_i`` with ``e_c = (cos psi_c, sin psi_c)`` (the
length change of a cable along an arc, exact for a cable that keeps its radius; the
straight pieces between k disks differ by about ``L beta^2 / (24 k^2)``, 25 um for a 60 mm
segment of 10 disks bent by 1 rad). So the map from
the bending vectors to the path shortenings is a constant matrix ``A`` (nN, 2N).

A cable's drive pulls it by the command ``u_c`` [mm] (+ = shortened). With ``o_c`` its
stretch at a zero command (pretension over stiffness, less any slack) the cable is stretched
by ``x_c = u_c + o_c - (A b)_c`` and pulls with ``k x_c`` while taut, not at all when slack
(a cable never pushes). A cable passing segment i bends it by its tension times its lever,
so at rest the bending vectors minimise the energy::

    E(b) = sum_i K_i (|b_i|^2 / 2 + c_i |b_i|^4 / 4) + sum_c k phi(x_c)

with ``K_i`` the segment's bending stiffness [N mm/rad], ``c_i >= 0`` its stiffening
[1/rad^2] (the moment grows as ``K (1 + c beta^2) beta``: a backbone, or disks closing
on each other, stiffer at large bends), and ``phi(x) = max(x, 0)^2 / 2``,
its slack edge blended over ``SOFT_MM`` (C1, as :mod:`.chain` blends it) so that the rest
pose moves smoothly with the parameters. E is convex (convex functions of b and of affine
functions of b) and its Hessian is at least ``min K_i``: the rest pose is unique, and
:func:`rest_bends`' Newton steps with a line search on E always converge.

:func:`hysteresis` adds what the recording shows beyond the rest pose: friction in the
cables and disks holds each segment's bend until the load has moved it by more than a
width ``w_i`` [rad] (a play operator on each bending vector, applied along the recording's
order).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from contiplan.robot.cables import cable_radii, cable_segments
from contiplan.robot.kinematics import Robot

#: The width [mm] over which a cable's slack edge is blended (see the module docstring).
SOFT_MM = 0.05
#: Newton steps at most, and the step [rad] below which a sample has converged.
MAX_NEWTON = 60
STEP_TOLERANCE = 1e-10
#: Halvings of a Newton step that does not lower the energy, at most.
MAX_HALVINGS = 30


class Rest(NamedTuple):
    """The rest poses of :func:`rest_bends`.

    Attributes:
        bends: the segments' bending vectors [rad], shape (S, 2N): ``(bx_1, by_1, ...)``.
        converged: whether each sample's last Newton step was below STEP_TOLERANCE, (S,).
        iterations: Newton steps taken.
    """

    bends: NDArray[np.float64]
    converged: NDArray[np.bool_]
    iterations: int


def routing(robot: Robot, psi: NDArray[np.float64]) -> NDArray[np.float64]:
    """The matrix A [mm/rad], shape (nN, 2N), of the cables' path shortenings per bending
    vector, for hole angles ``psi`` [rad] (nN,) and the robot's hole radii."""
    n = robot.n_segments
    lever = cable_radii(robot)[:, None] * np.column_stack([np.cos(psi), np.sin(psi)])
    through = np.arange(n)[None, :] <= cable_segments(robot)[:, None]  # (nN, N)
    return (through[:, :, None] * lever[:, None, :]).reshape(len(psi), 2 * n)


def cable_law(stretch: NDArray, stiffness: float) -> tuple[NDArray, NDArray, NDArray]:
    """Tension [N], energy [N mm] and tangent stiffness [N/mm] of cables stretched by
    ``stretch`` [mm]: ``k x`` when taut, 0 when slack, the edge blended over SOFT_MM."""
    k, eps = stiffness, SOFT_MM
    band = np.abs(stretch) < eps
    taut = stretch >= eps
    shifted = stretch + eps
    tension = np.where(taut, k * stretch, np.where(band, k * shifted**2 / (4 * eps), 0.0))
    energy = np.where(taut, 0.5 * k * stretch**2 + k * eps**2 / 6,
                      np.where(band, k * shifted**3 / (12 * eps), 0.0))  # fmt: skip
    tangent = np.where(taut, k, np.where(band, k * shifted / (2 * eps), 0.0))
    return tension, energy, tangent


def rest_bends(
    routes: NDArray[np.float64],
    bending: NDArray[np.float64],
    cable_stiffness: float,
    offsets: NDArray[np.float64],
    commands: NDArray[np.float64],
    start: NDArray[np.float64] | None = None,
    stiffening: NDArray[np.float64] | None = None,
) -> Rest:
    """The bending vectors at rest (module docstring) for S commands.

    Args:
        routes: A [mm/rad], shape (nN, 2N) (:func:`routing`).
        bending: each segment's bending stiffness K_i [N mm/rad], shape (N,), all > 0.
        cable_stiffness: k [N/mm] of every cable with its drive, > 0.
        offsets: each cable's stretch at a zero command o_c [mm], shape (nN,).
        commands: the cable commands u [mm] (+ = shortened), shape (S, nN).
        start: bending vectors to start Newton from, shape (S, 2N) (default straight).
        stiffening: each segment's c_i [1/rad^2], shape (N,), >= 0 (default 0).
    """
    n = len(bending)
    stiff = np.repeat(np.asarray(bending, dtype=float), 2)
    extra = np.zeros(n) if stiffening is None else np.asarray(stiffening, float) * bending
    pulled = np.asarray(commands, dtype=float) + offsets
    b = np.zeros((len(pulled), routes.shape[1])) if start is None else np.array(start, float)

    def energy(bends: NDArray) -> tuple[NDArray, NDArray]:
        stretch = pulled - bends @ routes.T
        square = (bends.reshape(-1, n, 2) ** 2).sum(2)  # |b_i|^2, (S, N)
        springs = 0.5 * (stiff * bends * bends).sum(1) + 0.25 * (extra * square**2).sum(1)
        return springs + cable_law(stretch, cable_stiffness)[1].sum(1), stretch

    now, stretch = energy(b)
    done = np.zeros(len(b), dtype=bool)
    iterations = 0
    while iterations < MAX_NEWTON:
        iterations += 1
        tension, _, tangent = cable_law(stretch, cable_stiffness)
        pairs = b.reshape(-1, n, 2)
        square = (pairs**2).sum(2)
        gradient = stiff * b + np.repeat(extra * square, 2, axis=1) * b - tension @ routes
        hessian = np.einsum("ci,sc,cj->sij", routes, tangent, routes) + np.diag(stiff)
        for i in range(n):  # the stiffening's K c (|b|^2 I + 2 b b^T), segment by segment
            block = slice(2 * i, 2 * i + 2)
            outer = np.einsum("si,sj->sij", pairs[:, i], pairs[:, i])
            hessian[:, block, block] += extra[i] * (
                square[:, i, None, None] * np.eye(2) + 2 * outer
            )
        step = -np.linalg.solve(hessian, gradient[..., None])[..., 0]
        done = np.abs(step).max(axis=1) < STEP_TOLERANCE
        if done.all():
            break
        scale = np.ones(len(b))
        for _ in range(MAX_HALVINGS):
            trial = b + scale[:, None] * step
            then, trial_stretch = energy(trial)
            worse = then > now + 1e-12 * np.abs(now)
            if not worse.any():
                break
            scale = np.where(worse, 0.5 * scale, scale)
        b, now, stretch = trial, then, trial_stretch
    return Rest(b, done, iterations)


def hysteresis(bends: NDArray[np.float64], widths: NDArray[np.float64]) -> NDArray[np.float64]:
    """The bending vectors a robot with friction holds, shape (S, 2N), for rest poses
    ``bends`` (S, 2N) in the order they were commanded: each segment's bend stays where it
    was until its rest pose is more than ``widths[i]`` [rad] (N,) away, then follows it at
    that distance (a play operator on each bending vector; the first sample is at rest)."""
    n = len(widths)
    out = np.empty_like(bends)
    if not len(bends):
        return out
    width = np.asarray(widths, dtype=float)
    now = bends[0].reshape(n, 2).copy()
    for s, target in enumerate(bends.reshape(len(bends), n, 2)):
        gap = target - now
        size = np.sqrt((gap * gap).sum(1))
        now = now + gap * (np.maximum(size - width, 0.0) / np.maximum(size, 1e-300))[:, None]
        out[s] = now.ravel()
    return out
