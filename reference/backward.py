"""The backward model Φ = P_c⁻¹(m) of Eqs. (13)–(16), exact inverse, and its error.

Paper: Section 2.3. P_c⁻¹ = F⁻¹ ∘ D⁻¹ ∘ A⁻¹. A⁻¹ and F⁻¹ are direct; D⁻¹ (remove the
asymmetric shift s from x_d) is approximated by a first-order Taylor expansion (Eq. 16).

A remark that shapes the code: Eq. (16) is exactly one Newton step, started at x = x_d, for
the equation G(x) = x + S(F⁻¹(x)) − x_d = 0, whose Jacobian is
I + (∂S/∂Φ)(∂F/∂Φ)⁻¹ — the matrix of Eq. (15). kbref's exact inverse (NOT IN PAPER) simply
continues the same Newton iteration to convergence, so both share one implementation.
"""
from __future__ import annotations

import numpy as np

from . import params as P
from . import radial
from .errors import DomainError
from .forward import affine_inverse, as_params, project_directions, shift, shift_partials, unit_vectors


def F_inverse(x, k, theta_max: float, method: str = "newton", check: bool = True):
    """Φ = F⁻¹(x): (θ, φ) from ideal sensor-plane coordinates x = r(θ)(cos φ, sin φ).

    x : (..., 2) → theta, phi : (...) arrays; φ ∈ (−π, π], φ = 0 at x = 0.

    Paper: Eq. (7) inverted, Section 2.1: r = |x|, φ = atan2(y, x), θ = the root of r(θ) = r
    in [0, θmax]. ``method="roots"`` is the paper's polynomial root finder,
    ``method="newton"`` (default) the safeguarded Newton iteration of ``radial.theta_of_r``.

    Deviations from the paper: φ is returned in (−π, π] (the authors' toolbox uses [0, 2π)).
    """
    x = np.asarray(x, dtype=float)
    r = np.hypot(x[..., 0], x[..., 1])
    phi = np.arctan2(x[..., 1], x[..., 0])
    if method == "roots":
        theta = radial.theta_of_r_roots(r, k, theta_max)
    elif method == "newton":
        theta = radial.theta_of_r(r, k, theta_max, check=check)
    else:
        raise ValueError(f"unknown method {method!r}")
    return theta, phi


def taylor_matrix(theta, phi, p):
    """dS_dx = (∂S/∂Φ)(∂F/∂Φ)⁻¹ at Φ, the matrix of Eq. (15) less the identity: (...) → (..., 2, 2).

    Paper: Eq. (15). With ∂F/∂Φ = [r' u_r, r u_φ] (columns ∂/∂θ, ∂/∂φ), (∂F/∂Φ)⁻¹ has rows
    u_rᵀ/r' and u_φᵀ/r, so dS_dx = (∂S/∂θ) u_rᵀ / r' + (∂S/∂φ / θ)(θ/r) u_φᵀ — the derivative of
    the shift S ∘ F⁻¹ with respect to the ideal point x.

    Deviations from the paper: written in the quotient form above so that it is finite at
    θ = 0, where ∂F/∂Φ itself is singular.
    """
    p = as_params(p)
    ur, uphi = unit_vectors(phi)
    dS_dtheta, dS_dphi_over_theta = shift_partials(theta, phi, p)
    d1 = radial.dr_dtheta(theta, p.k)[..., None, None]
    rt = radial.r_over_theta(theta, p.k)[..., None, None]
    return (dS_dtheta[..., :, None] * ur[..., None, :] / d1
            + dS_dphi_over_theta[..., :, None] * uphi[..., None, :] / rt)


def _newton_step(x, x_d, p, theta_max):
    """One step of Newton for G(x) = x + S(F⁻¹(x)) − x_d: returns the new x and |step|."""
    theta, phi = F_inverse(x, p.k, theta_max, check=False)
    G = x + shift(theta, phi, p) - x_d
    A = np.eye(2) + taylor_matrix(theta, phi, p)
    step = np.linalg.solve(A, G[..., None])[..., 0]
    return x - step, np.hypot(step[..., 0], step[..., 1])


def D_inverse_taylor(x_d, p, theta_max: float):
    """x ≈ D⁻¹(x_d) by the first-order Taylor expansion of the shift.

    x_d : (..., 2) → x : (..., 2).

    Paper: Eqs. (15)–(16):
      D⁻¹(x_d) ≈ x_d − (I + (∂S/∂Φ ∘ F⁻¹)(x_d) ((∂F/∂Φ ∘ F⁻¹)(x_d))⁻¹)⁻¹ (S ∘ F⁻¹)(x_d).

    Deviations from the paper: None (it is one Newton step from x = x_d, see module doc).
    """
    p = as_params(p)
    x_d = np.asarray(x_d, dtype=float)
    x, _ = _newton_step(x_d, x_d, p, theta_max)
    return x


