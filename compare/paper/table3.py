"""Section 5.2 on the fisheye cameras we have: Table 3, the p23 backward-model error of every
camera (Sections 5.1–5.2), Figs. 4 and 5, and two tables that go with them (OpenCV's
undistortion against the exact inverse; our Bouguet corner detection).

Only tabulates: the calibrations are the comparison's (compare/studies/comparison.py), made on
each camera's training views. Writes into results/: table3.csv, table3.md, backward_error.csv,
opencv_undistort.csv, bouguet_corners.{csv,md}, figures/fig4.png, figures/fig5.png.
"""
from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from kbref import compute
from kbref import backward, calibration, forward
from kbref.io import atomic_write_json, atomic_write_text
from kbref.result import data_theta_max

from ..common import paper_values
from ..common.experiments import all_image_points


#: Table 3 of the paper and its backward-model errors: cameras we do not have (compare/common/paper_values.py).
PAPER_TABLE3, PAPER_BACKWARD = paper_values.TABLE3, paper_values.TABLE3_BACKWARD
#: The fisheye cameras of ours, by their comparison label.
FISHEYES = ("OpenCV JY left", "OpenCV JY right", "BabelCalib OV")


def _fmt(x, d=4):
    return "—" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.{d}f}"


def write(results: Path, kb: dict, log=print) -> dict:
    """``kb``: the comparison's {label: (training Observations, kbref results, rows)}."""
    summary = {}
    # Step 4 as printed (one LM run from Steps 1–3) on the same training views, for p9 and p23
    # (p6's registry stages are p6 alone: the same run as kbref's)
    printed = {}
    for label in FISHEYES:
        if label not in kb:
            continue
        train, res, _ = kb[label]
        printed[label] = {"p6": res["p6"]} if "p6" in res else {}
        for m in ("p9", "p23"):
            c = calibration.calibrate(train, m, step4="paper")
            d = c.to_json()
            d["observations"] = f"fixtures/observations/{train.name}.json (training views)"
            atomic_write_json(results / "calibrations" / train.name / f"{m}_train_paper_step4.json", d)
            printed[label][m] = c
            log(f"  {label}: {m}, Step 4 as printed: RMS {c.rms_px:.4f} px "
                f"(kbref staged {res[m].rms_px:.4f} px)" if m in res else "")
    # ---- Table 3 --------------------------------------------------------------------------
    rows3 = []
    md3 = ["# Table 3 — RMS residual error (px), fish-eye lenses", "",
           "The paper's cameras (Watec with a 1.178 mm equidistance lens; ORIFL190-3) are not available; "
           "ours are listed below them. kbref's RMS on the calibration views (held-out views excluded), with "
           "kbref's staged Step 4 (NOT IN PAPER; the other tables use it) and with Step 4 as printed (one "
           "Levenberg–Marquardt run of the model from Steps 1–3, the terms beyond p6 at zero; p6 is the same run "
           "either way). The θ range the data cover (`theta_data_max` of the staged p23 result) is beside it: "
           "a model is only tested there. Our stand-ins are chessboards, so no centroid correction applies; the "
           "paper's are circle grids with it (Watec: 12 views, 680 points; ORIFL: 12 views, 1,780 points).", "",
           "| camera | Step 4 | p6 | p9 | p23 | p23 held-out | data reach θ ≤ | fit views, points (target) |",
           "|---|---|---|---|---|---|---|---|"]
    for cam, vals in PAPER_TABLE3.items():
        md3.append(f"| {cam} (paper; not available) | as printed | {vals['p6']} | {vals['p9']} | {vals['p23']} | — | — | "
                   f"{'12, 680' if cam == 'Watec' else '12, 1,780'} (circles) |")
        for m in ("p6", "p9", "p23"):
            rows3.append([cam, m, False, "", "", vals[m]])
    for label in FISHEYES:
        if label not in kb:
            continue
        obs, res, rows = kb[label]
        rr = {r["model"]: r for r in rows}
        reach = f"{np.degrees(res['p23'].theta_data_max):.1f}°" if "p23" in res and res["p23"].theta_data_max else "—"
        for step4, cals in (("staged", res), ("paper", printed.get(label, {}))):
            held = _fmt(rr.get('kbref p23', {}).get('heldout_rms_px')) if step4 == "staged" else "—"
            p23 = res.get("p23")
            counts = f"{p23.n_views}, {p23.n_points:,} ({obs.target_type})" if p23 is not None else "—"
            how = "kbref staged" if step4 == "staged" else "as printed (kbref's gauge and start, errata E2)"
            md3.append(f"| {label} | {how} | "
                       + " | ".join(_fmt(cals[m].rms_px) if m in cals else "—" for m in ("p6", "p9", "p23"))
                       + f" | {held} | {reach} | {counts} |")
            for m in ("p6", "p9", "p23"):
                if m in cals:
                    rows3.append([label, m, False, step4, f"{cals[m].rms_px:.6f}", ""])
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["camera", "model", "centroid_correction", "step4", "rms_px", "paper_rms_px"])
    w.writerows(rows3)
    atomic_write_text(results / "table3.csv", buf.getvalue())

    # ---- backward-model error of p23, every camera ----------------------------------------
    bk = ["camera,max_displacement_px,rms_displacement_px,n_pixels,hull_max_displacement_px,hull_rms_displacement_px,"
          "hull_n_pixels,paper_max_displacement_px"]
    bk += [f"{cam} (paper),,,,,,,{v}" for cam, v in PAPER_BACKWARD.items()]
    md3 += ["", "p23 backward-model error (every pixel inside the field of view back-projected by Eq. (16) and "
            "reprojected; paper: Watec 9.7e-6 px, ORIFL 3.4e-3 px):", ""]
    for label in FISHEYES:             # the conventional cameras' errors are Table 2's (Section 5.1)
        if label not in kb or "p23" not in kb[label][1]:
            continue
        obs, res, rows = kb[label]
        c = res["p23"]
        tdata = data_theta_max(c, obs)
        e = backward.backward_model_error(c.camera, tdata, obs.image_size, hull_points=all_image_points(obs))
        h = e["hull"]
        bk.append(f"{label},{e['max_px']:.3e},{e['rms_px']:.3e},{e['n_pixels']},{h['max_px']:.3e},{h['rms_px']:.3e},"
                  f"{h['n_pixels']},")
        md3.append(f"- {label}: max {e['max_px']:.2e} px over the {e['n_pixels']} pixels within the data's "
                   f"field of view (θ ≤ {np.degrees(tdata):.1f}°), largest at pixel "
                   f"({e['argmax'][0]:.0f}, {e['argmax'][1]:.0f}); inside the control points' convex hull "
                   f"(NOT IN PAPER) max {h['max_px']:.2e} px over {h['n_pixels']} pixels; {e['n_boundary']} pixels at the "
                   "field's edge, whose distorted point lies beyond r(θmax) where Eq. (16) is undefined, left out")
        summary[f"backward_{label}"] = e["max_px"]
    md3 += ["", "A large value over the field with a small one inside the hull means that, at pixels inside the "
            "data's range of θ but away from the control points (typically an image corner), the fitted asymmetric "
            "terms are large enough for the first-order inverse of Eq. (16) to fail. A large value inside the hull "
            "too is not a limit of Eq. (16) but of the fit: asymmetric terms far larger than the lens has, as in a "
            "near-gauge (the result's `undetermined` field names it). kbref's exact inverse (`--exact`) has neither."]
    if "OpenCV JY left" in kb:
        obs, res, _ = kb["OpenCV JY left"]
        fig5(results, obs, res["p23"])
        f4 = fig4(results, obs, res["p23"])
        summary["fig4_worst_px"] = f4["worst_px"]
        md3 += ["", f"**Fig. 4** (Section 5.2: a fish-eye calibrated from one view, p6 and 60 points). Reproduced on a "
                f"rendered view of a {FIG4_GRID[0]} × {FIG4_GRID[1]} grid seen through JY left's p23 ({FIG4_NOISE_PX:g} px "
                f"of noise; the paper's image is not available): p6 from those {f4['n_points']} points reaches RMS "
                f"{f4['rms_px']:.3f} px (the data reach θ = {f4['theta_data_deg']:.1f}°; condition number "
                f"{f4['condition_number']:.3g}, undetermined: {'; '.join(' and '.join(u) for u in f4['undetermined']) or 'none'}), "
                "and corrected to a pinhole "
                f"(f = {f4['f_pinhole']:.0f} px) with that p6 the board's lines are straight to {f4['worst_px']:.2f} px "
                f"(with the true camera: {f4['truth_worst_px']:.1e} px, rounding). The RMS above the noise "
                f"({FIG4_NOISE_PX * np.sqrt(2):.2f} px) is p6's model error on this lens, which p9 and p23 remove "
                "(Table 3); `results/fig4.json`, `figures/fig4.png`."]
    atomic_write_text(results / "backward_error.csv", "\n".join(bk) + "\n")
    atomic_write_text(results / "table3.md", "\n".join(md3) + "\n")

    undistort_table(results)
    corner_table(results)
    return summary


