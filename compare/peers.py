"""The comparison of every model, ours and the peers', on one camera's observations.

Rows: kbref δ8/p6/p9/p23, OpenCV fisheye (KB4, Python wheel), OpenCV's standard model
(``cv2.calibrateCamera`` with k1, k2, p1, p2 — the function of δ8), mrcal OPENCV4, OPENCV8
and (for wide lenses) SPLINED_STEREOGRAPHIC. Each row: RMS residual (recomputed here per point
from the returned parameters), RMS on held-out views (intrinsics fixed, only each held-out
view's pose fitted: the paper's "additional image" protocol), parameter count, wall time,
and a status (ok / failed: reason). A peer that is missing or fails gives an error row.
"""
from __future__ import annotations

import time
import traceback

import numpy as np

from reference import calibration, delta8, forward, geometry, params as P
from reference.errors import KbrefError
from reference.observations import Observations

from .conversions import opencv_fisheye_to_p9


def split_views(obs: Observations, held_out_ids=None):
    """(train, test) Observations. Default: every 5th view held out when there are ≥ 6 views;
    otherwise no held-out views (NOT IN PAPER: the paper took one additional image)."""
    if held_out_ids is None:
        held_out_ids = [v.id for k, v in enumerate(obs.views) if len(obs.views) >= 6 and k % 5 == 4]
    test = [v.id for v in obs.views if v.id in set(held_out_ids)]
    train = [v.id for v in obs.views if v.id not in set(test)]
    return obs.subset(train), (obs.subset(test) if test else None)


def _pose_only_rms(spec, v, obs: Observations, centroid: bool):
    """Fit only the poses of ``obs`` with intrinsics v fixed; per-point RMS."""
    fixed = calibration.ModelSpec(spec.name, spec.names, np.zeros_like(spec.free), spec.project_jac)
    p0, tmax, poses = calibration.initial_parameters(obs)
    prob = calibration.problem_from(obs, centroid)
    # better initial poses: from the model itself when it is a generic one
    if spec.name in ("p6", "p9", "p23"):
        from reference import initialization
        pp = P.Params(v)
        tm = min(tmax * 1.2, np.pi)
        try:
            poses = [initialization.initial_pose(view, pp, tm) for view in obs.views]
        except KbrefError:
            pass
    r = calibration.optimise(fixed, v, poses, prob)
    return r.rms_px


def _rms_per_point(project, views, rvecs, tvecs) -> float:
    """√(mean squared pixel distance) over every point, for a peer's returned model (as a
    projection function) and poses. NOT IN PAPER (the figure every row reports)."""
    d2 = [np.sum((project(v.object_points @ geometry.rotation_matrix(np.ravel(w)).T + np.ravel(t)) - v.image_points) ** 2, 1)
          for v, w, t in zip(views, rvecs, tvecs)]
    return float(np.sqrt(np.mean(np.concatenate(d2))))


def _row(name, n_params, fn):
    t0 = time.perf_counter()
    try:
        out = fn()
        out.update({"model": name, "n_params": n_params,
                    "wall_s": out.pop("calib_wall_s", time.perf_counter() - t0),
                    "status": "ok" if out.get("status", "ok") == "ok" else out["status"]})
        return out
    except Exception as e:  # noqa: BLE001 - every failure becomes a visible error row
        text = str(e).strip().splitlines()
        last = text[-1] if text else ""
        msg = " ".join(f"{type(e).__name__}: {last}".split())[:200]
        return {"model": name, "n_params": n_params, "rms_px": float("nan"), "heldout_rms_px": float("nan"),
                "wall_s": time.perf_counter() - t0, "status": f"failed: {msg}",
                "trace": traceback.format_exc(limit=2)}


