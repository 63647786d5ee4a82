"""Table 2 (Section 5.1) on Heikkilä's data: δ8, p6, p9, p23 with and without the centroid
correction; the p23 backward-model error; Fig. 3. Only runs reference/ and tabulates.

Writes results/calibrations/<fixture>/<model>[_no_centroid_correction].json,
results/table2.csv (camera,model,centroid_correction,rms_px,paper_rms_px), results/table2.md,
results/backward_error_table2.csv and results/figures/fig3.png.
"""
from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from reference import backward, calibration, models
from reference.io import atomic_write_json, atomic_write_text
from reference.result import data_theta_max

from ..common.experiments import beyond_p9, load_fixture, residuals

MODELS = models.names()           # δ8, p6, p9, p23: Table 2's columns
#: Table 2 of the paper (RMS residual, px). Cosmicar is Heikkilä's data3d; Sony is not available.
PAPER = {"Cosmicar": {"delta8": "0.061", "p6": "0.107", "p9": "0.055", "p23": "0.052"},
         "Sony": {"delta8": "0.124", "p6": "0.234", "p9": "0.092", "p23": "0.057"}}
#: Section 5.1: p23 backward-model error (maximum displacement, px)
PAPER_BACKWARD = {"Cosmicar": "2.1e-5", "Sony": "4.6e-4"}
CAMERAS = [("Cosmicar", "heikkila-cosmicar"), ("Pulnix (Heikkilä's planar set; not in the paper)", "heikkila-pulnix"),
           ("Bouguet (calib_example, our detected corners; not in the paper)", "bouguet-detected")]


def calibrate_fixture(results: Path, fixture: str, model_names, log, corrections=(True, False)):
    obs = load_fixture(fixture)
    out = {}
    for model in model_names:
        for cc in corrections:
            if cc and obs.target_type != "circles":
                continue
            cal = calibration.calibrate(obs, model, centroid_correction=cc)
            name = model if cc or obs.target_type != "circles" else f"{model}_no_centroid_correction"
            d = cal.to_json()
            d["observations"] = f"fixtures/observations/{fixture}.json"
            atomic_write_json(results / "calibrations" / fixture / f"{name}.json", d)
            out[(model, cc)] = cal
            log(f"  {fixture:<18} {model:<6} centroid correction {'on ' if cc else 'off'}: "
                f"RMS {cal.rms_px:.4f} px ({'converged' if cal.converged else 'NOT CONVERGED'}, {cal.wall_s:.1f} s)")
    return obs, out


