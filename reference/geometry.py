"""Rotations, homographies and poses. NOT IN PAPER as such: the geometry the calibration
steps of Section 4.1 rely on (the paper cites [18] Hartley–Zisserman and [19] Zhang).

Poses follow Eq. (17): X_c = R X + t, R maps target (world) coordinates to the camera.
Rotations are stored as rotation vectors w (axis · angle), R = exp([w]×).
"""
from __future__ import annotations

import numpy as np

from .errors import DegenerateError


def skew(v):
    """[v]× for v (..., 3) → (..., 3, 3). NOT IN PAPER (helper)."""
    v = np.asarray(v, float)
    if v.shape == (3,):                       # the common single-vector case, without np.stack
        return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    z = np.zeros(v.shape[:-1])
    return np.stack([np.stack([z, -v[..., 2], v[..., 1]], -1),
                     np.stack([v[..., 2], z, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], z], -1)], -2)


def rotation_matrix(w):
    """R = exp([w]×) = I + sin|w| [n]× + (1 − cos|w|)[n]×², n = w/|w| (Rodrigues).

    w : (3,) → R : (3, 3). NOT IN PAPER (the rotation parameterisation is kbref's; the
    authors' toolbox uses the same formula, fixtures/golden README).
    """
    w = np.asarray(w, float)
    a = np.linalg.norm(w)
    K = skew(w)
    if a < 1e-12:
        return np.eye(3) + K + 0.5 * K @ K
    return np.eye(3) + np.sin(a) / a * K + (1 - np.cos(a)) / a ** 2 * K @ K


def rotation_vector(R):
    """Inverse of ``rotation_matrix``: R (3, 3) → w (3,), |w| ∈ [0, π]. NOT IN PAPER."""
    R = np.asarray(R, float)
    c = np.clip((np.trace(R) - 1) / 2, -1.0, 1.0)
    a = np.arccos(c)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if a < 1e-7:
        return 0.5 * v
    if np.pi - a < 1e-5:
        # near π: axis from the symmetric part, sign from v
        B = (R + np.eye(3)) / 2
        n = np.sqrt(np.maximum(np.diag(B), 0))
        i = int(np.argmax(n))
        n = B[i] / n[i]
        n /= np.linalg.norm(n)
        if v @ n < 0:
            n = -n
        return a * n
    return a / (2 * np.sin(a)) * v


def drotated_dw(w, X):
    """∂(R(w) X)/∂w for points X (N, 3) → (N, 3, 3).

    NOT IN PAPER. Closed form (Gallego & Yezzi, J. Math. Imaging Vis. 2015):
    ∂(R X)/∂w = −R [X]× (w wᵀ + (Rᵀ − I)[w]×)/|w|², and −[X]× at w = 0.
    """
    w = np.asarray(w, float)
    X = np.asarray(X, float)
    a2 = float(w @ w)
    if a2 < 1e-20:
        return -np.einsum("ij,njk->nik", rotation_matrix(w), skew(X))
    R = rotation_matrix(w)
    M = (np.outer(w, w) + (R.T - np.eye(3)) @ skew(w)) / a2
    return -np.einsum("ij,njk,kl->nil", R, skew(X), M)


def nearest_rotation(M):
    """The rotation closest to M in the Frobenius norm, by the SVD (det = +1).

    Paper: Step 3 of Section 4.1 ("we use the singular value decomposition to compute the
    closest orthogonal matrices in the sense of Frobenius norm [19]").
    Deviations from the paper: None (a reflection is turned into a rotation by flipping the
    last singular vector, as [19] implies).
    """
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def normalising_transform(pts):
    """Similarity T moving 2-D points to centroid 0, mean distance √2 (Hartley's
    normalisation [18]). pts (N, 2) → T (3, 3). NOT IN PAPER (cited by Step 2 of Section 4.1)."""
    c = pts.mean(axis=0)
    d = np.mean(np.linalg.norm(pts - c, axis=1))
    if not d > 0:
        raise DegenerateError("all points coincide: no homography")
    s = np.sqrt(2) / d
    return np.array([[s, 0, -s * c[0]], [0, s, -s * c[1]], [0, 0, 1.0]])