def corner_table(results: Path) -> None:
    """Our corners (OpenCV's detector + cornerSubPix) against the provided Bouguet corners."""
    from ..common.fixture_import import detect_bouguet
    _, rep = detect_bouguet()
    lines = ["image,median_distance_px,max_distance_px,status"]
    lines += [f"{n},{'' if a is None else f'{a:.5f}'},{'' if b is None else f'{b:.5f}'},{st}" for n, a, b, st in rep]
    atomic_write_text(results / "bouguet_corners.csv", "\n".join(lines) + "\n")
    ok = [r for r in rep if r[1] is not None]
    md = ["# Bouguet calib_example: our corner detection against the provided corners", "",
          f"`cv2.findChessboardCornersSB` (12×13) then `cv2.cornerSubPix` (5×5) found the board in {len(ok)} of "
          f"{len(rep)} images ({', '.join(r[0] for r in rep if r[1] is None) or 'all'} missed). Nearest-neighbour distance "
          f"to the toolbox's recomputed corners (corners_final.txt): median of medians "
          f"{np.median([r[1] for r in ok]):.4f} px, worst {max(r[2] for r in ok):.4f} px "
          "(`results/bouguet_corners.csv`)."]
    atomic_write_text(results / "bouguet_corners.md", "\n".join(md) + "\n")


