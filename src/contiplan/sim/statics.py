"""Statics of the physics model: the cable tensions that hold a configuration, and the servo
targets a calibrated drive sets for a length command.

A cable pulled by a position servo is a spring: it carries ``T = k (length - target)``, so
holding a bent shape against the backbone's stiffness (and, under gravity, the disks'
weight) stretches every cable by ``T / k``.

* **Holding tensions** (:func:`holding_tensions`). At a planned configuration q the chain
  is at rest when the cables' pull balances the joints' springs and gravity,
  ``J^T T = f_spring(q) - f_gravity(q)``, on the joint motions the cv joints allow (``J``
  the cables' Jacobian, from MuJoCo, as are the forces). With more joint motions than
  cables it is solved in the least-squares sense for ``T`` within ``[T_MIN, max_tension]``,
  kept near the pretension in the antagonistic directions that change no moment.
* **The drive** (:func:`drive_targets`) turns a length command into a servo target that
  allows for the cables' stretch at the tension holding the commanded configuration
  *without* gravity, as a controller calibrated for its cables' elasticity does (the
  pretension's stretch alone was the old rule). Without gravity the executed shape then
  follows the plan whatever the bends; with gravity it sags (see
  :mod:`contiplan.sim.compensation`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import lsq_linear

from contiplan.sim.model import M, RobotModel
from contiplan.sim.mujoco_import import require_mujoco
from contiplan.sim.stability import free_basis, tendon_jacobian

#: Lowest holding tension [N]: a cable must stay taut to be controlled.
T_MIN = 1.0
#: Weight [m] of the pretension in the least squares (a 1 N deviation costs as much as a
#: 1 mN m unbalanced moment): equilibrium first, pretension where equilibrium is silent.
PRETENSION_WEIGHT = 1e-3
#: Holding tensions are solved at most this often [Hz] and interpolated in between.
HOLDING_RATE = 20.0


def holding_tensions(model: RobotModel, q: ArrayLike, gravity: bool) -> NDArray[np.float64]:
    """Cable tensions [N], shape (nN,), that hold the model at rest in configuration q
    [rad] (2N,), under the model's gravity or without it (see the module docstring)."""
    data = model.data_at(q)
    jac = tendon_jacobian(model, data)  # (nN, nv) [m/rad]
    basis = free_basis(model)
    load = np.asarray(data.qfrc_passive, dtype=float).copy()  # the joints' springs
    if gravity:
        load -= np.asarray(data.qfrc_bias, dtype=float)  # at rest the bias is gravity alone
    o = model.options
    n = jac.shape[0]
    system = np.vstack([basis.T @ jac.T, PRETENSION_WEIGHT * np.eye(n)])
    rhs = np.concatenate([basis.T @ load, PRETENSION_WEIGHT * np.full(n, o.pretension)])
    upper = max(o.max_tension, T_MIN * 1.01)
    return lsq_linear(system, rhs, bounds=(T_MIN, upper), method="bvls").x


def holding_series(model: RobotModel, angles: ArrayLike, rate: float,
                   gravity: bool) -> NDArray[np.float64]:  # fmt: skip
    """Holding tensions [N], shape (n, nN), along commands at ``rate`` [Hz] with planned
    configurations ``angles`` (n, 2N): solved every ``rate / HOLDING_RATE`` commands and
    at the last, linearly interpolated in between (they change smoothly with q)."""
    angles = np.atleast_2d(np.asarray(angles, dtype=float))
    n = len(angles)
    every = max(1, int(round(rate / HOLDING_RATE)))
    picked = np.unique(np.concatenate([np.arange(0, n, every), [n - 1]]))
    solved = np.array([holding_tensions(model, angles[i], gravity) for i in picked])
    index = np.arange(n)
    return np.column_stack([np.interp(index, picked, solved[:, c]) for c in range(solved.shape[1])])


def drive_targets(model: RobotModel, changes: ArrayLike, angles: ArrayLike) -> NDArray[np.float64]:
    """Servo targets [mm], shape (n, nN), for cable-length changes (n, nN) [mm] commanded
    with planned configurations ``angles`` (n, 2N) [rad]: ``commanded_lengths`` less the
    stretch, beyond the pretension's, at the tension holding each configuration without
    gravity."""
    o = model.options
    unloaded = holding_series(model, angles, o.control_rate, False)
    return model.commanded_lengths(changes) - (unloaded - o.pretension) / o.cable_stiffness


