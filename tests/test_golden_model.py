"""Parity with the authors' MATLAB toolbox (run under GNU Octave 7.3): forward and backward model.

Expected values: fixtures/golden/kannala_toolbox (provenance and tolerances in its README).
The toolbox's letters and pixel origin (1, 1) are converted by reference/conversions.py.
"""
import numpy as np
import pytest

from kbref import compute
from kbref import conversions as cv
from kbref import backward, forward, radial, vectors
from tests.conftest import load_golden

NAMES = ["conv9", "conv23", "fish6", "fish9", "fish23"]


def _params(name):
    return cv.params_from_toolbox(load_golden(f"param_{name}.txt")[0])


@pytest.mark.parametrize("name", NAMES)
def test_forwardproj_directions(name):
    g = load_golden(f"forwardproj_{name}.txt")              # theta phi u v
    p = _params(name)
    m = forward.project_directions(g[:, 0], g[:, 1], p)
    # README: forward projection to 1e-9 px
    assert np.abs(m - cv.pixels_from_toolbox(g[:, 2:4])).max() <= 1e-9


@pytest.mark.parametrize("name", NAMES)
def test_forward_camera_frame_points(name):
    g = load_golden(f"forward_cam_{name}.txt")              # X Y Z u v; row 1 on the axis
    p = _params(name)
    m = compute.project(g[:, :3], p)
    assert np.abs(m - cv.pixels_from_toolbox(g[:, 3:5])).max() <= 1e-9


@pytest.mark.parametrize("name", NAMES)
def test_forward_with_pose(name):
    g = load_golden(f"forward_pose_{name}.txt")             # world X Y Z u v
    pose = load_golden("pose_forward.txt")[0]               # w(3) R(9, row-major) t(3)
    R, t = pose[3:12].reshape(3, 3), pose[12:15]
    p = _params(name)
    m = compute.project(g[:, :3] @ R.T + t, p)
    assert np.abs(m - cv.pixels_from_toolbox(g[:, 3:5])).max() <= 1e-9


@pytest.mark.parametrize("name", NAMES)
def test_backproject(name):
    g = load_golden(f"backproject_{name}.txt")
    p = _params(name)
    uv = cv.pixels_from_toolbox(g[:, 1:3])
    ok = g[:, -1] == 0        # README: warn = 1 marks toolbox artefacts (fish6 principal point)
    # the toolbox's default θmax for the conventional lenses is 180° ("[]" argument);
    # kbref's own largest admissible θmax is used there (r is monotonic on [0, π]).
    tm = np.radians(110) if name.startswith("fish") else radial.stationary_theta(p.k)
    th, ph = compute.backproject(uv[ok], p, tm)
    got = np.stack([th, ph], -1)
    want = g[ok][:, 3:5]
    # README: backward θ, φ to 1e-10 rad (compared as the angle between rays: φ ranges differ)
    assert vectors.ray_angle(got, want).max() <= 1e-10
    if name.endswith("23"):
        # the first-order undistortion itself (xc, yc = invasymmetriclinear_dh): README 1e-12
        xd = forward.affine_inverse(uv[ok], p)
        np.testing.assert_allclose(xd, g[ok][:, 5:7], rtol=0, atol=1e-12)
        np.testing.assert_allclose(backward.D_inverse_taylor(xd, p, tm), g[ok][:, 7:9], rtol=0, atol=1e-12)


def test_fish6_principal_point_artefact_follows_the_paper():
    # README: the toolbox returns θ = √(−k1/k2) ≈ 5.35 rad at the principal point (warn = 1);
    # the paper's θ ∈ [0, θmax] gives θ = 0. kbref follows the paper.
    g = load_golden("backproject_fish6.txt")
    row = g[g[:, -1] == 1][0]
    p = _params("fish6")
    assert row[3] > np.pi                                   # the toolbox artefact is there
    th, _ = compute.backproject(cv.pixels_from_toolbox(row[None, 1:3]), p, np.radians(110))
    assert th[0] == pytest.approx(0.0, abs=1e-12)


def test_theta_max_against_examineradialprojection():
    # toolbox: first θ on a 0.5° grid where dr/dθ < 0 (NaN: none up to 180°). kbref's exact
    # stationary point must lie within the grid cell just before it.
    g = load_golden("examineradialprojection.txt")
    for case, (name) in zip(g[:, 0].astype(int), NAMES):
        p = _params(name)
        ours = radial.stationary_theta(p.k)
        first = g[case - 1, 2]
        if np.isnan(first):
            assert ours == np.pi
        else:
            assert first - np.radians(0.5) <= ours <= first