def compare_camera(obs: Observations, held_out_ids=None, wide: bool = False, log=print,
                   kbref_results: dict | None = None, include_splined: bool = True,
                   precomputed: dict | None = None):
    """All rows for one camera. ``wide``: also mrcal's splined model, and OpenCV fisheye.
    ``precomputed``: kbref calibrations of exactly these training views, reused (not redone)."""
    train, test = split_views(obs, held_out_ids)
    centroid = obs.target_type == "circles"
    rows = []

    def kb(model):
        def fn():
            c = (precomputed or {}).get(model) or calibration.calibrate(train, model, centroid_correction=centroid)
            spec = calibration.delta8_spec() if model == "delta8" else calibration.kb_spec(model)
            v = np.array([c.params[n] for n in spec.names])
            held = _pose_only_rms(spec, v, test, centroid) if test else float("nan")
            if kbref_results is not None:
                kbref_results[model] = c
            return {"rms_px": c.rms_px, "heldout_rms_px": held, "calib_wall_s": c.wall_s,
                    "status": "ok" if c.converged else f"not converged: {c.termination}"}
        return fn

    for model, n in (("delta8", 8), ("p6", 6), ("p9", 9), ("p23", 23)):
        rows.append(_row(f"kbref {model}", n, kb(model)))
        log(f"    {rows[-1]['model']:<28} RMS {rows[-1]['rms_px']:.4f} px  held-out {rows[-1]['heldout_rms_px']:.4f} px  {rows[-1]['status'][:60]}")

    # seeds for the peers: kbref's p9 / δ8 poses and intrinsics (the same start for everyone)
    seed9 = kbref_results.get("p9") if kbref_results else calibration.calibrate(train, "p9", centroid_correction=False)
    seed8 = kbref_results.get("delta8") if kbref_results else None
    poses9 = [(np.array(p["rotation_vector"]), np.array(p["translation"])) for p in seed9.poses]

    def ocv_fisheye():
        from .opencv_fisheye import OpenCVFisheyePython
        r = OpenCVFisheyePython.calibrate([v.object_points for v in train.views], [v.image_points for v in train.views],
                                          train.image_size, recompute_extrinsic=True, max_iter=200, eps=1e-14)
        p = r["params"]
        rms = _rms_per_point(lambda X: forward.project(X, p), train.views, r["rvecs"], r["tvecs"])
        held = _pose_only_rms(calibration.kb_spec("p9"), p.vector, test, False) if test else float("nan")
        return {"rms_px": rms, "heldout_rms_px": held}

    def ocv_standard():
        import cv2
        obj = [np.ascontiguousarray(v.object_points, np.float32) for v in train.views]
        img = [np.ascontiguousarray(v.image_points, np.float32) for v in train.views]
        flags = cv2.CALIB_FIX_K3
        if any(np.ptp(v.object_points[:, 2]) > 0 for v in train.views):
            f = train.nominal.focal_length_px
            K0 = np.array([[f, 0, (train.image_size[0] - 1) / 2], [0, f, (train.image_size[1] - 1) / 2], [0, 0, 1]])
            flags |= cv2.CALIB_USE_INTRINSIC_GUESS
        else:
            K0 = None
        crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-14)
        _, K, D, rvecs, tvecs = cv2.calibrateCamera(obj, img, tuple(train.image_size), K0, None, flags=flags, criteria=crit)
        v8 = np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2], *D.ravel()[:4]])
        rms = _rms_per_point(lambda X: delta8.project(X, v8), train.views, rvecs, tvecs)
        held = _pose_only_rms(calibration.delta8_spec(), v8, test, False) if test else float("nan")
        return {"rms_px": rms, "heldout_rms_px": held}

    def mrcal_row(lensmodel, intr0, poses0):
        def fn():
            from .mrcal_models import Mrcal
            regularize = "SPLINED" in lensmodel
            r = Mrcal.calibrate(train, lensmodel, intr0, poses0, regularization=regularize)
            held = float("nan")
            if test:
                held = _mrcal_heldout(test, lensmodel, r["intrinsics"], seed9)
            return {"rms_px": r["rms_px"], "heldout_rms_px": held, "intrinsics": r["intrinsics"]}
        return fn

    if wide:
        rows.append(_row("OpenCV fisheye (KB4)", 8, ocv_fisheye))
        log(f"    {rows[-1]['model']:<28} RMS {rows[-1]['rms_px']:.4f} px  {rows[-1]['status'][:60]}")
    rows.append(_row("OpenCV standard (k1,k2,p1,p2)", 8, ocv_standard))
    log(f"    {rows[-1]['model']:<28} RMS {rows[-1]['rms_px']:.4f} px  {rows[-1]['status'][:60]}")
    v8 = np.array([seed8.params[n] for n in delta8.NAMES]) if seed8 else None
    p8 = [(np.array(p["rotation_vector"]), np.array(p["translation"])) for p in seed8.poses] if seed8 else poses9
    if v8 is None:
        f = train.nominal.focal_length_px
        v8 = np.array([f, f, (train.image_size[0] - 1) / 2, (train.image_size[1] - 1) / 2, 0, 0, 0, 0])
    rows.append(_row("mrcal OPENCV4", 8, mrcal_row("LENSMODEL_OPENCV4", v8, p8)))
    log(f"    {rows[-1]['model']:<28} RMS {rows[-1]['rms_px']:.4f} px  {rows[-1]['status'][:60]}")
    rows.append(_row("mrcal OPENCV8", 12, mrcal_row("LENSMODEL_OPENCV8", np.concatenate([v8, np.zeros(4)]), p8)))
    log(f"    {rows[-1]['model']:<28} RMS {rows[-1]['rms_px']:.4f} px  {rows[-1]['status'][:60]}")
    if wide and include_splined:
        lens, intr = splined_seed(train, seed9)
        n = len(intr)
        rows.append(_row(f"mrcal {lens.replace('LENSMODEL_', '')}", n, mrcal_row(lens, intr, poses9)))
        log(f"    {rows[-1]['model']:<28} RMS {rows[-1]['rms_px']:.4f} px  {rows[-1]['status'][:60]}")
    # a tool that "succeeds" with an absurd residual has diverged: say so in its row
    best = min((r["rms_px"] for r in rows if r["status"] == "ok" and np.isfinite(r["rms_px"])), default=np.nan)
    for r in rows:
        if r["status"] == "ok" and np.isfinite(best) and r["rms_px"] > 100 * best and r["rms_px"] > 5:
            r["status"] = f"diverged: returned without error, RMS {r['rms_px']:.3g} px"
    return rows