def undistort_table(results: Path) -> None:
    """cv2.fisheye.undistortPoints against kbref's exact inverse as θ grows (not pass/fail)."""
    from ..peers.opencv_fisheye import OpenCVFisheyeCpp, OpenCVFisheyePython
    from kbref import vectors
    p, tm = vectors.lens_params("fisheye190", "p9")        # a 190° lens (conformance case)
    lines = ["theta_deg,opencv_python_theta_error_rad,opencv_cpp_theta_error_rad,note"]
    phi = 0.7
    for deg in (30, 60, 80, 89, 89.9, 92, 95):
        th = np.radians(deg)
        uv = forward.project_directions(np.array([th]), np.array([phi]), p)
        kb_th, _ = compute.backproject(uv, p, tm, exact=True)
        errs = []
        for peer in (OpenCVFisheyePython, OpenCVFisheyeCpp):
            try:
                xy = peer.unproject(p, uv)[0]
                th_cv = np.arctan(np.hypot(*xy))          # OpenCV returns x/z, y/z: θ < 90° only
                errs.append(f"{th_cv - kb_th[0]:.3e}")
            except Exception as e:  # noqa: BLE001
                errs.append(f"error: {e}")
        note = "beyond 90°: OpenCV's normalised (x/z, y/z) cannot represent the ray" if deg > 90 else ""
        lines.append(f"{deg},{errs[0]},{errs[1]},{note}")
    atomic_write_text(results / "opencv_undistort.csv", "\n".join(lines) + "\n")


def fig5(results: Path, obs, cal) -> None:
    """Fig. 5: (a) the estimated asymmetric distortion Δr u_r + Δt u_φ of p23, as the paper plots
    it (errata E6: the printed caption's "Δ_t u_r" is a typo); (b) the residuals; (c) kbref's extra
    panel, NOT the paper's: the part of p23's distortion its best p9 fit cannot absorb (errata
    E7). Drawn in pixels (the paper: normalised image coordinates; the picture is the same up to
    the scale 1/mu), within the data's field of view; each panel's vectors scaled to fit (the paper: ×150)."""
    from ..common.plotting import distortion_figure
    W, H = obs.image_size
    uu, vv = np.meshgrid(np.linspace(60, W - 60, 24), np.linspace(60, H - 60, 15))
    uv = np.stack([uu.ravel(), vv.ravel()], -1)
    uv = uv[backward.pixels_in_field(uv, cal.camera, data_theta_max(cal, obs))]
    distortion_figure(results / "figures" / "fig5.png", obs, cal, uv,
                      "Fig. 5: OpenCV JY left fisheye (our stand-in for the paper's Watec camera)",
                      size=(19, 4.9))


