"""Table 2 (Section 5.1) on Heikkilä's data: δ8, p6, p9, p23 with and without the centroid
correction; the p23 backward-model error; Fig. 3. Only runs reference/ and tabulates.

Writes results/calibrations/<fixture>/<model>[_no_centroid_correction].json,
results/table2.csv (camera,model,centroid_correction,rms_px,paper_rms_px), results/table2.md,
results/backward_error_table2.csv and results/figures/fig3.png.
"""
from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np

from kbref import backward, calibration, models, prediction, solver
from kbref.io import atomic_write_json, atomic_write_text
from kbref.result import data_theta_max

from ..common import paper_values
from ..common.experiments import all_image_points, load_fixture, restart_outcome

MODELS = models.names()           # δ8, p6, p9, p23: Table 2's columns
#: Table 2 of the paper and its backward-model errors (compare/common/paper_values.py).
PAPER, PAPER_BACKWARD = paper_values.TABLE2, paper_values.TABLE2_BACKWARD
CAMERAS = [("Cosmicar", "heikkila-cosmicar"), ("Pulnix (Heikkilä's planar set; not in the paper)", "heikkila-pulnix"),
           ("Bouguet (calib_example, our detected corners; not in the paper)", "bouguet-detected")]


def calibrate_fixture(results: Path, fixture: str, model_names, log, corrections=(True, False)):
    """Every model × centroid correction × form of Step 4 on one fixture: {(model, cc, step4): Calibration}.
    For a model whose registry stages are the model alone (p6, δ8) the paper's Step 4 and
    kbref's staging are the same run: it is made once and listed under both."""
    obs = load_fixture(fixture)
    out = {}
    for model in model_names:
        for cc in corrections:
            if cc and obs.target_type != "circles":
                continue
            for step4 in calibration.STEP4:
                if step4 == "paper" and models.get(model).stages == (model,):
                    out[(model, cc, step4)] = out[(model, cc, "staged")]
                    continue
                cal = calibration.calibrate(obs, model, centroid_correction=cc, step4=step4)
                name = model if cc or obs.target_type != "circles" else f"{model}_no_centroid_correction"
                name += "" if step4 == "staged" else "_paper_step4"
                d = cal.to_json()
                d["observations"] = f"fixtures/observations/{fixture}.json"
                atomic_write_json(results / "calibrations" / fixture / f"{name}.json", d)
                out[(model, cc, step4)] = cal
                log(f"  {fixture:<18} {model:<6} centroid correction {'on ' if cc else 'off'}, Step 4 {step4:<6}: "
                    f"RMS {cal.rms_px:.4f} px ({'converged' if cal.converged else 'NOT CONVERGED'}, {cal.wall_s:.1f} s)")
    return obs, out


#: The restarts of Step 4 that test whether kbref's Cosmicar fits are minima of Eq. (18) (NOT IN
#: PAPER): this many starts per model, each parameter perturbed uniformly within these bounds —
#: k2…k5 by an absolute amount, mu/mv by a relative one, u0/v0 in pixels — from a fixed seed.
RESTARTS = 8
QUICK_RESTARTS = 2
RESTART_BOUNDS = {"k": 0.05, "mu_mv_relative": 0.01, "u0_v0_px": 20.0}
RESTART_MODELS = ("p6", "p9", "p23")


