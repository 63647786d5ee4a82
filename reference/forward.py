"""The forward camera model m = P_c(Φ) of Eqs. (7), (10)–(12), and its Jacobians.

Paper: Sections 2.1–2.2. The chain, written as in Section 2.3, is P_c = A ∘ D ∘ F:

  Φ = (θ, φ)            direction of the incoming ray (from a camera-frame point X)
  x  = F(Φ) = r(θ) u_r(φ)                                    Eq. (7)
  x_d = x + s,  s = S(Φ) = Δr(θ,φ) u_r(φ) + Δt(θ,φ) u_φ(φ)   Eqs. (10), (14)
  m = A(x_d) = (mu·x_d + u0, mv·y_d + v0)                    Eq. (11)

Conventions (stated once, here; docs/conventions.md repeats them):
  θ = atan2(√(X² + Y²), Z) ∈ [0, π],   φ = atan2(Y, X),   φ = 0 on the axis (X = Y = 0);
  u_r(φ) = (cos φ, sin φ),   u_φ(φ) = (−sin φ, cos φ);
  pixel (0, 0) is the centre of the top-left pixel; u is the column, v the row.

Rays with Z ≤ 0 (θ ≥ 90°) are ordinary inputs: nothing here divides by Z.
"""
from __future__ import annotations

import numpy as np

from . import asymmetric as asym
from . import params as P
from . import radial
from .errors import DomainError, InputError


def as_params(p) -> P.Params:
    """NOT IN PAPER: accept a Params or a flat 23-vector."""
    return p if isinstance(p, P.Params) else P.Params(p)


def directions(X):
    """Ray direction Φ = (θ, φ) of camera-frame points.

    X : (..., 3) array → theta, phi : (...) arrays (radians).

    Paper: Section 2.1 (θ is "the angle between the principal axis and the incoming ray";
    φ is the polar angle of Eq. 7).

    Deviations from the paper: the paper does not write θ and φ in terms of X. kbref uses
    θ = atan2(√(X²+Y²), Z) (accurate for every θ in [0, π], unlike acos) and φ = atan2(Y, X),
    with φ = 0 on the axis. The point X = 0 has no direction: DomainError. NOT IN PAPER: points
    with coordinates near the limits of double precision (above 1e150 or below 1e-150) are
    scaled by their largest coordinate first (θ, φ do not depend on the point's distance), so
    that √(X² + Y²) neither overflows nor underflows: (1.7e308, −1.7e308, −1.7e308) is at 125.26°.
    """
    X = np.asarray(X, dtype=float)
    if X.shape[-1:] != (3,):
        raise InputError(f"points must have shape (..., 3), got {X.shape}")
    big = np.max(np.abs(X), axis=-1, keepdims=True) if X.size else np.ones(X.shape[:-1] + (1,))
    if np.any((big > 1e150) | ((big < 1e-150) & (big > 0))):
        X = X / np.where(big > 0, big, 1.0)
    rho = np.hypot(X[..., 0], X[..., 1])
    if np.any((rho == 0) & (X[..., 2] == 0)):
        raise DomainError("a point at the camera centre (0, 0, 0) has no direction")
    theta = np.arctan2(rho, X[..., 2])
    phi = np.arctan2(X[..., 1], X[..., 0])  # atan2(0, 0) = 0: the on-axis convention
    return theta, phi


def image_centre(image_size) -> tuple[float, float]:
    """The centre ((W − 1)/2, (H − 1)/2) of a W×H image in kbref's pixel convention (pixel (0, 0)
    is the centre of the top-left pixel; module docstring). NOT IN PAPER: Step 1 takes the
    principal point at "the image centre" for a full-frame lens (Section 4.1) without a pixel
    convention."""
    W, H = image_size
    return (W - 1) / 2, (H - 1) / 2


def outside_image(m, image_size):
    """Which pixels m (..., 2) fall outside a W×H image, whose pixels (centres at integers)
    cover [−0.5, W − 0.5] × [−0.5, H − 0.5]: (...) bool. NOT IN PAPER (kbref's pixel convention)."""
    m = np.asarray(m, float)
    W, H = image_size
    return (m[..., 0] < -0.5) | (m[..., 1] < -0.5) | (m[..., 0] > W - 0.5) | (m[..., 1] > H - 0.5)


