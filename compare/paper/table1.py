"""Table 1 and Figs. 1(a), 2 of Section 3: writes results/table1.{csv,md} and the figures.

Only tabulates and plots: the fits are kbref.fits.table1_fits.
"""
from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from kbref import fits, projections as pr
from kbref.io import atomic_write_text

MODELS = ("M1", "M2", "P3", "P9")
EQ = {name: i + 1 for i, name in enumerate(pr.PROJECTIONS)}


def write(results: Path, log=print) -> dict:
    t = fits.table1_fits()
    rows = []
    for proj in pr.PROJECTIONS:
        for m in MODELS:
            rows.append({"projection": proj, "model": m, "max_error_px": t[proj][m].max_error,
                         "paper_max_error_px": fits.TABLE1_PAPER[proj][m]})
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({**r, "max_error_px": f"{r['max_error_px']:.6g}"})
    atomic_write_text(results / "table1.csv", buf.getvalue())

    md = ["# Table 1 — the approximation errors (px)", "",
          "Maximum vertical distance between each projection (f = 200 px, 0.1° grid on "
          "[0, θmax]) and its least-squares approximation. Each cell: **ours** / paper. "
          "✓ = ours rounds to the printed value.", "",
          "| projection | θmax | " + " | ".join(MODELS) + " |", "|---|---|" + "---|" * len(MODELS)]
    mismatches = []
    for proj in pr.PROJECTIONS:
        cells = []
        for m in MODELS:
            ours, paper = t[proj][m].max_error, fits.TABLE1_PAPER[proj][m]
            d = fits.printed_decimals(paper)
            ok = fits.agrees_with_printed(ours, paper)
            if not ok:
                mismatches.append((proj, m, ours, paper))
            cells.append(f"**{ours:.{d + 2}f}** / {paper} {'✓' if ok else '✗'}")
        md.append(f"| ({EQ[proj]}) {proj} | {fits.TABLE1_THETA_MAX_DEG[proj]:g}° | " + " | ".join(cells) + " |")
    md += ["", "M1 and M2 were fitted by Levenberg–Marquardt (scipy `least_squares`, method `lm`) from "
           "several deterministic starts; the smallest sum of squares is reported:", ""]
    for proj in pr.PROJECTIONS:
        for m in ("M1", "M2"):
            f = t[proj][m]
            md.append(f"- ({EQ[proj]}) {m}: a = {f.params[0]:.6g}, b = {f.params[1]:.6g}; {f.note}; "
                      f"max error {f.max_error:.4g} px, RMS {f.rms_error:.4g} px")
    if mismatches:
        md += ["", "Cells that differ from the paper beyond its rounding:"]
        md += [f"- ({EQ[p]}) {m}: ours {o:.4g}, paper {q}" for p, m, o, q in mismatches]
    else:
        md += ["", "All 20 cells agree with the paper to its printed rounding."]
    atomic_write_text(results / "table1.md", "\n".join(md) + "\n")
    _figures(results / "figures", t)
    log(f"  table 1: {20 - len(mismatches)}/20 cells agree with the paper's rounding")
    return {"mismatches": mismatches}


def _figures(folder: Path, t) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from ..common.plotting import save_figure
    folder.mkdir(parents=True, exist_ok=True)

    # Fig. 1(a): projections (1)–(5) with f = 1
    fig, ax = plt.subplots(figsize=(5, 4))
    th = np.linspace(0, np.pi, 721)
    for name in pr.PROJECTIONS:
        lim = pr.THETA_LIMIT[name]
        tt = th[th < (np.radians(80) if name == "perspective" else lim + 1e-12)]
        ax.plot(tt, pr.projection_r(name, tt, 1.0), label=f"({EQ[name]}) {name}")
    ax.set_xlim(0, np.pi)
    ax.set_ylim(0, 2.2)
    ax.set_xlabel("θ (rad)")
    ax.set_ylabel("r (f = 1)")
    ax.set_title("Fig. 1(a): projections (1)–(5)")
    ax.legend(fontsize=8)
    save_figure(fig, folder / "fig1a.png")

    # Fig. 2: each projection with its M1, M2 and P3 approximations (f = 200 px)
    fig, axes = plt.subplots(1, 5, figsize=(17, 3.6))
    for ax, name in zip(axes, pr.PROJECTIONS):
        theta = fits.theta_grid(np.radians(fits.TABLE1_THETA_MAX_DEG[name]))
        r = pr.projection_r(name, theta, fits.TABLE1_F)
        ax.plot(np.degrees(theta), r, "k", lw=2.5, label=f"({EQ[name]})")
        ax.plot(np.degrees(theta), pr.micusik_m1(theta, *t[name]["M1"].params), "--", label="M1")
        ax.plot(np.degrees(theta), pr.micusik_m2(theta, *t[name]["M2"].params), "-.", label="M2")
        k = np.zeros(5)
        k[:2] = t[name]["P3"].params
        from kbref.radial import r_of_theta
        ax.plot(np.degrees(theta), r_of_theta(theta, k), ":", lw=2, label="P3")
        ax.set_title(f"({EQ[name]}) {name}")
        ax.set_xlabel("θ (deg)")
        ax.legend(fontsize=7)
    for ax in axes:
        ax.set_ylabel("r (px)")
    fig.suptitle("Fig. 2: approximations (f = 200 px)")
    save_figure(fig, folder / "fig2.png")