def check_not_collinear(xy, where: str = "view", rel: float = 1e-6) -> None:
    """Raise DegenerateError if 2-D points are (nearly) collinear. NOT IN PAPER."""
    xy = np.asarray(xy, float)
    if len(xy) < 4:
        raise DegenerateError(f"{where}: {len(xy)} points, a homography needs at least 4")
    s = np.linalg.svd(xy - xy.mean(axis=0), compute_uv=False)
    if s[1] <= rel * s[0]:
        raise DegenerateError(f"{where}: the target points are collinear (singular values "
                              f"{s[0]:.3g}, {s[1]:.3g}); a plane needs points spread in 2-D")


def homography_sphere_linear(xp, xs):
    """H with s·x̃ = H x_p from plane points x_p (N, 2) and unit-sphere points x̃ (N, 3).

    Paper: Step 2, item 3 of Section 4.1 ("the linear algorithm with data normalization
    [18]"). Deviations from the paper: only the plane points are normalised (Hartley's
    similarity, ``normalising_transform``); the sphere points are used as the unit 3-vectors
    they are, never divided by z, so that each row of the DLT, x̃ × H x_p = 0, holds for any
    direction, including rays at and beyond 90° (NOT IN PAPER: the paper does not say how its
    normalisation treats such points).
    """
    xp = np.asarray(xp, float)
    xs = np.asarray(xs, float)
    T = normalising_transform(xp)
    P = (T @ np.column_stack([xp, np.ones(len(xp))]).T).T
    _, s, Vt = np.linalg.svd(_dlt_rows(P, xs))
    Hn = Vt[-1].reshape(3, 3)
    return Hn @ T


def _dlt_rows(P, xs):
    """The three rows of x̃ × (M P) = 0 per point, linear in the entries of M (row-major): the
    cross product [x̃]× applied to the rows (x̃_b P) → (3N, 3·len(P[0])). NOT IN PAPER."""
    n, d = P.shape
    A = np.zeros((n, 3, 3, d))
    x, y, z = xs[:, 0, None], xs[:, 1, None], xs[:, 2, None]
    A[:, 0, 1], A[:, 0, 2] = -z * P, y * P
    A[:, 1, 0], A[:, 1, 2] = z * P, -x * P
    A[:, 2, 0], A[:, 2, 1] = -y * P, x * P
    return A.reshape(3 * n, 3 * d)


def sin2_residuals(H, xp, xs, jacobian: bool = False):
    """sin α_i between x̃_i and x̂_i = H x_p/|H x_p| (as |x̃ × x̂|, per component).

    Paper: Step 2, item 4 of Section 4.1: "minimizing Σ sin² α". Returns the 3N cross
    product components, whose sum of squares is Σ sin² α; with ``jacobian`` also their
    derivative (3N, 9) with respect to the entries of H (row-major): for h = H x_p and
    x̂ = h/|h|, ∂(x̃ × x̂)/∂H = [x̃]× (I − x̂x̂ᵀ)/|h| (I ⊗ x_pᵀ). Deviations from the paper: None.
    """
    xph = np.column_stack([xp, np.ones(len(xp))])
    out = _sin2_batch(np.asarray(H, float)[None], xph[None], np.asarray(xs, float)[None], jacobian)
    return (out[0][0], out[1][0]) if jacobian else out[0]


