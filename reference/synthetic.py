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
