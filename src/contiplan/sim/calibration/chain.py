"""The physics model's statics in numpy: where the chain comes to rest for given servo targets.

The MuJoCo model of :mod:`contiplan.sim.model` is a chain of rigid bodies (spacer disks,
and on fixed-arc robots a light link between a gap's two joints) on universal joints with
springs, pulled by position servos through the holes of the disks, under gravity. At rest
its potential energy is stationary::

    E(theta) = sum_h K_h h^2 / 2                  the joints' springs (hinge angles h)
             + sum_c Phi_c(L_c(theta) - u_c)      the cables' servos (targets u_c)
             - sum_b m_b g . p_b                   gravity on the bodies (centres p_b)

with ``Phi(x) = kp x^2 / 2`` for a cable stretched by x up to ``max_tension / kp``, linear
beyond (the force limit) and 0 for a slack cable (a cable never pushes). The coordinates
theta are the free motions of the joints: two per joint (the cv joint's hinges (u, v, u)
with its two x hinges tied, as the MJCF's equality does; or the Hooke joint's (u, v)).

Everything here follows from the chain's geometry in closed form, batched over samples:

* a point p moves with hinge h (axis w_h through the joint's centre c_h) at
  ``dp/dh = w_h x (p - c_h)``, and for a hinge a before b, ``d2p/da db = w_a x (w_b x (p - c_b))``;
* a cable's length is the sum of the straight pieces between its holes, and only the piece
  across the hinge's own gap changes with it: ``dL/dh = e . (w_h x (P - c_h))`` with P the hole
  above the gap and e the piece's direction (the pieces further up turn rigidly). The
  second derivative is zero for hinges of different gaps and
  ``m_a (I - e e^T) m_b / l + e . (w_a x m_b)`` (``m = w x (P - c)``, l the piece's length)
  within one gap;

so the energy's gradient and Hessian are exact, and :func:`settle` finds the rest pose by
Newton's method with a line search on E. Tests check the gradient against MuJoCo's own
forces and the rest pose against MuJoCo run to rest.

Units: mm, rad, kg, N (energies in N mm); gravity [mm/s^2] times mass [kg] is 1e-3 N.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contiplan.robot.cables import cable_angles, cable_radii, straight_cable_lengths
from contiplan.robot.kinematics import Robot
from contiplan.sim.geometry import HINGE_AXES, gap_links, gap_segments, hinge_angles
from contiplan.sim.geometry import joints_per_gap as gaps_joints
from contiplan.sim.mjcf import ARMATURE
from contiplan.sim.options import PhysicsOptions

#: Newton steps of :func:`settle` at most, and the step [rad] below which it has converged.
MAX_NEWTON = 40
STEP_TOLERANCE = 1e-10
#: Halvings of a Newton step that does not lower the energy, at most.
MAX_HALVINGS = 12
#: Newton's matrix is kept positive: eigenvalues below this fraction of the largest are raised.
EIGEN_FLOOR = 1e-9
#: Gravity's units: mm/s^2 times kg is 1e-3 N.
NEWTON = 1e-3


@dataclass(frozen=True)
class Chain:
    """The physics model's mechanics as arrays (the same bodies, joints and cables as
    :func:`contiplan.sim.mjcf.mjcf` builds).

    Attributes:
        robot: the robot; options: the physics parameters.
        lifts: the chain's offsets [mm] along each disk's axis, shape (N*k, G + 1): from a
            disk to its gap's first joint, between the joints, from the last joint to the
            next disk (``a, w, a`` or ``l, l``).
        stiffness: every hinge's spring [N mm/rad], shape (N*k, G, J).
        axes: the hinges' axes in their body's frame, shape (J, 3), in composition order.
        tied: True for cv joints (hinges u, v, u: the first and last tied).
        disk_mass, link_mass: the bodies' masses [kg] (the link between a gap's joints; 0
            on a disk chain, which has none).
        holes: every cable's hole on a disk, in the disk's frame [mm], shape (nN, 3).
        reach: the number of gaps each cable crosses, shape (nN,) (its last disk).
        straight: every cable's length in the straight robot [mm], shape (nN,).
        gravity: gravity [mm/s^2] in the base frame, shape (3,).
        kp: the servos' stiffness [N/mm]; max_tension: their force limit [N].
        softness: the width eps [mm] of a smoothed slack edge (0: the physics model's
            sharp one). Within ``|x| < eps`` of taking up its slack, a cable's tension grows
            as ``kp (x + eps)^2 / (4 eps)``: the same force law but for a blend of C1 that
            gives the calibration's fit derivatives across a cable's going slack.
    """

    robot: Robot
    options: PhysicsOptions
    lifts: NDArray[np.float64]
    stiffness: NDArray[np.float64]
    axes: NDArray[np.float64]
    tied: bool
    disk_mass: float
    link_mass: float
    holes: NDArray[np.float64]
    reach: NDArray[np.int64]
    straight: NDArray[np.float64]
    gravity: NDArray[np.float64]
    kp: float
    max_tension: float
    softness: float = 0.0

    @classmethod
    def of(cls, robot: Robot, options: PhysicsOptions) -> Chain:
        """The chain of a robot with these physics parameters."""
        per_gap = gaps_joints(robot)
        links = gap_links(robot, options.reference_angles)[gap_segments(robot)]  # (N*k, 2)
        a, w = links[:, 0], links[:, 1]
        lifts = np.column_stack([a, w, a]) if per_gap == 2 else np.column_stack([a, a])
        gap = 2 * a + w
        share = np.array((2.0, 1.0, 2.0) if options.joint == "cv" else (1.0, 1.0))
        spring = options.bending_stiffness * per_gap / gap  # EI G / gap [N mm/rad]
        stiffness = np.broadcast_to(spring[:, None, None] * share, (len(gap), per_gap, len(share)))
        psi = cable_angles(robot)
        r = cable_radii(robot)
        holes = np.column_stack([r * np.cos(psi), r * np.sin(psi), np.zeros_like(psi)])
        k = robot.disks_per_segment
        reach = (np.arange(robot.n_cables) // robot.cables_per_segment + 1) * k
        return cls(
            robot=robot,
            options=options,
            lifts=lifts,
            stiffness=stiffness.copy(),
            axes=np.array(HINGE_AXES[options.joint], dtype=float),
            tied=options.joint == "cv",
            disk_mass=options.disk_mass,
            link_mass=ARMATURE * options.disk_mass if per_gap == 2 else 0.0,
            holes=holes,
            reach=reach.astype(np.int64),
            straight=straight_cable_lengths(robot),
            gravity=np.asarray(options.gravity, dtype=float),
            kp=options.cable_stiffness,
            max_tension=options.max_tension,
        )

    @property
    def n_disks(self) -> int:
        """N*k, the disks."""
        return len(self.lifts)

    @property
    def per_gap(self) -> int:
        """G, the joints of a gap."""
        return self.lifts.shape[1] - 1

    @property
    def n_hinges(self) -> int:
        """All hinges, N*k*G*J."""
        return int(np.prod(self.stiffness.shape))

    @property
    def n_free(self) -> int:
        """f, the free coordinates: two per joint."""
        return self.n_disks * self.per_gap * 2

    @property
    def expand(self) -> NDArray[np.float64]:
        """The hinge angles' dependence on the free coordinates, shape (N*k*G*J, f)."""
        joints, hinges = self.n_disks * self.per_gap, len(self.axes)
        out = np.zeros((joints, hinges, joints, 2))
        for j in range(joints):
            out[j, 0, j, 0] = out[j, 1, j, 1] = 1.0
            if self.tied:
                out[j, 2, j, 0] = 1.0
        return out.reshape(joints * hinges, joints * 2)

    def free_angles(self, q: ArrayLike) -> NDArray[np.float64]:
        """The free coordinates, shape (..., f), that bend the chain as configuration q
        (..., dof) does (:func:`contiplan.sim.geometry.hinge_angles`)."""
        angles = hinge_angles(self.robot, q, self.options.joint)  # (..., N*k, G, J)
        return angles[..., :2].reshape(angles.shape[:-3] + (-1,))


