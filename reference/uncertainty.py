"""How far the estimated parameters may be from the truth: σ̂ and the covariance at Step 4's optimum.

NOT IN PAPER (the paper argues from the Pythagorean check of Section 5.3 that the calibration
reached the true minimum, but gives no uncertainty). Standard least-squares theory: for
residuals r(x) = m − m̂(x) with independent noise of standard deviation σ per image coordinate,
at the optimum x̂ with Jacobian J (every unknown of Eq. 18: the free intrinsics, gauges fixed as
``models`` says, and every view's pose),

  σ̂² = Σ r² / (2N − n),     Cov(x̂) ≈ σ̂² (JᵀJ)⁻¹,

N the number of points, n the number of unknowns. The intrinsics' block is the inverse of the
Schur complement of the poses, the structure Step 4's solver already uses; every product with
(JᵀJ)⁻¹ goes through the triangular factor of that reduced system (``reduced``), so the cost
grows linearly with the views. Parameters held fixed
(the gauges, the entries outside the model) have standard deviation 0 by construction: their
values are a choice, not an estimate. Validated by Monte Carlo in tests/test_uncertainty.py.
"""
from __future__ import annotations

import numpy as np

from . import compute, geometry, models
from .prediction import jacobian_blocks, problem_from
from .reduced import ReducedFactor


def covariance(spec, v, poses, prob, theta_max: float, fixed=None, prior=None) -> dict:
    """The covariance of every estimated quantity at the optimum (v, poses): the free intrinsics
    (gauges fixed as ``models`` says) and the six pose parameters (w, t) of every view, held as
    the triangular factor of the reduced camera system (``reduced.ReducedFactor``): time and
    memory linear in the views, no matrix over every pose.

    Returns {"intrinsics" (n_free, n_free) the intrinsics' block σ̂² S⁻¹ (S the Schur complement of
    the poses), "factor" the ReducedFactor (``propagate`` uses it for the poses' share), "free"
    (indices into v), "sigma" σ̂ (px per image coordinate), "dof"}. ``fixed``: the gauge (the names
    held fixed), by default the one ``models`` chooses at v. ``prior``: the fit's prior row
    (``models.Prior``), part of JᵀJ as in Step 4 (the covariance of the MAP estimate). With point
    weights (``Problem.w``) J's rows and the residuals carry them, so σ̂ is the noise of unit weight
    and the covariance that of the weighted problem. NOT IN PAPER (module docstring).
    """
    if fixed is None:
        _, fixed = spec.gauge(v, theta_max)
    free = np.flatnonzero(spec.free(fixed))
    nv, nviews = len(free), len(poses)
    n = nv + 6 * nviews
    bl = jacobian_blocks(spec, v, poses, prob, free, compute.predict)      # weighted rows, if weights
    ssr = prob.weighted_ssr([pred for pred, _, _ in bl])                   # Σ (w r)²: σ̂ of unit weight
    m = 2 * sum(len(meas) for meas in prob.m)
    sigma = noise_sigma(ssr, m, n)
    factor = ReducedFactor([(A, B) for _, A, B in bl], None if prior is None else prior.gradient(v)[free])
    try:
        intrinsics = sigma ** 2 * factor.intrinsics_inverse()
    except np.linalg.LinAlgError:                              # the SVD did not converge: no uncertainty
        intrinsics = np.full((nv, nv), np.nan)
    return {"intrinsics": intrinsics, "factor": factor, "free": free, "sigma": sigma, "dof": int(m - n)}


def propagate(cov: dict, G) -> np.ndarray:
    """First-order propagation of ``covariance``'s result to k quantities with gradients G (m, k, n)
    over its unknowns (intrinsics first, then view by view) → (m, k, k) covariances, σ̂² G (JᵀJ)⁻¹ Gᵀ,
    by back-substitution through the reduced factor (O(m·k·views)). NaN where a view's pose is
    undetermined. NOT IN PAPER."""
    try:
        return cov["sigma"] ** 2 * cov["factor"].quadratic(G)
    except np.linalg.LinAlgError:
        return np.full(np.shape(G)[:2] + (np.shape(G)[1],), np.nan)


def result_prior(cal):
    """The prior a calibration result was fitted with (its ``priors``), as ``solver.FitSpec`` takes it.
    NOT IN PAPER."""
    for c in getattr(cal, "priors", None) or []:
        if c.get("name") == "aspect":
            return models.Prior.from_json(c)
    return None


def noise_sigma(ssr: float, n_residuals: int, n_unknowns: int) -> float:
    """σ̂ per image coordinate, √(Σ r² / (m − n)) over m residuals and n unknowns (module docstring);
    NaN without degrees of freedom. NOT IN PAPER (standard least squares)."""
    dof = n_residuals - n_unknowns
    return float(np.sqrt(ssr / dof)) if dof > 0 else float("nan")


def parameter_uncertainty(obs, model: str, v, poses, theta_max: float, centroid: bool, prior=None) -> dict:
    """σ̂ (px per image coordinate), the standard deviation of every parameter (by name; 0 for
    fixed ones) and the correlation matrix of the free intrinsics, at the optimum (v, poses).

    Returns {"noise_sigma_px", "param_std": {name: std}, "param_correlation": {"names", "matrix"},
    "dof"}. NOT IN PAPER (module docstring).
    """
    spec = models.get(model)
    c = covariance(spec, v, poses, problem_from(obs, centroid), theta_max, prior=prior)
    free = c["free"]
    nv = len(free)
    cov = c["intrinsics"]                                      # = σ̂² (Schur complement)⁻¹
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))                 # NaN stays NaN: reported as null
    d = np.where(std > 0, std, 1.0)
    corr = np.clip(cov / np.outer(d, d), -1.0, 1.0)           # in [−1, 1] up to rounding (a Gram matrix): clipped
    names = [spec.names[i] for i in free]
    full = {name: 0.0 for name in spec.names}
    full.update({name: _finite(s) for name, s in zip(names, std)})
    return {"noise_sigma_px": _finite(c["sigma"]), "param_std": full, "dof": c["dof"],
            "param_correlation": {"names": names, "matrix": [[_finite(round(float(x), 6)) for x in row] for row in corr]},
            "_cov": cov, "_free": free}