def restarts(obs, cal, n: int = RESTARTS, seed: int = 0) -> dict:
    """Step 4 (Eq. 18) rerun from ``n`` perturbed copies of a Kannala–Brandt result, poses kept:
    {"rms_px": [...], "max_abs_diff_px": largest |RMS − the result's RMS|, "lowest_px"}. p23 runs its
    stage as calibrate does (the gauge re-chosen between blocks, the result's aspect prior kept). NOT IN
    PAPER: a test of the fit, not an experiment of the paper."""
    spec = cal.spec
    prob = prediction.problem_from(obs, cal.centroid_correction)
    prior = models.Prior.from_json(cal.priors[0]) if cal.priors else None
    rng = np.random.default_rng(seed)
    idx = {name: i for i, name in enumerate(spec.names)}
    ks = [k for k in ("k2", "k3", "k4", "k5") if spec.free(())[idx[k]]]
    b = RESTART_BOUNDS
    rms = []
    for _ in range(n):
        v = np.array(cal.vector, float)
        for k in ks:
            v[idx[k]] += rng.uniform(-b["k"], b["k"])
        for k in ("mu", "mv"):
            v[idx[k]] *= 1 + rng.uniform(-b["mu_mv_relative"], b["mu_mv_relative"])
        for k in ("u0", "v0"):
            v[idx[k]] += rng.uniform(-b["u0_v0_px"], b["u0_v0_px"])
        if spec.name == "p23":
            r = calibration.optimise_regauged(v, cal.pose_pairs, prob, cal.theta_max, None, prior=prior)
        else:
            v, fixed = spec.gauge(v, cal.theta_max)
            r = solver.optimise(solver.fit_spec(spec, fixed), v, cal.pose_pairs, prob)
        rms.append(float(r.rms_px))
    return {"n": n, "seed": seed, "bounds": b, "result_rms_px": cal.rms_px, "rms_px": rms,
            "max_abs_diff_px": max(abs(x - cal.rms_px) for x in rms), "lowest_px": min(rms)}


