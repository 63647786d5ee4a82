"""Collecting data for a fisheye: what the number of views, their tilt and the part of the field
they reach do to a calibration, measured on synthetic boards whose camera is known. NOT IN PAPER
(issue #32: the page docs/collecting-data.md quotes this study's table).

Truth: a 190° p9 fisheye (k1 = 1, k2 = −0.04, k3 = 0.001, mu = mv = 220 px, 640 × 480, θmax = 95°).
Each set: a 12 × 12 chessboard (5 cm squares) at 0.5 m, the views spread over the field up to a
given share of θmax, tilted at random up to a given angle (``synthetic.covering_poses``), every
corner moved by Gaussian noise of σ = 0.3 px; kbref p9 (``calibration.calibrate``) from the
nominal equidistance lens. For three seeds per set the table gives the mean of: the fit's RMS;
the projection error of the fitted camera against the truth at θ = 20°, 50°, 80° and 90° (the RMS
over 36 azimuths; the camera frame is the truth's, fixed by the definition of the poses); and the
predicted σ there from the covariance (noise only, ``uncertainty.projection_std``, "camera"
frame, directions at infinity). Where the error exceeds σ by far, the model error or the lack of
data dominates, which no covariance shows.
"""
from __future__ import annotations

import argparse
import csv
import io
import sys
from pathlib import Path

import numpy as np

from kbref import backward, calibration, compute, params as P
from kbref.io import atomic_write_text
from kbref.observations import Nominal
from kbref.prediction import problem_from
from kbref.synthetic import synthetic_observations
from kbref.uncertainty import covariance, projection_std

from ..common.experiments import ROOT

TRUTH = P.Params.from_named(k1=1.0, k2=-0.04, k3=0.001, mu=220.0, mv=220.0, u0=319.5, v0=239.5)
THETA_MAX = np.radians(95.0)
SIZE = (640, 480)
NOISE_PX = 0.3
SEEDS = (0, 1, 2)
THETAS_DEG = (20, 50, 80, 90)
#: (experiment, setting label, views, tilt (rad), reach: the views' centres up to this share of θmax)
SETS = (
    ("views", "4 views", 4, 0.6, 0.8), ("views", "8 views", 8, 0.6, 0.8), ("views", "16 views", 16, 0.6, 0.8),
    ("views", "32 views", 32, 0.6, 0.8),
    ("tilt", "tilt ≤ 6°", 12, 0.1, 0.8), ("tilt", "tilt ≤ 17°", 12, 0.3, 0.8), ("tilt", "tilt ≤ 34°", 12, 0.6, 0.8),
    ("reach", "views up to 0.3·θmax", 12, 0.6, 0.3), ("reach", "views up to 0.55·θmax", 12, 0.6, 0.55),
    ("reach", "views up to 0.8·θmax", 12, 0.6, 0.8),
)


def one_set(n_views, tilt, reach, seed):
    obs = synthetic_observations(lambda Xc: compute.project(Xc, TRUTH), THETA_MAX, SIZE,
                                 Nominal("equidistance", 220.0, 95.0), n_views=n_views, seed=seed,
                                 noise_px=NOISE_PX, name="collect", tilt=tilt, reach=reach)
    cal = calibration.calibrate(obs, "p9")
    phi = np.radians(np.arange(0, 360, 10.0))
    err, sig = [], []
    cov = covariance(cal.spec, cal.vector, cal.pose_pairs, problem_from(obs, False), cal.theta_max or np.pi)
    for t in THETAS_DEG:
        rays = backward.ray(np.full(phi.size, np.radians(t)), phi)
        d = compute.project(rays, cal.camera) - compute.project(rays, TRUTH)
        err.append(float(np.sqrt(np.mean(np.sum(d ** 2, axis=1)))))
        sig.append(float(np.sqrt(np.mean(projection_std(cal.spec, cal.vector, cal.pose_pairs, cov, rays, "camera",
                                                          True) ** 2))))
    return {"views": len(obs.views), "points": obs.n_points, "theta_data_deg": float(np.degrees(cal.theta_data_max)),
            "rms_px": cal.rms_px, "err": err, "sigma": sig}


def run(log=print) -> list[dict]:
    rows = []
    for exp, label, n, tilt, reach in SETS:
        res = [one_set(n, tilt, reach, s) for s in SEEDS]
        row = {"experiment": exp, "setting": label, "views": np.mean([r["views"] for r in res]),
               "points": np.mean([r["points"] for r in res]), "theta_data_deg": np.mean([r["theta_data_deg"] for r in res]),
               "rms_px": np.mean([r["rms_px"] for r in res])}
        for i, t in enumerate(THETAS_DEG):
            row[f"error_{t}_px"] = float(np.mean([r["err"][i] for r in res]))
            row[f"sigma_{t}_px"] = float(np.mean([r["sigma"][i] for r in res]))
        rows.append(row)
        log(f"  [collect] {label}: {row['views']:.0f} views, data to {row['theta_data_deg']:.1f}°, error at 90° "
            f"{row['error_90_px']:.3g} px (σ {row['sigma_90_px']:.3g} px)")
    return rows


def write_tables(results: Path, rows: list[dict]) -> None:
    cols = list(rows[0])
    buf = io.StringIO()
    w = csv.DictWriter(buf, cols, lineterminator="\n")
    w.writeheader()
    w.writerows([{k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()} for r in rows])
    atomic_write_text(results / "data_collection.csv", buf.getvalue())
    md = ["# Collecting data for a fisheye — measured on synthetic boards (NOT IN PAPER)", "",
          "Truth: a 190° p9 fisheye, 640 × 480; a 12 × 12 chessboard at 0.5 m; σ = 0.3 px noise; kbref p9; means "
          f"of {len(SEEDS)} seeds. *error*: the fitted camera against the truth (px, RMS over 36 azimuths); *σ*: the "
          "covariance's prediction there (noise only). `compare/studies/data_collection.py`.", "",
          "| experiment | setting | views | points | data reach θ | fit RMS | " +
          " | ".join(f"error / σ at {t}°" for t in THETAS_DEG) + " |", "|---|---|---|---|---|---|" + "---|" * len(THETAS_DEG)]
    for r in rows:
        md.append(f"| {r['experiment']} | {r['setting']} | {r['views']:.0f} | {r['points']:.0f} | {r['theta_data_deg']:.1f}° | "
                  f"{r['rms_px']:.3f} | " + " | ".join(f"{r[f'error_{t}_px']:.3g} / {r[f'sigma_{t}_px']:.3g}"
                                                       for t in THETAS_DEG) + " |")
    atomic_write_text(results / "data_collection.md", "\n".join(md) + "\n")


def write(results: Path, log=print) -> dict:
    """make tables' part ``collect``: the study, then results/data_collection.{csv,md}."""
    rows = run(log)
    write_tables(results, rows)
    return {r["setting"]: round(r["error_90_px"], 3) for r in rows}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m kbref.compare.studies.data_collection", description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "results")
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    write(a.out, lambda s: print(s, file=sys.stderr))
    return 0


if __name__ == "__main__":
    sys.exit(main())
