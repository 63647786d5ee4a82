"""The radially symmetric projection r(θ) of Eq. (6) and its inverse θ(r).

Paper: Section 2.1. r(θ) = k1θ + k2θ³ + k3θ⁵ + k4θ⁷ + k5θ⁹ (Eq. 6, five terms). For real
lenses r is monotonically increasing on [0, θmax], so θ(r) is "the real root of a ninth
order polynomial between 0 and θmax".

``k`` is always the (5,) array (k1, …, k5); p6 is k3 = k4 = k5 = 0.
"""
from __future__ import annotations

import numpy as np

from .errors import DomainError, NonMonotonicError

_ODD = np.array([1, 3, 5, 7, 9])


def r_of_theta(theta, k):
    """r(θ) of Eq. (6).

    theta : (...) array, radians → r : (...) array (sensor-plane units).

    Paper: Eq. (6), Section 2.1: r(θ) = k1θ + k2θ³ + k3θ⁵ + k4θ⁷ + k5θ⁹.

    Deviations from the paper: None (evaluated by Horner's rule in θ²).
    """
    t = np.asarray(theta, dtype=float)
    t2 = t * t
    k1, k2, k3, k4, k5 = k
    return t * (k1 + t2 * (k2 + t2 * (k3 + t2 * (k4 + t2 * k5))))


def r_over_theta(theta, k):
    """r(θ)/θ, with its limit k1 at θ = 0 (used where the paper's formulas divide by r).

    Paper: Eq. (6) divided by θ. Deviations from the paper: None.
    """
    t2 = np.asarray(theta, dtype=float) ** 2
    k1, k2, k3, k4, k5 = k
    return k1 + t2 * (k2 + t2 * (k3 + t2 * (k4 + t2 * k5)))


def dr_dtheta(theta, k):
    """dr/dθ of Eq. (6): k1 + 3k2θ² + 5k3θ⁴ + 7k4θ⁶ + 9k5θ⁸.

    Paper: derivative of Eq. (6), needed by ∂F/∂Φ in Eq. (15). Deviations from the paper: None.
    """
    t2 = np.asarray(theta, dtype=float) ** 2
    k1, k2, k3, k4, k5 = k
    return k1 + t2 * (3 * k2 + t2 * (5 * k3 + t2 * (7 * k4 + t2 * 9 * k5)))


def d2r_dtheta2(theta, k):
    """d²r/dθ² of Eq. (6). Paper: derivative of Eq. (6). Deviations from the paper: None."""
    t = np.asarray(theta, dtype=float)
    t2 = t * t
    k1, k2, k3, k4, k5 = k
    return t * (6 * k2 + t2 * (20 * k3 + t2 * (42 * k4 + t2 * 72 * k5)))


def dr_dk(theta):
    """∂r/∂(k1..k5) = (θ, θ³, θ⁵, θ⁷, θ⁹).

    theta : (...) → (..., 5). Paper: Eq. (6). Deviations from the paper: None.
    """
    t = np.asarray(theta, dtype=float)[..., None]
    return t ** _ODD


def stationary_theta(k, limit: float = np.pi) -> float:
    """The first θ in (0, limit] where dr/dθ = 0, or ``limit`` if r increases throughout.

    Paper: Section 2.1 requires r monotonically increasing on [0, θmax]; this is the largest
    θmax that allows. NOT IN PAPER: the paper takes θmax from the lens's specification; kbref
    derives the largest admissible value from k. ``limit`` defaults to π, the largest
    incidence angle a ray can have.

    Raises NonMonotonicError if k1 ≤ 0 (r would not increase from θ = 0).
    """
    k = np.asarray(k, dtype=float)
    if not k[0] > 0:
        raise NonMonotonicError(f"r(θ) must increase from θ = 0: k1 = {k[0]!r}, expected k1 > 0")
    # dr/dθ is a quartic in t = θ²: 9k5 t⁴ + 7k4 t³ + 5k3 t² + 3k2 t + k1. Terms negligible on
    # [0, limit] (|c_n|·limit^(2n) below 1e-15 of the largest) are dropped before np.roots,
    # and the coefficients scaled, so that tiny leading coefficients cannot overflow it.
    coeffs = np.array([9 * k[4], 7 * k[3], 5 * k[2], 3 * k[1], k[0]])
    size = np.abs(coeffs) * limit ** (2.0 * np.arange(4, -1, -1))
    keep = np.flatnonzero(size > 1e-15 * size.max())
    coeffs = coeffs[keep[0]:] if keep.size else coeffs[-1:]
    best = limit
    if coeffs.size > 1:
        for t in np.roots(coeffs / np.abs(coeffs).max()):
            if abs(t.imag) <= 1e-9 * max(1.0, abs(t)) and t.real > 0:
                theta = np.sqrt(t.real)
                # polish with Newton on dr/dθ = 0
                for _ in range(3):
                    d2 = d2r_dtheta2(theta, k)
                    step = dr_dtheta(theta, k) / d2 if d2 != 0 else 0.0
                    if not np.isfinite(step):
                        break
                    theta = theta - step
                if np.isfinite(theta) and 0 < theta < best and dr_dtheta(theta * 0.999, k) > 0:
                    best = float(theta)
    return float(best)


