"""Analytic Jacobians ∂m/∂X and ∂m/∂p against central differences on every conformance lens,
for both engines (the ``project`` fixture: the numpy reference and reference/engine/kb.c; the
gauges and the registry-wide Jacobian tests: tests/test_models.py)."""
import numpy as np
import pytest

from kbref import forward, params as P, vectors


def _points(tm, n=300, seed=3):
    rng = np.random.default_rng(seed)
    th = rng.uniform(0.02, tm * 0.999, n)
    ph = rng.uniform(-np.pi, np.pi, n)
    X = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)
    return X * rng.uniform(0.5, 5.0, n)[:, None]


def test_duv_dX_central_differences(lens, project):
    p, tm = lens
    X = _points(tm)
    _, dX, _ = project(X, p, jacobians=True)
    h = 1e-6
    for c in range(3):
        e = np.zeros(3)
        e[c] = h
        fd = (project(X + e, p) - project(X - e, p)) / (2 * h)
        scale = np.abs(dX).max()
        np.testing.assert_allclose(dX[..., c], fd, rtol=0, atol=2e-7 * scale)


def test_duv_dX_annihilates_the_ray(lens, project):
    # a central camera: moving a point along its own ray does not move its image
    p, tm = lens
    X = _points(tm)
    _, dX, _ = project(X, p, jacobians=True)
    resid = np.einsum("nij,nj->ni", dX, X)
    assert np.abs(resid).max() <= 1e-9 * np.abs(dX).max() * np.abs(X).max()


def test_duv_dp_central_differences(lens, project):
    p, tm = lens
    X = _points(tm)
    _, _, dp = project(X, p, jacobians=True)
    # m is affine in each single parameter (Eqs. 6–11 are linear in each k, l, i, m, j, mu, u0
    # taken alone), so a central difference with a large step is exact up to rounding.
    for c in range(P.N_PARAMS):
        h = 1e-3 * max(1.0, abs(p.vector[c]))
        v1, v2 = p.vector.copy(), p.vector.copy()
        v1[c] += h
        v2[c] -= h
        fd = (project(X, P.Params(v1)) - project(X, P.Params(v2))) / (2 * h)
        np.testing.assert_allclose(dp[..., c], fd, rtol=1e-9, atol=1e-9 * max(1, np.abs(fd).max()),
                                   err_msg=P.NAMES[c])


def test_on_axis_jacobian_is_the_limit(project):
    # symmetric model near the axis: x_d ≈ k1 (X, Y)/Z, so ∂u/∂X = mu·k1/Z, ∂v/∂Y = mv·k1/Z
    p, _ = vectors.lens_params("fisheye180", "p9")
    _, dX, _ = project(np.array([[0.0, 0.0, 2.0]]), p, jacobians=True)
    np.testing.assert_allclose(dX[0], [[p.mu * p.k[0] / 2, 0, 0], [0, p.mv * p.k[0] / 2, 0]], atol=1e-12)