def splined_seed(obs: Observations, seed9):
    """A LENSMODEL_SPLINED_STEREOGRAPHIC seed: the stereographic core matched to kbref's p9
    focal length (r ≈ 2f tan(θ/2) ≈ fθ near the axis), zero spline, field of view from p9."""
    p = P.Params(np.array([seed9.params[n] for n in P.NAMES]))
    W, H = obs.image_size
    from reference import backward
    tm = seed9.theta_max or np.pi / 2
    edge = np.array([[0.0, p.v0], [W - 1.0, p.v0]])
    try:
        th, _ = backward.backproject(edge, p, tm)
        fov = float(np.degrees(th.sum())) + 10
    except KbrefError:
        fov = float(np.degrees(2 * tm))
    fov = min(fov, 179.0) if tm < np.pi / 2 else min(fov, 200.0)
    lens = f"LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=16_Ny=10_fov_x_deg={int(round(fov))}"
    import mrcal
    n = mrcal.lensmodel_num_params(lens)
    intr = np.zeros(n)
    intr[:4] = [p.mu * p.k[0], p.mv * p.k[0], p.u0, p.v0]
    return lens, intr


def _mrcal_heldout(test: Observations, lensmodel, intrinsics, seed9):
    """Held-out RMS for a mrcal model: mrcal.optimize with the intrinsics fixed, poses seeded
    by Steps 2–3 with kbref's p9."""
    from reference import initialization
    from .mrcal_models import Mrcal
    p = P.Params(np.array([seed9.params[n] for n in P.NAMES]))
    tm = seed9.theta_max or np.pi / 2
    poses = [initialization.initial_pose(v, p, tm) for v in test.views]
    return Mrcal.calibrate(test, lensmodel, intrinsics, poses, fix_intrinsics=True)["rms_px"]


