"""The simulated drive's servo targets, from the numpy chain (:mod:`.chain`).

The physics model's drive (:func:`contiplan.sim.statics.drive_targets`) takes each length
command as a calibrated controller does: the cable's straight length less the command,
plus its slack, less its stretch at the tensions that hold the command's configuration
without gravity. Those *holding tensions* solve, in the least-squares sense, the balance of
the cables' pull with the joints' springs on the joint motions the cv joints allow, kept
near the pretension where the balance says nothing (:func:`holding_tensions`). Here the
same problem is solved for many configurations at once, with the chain's own Jacobian:
the normal equations in one batch, and scipy's bounded solver for the few configurations
whose tensions fall outside ``[T_MIN, max_tension]``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import lsq_linear

from contiplan.sim.calibration.chain import Chain, cable_jacobian
from contiplan.sim.obstacles import M
from contiplan.sim.statics import PRETENSION_WEIGHT, T_MIN

#: The pretension's weight in the least squares [mm] (the physics model's, in mm).
WEIGHT_MM = PRETENSION_WEIGHT / M


def holding_tensions(chain: Chain, q: ArrayLike) -> NDArray[np.float64]:
    """Cable tensions [N], shape (S, nN), that hold configurations q (S, dof) at rest
    without gravity (as :func:`contiplan.sim.statics.holding_tensions` with
    ``gravity=False``)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    theta = chain.free_angles(q)
    jacobian = cable_jacobian(chain, theta)
    expand = chain.expand
    basis = expand / np.linalg.norm(expand, axis=0)  # orthonormal: the rows as MuJoCo's
    stiff = chain.stiffness.reshape(-1)
    load = basis.T @ (-(stiff * (theta @ expand.T))).T  # (f, S): the springs' pull
    system = basis.T @ jacobian  # (S, f, nN)
    o = chain.options
    n = system.shape[2]
    w2 = WEIGHT_MM**2
    normal = np.transpose(system, (0, 2, 1)) @ system + w2 * np.eye(n)
    rhs = np.einsum("sfc,fs->sc", system, load) + w2 * o.pretension
    tensions = np.linalg.solve(normal, rhs[..., None])[..., 0]
    upper = max(o.max_tension, T_MIN * 1.01)
    outside = np.flatnonzero(np.any((tensions < T_MIN) | (tensions > upper), axis=1))
    for s in outside:
        a = np.vstack([system[s], WEIGHT_MM * np.eye(n)])
        b = np.concatenate([load[:, s], WEIGHT_MM * np.full(n, o.pretension)])
        tensions[s] = lsq_linear(a, b, bounds=(T_MIN, upper), method="bvls").x
    return tensions


def servo_targets(
    chain: Chain, changes: ArrayLike, q: ArrayLike, holding: ArrayLike | None = None
) -> NDArray[np.float64]:
    """Servo targets [mm], shape (S, nN), for length changes (S, nN) [mm] commanded with
    configurations q (S, dof): ``straight - change + slack - holding / kp`` (see the module
    docstring; the pretension's stretch is inside the holding tensions). ``holding``: the
    holding tensions [N] (S, nN) if they are known already."""
    o = chain.options
    slack = o.slack_of(len(chain.reach))
    held = holding_tensions(chain, q) if holding is None else np.asarray(holding, dtype=float)
    return chain.straight - np.asarray(changes, dtype=float) + slack - held / chain.kp
