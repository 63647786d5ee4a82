"""The asymmetric distortion terms Δr and Δt of Eqs. (8)–(9).

Paper: Section 2.2.
  Δr(θ, φ) = (l1θ + l2θ³ + l3θ⁵)(i1 cos φ + i2 sin φ + i3 cos 2φ + i4 sin 2φ)   (8)
  Δt(θ, φ) = (m1θ + m2θ³ + m3θ⁵)(j1 cos φ + j2 sin φ + j3 cos 2φ + j4 sin 2φ)   (9)

Both are "a θ-polynomial times a Fourier factor"; one pair of functions evaluates either.
``c`` is the (3,) polynomial coefficient array (l or m), ``a`` the (4,) Fourier array (i or j).
"""
from __future__ import annotations

import numpy as np


def poly(theta, c):
    """c1θ + c2θ³ + c3θ⁵, the θ-factor of Eq. (8) (c = l) or Eq. (9) (c = m).

    Paper: Eqs. (8)–(9). Deviations from the paper: None.
    """
    t = np.asarray(theta, dtype=float)
    t2 = t * t
    return t * (c[0] + t2 * (c[1] + t2 * c[2]))


def poly_over_theta(theta, c):
    """(c1θ + c2θ³ + c3θ⁵)/θ with its limit c1 at θ = 0. Paper: Eqs. (8)–(9) / θ."""
    t2 = np.asarray(theta, dtype=float) ** 2
    return c[0] + t2 * (c[1] + t2 * c[2])


def dpoly_dtheta(theta, c):
    """d/dθ of ``poly``: c1 + 3c2θ² + 5c3θ⁴. Paper: derivative of Eqs. (8)–(9)."""
    t2 = np.asarray(theta, dtype=float) ** 2
    return c[0] + t2 * (3 * c[1] + t2 * 5 * c[2])


def poly_basis(theta):
    """∂poly/∂c = (θ, θ³, θ⁵): theta (...) → (..., 3). Paper: Eqs. (8)–(9)."""
    t = np.asarray(theta, dtype=float)[..., None]
    return t ** np.array([1, 3, 5])


def fourier_basis(phi):
    """(cos φ, sin φ, cos 2φ, sin 2φ): phi (...) → (..., 4). Paper: Eqs. (8)–(9)."""
    p = np.asarray(phi, dtype=float)
    return np.stack([np.cos(p), np.sin(p), np.cos(2 * p), np.sin(2 * p)], axis=-1)


def dfourier_basis_dphi(phi):
    """d/dφ of ``fourier_basis``: (−sin φ, cos φ, −2 sin 2φ, 2 cos 2φ). Paper: Eqs. (8)–(9)."""
    p = np.asarray(phi, dtype=float)
    return np.stack([-np.sin(p), np.cos(p), -2 * np.sin(2 * p), 2 * np.cos(2 * p)], axis=-1)


def fourier(phi, a):
    """a1 cos φ + a2 sin φ + a3 cos 2φ + a4 sin 2φ. Paper: Eqs. (8)–(9)."""
    p = np.asarray(phi, dtype=float)
    return fourier_cs(np.cos(p), np.sin(p), a)


def fourier_cs(c, s, a):
    """``fourier`` from c = cos φ and s = sin φ (cos 2φ = c² − s², sin 2φ = 2cs).

    Paper: Eqs. (8)–(9). Deviations from the paper: None (double-angle identities).
    """
    return a[0] * c + a[1] * s + a[2] * (c * c - s * s) + a[3] * (2 * c * s)


def dfourier_dphi(phi, a):
    """d/dφ of ``fourier``. Paper: derivative of Eqs. (8)–(9)."""
    return dfourier_basis_dphi(phi) @ np.asarray(a, dtype=float)


def delta_r(theta, phi, l, i):
    """Δr(θ, φ), the radial asymmetric distortion.

    theta, phi : (...) → (...). Paper: Eq. (8). Deviations from the paper: None.
    """
    return poly(theta, l) * fourier(phi, i)


def delta_t(theta, phi, m, j):
    """Δt(θ, φ), the tangential asymmetric distortion.

    theta, phi : (...) → (...). Paper: Eq. (9). Deviations from the paper: None.
    """
    return poly(theta, m) * fourier(phi, j)
