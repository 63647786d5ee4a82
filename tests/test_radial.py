"""r(θ) of Eq. (6), θmax, and the two inverses of Section 2.1."""
import numpy as np
import pytest

from kbref import projections as pr
from kbref import radial
from kbref.errors import DomainError, NonMonotonicError


def test_equidistance_reduction():
    # r(θ) = fθ (k1 = f, others 0) is Eq. (3) exactly
    t = np.linspace(0, np.pi, 721)
    k = np.array([200.0, 0, 0, 0, 0])
    np.testing.assert_array_equal(radial.r_of_theta(t, k), pr.projection_r("equidistance", t, 200.0))
    np.testing.assert_allclose(radial.theta_of_r(200.0 * t, k, np.pi), t, atol=1e-15)


def test_derivatives_match_finite_differences():
    k = np.array([1.0, -0.035, -0.004, 0.0009, -6e-5])
    t = np.linspace(0.01, 1.6, 300)
    h = 1e-6
    fd = (radial.r_of_theta(t + h, k) - radial.r_of_theta(t - h, k)) / (2 * h)
    np.testing.assert_allclose(radial.dr_dtheta(t, k), fd, rtol=1e-9)
    fd2 = (radial.dr_dtheta(t + h, k) - radial.dr_dtheta(t - h, k)) / (2 * h)
    np.testing.assert_allclose(radial.d2r_dtheta2(t, k), fd2, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(radial.r_over_theta(t, k) * t, radial.r_of_theta(t, k), rtol=1e-15)


def test_roots_and_newton_agree(lens):
    # Section 2.1's polynomial roots and kbref's Newton, over the whole range [0, r(θmax)]
    p, tm = lens
    r = np.linspace(0, radial.r_of_theta(tm, p.k), 2001)
    t_roots = radial.theta_of_r_roots(r, p.k, tm)
    t_newton = radial.theta_of_r(r, p.k, tm)
    assert np.max(np.abs(t_roots - t_newton)) <= 1e-12
    # and both invert Eq. (6): r(θ(r)) = r
    np.testing.assert_allclose(radial.r_of_theta(t_newton, p.k), r, rtol=1e-14, atol=1e-14)


def test_theta_max_is_where_r_stops_increasing():
    # r = θ − θ³/6·c: dr/dθ = 1 − c θ²/2 = 0 at θ = √(2/c) (exact)
    c = 0.9
    k = np.array([1.0, -c / 6, 0, 0, 0])
    assert radial.stationary_theta(k) == pytest.approx(np.sqrt(2 / c), rel=1e-14)
    # equidistance never stops: θmax is the physical limit π
    assert radial.stationary_theta(np.array([1.0, 0, 0, 0, 0])) == np.pi


def test_non_monotonic_is_a_clear_error():
    k = np.array([1.0, -0.15, 0, 0, 0])          # stops increasing at √(1/0.45) ≈ 85.4°
    with pytest.raises(NonMonotonicError, match="stops increasing"):
        radial.theta_of_r(0.5, k, np.radians(100))
    with pytest.raises(NonMonotonicError, match="stops increasing"):
        radial.theta_of_r_roots(0.5, k, np.radians(100))
    with pytest.raises(NonMonotonicError, match="k1"):
        radial.stationary_theta(np.array([-1.0, 0, 0, 0, 0]))


def test_radius_out_of_range_is_a_clear_error():
    k = np.array([1.0, -0.02, 0, 0, 0])
    tm = np.radians(90)
    rmax = radial.r_of_theta(tm, k)
    with pytest.raises(DomainError, match="outside r's range"):
        radial.theta_of_r(np.array([0.1, rmax * 1.01]), k, tm)
    with pytest.raises(DomainError, match="NaN"):
        radial.theta_of_r(np.array([np.nan]), k, tm)
    # the edge itself is fine and maps to θmax
    assert radial.theta_of_r(rmax, k, tm) == pytest.approx(tm, abs=1e-14)
