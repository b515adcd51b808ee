"""Stability of the physics step: how much one step of the model amplifies its fastest
vibration (:func:`step_growth`), from the linearised dynamics at a configuration, with the
cables' Jacobian (:func:`tendon_jacobian`) and the joint motions the cv joints' ties allow
(:func:`free_basis`), which the statics use too.

:func:`contiplan.sim.model.build_model` picks the longest step whose growth is at most 1.
Lengths are in MuJoCo's SI units (m) here, as in the model.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import null_space

from contiplan.sim.mujoco_import import require_mujoco
from contiplan.sim.obstacles import M

if TYPE_CHECKING:
    from contiplan.sim.model import RobotModel


def step_growth(model: RobotModel, timestep: float, q: ArrayLike | None = None) -> float:
    """How much one physics step amplifies the fastest vibration: the spectral radius of
    MuJoCo's ``implicitfast`` step linearised at configuration q (default straight).

    The step is ``v' = v + h (M + h D)^-1 (-K x - D v)``, ``x' = x + h v'``, with M the
    inertia matrix, K the joints' springs plus every cable's servo gain (``J^T kp J``, all
    cables taut), D the joints' dampers plus the servos' velocity gains, h the step; the
    cv joints' ties are taken as exact. Above 1 the simulation blows up (or rings at the
    force limits, which is worse: it looks plausible); the damping is implicit in
    ``implicitfast``, so heavily damped fast modes do not count against the step.
    """
    mujoco = require_mujoco()
    m = model.model
    if q is None:  # straight, and on a stage at the s of its range nearest 0
        q = np.zeros(model.robot.dof)
        if model.robot.insertion is not None:
            q[0] = np.clip(0.0, *model.robot.insertion)
    data = model.data_at(q)
    nv = m.nv
    eye = np.eye(nv)
    inertia = np.empty((nv, nv))
    column = np.empty(nv)
    for i in range(nv):
        mujoco.mj_mulM(m, data, column, eye[i])
        inertia[:, i] = column
    o = model.options
    jac = tendon_jacobian(model, data)
    dof_joint = m.dof_jntid
    stiffness = np.diag(m.jnt_stiffness[dof_joint]) + (o.cable_stiffness / M) * jac.T @ jac
    damping = np.diag(m.dof_damping) + (o.cable_damping / M) * jac.T @ jac
    if model.stage_joint >= 0:  # the stage's servo, a spring and damper on its slide
        slide = int(m.jnt_dofadr[model.stage_joint])
        stiffness[slide, slide] += model.stage_gains[0]
        damping[slide, slide] += model.stage_gains[1]
    basis = free_basis(model)
    mass, k, d = (basis.T @ a @ basis for a in (inertia, stiffness, damping))
    n, h = len(mass), timestep
    accel = np.linalg.solve(mass + h * d, np.hstack([-k, -d]))  # (n, 2n): on [x, v]
    step = np.zeros((2 * n, 2 * n))
    step[n:] = np.eye(2 * n)[n:] + h * accel
    step[:n] = np.eye(2 * n)[:n] + h * step[n:]
    return float(np.abs(np.linalg.eigvals(step)).max())


def tendon_jacobian(model: RobotModel, data: Any) -> NDArray[np.float64]:
    """d(cable length)/d(joint velocity) at data's pose, shape (nN, nv) [m/rad], cables
    segment-major: MuJoCo's sparse tendon Jacobian (recomputed for the pose), made dense."""
    mujoco = require_mujoco()
    m = model.model
    mujoco.mj_fwdPosition(m, data)
    dense = np.zeros((m.ntendon, m.nv))
    mujoco.mju_sparse2dense(dense, data.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)
    return dense[model.tendons]


def free_basis(model: RobotModel, stage: bool = True) -> NDArray[np.float64]:
    """Orthonormal basis of the joint motions the cv joints' ties allow, shape (nv, nv -
    neq): the tied hinge pairs turn together (see :func:`contiplan.sim.mjcf.mjcf`).

    Args:
        model: the model.
        stage: False leaves out the insertion stage's slide (a robot on a stage): the
            motions of the chain alone, the stage held by its servo, as the statics
            (:mod:`contiplan.sim.statics`) take them. Its columns are then zero on the
            slide's dof (shape (nv, nv - neq - 1)).
    """
    m = model.model
    held = [] if stage or model.stage_joint < 0 else [int(m.jnt_dofadr[model.stage_joint])]
    ties = np.zeros((m.neq + len(held), m.nv))
    for e in range(m.neq):
        ties[e, m.jnt_dofadr[m.eq_obj1id[e]]] = 1.0
        ties[e, m.jnt_dofadr[m.eq_obj2id[e]]] = -1.0
    for e, dof in enumerate(held):
        ties[m.neq + e, dof] = 1.0
    return null_space(ties) if len(ties) else np.eye(m.nv)
