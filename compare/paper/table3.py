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
    atomic_write_text(results / "backward_error.csv", "\n".join(bk) + "\n")
    atomic_write_text(results / "table3.md", "\n".join(md3) + "\n")

    undistort_table(results)
    corner_table(results)
    if "OpenCV JY left" in kb:
        obs, res, _ = kb["OpenCV JY left"]
        fig5(results, obs, res["p23"])
        fig4(results, obs, res["p23"])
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
    the scale 1/mu), within the data's field of view; vectors ×150."""
    from ..common.plotting import distortion_figure
    W, H = obs.image_size
    uu, vv = np.meshgrid(np.linspace(20, W - 20, 27), np.linspace(20, H - 20, 17))
    uv = np.stack([uu.ravel(), vv.ravel()], -1)
    uv = uv[backward.pixels_in_field(uv, cal.camera, data_theta_max(cal, obs))]
    distortion_figure(results / "figures" / "fig5.png", obs, cal, uv,
                      "Fig. 5: OpenCV JY left fisheye (our stand-in for the paper's Watec camera), vectors ×150",
                      size=(19, 4.9))


def fig4(results: Path, obs, cal) -> None:
    """Fig. 4: a fisheye image corrected to the pinhole model with p23. The image is RENDERED
    (no real fisheye image ships with our fixtures): a grid of straight lines on a plane in front
    of the camera, imaged through the calibrated JY-left p23 model, then resampled to a pinhole."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from ..common.plotting import save_figure
    p = cal.camera
    W, H = obs.image_size
    tm = cal.theta_max
    # (a) the fisheye image: back-project every pixel, intersect with the plane Z = 1, draw lines
    uu, vv = np.meshgrid(np.arange(0, W, 2.0), np.arange(0, H, 2.0))
    uv = np.stack([uu.ravel(), vv.ravel()], -1)
    inside = backward.pixels_in_field(uv, p, tm)
    img = np.full(len(uv), 0.35)
    th, ph = compute.backproject(uv[inside], p, tm, exact=True)
    ray = backward.ray(th, ph)
    front = ray[:, 2] > 0.05
    XY = ray[front, :2] / ray[front, 2:3]
    lines = (np.abs(((XY + 10) * 4) % 1 - 0.5) > 0.47).any(axis=1)
    vals = np.where(lines, 0.0, 1.0)
    tmp = np.full(inside.sum(), 0.6)
    tmp[front] = vals
    img[inside] = tmp
    fisheye = img.reshape(uu.shape)
    # (b) corrected to a pinhole with f = mu·k1, over a 120° field
    f = p.mu * p.k[0] * 0.6
    pu, pv = np.meshgrid(np.arange(0, W, 2.0) - W / 2, np.arange(0, H, 2.0) - H / 2)
    Xp = np.stack([pu.ravel() / f, pv.ravel() / f, np.ones(pu.size)], -1)
    m = compute.project(Xp, p)
    ui = np.clip(np.round(m[:, 0] / 2).astype(int), 0, fisheye.shape[1] - 1)
    vi = np.clip(np.round(m[:, 1] / 2).astype(int), 0, fisheye.shape[0] - 1)
    outside = (m[:, 0] < 0) | (m[:, 1] < 0) | (m[:, 0] > W - 1) | (m[:, 1] > H - 1)
    pinhole = np.where(outside, 0.35, fisheye[vi, ui]).reshape(pu.shape)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    axes[0].imshow(fisheye, cmap="gray", extent=(0, W, H, 0))
    axes[0].set_title("(a) rendered fisheye image (JY-left p23): a plane of straight lines")
    axes[1].imshow(pinhole, cmap="gray", extent=(0, W, H, 0))
    axes[1].set_title("(b) corrected to the pinhole model: straight lines are straight")
    save_figure(fig, results / "figures" / "fig4.png")
