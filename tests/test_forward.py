"""The forward model, Eqs. (7), (10)–(12): conventions, exact reductions, wide rays."""
import numpy as np
import pytest

from kbref import compute
from kbref import backward, forward, params as P, vectors
from kbref.errors import DomainError


def _fisheye(model="p23"):
    return vectors.lens_params("fisheye190", model)


def test_conventions_phi_from_x_towards_y():
    # Eq. (7): x = r cos φ, y = r sin φ with φ = atan2(Y, X): +X → +u, +Y → +v (v points down)
    p, _ = _fisheye("p9")
    m = compute.project(np.array([[1.0, 0, 1], [0, 1.0, 1], [-1.0, 0, 1], [0, -1.0, 1]]), p)
    assert m[0, 0] > p.u0 and m[0, 1] == pytest.approx(p.v0, abs=1e-12)
    assert m[1, 1] > p.v0 and m[1, 0] == pytest.approx(p.u0, abs=1e-12)
    assert m[2, 0] < p.u0 and m[3, 1] < p.v0


def test_on_axis_ray_maps_to_principal_point(lens):
    p, _ = lens
    m, dX, dp = compute.project(np.array([[0.0, 0.0, 3.0]]), p, jacobians=True)
    np.testing.assert_array_equal(m[0], [p.u0, p.v0])
    assert np.all(np.isfinite(dX)) and np.all(np.isfinite(dp))


def test_symmetric_model_against_direct_formula(lens):
    # Independent re-computation (written out here on purpose, not through kbref.forward):
    # u = mu·r(θ)·X/ρ + u0, v = mv·r(θ)·Y/ρ + v0 with r(θ) = Σ k_n θ^(2n−1).
    p, tm = lens
    p = p.restricted("p9")
    rng = np.random.default_rng(1)
    th = rng.uniform(0.01, tm, 500)
    ph = rng.uniform(-np.pi, np.pi, 500)
    X = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1) * 2.0
    rho = np.hypot(X[:, 0], X[:, 1])
    theta = np.arccos(X[:, 2] / np.linalg.norm(X, axis=1))
    r = sum(p.k[n] * theta ** (2 * n + 1) for n in range(5))
    u = p.mu * r * X[:, 0] / rho + p.u0
    v = p.mv * r * X[:, 1] / rho + p.v0
    np.testing.assert_allclose(compute.project(X, p), np.stack([u, v], -1), rtol=0, atol=1e-9)


def test_asymmetric_terms_against_direct_formula():
    # Eq. (10) written out with Eqs. (8)–(9) in the paper's symbols (independent of the code)
    p, tm = _fisheye("p23")
    rng = np.random.default_rng(2)
    th = rng.uniform(0, tm, 400)
    ph = rng.uniform(-np.pi, np.pi, 400)
    l, i, m_, j, k = p.l, p.i, p.m, p.j, p.k
    r = k[0] * th + k[1] * th**3 + k[2] * th**5 + k[3] * th**7 + k[4] * th**9
    dr = (l[0] * th + l[1] * th**3 + l[2] * th**5) * (
        i[0] * np.cos(ph) + i[1] * np.sin(ph) + i[2] * np.cos(2 * ph) + i[3] * np.sin(2 * ph))
    dt = (m_[0] * th + m_[1] * th**3 + m_[2] * th**5) * (
        j[0] * np.cos(ph) + j[1] * np.sin(ph) + j[2] * np.cos(2 * ph) + j[3] * np.sin(2 * ph))
    xd = (r + dr) * np.cos(ph) - dt * np.sin(ph)
    yd = (r + dr) * np.sin(ph) + dt * np.cos(ph)
    expected = np.stack([p.mu * xd + p.u0, p.mv * yd + p.v0], -1)
    np.testing.assert_allclose(forward.project_directions(th, ph, p), expected, rtol=0, atol=1e-9)


def test_exact_reductions(lens):
    # p23 with zero asymmetric terms equals p9; p9 with k3 = k4 = k5 = 0 equals p6
    p, tm = lens
    X = vectors.sample_points(tm, 5)
    full = P.Params(p.vector)
    np.testing.assert_allclose(compute.project(X, full.restricted("p9")),
                               compute.project(X, P.Params(np.where(P.MASKS["p9"], full.vector, 0))), rtol=0, atol=1e-12)
    p6 = full.restricted("p6")
    v = full.vector.copy()
    v[P.K][2:] = 0
    v[5:19] = 0
    np.testing.assert_allclose(compute.project(X, p6), compute.project(X, P.Params(v)), rtol=0, atol=1e-12)


def test_rays_beyond_90_degrees_work_up_to_theta_max():
    # a 190° lens (θmax = 95°): points behind the camera plane (Z < 0) project normally
    p, tm = _fisheye("p23")
    th = np.radians([89.0, 90.0, 92.0, 94.9])
    X = backward.ray(th, np.full(4, 0.3))
    assert np.all(X[1:, 2] <= 1e-15)
    m = compute.project(X, p, theta_max=tm)
    assert np.all(np.isfinite(m))
    # the image radius keeps increasing through 90° (monotonic r)
    rad = np.hypot(*(forward.affine_inverse(m, p.restricted("p9"))).T)
    assert np.all(np.diff(rad) > 0)
    with pytest.raises(DomainError, match="beyond"):
        compute.project(backward.ray(np.radians([96.0]), [0.0]), p, theta_max=tm)


def test_camera_centre_has_no_direction():
    p, _ = _fisheye()
    with pytest.raises(DomainError, match="camera centre"):
        compute.project(np.zeros((1, 3)), p)


def test_params_validation():
    from kbref.errors import InputError
    with pytest.raises(InputError, match="missing parameter 'k2'"):
        P.Params.from_dict({"k1": 1, "mu": 1, "mv": 1, "u0": 0, "v0": 0}, "p6")
    with pytest.raises(InputError, match="has no parameter k3"):
        P.Params.from_dict({"k1": 1, "k2": 0, "k3": 0.1, "mu": 1, "mv": 1, "u0": 0, "v0": 0}, "p6")
    with pytest.raises(InputError, match="unknown parameter"):
        P.Params.from_dict({"k1": 1, "kk": 0}, "p6")
    with pytest.raises(InputError, match="finite"):
        P.Params.from_dict({"k1": float("nan"), "k2": 0, "mu": 1, "mv": 1, "u0": 0, "v0": 0}, "p6")
    assert len(P.NAMES) == 23 and P.MASKS["p6"].sum() == 6 and P.MASKS["p9"].sum() == 9
