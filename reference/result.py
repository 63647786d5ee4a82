"""The result of a calibration, its file form, and the diagnosis of weak or degenerate data.

NOT IN PAPER (kbref's result format, docs/formats.md). The diagnosis follows the paper's
advice (Section 2.2: use a reduced model "to avoid over-fitting … if the control points do not
cover the whole image area"; Section 5.2: p6 from a single view).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import forward, geometry, models, params as P
from .errors import DegenerateError, InputError, KbrefError
from .io import quote
from .observations import Observations
from .reduced import ReducedFactor

#: The data cannot determine the model when the column-scaled Jacobian of Eq. (18) — at the
#: start of Step 4, or at its solution — has a condition number above COND_REFUSE (numerically
#: rank-deficient: one view of a plane for δ8; image points on one line, mv → 0);
#: they determine it poorly above COND_WARN (one fronto-parallel view for p9). The values measured
#: on the real fixtures and on these cases are in docs/section4.md (checked against a fresh run by
#: tests/test_doc_numbers.py).
COND_REFUSE, COND_WARN = 1e10, 1e5
#: The median of |d| / σ for 2-D Gaussian residuals d (the Rayleigh distribution's median).
RAYLEIGH_MEDIAN = float(np.sqrt(2 * np.log(2)))
#: A fitted camera's two scales (mu, mv; δ8's fx, fy) must be positive and within this factor of
#: each other: real pixels are square to a few per cent, anamorphic lenses reach 2.
ASPECT_MAX = 10.0

#: Fields a result file must have (``Calibration.from_json``).
REQUIRED = ("model", "params", "theta_max", "rms_px", "n_views", "n_points", "poses",
            "centroid_correction", "iterations", "termination", "converged", "wall_s", "stages")


def _finite_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _check_fields(d: dict) -> None:
    """Every field of a result file typed as ``to_json`` writes it, else InputError naming the field
    (issue #31: wrong types reached the arithmetic as "internal errors"). NOT IN PAPER."""
    def bad(field, want, got):
        raise InputError(f"calibration result: field {field}: expected {want}, got {quote(_json_text(got))}")
    if not isinstance(d["model"], str):
        bad("'model'", "a model name", d["model"])
    if not isinstance(d["params"], dict) or not all(isinstance(k, str) and _finite_number(v) for k, v in d["params"].items()):
        bad("'params'", "an object of finite numbers", d["params"])
    if d["theta_max"] is not None and not (_finite_number(d["theta_max"]) and d["theta_max"] > 0):
        bad("'theta_max'", "a positive number of radians or null", d["theta_max"])
    for name in ("n_views", "n_points", "iterations"):
        if not (isinstance(d[name], int) and not isinstance(d[name], bool) and d[name] >= 0):
            bad(f"'{name}'", "a whole number ≥ 0", d[name])
    for name in ("centroid_correction", "converged"):
        if not isinstance(d[name], bool):
            bad(f"'{name}'", "true or false", d[name])
    if not isinstance(d["termination"], str):
        bad("'termination'", "text", d["termination"])
    for name in ("rms_px", "wall_s"):
        if not (_finite_number(d[name]) or d[name] is None):
            bad(f"'{name}'", "a finite number", d[name])
    if not isinstance(d["poses"], list):
        bad("'poses'", "a list of {id, rotation_vector, translation}", d["poses"])
    seen = set()
    for i, p in enumerate(d["poses"]):
        where = f"'poses'[{i}]"
        if not isinstance(p, dict) or not isinstance(p.get("id"), str):
            bad(where, "an object with a text id, rotation_vector and translation", p)
        for key in ("rotation_vector", "translation"):
            v = p.get(key)
            if not (isinstance(v, list) and len(v) == 3 and all(_finite_number(x) for x in v)):
                bad(f"{where}.{key}", "3 finite numbers", v)
        if p["id"] in seen:
            raise InputError(f"calibration result: field {where}: view id {quote(p['id'])} has a pose already "
                             "(two poses of one view)")
        seen.add(p["id"])
    lists = {"stages": dict, "warnings": str, "outliers": None, "held_out_views": str, "per_view": dict,
             "undetermined": dict, "priors": dict}
    for name, kind in lists.items():
        v = d.get(name, [])
        if v is None and name != "stages":                 # null: none (read as an empty list)
            continue
        if not isinstance(v, list) or (kind is not None and not all(isinstance(x, kind) for x in v)):
            bad(f"'{name}'", f"a list{' of ' + ('text' if kind is str else 'objects') if kind else ''}", v)
    for name in ("param_std",):
        v = d.get(name, {}) or {}
        if not isinstance(v, dict) or not all(isinstance(k, str) and (x is None or _finite_number(x)) for k, x in v.items()):
            bad(f"'{name}'", "an object of finite numbers (or null)", v)
    pc = d.get("param_correlation", {}) or {}
    if not isinstance(pc, dict) or (pc and not (isinstance(pc.get("names"), list) and isinstance(pc.get("matrix"), list)
                                                and all(isinstance(r, list) and all(x is None or _finite_number(x) for x in r)
                                                        for r in pc["matrix"]))):
        bad("'param_correlation'", "{\"names\": [...], \"matrix\": [[...], ...]}", pc)
    for name in ("theta_data_max", "heldout_rms_px", "noise_sigma_px", "condition_number"):
        v = d.get(name)
        if v is not None and not _finite_number(v):
            bad(f"'{name}'", "a finite number or null", v)
    for name in ("nominal_estimated", "backward_error_px", "previous_stage"):
        v = d.get(name)
        if v is not None and not isinstance(v, dict):
            bad(f"'{name}'", "an object or null", v)


def _json_text(x) -> str:
    """x as JSON text for a message (its str() when it is not JSON). NOT IN PAPER."""
    import json
    try:
        return json.dumps(x)
    except (TypeError, ValueError):
        return str(x)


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
    step4: str = "staged"                            # "staged" (kbref's) or "paper" (one LM run)
    theta_data_max: float | None = None              # largest θ of the control points (rad)
    held_out_views: list = field(default_factory=list)   # ids of the observations' views left out of the fit
    heldout_rms_px: float | None = None              # RMS on them, intrinsics fixed (evaluation.heldout_fit)
    per_view: list = field(default_factory=list)     # [{"id", "n_points", "rms_px", "held_out"}]
    noise_sigma_px: float | None = None              # σ̂ per image coordinate (uncertainty.parameter_uncertainty)
    param_std: dict = field(default_factory=dict)    # paper names → standard deviation (0: held fixed)
    param_correlation: dict = field(default_factory=dict)   # {"names", "matrix"} of the free intrinsics
    nominal_estimated: dict | None = None            # calibration.ensure_nominal's note when no nominal was given
    undetermined: list = field(default_factory=list)   # [{"parameters", "why"}] the data do not determine (undetermined())
    backward_error_px: dict | None = None            # p23: Eq. (16)'s error inside the control points' hull and over the field
    priors: list = field(default_factory=list)       # [models.Prior.to_json()]: the priors Step 4 added to Eq. (18)
    previous_stage: dict | None = None               # staged Step 4: {"model", "params"[, "heldout_rms_px"]} of the stage before the last
    condition_number: float | None = None            # of the column-scaled Jacobian of Eq. (18) at the solution (conditioning)

    @classmethod
    def from_json(cls, d: dict) -> "Calibration":
        """Read back a result written by ``to_json`` (``kbref calibrate --out``). NOT IN PAPER."""
        if not isinstance(d, dict):
            raise InputError("calibration result: expected a JSON object (kbref calibrate's result)")
        missing = [n for n in REQUIRED if n not in d]
        if missing:
            raise InputError(f"calibration result: missing field(s) {missing}")
        _check_fields(d)
        return cls(**{n: d[n] for n in REQUIRED}, warnings=list(d.get("warnings") or []),
                   outliers=list(d.get("outliers") or []), step4=d.get("step4", "staged"),
                   theta_data_max=d.get("theta_data_max"), held_out_views=list(d.get("held_out_views") or []),
                   heldout_rms_px=d.get("heldout_rms_px"), per_view=list(d.get("per_view") or []),
                   noise_sigma_px=d.get("noise_sigma_px"), param_std=dict(d.get("param_std", {}) or {}),
                   param_correlation=dict(d.get("param_correlation", {}) or {}),
                   nominal_estimated=d.get("nominal_estimated"), undetermined=list(d.get("undetermined", []) or []),
                   backward_error_px=d.get("backward_error_px"), priors=list(d.get("priors", []) or []),
                   previous_stage=d.get("previous_stage"), condition_number=d.get("condition_number"))

    def to_json(self) -> dict:
        return {"model": self.model, "params": self.params, "theta_max": self.theta_max,
                "rms_px": self.rms_px, "n_views": self.n_views, "n_points": self.n_points,
                "poses": self.poses, "centroid_correction": self.centroid_correction,
                "iterations": self.iterations, "termination": self.termination,
                "converged": self.converged, "wall_s": self.wall_s, "stages": self.stages,
                "warnings": self.warnings, "outliers": self.outliers, "step4": self.step4,
                "theta_data_max": self.theta_data_max, "held_out_views": self.held_out_views,
                "heldout_rms_px": self.heldout_rms_px, "per_view": self.per_view,
                "noise_sigma_px": self.noise_sigma_px, "param_std": self.param_std,
                "param_correlation": self.param_correlation, "nominal_estimated": self.nominal_estimated,
                "undetermined": self.undetermined, "backward_error_px": self.backward_error_px,
                "priors": self.priors, "previous_stage": self.previous_stage,
                "condition_number": self.condition_number}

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


def theta_range(views, poses) -> float:
    """The largest incidence angle θ (radians) of the control points of ``views`` under the
    poses [(w, t)]: the range of θ the data cover. NOT IN PAPER (a result reports it as
    ``theta_data_max`` beside the model's ``theta_max``)."""
    return float(max(forward.directions(v.object_points @ geometry.rotation_matrix(w).T + t)[0].max()
                     for v, (w, t) in zip(views, poses)))


def data_theta_max(cal: Calibration, obs: Observations) -> float:
    """The largest incidence angle θ of the calibration's own data (its poses and points),
    never beyond the result's θmax. NOT IN PAPER: where a full-frame fisheye's p23 is evaluated
    beyond its data it extrapolates; errors and model differences are taken within this angle."""
    return float(min(theta_range(obs.views, cal.pose_pairs), cal.theta_max or np.pi))


def conditioning(obs: Observations, model: str, v, poses, theta_max: float):
    """How well the data determine the model: the singular values of the column-scaled Jacobian
    of Eq. (18) over the free parameters (gauges fixed, ``models``) and every view's pose, at
    (v, poses), and the names of the unknowns that dominate its weakest direction.

    Returns (condition number, [(name, weight)] of the weakest direction, largest first).
    NOT IN PAPER. From the triangular factor of the reduced camera system (``reduced``), in time
    and memory linear in the views. Evaluated with projected points (circle centres): the centroid correction
    does not change which parameters the data determine. For p23 the Fourier factors are set
    to small generic values first: at i = j = 0 (the zero start) the θ-polynomials' columns
    vanish identically (errata E2), which says nothing about the data.
    """
    from . import compute
    from .prediction import jacobian_blocks, problem_from
    spec = models.get(model)
    v = np.array(v, float).copy()
    if model == "p23" and not np.any(v[P.I]) and not np.any(v[P.J]):
        v[P.I], v[P.J] = [0.02, 0.01, 0.005, 0.003], [0.01, 0.02, 0.003, 0.005]
    v, fixed = spec.gauge(v, theta_max)
    free = np.flatnonzero(spec.free(fixed))
    names = [spec.names[i] for i in free] + [f"view {vw.id!r} {c}" for vw in obs.views
                                             for c in ("w1", "w2", "w3", "t1", "t2", "t3")]
    blocks = [(A, B) for _, A, B in jacobian_blocks(spec, v, poses, problem_from(obs, False), free, compute.predict)]
    s_max, s_min, v_min = ReducedFactor(blocks, ridge=CONDITIONING_RIDGE).extreme_singular_values()
    weak = v_min ** 2
    order = np.argsort(weak)[::-1]
    return float(s_max / s_min), [(names[i], float(weak[i])) for i in order[:4]]


#: ``conditioning`` works with [J D⁻¹; ε I] (singular values √(s² + ε²), columns of unit norm so
#: s_max ≥ 1): an exactly rank-deficient J gets a condition number near 1e13·s_max, above
#: ``COND_REFUSE``, and a defined weakest direction; any s ≥ 1e-10 moves by less than 1e-6 relative.
CONDITIONING_RIDGE = 1e-13


def determined(obs: Observations, model: str, v, poses, theta_max: float, when: str, condition: list | None = None) -> list[str]:
    """Refuse (DegenerateError) when the data cannot determine the model at (v, poses) —
    ``when`` is "start" (Steps 1–3) or "solution" (after Step 4) — and return a warning when they
    determine it poorly (``COND_REFUSE``, ``COND_WARN``). The message names the unknowns of the
    weakest direction (intrinsics, or the views whose pose it moves). ``condition``, a list, gets
    the condition number appended (the result stores it). NOT IN PAPER."""
    cond, weak = conditioning(obs, model, v, poses, theta_max)
    if condition is not None:
        condition.append(float(cond))
    what = ", ".join(n for n, w in weak if w > 0.05) or weak[0][0]
    place = "at the start" if when == "start" else "at the fitted solution"
    if not cond < COND_REFUSE:
        raise DegenerateError(
            f"these {len(obs.views)} view(s) cannot determine model {model}: the Jacobian of Eq. (18) {place} is "
            f"numerically rank-deficient (condition number {cond:.2g} after column scaling); the undetermined "
            f"direction is mostly {what}. Add views of the target at other orientations, away from the camera "
            "centre" + (" (one view of a plane never determines a pinhole model's focal length)"
                        if not models.get(model).generic else "") + ", or use a model with fewer parameters")
    if cond > COND_WARN:
        return [f"model {model} is poorly determined by these views (condition number {cond:.2g} of the "
                f"column-scaled Jacobian {place}, above {COND_WARN:.0e}; the real fixtures' calibrations are far "
                f"below, docs/section4.md); the weakest direction "
                f"is mostly {what}"]
    return []


#: ``undetermined``: two free intrinsics whose correlation reaches this size trade against each other
#: at almost no cost (JY right's p23 near-gauge: corr(i3, j4) = −1.0 to six digits, corr(mu, mv) =
#: −0.9998; no p9 fit of the shipped cameras exceeds 0.9931 (Pulnix's k4, k5)).
CORR_LIMIT = 0.9995
#: ... an affine parameter whose σ exceeds this fraction of the focal length in pixels (mu, mv: of
#: itself; u0, v0: of (mu + mv)/2). The p9 fits of the shipped cameras have σ(mu)/mu ≤ 0.2 % and
#: σ(u0)/f ≤ 0.4 %; JY right's p23: σ(mv)/mv = 19 %.
AFFINE_SIGMA_REL = 0.01
#: ... a principal point that moved by more than this many of its σ from the previous stage's (Pulnix
#: p23 against p9: 101 px = 7.7 σ).
STAGE_MOVE_SIGMA = 3.0


def undetermined(spec, v, param_std: dict, param_correlation: dict, previous=None) -> list[dict]:
    """What the data leave undetermined, from the covariance at the optimum: [{"parameters": [names],
    "why": text}] for (a) pairs of free intrinsics with |correlation| ≥ ``CORR_LIMIT``, (b) an affine
    parameter (mu, mv, u0, v0) with σ above ``AFFINE_SIGMA_REL`` of the focal length, (c) for p23, a
    principal point that moved more than ``STAGE_MOVE_SIGMA`` σ from ``previous`` (its p9 stage's: the
    decentring terms trade against it; p9 against p6 moves it legitimately, the radial model changing). NOT IN PAPER: the paper reports no uncertainty; the thresholds are kbref's, stated
    with their measurements above."""
    out = []
    names = list(param_correlation.get("names", []))
    M = np.array(param_correlation.get("matrix", []) or np.zeros((0, 0)), dtype=float)
    pairs = []
    for a in range(len(names)):
        for b in range(a + 1, len(names)):
            if np.isfinite(M[a, b]) and abs(M[a, b]) >= CORR_LIMIT:
                pairs.append((abs(M[a, b]), names[a], names[b], M[a, b]))
    for _, na, nb, c in sorted(pairs, reverse=True)[:6]:
        out.append({"parameters": [na, nb], "why": f"correlation {c:+.6f}: the data trade {na} against {nb}"})
    if spec.generic:
        p = dict(zip(spec.names, v))
        f = 0.5 * (abs(p["mu"]) + abs(p["mv"]))
        for n, scale in (("mu", abs(p["mu"])), ("mv", abs(p["mv"])), ("u0", f), ("v0", f)):
            s = param_std.get(n)
            if s is not None and np.isfinite(s) and s > AFFINE_SIGMA_REL * scale:
                out.append({"parameters": [n], "why": f"σ({n}) = {s:.3g} px, {100 * s / scale:.1f} % of "
                                                      f"{'itself' if n in ('mu', 'mv') else 'the focal length'}"})
        if previous is not None and spec.name == "p23":      # the asymmetric terms absorbing the principal point
            q = dict(zip(spec.names, previous))
            for n in ("u0", "v0"):
                s, d = param_std.get(n), p[n] - q[n]
                if s and np.isfinite(s) and abs(d) > STAGE_MOVE_SIGMA * s:
                    out.append({"parameters": [n], "why": f"{n} moved {d:+.3g} px ({abs(d) / s:.1f} σ) from the "
                                                          "previous stage's"})
    return out


def undetermined_warning(model: str, found: list[dict]) -> list[str]:
    """The one warning line ``kbref calibrate`` prints for ``undetermined``'s findings. NOT IN PAPER."""
    if not found:
        return []
    names = sorted({n for f in found for n in f["parameters"]}, key=lambda n: P.NAMES.index(n) if n in P.NAMES else 99)
    return [f"model {model}: the data do not determine {', '.join(names)} (result field undetermined: "
            + "; ".join(f["why"] for f in found[:4]) + (" …" if len(found) > 4 else "") + ")"]


def check_in_front(obs: Observations, model: str, poses, stage: str) -> None:
    """For a model that cannot see behind the camera (δ8, a pinhole model): refuse, naming the
    views and the stage, when poses put control points at Z ≤ 0. NOT IN PAPER."""
    if models.get(model).can_project_behind_camera:
        return
    behind = []
    for vw, (w, t) in zip(obs.views, poses):
        Xc = vw.object_points @ geometry.rotation_matrix(w).T + t
        if np.any(Xc[:, 2] <= 0):
            behind.append((vw.id, int(np.sum(Xc[:, 2] <= 0)), float(np.degrees(forward.directions(Xc)[0].max()))))
    if behind:
        views = ", ".join(f"{vid!r} ({n} points, θ up to {th:.0f}°)" for vid, n, th in behind[:4])
        raise DegenerateError(f"model {model} is a pinhole model and cannot project points behind the camera (Z ≤ 0); "
                              f"{stage} puts them there in view(s) {views}{' …' if len(behind) > 4 else ''}: "
                              "use a Kannala–Brandt model (p6, p9, p23) for this lens")


#: ``coverage_warnings``: the data should reach this share of the nominal θmax, or the model is
#: tested only up to where they stop.
THETA_COVERAGE_WARN = 0.8


def coverage_warnings(obs: Observations, model: str, cal_theta_max, theta_data, theta_nominal: float,
                      residual_norms) -> list[str]:
    """Warnings on what a fitted camera can be trusted for. NOT IN PAPER:
    - the fitted r(θ) stops increasing below the nominal θmax: the model cannot describe the lens
      beyond (backproject refuses pixels there);
    - the control points cover much less than the lens (θ of the data below ``THETA_COVERAGE_WARN``
      of the nominal):
      the model is tested only there;
    - the RMS is far above what the median residual predicts for Gaussian noise (RMS/median > 3 ×
      √2/√(2 ln 2)): a few large residuals dominate (outliers) or the model misses distortion."""
    out = []
    if cal_theta_max is not None and cal_theta_max < theta_nominal * (1 - 1e-9):
        out.append(f"the fitted r(θ) stops increasing at θ = {np.degrees(cal_theta_max):.1f}°, below the nominal "
                   f"θmax = {np.degrees(theta_nominal):.0f}°: model {model} cannot describe the lens beyond it, and "
                   f"backproject refuses pixels there (the control points reach {np.degrees(theta_data):.1f}°; views "
                   "that reach further out are needed)")
    elif theta_data < THETA_COVERAGE_WARN * theta_nominal:
        out.append(f"the control points reach θ = {np.degrees(theta_data):.1f}° of the nominal {np.degrees(theta_nominal):.0f}°: "
                   f"model {model} is tested only up to there and extrapolates beyond (theta_data_max in the result)")
    d = np.concatenate(residual_norms)
    med = float(np.median(d))
    rms = float(np.sqrt(np.mean(d ** 2)))
    gauss = np.sqrt(2) / RAYLEIGH_MEDIAN                  # RMS / median of |d| for 2-D Gaussian noise
    if med > 0 and rms > 3 * gauss * med:
        out.append(f"the RMS ({rms:.3g} px) is {rms / med / gauss:.1f} × what the median residual ({med:.3g} px) "
                   "predicts for Gaussian noise: a few large residuals dominate (outliers: try --reject-outliers 5) "
                   "or the model misses part of the distortion")
    return out


#: ``image_coverage``: the image is cut into a grid of this many cells a side, and the corners must
#: fall in at least ``IMAGE_COVERAGE_WARN`` of the cells whose centre the lens sees before kbref stops
#: warning. mrcal's documentation asks for data over the whole imager: a model is constrained only
#: where its control points are, and the projection uncertainty grows fast outside them.
IMAGE_COVERAGE_CELLS, IMAGE_COVERAGE_WARN = 8, 0.5


def image_coverage(obs: Observations, p, theta_max) -> tuple[float, int, int]:
    """(fraction, cells with a control point, cells in the field): the share of the image the
    control points cover, on an ``IMAGE_COVERAGE_CELLS``² grid, over the cells whose centre lies
    inside the fitted camera's field (a circular fisheye's corners are outside it). NOT IN PAPER."""
    from .backward import pixels_in_field
    W, H = obs.image_size
    n = IMAGE_COVERAGE_CELLS
    cu, cv = np.meshgrid((np.arange(n) + 0.5) * W / n - 0.5, (np.arange(n) + 0.5) * H / n - 0.5)
    centres = np.stack([cu.ravel(), cv.ravel()], -1)
    try:
        seen = pixels_in_field(centres, p, theta_max, exact=False)
    except KbrefError:
        seen = np.ones(len(centres), bool)
    m = np.concatenate([vw.image_points for vw in obs.views])
    i = np.clip((m[:, 0] + 0.5) * n / W, 0, n - 1).astype(int)
    j = np.clip((m[:, 1] + 0.5) * n / H, 0, n - 1).astype(int)
    hit = np.zeros(n * n, bool)
    hit[j * n + i] = True
    k, total = int((hit & seen).sum()), int(seen.sum())
    return (k / total if total else 1.0), k, total


def check_camera(obs: Observations, model: str, v) -> None:
    """Refuse a fitted "camera" that is none: a scale (mu, mv; fx, fy) not positive, or the two
    more than ``ASPECT_MAX`` apart — what a fit to image points on one line converges to (mv → 0
    with an RMS of 1e-14 px). NOT IN PAPER."""
    spec = models.get(model)
    a, b = (("mu", "mv") if spec.generic else ("fx", "fy"))
    su, sv = v[spec.names.index(a)], v[spec.names.index(b)]
    if su > 0 and sv > 0 and 1 / ASPECT_MAX <= su / sv <= ASPECT_MAX:
        return
    flat = [vw.id for vw in obs.views
            if (lambda s: s[1] <= 1e-6 * s[0])(np.linalg.svd(vw.image_points - vw.image_points.mean(0), compute_uv=False))]
    hint = (f"; the image points of {'every view' if len(flat) == len(obs.views) else 'views ' + ', '.join(map(repr, flat[:5]))} "
            "lie on one line, which no camera's data do unless the target is seen edge-on or through the optical axis"
            if flat else "")
    raise DegenerateError(f"model {model}: the fit collapsed to {a} = {su:.3g}, {b} = {sv:.3g} (a camera has both "
                          f"positive and within a factor {ASPECT_MAX:g} of each other){hint}")


def diagnose(obs: Observations, model: str, poses, theta_nominal: float, v=None, theta_max=None) -> list[str]:
    """Degenerate or weak geometry, found before Step 4: raises DegenerateError where the data
    cannot determine the model, returns warnings where they determine it poorly. NOT IN PAPER,
    but it follows the paper's advice (module docstring). Decided by measurement: the
    conditioning of the actual problem at the start (``conditioning``, ``COND_REFUSE``,
    ``COND_WARN``), given the start ``v`` and θmax of Step 1.
    """
    from . import initialization
    warnings = []
    for vw in obs.views:
        spread = np.linalg.norm(vw.image_points - vw.image_points.mean(axis=0), axis=1).max()
        if spread < 1e-6:
            raise DegenerateError(f"view {vw.id!r}: its {len(vw.image_points)} image points coincide (spread "
                                  f"{spread:.2g} px): a view must see the target's points apart")
    planar = [initialization.plane_frame(v_.object_points) is not None for v_ in obs.views]
    if v is not None:
        warnings += determined(obs, model, v, poses, theta_max, "start")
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
    if all(planar) and len(obs.views) < MIN_PLANAR_VIEWS:
        warnings.append(f"only {len(obs.views)} view(s) of a planar target: its distortion terms are then barely "
                        f"determined (Zhang: each view of a plane gives two constraints on the intrinsics); use at "
                        f"least {MIN_PLANAR_VIEWS}, at different orientations")
    warnings += duplicate_views(obs)
    return warnings


#: ``diagnose``: fewer views than this of a planar target are warned about (a non-planar target,
#: Heikkilä's Cosmicar, determines the model from one view). NOT IN PAPER.
MIN_PLANAR_VIEWS = 3


def duplicate_views(obs: Observations) -> list[str]:
    """A warning naming views whose image points and target points are the same as an earlier
    view's: a repeated view counts its points twice, and shrinks every σ as if it were new data
    (six copies: by √6). NOT IN PAPER."""
    seen, pairs = {}, []
    for vw in obs.views:
        key = (np.asarray(vw.image_points, float).tobytes(), np.asarray(vw.object_points, float).tobytes())
        if key in seen:
            pairs.append((seen[key], vw.id))
        else:
            seen[key] = vw.id
    if not pairs:
        return []
    shown = ", ".join(f"{b!r} repeats {a!r}" for a, b in pairs[:4]) + (" …" if len(pairs) > 4 else "")
    return [f"{len(pairs)} view(s) repeat an earlier view exactly ({shown}): a repeated view is no new data, "
            "yet counts as such in the fit and its uncertainty; remove the copies"]
