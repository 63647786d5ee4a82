"""The backward model, Eqs. (13)–(16), the exact inverse, and the backward-model error."""
import numpy as np
import pytest

from kbref import compute
from kbref import backward, forward, radial, vectors
from kbref.errors import DomainError, NonMonotonicError


def _rays(tm, n=500, seed=4):
    rng = np.random.default_rng(seed)
    return rng.uniform(0, tm * 0.995, n), rng.uniform(-np.pi, np.pi, n)


def test_exact_inverse_reprojects_within_1e_10_px(lens):
    p, tm = lens
    th, ph = _rays(tm)
    m = forward.project_directions(th, ph, p)
    te, pe = compute.backproject(m, p, tm, exact=True)
    assert np.abs(forward.project_directions(te, pe, p) - m).max() <= 1e-10
    # and returns the ray we started from (angle between rays)
    assert vectors.ray_angle(np.stack([th, ph], -1), np.stack([te, pe], -1)).max() <= 1e-12


def test_taylor_is_one_newton_step_and_small(lens):
    p, tm = lens
    th, ph = _rays(tm)
    m = forward.project_directions(th, ph, p)
    tt, pt = compute.backproject(m, p, tm)
    err = np.hypot(*(forward.project_directions(tt, pt, p) - m).T)
    if not p.has_asymmetric:
        # no asymmetric part: Eq. (16) is exact (s = 0)
        assert err.max() <= 1e-10
    else:
        # first-order error: the neglected term is O(|∂S/∂x|·|s|), so the Taylor error must
        # be a small fraction of the shift it removes (here < 1 %); the paper's real lenses
        # give 2e-5 … 3.4e-3 px (Section 5).
        shift_px = np.hypot(*(forward.project_directions(th, ph, p)
                              - forward.project_directions(th, ph, p.restricted("p9"))).T)
        assert 0 < err.max() <= 0.01 * shift_px.max()


def test_taylor_equals_eq16_written_out():
    # Eq. (16) evaluated literally with explicit 2x2 matrices (independent assembly):
    # x = x_d − (I + ∂S/∂Φ (∂F/∂Φ)^-1)^-1 S, all at Φ_d = F^-1(x_d)
    p, tm = vectors.lens_params("fisheye180", "p23")
    th, ph = _rays(tm, 50)
    xd = forward.distorted(th, ph, p)
    tdd, pdd = backward.F_inverse(xd, p.k, tm)
    h = 1e-6
    out = []
    for a, b, x in zip(tdd, pdd, xd):
        S = forward.shift(a, b, p)
        dS = np.column_stack([(forward.shift(a + h, b, p) - forward.shift(a - h, b, p)) / (2 * h),
                              (forward.shift(a, b + h, p) - forward.shift(a, b - h, p)) / (2 * h)])
        dF = np.column_stack([(forward.F(a + h, b, p.k) - forward.F(a - h, b, p.k)) / (2 * h),
                              (forward.F(a, b + h, p.k) - forward.F(a, b - h, p.k)) / (2 * h)])
        out.append(x - np.linalg.solve(np.eye(2) + dS @ np.linalg.inv(dF), S))
    np.testing.assert_allclose(backward.D_inverse_taylor(xd, p, tm), np.array(out), atol=1e-9)


def test_principal_point_backprojects_to_the_axis(lens):
    p, tm = lens
    for exact in (False, True):
        th, ph = compute.backproject(np.array([[p.u0, p.v0]]), p, tm, exact=exact)
        assert th[0] == 0.0 and np.isfinite(ph[0])


def test_paper_step2_sphere_point_would_mirror_rays():
    # docs/errata.md E1: Step 2 of Section 4.1 writes (sin φ sin θ, cos φ sin θ, cos θ).
    # With Eq. (7) a pixel at φ = 30° must back-project to a ray with Y/X = tan 30°;
    # the paper's literal form gives Y/X = cot 30° (a mirror about x = y).
    p, tm = vectors.lens_params("fisheye180", "p9")
    m = forward.project_directions(np.array([0.7]), np.array([np.radians(30)]), p)
    th, ph = compute.backproject(m, p, tm)
    ours = backward.ray(th, ph)[0]
    assert ours[1] / ours[0] == pytest.approx(np.tan(np.radians(30)), rel=1e-12)
    literal = np.array([np.sin(ph[0]) * np.sin(th[0]), np.cos(ph[0]) * np.sin(th[0]), np.cos(th[0])])
    assert literal[1] / literal[0] == pytest.approx(1 / np.tan(np.radians(30)), rel=1e-12)
    np.testing.assert_allclose(compute.project(ours[None], p), m, atol=1e-9)
    assert np.abs(compute.project(literal[None], p) - m).max() > 10


def test_outside_field_of_view_is_an_error():
    p, tm = vectors.lens_params("fisheye180", "p9")
    rmax = radial.r_of_theta(tm, p.k)
    far = np.array([[p.u0 + 1.2 * rmax * p.mu, p.v0]])
    with pytest.raises(DomainError, match="outside r's range"):
        compute.backproject(far, p, tm)


def test_non_monotonic_model_is_refused():
    p, _ = vectors.lens_params("fisheye180", "p6")
    p = p.replace(k2=-0.2)                       # r stops increasing at √(1/0.6) ≈ 74°
    with pytest.raises(NonMonotonicError):
        compute.backproject(np.array([[p.u0 + 10, p.v0]]), p, np.radians(90))


def test_backward_model_error_over_the_image():
    # p9: no asymmetric part, so every pixel's round trip is exact (to rounding)
    p9, tm = vectors.lens_params("fisheye180", "p9")
    e9 = backward.backward_model_error(p9, tm, (1280, 960))
    assert e9["max_px"] <= 1e-9 and e9["n_pixels"] > 500_000
    p23, _ = vectors.lens_params("fisheye180", "p23")
    e23 = backward.backward_model_error(p23, tm, (1280, 960))
    ex = backward.backward_model_error(p23, tm, (1280, 960), exact=True)
    # p23: the first-order error is present but small — the paper measured 9.7e-6 … 3.4e-3 px
    # on real lenses (Section 5); this made-up lens has shifts of a few px, so < 0.01 px. The
    # exact inverse removes it (to rounding).
    assert 1e-7 < e23["max_px"] < 0.01 and ex["max_px"] <= 1e-9