def _sin2_batch(H, xph, xs, jacobian: bool = False):
    """``sin2_residuals`` for V homographies at once: H (V, 3, 3), x_p homogeneous (V, N, 3), x̃
    (V, N, 3) → r (V, 3N) [, J (V, 3N, 9)]. A row with x̃ = 0 (padding) has r = 0 and J = 0 (where
    H x_p ≠ 0)."""
    V, N, _ = xph.shape
    h = xph @ np.swapaxes(H, 1, 2)
    nh = np.linalg.norm(h, axis=2, keepdims=True)
    hx = h / nh
    r = np.cross(xs, hx)
    if not jacobian:
        return r.reshape(V, 3 * N)
    # ∂r/∂x̂ = [x̃]×, then the normalisation, then ∂h_a/∂H_bc = δ_ab x_p,c
    sk = skew(xs)                                                  # (V, N, 3, 3)
    proj = (np.eye(3) - hx[..., :, None] * hx[..., None, :]) / nh[..., None]
    dr_dh = sk @ proj                                              # (V, N, 3, 3)
    J = (dr_dh[..., None] * xph[:, :, None, None, :]).reshape(V, 3 * N, 9)
    return r.reshape(V, 3 * N), J


#: Stopping rules of the Σ sin² α refinement: relative cost change and step, and an iteration cap.
HOMOGRAPHY_TOL, HOMOGRAPHY_ITERATIONS = 1e-14, 200


def refine_homography(H, xp, xs):
    """Refine H by minimising Σ sin² α, LM over the 9 entries with |H| fixed to 1 afterwards
    (``refine_homographies`` for one view). Paper: Section 4.1, Step 2, item 4."""
    return refine_homographies([H], [xp], [xs])[0]


def refine_homographies(Hs, xps, xss):
    """Refine each view's H by minimising its Σ sin² α (Step 2, item 4 of Section 4.1): H (3, 3),
    x_p (N_j, 2), x̃ (N_j, 3) per view → the refined H's, each of unit norm.

    Paper: Section 4.1, Step 2, item 4. Deviations from the paper: None (the scale of H is free in
    the cost; it is fixed to unit norm after every step). NOT IN PAPER: the Jacobian is analytic
    (``sin2_residuals``), not by finite differences, and the views are refined together — one
    Levenberg–Marquardt iteration steps every view not yet converged (its own damping λ_j,
    Marquardt's scaling diag(JᵀJ)), until its cost changes by less than HOMOGRAPHY_TOL relative, or
    its step does.
    """
    V = len(Hs)
    n = max(len(x) for x in xps)
    xph, xs = np.zeros((V, n, 3)), np.zeros((V, n, 3))
    xph[..., 2] = 1.0                                           # padding rows: x_p = 0, x̃ = 0 give r = 0
    for j, (xp, x) in enumerate(zip(xps, xss)):
        xph[j, :len(xp)] = np.column_stack([xp, np.ones(len(xp))])
        xs[j, :len(x)] = x
    h = np.array([np.asarray(H, float).ravel() / np.linalg.norm(H) for H in Hs])
    lam = np.full(V, 1e-3)
    active = np.ones(V, bool)
    r, J = _sin2_batch(h.reshape(V, 3, 3), xph, xs, jacobian=True)
    cost = np.einsum("vi,vi->v", r, r)
    for _ in range(HOMOGRAPHY_ITERATIONS):
        a = np.flatnonzero(active)
        if not len(a):
            break
        JtJ = np.swapaxes(J[a], 1, 2) @ J[a]
        g = np.einsum("vij,vi->vj", J[a], r[a])
        d = np.diagonal(JtJ, axis1=1, axis2=2)
        M = JtJ + (lam[a, None] * np.maximum(d, 1e-300))[:, :, None] * np.eye(9)
        step = -np.linalg.solve(M, g[..., None])[..., 0]
        hn = h[a] + step
        hn /= np.linalg.norm(hn, axis=1, keepdims=True)
        rn = _sin2_batch(hn.reshape(-1, 3, 3), xph[a], xs[a])
        cn = np.einsum("vi,vi->v", rn, rn)
        better = cn <= cost[a]
        done = better & ((cost[a] - cn <= HOMOGRAPHY_TOL * cost[a]) |
                         (np.linalg.norm(step, axis=1) <= HOMOGRAPHY_TOL))
        ok = a[better]
        h[ok] = hn[better]
        cost[ok] = cn[better]
        lam[ok] /= 3
        lam[a[~better]] *= 4
        active[a[done]] = False
        active[a[lam[a] > 1e30]] = False                          # no decrease possible: at machine precision
        if len(ok):
            r[ok], J[ok] = _sin2_batch(h[ok].reshape(-1, 3, 3), xph[ok], xs[ok], jacobian=True)
    return [x.reshape(3, 3) for x in h]


