"""The reduced camera system (issue #28): the triangular factor answers every question the dense
Jacobian of Eq. (18) answered — extreme singular values, the weakest direction, the intrinsics'
covariance, a propagated covariance with the poses' share — to rounding, with the dense
matrices built here as the oracle (mathematics: RᵀR = D⁻¹JᵀJD⁻¹)."""
import numpy as np
import pytest

from kbref import calibration, compute, geometry, models, reduced, result, uncertainty
from kbref.prediction import jacobian_blocks, problem_from
from tests.conftest import ROOT


def _dense(blocks, prior_row=None):
    """J (2N (+1), n_a + 6V): the intrinsics' columns, then each view's pose columns."""
    na, V = blocks[0][0].shape[1], len(blocks)
    rows = sum(len(A) for A, _ in blocks) + (prior_row is not None)
    J = np.zeros((rows, na + 6 * V))
    r = 0
    for j, (A, B) in enumerate(blocks):
        J[r:r + len(A), :na], J[r:r + len(A), na + 6 * j:na + 6 * j + 6] = A, B
        r += len(A)
    if prior_row is not None:
        J[r, :na] = prior_row
    return J


def _blocks(fixture, model, views=None):
    from kbref.compare.common.experiments import load_fixture
    obs = load_fixture(fixture)
    if views:
        obs = obs.subset([v.id for v in obs.views[:views]])
    c = calibration.calibrate(obs, model)
    spec = models.get(model)
    v, fixed = spec.gauge(c.vector, c.theta_max)
    free = np.flatnonzero(spec.free(fixed))
    prior = uncertainty.result_prior(c)
    bl = [(A, B) for _, A, B in jacobian_blocks(spec, v, c.pose_pairs, problem_from(obs, False), free, compute.predict)]
    return bl, (None if prior is None else prior.gradient(v)[free])


@pytest.mark.parametrize("fixture,model", [("opencv-jy-left", "p9"), ("opencv-jy-right", "p23")])
def test_reduced_factor_equals_the_dense_jacobian(fixture, model):
    bl, g = _blocks(fixture, model)
    assert model != "p23" or g is not None                      # p23 carries its aspect prior row
    J = _dense(bl, g)
    d = np.linalg.norm(J, axis=0)
    U, s, Vt = np.linalg.svd(J / d, full_matrices=False)
    F = reduced.ReducedFactor(bl, g)
    x = np.random.default_rng(0).normal(size=J.shape[1])
    np.testing.assert_allclose(F.rmatvec(F.matvec(x)), (J / d).T @ ((J / d) @ x), rtol=0, atol=1e-12 * np.abs(x).sum())
    s_max, s_min, v_min = F.extreme_singular_values()
    assert abs(s_max / s[0] - 1) < 1e-12 and abs(s_min / s[-1] - 1) < 1e-9
    assert abs(abs(v_min @ Vt[-1]) - 1) < 1e-9
    # (JᵀJ)⁻¹ from the SVD of J (κ, not κ², of precision): the intrinsics' block and a propagation
    inv = (Vt.T / s ** 2) @ Vt / np.outer(d, d)
    na = bl[0][0].shape[1]
    np.testing.assert_allclose(F.intrinsics_inverse(), inv[:na, :na], rtol=1e-7, atol=0)
    G = np.random.default_rng(1).normal(size=(7, 2, J.shape[1]))
    np.testing.assert_allclose(F.quadratic(G), np.einsum("mik,kl,mjl->mij", G, inv, G), rtol=1e-7)