def check_monotonic(k, theta_max: float, where: str = "model") -> None:
    """Raise NonMonotonicError unless r(θ) increases on [0, theta_max].

    Paper: Section 2.1 ("r(θ) is monotonically increasing on the interval [0, θmax]").
    Deviations from the paper: None.
    """
    if not np.isfinite(theta_max) or theta_max <= 0 or theta_max > np.pi + 1e-12:
        raise NonMonotonicError(f"{where}: theta_max = {theta_max!r} rad, expected 0 < θmax ≤ π")
    ts = stationary_theta(k)
    if theta_max > ts * (1 + 1e-12):
        raise NonMonotonicError(
            f"{where}: r(θ) stops increasing at θ = {np.degrees(ts):.6g}°, "
            f"before theta_max = {np.degrees(theta_max):.6g}° (Section 2.1 needs r monotonic on [0, θmax])")


def _check_radius(r, k, theta_max):
    r = np.asarray(r, dtype=float)
    if np.any(~np.isfinite(r)):
        raise DomainError("radius is NaN or infinite")
    rmax = r_of_theta(theta_max, k)
    bad = (r < 0) | (r > rmax * (1 + 1e-12) + 1e-300)
    if np.any(bad):
        worst = float(np.max(r[bad])) if np.any(r[bad] > 0) else float(np.min(r[bad]))
        raise DomainError(f"radius {worst:.17g} outside r's range [0, r(θmax) = {rmax:.17g}] "
                          f"(θmax = {np.degrees(theta_max):.6g}°)")
    return np.minimum(r, rmax)


def theta_of_r_roots(r, k, theta_max: float):
    """θ(r) the paper's way: the real root in [0, θmax] of k5θ⁹ + … + k1θ − r = 0.

    r : (...) array → theta : (...) array.

    Paper: Section 2.1 ("numerically finding the roots of a ninth order polynomial and then
    choosing the real root between 0 and θmax").

    Deviations from the paper: None. The roots of every point are the eigenvalues of the
    polynomial's companion matrix, computed for all points at once (numpy's batched eigvals);
    the polynomial's degree is that of the highest non-zero k (3 for p6). The root nearest
    to [0, θmax] among those with negligible imaginary part is returned, clipped into it.
    Raises DomainError for a radius outside [0, r(θmax)], NonMonotonicError if r is not
    monotonic on [0, θmax].
    """
    k = np.asarray(k, dtype=float)
    check_monotonic(k, theta_max)
    r = _check_radius(r, k, theta_max)
    shape = r.shape
    rf = r.reshape(-1)
    nz = np.flatnonzero(k)
    top = int(nz[-1])                  # highest non-zero k index → degree 2·top + 1
    deg = 2 * top + 1
    # coefficients of θ^deg … θ^0, highest first
    c = np.zeros(deg + 1)
    for n in range(top + 1):
        c[deg - (2 * n + 1)] = k[n]
    if deg == 1:
        return (rf / k[0]).reshape(shape)
    lead = c[0]
    comp = np.zeros((rf.size, deg, deg))
    comp[:, 0, :] = -c[1:] / lead
    comp[:, 0, -1] = rf / lead          # constant term is −r
    comp[:, np.arange(1, deg), np.arange(deg - 1)] = 1.0
    roots = np.linalg.eigvals(comp)
    tol = 1e-7 * max(1.0, theta_max)
    real = np.abs(roots.imag) <= tol
    re = roots.real
    dist = np.where(real, np.maximum(0, -re) + np.maximum(0, re - theta_max), np.inf)
    pick = np.argmin(dist, axis=1)
    theta = re[np.arange(rf.size), pick]
    if np.any(~np.isfinite(dist[np.arange(rf.size), pick])) or np.any(
            dist[np.arange(rf.size), pick] > 1e-6):
        raise DomainError("no real root of r(θ) = r in [0, θmax]")
    return np.clip(theta, 0.0, theta_max).reshape(shape)


def theta_of_r(r, k, theta_max: float, check: bool = True):
    """θ(r) by a vectorised, safeguarded Newton iteration (bisection fallback).

    r : (...) array → theta : (...) array, radians in [0, θmax].

    Paper: Section 2.1, the inverse of Eq. (6) on [0, θmax].

    Deviations from the paper: NOT IN PAPER — a Newton iteration replaces the polynomial
    root finder. Because r is increasing on [0, θmax], the root is bracketed; each step keeps
    the bracket [lo, hi] and falls back to bisection when Newton would leave it, so the
    iteration always converges. It agrees with ``theta_of_r_roots`` to 1e-12 rad
    (tests/test_radial.py). ``check=False`` skips the monotonicity and range checks (used
    inside iterations that clip the radius themselves).
    """
    k = np.asarray(k, dtype=float)
    if check:
        check_monotonic(k, theta_max)
        r = _check_radius(r, k, theta_max)
    else:
        r = np.clip(np.asarray(r, dtype=float), 0.0, r_of_theta(theta_max, k))
    lo = np.zeros_like(r)
    hi = np.full_like(r, theta_max)
    t = np.clip(r / k[0], 0.0, theta_max)
    for _ in range(100):
        f = r_of_theta(t, k) - r
        lo = np.where(f < 0, t, lo)
        hi = np.where(f > 0, t, hi)
        d = dr_dtheta(t, k)
        with np.errstate(divide="ignore", invalid="ignore"):
            tn = t - f / d
        outside = ~((tn >= lo) & (tn <= hi)) | ~(d > 0)
        tn = np.where(outside, 0.5 * (lo + hi), tn)
        tn = np.where(f == 0, t, tn)
        step = np.abs(tn - t)
        t = tn
        if np.all(step <= 1e-15 * np.maximum(1.0, t)):
            break
    return t