#: Fig. 4's experiment as the paper describes it (Section 5.2: "we used the model p6 and 60 control
#: points"): one view of a 10 × 6 grid (0.1 m) at 0.35 m, turned 30°, imaged through JY left's p23
#: with σ = 0.1 px of noise (NOT IN PAPER: the paper's image, camera and noise are not given).
FIG4_GRID, FIG4_SPACING, FIG4_POSE, FIG4_NOISE_PX = (10, 6), 0.1, ((np.radians(30.0), 0.0, 0.0), (0.0, 0.05, 0.35)), 0.1


def fig4_experiment(truth, image_size, seed: int = 0) -> dict:
    """Section 5.2's one-view calibration: p6 from the 60 points of one view of the plane (Steps
    1–4 from an equidistance nominal lens), and how straight the board's lines come out when the
    image is corrected to a pinhole with that p6: each line sampled on the board, imaged by the
    truth, back-projected by the estimated p6 (exact inverse) onto the plane z = 1, a straight line
    fitted (total least squares); the largest distance from it, in pixels of the corrected image
    (focal length f_pinhole). With the truth itself the lines are straight to rounding: what is
    measured is the estimated p6's error. NOT IN PAPER as a number (the paper shows the picture)."""
    from kbref import geometry, synthetic
    from kbref.observations import Nominal, Observations
    W, H = image_size
    X = synthetic.grid_target(*FIG4_GRID, FIG4_SPACING)
    w, t = (np.asarray(v, float) for v in FIG4_POSE)
    project = lambda Xc: compute.project(Xc, truth)                       # noqa: E731
    views = synthetic.observe(project, [(w, t)], X, image_size, np.pi / 2, min_points=len(X))
    assert len(views) == 1 and len(views[0].image_points) == len(X), "Fig. 4: the board must be wholly in view"
    rng = np.random.default_rng(seed)
    views[0].image_points = views[0].image_points + rng.normal(0, FIG4_NOISE_PX, views[0].image_points.shape)
    f0 = float(truth.mu * truth.k[0])
    obs = Observations("fig4-one-view", image_size, "chessboard", None, Nominal("equidistance", f0, 90.0), views)
    cal = calibration.calibrate(obs, "p6")
    R = geometry.rotation_matrix(w)
    f_pin = 0.6 * f0
    xs = (np.arange(FIG4_GRID[0]) - (FIG4_GRID[0] - 1) / 2) * FIG4_SPACING
    ys = (np.arange(FIG4_GRID[1]) - (FIG4_GRID[1] - 1) / 2) * FIG4_SPACING
    s = np.linspace(-0.5, 0.5, 101)
    lines = [np.column_stack([np.full_like(s, x), s * (ys[-1] - ys[0]), 0 * s]) for x in xs] + \
            [np.column_stack([s * (xs[-1] - xs[0]), np.full_like(s, y), 0 * s]) for y in ys]

    def worst(camera):
        out = 0.0
        for L in lines:
            m = project(L @ R.T + t)
            th, ph = compute.backproject(m, camera, np.pi / 2 * 0.999, exact=True)
            ray = backward.ray(th, ph)
            q = f_pin * ray[:, :2] / ray[:, 2:3]
            c = q - q.mean(0)
            normal = np.linalg.svd(c, full_matrices=False)[2][-1]
            out = max(out, float(np.abs(c @ normal).max()))
        return out
    return {"cal": cal, "obs": obs, "f_pinhole": f_pin, "worst_px": worst(cal.camera), "truth_worst_px": worst(truth),
            "rms_px": cal.rms_px, "theta_data_deg": float(np.degrees(cal.theta_data_max)), "n_points": obs.n_points,
            "condition_number": cal.condition_number, "undetermined": [u["parameters"] for u in cal.undetermined or []]}


