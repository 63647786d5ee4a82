"""Adapter: OpenCV's standard camera model (``cv2.calibrateCamera``) with k1, k2, p1, p2.

The contract of compare/peers/base.py. OpenCV's standard model with k3 = 0 is the function of
Heikkilä's δ8 (``kbref.delta8``; parity tested in tests/test_peer_calibration.py), so the
returned camera is a δ8 vector and projects with kbref's δ8; (K, D) ↔ δ8 is
``kbref.conversions.delta8_to_opencv``.
"""
from __future__ import annotations

import numpy as np

from kbref import delta8, forward
from kbref.errors import InputError

from kbref.conversions import delta8_to_opencv, opencv_to_delta8
from .base import PeerFit

#: What OpenCV's standard model cannot represent, stated once.
LIMITS = ("a pinhole model: rays at or beyond 90° (Z <= 0) have no pixel",)


class OpenCVStandard:
    name = "opencv-standard-python"

    @staticmethod
    def version() -> str:
        import cv2
        return cv2.__version__

    @staticmethod
    def supports(v, X=None):
        if X is not None and np.any(np.asarray(X)[..., 2] <= 0):
            return False, LIMITS[0]
        return True, ""

    @classmethod
    def project(cls, v, X) -> np.ndarray:
        """``cv2.projectPoints`` of camera-frame points with the δ8 camera ``v``."""
        import cv2
        ok, why = cls.supports(v, X)
        if not ok:
            raise InputError(f"OpenCV's standard model cannot represent this: {why}")
        K, D = delta8_to_opencv(v)
        uv, _ = cv2.projectPoints(np.ascontiguousarray(np.asarray(X, float).reshape(-1, 1, 3)),
                                  np.zeros(3), np.zeros(3), K, D)
        return uv.reshape(-1, 2)

    @staticmethod
    def calibrate(obs, max_iter: int = 200, eps: float = 1e-14) -> PeerFit:
        """``cv2.calibrateCamera`` with k3 fixed at 0 (``CALIB_FIX_K3``: the four terms of δ8).
        A non-planar target needs an intrinsic guess (OpenCV's own initialisation is planar
        only): the nominal focal length and the image centre (``CALIB_USE_INTRINSIC_GUESS``).
        Returns a PeerFit whose ``intrinsics`` are δ8's vector; raises ``cv2.error`` as OpenCV does.
        """
        import cv2
        obj = [np.ascontiguousarray(v.object_points, np.float32) for v in obs.views]
        img = [np.ascontiguousarray(v.image_points, np.float32) for v in obs.views]
        flags = cv2.CALIB_FIX_K3
        if any(np.ptp(v.object_points[:, 2]) > 0 for v in obs.views):
            f = obs.nominal.focal_length_px
            K0, _ = delta8_to_opencv(delta8.initial_vector(f, forward.image_centre(obs.image_size)))
            flags |= cv2.CALIB_USE_INTRINSIC_GUESS
        else:
            K0 = None
        crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, max_iter, eps)
        rms, K, D, rvecs, tvecs = cv2.calibrateCamera(obj, img, tuple(obs.image_size), K0, None,
                                                      flags=flags, criteria=crit)
        v8 = opencv_to_delta8(K, D.ravel()[:4])
        return PeerFit.measured("opencv-standard-python", "k1,k2,p1,p2", v8, list(zip(rvecs, tvecs)),
                                lambda Xc: delta8.project(Xc, v8), obs.views, peer_rms_px=float(rms))