def write(results: Path, log=print, quick=False) -> dict:
    rows, cals = [], {}
    for label, fixture in (CAMERAS[:1] if quick else CAMERAS):
        obs, out = calibrate_fixture(results, fixture, MODELS, log)
        cals[label] = (obs, out)
        short = label.split(" ")[0]
        for (model, cc, step4), cal in out.items():
            rows.append({"camera": short, "model": model, "centroid_correction": cc, "step4": step4,
                         "rms_px": f"{cal.rms_px:.6f}",
                         "paper_rms_px": PAPER.get(short, {}).get(model, "") if cc else ""})
    for model in MODELS:
        rows.append({"camera": "Sony", "model": model, "centroid_correction": True, "step4": "", "rms_px": "",
                     "paper_rms_px": PAPER["Sony"][model]})
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(results / "table2.csv", buf.getvalue())

    # backward-model error of p23 over every pixel (Section 5.1), kbref's staged calibrations
    back = []
    for label, (obs, out) in cals.items():
        cal = out.get(("p23", True, "staged")) or out[("p23", False, "staged")]
        tdata = data_theta_max(cal, obs)
        e = backward.backward_model_error(cal.camera, tdata, obs.image_size, hull_points=all_image_points(obs))
        back.append((label.split(" ")[0], e, tdata))
    buf = io.StringIO()
    buf.write("camera,max_displacement_px,rms_displacement_px,n_pixels,hull_max_displacement_px,hull_rms_displacement_px,"
              "hull_n_pixels,paper_max_displacement_px\n")
    for cam, e, _ in back:
        h = e["hull"]
        buf.write(f"{cam},{e['max_px']:.3e},{e['rms_px']:.3e},{e['n_pixels']},{h['max_px']:.3e},{h['rms_px']:.3e},"
                  f"{h['n_pixels']},{PAPER_BACKWARD.get(cam, '')}\n")
    atomic_write_text(results / "backward_error_table2.csv", buf.getvalue())

    md = ["# Table 2 — RMS residual error (px), conventional lenses", "",
          "RMS = √(mean of squared pixel distances), per point, recomputed by kbref. Each cell: "
          "**ours with the centroid correction** (ours without) / paper. Two rows per camera: kbref's staged Step 4 "
          "(p6 → p9 → p23, two p23 starts; NOT IN PAPER, used by every other table) and Step 4 as the paper prints "
          "it (one Levenberg–Marquardt run of the model from Steps 1–3, the terms beyond p6 at zero). For δ8 and "
          "p6 the two are the same run.", "",
          "| camera | Step 4 | δ8 | p6 | p9 | p23 | fit views, points (target) |", "|---|---|---|---|---|---|---|"]
    for label, (obs, out) in cals.items():
        short = label.split(" ")[0]
        for step4 in calibration.STEP4:
            cells = []
            for model in MODELS:
                paper = PAPER.get(short, {}).get(model)
                if (model, True, step4) not in out:          # chessboard: no correction to apply
                    cells.append(f"**{out[(model, False, step4)].rms_px:.4f}** (points)")
                    continue
                a_, b_ = out[(model, True, step4)].rms_px, out[(model, False, step4)].rms_px
                cells.append(f"**{a_:.4f}** ({b_:.4f})" + (f" / {paper}" if paper else ""))
            how = "as printed (kbref's gauge and start, errata E2)" if step4 == "paper" else "kbref staged"
            md.append(f"| {label} | {how} | " + " | ".join(cells) + f" | {len(obs.views)}, {obs.n_points} ({obs.target_type}) |")
    md.append("| Sony DFW-VL500 + wide-angle converter | — | not available / 0.124 | not available / 0.234 | "
              "not available / 0.092 | not available / 0.057 | — |")
    cos = cals["Cosmicar"]
    study = {m: restarts(cos[0], cos[1][(m, True, "staged")], n=QUICK_RESTARTS if quick else RESTARTS)
             for m in RESTART_MODELS}
    atomic_write_json(results / "table2_restarts.json", study)
    minima, restarted = restart_outcome(study)
    log("  Cosmicar: " + restarted)
    rms = {m: cos[1][(m, True, "staged")].rms_px for m in MODELS}
    diffs = [f"{'δ8' if m == 'delta8' else m} {rms[m]:.4f} vs {PAPER['Cosmicar'][m]} "
             f"({rms[m] - float(PAPER['Cosmicar'][m]):+.4f} px)" for m in MODELS]
    gap = {m: abs(cos[1][(m, True, "paper")].rms_px - rms[m]) for m in ("p9", "p23")}
    Xc = np.concatenate([v.object_points for v in cos[0].views])      # Cosmicar's control points (mm)
    md += ["", "**Where we differ (Cosmicar, with the correction):** " + "; ".join(diffs) + ".", "",
           "The paper's claims, one by one (all of them, with the other sections', in REPORT.md's opening table): p23 "
           "has the smallest residual — " + ("holds" if rms["p23"] == min(rms.values()) else "does NOT hold")
           + "; p9 gives slightly smaller residuals than δ8 (the paper: 0.055 against 0.061) — "
           + ("holds" if rms["p9"] < rms["delta8"] else f"does NOT hold here: p9 {rms['p9']:.4f} against δ8 "
              f"{rms['delta8']:.4f} px. kbref's fits are " + ("" if minima else "NOT all ")
              + "minima of Eq. (18) on these data (" + restarted + "); p6 and p23 also come out above the paper while δ8 comes "
              "out below, so the cause is more likely shared by the Kannala–Brandt fits or the data than in p9 "
              "alone — unexplained: the printed text does not let us check the paper's data or its circle model."),
           "",
           "NOT IN PAPER (kbref's own inference, not a claim of the paper): does the centroid correction lower every "
           "model's RMS? " + "; ".join(
               f"{label}: " + ("yes" if all(out[(m, True, 'staged')].rms_px < out[(m, False, 'staged')].rms_px for m in MODELS)
                               else "no (" + ", ".join(f"{'δ8' if m == 'delta8' else m} "
                                                       f"{out[(m, True, 'staged')].rms_px - out[(m, False, 'staged')].rms_px:+.5f} px"
                                                       for m in MODELS) + ")")
               for label, (_, out) in cals.items() if (MODELS[0], True, "staged") in out) + ".", "",
           f"Step 4 as printed against kbref's staging on Cosmicar: p9 differs by {gap['p9']:.1e} px and p23 by "
           f"{gap['p23']:.1e} px (with the gauge re-chosen during the run, errata E2, the single zero-start run reaches "
           "the staged minimum here; on the fisheyes of Table 3 it does not).", "",
           f"Control points: the paper's Cosmicar target has two planes of 256 circles (512); Heikkilä's data file "
           f"has {len(Xc)} observed circles ({int(np.sum(Xc[:, 2] == 0))} on the plane Z = 0, "
           f"{int(np.sum(Xc[:, 2] != 0))} on X ≈ 0: the others were not measured in that image; fixtures/real/heikkila-cademo/PROVENANCE.md). "
           "Whether the paper used all 512 or these cannot be told from its text."]
    md += ["", "p23 backward-model error (Section 5.1: back-project every pixel with Eq. (16), reproject):", ""]
    md += [f"- {cam}: max {e['max_px']:.2e} px over the {e['n_pixels']} pixels within the data's field of view "
           f"(θ ≤ {np.degrees(tdata):.1f}°); inside the control points' convex hull, where the data constrain the "
           f"asymmetric terms (NOT IN PAPER), max {e['hull']['max_px']:.2e} px over {e['hull']['n_pixels']} pixels; "
           f"{e['n_boundary']} pixels at the field's edge, whose distorted point lies beyond r(θmax) where Eq. (16) "
           "is undefined, left out (NOT IN PAPER)"
           + (f" (paper {PAPER_BACKWARD[cam]} px)" if cam in PAPER_BACKWARD else "")
           for cam, e, tdata in back]
    atomic_write_text(results / "table2.md", "\n".join(md) + "\n")
    fig3(results, *cals["Cosmicar"])
    return {"cosmicar": {m: cals["Cosmicar"][1][(m, True, "staged")].rms_px for m in MODELS}}


