"""Generic tests over the model registry (reference/models.py): every registered model gets them.

Expected values come from mathematics: central differences of the projection itself, the
central-camera identity ∂m/∂X · X = 0, the rank that the gauges of models.py leave, and exact
round trips through the backward model where the model has one. A model added to the registry
without a test case here fails ``test_every_model_has_a_case``.
"""
import numpy as np
import pytest

from kbref import compute
from kbref import backward, models, params as P, vectors


def _rays(theta_max, n=300, seed=3, theta_min=0.02):
    rng = np.random.default_rng(seed)
    th = rng.uniform(theta_min, theta_max, n)
    ph = rng.uniform(-np.pi, np.pi, n)
    return backward.ray(th, ph) * rng.uniform(0.5, 5.0, n)[:, None]


# per model: (parameter vector, θmax for the test rays). The generic models use the 190° conformance
# lens (rays beyond 90°); δ8 a conventional lens (Heikkilä's magnitudes) in front of the camera.
def _case(name):
    if models.get(name).generic:
        p, tm = vectors.lens_params("fisheye190", name)
        return p.vector, tm * 0.999
    return np.array([1040.0, 1036.0, 368.2, 306.1, -0.21, 0.09, 1.2e-3, -6e-4]), np.radians(35)


NAMES = models.names()


def central_difference(f, x, c, h):
    """(f(x + h e_c) − f(x − h e_c)) / 2h, the independent reference for a Jacobian column."""
    e = np.zeros_like(x)
    e[..., c] = h
    return (f(x + e) - f(x - e)) / (2 * h)


def test_every_model_has_a_case():
    for name in NAMES:
        v, tm = _case(name)
        assert v.shape == (len(models.get(name).names),) and tm > 0


def test_registry_declares_each_model_once():
    # layouts: the model's own parameters are a mask over one vector; counts as the paper names them
    assert {n: models.get(n).n_params for n in NAMES} == {"delta8": 8, "p6": 6, "p9": 9, "p23": 23}
    assert models.names(generic=True) == ("p6", "p9", "p23")
    for name in NAMES:
        m = models.get(name)
        assert m.stages[-1] == name and all(s in NAMES for s in m.stages)
        assert len(set(m.names)) == len(m.names) == len(m.mask)


@pytest.mark.parametrize("name", NAMES)
def test_duv_dX_central_differences_and_the_ray_identity(name):
    m = models.get(name)
    v, tm = _case(name)
    X = _rays(tm)
    _, dX, _ = m.project(X, v, jacobians=True)
    scale = np.abs(dX).max()
    for c in range(3):
        fd = central_difference(lambda Y: m.project(Y, v), X, c, 1e-6)
        np.testing.assert_allclose(dX[..., c], fd, rtol=0, atol=2e-7 * scale)
    # a central camera: moving a point along its own ray does not move its image
    assert np.abs(np.einsum("nij,nj->ni", dX, X)).max() <= 1e-9 * scale * np.abs(X).max()


@pytest.mark.parametrize("name", NAMES)
def test_duv_dp_central_differences(name):
    m = models.get(name)
    v, tm = _case(name)
    X = _rays(tm)
    _, _, dp = m.project(X, v, jacobians=True)
    for c in np.flatnonzero(m.mask):
        fd = central_difference(lambda w: m.project(X, w), v, c, 1e-6 * max(1.0, abs(v[c])))
        np.testing.assert_allclose(dp[..., c], fd, rtol=1e-6, atol=1e-6 * max(1.0, np.abs(fd).max()),
                                   err_msg=f"{name}: {m.names[c]}")


@pytest.mark.parametrize("name", NAMES)
def test_gauges_leave_exactly_the_free_parameters_determined(name):
    # models.py: k1 ↔ (mu, mv) for p6/p9/p23 and (l ↔ i, m ↔ j) for p23 leave rank(∂m/∂p) =
    # #params − #gauges; δ8 has none. Holding the gauge names fixed leaves full column rank.
    m = models.get(name)
    v, tm = _case(name)
    X = _rays(tm, 400)
    _, _, dp = m.project(X, v, jacobians=True)
    J = dp.reshape(-1, len(m.names))
    Jm = J[:, m.mask]
    s = np.linalg.svd(Jm / np.linalg.norm(Jm, axis=0), compute_uv=False)
    rank = int(np.sum(s > 1e-9 * s[0]))
    v_g, fixed = m.gauge(v, tm)
    assert m.n_params - rank == len(fixed) == {"delta8": 0, "p6": 1, "p9": 1, "p23": 3}[name]
    # the gauge-fixed vector is the same camera
    np.testing.assert_allclose(m.project(X, v_g), m.project(X, v), rtol=0, atol=1e-9)
    Jf = dp.reshape(-1, len(m.names))[:, m.free(fixed)]
    s = np.linalg.svd(Jf / np.linalg.norm(Jf, axis=0), compute_uv=False)
    assert m.free(fixed).sum() == rank and s[-1] > 1e-9 * s[0]


@pytest.mark.parametrize("name", [n for n in NAMES if models.get(n).generic])
def test_round_trip_through_the_backward_model_including_beyond_90_degrees(name):
    m = models.get(name)
    v, tm = _case(name)
    X = _rays(tm, theta_min=0.0)
    assert np.degrees(np.arctan2(np.hypot(X[:, 0], X[:, 1]), X[:, 2])).max() > 90
    uv = m.project(X, v)
    th, ph = compute.backproject(uv, P.Params(v), tm / 0.999, exact=True)
    ray = X / np.linalg.norm(X, axis=1, keepdims=True)
    cross = np.linalg.norm(np.cross(backward.ray(th, ph), ray), axis=1)
    assert cross.max() <= 1e-10


@pytest.mark.parametrize("name", [n for n in NAMES if not models.get(n).can_project_behind_camera])
def test_models_that_cannot_see_behind_the_camera_refuse(name):
    from kbref.errors import DomainError
    v, _ = _case(name)
    with pytest.raises(DomainError):
        models.get(name).project(np.array([[0.1, 0.0, -1.0]]), v)


def test_each_stage_chain_is_nested():
    # p6 ⊂ p9 ⊂ p23 (Section 2.2): each stage's parameters are among the next stage's
    for name in NAMES:
        m = models.get(name)
        masks = [models.get(s).mask for s in m.stages]
        for a, b in zip(masks, masks[1:]):
            assert np.all(b[a])
