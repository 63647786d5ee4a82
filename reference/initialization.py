"""Steps 1–3 of the calibration algorithm (Section 4.1): initial internal and external parameters.

Paper: Section 4.1, Steps 1–3. Units: kbref measures r(θ) in units of the nominal focal
length, so the initial k comes from the nominal projection with f = 1 and mu = mv start at
the nominal focal length in pixels (for a circular image: from its ellipse). NOT IN PAPER:
this choice of unit, which the paper leaves to "the reported values of the pixel dimensions".
"""
from __future__ import annotations

import numpy as np

from . import backward, fits, forward, geometry, params as P, radial
from .errors import DegenerateError
from .observations import Observations, View


def initial_internal(obs: Observations) -> tuple[P.Params, float]:
    """Step 1: p6 = (k1, k2, mu, mv, u0, v0) and θmax from the nominal lens.

    Returns (Params with only p6 entries, θmax in radians).

    Paper: Section 4.1, Step 1. k1, k2 by fitting r = k1θ + k2θ³ to the nominal projection
    on [0, θmax] (``fits.initial_k``); r_max = k1θmax + k2θmax³. With a circular-image
    fisheye, the ellipse ((u − u0)/a)² + ((v − v0)/b)² = 1 of the image boundary gives
    mu = a/r_max, mv = b/r_max and (u0, v0); with a full-frame lens the principal point is
    the image centre and mu, mv follow from the nominal focal length in pixels.

    Deviations from the paper: the ellipse is an input (``nominal.image_circle``), not
    estimated from an image here; the image centre is ``forward.image_centre``.
    """
    nom = obs.nominal
    tmax = np.radians(nom.theta_max_deg)
    k = fits.initial_k(nom.projection, 1.0, tmax)
    if nom.image_circle:
        rmax = k[0] * tmax + k[1] * tmax ** 3
        c = nom.image_circle
        p = P.Params.from_named(k1=k[0], k2=k[1], mu=c["a"] / rmax, mv=c["b"] / rmax, u0=c["u0"], v0=c["v0"])
    else:
        f = nom.focal_length_px
        u0, v0 = forward.image_centre(obs.image_size)
        p = P.Params.from_named(k1=k[0], k2=k[1], mu=f, mv=f, u0=u0, v0=v0)
    # the cubic may stop increasing before θmax (e.g. nominal perspective): keep the valid part
    tmax_valid = min(tmax, radial.stationary_theta(p.k) * (1 - 1e-9))
    return p, tmax_valid


def sphere_points(p: P.Params, theta_max: float, m):
    """Step 2, items 1–2: back-project pixels onto the unit sphere with the current p6.

    m (N, 2) → x̃ (N, 3). Paper: Section 4.1, Step 2, items 1–2 (normalised coordinates,
    polar coordinates, θ from the cubic k2θ³ + k1θ − r = 0, then the sphere point).

    Deviations from the paper: (a) the sphere point is (cos φ sin θ, sin φ sin θ, cos θ),
    consistent with Eq. (7) (docs/errata.md E1); (b) NOT IN PAPER — a radius beyond
    r(θmax) (the initial model is rough) is clipped to r(θmax) instead of failing.
    """
    x = np.asarray(m, float)
    x_d = np.stack([(x[:, 0] - p.u0) / p.mu, (x[:, 1] - p.v0) / p.mv], -1)
    theta, phi = backward.F_inverse(x_d, p.k, theta_max, check=False)
    return backward.ray(theta, phi)


def plane_frame(X, where: str = "view"):
    """If the target points X (N, 3) are coplanar, return (T_R, T_t, xy) such that
    X = T_R @ (x, y, 0) + T_t; else None. NOT IN PAPER (the paper's target is the plane Z = 0;
    this also accepts any other plane)."""
    c = X.mean(axis=0)
    U, s, Vt = np.linalg.svd(X - c)
    if s[0] == 0:
        raise DegenerateError(f"{where}: all target points coincide")
    if s[2] > 1e-9 * s[0]:
        return None
    if np.allclose(X[:, 2], 0, atol=1e-12 * max(1.0, np.abs(X).max())):
        return np.eye(3), np.zeros(3), X[:, :2]
    Rp = Vt.T.copy()
    if np.linalg.det(Rp) < 0:
        Rp[:, 2] *= -1
    xy = (X - c) @ Rp
    return Rp, c, xy[:, :2]


def initial_pose(view: View, p: P.Params, theta_max: float, refine: bool = True):
    """Steps 2–3 for one view (``initial_poses``): (w (3,) rotation vector, t (3,)).
    Paper: Section 4.1, Steps 2–3."""
    return initial_poses([view], p, theta_max, refine)[0]


def initial_poses(views, p: P.Params, theta_max: float, refine: bool = True) -> list:
    """Steps 2–3 for every view: the homography on the sphere, then R_j, t_j.

    Returns [(w (3,) rotation vector, t (3,))], one per view.

    Paper: Section 4.1, Step 2 (items 3–4: the linear estimate with data normalisation, then
    refinement minimising Σ sin² α) and Step 3 (r1 = λh1, r2 = λh2, r3 = r1 × r2, t = λh3,
    nearest rotation by the SVD).

    Deviations from the paper: NOT IN PAPER — a non-planar target (e.g. Heikkilä's two
    orthogonal planes) is initialised by a DLT on the sphere (``geometry.dlt_sphere``) instead
    of a homography; the sign λ is chosen so that the target lies along the observed rays; the
    views' refinements run together (``geometry.refine_homographies``).
    ``refine=False`` stops after the linear estimate (item 3), for quick look-ups such as
    identifying control points (``synthetic.identify_circles``).
    """
    out, planar = [None] * len(views), []
    for j, view in enumerate(views):
        xs = sphere_points(p, theta_max, view.image_points)
        frame = plane_frame(view.object_points, f"view {view.id!r}")
        if frame is None:
            if len(view.object_points) < 6:
                raise DegenerateError(f"view {view.id!r}: a non-planar target needs at least 6 points")
            Pm = geometry.dlt_sphere(view.object_points, xs)
            R, t = geometry.pose_from_dlt(Pm, view.object_points, xs)
            out[j] = geometry.rotation_vector(R), t
            continue
        geometry.check_not_collinear(frame[2], f"view {view.id!r}")
        planar.append((j, frame, xs, geometry.homography_sphere_linear(frame[2], xs)))
    Hs = [H for *_, H in planar]
    if refine and planar:
        Hs = geometry.refine_homographies(Hs, [f[2] for _, f, _, _ in planar], [xs for _, _, xs, _ in planar])
    for (j, (Rp, tp, xy), xs, _), H in zip(planar, Hs):
        R, t = geometry.pose_from_homography(H, xy, xs)
        # compose with the plane frame: X_c = R (Rpᵀ (X − tp)) + t
        R_full = R @ Rp.T
        out[j] = geometry.rotation_vector(R_full), t - R_full @ tp
    return out
