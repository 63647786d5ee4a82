"""The classical projections of Section 2.1 and Mičušík's two-parameter models of Section 3.

All functions take θ in radians (any shape) and return r in the unit of ``f``.
"""
from __future__ import annotations

import numpy as np

from .errors import DomainError, InputError

PROJECTIONS = ("perspective", "stereographic", "equidistance", "equisolid", "orthogonal")

# Paper: Section 2.1, Eqs. (1)–(5).
_FORWARD = {
    "perspective": lambda t, f: f * np.tan(t),              # Eq. (1)
    "stereographic": lambda t, f: 2 * f * np.tan(t / 2),    # Eq. (2)
    "equidistance": lambda t, f: f * t,                     # Eq. (3)
    "equisolid": lambda t, f: 2 * f * np.sin(t / 2),        # Eq. (4)
    "orthogonal": lambda t, f: f * np.sin(t),               # Eq. (5)
}
_INVERSE = {
    "perspective": lambda r, f: np.arctan(r / f),
    "stereographic": lambda r, f: 2 * np.arctan(r / (2 * f)),
    "equidistance": lambda r, f: r / f,
    "equisolid": lambda r, f: 2 * np.arcsin(r / (2 * f)),
    "orthogonal": lambda r, f: np.arcsin(r / f),
}
# Largest θ for which each projection is defined and increasing.
THETA_LIMIT = {
    "perspective": np.pi / 2,
    "stereographic": np.pi,
    "equidistance": np.pi,
    "equisolid": np.pi,
    "orthogonal": np.pi / 2,
}


def _check_name(name: str) -> None:
    if name not in _FORWARD:
        raise InputError(f"unknown projection {name!r}, expected one of {list(PROJECTIONS)}")


def projection_r(name: str, theta, f: float):
    """r(θ) of a classical projection.

    theta : (...) array, radians → r : (...) array, unit of f.

    Paper: Section 2.1, Eqs. (1)–(5):
    (1) r = f tan θ, (2) r = 2f tan(θ/2), (3) r = fθ, (4) r = 2f sin(θ/2), (5) r = f sin θ.

    Deviations from the paper: None. (θ outside [0, THETA_LIMIT] raises DomainError.)
    """
    _check_name(name)
    t = np.asarray(theta, dtype=float)
    if np.any(t < 0) or np.any(t > THETA_LIMIT[name] + 1e-15) or (
            name == "perspective" and np.any(t >= np.pi / 2)):
        raise DomainError(f"{name} projection: θ must lie in [0, {np.degrees(THETA_LIMIT[name]):g}°]"
                          + (" (exclusive)" if name == "perspective" else ""))
    return _FORWARD[name](t, f)


def projection_theta(name: str, r, f: float):
    """Inverse of ``projection_r``: θ(r) for a classical projection.

    r : (...) array → theta : (...) array, radians.

    Paper: Section 2.1, Eqs. (1)–(5), solved for θ.

    Deviations from the paper: None (the paper does not write the inverses; they are exact).
    """
    _check_name(name)
    r = np.asarray(r, dtype=float)
    with np.errstate(invalid="ignore"):
        t = _INVERSE[name](r, f)
    if np.any(~np.isfinite(t)) or np.any(r < 0):
        raise DomainError(f"{name} projection: radius outside the projection's range")
    return t


def micusik_m1(theta, a: float, b: float):
    """Mičušík's model M1, r = (a/b) sin(bθ).

    Paper: Section 3, model (M1).

    Deviations from the paper: None. b = 0 is taken as its limit r = aθ.
    """
    t = np.asarray(theta, dtype=float)
    if b == 0:
        return a * t
    return (a / b) * np.sin(b * t)


def micusik_m2(theta, a: float, b: float):
    """Mičušík's model M2, r = (a − √(a² − 4bθ²)) / (2bθ).

    Paper: Section 3, model (M2).

    Deviations from the paper: written in the algebraically equal, cancellation-free form
    r = 2θ / (a + √(a² − 4bθ²)), which is also defined at θ = 0 and b = 0 (r = θ/a).
    Where a² − 4bθ² < 0 the model has no real value and NaN is returned (a fit must avoid it).
    """
    t = np.asarray(theta, dtype=float)
    disc = a * a - 4 * b * t * t
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(disc >= 0, 2 * t / (a + np.sqrt(np.maximum(disc, 0))), np.nan)