def fig4(results: Path, obs, cal) -> dict:
    """Fig. 4 reproduced: (a) the rendered fisheye image of the calibration plane, one view seen
    through JY left's p23 (no real one-view fish-eye image ships with kbref); (b) that image
    corrected to a pinhole with the p6 calibrated from the view's 60 points alone
    (``fig4_experiment``). The corrected lines are straight to the measured deviation, not by
    construction: the correction uses the estimate, the image the truth. Returns the numbers."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from kbref import geometry
    from ..common.plotting import save_figure
    truth = cal.camera
    W, H = obs.image_size
    ex = fig4_experiment(truth, (W, H))
    est = ex["cal"].camera
    R, t = geometry.rotation_matrix(np.asarray(FIG4_POSE[0])), np.asarray(FIG4_POSE[1])
    # (a) every pixel back-projected by the truth and met with the board's plane; dark grid lines
    uu, vv = np.meshgrid(np.arange(0, W, 2.0), np.arange(0, H, 2.0))
    uv = np.stack([uu.ravel(), vv.ravel()], -1)
    inside = backward.pixels_in_field(uv, truth, cal.theta_max)
    img = np.full(len(uv), 0.35)
    th, ph = compute.backproject(uv[inside], truth, cal.theta_max, exact=True)
    ray = backward.ray(th, ph)
    n, d = R[:, 2], float(R[:, 2] @ t)                                 # the plane n·X = d, in the camera frame
    lam = d / np.where(np.abs(ray @ n) > 1e-9, ray @ n, np.nan)
    B = (lam[:, None] * ray - t) @ R                                   # board coordinates of the hit
    gx, gy = (FIG4_GRID[0] - 1) / 2 * FIG4_SPACING, (FIG4_GRID[1] - 1) / 2 * FIG4_SPACING
    on = (lam > 0) & (np.abs(B[:, 0]) <= gx + 0.05) & (np.abs(B[:, 1]) <= gy + 0.05)
    near = lambda v: np.abs((v / FIG4_SPACING + 0.5) % 1 - 0.5) < 0.04      # noqa: E731
    val = np.where(on, np.where(near(B[:, 0] + gx) | near(B[:, 1] + gy), 0.0, 1.0), 0.6)
    img[inside] = val
    fisheye = img.reshape(uu.shape)
    # (b) each pinhole pixel's ray, imaged by the estimated p6: where the correction looks in (a)
    f = ex["f_pinhole"]
    pu, pv = np.meshgrid(np.arange(0, W, 2.0) - W / 2, np.arange(0, H, 2.0) - H / 2)
    m = compute.project(np.stack([pu.ravel() / f, pv.ravel() / f, np.ones(pu.size)], -1), est)
    ui = np.clip(np.round(m[:, 0] / 2).astype(int), 0, fisheye.shape[1] - 1)
    vi = np.clip(np.round(m[:, 1] / 2).astype(int), 0, fisheye.shape[0] - 1)
    outside = (m[:, 0] < 0) | (m[:, 1] < 0) | (m[:, 0] > W - 1) | (m[:, 1] > H - 1)
    pinhole = np.where(outside, 0.35, fisheye[vi, ui]).reshape(pu.shape)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6))
    axes[0].imshow(fisheye, cmap="gray", extent=(0, W, H, 0))
    axes[0].plot(*ex["obs"].views[0].image_points.T, "r.", ms=3)
    # (the paper's (a) also draws the ellipse of a 150° field; JY left's image ends near θ = 61° across
    # the middle, so that ellipse would lie outside it)
    axes[0].set_title(f"(a) one view of the plane through JY left's p23 (rendered),\n"
                      f"its {ex['n_points']} control points in red (σ = {FIG4_NOISE_PX:g} px)", fontsize=10)
    axes[1].imshow(pinhole, cmap="gray", extent=(-W / 2, W / 2, H / 2, -H / 2))
    axes[1].set_title(f"(b) corrected to a pinhole (f = {f:.0f} px) with the p6 calibrated from (a) alone:\n"
                      f"the board's lines straight to {ex['worst_px']:.2f} px", fontsize=10)
    axes[0].set_xlabel("u (px)")
    axes[0].set_ylabel("v (px)")
    axes[1].set_xlabel("x (px of the pinhole image, from its centre)")
    axes[1].set_ylabel("y (px)")
    fig.suptitle(f"Fig. 4 reproduced: a fisheye calibrated from one view (p6, {ex['n_points']} points, RMS "
                 f"{ex['rms_px']:.3f} px)", fontsize=10)
    save_figure(fig, results / "figures" / "fig4.png")
    summary = {k: ex[k] for k in ("worst_px", "truth_worst_px", "rms_px", "theta_data_deg", "n_points", "f_pinhole",
                                  "condition_number", "undetermined")}
    atomic_write_json(results / "fig4.json", summary)
    return summary
