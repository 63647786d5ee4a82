"""Every unit, layout and convention change between kbref and its peers, in one place.

kbref (paper) conventions: docs/conventions.md. Pixel (0, 0) is the centre of the top-left
pixel (as in OpenCV and mrcal). The authors' MATLAB toolbox puts that centre at (1, 1).

Peers covered here:
- the authors' toolbox (Kannala's "Camera Calibration Toolbox for Generic Lenses"): its
  parameter vector order and letters (fixtures/golden/kannala_toolbox/README.md);
- OpenCV ``cv::fisheye`` (KB4): θ_d = θ(1 + k1θ² + k2θ⁴ + k3θ⁶ + k4θ⁸), u = fx·x' + cx, …
- OpenCV's standard model and mrcal's LENSMODEL_OPENCV4: δ8 (``kbref.delta8``) as (K, D);
- mrcal's core intrinsics (fx, fy, cx, cy) of a kbref camera, which seed its models;
- COLMAP's pixel origin.
"""
from __future__ import annotations

import numpy as np

from kbref import params as P
from kbref.errors import InputError

# ---------------------------------------------------------------------------------------
# The authors' toolbox
# ---------------------------------------------------------------------------------------
#: Pixel-origin offset: toolbox pixel = kbref pixel + TOOLBOX_PIXEL_OFFSET.
TOOLBOX_PIXEL_OFFSET = 1.0

# toolbox p(1..23) letters → paper names. The toolbox's (i, l) describe the TANGENTIAL term
# (paper m, j) and its (j, m) the RADIAL term (paper l, i): see the golden README.
TOOLBOX_ORDER = ("k1", "k2", "mu", "mv", "u0", "v0", "k3", "k4", "k5",
                 "m1", "m2", "m3",            # toolbox i1..i3: θ-polynomial of Δt
                 "l1", "l2", "l3",            # toolbox j1..j3: θ-polynomial of Δr
                 "j1", "j2", "j3", "j4",      # toolbox l1..l4: Fourier factor of Δt
                 "i1", "i2", "i3", "i4")      # toolbox m1..m4: Fourier factor of Δr


def params_from_toolbox(p_tb) -> P.Params:
    """A toolbox parameter vector (length 6, 9 or 23; toolbox pixel origin) → kbref Params."""
    p_tb = np.asarray(p_tb, dtype=float).ravel()
    if p_tb.size not in (6, 9, 23):
        raise InputError(f"toolbox parameter vector has {p_tb.size} entries, expected 6, 9 or 23")
    d = {name: float(v) for name, v in zip(TOOLBOX_ORDER, p_tb)}
    d["u0"] -= TOOLBOX_PIXEL_OFFSET
    d["v0"] -= TOOLBOX_PIXEL_OFFSET
    return P.Params.from_named(**d)


def params_to_toolbox(p: P.Params, length: int = 23) -> np.ndarray:
    """kbref Params → toolbox vector of ``length`` (6, 9 or 23; toolbox pixel origin)."""
    d = p.to_dict()
    d["u0"] += TOOLBOX_PIXEL_OFFSET
    d["v0"] += TOOLBOX_PIXEL_OFFSET
    v = np.array([d[n] for n in TOOLBOX_ORDER[:length]])
    dropped = [n for n in TOOLBOX_ORDER[length:] if d[n] != 0]
    if dropped:
        raise InputError(f"toolbox vector of length {length} cannot hold non-zero {dropped}")
    return v


def pixels_from_toolbox(m_tb):
    return np.asarray(m_tb, dtype=float) - TOOLBOX_PIXEL_OFFSET


def pixels_to_toolbox(m):
    return np.asarray(m, dtype=float) + TOOLBOX_PIXEL_OFFSET


# ---------------------------------------------------------------------------------------
# OpenCV cv::fisheye (KB4)
# ---------------------------------------------------------------------------------------
#: What cannot be converted to cv::fisheye, stated once.
OPENCV_FISHEYE_LIMITS = (
    "asymmetric terms (l, i, m, j) have no counterpart: only p6/p9 convert",
    "rays at or beyond 90° (Z <= 0): OpenCV computes θ = atan(r) from x = X/Z, y = Y/Z, "
    "so it cannot represent them (Z < 0 folds to θ < 90°, Z = 0 divides by zero)",
    "OpenCV's skew α is fixed to 0 (the paper's model has no skew)",
)


