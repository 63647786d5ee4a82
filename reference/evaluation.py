"""How well a calibration describes views: per-view RMS, and views it was not fitted to.

Paper: Section 5.2 ("verified by taking an additional image of the calibration object and
solving the corresponding external camera parameters with given internal parameters. The RMS
projection error for the additional image was …"). ``heldout_fit`` is that protocol: the
camera's intrinsics fixed, only each view's pose fitted by Eq. (18), and the RMS taken over the
view's points.

NOT IN PAPER: the pose's start. Steps 2–3 with the calibrated camera itself, back-projecting
inside the result's θmax (never beyond where the fitted r(θ) stops increasing: a start there
would need a root r(θ) does not have); for δ8 (no backward model), Steps 2–3 with Step 1's p6.
"""
from __future__ import annotations

import numpy as np

from . import calibration, initialization, models, radial
from .errors import InputError, KbrefError
from .observations import Observations
from .prediction import problem_from, view_rms as rms_of_each_view
from .compute import predict
from .result import Calibration
from .solver import FitSpec, optimise


def view_rms(cal: Calibration, obs: Observations, poses) -> list[float]:
    """RMS (px) of each view of ``obs`` under the calibration's camera and the poses [(w, t)].
    NOT IN PAPER (a report)."""
    prob = problem_from(obs, cal.centroid_correction)
    return rms_of_each_view(predict(cal.spec, cal.vector, poses, prob), prob)


def seed_poses(model: str, v, obs: Observations, theta_max: float | None = None) -> list:
    """Starts for the poses of views a camera was not fitted to: Steps 2–3 (Section 4.1) with the
    camera itself inside ``theta_max`` (default: where its r(θ) stops increasing); for δ8, or when
    that fails, Steps 1–3 from the observations' nominal lens (estimated, as ``calibrate`` does,
    when the file has none). NOT IN PAPER (the paper does not say how its additional image's pose
    was started)."""
    spec = models.get(model)
    if spec.generic:
        from .params import Params
        cam = Params(v)
        tm = theta_max or radial.stationary_theta(cam.k)
        try:
            return initialization.initial_poses(obs.views, cam, tm)
        except (KbrefError, ValueError):
            pass                                          # fall back on Step 1's p6
    # Step 1 needs a nominal lens: observations without one get the same estimate calibrate makes
    # (calibration.ensure_nominal), so held-out views of such a file can be evaluated too
    return calibration.initial_parameters(calibration.ensure_nominal(obs)[0])[2]


def heldout_fit_camera(model: str, v, obs: Observations, centroid: bool, theta_max: float | None = None):
    """(RMS over all points of ``obs``, per-view RMS, fitted poses) for the camera (model, v) with
    its intrinsics fixed and one pose per view fitted (Section 5.2's protocol).
    Paper: Section 5.2."""
    from .result import check_in_front
    spec = models.get(model)
    fixed = FitSpec(spec, np.zeros(len(spec.names), bool))
    prob = problem_from(obs, centroid)
    poses = seed_poses(model, v, obs, theta_max)
    check_in_front(obs, model, poses, "the start of the held-out fit (Steps 2–3)")
    r = optimise(fixed, v, poses, prob)
    return r.rms_px, rms_of_each_view(predict(spec, r.v, r.poses, prob), prob), r.poses


def heldout_fit(cal: Calibration, obs: Observations):
    """``heldout_fit_camera`` for a calibration result. Paper: Section 5.2."""
    return heldout_fit_camera(cal.model, cal.vector, obs, cal.centroid_correction, cal.theta_max)


def evaluate(cal: Calibration, obs: Observations) -> dict:
    """Per-view RMS of ``obs`` under ``cal``: views the calibration was fitted to (matched by id)
    with its own poses, every other view by ``heldout_fit``. NOT IN PAPER (a report).

    Returns {"rms_px" of the fitted views, "heldout_rms_px" (None without held-out views),
    "per_view": [{"id", "n_points", "rms_px", "held_out"}]}.
    """
    fitted_ids = {d["id"] for d in cal.poses}
    fitted = obs.subset([v.id for v in obs.views if v.id in fitted_ids])
    other = obs.subset([v.id for v in obs.views if v.id not in fitted_ids])
    rows = {}
    rms_fit = None
    if fitted.views:
        check_fitted_poses(cal, fitted, obs.name)
        by_id = cal.poses_by_id()
        per = view_rms(cal, fitted, [by_id[v.id] for v in fitted.views])
        rows.update({v.id: (len(v.image_points), r, False) for v, r in zip(fitted.views, per)})
        n = np.array([len(v.image_points) for v in fitted.views])
        rms_fit = float(np.sqrt(np.sum(n * np.square(per)) / n.sum()))
    held = None
    if other.views:
        held, per, _ = heldout_fit(cal, other)
        rows.update({v.id: (len(v.image_points), r, True) for v, r in zip(other.views, per)})
    return {"rms_px": rms_fit, "heldout_rms_px": held,
            "per_view": [{"id": v.id, "n_points": rows[v.id][0], "rms_px": rows[v.id][1], "held_out": rows[v.id][2]}
                         for v in obs.views]}


