"""A complete test file for another project: OpenCV's fisheye model graded by kbref's oracle.

Copy it beside your code, replace the two functions by calls to your implementation, and run
pytest. It reads only the shipped KB4 conformance files (fx, fy, cx, cy, k1..k4) through
kbref.oracle and calls only OpenCV, as your code would.
"""
import cv2
import numpy as np
import pytest

from kbref import oracle

FILES = oracle.vector_files(convention="kb4")
# OpenCV's undistortPoints clips the distorted radius θd at π/2 (fisheye.cpp: "clip values so we
# still get plausible results"): its rays are wrong where a lens's θd passes π/2 inside the field,
# as in the radius85 files. A known upstream bug, kept as a strict xfail so a fix shows.
CLIPPED = [f for f in FILES if f.name.startswith("radius85")]


def kb4(p):
    K = np.array([[p["fx"], 0.0, p["cx"]], [0.0, p["fy"], p["cy"]], [0.0, 0.0, 1.0]])
    return K, np.array([p["k1"], p["k2"], p["k3"], p["k4"]])


def project(p, X):
    """Camera-frame points (N, 3) → pixels (N, 2); NaN where OpenCV cannot take the point (Z ≤ 0)."""
    K, D = kb4(p)
    out = np.full((len(X), 2), np.nan)
    front = X[:, 2] > 0
    if front.any():
        uv, _ = cv2.fisheye.projectPoints(X[front].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
        out[front] = uv.reshape(-1, 2)
    return out


def unproject(p, uv):
    """Pixels (N, 2) → rays (N, 3) through the plane Z = 1, for every pixel: what OpenCV returns for
    pixels of rays at or beyond 90° is not graded under domain="front"."""
    K, D = kb4(p)
    xy = cv2.fisheye.undistortPoints(uv.reshape(-1, 1, 2), K, D).reshape(-1, 2)
    return np.column_stack([xy, np.ones(len(xy))])


def test_opencv_fisheye_projects_like_the_reference():
    oracle.assert_conforms(project, FILES, domain="front")


def test_opencv_fisheye_unprojects_like_the_reference():
    oracle.assert_conforms(unproject=unproject, vectors=[f for f in FILES if f not in CLIPPED], domain="front")


@pytest.mark.xfail(strict=True, reason="cv::fisheye::undistortPoints clips θd at π/2")
def test_opencv_fisheye_unprojects_where_the_distorted_radius_passes_pi_2():
    oracle.assert_conforms(unproject=unproject, vectors=CLIPPED, domain="front")
