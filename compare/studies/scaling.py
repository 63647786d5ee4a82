"""``make bench`` (scaling): wall time and peak memory of whole calibrations against the number of views.

NOT A TEST (timings are noisy on a 2-core machine); NOT IN PAPER. The same synthetic fisheye data
for every tool and size: the fisheye180 lens of the conformance files (p9), boards of 10 × 7
corners whose centres are spread up to 0.8 · ``FIELD_DEG`` off axis at 0.5 m with tilts up to ``TILT`` rad
(``synthetic.covering_poses``), noise
σ = 0.2 px, the views of a size the first n of one seeded sequence. Each (tool, size) runs in a
child process of its own (its peak resident memory is its own), timed around the calibration call
only; the RMS is recomputed per point from the returned parameters.

- kbref p9 and p23: ``kbref.calibration.calibrate``, everything ``kbref calibrate`` does (Steps
  1–4, the diagnosis, the covariance and the warnings);
- mrcal ``LENSMODEL_OPENCV8``: ``mrcal.optimize`` seeded with kbref's Steps 1–3 (focal length
  and principal point of the p6 start, distortion 0, kbref's initial poses); kbref's own time for
  those steps is not counted for mrcal;
- ``cv2.fisheye.calibrate`` (KB4), CALIB_RECOMPUTE_EXTRINSIC | CALIB_FIX_SKEW |
  CALIB_USE_INTRINSIC_GUESS with the same seed's focal length and principal point (from its own
  start, f guessed from the image size, it asserts in InitExtrinsics on this data: 21 of 30 single
  views fail alone, measured).

A tool whose run at one size takes longer than ``BUDGET_S`` is not run at the larger sizes (a row
says so). Writes results/bench_scaling.csv, results/bench_scaling.md (the table, the growth
exponent of wall time from 100 to 1,000 views by least squares on log–log axes, and the
kbref p9 / mrcal speed ratio per size) and results/figures/bench_scaling.png.
"""
from __future__ import annotations

import argparse
import csv
import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from kbref.io import atomic_write_text

VIEWS = (10, 20, 50, 100, 200, 500, 1000)
QUICK_VIEWS = (10, 50, 200)
TOOLS = ("kbref p9", "kbref p23", "mrcal OPENCV8", "cv2.fisheye.calibrate")
FIELD_DEG, TILT, SIGMA_PX = 70.0, 0.6, 0.2          # TILT: covering_poses' default, stated
GRID = (10, 7)                                       # the board's corners per view
BUDGET_S = 150.0


def observations(n_views: int):
    """The first n views of the seeded synthetic sequence (module docstring)."""
    from kbref import compute, vectors
    from kbref.observations import Nominal
    from kbref.synthetic import synthetic_observations
    p, _ = vectors.lens_params("fisheye180", "p9")
    nom = Nominal("equidistance", float(p.mu * p.k[0]), 90.0)
    return synthetic_observations(lambda X: compute.project(X, p), np.radians(FIELD_DEG), (1280, 960), nom,
                                  n_views=n_views, grid=GRID, spacing=0.05, seed=3, noise_px=SIGMA_PX,
                                  name=f"scaling-{n_views}")


def _one(tool: str, n_views: int) -> dict:
    """Run one (tool, size) in this process → {"wall_s", "rms_px", "views", "points", "error"}."""
    import resource
    import time
    from kbref.conversions import mrcal_core, p9_to_opencv_fisheye
    obs = observations(n_views)
    out = {"views": len(obs.views), "points": obs.n_points, "error": ""}
    if tool.startswith("kbref"):
        from kbref import calibration
        work = lambda: calibration.calibrate(obs, tool.split()[1])          # noqa: E731
    elif tool.startswith("mrcal"):
        from kbref import calibration
        from ..peers.mrcal_models import Mrcal
        p6, _, poses = calibration.initial_parameters(obs)                  # the seed: not timed
        intr = np.concatenate([mrcal_core(p6), np.zeros(8)])
        work = lambda: Mrcal.calibrate(obs, "LENSMODEL_OPENCV8", intr, poses)   # noqa: E731
    else:
        from kbref import calibration
        from ..peers.opencv_fisheye import OpenCVFisheyePython
        p6, _, _ = calibration.initial_parameters(obs)                      # the seed: not timed
        K0, _ = p9_to_opencv_fisheye(p6)                                    # its K; D starts from zero
        work = lambda: OpenCVFisheyePython.calibrate(obs, K0=K0)            # noqa: E731
    t0 = time.perf_counter()
    try:
        out["rms_px"] = work().rms_px
    except Exception as e:  # noqa: BLE001 - a peer's failure is a row of the table
        out["rms_px"], out["error"] = float("nan"), " ".join(str(e).split())[:160]
    out["wall_s"] = time.perf_counter() - t0
    out["max_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return out


def growth_exponent(views, walls) -> float:
    """The slope of log(wall) against log(views), least squares over sizes from 100 to 1,000 views."""
    v, w = np.asarray(views, float), np.asarray(walls, float)
    keep = (v >= 100) & (v <= 1000) & np.isfinite(w) & (w > 0)
    if keep.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(v[keep]), np.log(w[keep]), 1)[0])