#: The definitions of "the same direction" under a re-estimated camera (``projection_std``).
FRAMES = ("boards", "camera")


def moved_points(X, poses_ref, poses, at_infinity: bool):
    """X (N, 3) in the camera frame of ``poses_ref`` → the same points fixed relative to the
    calibration targets, in the camera frame of ``poses``: the mean over views of
    R_j R_ref,jᵀ (X − t_ref,j) + t_j (at infinity: of R_j R_ref,jᵀ X). NOT IN PAPER (mrcal's
    "mean over the calibration frames"; module docstring of ``projection_std``)."""
    X = np.asarray(X, float)
    out = np.zeros_like(X)
    for (w0, t0), (w, t) in zip(poses_ref, poses):
        R = geometry.rotation_matrix(w) @ geometry.rotation_matrix(w0).T
        out += (X @ R.T) if at_infinity else ((X - t0) @ R.T + t)
    return out / len(poses)


def projection_std(spec, v, poses, cov: dict, X, frame: str = "boards", at_infinity: bool = True) -> np.ndarray:
    """σ_uv (px, the root of the trace of the 2 × 2 covariance) of the pixel where the calibrated
    camera maps each point X (N, 3) of its frame → (N,), by first-order propagation of ``cov``
    (``covariance``). NOT IN PAPER.

    ``frame`` says what "the same point" means when the calibration is re-estimated (the camera
    frame is only defined through the calibration views):

    - "boards" (default, mrcal's choice): the point is fixed relative to the calibration targets,
      averaged over the views: X' = mean_j R_j R̂_jᵀ (X − t̂_j) + t_j (``moved_points``), so the
      gradient has the intrinsics' columns and every pose's (through ∂m/∂X · ∂X'/∂pose_j). A
      principal-point shift that a small camera rotation nearly absorbs then moves the point
      with it instead of counting as error.
    - "camera": the point is fixed in the camera's own frame (optical axis and image axes):
      the intrinsics' covariance alone, poses eliminated.

    ``at_infinity`` treats X as a direction (translations drop out); otherwise X is a point at
    its range.
    """
    if frame not in FRAMES:
        raise ValueError(f"frame {frame!r}: expected one of {FRAMES}")
    free = cov["free"]
    X = np.asarray(X, float)
    out = np.empty(len(X))
    step = max(1, PROPAGATE_CHUNK // (12 * len(poses) + len(free)))      # bounded memory over many points
    for a in range(0, len(X), step):
        Xa = X[a:a + step]
        _, dX, dp = compute.model_project(spec, Xa, v, jacobians=True)
        if frame == "camera":
            G = dp[..., free]                                  # (N, 2, nv)
            cov_m = np.einsum("nik,kl,njl->nij", G, cov["intrinsics"], G)
        else:
            G = [dp[..., free]]
            V = len(poses)
            for w, t in poses:
                Y = Xa @ geometry.rotation_matrix(w) if at_infinity else (Xa - t) @ geometry.rotation_matrix(w)
                dXw = geometry.drotated_dw(w, Y) / V           # ∂X'/∂w_j (N, 3, 3)
                dXt = np.zeros((len(Xa), 3, 3)) if at_infinity else np.broadcast_to(np.eye(3) / V, (len(Xa), 3, 3))
                G.append(dX @ np.concatenate([dXw, dXt], -1))
            cov_m = propagate(cov, np.concatenate(G, -1))
        out[a:a + step] = np.sqrt(np.maximum(cov_m[:, 0, 0] + cov_m[:, 1, 1], 0.0))
    return out


#: ``projection_std`` works through its points in slices whose gradients hold about this many numbers.
PROPAGATE_CHUNK = 2_000_000


def projection_uncertainty(cal, obs, X, frame: str = "boards", at_infinity: bool = True) -> np.ndarray:
    """``projection_std`` for a calibration result and the observations it was fitted to:
    X (N, 3) camera-frame points or directions → σ_uv (N,) px. NOT IN PAPER.

    The default definition ("boards", directions at infinity) is mrcal's: a user of a calibrated
    camera meets the camera's frame through the same targets the calibration saw, so the
    uncertainty that matters is where a point fixed relative to them lands. "camera" (directions
    fixed in the camera's own frame) is the other choice; it counts the near-gauge of the
    principal point against a camera rotation as error, which for p23 the linear prediction does
    not capture (OpenCV's JY left: 3.2 px predicted, 5.5 px over 40 Monte Carlo calibrations).
    The Monte Carlo of ``make tables`` (results/uncertainty_montecarlo.csv) measures both.
    """
    spec = cal.spec
    c = covariance(spec, cal.vector, cal.pose_pairs, problem_from(obs, cal.centroid_correction), cal.theta_max or np.pi,
                   prior=result_prior(cal))
    return projection_std(spec, cal.vector, cal.pose_pairs, c, X, frame, at_infinity)


def _finite(x):
    """A finite float, or None (JSON null) where there is no number to report."""
    x = float(x)
    return x if np.isfinite(x) else None