#: Steps of the finite differences: of the joint motions [rad], of the servo targets [m].
FD_STEP = 1e-6
TARGET_STEP = 1e-7
#: Weight of the tip against the other disks when a shape is corrected.
TIP_WEIGHT = 10.0
#: Regularisation [1] of the command corrections in their least squares, relative to the
#: mean diagonal: a correction the shape does not need is not made.
REGULARISATION = 1e-6


def command_response(
    model: RobotModel, q: ArrayLike, tensions: ArrayLike
) -> tuple[NDArray, NDArray]:
    """How the static shape around configuration q answers the cable commands, linearised.

    With the servo targets that give ``tensions`` [N] (nN,) at q, the joints feel the
    unbalanced force ``F`` (springs, gravity and cables together, on the joint motions the
    ties allow) and settle where it vanishes: ``dtheta = K^-1 F`` with ``K = -dF/dtheta``.
    ``K`` is taken by central differences of MuJoCo's own forces, so it holds every
    stiffness there is: the joints' springs, the cables' servos, and the softening of the
    pretension squeezing the chain and of gravity. Returns ``(sag, gain)``: the disks'
    displacement [mm], shape (3 N k,), of that settling, and ``d disks / d target``
    [mm/mm], shape (3 N k, nN), per millimetre of lengthened servo target.
    """
    mujoco = require_mujoco()
    m = model.model
    o = model.options
    data = model.data_at(q)
    basis = free_basis(model)  # (nv, f)
    targets = np.asarray(data.ten_length)[model.tendons] - np.asarray(tensions) / (
        o.cable_stiffness / M
    )
    data.ctrl[model.actuators] = targets
    qpos = np.asarray(data.qpos, dtype=float).copy()

    def unbalanced(shift: NDArray, ctrl: NDArray) -> tuple[NDArray, NDArray]:
        data.qpos[:] = qpos + basis @ shift
        data.ctrl[model.actuators] = ctrl
        mujoco.mj_forward(m, data)
        force = data.qfrc_passive + data.qfrc_actuator - data.qfrc_bias
        disks = np.asarray(data.xpos)[model.disk_bodies].reshape(-1) / M
        return basis.T @ np.asarray(force, dtype=float), disks

    f = basis.shape[1]
    force0, _ = unbalanced(np.zeros(f), targets)
    stiffness = np.empty((f, f))
    disks = np.empty((len(model.disk_bodies) * 3, f))
    for j in range(f):
        step = np.zeros(f)
        step[j] = FD_STEP
        plus, up = unbalanced(step, targets)
        minus, down = unbalanced(-step, targets)
        stiffness[:, j] = -(plus - minus) / (2 * FD_STEP)
        disks[:, j] = (up - down) / (2 * FD_STEP)  # [mm/rad]
    per_target = np.empty((f, len(targets)))
    for c in range(len(targets)):
        nudge = np.zeros(len(targets))
        nudge[c] = TARGET_STEP
        plus, _ = unbalanced(np.zeros(f), targets + nudge)
        minus, _ = unbalanced(np.zeros(f), targets - nudge)
        per_target[:, c] = (plus - minus) / (2 * TARGET_STEP)  # [N m / m]
    unbalanced(np.zeros(f), targets)  # leave data at q
    settle = np.linalg.solve(stiffness, force0)  # [rad] along the free motions
    gain = disks @ np.linalg.solve(stiffness, per_target) * M  # [mm/mm]
    return disks @ settle, gain


def correction(sag: ArrayLike, gain: ArrayLike) -> NDArray[np.float64]:
    """Servo-target change [mm], shape (nN,), that best undoes a displacement of the disks
    ``sag`` [mm] (3 N k,) given ``gain`` (3 N k, nN): weighted least squares, the tip
    weighing TIP_WEIGHT times a disk."""
    sag = np.asarray(sag, dtype=float)
    gain = np.asarray(gain, dtype=float)
    weights = np.ones(len(sag))
    weights[-3:] = TIP_WEIGHT
    normal = gain.T @ (weights[:, None] * gain)
    normal += REGULARISATION * np.trace(normal) / len(normal) * np.eye(len(normal))
    return -np.linalg.solve(normal, gain.T @ (weights * sag))
