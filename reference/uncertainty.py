"""How far the estimated parameters may be from the truth: σ̂ and the covariance at Step 4's optimum.

NOT IN PAPER (the paper argues from the Pythagorean check of Section 5.3 that the calibration
reached the true minimum, but gives no uncertainty). Standard least-squares theory: for
residuals r(x) = m − m̂(x) with independent noise of standard deviation σ per image coordinate,
at the optimum x̂ with Jacobian J (every unknown of Eq. 18: the free intrinsics, gauges fixed as
``models`` says, and every view's pose),

  σ̂² = Σ r² / (2N − n),     Cov(x̂) ≈ σ̂² (JᵀJ)⁻¹,

N the number of points, n the number of unknowns. The intrinsics' block is the inverse of the
Schur complement of the poses, the structure Step 4's solver already uses. Parameters held fixed
(the gauges, the entries outside the model) have standard deviation 0 by construction: their
values are a choice, not an estimate. Validated by Monte Carlo in tests/test_uncertainty.py.
"""
from __future__ import annotations

import numpy as np

from . import models
from .prediction import jacobian_blocks, problem_from


def parameter_uncertainty(obs, model: str, v, poses, theta_max: float, centroid: bool) -> dict:
    """σ̂ (px per image coordinate), the standard deviation of every parameter (by name; 0 for
    fixed ones) and the correlation matrix of the free intrinsics, at the optimum (v, poses).

    Returns {"noise_sigma_px", "param_std": {name: std}, "param_correlation": {"names", "matrix"},
    "dof"}. NOT IN PAPER (module docstring).
    """
    spec = models.get(model)
    _, fixed = spec.gauge(v, theta_max)
    free = np.flatnonzero(spec.free(fixed))
    prob = problem_from(obs, centroid)
    nv, nviews = len(free), len(poses)
    schur = np.zeros((nv, nv))                                # JᵀJ of the intrinsics, poses eliminated
    ssr, m = 0.0, 0
    for (pred, A, B), meas in zip(jacobian_blocks(spec, v, poses, prob, free), prob.m):
        r = (meas - pred).ravel()
        ssr += float(r @ r)
        m += len(r)
        W = A.T @ B
        schur += A.T @ A - W @ np.linalg.pinv(B.T @ B) @ W.T  # this view's pose eliminated
    n = nv + 6 * nviews
    dof = m - n
    sigma = float(np.sqrt(ssr / dof)) if dof > 0 else float("nan")
    try:
        cov = sigma ** 2 * np.linalg.pinv(schur)
    except np.linalg.LinAlgError:                              # SVD did not converge: no uncertainty to report
        cov = np.full((nv, nv), np.nan)
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))                 # NaN stays NaN: reported as null
    d = np.where(std > 0, std, 1.0)
    corr = cov / np.outer(d, d)
    names = [spec.names[i] for i in free]
    full = {name: 0.0 for name in spec.names}
    full.update({name: _finite(s) for name, s in zip(names, std)})
    return {"noise_sigma_px": _finite(sigma), "param_std": full, "dof": int(dof),
            "param_correlation": {"names": names, "matrix": [[_finite(round(float(x), 6)) for x in row] for row in corr]},
            "_cov": cov, "_free": free}


def projection_uncertainty(cal, obs, X) -> np.ndarray:
    """The standard deviation (px) of the pixel where the calibrated camera maps each direction
    X (N, 3) of its own frame: X (N, 3) → (N,) (the root of the trace of the 2 × 2 covariance,
    σ_uv = √(σ_u² + σ_v²)).

    Definition (NOT IN PAPER; mrcal discusses the choices in its "projection uncertainty" docs):
    the direction is fixed in the camera's own frame — the frame of its optical axis and image
    axes, in which kbref's model is written — and only the intrinsics are uncertain, Cov(p) from
    ``parameter_uncertainty`` with every view's pose eliminated (the Schur complement: the poses'
    uncertainty and their correlation with the intrinsics are accounted for, the poses are not
    kept). Cov(m) = J_p Cov(p) J_pᵀ with J_p = ∂m/∂p at X. Why this frame: it is the one a user of
    a calibrated camera works in (a ray from another sensor mounted and calibrated against the
    camera), it needs no choice of a reference pose, and mrcal's alternative — points fixed
    relative to the calibration objects — has no single such frame when every view has its own
    pose. What it does not include: how well the camera's frame itself is placed in the world.
    For p23 that omission dominates: a principal-point shift is nearly absorbed by a camera
    rotation with the cos φ / sin φ asymmetric terms, and the linear prediction falls short along
    it (OpenCV's JY left: 3.2 px predicted, 5.5 px over 40 Monte Carlo calibrations; p9 agrees
    within 4 %, tests/test_uncertainty.py). docs/formats.md says so where the command is described.
    """
    unc = parameter_uncertainty(obs, cal.model, cal.vector, cal.pose_pairs, cal.theta_max or np.pi,
                                cal.centroid_correction)
    _, _, dp = cal.spec.project(np.asarray(X, float), cal.vector, jacobians=True)
    J = dp[..., unc["_free"]]                                  # (N, 2, n_free)
    cov_m = np.einsum("nik,kl,njl->nij", J, unc["_cov"], J)
    return np.sqrt(np.maximum(cov_m[:, 0, 0] + cov_m[:, 1, 1], 0.0))


def _finite(x):
    """A finite float, or None (JSON null) where there is no number to report."""
    x = float(x)
    return x if np.isfinite(x) else None
