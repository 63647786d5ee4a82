"""Eqs. (1)–(5) and Mičušík's M1/M2 (Section 3): values from trigonometry, round trips."""
import numpy as np
import pytest

from kbref import projections as pr
from kbref.errors import DomainError


@pytest.mark.parametrize("name,theta,expected", [
    # exact values: tan 45° = 1; 2 tan 30° = 2/√3; θ itself; 2 sin 30° = 1; sin 90° = 1
    ("perspective", np.pi / 4, 1.0),
    ("stereographic", np.pi / 3, 2 / np.sqrt(3)),
    ("equidistance", 1.25, 1.25),
    ("equisolid", np.pi / 3, 1.0),
    ("orthogonal", np.pi / 2, 1.0),
])
def test_exact_values(name, theta, expected):
    assert pr.projection_r(name, theta, 1.0) == pytest.approx(expected, rel=1e-15)


@pytest.mark.parametrize("name", pr.PROJECTIONS)
def test_inverse_round_trip(name):
    lim = pr.THETA_LIMIT[name] * (0.999 if name == "perspective" else 1.0)
    t = np.linspace(0, lim, 1001)
    r = pr.projection_r(name, t, 200.0)
    assert np.all(np.diff(r) > 0)                      # increasing (Section 2.1)
    np.testing.assert_allclose(pr.projection_theta(name, r, 200.0), t, atol=1e-12)


def test_domain_errors():
    with pytest.raises(DomainError):
        pr.projection_r("perspective", np.pi / 2, 1.0)
    with pytest.raises(DomainError):
        pr.projection_theta("orthogonal", 2.0, 1.0)


def test_micusik_limits():
    t = np.linspace(0, 1.5, 50)
    # M1 with b → 0 and M2 with b → 0 are the equidistance projection r = aθ (M2: r = θ/a)
    np.testing.assert_allclose(pr.micusik_m1(t, 2.0, 1e-9), 2.0 * t, rtol=1e-9)
    np.testing.assert_allclose(pr.micusik_m2(t, 0.5, 0.0), t / 0.5, rtol=1e-15)
    # M2 against its printed form (a − √(a² − 4bθ²)) / (2bθ) away from θ = 0
    a, b = 1.3, 0.2
    tt = t[1:20]                         # where a² − 4bθ² > 0
    printed = (a - np.sqrt(a * a - 4 * b * tt * tt)) / (2 * b * tt)
    np.testing.assert_allclose(pr.micusik_m2(tt, a, b), printed, rtol=1e-12)
    # M1 for a=f, b=1 is the orthogonal projection f sin θ (Section 3 calls it exact there)
    np.testing.assert_allclose(pr.micusik_m1(t, 3.0, 1.0), 3.0 * np.sin(t), rtol=1e-15)