def D_inverse_exact(x_d, p, theta_max: float, tol: float = 1e-15, max_iter: int = 50):
    """x = D⁻¹(x_d) to machine precision: Newton's method continued from Eq. (16).

    x_d : (..., 2) → x : (..., 2).

    Paper: Section 2.3 (D⁻¹, which the paper approximates by Eq. 16).

    Deviations from the paper: NOT IN PAPER — the iteration of Eq. (16) is repeated until the
    step is below ``tol`` (relative to |x_d|, absolute near 0), so that the result reprojects
    to within 1e-10 px (tests/test_backward.py). Raises DomainError if it does not converge.
    """
    p = as_params(p)
    x_d = np.asarray(x_d, dtype=float)
    x = x_d.copy()
    scale = np.maximum(np.hypot(x_d[..., 0], x_d[..., 1]), 1e-300)
    for _ in range(max_iter):
        x, step = _newton_step(x, x_d, p, theta_max)
        if np.all(step <= tol * np.maximum(scale, 1.0)):
            # one more step after convergence costs little and removes the last rounding
            x, _ = _newton_step(x, x_d, p, theta_max)
            return x
    raise DomainError("exact backward model did not converge: the distorted mapping may not be "
                      "invertible at these pixels (asymmetric terms too large?)")


#: A pixel is inside the field of view when its undistorted radius |x| = |D⁻¹(A⁻¹(m))| is at most
#: r(θmax)·(1 − FIELD_EDGE_REL). Why a margin at all: the pixel of a ray at exactly θmax comes back
#: to r(θmax) only up to rounding, and rounding must not decide whether the boundary itself is
#: in; 1e-9 is far below a pixel (1e-6 px on a 1000-px radius). The one answer to "is this pixel
#: inside r(θmax)?" — every caller asks ``pixels_in_field`` or ``inside_field``.
FIELD_EDGE_REL = 1e-9


def undistort(m, p, theta_max: float, exact: bool = False):
    """x = D⁻¹(A⁻¹(m)), the ideal sensor-plane points of pixels: m (..., 2) → x (..., 2).

    Paper: Section 2.3 (A⁻¹ of Eq. 11, D⁻¹ by Eq. 16). Deviations from the paper: ``exact=True``
    uses ``D_inverse_exact`` (NOT IN PAPER).
    """
    p = as_params(p)
    x_d = affine_inverse(m, p)
    if not p.has_asymmetric:
        return x_d
    return D_inverse_exact(x_d, p, theta_max) if exact else D_inverse_taylor(x_d, p, theta_max)


def inside_field(x, k, theta_max: float):
    """Which ideal points x (..., 2) lie inside r(θmax) (``FIELD_EDGE_REL``): (...) bool.

    NOT IN PAPER (the paper does not define the boundary of the field of view in the image).
    """
    x = np.asarray(x, float)
    return np.hypot(x[..., 0], x[..., 1]) <= radial.r_of_theta(theta_max, k) * (1 - FIELD_EDGE_REL)


def pixels_in_field(m, p, theta_max: float, exact: bool = False):
    """Which pixels m (..., 2) see rays with θ ≤ θmax: ``inside_field`` of their ``undistort``.

    NOT IN PAPER. The shift is removed by the paper's Eq. (16) unless ``exact``: Eq. (16) is
    defined at every pixel, where the exact inverse may not converge far outside the field
    (it raises there), and the two differ by less than 1e-5 of r(θmax) on real lenses.
    """
    p = as_params(p)
    return inside_field(undistort(m, p, theta_max, exact), p.k, theta_max)


def backproject(m, p, theta_max: float, exact: bool = False, method: str = "newton"):
    """Φ = P_c⁻¹(m): ray directions (θ, φ) of pixels.

    m : (..., 2) pixels → theta, phi : (...) radians.

    Paper: Eq. (13), computed as F⁻¹ ∘ D⁻¹ ∘ A⁻¹ (Section 2.3), D⁻¹ by Eq. (16) or, with
    ``exact=True``, by ``D_inverse_exact``.

    Deviations from the paper: ``exact=True`` is NOT IN PAPER. Pixels whose ideal radius
    exceeds r(θmax) (outside the image of the field of view) raise DomainError, as does a
    model whose r(θ) is not monotonic on [0, θmax].

    This is the numpy reference; ``compute.backproject`` runs it or the compiled engine.
    """
    p = as_params(p)
    radial.check_monotonic(p.k, theta_max)
    return F_inverse(undistort(m, p, theta_max, exact), p.k, theta_max, method=method)


def ray(theta, phi):
    """Unit ray (cos φ sin θ, sin φ sin θ, cos θ) of a direction Φ: (...) → (..., 3).

    Paper: Step 2 of Section 4.1 writes (sin φ sin θ, cos φ sin θ, cos θ); that swaps x and y
    relative to Eq. (7) and would mirror every ray about x = y (docs/errata.md, E1).
    Deviations from the paper: kbref follows Eq. (7), as the authors' toolbox does.
    """
    st = np.sin(theta)
    return np.stack([np.cos(phi) * st, np.sin(phi) * st, np.cos(theta)], -1)