def fig3(results: Path, obs, out) -> None:
    """Fig. 3: (a) the estimated asymmetric distortion Δr u_r + Δt u_φ of p23, as the paper plots
    it; (b) the residuals; (c) kbref's extra panel, NOT the paper's: the part of p23's distortion
    that its best p9 fit cannot absorb (``common.experiments.beyond_p9``; errata E7: the raw
    terms are dominated by a near-gauge with the aspect ratio). In pixels; each panel's vectors scaled to fit (the paper: ×150)."""
    from ..common.plotting import distortion_figure
    from kbref.calibration import residual_norms
    W, H = obs.image_size
    # where the residuals are largest (the paper: "in the lower right corner", Fig. 3b), for the claims table;
    # image v grows downwards, so "lower" is v > H/2
    cal = out[("p23", True, "staged")]
    d = np.concatenate(residual_norms(cal, obs))
    m = np.concatenate([vw.image_points for vw in obs.views])
    quad = np.where(m[:, 1] > H / 2, "lower ", "upper ").astype(object) + np.where(m[:, 0] > W / 2, "right", "left")
    names = ("upper left", "upper right", "lower left", "lower right")
    means = {q: float(d[quad == q].mean()) for q in names if np.any(quad == q)}
    n = max(10, len(d) // 20)
    top = np.argsort(-d)[:n]
    atomic_write_text(results / "fig3_residuals.json", json.dumps({
        "quadrant_mean_px": means, "worst_quadrant": max(means, key=means.get), "n_largest": int(n),
        "largest_by_quadrant": ", ".join(f"{q} {int(np.sum(quad[top] == q))}" for q in names)}, indent=1) + "\n")
    uu, vv = np.meshgrid(np.linspace(50, W - 50, 20), np.linspace(50, H - 50, 15))
    distortion_figure(results / "figures" / "fig3.png", obs, out[("p23", True, "staged")],
                      np.stack([uu.ravel(), vv.ravel()], -1), "Fig. 3: Heikkilä's calibration data (Cosmicar)")