def projection_difference(p23: P.Params, theta_max, lensmodel, intrinsics, image_size, step=16):
    """Max and RMS pixel distance between kbref p23 and a mrcal model over the image, within
    ``theta_max`` (the data's field of view). Each pixel of a grid is back-projected by kbref
    p23 (exact inverse), rotated by the best-fitting rotation between the two models' camera
    frames (as mrcal's own projection_diff does), and projected by the mrcal model.
    NOT IN PAPER."""
    from scipy.optimize import least_squares
    from reference import backward, radial
    import mrcal
    W, H = image_size
    uu, vv = np.meshgrid(np.arange(0, W, step, dtype=float), np.arange(0, H, step, dtype=float))
    uv = np.stack([uu.ravel(), vv.ravel()], -1)
    x_d = forward.affine_inverse(uv, p23)
    keep = np.hypot(x_d[:, 0], x_d[:, 1]) < 0.999 * radial.r_of_theta(theta_max, p23.k)
    th, ph = backward.backproject(uv[keep], p23, theta_max, exact=True)
    rays = backward.ray(th, ph)
    target = uv[keep]
    if "SPLINED" not in lensmodel:
        front = rays[:, 2] > 1e-3
        rays, target = rays[front], target[front]

    def resid(w):
        m = mrcal.project(rays @ geometry.rotation_matrix(w).T, lensmodel, np.asarray(intrinsics, float))
        return (m - target).ravel()
    sol = least_squares(resid, np.zeros(3), method="lm")
    e = np.hypot(*resid(sol.x).reshape(-1, 2).T)
    return float(np.nanmax(e)), float(np.sqrt(np.nanmean(e ** 2)))


def data_theta_max(cal, obs: Observations) -> float:
    """The largest incidence angle of the calibration's own data (its poses and points).
    NOT IN PAPER: where a full-frame fisheye's p23 is evaluated beyond its data it extrapolates;
    the backward-model error and model differences are taken within this angle."""
    from reference import forward as fw
    th = []
    for v, pose in zip(obs.views, cal.poses):
        R = geometry.rotation_matrix(np.array(pose["rotation_vector"]))
        Xc = v.object_points @ R.T + np.array(pose["translation"])
        th.append(fw.directions(Xc)[0])
    return float(min(np.concatenate(th).max(), cal.theta_max or np.pi))


def field_error(project_est, p_true: P.Params, theta_limit: float, image_size, n: int = 41) -> float:
    """Largest pixel distance, over an n × n grid of the image's pixels inside r(θ_limit), between
    a pixel and where the fitted camera ``project_est`` (camera-frame points → pixels) projects
    the ray the true camera ``p_true`` back-projects from it (exact inverse), after the
    best-fitting rotation between the two camera frames (as mrcal's projection_diff does).
    NOT IN PAPER."""
    from scipy.optimize import least_squares
    from reference import backward, radial
    W, H = image_size
    u, v = np.meshgrid(np.linspace(0, W - 1, n), np.linspace(0, H - 1, n))
    uv = np.column_stack([u.ravel(), v.ravel()])
    x_d = forward.affine_inverse(uv, p_true)
    uv = uv[np.hypot(*x_d.T) < radial.r_of_theta(theta_limit, p_true.k)]
    th, ph = backward.backproject(uv, p_true, theta_limit, exact=True)
    rays = backward.ray(th, ph)

    def resid(w):
        return (project_est(rays @ geometry.rotation_matrix(w).T) - uv).ravel()
    sol = least_squares(resid, np.zeros(3), method="lm")
    return float(np.max(np.hypot(*resid(sol.x).reshape(-1, 2).T)))