def unit_vectors(phi):
    """u_r(φ) = (cos φ, sin φ) and u_φ(φ) = (−sin φ, cos φ): (...) → two (..., 2) arrays.

    Paper: Eq. (10) ("the unit vectors in the radial and tangential directions").
    Deviations from the paper: None.
    """
    c, s = np.cos(phi), np.sin(phi)
    return np.stack([c, s], -1), np.stack([-s, c], -1)


def F(theta, phi, k):
    """x = F(Φ) = r(θ)(cos φ, sin φ), the radially symmetric model.

    theta, phi : (...) → x : (..., 2). Paper: Eq. (7). Deviations from the paper: None.
    """
    ur, _ = unit_vectors(phi)
    return radial.r_of_theta(theta, k)[..., None] * ur


def shift(theta, phi, p):
    """s = S(Φ) = Δr(θ,φ) u_r(φ) + Δt(θ,φ) u_φ(φ), the asymmetric shift.

    theta, phi : (...) → s : (..., 2). Paper: Eq. (14) (and the last two terms of Eq. 10).
    Deviations from the paper: None.
    """
    p = as_params(p)
    ur, uphi = unit_vectors(phi)
    return (asym.delta_r(theta, phi, p.l, p.i)[..., None] * ur
            + asym.delta_t(theta, phi, p.m, p.j)[..., None] * uphi)


def shift_partials(theta, phi, p):
    """∂S/∂θ and (∂S/∂φ)/θ, each (..., 2); the latter has a finite limit at θ = 0.

    Paper: the Jacobian ∂S/∂Φ of Eq. (15), "computed from (14)". Writing Δr = poly_l(θ)·four_i(φ)
    and Δt = poly_m(θ)·four_j(φ) — poly_l = l1θ + l2θ³ + l3θ⁵ and four_i = i1 cos φ + … + i4 sin 2φ
    as in Eq. (8), poly_m and four_j as in Eq. (9) — and using ∂u_r/∂φ = u_φ, ∂u_φ/∂φ = −u_r:
      ∂S/∂θ = poly_l′ four_i u_r + poly_m′ four_j u_φ
      ∂S/∂φ = poly_l (four_i′ u_r + four_i u_φ) + poly_m (four_j′ u_φ − four_j u_r)

    Deviations from the paper: ∂S/∂φ is returned divided by θ (poly_l/θ, poly_m/θ are
    polynomials), so that quotients by r(θ) stay finite on the optical axis.
    """
    p = as_params(p)
    ur, uphi = unit_vectors(phi)
    four_i, four_j = asym.fourier(phi, p.i)[..., None], asym.fourier(phi, p.j)[..., None]
    dfour_i, dfour_j = asym.dfourier_dphi(phi, p.i)[..., None], asym.dfourier_dphi(phi, p.j)[..., None]
    dS_dtheta = (asym.dpoly_dtheta(theta, p.l)[..., None] * four_i * ur
                 + asym.dpoly_dtheta(theta, p.m)[..., None] * four_j * uphi)
    dS_dphi_over_theta = (asym.poly_over_theta(theta, p.l)[..., None] * (dfour_i * ur + four_i * uphi)
                          + asym.poly_over_theta(theta, p.m)[..., None] * (dfour_j * uphi - four_j * ur))
    return dS_dtheta, dS_dphi_over_theta


def distorted(theta, phi, p):
    """x_d = r(θ) u_r + Δr u_r + Δt u_φ, the distorted sensor-plane coordinates.

    theta, phi : (...) → x_d : (..., 2). Paper: Eq. (10). Deviations from the paper: None.
    """
    p = as_params(p)
    c, s = np.cos(phi), np.sin(phi)
    rad = radial.r_of_theta(theta, p.k)
    if p.has_asymmetric:                # p6/p9 have s = 0: skip its evaluation
        dr = asym.poly(theta, p.l) * asym.fourier_cs(c, s, p.i)
        dt = asym.poly(theta, p.m) * asym.fourier_cs(c, s, p.j)
        # x_d = (r + Δr) u_r + Δt u_φ with u_r = (c, s), u_φ = (−s, c)
        return np.stack([(rad + dr) * c - dt * s, (rad + dr) * s + dt * c], -1)
    return np.stack([rad * c, rad * s], -1)


