"""Levenberg-Marquardt over an arm's joint angles (scipy.optimize.least_squares,
MINPACK, analytic Jacobian): model points are pulled onto image lines. The seed's
estimation step (projected model end points against the infinitely extended image
lines) and the edge refinement (tracking/arm_edges.py) are both this fit.

Frames as tracking/arm_model.py; lines a x + b y = c in pixels with (a, b) unit.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from tracking.arm.model import ArmModel, FixedCamera, project_model_points, project_with_jacobian

OUTLIER_PX = 4.0  # a point this far from its line after a fit is a wrong correspondence


def fit_joints(
    model: ArmModel,
    camera: FixedCamera,
    joints0_rad,
    link: np.ndarray,
    points_m: np.ndarray,
    lines: np.ndarray,
    prior_rad=None,
    prior_std_rad=None,
    weights=None,
    outlier_px: float = OUTLIER_PX,
) -> tuple[np.ndarray, np.ndarray]:
    """Levenberg-Marquardt (MINPACK, analytic Jacobian) over the joint angles: the signed
    distances (px) of model points (points_m (P, 3) in the frames of links `link` (P,))
    from their image lines (lines (P, 3): a x + b y = c, (a, b) unit), each weighted by
    `weights` (P,), plus an optional Gaussian prior. A wrong correspondence must not drag
    the fit: points left beyond outlier_px are dropped and the fit run again. Returns
    (joints clipped to their limits, the distances (P,) px, unweighted)."""
    P = len(link)
    w = np.ones(P) if weights is None else np.asarray(weights, dtype=np.float64)
    ab_all, c_all = lines[:, :2] * w[:, None], lines[:, 2] * w
    lo = np.array([j.limits_rad[0] for j in model.joints])
    hi = np.array([j.limits_rad[1] for j in model.joints])
    use_prior = prior_rad is not None
    if use_prior:
        prior = np.asarray(prior_rad, dtype=np.float64)
        inv_std = 1.0 / np.asarray(prior_std_rad, dtype=np.float64) * np.ones(model.dof)
    sel = np.ones(P, bool)

    def residual(q):
        p = project_model_points(model, camera, q, link[sel], points_m[sel])
        r = (p * ab_all[sel]).sum(axis=1) - c_all[sel]
        return np.concatenate([r, (q - prior) * inv_std]) if use_prior else r

    def jacobian(q):
        _, J = project_with_jacobian(model, camera, q, link[sel], points_m[sel])
        Jr = np.einsum("kx,kxj->kj", ab_all[sel], J)
        return np.vstack([Jr, np.diag(inv_std)]) if use_prior else Jr

    q0 = np.clip(np.asarray(joints0_rad, dtype=np.float64), lo + 1e-9, hi - 1e-9)
    sol = least_squares(residual, q0, jac=jacobian, method="lm", x_scale=0.1, max_nfev=100)
    r = np.abs(residual(sol.x)[:P]) / w
    outliers = r > outlier_px
    if outliers.any() and (~outliers).sum() >= max(
        3, model.dof + 1 - (model.dof if use_prior else 0)
    ):
        sel = ~outliers  # the closures read it at call time
        sol = least_squares(residual, sol.x, jac=jacobian, method="lm", x_scale=0.1, max_nfev=100)
    q = np.clip(sol.x, lo, hi)
    sel = np.ones(P, bool)
    return q, residual(q)[:P] / w