class Pose(NamedTuple):
    """The chain posed by free coordinates, for S samples.

    Attributes:
        frames: every disk's rotation, the base first, shape (S, N*k + 1, 3, 3).
        origins: every disk's centre [mm], the base first, shape (S, N*k + 1, 3).
        centres: every joint's centre [mm], shape (S, N*k, G, 3).
        axes: every hinge's axis in the base frame, shape (S, N*k, G, J, 3).
        links: the centre of each gap's link body [mm], shape (S, N*k, 3) (fixed-arc).
        holes: every hole on every disk [mm], the base first, shape (S, N*k + 1, nN, 3).
    """

    frames: NDArray[np.float64]
    origins: NDArray[np.float64]
    centres: NDArray[np.float64]
    axes: NDArray[np.float64]
    links: NDArray[np.float64]
    holes: NDArray[np.float64]


def pose(chain: Chain, theta: ArrayLike, lift: ArrayLike = 0.0) -> Pose:
    """The chain at free coordinates theta (S, f) on a base lifted by ``lift`` [mm] (S,)
    along z (the insertion stage's s)."""
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    samples, n, per_gap = len(theta), chain.n_disks, chain.per_gap
    free = theta.reshape(samples, n, per_gap, 2)
    hinges = len(chain.axes)
    frames = np.empty((samples, n + 1, 3, 3))
    origins = np.empty((samples, n + 1, 3))
    centres = np.empty((samples, n, per_gap, 3))
    axes = np.empty((samples, n, per_gap, hinges, 3))
    links = np.zeros((samples, n, 3))
    rot = np.broadcast_to(np.eye(3), (samples, 3, 3)).copy()
    origin = np.zeros((samples, 3))
    origin[:, 2] = np.broadcast_to(np.asarray(lift, dtype=float), (samples,))
    frames[:, 0], origins[:, 0] = rot, origin
    for j in range(n):
        point = origin + rot[:, :, 2] * chain.lifts[j, 0]
        for g in range(per_gap):
            if g:
                point = point + rot[:, :, 2] * chain.lifts[j, g]
            centres[:, j, g] = point
            angles = (free[:, j, g, 0], free[:, j, g, 1], free[:, j, g, 0])
            for h in range(hinges):
                axis = int(np.argmax(chain.axes[h]))  # hinges turn about x or y
                axes[:, j, g, h] = rot[:, :, axis]
                rot = _turn(rot, axis, angles[h])
            if per_gap == 2 and g == 0:
                links[:, j] = point + rot[:, :, 2] * (0.5 * chain.lifts[j, 1])
        origin = point + rot[:, :, 2] * chain.lifts[j, -1]
        frames[:, j + 1], origins[:, j + 1] = rot, origin
    holes = origins[:, :, None, :] + np.einsum("sdij,cj->sdci", frames, chain.holes)
    return Pose(frames, origins, centres, axes, links, holes)


