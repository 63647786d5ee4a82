"""What the experiments in compare/paper/ and compare/studies/ share: fixture paths, the
train/held-out split, the held-out RMS, and the measures that compare two cameras.

NOT IN PAPER, except where a function says so. Experiments import these public names and
nothing private of each other.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from kbref import compute
from kbref import backward, calibration, forward, geometry, observations, params as P
from kbref.observations import Observations
from kbref.prediction import problem_from
from kbref.compute import predict

ROOT = Path(__file__).resolve().parents[2]
OBSERVATIONS = ROOT / "fixtures" / "observations"

#: The real cameras of the comparison and the studies: (label, fixture, wide-angle).
CAMERAS = [("Cosmicar (Heikkilä)", "heikkila-cosmicar", False), ("Pulnix (Heikkilä)", "heikkila-pulnix", False),
           ("Bouguet calib_example", "bouguet-detected", False), ("OpenCV JY left", "opencv-jy-left", True),
           ("OpenCV JY right", "opencv-jy-right", True), ("BabelCalib OV", "babelcalib-ov", True)]
QUICK_CAMERAS = ("heikkila-cosmicar", "opencv-jy-left")



def load_fixture(name: str) -> Observations:
    """``fixtures/observations/<name>.json``."""
    return observations.load(OBSERVATIONS / f"{name}.json")


#: ``split_views``' default: with at least ``DEFAULT_MIN_VIEWS`` views and no held-out views given,
#: every ``DEFAULT_HELD_OUT_EVERY``-th view is held out (``kbref.observations.every_kth``: by id, the
#: rule ``kbref calibrate --held-out-every 5`` applies).
DEFAULT_HELD_OUT_EVERY, DEFAULT_MIN_VIEWS = 5, 6


def split_views(obs: Observations, held_out_ids=None):
    """(train, test) Observations. Default: every 5th view by id held out when there are ≥ 6 views
    (``DEFAULT_HELD_OUT_EVERY``); otherwise no held-out views (NOT IN PAPER: the paper took one
    additional image)."""
    from kbref.observations import every_kth
    if held_out_ids is None:
        held_out_ids = (every_kth([v.id for v in obs.views], DEFAULT_HELD_OUT_EVERY)
                        if len(obs.views) >= DEFAULT_MIN_VIEWS else [])
    test = [v.id for v in obs.views if v.id in set(held_out_ids)]
    train = [v.id for v in obs.views if v.id not in set(test)]
    return obs.subset(train), (obs.subset(test) if test else None)


def heldout_rms(model: str, v, obs: Observations, centroid: bool, theta_max: float | None = None) -> float:
    """RMS on held-out views: the intrinsics ``v`` of ``model`` fixed, only each view's pose
    fitted (``kbref.evaluation.heldout_fit_camera``, the paper's "additional image" protocol
    of Section 5.2 — the same code as ``kbref calibrate`` and ``kbref evaluate``)."""
    from kbref.evaluation import heldout_fit_camera
    return heldout_fit_camera(model, v, obs, centroid, theta_max)[0]


def residuals(obs: Observations, cal):
    """Per view, (measured − modelled) residual vectors (px) and the modelled points."""
    prob = problem_from(obs, cal.centroid_correction)
    pred = predict(cal.spec, cal.vector, cal.pose_pairs, prob)
    return [m - p for m, p in zip(prob.m, pred)], pred


def asymmetric_shift_px(p: P.Params, uv, theta_max):
    """The paper's asymmetric distortion Δr u_r + Δt u_φ (Eqs. 8–10, ``forward.shift``) of a
    camera at pixels uv, in pixels: each pixel back-projected exactly, the shift s(θ, φ) scaled by
    (mu, mv). Paper: the quantity of Figs. 3(a) and 5(a). Returns (N, 2)."""
    th, ph = compute.backproject(uv, p, theta_max, exact=True)
    return forward.shift(th, ph, p) * np.array([p.mu, p.mv])


def beyond_p9(p: P.Params, uv, theta_max):
    """The asymmetric distortion a radially symmetric model cannot absorb, at pixels uv:
    uv − P_p9(P_p23⁻¹(uv)) with p9 the best p9 fit to p23 at those rays (errata E7: the raw
    Δr u_r + Δt u_φ is dominated by a near-gauge). Returns (N, 2) pixels. Used by Figs. 3, 5."""
    th, ph = compute.backproject(uv, p, theta_max, exact=True)
    p9 = calibration.fit_to_directions(th, ph, uv, p, "p9")
    return uv - forward.project_directions(th, ph, p9)


def _rotation_fitted_errors(project_est, uv, rays):
    """|project_est(R rays) − uv| per pixel after the rotation R best aligning the two camera
    frames (as mrcal's projection_diff does)."""
    from scipy.optimize import least_squares

    def resid(w):
        return (project_est(rays @ geometry.rotation_matrix(w).T) - uv).ravel()
    sol = least_squares(resid, np.zeros(3), method="lm")
    return np.hypot(*resid(sol.x).reshape(-1, 2).T)


def field_error(project_est, p_true: P.Params, theta_limit: float, image_size, n: int = 41) -> float:
    """Largest pixel distance, over an n × n grid of the image's pixels in the field up to
    θ_limit (``backward.pixels_in_field``), between a pixel and where the fitted camera
    ``project_est`` (camera-frame points → pixels) projects the ray the true camera ``p_true``
    back-projects from it (exact inverse), after the best rotation between the frames."""
    uv, rays = backward.grid_rays(image_size, p_true, theta_limit, n, backproject_fn=compute.backproject)
    return float(np.max(_rotation_fitted_errors(project_est, uv, rays)))


def all_image_points(obs) -> np.ndarray:
    """Every control point's pixel (N, 2), all views: the points whose convex hull bounds where the
    data constrain the model (``backward.backward_model_error``'s ``hull_points``)."""
    return np.concatenate([vw.image_points for vw in obs.views])


def _one_engine_thread():
    from kbref import engine
    engine.set_threads(1)


def process_pool(n_jobs: int | None = None):
    """A pool of forked worker processes, one per core (at most 2) unless ``n_jobs``, each running
    kbref's compiled engine on one thread (``engine.set_threads(1)``: the processes already use the cores)."""
    import multiprocessing
    n = n_jobs or max(1, min(2, os.cpu_count() or 1))
    return multiprocessing.get_context("fork").Pool(processes=n, initializer=_one_engine_thread)


#: Two RMS values within this are one minimum (on Cosmicar, restarts that return to a fit agree with it
#: to ~1e-15 px for p6 and p9, ~1e-12 px for p23, whose LM stops on its tolerance).
SAME_MINIMUM_PX = 1e-9


def restart_classes(s: dict):
    """One model's restarts ({"rms_px", "result_rms_px"}): (RMS − the fit's RMS (n,), masks of those at
    the fit's minimum, below it and above it by SAME_MINIMUM_PX)."""
    d = np.array(s["rms_px"]) - s["result_rms_px"]
    return d, np.abs(d) <= SAME_MINIMUM_PX, d < -SAME_MINIMUM_PX, d > SAME_MINIMUM_PX


def restart_outcome(study: dict) -> tuple[bool, str]:
    """Of Step 4's restarts (compare/paper/table2.restarts: {model: {"n", "result_rms_px", "rms_px",
    "lowest_px"}}): (no restart went below its fit, one clause for Table 2 and REPORT.md's opening
    table saying how each model's restarts ended). NOT IN PAPER."""
    parts, any_lower = [], False
    for m, s in study.items():
        d, same, lower, higher = restart_classes(s)
        part = f"{m} {int(same.sum())} of {s['n']} at the fit's RMS"
        if same.any():
            part += f" (within {np.abs(d[same]).max():.0e} px)"
        if higher.any():
            part += f", {int(higher.sum())} stopped at a higher minimum ({np.array(s['rms_px'])[higher].min():.6f} px)"
        if lower.any():
            any_lower = True
            part += f", {int(lower.sum())} went BELOW it ({s['lowest_px']:.6f} px)"
        parts.append(part)
    n = {s["n"] for s in study.values()}
    return (not any_lower, f"Step 4 restarted from {'/'.join(map(str, sorted(n)))} perturbed starts per model "
                           f"(results/table2_restarts.json): " + "; ".join(parts)
                           + ("; none went below its fit" if not any_lower else ""))
