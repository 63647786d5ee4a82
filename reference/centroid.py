"""Section 4.2: the centroid of a projected circle, Eq. (19).

Paper: Section 4.2. The measured control point is the centroid of the *projected* circle,
not the image of its centre. With the circle interior X(ϱ, α) = (X0 + ϱ sin α, Y0 + ϱ cos α, 0)
in the target plane,

  m̂ = ∫∫ m̂(ϱ, α) |det J(ϱ, α)| dα dϱ / ∫∫ |det J(ϱ, α)| dα dϱ,                      (19)

with m̂(ϱ, α) = P(X(ϱ, α)) and J the Jacobian of P ∘ X.

Two evaluations, which agree to the quadrature error (tests/test_centroid.py):

- ``centroid_area`` — Eq. (19) as printed: a tensor-product composite Simpson 3/8 rule on a
  (3n+1)×(3n+1) grid over (ϱ, α) (the authors' toolbox uses the same rule, n = 8), with
  |det J| from the analytic Jacobian of the projection.
- ``centroid_boundary`` — NOT IN PAPER: the same area integrals turned into integrals over
  the projected boundary by Green's theorem (valid because P ∘ X is one-to-one on the disc),
  evaluated with the periodic trapezoidal rule and a spectral derivative in α. It needs only
  first derivatives of the projection, so its Jacobian with respect to the camera parameters
  is exact and cheap; the calibration (Step 4) uses it.
"""
from __future__ import annotations

import numpy as np


def simpson38_weights(n_intervals: int, length: float) -> np.ndarray:
    """Composite Simpson 3/8 weights on n_intervals (a multiple of 3) equal intervals.

    NOT IN PAPER (the paper says "numerically evaluating"; the rule is the toolbox's).
    """
    if n_intervals % 3:
        raise ValueError("Simpson 3/8 needs a multiple of 3 intervals")
    h = length / n_intervals
    w = np.zeros(n_intervals + 1)
    for a in range(0, n_intervals, 3):
        w[a:a + 4] += 3 * h / 8 * np.array([1, 3, 3, 1])
    return w


def area_nodes(radius: float, n: int = 8):
    """(α, ϱ, weight) of the (3n+1)² tensor grid over [0, 2π] × [0, R]: three (M,) arrays.

    NOT IN PAPER (the quadrature rule; same nodes and weights as the toolbox's makenintmats).
    """
    m = 3 * n
    alpha = np.linspace(0, 2 * np.pi, m + 1)
    rho = np.linspace(0, radius, m + 1)
    wa = simpson38_weights(m, 2 * np.pi)
    wr = simpson38_weights(m, radius)
    A, Rr = np.meshgrid(alpha, rho, indexing="ij")
    W = np.outer(wa, wr)
    return A.ravel(), Rr.ravel(), W.ravel()


def disc_points(X0, radius: float, alpha, rho):
    """Target-frame points X(ϱ, α) = (X0 + ϱ sin α, Y0 + ϱ cos α, 0) and their partials.

    X0 : (N, 2) centres → X (N, M, 3), dX/dϱ (M, 3), dX/dα (M, 3) (target frame).
    Paper: Section 4.2 (the parameterisation of the circle's interior). Deviations: None.
    """
    X0 = np.asarray(X0, float)[..., :2]
    sa, ca = np.sin(alpha), np.cos(alpha)
    offs = np.stack([rho * sa, rho * ca, np.zeros_like(rho)], -1)
    X = np.concatenate([X0, np.zeros(X0.shape[:-1] + (1,))], -1)[:, None, :] + offs[None]
    dX_drho = np.stack([sa, ca, np.zeros_like(sa)], -1)
    dX_dalpha = np.stack([rho * ca, -rho * sa, np.zeros_like(sa)], -1)
    return X, dX_drho, dX_dalpha


def centroid_area(project_jac, R, t, X0, radius: float, n: int = 8):
    """Centroids of projected circles by Eq. (19), area quadrature.

    project_jac : function Xc (..., 3) → (m (..., 2), duv_dXc (..., 2, 3)) of the camera;
    R (3, 3), t (3,) the pose (Eq. 17); X0 (N, 2) circle centres on the plane Z = 0;
    radius R in target units. Returns (N, 2) pixels.

    Paper: Eq. (19), Section 4.2. Deviations from the paper: the quadrature is NOT IN PAPER
    (composite Simpson 3/8 on a (3n+1)² grid, as in the authors' toolbox).
    """
    alpha, rho, w = area_nodes(radius, n)
    X, dXr, dXa = disc_points(X0, radius, alpha, rho)
    Xc = X @ R.T + t
    m, dm_dXc = project_jac(Xc)
    Jr = np.einsum("nmij,jk,mk->nmi", dm_dXc, R, dXr)
    Ja = np.einsum("nmij,jk,mk->nmi", dm_dXc, R, dXa)
    detJ = np.abs(Jr[..., 0] * Ja[..., 1] - Jr[..., 1] * Ja[..., 0])
    wd = w[None, :] * detJ
    return np.einsum("nm,nmi->ni", wd, m) / wd.sum(axis=1)[:, None]


