"""Synthetic calibration data (Section 5.3): a planar target seen in several views.

Paper: Section 5.3 ("synthetic calibration images" of a plane of circles, 12 views, the
true camera known). This module makes the geometric part — poses that cover the field of
view and the exact observations (projected points or projected-circle centroids, Eq. 19);
the image rendering and detection of Section 5.3 build on it.
"""
from __future__ import annotations

import numpy as np

from . import compute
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
                   tilt: float = 0.6, reach: float = 0.8):
    """Poses (w, t) whose target centres are spread over the field of view (θ up to reach·θmax,
    every azimuth) at ``distance``, with random tilts up to ``tilt`` rad.

    NOT IN PAPER: the paper's synthetic views copy a real set-up it does not list.
    """
    rng = np.random.default_rng(seed)
    poses = []
    for j in range(n_views):
        th = reach * theta_max * np.sqrt((j + rng.uniform()) / n_views)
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
                           noise_px: float = 0.0, name="synthetic", tilt: float = 0.6, reach: float = 0.8):
    """A complete ``Observations`` of a planar target (chessboard points or circles), the views
    from ``covering_poses`` (``tilt``, ``reach``).

    NOT IN PAPER as a function; Section 5.3's set-up in miniature (tests use it).
    """
    X = grid_target(*grid, spacing)
    views = observe(project, covering_poses(n_views, theta_max, distance, seed, tilt, reach), X, image_size,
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


def render_chessboard(unproject, R, t, corners: tuple[int, int], spacing: float, image_size, supersample: int = 8,
                      margin: float = 1.0):
    """Gray levels (H, W) in [0, 1] of a chessboard on the target plane Z = 0 seen through a
    camera given by its back-projection: ``corners`` = (nx, ny) inner corners at (i·spacing,
    j·spacing), i < nx, j < ny — the points a detector finds, in the order of
    ``board_points`` — so (nx + 1) × (ny + 1) squares, on a white board ``margin`` squares wider.

    NOT IN PAPER (the paper's targets are circles). Each pixel's corners are back-projected
    exactly onto the plane and its ``supersample``² sub-pixels placed by bilinear interpolation
    between them, each white or black by its square: the gray level is the white fraction. The
    square at (−1, −1)·spacing is black. Pixels whose rays miss the plane are mid-gray.
    """
    W, H = image_size
    cu, cv = np.meshgrid(np.arange(W + 1) - 0.5, np.arange(H + 1) - 0.5)
    P, ok = _plane_points(unproject, R, t, np.stack([cu.ravel(), cv.ravel()], -1))
    P = P.reshape(H + 1, W + 1, 2)
    ok = ok.reshape(H + 1, W + 1)
    s = (np.arange(supersample) + 0.5) / supersample
    a, b = np.meshgrid(s, s)                               # sub-pixel offsets inside a pixel
    out = np.zeros((H, W))
    nx, ny = corners
    for row in range(H):
        p00, p01 = P[row, :-1], P[row, 1:]                 # (W, 2) top-left, top-right corners
        p10, p11 = P[row + 1, :-1], P[row + 1, 1:]
        q = (p00[:, None, None] * ((1 - a) * (1 - b))[None, :, :, None] + p01[:, None, None] * (a * (1 - b))[None, :, :, None]
             + p10[:, None, None] * ((1 - a) * b)[None, :, :, None] + p11[:, None, None] * (a * b)[None, :, :, None])
        i = np.floor(q[..., 0] / spacing) + 1              # square index; inner corners at integers
        j = np.floor(q[..., 1] / spacing) + 1
        inside = (i >= 0) & (i <= nx) & (j >= 0) & (j <= ny)
        dark = inside & ((i + j) % 2 == 0)
        on_board = (i >= -margin) & (i <= nx + margin) & (j >= -margin) & (j <= ny + margin)
        white = np.where(on_board, ~dark, False).mean(axis=(1, 2))
        good = ok[row, :-1] & ok[row, 1:] & ok[row + 1, :-1] & ok[row + 1, 1:]
        out[row] = np.where(good, white, 0.5)
    return out


def board_points(corners: tuple[int, int], spacing: float) -> np.ndarray:
    """The inner corners of a chessboard, row by row (x fastest): (nx·ny, 3) on the plane Z = 0.
    NOT IN PAPER."""
    nx, ny = corners
    i, j = np.meshgrid(np.arange(nx), np.arange(ny))
    return np.column_stack([i.ravel() * spacing, j.ravel() * spacing, np.zeros(i.size)])


def render_circles(unproject, R, t, centres, radius: float, image_size, supersample: int = 16,
                   valid=None, exact_subsamples: bool = False):
    """Area fraction of each pixel covered by circles of ``radius`` at ``centres`` (N, 2) on the
    target plane Z = 0, seen through a camera given by its back-projection.

    unproject : pixels (M, 2) → unit rays (M, 3) (e.g. the exact inverse of p23);
    valid : optional pixels (M, 2) → bool (inside the field of view). Returns (H, W) in [0, 1].

    Paper: Section 5.3 (synthetic images of white circles). Deviations from the paper: NOT IN
    PAPER — the rendering method. The corners of every pixel are back-projected exactly onto
    the plane. A pixel whose four corners lie inside one circle is fully covered (the circle is
    convex); one farther than its own size from every circle is empty; the others (the edge
    pixels) are split into ``supersample``² sub-pixels placed on the plane by bilinear
    interpolation between the corners, each covered in proportion to where the (locally
    straight) circle edge crosses it. ``exact_subsamples=True`` instead back-projects every
    sub-pixel centre exactly and counts it in or out (slow; the reference the fast form is
    checked against in tests/test_synthetic_images.py and in ``compare/fig6.py``'s
    rendering-error figures).
    """
    from scipy.spatial import cKDTree
    W, H = image_size
    centres = np.asarray(centres, float)
    tree = cKDTree(centres)
    cu, cv = np.meshgrid(np.arange(W + 1) - 0.5, np.arange(H + 1) - 0.5)
    cuv = np.stack([cu.ravel(), cv.ravel()], -1)
    okc = np.ones(len(cuv), bool) if valid is None else np.asarray(valid(cuv), bool)
    Pc = np.full((len(cuv), 2), np.nan)
    Pk, okk = _plane_points(unproject, R, t, cuv[okc])
    Pk[~okk] = np.nan
    Pc[okc] = Pk
    Pc = Pc.reshape(H + 1, W + 1, 2)
    # corners of each pixel: a (top-left), b (top-right), c (bottom-left), d (bottom-right)
    a, b, c, d = Pc[:-1, :-1], Pc[:-1, 1:], Pc[1:, :-1], Pc[1:, 1:]
    corners = np.stack([a, b, c, d], 2).reshape(-1, 4, 2)
    ok = np.all(np.isfinite(corners), axis=(1, 2))
    frac = np.zeros(H * W)
    idx = np.flatnonzero(ok)
    q = corners[idx]
    mid = q.mean(axis=1)
    size = np.linalg.norm(q - mid[:, None], axis=2).max(axis=1)
    dist, near = tree.query(mid)
    cd = np.linalg.norm(q - centres[near][:, None], axis=2)
    full = np.all(cd <= radius, axis=1)
    edge = ~full & (dist <= radius + size)
    frac[idx[full]] = 1.0
    e = np.flatnonzero(edge)
    # pixels whose footprint is not small against the circle (e.g. straddling the plane's
    # horizon) are not bilinear inside: their sub-pixels are back-projected exactly
    exact_px = size > 0.25 * radius
    if len(e):
        s = supersample
        off = (np.arange(s) + 0.5) / s
        al, be = [x.ravel() for x in np.meshgrid(off, off)]          # sub-pixel (α along u, β along v)
        groups = [e] if exact_subsamples else [e[~exact_px[e]], e[exact_px[e]]]
        chunks = [(g[lo:lo + 2000], exact_subsamples or k == 1)
                  for k, g in enumerate(groups) for lo in range(0, len(g), 2000)]
        for sel, exact in chunks:
            if exact:
                # every sub-sample back-projected exactly and counted in or out (slow reference)
                pix = idx[sel]
                uv = np.stack([pix % W - 0.5, pix // W - 0.5], -1)
                sub = (uv[:, None, :] + np.stack([al, be], -1)[None]).reshape(-1, 2)
                Ps, oks = _plane_points(unproject, R, t, sub)
                Ps = np.where(oks[:, None], Ps, np.inf).reshape(len(sel), -1, 2)
                ds = np.linalg.norm(Ps - centres[near[sel]][:, None], axis=2)
                frac[idx[sel]] = (ds <= radius).mean(axis=1)
                continue
            qa, qb, qc, qd = (q[sel, k][:, None, :] for k in range(4))
            A, B = al[None, :, None], be[None, :, None]
            Ps = (1 - A) * (1 - B) * qa + A * (1 - B) * qb + (1 - A) * B * qc + A * B * qd
            # a pixel's footprint is far smaller than the gap between circles: test its nearest one
            rel = Ps - centres[near[sel]][:, None]
            ds = np.linalg.norm(rel, axis=2)
            # each sub-pixel (side 1/s) is covered by the straight edge through it: signed distance
            # ds − radius against the half-width of the sub-pixel along the distance gradient
            # (the bilinear map's derivatives dP/dα, dP/dβ give it); exact for an edge parallel to
            # a pixel side, a linear ramp otherwise
            n = rel / np.maximum(ds, 1e-300)[..., None]
            dPa = (1 - B) * (qb - qa) + B * (qd - qc)
            dPb = (1 - A) * (qc - qa) + A * (qd - qb)
            half = 0.5 / s * (np.abs(np.sum(n * dPa, 2)) + np.abs(np.sum(n * dPb, 2)))
            cover = np.clip(0.5 - (ds - radius) / np.maximum(2 * half, 1e-300), 0.0, 1.0)
            frac[idx[sel]] = cover.mean(axis=1)
    return frac.reshape(H, W)


def image_from_fraction(frac, rng=None, noise_std: float = 0.0, blur_sigma: float = 1.0,
                        fg: float = 180.0, bg: float = 5.0):
    """Gray levels as in Section 5.3: circles 180, background 5, Gaussian blur σ = 1 px,
    quantisation to 256 levels, then additive Gaussian noise (quantised again, clipped).
    ``add_noise(ideal_image(…), …)``.

    Paper: Section 5.3. Deviations from the paper: the order blur → quantise → noise →
    quantise is kbref's reading; the paper lists blur and quantisation, then noise.
    """
    return add_noise(ideal_image(frac, blur_sigma, fg, bg), rng, noise_std)


def ideal_image(frac, blur_sigma: float = 1.0, fg: float = 180.0, bg: float = 5.0):
    """The noise-free image of ``image_from_fraction``: gray levels, blur, quantisation → uint8.
    Paper: Section 5.3 (as ``image_from_fraction``)."""
    from scipy.ndimage import gaussian_filter
    img = bg + (fg - bg) * np.asarray(frac, float)
    if blur_sigma:
        img = gaussian_filter(img, blur_sigma, mode="nearest")
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def add_noise(img, rng=None, noise_std: float = 0.0):
    """The noise of ``image_from_fraction``: additive Gaussian, quantised again and clipped → uint8.
    Paper: Section 5.3 (as ``image_from_fraction``)."""
    if not noise_std:
        return np.asarray(img, np.uint8)
    rng = rng or np.random.default_rng(0)
    return np.clip(np.round(img + rng.normal(0, noise_std, img.shape)), 0, 255).astype(np.uint8)


def detect_centroids(img, threshold: float, min_area: int = 4, background: float = 0.0,
                     drop_border: bool = False):
    """Control points as in Section 5.3: a fixed threshold, then the gray-level-weighted centre
    of mass of each connected region. img (H, W) → (K, 2) pixels (u, v), areas (K,).

    Paper: Section 5.3 ("thresholding them using a fixed threshold. Then, the centroid of each
    control point was measured by computing the gray-level-weighted center-of-mass").
    Deviations from the paper: ``background`` is subtracted from the weights (0: the paper's
    plain gray levels); 8-connectivity; regions smaller than ``min_area`` pixels are dropped,
    and with ``drop_border`` also regions touching the image border (a cut circle) — NOT IN PAPER.
    """
    from scipy import ndimage
    img = np.asarray(img, float)
    labels, n = ndimage.label(img > threshold, structure=np.ones((3, 3)))
    if n == 0:
        return np.zeros((0, 2)), np.zeros(0, int)
    idx = np.arange(1, n + 1)
    # areas and weighted centres of mass of the labelled regions, over the labelled pixels only
    at = np.flatnonzero(labels)
    lab = labels.ravel()[at]
    w = np.maximum(img.ravel()[at] - background, 0)
    rows, cols = np.divmod(at, img.shape[1])
    areas = np.bincount(lab, minlength=n + 1)[1:]
    sw = np.bincount(lab, w, minlength=n + 1)[1:]
    com = np.stack([np.bincount(lab, w * rows, minlength=n + 1)[1:] / sw,
                    np.bincount(lab, w * cols, minlength=n + 1)[1:] / sw], -1)
    keep = areas >= min_area
    if drop_border:
        edge = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
        keep &= ~np.isin(idx, edge)
    return com[keep][:, ::-1].copy(), areas[keep]


def mark_points(visible_idx, grid_shape):
    """The four circles an operator marks in a view (as with the authors' toolbox, where the user
    indicates the grid): among the visible circles, the ones extreme in i + j, i − j, −i + j and
    −i − j of the (column i, row j) grid index, each distinct from those already chosen (else the
    one farthest from them). visible_idx : indices into the row-major grid → 4 indices.

    NOT IN PAPER (the paper does not say how control points were identified).
    """
    nx = grid_shape[0]
    vi = np.asarray(visible_idx)
    ij = np.column_stack([vi % nx, vi // nx]).astype(float)
    picks = []
    for a, b in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
        s = a * ij[:, 0] + b * ij[:, 1]
        order = np.argsort(-s, kind="stable")
        k = next((o for o in order if vi[o] not in picks), None)
        if k is None:
            break
        if picks and s[k] < s[order[0]]:
            chosen = np.array([ij[list(vi).index(q)] for q in picks])
            far = np.linalg.norm(ij[:, None] - chosen[None], axis=2).min(axis=1)
            far[np.isin(vi, picks)] = -1
            k = int(np.argmax(far))
        picks.append(int(vi[k]))
    return picks


def match_to_grid(det, predicted, gate: float = 0.3):
    """Assign detections (K, 2) to predicted grid positions (M, 2): mutual nearest neighbours,
    accepted when the distance is below ``gate`` times the distance from the prediction to its
    nearest other prediction (the local grid spacing in pixels). Returns (det_index, grid_index)
    arrays. NOT IN PAPER.
    """
    from scipy.spatial import cKDTree
    det = np.asarray(det, float)
    ok = np.all(np.isfinite(predicted), axis=1)
    gi = np.flatnonzero(ok)
    if len(det) == 0 or len(gi) < 2:
        return np.zeros(0, int), np.zeros(0, int)
    pt = cKDTree(predicted[gi])
    spacing = pt.query(predicted[gi], k=2)[0][:, 1]
    d1, g1 = pt.query(det)                    # nearest prediction of each detection
    d2, k1 = cKDTree(det).query(predicted[gi])  # nearest detection of each prediction
    di = np.arange(len(det))
    mutual = k1[g1] == di
    accept = mutual & (d1 < gate * spacing[g1])
    return di[accept], gi[g1[accept]]


def identify_circles(det, X, marks, clicks, p_nominal, theta_max: float, passes: int = 2, gate: float = 0.3):
    """Which target circle each detection is, as a detector that knows the target's layout, the
    nominal lens and four operator-marked circles would decide.

    det : (K, 2) detected centroids; X : (M, 3) target circle centres; marks : 4 indices into X;
    clicks : (4, 2) the operator's pixels for them. Each click is snapped to the nearest
    detection; the pose from those four (Steps 2–3 under the nominal camera ``p_nominal``)
    predicts every circle; detections are matched to predictions (``match_to_grid``), the pose
    is re-estimated from all matches and the matching repeated (``passes`` times).
    Returns (det_index, circle_index).

    NOT IN PAPER: the paper does not describe how its control points were identified. The truth
    enters only through the clicks (a human's marks, a few pixels off).
    """
    from . import initialization
    from .observations import View
    det = np.asarray(det, float)
    if len(det) < 4:
        return np.zeros(0, int), np.zeros(0, int)
    snap = np.argmin(np.linalg.norm(det[None] - np.asarray(clicks, float)[:, None], axis=2), axis=1)
    if len(set(snap.tolist())) < 4:
        return np.zeros(0, int), np.zeros(0, int)
    di, gi = snap, np.asarray(marks)
    for _ in range(passes):
        w, t = initialization.initial_pose(View("identify", X[gi], det[di]), p_nominal, theta_max, refine=False)
        Xc = X @ geometry.rotation_matrix(w).T + t
        pred = compute.project(Xc, p_nominal)
        pred[forward.directions(Xc)[0] >= theta_max] = np.nan
        di2, gi2 = match_to_grid(det, pred, gate)
        if len(di2) < 4:
            break
        di, gi = di2, gi2
    return di, gi
