"""Adapter: OpenCV ``cv::fisheye`` (KB4) — the Python wheel and Debian's C++ library.

Contract (shared by every adapter in compare/): ``name``, ``version()``, ``supports(p)`` →
(bool, reason), ``project(p, X)`` → (N, 2) pixels, and, where the peer can, ``unproject``
and ``calibrate``. Conversions come from ``compare.conversions`` only.
"""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np

from reference import params as P
from reference.errors import InputError

from .conversions import OPENCV_FISHEYE_LIMITS, opencv_fisheye_to_p9, p9_to_opencv_fisheye

HARNESS = Path(__file__).resolve().parent.parent / "build" / "kbref_ocv_harness"


class PeerUnavailable(RuntimeError):
    """The peer is not installed or cannot run here; callers turn this into a skip or an error row."""


def _supports(p: P.Params, X=None):
    if p.has_asymmetric:
        return False, OPENCV_FISHEYE_LIMITS[0]
    if X is not None and np.any(np.asarray(X)[..., 2] <= 0):
        return False, OPENCV_FISHEYE_LIMITS[1]
    return True, ""


class OpenCVFisheyePython:
    name = "opencv-fisheye-python"

    @staticmethod
    def version() -> str:
        import cv2
        return cv2.__version__

    supports = staticmethod(_supports)

    @classmethod
    def project(cls, p: P.Params, X) -> np.ndarray:
        ok, why = _supports(p, X)
        if not ok:
            raise InputError(f"cv::fisheye cannot represent this: {why}")
        return cls.project_raw(p, X)

    @staticmethod
    def project_raw(p: P.Params, X) -> np.ndarray:
        """``cv2.fisheye.projectPoints`` without kbref's guard (rays at or beyond 90° go in as they
        are): what OpenCV itself does with them (the behaviour atlas, compare/atlas.py)."""
        import cv2
        K, D = p9_to_opencv_fisheye(p)
        X = np.ascontiguousarray(np.asarray(X, float).reshape(-1, 1, 3))
        uv, _ = cv2.fisheye.projectPoints(X, np.zeros(3), np.zeros(3), K, D)
        return uv.reshape(-1, 2)

    @staticmethod
    def unproject(p: P.Params, uv) -> np.ndarray:
        """Normalised (x, y) = (X/Z, Y/Z) of pixels, by ``cv2.fisheye.undistortPoints``."""
        import cv2
        K, D = p9_to_opencv_fisheye(p)
        uv = np.ascontiguousarray(np.asarray(uv, float).reshape(-1, 1, 2))
        return cv2.fisheye.undistortPoints(uv, K, D).reshape(-1, 2)

    @staticmethod
    def calibrate(object_points, image_points, image_size, recompute_extrinsic=True,
                  max_iter=100, eps=1e-12, K0=None):
        """``cv2.fisheye.calibrate`` on per-view (N, 3) / (N, 2) arrays; with ``K0`` (3×3) the
        intrinsic guess is used (``CALIB_USE_INTRINSIC_GUESS``, D from zero), else OpenCV's own.

        Returns a dict: params (p9, gauge k1 = 1), rms_px (OpenCV's own figure), rvecs, tvecs,
        flags; or raises ``cv2.error`` as OpenCV does.
        """
        import cv2
        flags = cv2.fisheye.CALIB_FIX_SKEW
        if recompute_extrinsic:
            flags |= cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC
        K_init = None
        if K0 is not None:
            flags |= cv2.fisheye.CALIB_USE_INTRINSIC_GUESS
            K_init, D_init = np.array(K0, float), np.zeros((4, 1))
        obj = [np.ascontiguousarray(o, np.float64).reshape(-1, 1, 3) for o in object_points]
        img = [np.ascontiguousarray(i, np.float64).reshape(-1, 1, 2) for i in image_points]
        crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, max_iter, eps)
        rms, K, D, rvecs, tvecs = cv2.fisheye.calibrate(obj, img, tuple(image_size), K_init,
                                                        None if K_init is None else D_init,
                                                        flags=flags, criteria=crit)
        return {"params": opencv_fisheye_to_p9(K, D), "rms_opencv": float(rms),
                "rvecs": [np.asarray(r).ravel() for r in rvecs],
                "tvecs": [np.asarray(t).ravel() for t in tvecs], "flags": int(flags)}


class OpenCVFisheyeCpp:
    """The same model through Debian's libopencv (C++), via build/kbref_ocv_harness."""
    name = "opencv-fisheye-cpp"

    @staticmethod
    def _run(mode: str, text: str = "") -> str:
        if not HARNESS.exists():
            raise PeerUnavailable(f"{HARNESS} is not built (run `make setup`)")
        r = subprocess.run([str(HARNESS), mode], input=text, capture_output=True, text=True)
        if r.returncode != 0:
            raise PeerUnavailable(f"{HARNESS.name} {mode} failed: {r.stderr.strip()}")
        return r.stdout

    @classmethod
    def version(cls) -> str:
        return cls._run("version").strip()

    supports = staticmethod(_supports)

    @classmethod
    def _header(cls, p: P.Params, n: int) -> str:
        K, D = p9_to_opencv_fisheye(p)
        vals = [K[0, 0], K[1, 1], K[0, 2], K[1, 2], *D]
        return " ".join(f"{v:.17g}" for v in vals) + f" {n}\n"

    @classmethod
    def project(cls, p: P.Params, X) -> np.ndarray:
        ok, why = _supports(p, X)
        if not ok:
            raise InputError(f"cv::fisheye cannot represent this: {why}")
        return cls.project_raw(p, X)

    @classmethod
    def project_raw(cls, p: P.Params, X) -> np.ndarray:
        """``cv::fisheye::projectPoints`` without kbref's guard (see the Python adapter)."""
        X = np.asarray(X, float).reshape(-1, 3)
        body = "".join(f"{a:.17g} {b:.17g} {c:.17g}\n" for a, b, c in X)
        out = cls._run("project", cls._header(p, len(X)) + body)
        return np.array(out.split(), float).reshape(-1, 2)

    @classmethod
    def unproject(cls, p: P.Params, uv) -> np.ndarray:
        uv = np.asarray(uv, float).reshape(-1, 2)
        body = "".join(f"{a:.17g} {b:.17g}\n" for a, b in uv)
        out = cls._run("undistort", cls._header(p, len(uv)) + body)
        return np.array(out.split(), float).reshape(-1, 2)


def available_cpp() -> bool:
    return HARNESS.exists() and shutil.which(str(HARNESS)) is not None
