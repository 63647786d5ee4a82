"""Synthetic calibration data (Section 5.3): a planar target seen in several views.

Paper: Section 5.3 ("synthetic calibration images" of a plane of circles, 12 views, the
true camera known). This module makes the geometric part — poses that cover the field of
view and the exact observations (projected points or projected-circle centroids, Eq. 19);
the image rendering and detection of Section 5.3 build on it.
"""
from __future__ import annotations

import numpy as np

from . import centroid as C
from . import forward, geometry
from .observations import Nominal, Observations, View


def grid_target(nx: int, ny: int, spacing: float):
    """Target points on the plane Z = 0, centred at the origin: (nx·ny, 3).

    NOT IN PAPER (the layout of the synthetic target is kbref's)."""
    xs = (np.arange(nx) - (nx - 1) / 2) * spacing
    ys = (np.arange(ny) - (ny - 1) / 2) * spacing
    X, Y = np.meshgrid(xs, ys)
    return np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])


def covering_poses(n_views: int, theta_max: float, distance: float, seed: int = 0,
                   tilt: float = 0.6):
    """Poses (w, t) whose target centres are spread over the field of view (θ up to 0.8·θmax,
    every azimuth) at ``distance``, with random tilts up to ``tilt`` rad.

    NOT IN PAPER: the paper's synthetic views copy a real set-up it does not list.
    """
    rng = np.random.default_rng(seed)
    poses = []
    for j in range(n_views):
        th = 0.8 * theta_max * np.sqrt((j + rng.uniform()) / n_views)
        ph = 2 * np.pi * j * 0.618034 + rng.uniform(-0.3, 0.3)
        c = np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)]) * distance
        # face the target roughly towards the camera, then tilt it
        z = -c / np.linalg.norm(c)
        x = np.cross([0.0, 1.0, 0.0], z)
        if np.linalg.norm(x) < 1e-6:
            x = np.array([1.0, 0, 0])
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R0 = np.column_stack([x, y, -z])        # target normal (+Z) points away from the camera
        R = R0 @ geometry.rotation_matrix(rng.uniform(-tilt, tilt, 3) * np.array([1, 1, 0.3]))
        poses.append((geometry.rotation_vector(R), c))
    return poses


def observe(project, poses, X, image_size, theta_max=None, radius=None, K: int = 256,
            min_points: int = 12, margin: float = 2.0):
    """Exact observations of target points X in each pose: projected points, or (with a
    circle ``radius``) projected-circle centroids by Eq. (19) (Green form, K samples).

    project : Xc (..., 3) → m (..., 2). Returns a list of View; views with fewer than
    ``min_points`` points inside the image (and the field of view) are dropped.
    Paper: Section 5.3 (Eq. 19 for the centroids). Deviations from the paper: None.
    """
    W, H = image_size
    views = []
    for j, (w, t) in enumerate(poses):
        R = geometry.rotation_matrix(w)
        Xc = X @ R.T + t
        theta, _ = forward.directions(Xc)
        keep = np.ones(len(X), bool) if theta_max is None else theta < theta_max
        if radius is not None and theta_max is not None:
            # the whole circle must be inside the field of view
            Xb = C.boundary_points(X[:, :2], radius, 16) @ R.T + t
            tb, _ = forward.directions(Xb)
            keep &= np.all(tb < theta_max, axis=1)
        if not np.any(keep):
            continue
        Xk = X[keep]
        if radius is None:
            m = project(Xk @ R.T + t)
        else:
            m = C.centroid_boundary(project, R, t, Xk[:, :2], radius, K)
        inside = ((m[:, 0] > margin) & (m[:, 1] > margin)
                  & (m[:, 0] < W - 1 - margin) & (m[:, 1] < H - 1 - margin))
        if inside.sum() >= min_points:
            views.append(View(str(j), Xk[inside], m[inside]))
    return views


def synthetic_observations(project, theta_max, image_size, nominal: Nominal, n_views=8,
                           grid=(12, 12), spacing=0.05, distance=0.5, radius=None, seed=0,
                           noise_px: float = 0.0, name="synthetic"):
    """A complete ``Observations`` of a planar target (chessboard points or circles).

    NOT IN PAPER as a function; Section 5.3's set-up in miniature (tests use it).
    """
    X = grid_target(*grid, spacing)
    views = observe(project, covering_poses(n_views, theta_max, distance, seed), X, image_size,
                    theta_max, radius)
    if noise_px:
        rng = np.random.default_rng(seed + 1000)
        for v in views:
            v.image_points = v.image_points + rng.normal(scale=noise_px, size=v.image_points.shape)
    return Observations(name, tuple(image_size), "circles" if radius else "chessboard", radius,
                        nominal, views)


# ---------------------------------------------------------------------------------------
# Images of circles (Section 5.3)
# ---------------------------------------------------------------------------------------
def _plane_points(unproject, R, t, uv):
    """Target-plane (Z = 0) points seen at pixels uv through a camera with pose (R, t):
    (N, 2) plane coordinates and a validity mask (ray hits the plane in front)."""
    rays = unproject(uv)                                  # camera frame, (N, 3)
    d = rays @ R                                          # = Rᵀ·ray, target frame
    o = -R.T @ t                                          # camera centre in the target frame
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = -o[2] / d[:, 2]
    ok = np.isfinite(lam) & (lam > 0)
    P = o[None, :2] + lam[:, None] * d[:, :2]
    return P, ok