def affine(x_d, p):
    """m = A(x_d) = (mu·x_d + u0, mv·y_d + v0).

    x_d : (..., 2) → m : (..., 2) pixels. Paper: Eq. (11). Deviations from the paper: None.
    """
    p = as_params(p)
    x_d = np.asarray(x_d, dtype=float)
    return np.stack([p.mu * x_d[..., 0] + p.u0, p.mv * x_d[..., 1] + p.v0], -1)


def affine_inverse(m, p):
    """x_d = A⁻¹(m) = ((u − u0)/mu, (v − v0)/mv).

    m : (..., 2) → x_d : (..., 2). Paper: Eq. (11) inverted (Section 2.3; Step 2 of 4.1).
    Deviations from the paper: None.
    """
    p = as_params(p)
    m = np.asarray(m, dtype=float)
    return np.stack([(m[..., 0] - p.u0) / p.mu, (m[..., 1] - p.v0) / p.mv], -1)


def project_directions(theta, phi, p):
    """m = P_c(Φ), the full forward model from ray directions.

    theta, phi : (...) radians → m : (..., 2) pixels. Paper: Eq. (12) = (11) ∘ (10).
    Deviations from the paper: None.
    """
    return affine(distorted(theta, phi, p), p)


#: A direction is beyond θmax when θ > θmax·(1 + THETA_MAX_TOLERANCE): the rounding of θ itself
#: (atan2 of rounded coordinates) is no reason to refuse a point. NOT IN PAPER.
THETA_MAX_TOLERANCE = 1e-15


def beyond_theta_max(X, theta_max: float):
    """The rows of X (N, 3) (none at the origin) whose θ exceeds θmax (``THETA_MAX_TOLERANCE``) →
    (indices, their θ). NOT IN PAPER (a check, not an equation). A screen first, cos θ = Z/|X|: a row
    can only be beyond when Z ≤ (cos θmax + 1e-9)·|X| (a margin far above the rounding of either
    side); θ itself (``directions``) is computed for those rows only, and for any row whose |X| lies
    outside 1e-150 … 1e150 (where the squares lose precision), so the answer is ``directions``' own."""
    X = np.asarray(X, float)
    r = np.sqrt(np.einsum("ij,ij->i", X, X))
    cand = np.flatnonzero(~((r > 1e-150) & (r < 1e150)) | (X[:, 2] <= (np.cos(theta_max) + 1e-9) * r))
    if not cand.size:
        return cand, np.zeros(0)
    theta, _ = directions(X[cand])
    out = theta > theta_max * (1 + THETA_MAX_TOLERANCE)
    return cand[out], theta[out]


def check_in_model(theta, k, theta_max: float | None) -> None:
    """The domain of ``project`` with a ``theta_max``: r(θ) increasing on [0, θmax] (else
    NonMonotonicError: a θmax past r's turning point is no model, Section 2.1) and every θ within
    θmax (else DomainError). Nothing is checked without ``theta_max``. NOT IN PAPER (the paper
    leaves the model undefined beyond θmax); shared by the compiled engine (reference/engine)."""
    if theta_max is None:
        return
    radial.check_monotonic(k, theta_max)
    theta = np.asarray(theta, float)
    if np.any(theta > theta_max * (1 + THETA_MAX_TOLERANCE)):
        raise DomainError(f"a point lies at θ = {np.degrees(np.max(theta)):.6g}°, beyond the model's "
                          f"θmax = {np.degrees(theta_max):.6g}°")


