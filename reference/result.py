"""The result of a calibration, its file form, and the diagnosis of weak or degenerate data.

NOT IN PAPER (kbref's result format, docs/formats.md). The diagnosis follows the paper's
advice (Section 2.2: use a reduced model "to avoid over-fitting … if the control points do not
cover the whole image area"; Section 5.2: p6 from a single view).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import forward, geometry, models, params as P
from .errors import DegenerateError, InputError
from .observations import Observations

#: Fields a result file must have (``Calibration.from_json``).
REQUIRED = ("model", "params", "theta_max", "rms_px", "n_views", "n_points", "poses",
            "centroid_correction", "iterations", "termination", "converged", "wall_s", "stages")


def pose_pairs(pose_list) -> list:
    """[(w, t)] from a result's ``poses`` ([{"id", "rotation_vector", "translation"}]). NOT IN PAPER."""
    return [(np.array(d["rotation_vector"], float), np.array(d["translation"], float)) for d in pose_list]


def pose_list(view_ids, poses) -> list:
    """A result's ``poses`` from view ids and [(w, t)] (the inverse of ``pose_pairs``). NOT IN PAPER."""
    return [{"id": vid, "rotation_vector": np.asarray(w).tolist(), "translation": np.asarray(t).tolist()}
            for vid, (w, t) in zip(view_ids, poses)]


@dataclass
class Calibration:
    model: str
    params: dict
    theta_max: float | None
    rms_px: float
    n_views: int
    n_points: int
    poses: list
    centroid_correction: bool
    iterations: int
    termination: str
    converged: bool
    wall_s: float
    stages: list
    warnings: list = field(default_factory=list)
    outliers: list = field(default_factory=list)     # rejected points (reject_outliers), else empty

    @classmethod
    def from_json(cls, d: dict) -> "Calibration":
        """Read back a result written by ``to_json`` (``kbref calibrate --out``). NOT IN PAPER."""
        missing = [n for n in REQUIRED if n not in d]
        if missing:
            raise InputError(f"calibration result: missing field(s) {missing}")
        return cls(**{n: d[n] for n in REQUIRED}, warnings=list(d.get("warnings", [])),
                   outliers=list(d.get("outliers", [])))

    def to_json(self) -> dict:
        return {"model": self.model, "params": self.params, "theta_max": self.theta_max,
                "rms_px": self.rms_px, "n_views": self.n_views, "n_points": self.n_points,
                "poses": self.poses, "centroid_correction": self.centroid_correction,
                "iterations": self.iterations, "termination": self.termination,
                "converged": self.converged, "wall_s": self.wall_s, "stages": self.stages,
                "warnings": self.warnings, "outliers": self.outliers}

    # -- the camera and poses, read back once here ------------------------------------------
    @property
    def spec(self) -> models.Model:
        return models.get(self.model, "calibration result")

    @property
    def vector(self) -> np.ndarray:
        """The model's full parameter vector (23 entries for p6/p9/p23, 8 for δ8)."""
        return self.spec.vector(self.params, "calibration result: params")

    @property
    def camera(self) -> P.Params:
        """The generic camera (p6/p9/p23) as Params; InputError for δ8."""
        if not self.spec.generic:
            raise InputError(f"calibration result: model {self.model} is not a Kannala–Brandt model")
        return P.Params(self.vector)

    @property
    def pose_pairs(self) -> list:
        return pose_pairs(self.poses)

    def poses_by_id(self) -> dict:
        return dict(zip([d["id"] for d in self.poses], self.pose_pairs))


def data_theta_max(cal: Calibration, obs: Observations) -> float:
    """The largest incidence angle θ of the calibration's own data (its poses and points),
    never beyond the result's θmax. NOT IN PAPER: where a full-frame fisheye's p23 is evaluated
    beyond its data it extrapolates; errors and model differences are taken within this angle."""
    th = [forward.directions(v.object_points @ geometry.rotation_matrix(w).T + t)[0]
          for v, (w, t) in zip(obs.views, cal.pose_pairs)]
    return float(min(np.concatenate(th).max(), cal.theta_max or np.pi))


def diagnose(obs: Observations, model: str, poses, theta_nominal: float) -> list[str]:
    """Degenerate or weak geometry, found before Step 4: raises DegenerateError where the data
    cannot determine the model, returns warnings where they determine it poorly. NOT IN PAPER,
    but it follows the paper's advice (module docstring).
    """
    from . import initialization
    warnings = []
    planar = [initialization.plane_frame(v.object_points) is not None for v in obs.views]
    if len(obs.views) == 1 and planar[0] and not models.get(model).one_planar_view:
        raise DegenerateError(f"a single view of a planar target cannot determine model {model} "
                              "(the focal length trades against distance and distortion); use p6, as the "
                              "paper does for its one-view fisheye example (Section 5.2), or add views")
    # incidence angles reached by the data (initial poses)
    th = np.concatenate([forward.directions(v.object_points @ geometry.rotation_matrix(w).T + t)[0]
                         for v, (w, t) in zip(obs.views, poses)])
    if th.max() < 0.25 * theta_nominal and model in ("p9", "p23"):
        warnings.append(f"the control points reach only θ = {np.degrees(th.max()):.1f}° of the nominal "
                        f"{np.degrees(theta_nominal):.0f}°: model {model} will extrapolate beyond them; the paper "
                        "advises the reduced model p6 when the points do not cover the image")
    normals = []
    for v, (w, t), pl in zip(obs.views, poses, planar):
        if pl:
            Rp = initialization.plane_frame(v.object_points)[0]
            n = geometry.rotation_matrix(w) @ Rp[:, 2]
            normals.append(abs(n[2]))
    if len(normals) == len(obs.views) and len(normals) > 1 and min(normals) > np.cos(np.radians(5)):
        warnings.append("every view is fronto-parallel (target plane within 5° of the image plane): the focal "
                        "length is then poorly separated from the distance; tilt the target in some views")
    return warnings