#: ``heldout_against_previous``: p23 may be this much worse held out than its own p9 stage before
#: kbref warns (issue #26's criterion: the noise of a held-out RMS over a few views is of this order).
HELDOUT_MARGIN_PX = 0.005


def heldout_against_previous(cal: Calibration, obs: Observations) -> list[str]:
    """A warning when the calibration predicts its held-out views (those of ``obs`` it was not
    fitted to) worse, by more than ``HELDOUT_MARGIN_PX``, than the previous stage of its staged
    Step 4 (p9 for p23) does on the same views; records that stage's held-out RMS. NOT IN PAPER."""
    prev = cal.previous_stage
    fitted_ids = {d["id"] for d in cal.poses}
    other = obs.subset([v.id for v in obs.views if v.id not in fitted_ids])
    if not prev or not other.views or cal.heldout_rms_px is None:
        return []
    spec = models.get(prev["model"])
    held, _, _ = heldout_fit_camera(prev["model"], spec.vector(prev["params"]), other, cal.centroid_correction,
                                    cal.theta_max)
    prev["heldout_rms_px"] = held
    if cal.heldout_rms_px <= held + HELDOUT_MARGIN_PX:
        return []
    return [f"model {cal.model} predicts the {len(other.views)} held-out view(s) worse than its own {prev['model']} "
            f"stage: held-out RMS {cal.heldout_rms_px:.4f} px against {held:.4f} px (+{cal.heldout_rms_px - held:.4f} "
            f"px, more than {HELDOUT_MARGIN_PX} px): on these views its extra parameters fit noise, not the lens; "
            f"prefer {prev['model']}, or add views"]


def fitted_views(cal, obs: Observations, where: str | None = None) -> Observations:
    """The observations of the views a calibration result was fitted to (matched by id), in the
    order of its poses. Raises InputError naming ``where`` (default: the observations' name) and
    the views that are missing. NOT IN PAPER."""
    ids = [d["id"] for d in cal.poses]
    missing = sorted(set(ids) - {v.id for v in obs.views})
    if missing:
        raise InputError(f"{where or obs.name}: the views the result was fitted to are needed; missing {missing[:3]}")
    out = obs.subset(ids)
    out.views.sort(key=lambda v: ids.index(v.id))
    check_fitted_poses(cal, out, where or obs.name)
    if cal.spec.generic and cal.rms_px is not None:
        per = np.array(view_rms(cal, out, cal.pose_pairs))
        n = np.array([len(v.image_points) for v in out.views])
        rms = float(np.sqrt(np.sum(n * per ** 2) / n.sum()))
        if not rms <= FOREIGN_RMS_FACTOR * cal.rms_px + FOREIGN_RMS_PX:
            raise InputError(f"{where or obs.name}: not the observations the result was fitted to: under its "
                             f"parameters and poses their views give RMS {rms:.4g} px, the result says "
                             f"{cal.rms_px:.4g} px")
    return out


#: ``fitted_views``: observations whose views' RMS under the result exceeds this multiple of the
#: result's own RMS plus ``FOREIGN_RMS_PX`` are not the ones it was fitted to (issue #31: foreign
#: observations gave σ of 291–1510 px). Loose on purpose: a fit with outliers rejected has a lower
#: RMS than its views with them.
FOREIGN_RMS_FACTOR, FOREIGN_RMS_PX = 2.0, 0.5


def check_fitted_poses(cal, obs: Observations, where: str) -> None:
    """Refuse a result whose own pose of a view puts that view's target points behind the camera or
    beyond its θmax (a result edited, or not this camera's). NOT IN PAPER."""
    from . import forward, geometry
    if not cal.spec.generic:
        return
    tm = cal.theta_max if cal.theta_max is not None else np.pi
    by_id = cal.poses_by_id()
    for v in obs.views:
        w, t = by_id[v.id]
        Xc = v.object_points @ geometry.rotation_matrix(w).T + t
        zero = ~np.any(Xc != 0, axis=1)
        bad, theta = forward.beyond_theta_max(Xc[~zero], tm)
        if zero.any() or bad.size:
            what = (f"puts {bad.size} of its {len(Xc)} points beyond θmax = {np.degrees(tm):.4g}° (the farthest at "
                    f"θ = {np.degrees(theta.max()):.4g}°)" if bad.size else "puts a point at the camera centre")
            raise InputError(f"{where}: view {v.id!r}: the result's pose {what}: this pose cannot have been fitted "
                             "to these observations")
