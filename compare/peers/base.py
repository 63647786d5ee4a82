"""The contract every peer adapter in compare/peers/ follows, and the one result type.

An adapter wraps one peer library (OpenCV's fisheye model, OpenCV's standard model, mrcal,
kbref's Octave implementation) and offers, where the peer can:

- ``name`` and ``version()``;
- ``supports(...)`` → (bool, reason): whether the peer can represent a camera or a point set
  (the reasons are stated once, in ``kbref.conversions``);
- ``project`` / ``unproject``: kbref parameters (``kbref.params.Params``, or the peer's own
  intrinsics where no exact conversion exists) and camera-frame points or pixels in, pixels or
  rays out;
- ``calibrate(obs, …)``: kbref observations (``kbref.observations.Observations``) in, a
  ``PeerFit`` out.

Every unit and convention change goes through ``kbref.conversions``. A peer that is not
installed raises ``PeerUnavailable``; a peer's own failure is raised as the peer raised it (the
comparison turns it into an error row).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from kbref import geometry


class PeerUnavailable(RuntimeError):
    """The peer is not installed or cannot run here; callers turn this into a skip or an error row."""


def rms_per_point(project, views, poses) -> float:
    """√(mean squared pixel distance) over every point of ``views`` for a camera (``project``:
    camera-frame points → pixels) and per-view poses [(w, t)], target → camera. Every RMS in the
    tables is this figure, recomputed by kbref from what the tool returned (a peer's own figure
    can count other residuals: mrcal's has a range penalty per point)."""
    d2 = [np.sum((project(v.object_points @ geometry.rotation_matrix(np.ravel(w)).T + np.ravel(t))
                  - v.image_points) ** 2, 1)
          for v, (w, t) in zip(views, poses)]
    return float(np.sqrt(np.mean(np.concatenate(d2))))


@dataclass
class PeerFit:
    """What a peer's calibration returned, in one form for every peer.

    ``intrinsics`` are in the peer's own convention (OpenCV: fx, fy, cx, cy, k1…; mrcal: its
    lens model's vector); ``params`` is the same camera as kbref ``Params`` where the conversion
    is exact (OpenCV fisheye → p9), else None; ``project`` maps camera-frame points to pixels with
    the fitted camera; ``rms_px`` is ``rms_per_point`` of that camera and ``poses``;
    ``peer_rms_px`` the peer's own figure, for the record.
    """
    peer: str
    lensmodel: str
    intrinsics: np.ndarray
    poses: list
    project: Callable
    rms_px: float
    peer_rms_px: float = float("nan")
    params: object = None
    extra: dict = field(default_factory=dict)

    @classmethod
    def measured(cls, peer, lensmodel, intrinsics, poses, project, views, **kw) -> "PeerFit":
        """A PeerFit whose ``rms_px`` is recomputed here over ``views``."""
        poses = [(np.ravel(w).astype(float), np.ravel(t).astype(float)) for w, t in poses]
        return cls(peer, lensmodel, np.asarray(intrinsics, float), poses, project,
                   rms_per_point(project, views, poses), **kw)
