"""kbref p6/p9 against OpenCV's cv::fisheye run in this test session (Python 4.10 wheel and
Debian's C++ 4.6 through build/kbref_ocv_harness), on the conformance points with θ < 90°."""
import json

import numpy as np
import pytest

from kbref import compute
from kbref import conversions as cv
from kbref.compare.peers.opencv_fisheye import OpenCVFisheyeCpp, OpenCVFisheyePython
from kbref import backward, forward, vectors
from tests.conftest import CONFORMANCE

CASES = [n for n, _, m, _ in vectors.all_cases() if m in ("p6", "p9")]      # KB4 files too


def _case(name):
    case = json.loads((CONFORMANCE / f"{name}.json").read_text())
    p = vectors.case_params(case)
    X = np.array(case["points"])
    theta, _ = forward.directions(X)
    keep = theta < np.radians(89.9)
    return case, p, X[keep], np.array(case["pixels"])[keep]


@pytest.mark.parametrize("peer", [OpenCVFisheyePython, OpenCVFisheyeCpp], ids=lambda c: c.name)
@pytest.mark.parametrize("name", CASES)
def test_projection_parity(peer, name):
    _, p, X, uv = _case(name)
    got = peer.project(p, X)
    assert np.abs(got - uv).max() <= 1e-9          # the parity bound


def test_cpp_harness_is_debians_opencv():
    assert OpenCVFisheyeCpp.version().startswith("4.6")


def test_conversion_round_trip():
    p, _ = vectors.lens_params("wideangle", "p9")
    K, D = cv.p9_to_opencv_fisheye(p)
    q = cv.opencv_fisheye_to_p9(K, D)              # gauge k1 = 1: a different vector, same camera
    X = vectors.sample_points(np.radians(70), 1)
    np.testing.assert_allclose(compute.project(X, q), compute.project(X, p), atol=1e-9)


def test_what_cannot_convert_is_refused():
    p23, _ = vectors.lens_params("fisheye190", "p23")
    ok, why = OpenCVFisheyePython.supports(p23)
    assert not ok and "asymmetric" in why
    p9, _ = vectors.lens_params("fisheye190", "p9")
    ok, why = OpenCVFisheyePython.supports(p9, np.array([[0.1, 0, -1.0]]))
    assert not ok and "90°" in why


def test_undistort_points_agrees_below_90_degrees():
    # not a parity bound (OpenCV iterates a fixed number of times): report-level agreement
    p, tm = vectors.lens_params("fisheye180", "p9")
    th = np.radians([10.0, 30.0, 60.0])
    ph = np.array([0.3, 1.2, -2.0])
    uv = forward.project_directions(th, ph, p)
    xy = OpenCVFisheyePython.unproject(p, uv)
    theta_cv = np.arctan(np.hypot(xy[:, 0], xy[:, 1]))
    assert np.abs(theta_cv - th).max() < 1e-6
