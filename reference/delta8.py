"""Heikkilä's camera model δ8, the paper's baseline for conventional lenses (Section 5.1).

Paper: Section 5.1: "the skew-zero pinhole model accompanied with four distortion
parameters", citing Heikkilä [3]. Parameters (fx, fy, cx, cy, k1, k2, p1, p2):

  x = X/Z, y = Y/Z, r² = x² + y²
  x_d = x(1 + k1 r² + k2 r⁴) + 2 p1 x y + p2 (r² + 2x²)
  y_d = y(1 + k1 r² + k2 r⁴) + p1 (r² + 2y²) + 2 p2 x y
  u = fx x_d + cx,  v = fy y_d + cy

This is the function of OpenCV's standard model with (k1, k2, p1, p2) and of mrcal's
LENSMODEL_OPENCV4, which the parity tests check.
"""
from __future__ import annotations

import numpy as np

from .errors import DomainError
from .params import ParamSpec

#: δ8's parameter layout: the single source of its names, units and Jacobian column order
#: (the same ``ParamSpec`` table as the generic model's ``params.LAYOUT``).
LAYOUT: tuple[ParamSpec, ...] = (
    ParamSpec("fx", "f_x", "pinhole", "px", "focal length, horizontal"),
    ParamSpec("fy", "f_y", "pinhole", "px", "focal length, vertical"),
    ParamSpec("cx", "c_x", "pinhole", "px", "principal point, column"),
    ParamSpec("cy", "c_y", "pinhole", "px", "principal point, row"),
    ParamSpec("k1", "k_1", "radial", "1", "radial distortion, r² (Heikkilä's k1)"),
    ParamSpec("k2", "k_2", "radial", "1", "radial distortion, r⁴ (Heikkilä's k2)"),
    ParamSpec("p1", "p_1", "tangential", "1", "decentring distortion p1"),
    ParamSpec("p2", "p_2", "tangential", "1", "decentring distortion p2"),
)
NAMES: tuple[str, ...] = tuple(s.name for s in LAYOUT)
N_PARAMS = len(NAMES)


def initial_vector(focal_length_px: float, centre) -> np.ndarray:
    """δ8's start for Step 4: the nominal focal length, the given principal point, no distortion.

    NOT IN PAPER (Section 5.1 does not say how δ8 was initialised; Heikkilä's own method starts
    from a DLT). kbref's calibration passes Step 1's principal point.
    """
    return np.array([focal_length_px, focal_length_px, centre[0], centre[1], 0.0, 0.0, 0.0, 0.0])


def project(X, v, jacobians: bool = False):
    """δ8 projection of camera-frame points.

    X : (..., 3), v : (8,) → m : (..., 2); with ``jacobians`` also duv_dX (..., 2, 3) and
    duv_dp (..., 2, 8).

    Paper: Section 5.1 (model δ8 of Heikkilä [3]); formulas in the module docstring.
    Deviations from the paper: None. Points with Z ≤ 0 raise DomainError (a pinhole model).
    """
    X = np.asarray(X, float)
    fx, fy, cx, cy, k1, k2, p1, p2 = v
    Z = X[..., 2]
    if np.any(Z <= 0):
        raise DomainError("δ8 (a pinhole model) cannot project points with Z <= 0")
    x, y = X[..., 0] / Z, X[..., 1] / Z
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 * r2
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    m = np.stack([fx * xd + cx, fy * yd + cy], -1)
    if not jacobians:
        return m
    # ∂(xd, yd)/∂(x, y)
    drad = k1 + 2 * k2 * r2                        # ∂radial/∂(r²)
    dxd_dx = radial + 2 * x * x * drad + 2 * p1 * y + 6 * p2 * x
    dxd_dy = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y
    dyd_dx = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y
    dyd_dy = radial + 2 * y * y * drad + 6 * p1 * y + 2 * p2 * x
    # ∂(x, y)/∂X
    iz = 1 / Z
    zeros = np.zeros_like(Z)
    dx_dX = np.stack([iz, zeros, -x * iz], -1)
    dy_dX = np.stack([zeros, iz, -y * iz], -1)
    du_dX = fx * (dxd_dx[..., None] * dx_dX + dxd_dy[..., None] * dy_dX)
    dv_dX = fy * (dyd_dx[..., None] * dx_dX + dyd_dy[..., None] * dy_dX)
    duv_dX = np.stack([du_dX, dv_dX], -2)
    shape = Z.shape
    duv_dp = np.zeros(shape + (2, 8))
    duv_dp[..., 0, 0] = xd
    duv_dp[..., 1, 1] = yd
    duv_dp[..., 0, 2] = 1
    duv_dp[..., 1, 3] = 1
    duv_dp[..., 0, 4] = fx * x * r2
    duv_dp[..., 1, 4] = fy * y * r2
    duv_dp[..., 0, 5] = fx * x * r2 * r2
    duv_dp[..., 1, 5] = fy * y * r2 * r2
    duv_dp[..., 0, 6] = fx * 2 * x * y
    duv_dp[..., 1, 6] = fy * (r2 + 2 * y * y)
    duv_dp[..., 0, 7] = fx * (r2 + 2 * x * x)
    duv_dp[..., 1, 7] = fy * 2 * x * y
    return m, duv_dX, duv_dp
