"""The fitted parameters' standard errors and correlations, and why one is not identifiable.

:func:`covariance` is the fit's covariance with the residuals' correlation in time;
:func:`considering` adds what parameters held at the file's values leave open;
:func:`widened` raises the errors to a jackknife's. All work in the parameters' scales
(:mod:`contiplan.sim.calibration.parameters`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

#: The samples' residuals are taken as correlated over this fraction of the fitted samples
#: (a thirtieth: two seconds of a minute's excitation) in the standard errors.
CORRELATION_LAGS = 1 / 30


def covariance(jac: NDArray, residual: NDArray, prior: float) -> tuple[NDArray, NDArray]:
    """Covariance (scaled units) of the fitted parameters, and their standard errors, from
    the Jacobian (S, 3, p) and the residuals (S, 3) [mm] of samples in time order, with the
    prior of the fit (``prior`` [mm^2] per scale^2: each parameter held towards the file by
    one scale).

    The residuals are not only the tracker's noise: what the model does not describe
    (the robot's own motion, a tracker's drift) is smooth in time and does not average out
    as noise does. The covariance is therefore the sandwich ``B M B`` with
    ``B = (J^T J + prior I)^-1`` and ``M = sum_l w_l sum_t g_t g_(t+l)^T + prior^2 I``, the
    samples' scores ``g_t = J_t^T r_t`` correlated up to CORRELATION_LAGS of the samples
    (Bartlett weights ``w_l = 1 - l / (L + 1)``, Newey and West). For white residuals of
    variance ``prior`` it is the posterior ``prior B``: a parameter the data do not see
    keeps the prior's error, one scale.
    """
    samples, _, p = jac.shape
    flat = jac.reshape(-1, p)
    bread = np.linalg.inv(flat.T @ flat + prior * np.eye(p))
    scores = np.einsum("sap,sa->sp", jac, residual)  # (S, p)
    lags = max(1, int(samples * CORRELATION_LAGS))
    meat = scores.T @ scores
    for lag in range(1, min(lags, samples - 1) + 1):
        cross = scores[lag:].T @ scores[:-lag]
        meat += (1.0 - lag / (lags + 1)) * (cross + cross.T)
    dof = samples * 3 / max(samples * 3 - p, 1)
    cov = bread @ (dof * meat + prior**2 * np.eye(p)) @ bread
    return cov, np.sqrt(np.maximum(np.diag(cov), 0.0))


def considering(
    cov: NDArray, jac: NDArray, held: NDArray, held_std: NDArray, prior: float
) -> tuple[NDArray, NDArray]:
    """The covariance (scaled units) of the fitted parameters with what the held ones leave
    open added: held at the file's values, each is off by about ``held_std`` (scaled), and
    the fitted ones follow it by
    ``S = -(J^T J + prior I)^-1 J^T J_h`` (``jac`` (S, 3, p) of the fitted, ``held`` (S, 3, h)
    of the held parameters): ``cov + S diag(held_std^2) S^T`` (a "consider" covariance)."""
    p, h = jac.shape[2], held.shape[2]
    flat, other = jac.reshape(-1, p), held.reshape(-1, h)
    follow = -np.linalg.solve(flat.T @ flat + prior * np.eye(p), flat.T @ other)
    total = cov + follow @ np.diag(np.square(held_std)) @ follow.T
    return total, np.sqrt(np.maximum(np.diag(total), 0.0))


def widened(cov: NDArray, std: NDArray, at_least: NDArray) -> tuple[NDArray, NDArray]:
    """The covariance and standard errors with each error raised to ``at_least`` (p,) where
    that is larger, the correlations kept: ``cov * w w^T`` with ``w = max(at_least / std, 1)``."""
    w = np.maximum(at_least / np.maximum(std, 1e-300), 1.0)
    return cov * np.outer(w, w), std * w


def worst_correlation(cov: NDArray, j: int) -> tuple[int, float]:
    """The parameter most correlated with parameter j and that correlation (-1, 0.0 alone)."""
    if len(cov) < 2:
        return -1, 0.0
    d = np.sqrt(np.maximum(np.diag(cov), 1e-300))
    row = cov[j] / (d[j] * d)
    row[j] = 0.0
    k = int(np.argmax(np.abs(row)))
    return k, float(np.clip(row[k], -1.0, 1.0))


def unidentifiable_reason(std: float, correlation: float, partner: str) -> str:
    """Why a parameter with this standard error (in scales) is not identifiable."""
    if not np.isfinite(std):
        return "the measurements do not depend on it"
    if abs(correlation) > 0.95 and partner:
        return (
            f"standard error {std:.2g} of its typical spread; it acts like {partner} "
            f"(correlation {correlation:+.3f})"
        )
    return f"standard error {std:.2g} of its typical spread"
