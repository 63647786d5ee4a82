"""Adapter: OpenCV ``cv::fisheye`` (KB4) — the Python wheel and Debian's C++ library.

The contract of compare/peers/base.py: ``name``, ``version()``, ``supports(p)`` → (bool, reason),
``project(p, X)`` → (N, 2) pixels, ``unproject``, and (Python) ``calibrate(obs)`` → ``PeerFit``.
Conversions come from ``kbref.conversions`` only.
"""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np

from kbref import compute
from kbref import forward, params as P
from kbref.errors import InputError

from kbref.conversions import OPENCV_FISHEYE_LIMITS, opencv_fisheye_to_p9, p9_to_opencv_fisheye
from .base import PeerFit, PeerUnavailable

HARNESS = Path(__file__).resolve().parents[2] / "build" / "kbref_ocv_harness"


def _supports(p: P.Params, X=None):
    if p.has_asymmetric:
        return False, OPENCV_FISHEYE_LIMITS[0]
    if X is not None and np.any(np.asarray(X)[..., 2] <= 0):
        return False, OPENCV_FISHEYE_LIMITS[1]
    return True, ""


class _Guarded:
    """``project`` = kbref's guard (``supports``: what KB4 cannot represent is refused) + the
    subclass's ``project_raw`` (OpenCV as it is)."""
    supports = staticmethod(_supports)

    @classmethod
    def project(cls, p: P.Params, X) -> np.ndarray:
        ok, why = _supports(p, X)
        if not ok:
            raise InputError(f"cv::fisheye cannot represent this: {why}")
        return cls.project_raw(p, X)


class OpenCVFisheyePython(_Guarded):
    name = "opencv-fisheye-python"

    @staticmethod
    def version() -> str:
        import cv2
        return cv2.__version__

    @staticmethod
    def project_raw(p: P.Params, X) -> np.ndarray:
        """``cv2.fisheye.projectPoints`` without kbref's guard (rays at or beyond 90° go in as they
        are): what OpenCV itself does with them (the behaviour atlas, compare/studies/atlas.py)."""
        import cv2
        K, D = p9_to_opencv_fisheye(p)
        X = np.ascontiguousarray(np.asarray(X, float).reshape(-1, 1, 3))
        uv, _ = cv2.fisheye.projectPoints(X, np.zeros(3), np.zeros(3), K, D)
        return uv.reshape(-1, 2)

    @staticmethod
    def unproject(p: P.Params, uv, criteria=None) -> np.ndarray:
        """Normalised (x, y) = (X/Z, Y/Z) of pixels, by ``cv2.fisheye.undistortPoints`` (its own
        termination ``criteria``, a cv2.TermCriteria tuple, when given; OpenCV's default otherwise)."""
        import cv2
        K, D = p9_to_opencv_fisheye(p)
        uv = np.ascontiguousarray(np.asarray(uv, float).reshape(-1, 1, 2))
        if criteria is None:
            return cv2.fisheye.undistortPoints(uv, K, D).reshape(-1, 2)
        return cv2.fisheye.undistortPoints(uv, K, D, criteria=criteria).reshape(-1, 2)

    @staticmethod
    def calibrate(obs, recompute_extrinsic=True, max_iter=100, eps=1e-12, K0=None) -> PeerFit:
        """``cv2.fisheye.calibrate`` on the views of ``obs``; with ``K0`` (3×3) the intrinsic guess
        is used (``CALIB_USE_INTRINSIC_GUESS``, D from zero), else OpenCV's own. Skew fixed at 0.

        Returns a PeerFit (``params``: p9 in the gauge k1 = 1; ``peer_rms_px``: OpenCV's own
        figure; ``extra["flags"]``), or raises ``cv2.error`` as OpenCV does.
        """
        import cv2
        flags = cv2.fisheye.CALIB_FIX_SKEW
        if recompute_extrinsic:
            flags |= cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC
        K_init = None
        if K0 is not None:
            flags |= cv2.fisheye.CALIB_USE_INTRINSIC_GUESS
            K_init, D_init = np.array(K0, float), np.zeros((4, 1))
        obj = [np.ascontiguousarray(v.object_points, np.float64).reshape(-1, 1, 3) for v in obs.views]
        img = [np.ascontiguousarray(v.image_points, np.float64).reshape(-1, 1, 2) for v in obs.views]
        crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, max_iter, eps)
        rms, K, D, rvecs, tvecs = cv2.fisheye.calibrate(obj, img, tuple(obs.image_size), K_init,
                                                        None if K_init is None else D_init,
                                                        flags=flags, criteria=crit)
        p = opencv_fisheye_to_p9(K, D)
        return PeerFit.measured("opencv-fisheye-python", "KB4", [K[0, 0], K[1, 1], K[0, 2], K[1, 2], *np.ravel(D)],
                                list(zip(rvecs, tvecs)), lambda Xc: compute.project(Xc, p), obs.views,
                                peer_rms_px=float(rms), params=p, extra={"flags": int(flags)})


class OpenCVFisheyeCpp(_Guarded):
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

    @classmethod
    def _header(cls, p: P.Params, n: int) -> str:
        K, D = p9_to_opencv_fisheye(p)
        vals = [K[0, 0], K[1, 1], K[0, 2], K[1, 2], *D]
        return " ".join(f"{v:.17g}" for v in vals) + f" {n}\n"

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