def p9_to_opencv_fisheye(p: P.Params):
    """p6/p9 → OpenCV fisheye (K 3×3, D (4,)) through the one KB4 mapping (``params.to_kb4``),
    zero skew. Raises InputError for asymmetric terms."""
    if p.has_asymmetric:
        raise InputError("cv::fisheye has no asymmetric distortion: only p6/p9 models convert "
                         "(" + OPENCV_FISHEYE_LIMITS[0] + ")")
    c = P.to_kb4(p)
    K = np.array([[c["fx"], 0.0, c["cx"]], [0.0, c["fy"], c["cy"]], [0.0, 0.0, 1.0]])
    return K, np.array([c["k1"], c["k2"], c["k3"], c["k4"]])


def opencv_fisheye_to_p9(K, D) -> P.Params:
    """OpenCV fisheye (K, D) → p9 with the gauge k1 = 1 (so mu = fx, mv = fy), through
    ``params.from_kb4``. Raises InputError for a non-zero skew (K[0, 1]), which the paper's
    model lacks."""
    K = np.asarray(K, float)
    D = np.asarray(D, float).ravel()
    if D.size != 4:
        raise InputError(f"OpenCV fisheye D has {D.size} entries, expected 4")
    if abs(K[0, 1]) > 1e-12 * abs(K[0, 0]):
        raise InputError(f"OpenCV fisheye K has skew K[0,1] = {K[0, 1]}; the paper's model has none")
    return P.from_kb4({"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2],
                       **{f"k{n + 1}": D[n] for n in range(4)}}, where="OpenCV fisheye K, D")


# ---------------------------------------------------------------------------------------
# OpenCV's standard model and mrcal's OPENCV4: δ8
# ---------------------------------------------------------------------------------------
def delta8_to_opencv(v):
    """δ8 (fx, fy, cx, cy, k1, k2, p1, p2) → OpenCV's standard (K 3×3, D (4,) = k1, k2, p1, p2).
    The same function (reference/delta8.py); mrcal's LENSMODEL_OPENCV4 takes ``v`` as it is."""
    fx, fy, cx, cy, k1, k2, p1, p2 = np.asarray(v, float)
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]), np.array([k1, k2, p1, p2])


def opencv_to_delta8(K, D) -> np.ndarray:
    """OpenCV's standard (K, D with at least k1, k2, p1, p2, the rest zero) → δ8's vector."""
    K = np.asarray(K, float)
    D = np.asarray(D, float).ravel()
    if np.any(D[4:] != 0):
        raise InputError(f"OpenCV distortion has non-zero terms beyond k1, k2, p1, p2: {D[4:].tolist()}")
    return np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2], *D[:4]])


# ---------------------------------------------------------------------------------------
# mrcal
# ---------------------------------------------------------------------------------------
def mrcal_core(p: P.Params) -> np.ndarray:
    """mrcal's core intrinsics (fx, fy, cx, cy) matching a kbref camera near the axis:
    f = mu·k1 (r ≈ k1θ for small θ), the principal point as it is (both put pixel (0, 0) at the
    centre of the top-left pixel)."""
    return np.array([p.mu * p.k[0], p.mv * p.k[0], p.u0, p.v0])


# ---------------------------------------------------------------------------------------
# Pixel grids: scaled images and COLMAP's origin
# ---------------------------------------------------------------------------------------
#: COLMAP puts (0, 0) at the top-left corner of the top-left pixel; kbref at its centre.
COLMAP_PIXEL_OFFSET = 0.5


def scale_image(p: P.Params, factor: float, shift=(0.0, 0.0)) -> P.Params:
    """The same camera for an image resampled by ``factor`` (pixel centres at integers, so
    x′ = (x + ½)·factor − ½), then shifted by ``shift`` pixels (e.g. padding rows)."""
    d = p.to_dict()
    d["mu"] *= factor
    d["mv"] *= factor
    d["u0"] = (d["u0"] + 0.5) * factor - 0.5 + shift[0]
    d["v0"] = (d["v0"] + 0.5) * factor - 0.5 + shift[1]
    return P.Params.from_dict(d)