def _turn(rot: NDArray, axis: int, angle: NDArray) -> NDArray:
    """``rot @ R_axis(angle)`` for rotations (S, 3, 3) about x (0) or y (1), by columns."""
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    out = rot.copy()
    i, j = (1, 2) if axis == 0 else (2, 0)
    out[:, :, i] = c * rot[:, :, i] + s * rot[:, :, j]
    out[:, :, j] = c * rot[:, :, j] - s * rot[:, :, i]
    return out


class Forces(NamedTuple):
    """The chain's energy and its derivatives at a pose, for S samples.

    Attributes:
        energy: E [N mm], shape (S,).
        gradient: dE/dtheta [N mm/rad], shape (S, f).
        hessian: d2E/dtheta2 [N mm/rad^2], shape (S, f, f) (None when not asked for).
        lengths: the cables' lengths [mm], shape (S, nN); tensions: their tensions [N].
        jacobian: d(cable length)/d(hinge angle) [mm/rad], shape (S, H, nN).
    """

    energy: NDArray[np.float64]
    gradient: NDArray[np.float64]
    hessian: NDArray[np.float64] | None
    lengths: NDArray[np.float64]
    tensions: NDArray[np.float64]
    jacobian: NDArray[np.float64]


def _cable_law(chain: Chain, stretch: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Tensions [N], energies [N mm] and stiffnesses [N/mm] of cables stretched by
    ``stretch`` [mm] past their targets: ``kp x`` up to the force limit, none when slack,
    the slack edge blended over ``chain.softness`` (the class docstring)."""
    kp, eps = chain.kp, chain.softness
    limit = chain.max_tension / kp
    taut = np.clip(stretch, 0.0, limit)
    tensions = kp * taut
    energy = 0.5 * kp * taut**2 + chain.max_tension * np.maximum(stretch - limit, 0.0)
    spring = np.where((stretch > 0.0) & (stretch < limit), kp, 0.0)
    if eps > 0.0:
        band = np.abs(stretch) < eps
        x = stretch + eps
        tensions = np.where(band, kp * x**2 / (4 * eps), np.where(stretch >= eps, tensions, 0.0))
        above = (stretch >= eps) & (stretch < limit)
        energy = np.where(band, kp * x**3 / (12 * eps), energy + np.where(
            stretch >= eps, kp * eps**2 / 6, 0.0))  # fmt: skip
        spring = np.where(band, kp * x / (2 * eps), np.where(above, kp, 0.0))
    return tensions, energy, spring


def cable_pieces(chain: Chain, posed: Pose) -> tuple[NDArray, NDArray, NDArray]:
    """The straight pieces of every cable between consecutive disks: direction (S, N*k,
    nN, 3), length [mm] (S, N*k, nN) and whether the cable has that piece (N*k, nN)."""
    span = posed.holes[:, 1:] - posed.holes[:, :-1]
    length = np.linalg.norm(span, axis=-1)
    direction = span / np.maximum(length, 1e-12)[..., None]
    has = np.arange(1, chain.n_disks + 1)[:, None] <= chain.reach[None, :]
    return direction, length, has


def forces(
    chain: Chain, theta: ArrayLike, targets: ArrayLike, lift: ArrayLike = 0.0,
    hessian: bool = True,
) -> Forces:  # fmt: skip
    """Energy, gradient and (optionally) Hessian of the chain at free coordinates theta
    (S, f) with servo targets (S, nN) [mm] (see the module docstring)."""
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    targets = np.atleast_2d(np.asarray(targets, dtype=float))
    posed = pose(chain, theta, lift)
    samples, n, per_gap, hinges = posed.axes.shape[:4]
    expand = chain.expand
    angle = theta @ expand.T  # (S, H)
    stiff = chain.stiffness.reshape(-1)

    direction, length, has = cable_pieces(chain, posed)
    lengths = np.sum(np.where(has, length, 0.0), axis=1)
    stretch = lengths - targets
    tensions, cable_energy, spring = _cable_law(chain, stretch)

    lever, jac = _cable_levers(chain, posed, direction, has)
    # gravity: the mass beyond each joint and its moment about the joint's centre
    mass_d, mass_l = chain.disk_mass, chain.link_mass
    disk_moment = np.cumsum((mass_d * posed.origins[:, 1:])[:, ::-1], axis=1)[:, ::-1]
    link_moment = np.cumsum((mass_l * posed.links)[:, ::-1], axis=1)[:, ::-1]
    next_links = np.concatenate([link_moment[:, 1:], np.zeros_like(link_moment[:, :1])], axis=1)
    disk_count = np.arange(n, 0, -1, dtype=float)  # disks beyond gap j: n - j
    moments, masses = [], []
    for g in range(per_gap):
        beyond_links = link_moment if (per_gap == 2 and g == 0) else next_links
        link_count = disk_count - (0.0 if (per_gap == 2 and g == 0) else 1.0)
        moments.append(disk_moment + beyond_links)
        masses.append(mass_d * disk_count + mass_l * np.maximum(link_count, 0.0))
    moment = np.stack(moments, axis=2)  # (S, N*k, G, 3)
    mass = np.stack(masses, axis=1)  # (N*k, G)
    offset = moment - mass[None, :, :, None] * posed.centres  # sum m (p - c)
    weight = NEWTON * chain.gravity
    torque = np.cross(offset, weight)  # (S, N*k, G, 3): gravity's moment about the centre
    gravity_grad = -np.einsum("sdgjx,sdgx->sdgj", posed.axes, torque).reshape(samples, -1)
    centre_of_mass = mass_d * posed.origins[:, 1:].sum(axis=1) + mass_l * posed.links.sum(
        axis=1
    )  # sum m p
    energy = (
        0.5 * np.sum(stiff * angle**2, axis=1) + cable_energy.sum(axis=1) - centre_of_mass @ weight
    )
    full = stiff * angle + np.einsum("shc,sc->sh", jac, tensions) + gravity_grad
    gradient = full @ expand
    if not hessian:
        return Forces(energy, gradient, None, lengths, tensions, jac)

    size = jac.shape[1]
    omega = posed.axes.reshape(samples, size, 3)
    # gravity: w_a . ((w_b x offset_b) x weight) for a before b
    turned = np.cross(np.cross(posed.axes, offset[:, :, :, None, :]), weight)
    upper = -omega @ np.transpose(turned.reshape(samples, size, 3), (0, 2, 1))
    # the cables' geometric terms, within each gap
    block = per_gap * hinges
    for j in range(n):
        cables = np.flatnonzero(has[j])
        if not len(cables):
            continue
        m = np.cross(posed.axes[:, j, :, :, None, :], lever[:, j][:, :, cables][:, :, None])
        m = m.reshape(samples, block, len(cables), 3)
        e = direction[:, j, cables]  # (S, c, 3)
        along = np.einsum("sacx,scx->sac", m, e)
        load = tensions[:, cables] / length[:, j, cables]
        flat = m.reshape(samples, block, -1)
        weighted = (m * load[:, None, :, None]).reshape(samples, block, -1)
        first = flat @ np.transpose(weighted, (0, 2, 1))
        first -= (along * load[:, None]) @ np.transpose(along, (0, 2, 1))
        axes_j = posed.axes[:, j].reshape(samples, block, 3)
        torque_b = np.einsum("sbcx,sc->sbx", np.cross(m, e[:, None]), tensions[:, cables])
        second = axes_j @ np.transpose(torque_b, (0, 2, 1))
        rows = slice(j * block, (j + 1) * block)
        upper[:, rows, rows] += first + second
    upper = np.triu(upper)
    mat = upper + np.transpose(upper, (0, 2, 1))
    mat[:, np.arange(size), np.arange(size)] += stiff - np.einsum("sii->si", upper)
    reduced = expand.T @ mat @ expand
    # the taut cables' springs (the force limit and slack cables have none)
    free_jac = expand.T @ jac  # (S, f, nN)
    reduced += (free_jac * spring[:, None, :]) @ np.transpose(free_jac, (0, 2, 1))
    return Forces(energy, gradient, reduced, lengths, tensions, jac)


def _cable_levers(
    chain: Chain, posed: Pose, direction: NDArray, has: NDArray
) -> tuple[NDArray, NDArray]:
    """Every hole's lever about the joints of the gap below it, ``P - c`` (S, N*k, G, nN,
    3), and the cables' lengths' derivatives ``dL/dh = w . ((P - c) x e)`` by hinge
    (S, H, nN), zero for the gaps a cable does not cross."""
    samples = len(posed.origins)
    lever = posed.holes[:, 1:, None, :, :] - posed.centres[:, :, :, None, :]
    arm = np.cross(lever, direction[:, :, None])  # (S, N*k, G, nN, 3)
    jac = posed.axes @ np.swapaxes(arm, -1, -2)  # (S, N*k, G, J, nN)
    jac = np.where(has[None, :, None, None, :], jac, 0.0)
    return lever, jac.reshape(samples, -1, len(chain.reach))


def cable_jacobian(chain: Chain, theta: ArrayLike, lift: ArrayLike = 0.0) -> NDArray[np.float64]:
    """d(cable length)/d(hinge angle) [mm/rad], shape (S, H, nN), at free coordinates theta
    (S, f)."""
    posed = pose(chain, theta, lift)
    direction, _, has = cable_pieces(chain, posed)
    return _cable_levers(chain, posed, direction, has)[1]


class Rest(NamedTuple):
    """Where the chain came to rest (:func:`settle`).

    Attributes:
        theta: the free coordinates at rest, shape (S, f).
        forces: the energy and its derivatives there (the Hessian included).
        converged: whether each sample's last Newton step was below STEP_TOLERANCE, (S,).
        iterations: Newton steps taken.
    """

    theta: NDArray[np.float64]
    forces: Forces
    converged: NDArray[np.bool_]
    iterations: int


def settle(chain: Chain, targets: ArrayLike, start: ArrayLike, lift: ArrayLike = 0.0) -> Rest:
    """The rest pose of the chain for servo targets (S, nN) [mm], by Newton's method from
    the free coordinates ``start`` (S, f): each step solves with the Hessian (its
    eigenvalues kept positive) and is halved until the energy falls."""
    theta = np.atleast_2d(np.array(start, dtype=float))
    targets = np.atleast_2d(np.asarray(targets, dtype=float))
    lift = np.broadcast_to(np.asarray(lift, dtype=float), (len(theta),))
    done = np.zeros(len(theta), dtype=bool)
    now = forces(chain, theta, targets, lift)
    iterations = 0
    while iterations < MAX_NEWTON:
        iterations += 1
        step = -newton_solve(now.hessian, now.gradient)  # type: ignore[arg-type]
        size = np.abs(step).max(axis=1)
        done = size < STEP_TOLERANCE
        if np.all(done):
            break
        scale = np.ones(len(theta))
        trial = theta + step
        energy = forces(chain, trial, targets, lift, hessian=False).energy
        for _ in range(MAX_HALVINGS):
            worse = energy > now.energy + 1e-12 * np.abs(now.energy)
            if not np.any(worse):
                break
            scale = np.where(worse, 0.5 * scale, scale)
            trial = theta + scale[:, None] * step
            energy = forces(chain, trial, targets, lift, hessian=False).energy
        theta = trial
        now = forces(chain, theta, targets, lift)
    return Rest(theta, now, done, iterations)


def newton_solve(hessian: NDArray, rhs: NDArray) -> NDArray[np.float64]:
    """``H^-1 rhs`` for S matrices H (S, f, f) and right-hand sides (S, f) or (S, f, m); when
    one H is not positive definite, its eigenvalues below EIGEN_FLOOR of the largest are
    raised to it (a Newton step then still goes downhill)."""
    single = rhs.ndim == 2
    b = rhs[..., None] if single else rhs
    try:  # a stable rest: positive definite, and Cholesky is the cheap way
        lower = np.linalg.cholesky(hessian)
        out = np.linalg.solve(np.transpose(lower, (0, 2, 1)), np.linalg.solve(lower, b))
    except np.linalg.LinAlgError:
        values, vectors = np.linalg.eigh(hessian)
        floor = EIGEN_FLOOR * np.abs(values).max(axis=1, keepdims=True)
        values = np.maximum(values, floor)
        out = vectors @ ((np.transpose(vectors, (0, 2, 1)) @ b) / values[..., None])
    return out[..., 0] if single else out