def render_circles(unproject, R, t, centres, radius: float, image_size, supersample: int = 8,
                   valid=None):
    """Area fraction of each pixel covered by circles of ``radius`` at ``centres`` (N, 2) on the
    target plane Z = 0, seen through a camera given by its back-projection.

    unproject : pixels (M, 2) → unit rays (M, 3) (e.g. the exact inverse of p23);
    valid : optional pixels (M, 2) → bool (inside the field of view). Returns (H, W) in [0, 1].

    Paper: Section 5.3 (synthetic images of white circles). Deviations from the paper: NOT IN
    PAPER — the rendering method: each pixel centre is back-projected onto the plane; pixels
    farther than 1.5 footprints from every circle edge are fully in or out; the others are
    supersampled (``supersample``² sub-pixels, each back-projected exactly).
    """
    from scipy.spatial import cKDTree
    W, H = image_size
    tree = cKDTree(np.asarray(centres, float))
    u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    uv = np.stack([u.ravel(), v.ravel()], -1)
    frac = np.zeros(len(uv))
    inside = np.ones(len(uv), bool) if valid is None else valid(uv)
    idx = np.flatnonzero(inside)
    P, ok = _plane_points(unproject, R, t, uv[idx])
    Pu, oku = _plane_points(unproject, R, t, uv[idx] + [1.0, 0.0])
    Pv, okv = _plane_points(unproject, R, t, uv[idx] + [0.0, 1.0])
    ok &= oku & okv
    foot = np.maximum(np.linalg.norm(Pu - P, axis=1), np.linalg.norm(Pv - P, axis=1))
    dist, _ = tree.query(np.where(ok[:, None], P, 0.0))
    full = ok & (dist < radius - 1.5 * foot)
    edge = ok & ~full & (dist <= radius + 1.5 * foot)
    frac[idx[full]] = 1.0
    e = idx[edge]
    if len(e):
        s = supersample
        off = (np.arange(s) + 0.5) / s - 0.5
        ou, ov = np.meshgrid(off, off)
        offs = np.stack([ou.ravel(), ov.ravel()], -1)
        for a in range(0, len(e), 4000):
            chunk = e[a:a + 4000]
            sub = (uv[chunk][:, None, :] + offs[None]).reshape(-1, 2)
            Ps, oks = _plane_points(unproject, R, t, sub)
            ds, _ = tree.query(np.where(oks[:, None], Ps, 0.0))
            hit = (oks & (ds <= radius)).reshape(len(chunk), -1)
            frac[chunk] = hit.mean(axis=1)
    return frac.reshape(H, W)


def image_from_fraction(frac, rng=None, noise_std: float = 0.0, blur_sigma: float = 1.0,
                        fg: float = 180.0, bg: float = 5.0):
    """Gray levels as in Section 5.3: circles 180, background 5, Gaussian blur σ = 1 px,
    quantisation to 256 levels, then additive Gaussian noise (quantised again, clipped).

    Paper: Section 5.3. Deviations from the paper: the order blur → quantise → noise →
    quantise is kbref's reading; the paper lists blur and quantisation, then noise.
    """
    from scipy.ndimage import gaussian_filter
    img = bg + (fg - bg) * np.asarray(frac, float)
    if blur_sigma:
        img = gaussian_filter(img, blur_sigma, mode="nearest")
    img = np.clip(np.round(img), 0, 255)
    if noise_std:
        rng = rng or np.random.default_rng(0)
        img = np.clip(np.round(img + rng.normal(0, noise_std, img.shape)), 0, 255)
    return img.astype(np.uint8)


def detect_centroids(img, threshold: float, min_area: int = 4, background: float = 0.0):
    """Control points as in Section 5.3: a fixed threshold, then the gray-level-weighted centre
    of mass of each connected region. img (H, W) → (K, 2) pixels (u, v), areas (K,).

    Paper: Section 5.3 ("thresholding them using a fixed threshold. Then, the centroid of each
    control point was measured by computing the gray-level-weighted center-of-mass").
    Deviations from the paper: ``background`` is subtracted from the weights (0: the paper's
    plain gray levels); 8-connectivity; regions smaller than ``min_area`` pixels are dropped.
    """
    from scipy import ndimage
    img = np.asarray(img, float)
    labels, n = ndimage.label(img > threshold, structure=np.ones((3, 3)))
    if n == 0:
        return np.zeros((0, 2)), np.zeros(0, int)
    idx = np.arange(1, n + 1)
    areas = ndimage.sum(np.ones_like(img), labels, idx).astype(int)
    com = np.array(ndimage.center_of_mass(np.maximum(img - background, 0), labels, idx))
    keep = areas >= min_area
    return com[keep][:, ::-1].copy(), areas[keep]
