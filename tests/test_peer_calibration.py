"""Calibrations by the peers, run in this session on the same observations as kbref:
OpenCV cv::fisheye (KB4 ≡ p9) and mrcal LENSMODEL_OPENCV4 (≡ δ8). Every RMS is recomputed
per point from the parameters each tool returns."""
import numpy as np
import pytest

from kbref import compute
from kbref.compare.peers.mrcal_models import Mrcal
from kbref.compare.peers.opencv_fisheye import OpenCVFisheyePython
from kbref import calibration, delta8, forward, geometry, observations, params as P
from tests.conftest import ROOT

OBS = ROOT / "fixtures" / "observations"


def _rms_p9(obs, p, rvecs, tvecs):
    d2 = [np.sum((compute.project(v.object_points @ geometry.rotation_matrix(w).T + t, p) - v.image_points) ** 2, 1)
          for v, w, t in zip(obs.views, rvecs, tvecs)]
    return float(np.sqrt(np.mean(np.concatenate(d2))))


@pytest.fixture(scope="module")
def jy():
    return observations.load(OBS / "opencv-jy-left.json")


@pytest.mark.slow
def test_opencv_fisheye_calibrate_reaches_kbref_p9_minimum(jy):
    r = OpenCVFisheyePython.calibrate(jy, recompute_extrinsic=True, max_iter=200, eps=1e-14)
    ours = calibration.calibrate(jy, "p9")
    # the RMS recomputed here, independently of the adapter's own figure
    rms_cv = _rms_p9(jy, r.params, *zip(*r.poses))
    assert abs(rms_cv - ours.rms_px) <= 1e-6 and abs(r.rms_px - rms_cv) <= 1e-12
    # parameters equal after conversion: compare the gauge-free k·mu, u0, v0
    q = ours.camera
    np.testing.assert_allclose(r.params.k * r.params.mu, q.k * q.mu, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose([r.params.u0, r.params.v0], [q.u0, q.v0], atol=1e-5)


@pytest.mark.slow
def test_opencv_without_recompute_extrinsic_stays_far_off(jy):
    # the known pitfall: without CALIB_RECOMPUTE_EXTRINSIC the first-guess poses are kept
    r = OpenCVFisheyePython.calibrate(jy, recompute_extrinsic=False, max_iter=200, eps=1e-14)
    assert _rms_p9(jy, r.params, *zip(*r.poses)) > 10


def test_mrcal_opencv4_projection_parity():
    v = np.array([1040.0, 1036.0, 368.2, 306.1, -0.21, 0.09, 1.2e-3, -6e-4])
    rng = np.random.default_rng(0)
    X = np.column_stack([rng.uniform(-0.5, 0.5, (2000, 2)), rng.uniform(0.8, 3, 2000)])
    assert np.abs(Mrcal.project("LENSMODEL_OPENCV4", v, X) - delta8.project(X, v)).max() <= 1e-9


@pytest.mark.parametrize("fixture", ["heikkila-cosmicar", "heikkila-pulnix"])
def test_mrcal_opencv4_calibration_reaches_kbref_delta8(fixture):
    obs = observations.load(OBS / f"{fixture}.json")
    ours = calibration.calibrate(obs, "delta8", centroid_correction=False)
    v = ours.vector
    # seed mrcal away from our optimum (1 % on the intrinsics) and let it converge
    r = Mrcal.calibrate(obs, "LENSMODEL_OPENCV4", v * np.array([1.01, 0.99, 1.01, 0.99, 1, 1, 1, 1]), ours.pose_pairs)
    assert abs(r.rms_px - ours.rms_px) <= 1e-6


def test_opencv_standard_calibration_reaches_kbref_delta8():
    # OpenCV's standard model with k3 = 0 is δ8's function (mathematics; projection parity in
    # tests/test_opencv_parity.py style below): on the same planar views both reach one minimum
    from kbref.compare.peers.opencv_standard import OpenCVStandard
    obs = observations.load(OBS / "heikkila-pulnix.json")
    ours = calibration.calibrate(obs, "delta8", centroid_correction=False)
    r = OpenCVStandard.calibrate(obs)
    assert abs(r.rms_px - ours.rms_px) <= 1e-6
    rng = np.random.default_rng(1)
    X = np.column_stack([rng.uniform(-0.4, 0.4, (500, 2)), rng.uniform(0.8, 3, 500)])
    assert np.abs(OpenCVStandard.project(r.intrinsics, X) - delta8.project(X, r.intrinsics)).max() <= 1e-9