def _table(rows) -> str:
    lines = ["# Calibration time against the number of views (make bench)", "",
             f"Synthetic fisheye boards (10 × 7 corners, board centres up to {0.8 * FIELD_DEG:g}° off axis, tilts up to {TILT} rad, "
             f"σ = {SIGMA_PX} px), the same views for every tool; one run each in its own process, wall time "
             "around the calibration call only, peak resident memory of that process. mrcal OPENCV8 and OpenCV are "
             "seeded with kbref's Steps 1–3 (not counted in their time; OpenCV's own start asserts on these views). "
             "NOT A TEST.", "",
             "| tool | views | points | wall time (s) | peak memory (MB) | RMS (px) | note |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        wall = f"{r['wall_s']:.2f}" if r["wall_s"] == r["wall_s"] else "—"
        rms = f"{r['rms_px']:.4f}" if r["rms_px"] == r["rms_px"] else "—"
        mem = f"{r['max_rss_mb']:.0f}" if r["max_rss_mb"] == r["max_rss_mb"] else "—"
        lines.append(f"| {r['tool']} | {r['views']} | {r['points']} | {wall} | {mem} | {rms} | {r['error'] or ''} |")
    lines += ["", "| tool | growth exponent of wall time, 100 → 1,000 views |", "|---|---|"]
    for tool in TOOLS:
        mine = [r for r in rows if r["tool"] == tool and not r["error"]]
        g = growth_exponent([r["requested"] for r in mine], [r["wall_s"] for r in mine])
        lines.append(f"| {tool} | {g:.2f} |" if g == g else f"| {tool} | — (fewer than two sizes from 100 to 1,000 ran) |")
    lines += ["", "| views | kbref p9 speed / mrcal OPENCV8 speed |", "|---|---|"]
    by = {(r["tool"], r["requested"]): r for r in rows}
    for n in sorted({r["requested"] for r in rows}):
        a, b = by.get(("kbref p9", n)), by.get(("mrcal OPENCV8", n))
        if a and b and not a["error"] and not b["error"]:
            lines.append(f"| {n} | {b['wall_s'] / a['wall_s']:.2f} |")
    return "\n".join(lines) + "\n"


def _plot(rows, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for tool, mark in zip(TOOLS, "osd^"):
        mine = [r for r in rows if r["tool"] == tool and not r["error"]]
        if mine:
            ax.loglog([r["views"] for r in mine], [r["wall_s"] for r in mine], marker=mark, label=tool)
    v = np.array([10.0, 1000.0])
    ax.loglog(v, 0.05 * v / 10, "k:", lw=0.8, label="slope 1 (linear)")
    ax.set_xlabel(f"views ({GRID[0] * GRID[1]} points each)")
    ax.set_ylabel("wall time of one calibration (s)")
    ax.set_title("Calibration time against views (make bench)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m kbref.compare.studies.scaling")
    ap.add_argument("--views", type=int, nargs="+", default=None)
    ap.add_argument("--quick", default="", help="non-empty and not 0 (make's QUICK): the sizes of QUICK_VIEWS only")
    ap.add_argument("--tools", nargs="+", default=list(TOOLS))
    ap.add_argument("--out", default="results/bench_scaling.csv")
    ap.add_argument("--one", nargs=2, metavar=("TOOL", "VIEWS"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.one:
        print(json.dumps(_one(a.one[0], int(a.one[1]))))
        return 0
    sizes = a.views or (QUICK_VIEWS if a.quick not in ("", "0") else VIEWS)
    rows, stopped = [], {}
    print(f"kbref scaling bench: views {', '.join(map(str, sizes))}; tools {', '.join(a.tools)}")
    for n in sizes:
        for tool in a.tools:
            if tool in stopped:
                rows.append({"tool": tool, "requested": n, "views": n, "points": "", "wall_s": float("nan"),
                             "rms_px": float("nan"), "max_rss_mb": float("nan"),
                             "error": f"not run: {stopped[tool]}"})
                continue
            r = subprocess.run([sys.executable, "-m", "kbref.compare.studies.scaling", "--one", tool, str(n)],
                               capture_output=True, text=True)
            if r.returncode != 0:
                res = {"views": n, "points": "", "wall_s": float("nan"), "rms_px": float("nan"),
                       "max_rss_mb": float("nan"), "error": (r.stderr.strip().splitlines() or ["died"])[-1][:160]}
            else:
                res = json.loads(r.stdout.strip().splitlines()[-1])
            row = {"tool": tool, "requested": n, **res}
            rows.append(row)
            print(f"  {tool:<24} {n:>5} views: {row['wall_s']:8.2f} s, {row['max_rss_mb']:7.0f} MB, "
                  f"RMS {row['rms_px']:.4f} px {row['error']}", flush=True)
            if row["wall_s"] == row["wall_s"] and row["wall_s"] > BUDGET_S:
                stopped[tool] = f"{n} views took {row['wall_s']:.0f} s (budget {BUDGET_S:.0f} s)"
    out = Path(a.out)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=["tool", "requested", "views", "points", "wall_s", "max_rss_mb", "rms_px", "error"],
                       lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, buf.getvalue())
    atomic_write_text(out.with_suffix(".md"), _table(rows))
    _plot(rows, out.parent / "figures" / "bench_scaling.png")
    print(f"wrote {out}, {out.with_suffix('.md')}, {out.parent / 'figures' / 'bench_scaling.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