def test_a_rank_deficient_jacobian_is_found_and_named():
    # mathematics: a gauge left free (two intrinsic columns proportional) has s_min = 0; with the
    # ridge ε the factor gives s_min ≈ ε and the weakest direction on those two columns
    bl, _ = _blocks("opencv-jy-left", "p9", views=6)
    bl = [(np.column_stack([A, 2.5 * A[:, 0]]), B) for A, B in bl]
    F = reduced.ReducedFactor(bl, ridge=result.CONDITIONING_RIDGE)
    s_max, s_min, v_min = F.extreme_singular_values()
    assert s_max / s_min > result.COND_REFUSE
    na = bl[0][0].shape[1]
    assert v_min[0] ** 2 + v_min[na - 1] ** 2 > 0.99
    # its intrinsics' pseudo-inverse is a PSD generalised inverse of the Schur complement (S P S = S)
    J = _dense(bl)
    d = np.linalg.norm(J, axis=0)
    N = (J / d).T @ (J / d)
    Na, W, Vb = N[:na, :na], N[:na, na:], N[na:, na:]
    S = Na - W @ np.linalg.solve(Vb, W.T)
    Pn = reduced.ReducedFactor(bl).intrinsics_inverse() * np.outer(d[:na], d[:na])
    assert np.linalg.eigvalsh(0.5 * (Pn + Pn.T)).min() >= -1e-9 * np.abs(Pn).max()
    assert np.abs(S @ Pn @ S - S).max() <= 1e-6 * np.abs(S).max()


def test_boards_propagation_equals_finite_differences_of_its_definition():
    # the "boards" σ_uv of a direction: its gradient over every unknown (intrinsics and each pose)
    # by central differences of moved_points + projection (the definition, module docstring of
    # uncertainty.projection_std), and the dense (JᵀJ)⁻¹: the expected value
    from kbref.compare.common.experiments import load_fixture
    obs = load_fixture("opencv-jy-left")
    obs = obs.subset([v.id for v in obs.views[:5]])
    cal = calibration.calibrate(obs, "p9")
    spec = models.get("p9")
    prob = problem_from(obs, False)
    cov = uncertainty.covariance(spec, cal.vector, cal.pose_pairs, prob, cal.theta_max)
    free = cov["free"]
    th, ph = np.radians([5.0, 40.0, 70.0]), np.radians([0.0, 100.0, 230.0])
    X = np.column_stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
    poses0 = cal.pose_pairs

    def pixels(x):
        v = cal.vector.copy()
        v[free] = x[:len(free)]
        q = x[len(free):].reshape(-1, 6)
        poses = [(p[:3], p[3:]) for p in q]
        return compute.model_project(spec, uncertainty.moved_points(X, poses0, poses, True), v)

    x0 = np.concatenate([cal.vector[free]] + [np.concatenate([w, t]) for w, t in poses0])
    G = np.zeros((len(X), 2, len(x0)))
    for k in range(len(x0)):
        h = 1e-6 * max(1.0, abs(x0[k]))
        e = np.zeros_like(x0)
        e[k] = h
        G[:, :, k] = (pixels(x0 + e) - pixels(x0 - e)) / (2 * h)
    bl = jacobian_blocks(spec, cal.vector, poses0, prob, free, compute.predict)
    J = _dense([(A, B) for _, A, B in bl])
    _, s, Vt = np.linalg.svd(J, full_matrices=False)
    C = cov["sigma"] ** 2 * (Vt.T / s ** 2) @ Vt
    expected = np.sqrt(np.einsum("nik,kl,nil->n", G, C, G))
    got = uncertainty.projection_std(spec, cal.vector, poses0, cov, X, "boards")
    np.testing.assert_allclose(got, expected, rtol=1e-5)
    # "camera": the intrinsics' columns only
    Ga = G[:, :, :len(free)]
    expected_cam = np.sqrt(np.einsum("nik,kl,nil->n", Ga, C[:len(free), :len(free)], Ga))
    np.testing.assert_allclose(uncertainty.projection_std(spec, cal.vector, poses0, cov, X, "camera"), expected_cam, rtol=1e-5)
    # and moved_points is the identity when the poses do not change
    np.testing.assert_allclose(uncertainty.moved_points(X, poses0, poses0, True), X, atol=1e-15)