def spectral_derivative_matrix(K: int) -> np.ndarray:
    """D (K, K) with (D f)_k ≈ f'(α_k) for periodic f sampled at α_k = 2πk/K (K even).

    NOT IN PAPER (numerical tool). D is real and antisymmetric.
    """
    k = np.fft.fftfreq(K, d=1.0 / K)
    k[K // 2] = 0.0                                  # drop the Nyquist mode (keeps D real)
    E = np.fft.ifft(1j * k[:, None] * np.fft.fft(np.eye(K), axis=0), axis=0).real
    return E


def boundary_alpha(K: int) -> np.ndarray:
    """α_k = 2πk/K, k = 0 … K−1. NOT IN PAPER."""
    return 2 * np.pi * np.arange(K) / K


def green_centroid(mb, D=None, jacobian: bool = False):
    """Area centroid of closed curves from boundary samples, by Green's theorem.

    mb : (N, K, 2) pixel samples of each projected circle boundary at α_k = 2πk/K.
    Returns c (N, 2); with ``jacobian`` also dc_dmb (N, 2, K, 2).

    NOT IN PAPER — equivalent to Eq. (19): with A = ½∮(u dv − v du),
    ū = (1/2A)∮u² dv and v̄ = −(1/2A)∮v² du, evaluated with the trapezoidal rule and the
    spectral derivative D (A = Δα·uᵀDv since D is antisymmetric). Evaluated about the samples'
    mean m₀ (the centroid of m − m₀, plus m₀; the derivatives are the same at both, as the centroid
    moves with a translation): in pixel coordinates a 10 px circle 500 px from the origin loses
    (500/10)³ ulps to cancellation in ∮u² dv, 1e-9 px.
    """
    N, K, _ = mb.shape
    if D is None:
        D = spectral_derivative_matrix(K)
    da = 2 * np.pi / K
    m0 = mb.mean(axis=1)
    u, v = mb[..., 0] - m0[:, 0:1], mb[..., 1] - m0[:, 1:2]
    Du, Dv = u @ D.T, v @ D.T
    A = da * np.sum(u * Dv, axis=1)
    Nu = da * np.sum(u * u * Dv, axis=1)
    Nv = -da * np.sum(v * v * Du, axis=1)
    cu, cv = Nu / (2 * A), Nv / (2 * A)
    c = np.stack([cu, cv], -1) + m0
    if not jacobian:
        return c
    dA_du, dA_dv = da * Dv, -da * Du
    dNu_du = 2 * da * u * Dv
    dNu_dv = -da * ((u * u) @ D.T)
    dNv_dv = -2 * da * v * Du
    dNv_du = da * ((v * v) @ D.T)
    twoA = (2 * A)[:, None]
    dc = np.empty((N, 2, K, 2))
    dc[:, 0, :, 0] = (dNu_du - 2 * cu[:, None] * dA_du) / twoA
    dc[:, 0, :, 1] = (dNu_dv - 2 * cu[:, None] * dA_dv) / twoA
    dc[:, 1, :, 0] = (dNv_du - 2 * cv[:, None] * dA_du) / twoA
    dc[:, 1, :, 1] = (dNv_dv - 2 * cv[:, None] * dA_dv) / twoA
    return c, dc


def boundary_points(X0, radius: float, K: int):
    """Target-frame boundary points X(R, α_k) of circles: X0 (N, 2) → (N, K, 3).

    Paper: Section 4.2 (the circle X(ϱ, α) at ϱ = R). Deviations from the paper: None.
    """
    X, _, _ = disc_points(X0, radius, boundary_alpha(K), np.full(K, float(radius)))
    return X


def plane_basis(normals):
    """In-plane unit vectors (e1, e2) for circle planes with unit normals (N, 3).

    For the plane Z = 0 (normal ±Z) they are (1, 0, 0) and (0, 1, 0), so that
    X0 + ϱ(e1 sin α + e2 cos α) is the paper's X(ϱ, α). NOT IN PAPER (the paper's target is
    the plane Z = 0; Heikkilä's two-plane target needs the general form).
    """
    n = np.asarray(normals, float)
    ref = np.where(np.abs(n[:, 2:3]) > 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 0, 1.0]]))
    e2 = np.cross(n, ref)
    e2 /= np.linalg.norm(e2, axis=1, keepdims=True)
    e1 = np.cross(e2, n)
    z = np.abs(n[:, 2]) > 1 - 1e-12
    e1[z] = [1.0, 0, 0]
    e2[z] = [0, 1.0, 0]
    return e1, e2


def boundary_points_3d(X0, normals, radius: float, K: int):
    """Boundary points X0 + R(e1 sin α_k + e2 cos α_k) of circles on arbitrary planes:
    X0 (N, 3), normals (N, 3) → (N, K, 3). Paper: Section 4.2 (generalised; see plane_basis)."""
    e1, e2 = plane_basis(normals)
    a = boundary_alpha(K)
    return (np.asarray(X0, float)[:, None, :]
            + radius * (np.sin(a)[None, :, None] * e1[:, None, :] + np.cos(a)[None, :, None] * e2[:, None, :]))


def centroid_boundary(project, R, t, X0, radius: float, K: int = 64):
    """Centroids of projected circles by the boundary (Green) form of Eq. (19).

    project : function Xc (..., 3) → m (..., 2). Returns (N, 2) pixels.

    Paper: Eq. (19), Section 4.2. Deviations from the paper: NOT IN PAPER — Green's theorem
    and the trapezoidal rule with K boundary samples replace the area quadrature.
    """
    Xb = boundary_points(X0, radius, K)
    mb = project(Xb @ R.T + t)
    return green_centroid(mb)