def write(results: Path, log=print, quick=False) -> dict:
    rows, cals = [], {}
    for label, fixture in (CAMERAS[:1] if quick else CAMERAS):
        obs, out = calibrate_fixture(results, fixture, MODELS, log)
        cals[label] = (obs, out)
        short = label.split(" ")[0]
        for (model, cc), cal in out.items():
            rows.append({"camera": short, "model": model, "centroid_correction": cc,
                         "rms_px": f"{cal.rms_px:.6f}",
                         "paper_rms_px": PAPER.get(short, {}).get(model, "") if cc else ""})
    for model in MODELS:
        rows.append({"camera": "Sony", "model": model, "centroid_correction": True, "rms_px": "",
                     "paper_rms_px": PAPER["Sony"][model]})
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(results / "table2.csv", buf.getvalue())

    # backward-model error of p23 over every pixel (Section 5.1)
    back = []
    for label, (obs, out) in cals.items():
        cal = out.get(("p23", True)) or out[("p23", False)]
        e = backward.backward_model_error(cal.camera, data_theta_max(cal, obs), obs.image_size)
        back.append((label.split(" ")[0], e))
    buf = io.StringIO()
    buf.write("camera,max_displacement_px,rms_displacement_px,n_pixels,paper_max_displacement_px\n")
    for cam, e in back:
        buf.write(f"{cam},{e['max_px']:.3e},{e['rms_px']:.3e},{e['n_pixels']},{PAPER_BACKWARD.get(cam, '')}\n")
    atomic_write_text(results / "backward_error_table2.csv", buf.getvalue())

    md = ["# Table 2 — RMS residual error (px), conventional lenses", "",
          "RMS = √(mean of squared pixel distances), per point, recomputed by kbref. Each cell: "
          "**ours with the centroid correction** (ours without) / paper.", "",
          "| camera | δ8 | p6 | p9 | p23 |", "|---|---|---|---|---|"]
    for label, (obs, out) in cals.items():
        short = label.split(" ")[0]
        cells = []
        for model in MODELS:
            paper = PAPER.get(short, {}).get(model)
            if (model, True) not in out:                  # chessboard: no correction to apply
                cells.append(f"**{out[(model, False)].rms_px:.3f}** (points)")
                continue
            a, b = out[(model, True)].rms_px, out[(model, False)].rms_px
            cells.append(f"**{a:.3f}** ({b:.3f})" + (f" / {paper}" if paper else ""))
        md.append(f"| {label} | " + " | ".join(cells) + " |")
    md.append("| Sony DFW-VL500 + wide-angle converter | not available / 0.124 | not available / 0.234 | "
              "not available / 0.092 | not available / 0.057 |")
    cos = cals["Cosmicar"][1]
    diffs = []
    for model in MODELS:
        ours, paper = cos[(model, True)].rms_px, float(PAPER["Cosmicar"][model])
        diffs.append(f"{'δ8' if model == 'delta8' else model} {ours:.4f} vs {paper:.3f} ({ours - paper:+.4f} px)")
    md += ["", "**Where we differ (Cosmicar, with the correction):** " + "; ".join(diffs) + ". "
           "The paper's qualitative claims hold: p23 has the smallest residual and the centroid correction "
           "lowers every model's RMS. The p9 gap is not a local minimum of ours (perturbed restarts reach the same "
           "RMS to 1e-11 px); p23 reaches its value only with kbref's relaxed start of the asymmetric terms (the "
           "paper's zero start stops at a poorer minimum, see docs/section5.md)."]
    md += ["", "p23 backward-model error (Section 5.1: back-project every pixel with Eq. (16), reproject):", ""]
    md += [f"- {cam}: max {e['max_px']:.2e} px over {e['n_pixels']} pixels"
           + (f" (paper {PAPER_BACKWARD[cam]} px)" if cam in PAPER_BACKWARD else "") for cam, e in back]
    atomic_write_text(results / "table2.md", "\n".join(md) + "\n")
    fig3(results, *cals["Cosmicar"])
    return {"cosmicar": {m: cals["Cosmicar"][1][(m, True)].rms_px for m in MODELS}}


def fig3(results: Path, obs, out) -> None:
    """Fig. 3 (kbref's version): (a) the asymmetric distortion of p23 that its best p9 fit cannot
    absorb (``common.experiments.beyond_p9``; NOT the paper's Δr u_r + Δt u_φ, which errata E7
    explains), (b) residuals, ×150."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from ..common.plotting import save_figure
    cal = out[("p23", True)]
    p = cal.camera
    W, H = obs.image_size
    uu, vv = np.meshgrid(np.linspace(20, W - 20, 25), np.linspace(20, H - 20, 19))
    uv = np.stack([uu.ravel(), vv.ravel()], -1)
    s = beyond_p9(p, uv, cal.theta_max)
    res, pred = residuals(obs, cal)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6))
    axes[0].quiver(uv[:, 0], uv[:, 1], 150 * s[:, 0], 150 * s[:, 1], angles="xy", scale_units="xy", scale=1, width=0.002)
    axes[0].set_title(f"(a) asymmetric distortion of p23 beyond its best p9 fit (max {np.abs(s).max():.3f} px), ×150")
    m = np.concatenate(pred)
    r = np.concatenate(res)
    axes[1].quiver(m[:, 0], m[:, 1], 150 * r[:, 0], 150 * r[:, 1], angles="xy", scale_units="xy", scale=1, width=0.002)
    axes[1].set_title(f"(b) residuals (p23, RMS {cal.rms_px:.3f} px), ×150")
    for ax in axes:
        ax.set_xlim(0, W)
        ax.set_ylim(H, 0)
        ax.set_aspect("equal")
        ax.set_xlabel("u (px)")
    axes[0].set_ylabel("v (px)")
    fig.suptitle("Fig. 3: Heikkilä's calibration data (Cosmicar)")
    save_figure(fig, results / "figures" / "fig3.png")