def pose_from_homography(H, xp=None, xs=None):
    """(R, t) from H = [r1 r2 t] up to scale.

    Paper: Step 3 of Section 4.1: r1 = λh1, r2 = λh2, r3 = r1 × r2, t = λh3,
    λ = sign(H₃₃)/‖h1‖, then the closest rotation by the SVD.

    Deviations from the paper: λ uses the mean of ‖h1‖ and ‖h2‖ (the paper: ‖h1‖ alone;
    both are 1/λ in exact data). NOT IN PAPER: for a fisheye seeing the plane beyond 90°
    the sign of H₃₃ is not a reliable "in front" test; the sign is chosen so that the
    target lies along the observed rays x̃ (Σ X_c·x̃ > 0) when ``xp`` and ``xs`` are given.
    """
    h1, h2, h3 = H[:, 0], H[:, 1], H[:, 2]
    sign = np.sign(H[2, 2] if H[2, 2] != 0 else 1.0)
    if xp is not None and xs is not None:
        hx = (H @ np.column_stack([xp, np.ones(len(xp))]).T).T
        sign = 1.0 if np.sum(np.einsum("ij,ij->i", hx, xs)) > 0 else -1.0
    lam = sign / (0.5 * (np.linalg.norm(h1) + np.linalg.norm(h2)))
    r1, r2 = lam * h1, lam * h2
    R = nearest_rotation(np.column_stack([r1, r2, np.cross(r1, r2)]))
    return R, lam * h3


def dlt_sphere(X, xs):
    """A 3×4 matrix P with s·x̃ = P [X; 1] from non-coplanar target points X (N, 3) and
    unit-sphere points x̃ (N, 3), by the linear algorithm with data normalisation.

    NOT IN PAPER: the paper's Step 2 assumes a planar target. For a non-planar target
    (Heikkilä's two planes) kbref uses this DLT on the sphere, then ``pose_from_dlt``.
    """
    X = np.asarray(X, float)
    c = X.mean(axis=0)
    d = np.mean(np.linalg.norm(X - c, axis=1))
    s = np.sqrt(3) / d
    T = np.diag([s, s, s, 1.0])
    T[:3, 3] = -s * c
    Xh = (T @ np.column_stack([X, np.ones(len(X))]).T).T
    _, _, Vt = np.linalg.svd(_dlt_rows(Xh, xs))
    return Vt[-1].reshape(3, 4) @ T


def pose_from_dlt(Pm, X, xs):
    """(R, t) from a DLT matrix P ≈ λ[R t]: nearest rotation of P[:, :3], scale from its
    singular values, sign so that the points lie along their observed rays. NOT IN PAPER."""
    M = Pm[:, :3]
    sv = np.linalg.svd(M, compute_uv=False)
    lam = 1.0 / np.mean(sv)
    for sign in (1.0, -1.0):
        Mm = sign * lam * M
        if np.linalg.det(Mm) > 0:
            break
    R = nearest_rotation(Mm)
    t = sign * lam * Pm[:, 3]
    Xc = X @ R.T + t
    if np.sum(np.einsum("ij,ij->i", Xc, xs)) < 0:     # points behind their rays: flip
        raise DegenerateError("DLT pose puts the target behind the camera")
    return R, t
