"""A complete test file for another project: OpenCV's fisheye model graded by kbref's oracle.

Copy it beside your code, replace the two functions by calls to your implementation, and run
pytest. It reads only the shipped KB4 conformance files (fx, fy, cx, cy, k1..k4) through
kbref.oracle and calls only OpenCV, as your code would.
"""
import cv2
import numpy as np

from kbref import oracle


def kb4(p):
    K = np.array([[p["fx"], 0.0, p["cx"]], [0.0, p["fy"], p["cy"]], [0.0, 0.0, 1.0]])
    return K, np.array([p["k1"], p["k2"], p["k3"], p["k4"]])


def project(p, X):
    """Camera-frame points (N, 3) → pixels (N, 2); NaN where OpenCV cannot represent the ray (Z ≤ 0)."""
    K, D = kb4(p)
    out = np.full((len(X), 2), np.nan)
    front = X[:, 2] > 0
    if front.any():
        uv, _ = cv2.fisheye.projectPoints(X[front].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
        out[front] = uv.reshape(-1, 2)
    return out


def unproject(p, uv):
    """Pixels (N, 2) → rays (N, 3); NaN from θ = 90° on, which x = X/Z cannot hold (the pixels at
    exactly 90° are included, within 1e-12 of the distorted radius: one ulp decides their side)."""
    K, D = kb4(p)
    xy = cv2.fisheye.undistortPoints(uv.reshape(-1, 1, 2), K, D).reshape(-1, 2)
    theta_d = np.hypot((uv[:, 0] - p["cx"]) / p["fx"], (uv[:, 1] - p["cy"]) / p["fy"])
    r90 = (np.pi / 2) * (1 + sum(p[f"k{n}"] * (np.pi / 2) ** (2 * n) for n in (1, 2, 3, 4)))
    rays = np.column_stack([xy, np.ones(len(xy))])
    rays[theta_d >= r90 * (1 - 1e-12)] = np.nan
    return rays


def test_opencv_fisheye_projects_like_the_reference():
    oracle.assert_conforms(project, oracle.vector_files(convention="kb4"))


def test_opencv_fisheye_unprojects_like_the_reference():
    oracle.assert_conforms(unproject=unproject, vectors=oracle.vector_files(convention="kb4"))