def project(X, p, theta_max: float | None = None, jacobians: bool = False):
    """Project camera-frame points to pixels, optionally with ∂m/∂X and ∂m/∂p.

    X : (..., 3) → m : (..., 2); with ``jacobians=True`` also
    duv_dX : (..., 2, 3) and duv_dp : (..., 2, 23) (columns in ``params.NAMES`` order).

    Paper: Eqs. (7), (10)–(12), with Φ from X as in ``directions``. The Jacobians follow the
    chain rule stage by stage: X → Φ → x_d → m.

      ∂x_d/∂θ = (r' + ∂Δr/∂θ) u_r + ∂Δt/∂θ u_φ
      ∂x_d/∂φ = r u_φ + ∂S/∂φ
      ∂θ/∂X = (Z cos φ, Z sin φ, −ρ)/|X|²,   ∂φ/∂X = (−sin φ, cos φ, 0)/ρ

    ∂x_d/∂φ · ∂φ/∂X is computed as ((∂x_d/∂φ)/θ)·(θ/ρ)·(−sin φ, cos φ, 0), both factors finite
    on the axis (θ/ρ → 1/Z), so the on-axis ray has a finite Jacobian.

    Deviations from the paper: ``theta_max`` (if given) makes rays beyond it a DomainError
    (the paper leaves the model undefined there), and a θmax beyond the point where r(θ) stops
    increasing a NonMonotonicError (Section 2.1 requires r monotonic on [0, θmax]). NOT IN PAPER: on the axis (ρ = 0) the
    asymmetric terms are not differentiable in X (cos 2φ has no limit); kbref evaluates them
    with the convention φ = 0. At θ = π exactly (the backward axis) ∂m/∂X is NaN: no
    direction is defined there.

    This is the numpy reference; ``compute.project`` runs it or the compiled engine (checked
    against it).
    """
    p = as_params(p)
    X = np.asarray(X, dtype=float)
    theta, phi = directions(X)
    check_in_model(theta, p.k, theta_max)
    x_d = distorted(theta, phi, p)
    m = affine(x_d, p)
    if not jacobians:
        return m

    ur, uphi = unit_vectors(phi)
    four_i, four_j = asym.fourier(phi, p.i), asym.fourier(phi, p.j)          # Fourier factors, Eqs. (8)–(9)
    poly_l, poly_m = asym.poly(theta, p.l), asym.poly(theta, p.m)            # θ-polynomials, Eqs. (8)–(9)

    # ---- ∂x_d/∂Φ -------------------------------------------------------------------------
    dS_dtheta, dS_dphi_over_theta = shift_partials(theta, phi, p)
    dxd_dtheta = radial.dr_dtheta(theta, p.k)[..., None] * ur + dS_dtheta
    dxd_dphi_over_theta = radial.r_over_theta(theta, p.k)[..., None] * uphi + dS_dphi_over_theta

    # ---- ∂Φ/∂X ---------------------------------------------------------------------------
    Z = X[..., 2]
    rho = np.hypot(X[..., 0], X[..., 1])
    n2 = rho * rho + Z * Z
    c, s = np.cos(phi), np.sin(phi)
    dtheta_dX = np.stack([Z * c, Z * s, -rho], -1) / n2[..., None]
    with np.errstate(divide="ignore", invalid="ignore"):
        theta_over_rho = np.where(rho > 0, theta / np.where(rho > 0, rho, 1.0),
                                  np.where(Z > 0, 1.0 / Z, np.nan))
    dir_phi = np.stack([-s, c, np.zeros_like(s)], -1)            # ρ·∂φ/∂X
    dxd_dX = (dxd_dtheta[..., :, None] * dtheta_dX[..., None, :]
              + (dxd_dphi_over_theta * theta_over_rho[..., None])[..., :, None]
              * dir_phi[..., None, :])

    scale = np.array([p.mu, p.mv])
    duv_dX = scale[:, None] * dxd_dX

    # ---- ∂x_d/∂p, then ∂m/∂p -------------------------------------------------------------
    shape = theta.shape
    dxd_dp = np.zeros(shape + (2, P.N_PARAMS))
    dxd_dp[..., :, P.K] = ur[..., :, None] * radial.dr_dk(theta)[..., None, :]
    tb = asym.poly_basis(theta)                                    # (..., 3)
    fb = asym.fourier_basis(phi)                                   # (..., 4)
    dxd_dp[..., :, P.L] = ur[..., :, None] * (tb * four_i[..., None])[..., None, :]
    dxd_dp[..., :, P.I] = ur[..., :, None] * (fb * poly_l[..., None])[..., None, :]
    dxd_dp[..., :, P.M] = uphi[..., :, None] * (tb * four_j[..., None])[..., None, :]
    dxd_dp[..., :, P.J] = uphi[..., :, None] * (fb * poly_m[..., None])[..., None, :]
    duv_dp = scale[:, None] * dxd_dp
    duv_dp[..., 0, P.INDEX["mu"]] = x_d[..., 0]
    duv_dp[..., 1, P.INDEX["mv"]] = x_d[..., 1]
    duv_dp[..., 0, P.INDEX["u0"]] = 1.0
    duv_dp[..., 1, P.INDEX["v0"]] = 1.0
    return m, duv_dX, duv_dp