def pixel_grid(image_size):
    """Every pixel centre (u, v) of a W×H image, pixel (0, 0) at the top-left centre: (H·W, 2).

    NOT IN PAPER (the pixel convention is kbref's, docs/conventions.md)."""
    W, H = int(image_size[0]), int(image_size[1])
    u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    return np.stack([u.ravel(), v.ravel()], -1)


def image_grid(image_size, nx: int, ny: int | None = None):
    """An nx × ny grid (ny = nx unless given) of pixel centres from corner to corner of a W×H
    image, row by row: (ny·nx, 2). NOT IN PAPER (the pixel convention is kbref's)."""
    W, H = image_size
    u, v = np.meshgrid(np.linspace(0, W - 1, nx), np.linspace(0, H - 1, nx if ny is None else ny))
    return np.column_stack([u.ravel(), v.ravel()])


def grid_rays(image_size, p, theta_max: float, nx: int, ny: int | None = None, backproject_fn=None):
    """The pixels of ``image_grid`` inside the field up to θmax (``pixels_in_field``) and their
    rays by the exact inverse: (uv (M, 2), X (M, 3) unit rays); ``backproject_fn`` computes the
    inverse (default ``backproject``, the reference; the callers pass ``compute.backproject``). NOT IN PAPER."""
    p = as_params(p)
    uv = image_grid(image_size, nx, ny)
    uv = uv[pixels_in_field(uv, p, theta_max)]
    return uv, ray(*(backproject_fn or backproject)(uv, p, theta_max, exact=True))


def backward_model_error(p, theta_max: float, image_size, exact: bool = False, chunk: int = 200_000,
                         hull_points=None, step: int = 1):
    """Reprojection error of the backward model over every pixel of an image.

    Returns a dict with ``max_px`` (the paper's "maximum displacement"), ``rms_px``,
    ``n_pixels`` (pixels inside the field of view that were tested) and ``argmax`` (u, v). With
    ``hull_points`` (M, 2), the control points' pixels, also ``hull``: the same over the pixels
    inside their convex hull (where the data constrain the model; NOT IN PAPER). ``step`` tests
    every step-th pixel in u and v and the last row and column (1: every pixel, the paper's protocol).

    Paper: Sections 5.1 and 5.2: "back-projecting each pixel and then reprojecting the rays.
    The maximum displacement in the reprojection was …". For circular-image fisheyes the
    paper uses the pixels "within the circular images".

    Deviations from the paper: a pixel counts as inside the field of view by ``inside_field``
    of its undistorted point under the inverse being tested (NOT IN PAPER, which does not
    define the boundary), and for Eq. (16) also of its distorted point x_d = A⁻¹(m): Eq. (16)
    evaluates S and its derivatives at F⁻¹(x_d), which is undefined beyond r(θmax) (NOT IN PAPER;
    ``n_boundary`` counts the pixels this leaves out: on Cosmicar 4 of 437,868, which alone made
    the maximum 2.3e-3 px, the rest 7.3e-6 px).
    """
    p = as_params(p)
    radial.check_monotonic(p.k, theta_max)
    grid = pixel_grid(image_size)
    if step > 1:                          # every step-th pixel, and the last row and column (the corners)
        W, H = int(image_size[0]), int(image_size[1])
        grid = grid[((grid[:, 0] % step == 0) | (grid[:, 0] == W - 1)) & ((grid[:, 1] % step == 0) | (grid[:, 1] == H - 1))]
    errs, kept, boundary = [], [], 0
    for a in range(0, len(grid), chunk):
        m = grid[a:a + chunk]
        x = undistort(m, p, theta_max, exact)
        inside = inside_field(x, p.k, theta_max)
        if not exact:                        # Eq. (16) needs F⁻¹(x_d): the distorted point inside r(θmax) too
            in_d = inside_field(affine_inverse(m, p), p.k, theta_max)
            boundary += int(np.sum(inside & ~in_d))
            inside &= in_d
        th, ph = F_inverse(x[inside], p.k, theta_max)
        back = project_directions(th, ph, p)
        errs.append(np.hypot(*(back - m[inside]).T))
        kept.append(m[inside])
    errs, pts = np.concatenate(errs), np.concatenate(kept)
    out = _error_summary(errs, pts)
    out["n_boundary"] = boundary
    if hull_points is not None:
        from scipy.spatial import Delaunay
        inside = Delaunay(np.asarray(hull_points, float)).find_simplex(pts) >= 0
        out["hull"] = _error_summary(errs[inside], pts[inside])
    return out


def _error_summary(errs, pts) -> dict:
    i = int(np.argmax(errs)) if len(errs) else -1
    return {
        "max_px": float(errs.max()) if len(errs) else float("nan"),
        "rms_px": float(np.sqrt(np.mean(errs ** 2))) if len(errs) else float("nan"),
        "n_pixels": int(len(pts)),
        "argmax": [float(pts[i, 0]), float(pts[i, 1])] if i >= 0 else None,
    }
