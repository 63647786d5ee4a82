"""Section 4.2, Eq. (19): the centroid of a projected circle — golden parity with the
toolbox, an independent Green-theorem reference, convergence, an exact analytic case."""
import numpy as np
import pytest

from kbref import compute
from kbref import conversions as cv
from kbref import centroid as C
from kbref import delta8, forward
from tests.conftest import load_golden

NAMES = ["conv9", "conv23", "fish6", "fish9", "fish23"]


def _setup(name):
    p = cv.params_from_toolbox(load_golden(f"param_{name}.txt")[0])
    g = load_golden(f"centroid_{name}.txt")
    poses = load_golden("centroid_poses_" + ("fish" if name.startswith("fish") else "conv") + ".txt")
    for pose in poses:
        rows = g[g[:, 0] == pose[0]]
        yield p, pose[4:13].reshape(3, 3), pose[13:16], rows


def test_quadrature_nodes_match_makenintmats():
    for n, fname in ((8, "makenintmats_r60_n8.txt"), (4, "makenintmats_r60_n4.txt")):
        g = load_golden(fname)                     # alpha b w, column-major over the grid
        a, r, w = C.area_nodes(60.0, n)
        ours = {(round(x, 12), round(y, 12)): z for x, y, z in zip(a, r, w)}
        for x, y, z in g:
            assert ours[(round(x, 12), round(y, 12))] == pytest.approx(z, rel=1e-14, abs=1e-15)


@pytest.mark.parametrize("name", NAMES)
def test_area_quadrature_matches_toolbox(name):
    # same 25×25 Simpson 3/8 rule as compcentroidcircle_dh: README tolerance 1e-9 px
    for p, R, t, rows in _setup(name):
        pj = lambda Xc: compute.project(Xc, p, jacobians=True)[:2]  # noqa: E731
        c8 = C.centroid_area(pj, R, t, rows[:, 1:3], 60.0, n=8)
        assert np.abs(c8 - cv.pixels_from_toolbox(rows[:, 5:7])).max() <= 1e-9
        c4 = C.centroid_area(pj, R, t, rows[:, 1:3], 60.0, n=4)
        assert np.abs(c4 - forward.affine(rows[:, 9:11], p)).max() <= 1e-9


@pytest.mark.parametrize("name", NAMES)
def test_boundary_form_matches_independent_reference(name):
    # x_ref, y_ref: the golden set's own Green-theorem reference (1024 boundary points,
    # spectral derivative), NOT the toolbox. kbref's K = 64 boundary form agrees to 1e-5 px;
    # the toolbox's n = 8 area rule is only within ~2e-4 px of it (README).
    for p, R, t, rows in _setup(name):
        cb = C.centroid_boundary(lambda X: compute.project(X, p), R, t, rows[:, 1:3], 60.0, K=64)
        ref = forward.affine(rows[:, 13:15], p)
        assert np.abs(cb - ref).max() <= 1e-5


def test_area_and_boundary_converge_to_the_same_value():
    p, R, t, rows = next(_setup("fish9"))
    X0 = rows[:, 1:3]
    pj = lambda Xc: compute.project(Xc, p, jacobians=True)[:2]  # noqa: E731
    fine_area = C.centroid_area(pj, R, t, X0, 60.0, n=64)       # 193² nodes
    b64 = C.centroid_boundary(lambda X: compute.project(X, p), R, t, X0, 60.0, K=64)
    b512 = C.centroid_boundary(lambda X: compute.project(X, p), R, t, X0, 60.0, K=512)
    assert np.abs(b64 - b512).max() < 1e-8                       # K = 64 has converged
    assert np.abs(fine_area - b512).max() < 1e-6                 # Eq. (19) ≡ Green form


def test_fronto_parallel_circle_under_a_pinhole_is_centred():
    # exact: a pinhole maps a fronto-parallel circle to a circle whose centre is the image of
    # the circle's centre, so the centroid equals the projected centre
    v = np.array([800.0, 800.0, 320.0, 240.0, 0, 0, 0, 0])
    pj = lambda Xc: delta8.project(Xc, v, jacobians=True)[:2]  # noqa: E731
    R, t = np.eye(3), np.array([0.1, -0.05, 1.0])
    X0 = np.array([[0.2, 0.1], [-0.3, 0.25], [0.0, 0.0]])
    centre = delta8.project(np.column_stack([X0, np.zeros(3)]) + t, v)
    for c in (C.centroid_area(pj, R, t, X0, 0.03, n=8),
              C.centroid_boundary(lambda X: delta8.project(X, v), R, t, X0, 0.03, K=64)):
        assert np.abs(c - centre).max() < 1e-9
    # and a tilted circle's centroid is NOT its projected centre (the bias of Section 4.2)
    from kbref.geometry import rotation_matrix
    Rt = rotation_matrix(np.array([0.8, 0.0, 0.0]))
    tilted = C.centroid_area(pj, Rt, t, X0, 0.03, n=8)
    assert np.abs(tilted - delta8.project(np.column_stack([X0, np.zeros(3)]) @ Rt.T + t, v)).max() > 0.01


def test_green_centroid_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    K = 32
    a = C.boundary_alpha(K)
    mb = np.stack([np.stack([300 + 20 * np.cos(a) + rng.normal(0, 0.5, K),
                             200 + 12 * np.sin(a) + rng.normal(0, 0.5, K)], -1)])
    c, dc = C.green_centroid(mb, jacobian=True)
    h = 1e-3                      # rational in the samples: truncation O(h²) ≪ tolerance
    for k in (0, 7, 19):
        for b in (0, 1):
            e = np.zeros_like(mb)
            e[0, k, b] = h
            fd = (C.green_centroid(mb + e) - C.green_centroid(mb - e)) / (2 * h)
            np.testing.assert_allclose(dc[0, :, k, b], fd[0], atol=1e-8)
