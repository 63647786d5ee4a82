"""Projection-uncertainty maps of the real cameras: kbref p9 and p23 beside mrcal's splined model.
NOT IN PAPER.

For every real fixture (compare/studies/comparison.py's cameras), on its calibration views
(the held-out views left out): kbref's p9 and p23 (the comparison's calibrations when
``make tables`` made them, else calibrated here) and σ_uv of the pixel of the direction of every
pixel of a grid inside the field — ``kbref.uncertainty.projection_uncertainty``, the
"boards" definition at infinity, σ̂ from each fit's own residuals. Beside them, where the
views are one planar grid of points (mrcal's board form; not the circle targets, which mrcal
fits without a centroid correction, nor BabelCalib's several boards), mrcal's
``LENSMODEL_SPLINED_STEREOGRAPHIC`` fitted to the same views and mrcal's own
``projection_uncertainty`` at the same pixels with the same σ (kbref p23's σ̂).

Writes ``results/uncertainty_maps.csv`` (camera,model,n_pixels,sigma_hat_px,median_std_px,
max_std_px,fraction_below_threshold,fraction_below_sigma_hat) and ``uncertainty_maps.md``, and one figure per camera,
``figures/uncertainty_map_<fixture>.png``, with the region under ``THRESHOLD_PX`` outlined.
"""
from __future__ import annotations

import json

import numpy as np

from kbref.compare.common.experiments import load_fixture, split_views
from kbref.evaluation import fitted_views
from kbref.compare.common.plotting import save_figure
from kbref.compare.common.experiments import CAMERAS, QUICK_CAMERAS
from kbref.compare.peers.mrcal_models import splined_seed
from kbref import backward, calibration, compute
from kbref.errors import KbrefError
from kbref.io import atomic_write_text
from kbref.result import Calibration
from kbref.uncertainty import projection_uncertainty

GRID = 41                      # pixels across the image (rows in proportion)
THRESHOLD_PX = 0.5             # "where the camera is known to half a pixel" (the maps' white line)
MODELS = ("p9", "p23")


def _calibration(results, fixture, model, train):
    f = results / "calibrations" / fixture / f"{model}_train.json"
    if f.exists():
        return Calibration.from_json(json.loads(f.read_text()))
    return calibration.calibrate(train, model)


def _grid_shape(size):
    """(ny, nx) of the maps' grid: GRID pixels across, square cells."""
    return int(round(GRID * size[1] / size[0])), GRID


def _board(train):
    """(nx, ny), spacing and the views re-centred on the grid's middle when every view is one
    planar grid of points; None otherwise."""
    if train.target_type != "chessboard":
        return None
    X = np.concatenate([v.object_points for v in train.views])
    if np.ptp(X[:, 2]) > 0:
        return None
    xs, ys = np.unique(np.round(X[:, 0], 9)), np.unique(np.round(X[:, 1], 9))
    d = np.diff(xs)
    if len(d) == 0 or np.ptp(d) > 1e-6 * d[0] or np.ptp(np.diff(ys)) > 1e-6 * d[0] or abs(np.diff(ys)[0] - d[0]) > 1e-6 * d[0]:
        return None
    return (len(xs), len(ys)), float(d[0]), np.array([xs.mean(), ys.mean(), 0.0])


def mrcal_map(train, seed9: Calibration, uv, sigma):
    """mrcal's splined model on the training views in board form, and its projection σ at uv."""
    import copy
    from kbref import geometry
    from ..peers.mrcal_models import calibrate_board, projection_uncertainty as mrcal_uncertainty
    board = _board(train)
    if board is None:
        return None, "not one planar grid of points (mrcal's board form)"
    grid, spacing, centre = board
    views = copy.deepcopy(train)
    for v in views.views:
        v.object_points = v.object_points - centre
    poses = [(w, t + geometry.rotation_matrix(w) @ centre) for w, t in seed9.pose_pairs]
    lens, intr = splined_seed(train, seed9)
    fit = calibrate_board(views, grid, spacing, lens, intr, poses, regularization=True)
    return mrcal_uncertainty(fit, uv, sigma), lens


def write(results, log=print, quick=False) -> dict:
    rows, figs = [], {}
    cams = CAMERAS if not quick else [c for c in CAMERAS if c[1] in QUICK_CAMERAS]
    for label, fixture, _ in cams:
        obs = load_fixture(fixture)
        train, _ = split_views(obs, obs.held_out or None)
        maps = {}
        for model in MODELS:
            try:
                cal = _calibration(results, fixture, model, train)
                uv, X = backward.grid_rays(obs.image_size, cal.camera, cal.theta_max, GRID, _grid_shape(obs.image_size)[0],
                                           backproject_fn=compute.backproject)
                std = projection_uncertainty(cal, fitted_views(cal, train), X)
            except KbrefError as e:
                log(f"  {label} {model}: no map ({e})")
                continue
            maps[f"kbref {model}"] = (uv, std, cal.noise_sigma_px)
        if "kbref p23" in maps:
            uv, _, sigma = maps["kbref p23"]
            seed = _calibration(results, fixture, "p9", train)
            try:
                std, lens = mrcal_map(fitted_views(seed, train), seed, uv, sigma)
            except KbrefError as e:
                std, lens = None, f"mrcal failed: {e}"
            if std is not None:
                maps["mrcal splined"] = (uv, std, sigma)
            else:
                log(f"  {label}: no mrcal map ({lens})")
        for name, (uv, std, sigma) in maps.items():
            ok = np.isfinite(std)
            rows.append((label, fixture, name, int(ok.sum()), sigma, float(np.median(std[ok])), float(std[ok].max()),
                         float(np.mean(std[ok] < THRESHOLD_PX)), float(np.mean(std[ok] < sigma))))
            log(f"  {label} {name}: σ of the projection median {np.median(std[ok]):.3g} px, max {std[ok].max():.3g} px")
        figs[fixture] = (label, obs.image_size, maps)
        figure(results, fixture, label, obs.image_size, maps)
    text = "camera,model,n_pixels,sigma_hat_px,median_std_px,max_std_px,fraction_below_threshold,fraction_below_sigma_hat\n" + "".join(
        f"{f},{m},{n},{s:.4g},{a:.4g},{b:.4g},{c:.3f},{d:.3f}\n" for _, f, m, n, s, a, b, c, d in rows)
    atomic_write_text(results / "uncertainty_maps.csv", text)
    atomic_write_text(results / "uncertainty_maps.md", markdown(rows))
    return {}


def markdown(rows) -> str:
    out = ["# Projection uncertainty of the real cameras", "",
           "σ_uv (px) of the pixel of each direction of a grid of pixels inside the field, the direction fixed "
           "relative to the calibration targets, at infinity (`reference/uncertainty.py`); kbref's σ̂ from each "
           "fit's residuals; mrcal's splined model on the same views with its own `projection_uncertainty` and "
           f"kbref p23's σ̂. The last two columns: the fraction of those pixels where σ_uv < {THRESHOLD_PX} px, and "
           "where it is below σ̂ (the camera known better than one observation). The maximum is where the model "
           "extrapolates beyond the data's θ range (the result's `theta_data_max`).",
           "", f"| camera | model | pixels | σ̂ (px) | median σ_uv (px) | max σ_uv (px) | below {THRESHOLD_PX} px | below σ̂ |",
           "|---|---|---|---|---|---|---|---|"]
    for label, _, m, n, s, a, b, c, d in rows:
        out.append(f"| {label} | {m} | {n} | {s:.3f} | {a:.3f} | {b:.3f} | {100 * c:.0f} % | {100 * d:.0f} % |")
    out += ["", "Maps: `figures/uncertainty_map_<fixture>.png` (the region below the threshold outlined)."]
    return "\n".join(out) + "\n"


def figure(results, fixture, label, size, maps):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm
    if not maps:
        return
    W, H = size
    ny, nx = _grid_shape(size)
    g = backward.image_grid(size, nx, ny).reshape(ny, nx, 2)  # the grid's cells' pixels
    allv = np.concatenate([s[np.isfinite(s)] for _, s, _ in maps.values()])
    norm = LogNorm(vmin=max(allv.min(), 1e-3), vmax=max(allv.max(), 2e-3))
    fig, axes = plt.subplots(1, len(maps), figsize=(4.8 * len(maps), 3.6 * H / W + 1.2), squeeze=False)
    for ax, (name, (uv, std, _)) in zip(axes[0], maps.items()):
        img = np.full(g.shape[:2], np.nan)
        # each map pixel back to its grid cell (the grid's own coordinates)
        iu = np.rint(uv[:, 0] / (W - 1) * (g.shape[1] - 1)).astype(int)
        iv = np.rint(uv[:, 1] / (H - 1) * (g.shape[0] - 1)).astype(int)
        img[iv, iu] = std
        mesh = ax.pcolormesh(g[0, :, 0], g[:, 0, 1], img, norm=norm, cmap="viridis", shading="nearest")
        if np.nanmin(img) < THRESHOLD_PX < np.nanmax(img):
            ax.contour(g[0, :, 0], g[:, 0, 1], img, levels=[THRESHOLD_PX], colors="w", linewidths=1.2)
        ok = np.isfinite(std)
        ax.set_xlim(0, W)
        ax.set_ylim(H, 0)
        ax.set_aspect("equal")
        ax.set_title(f"{name}: median {np.median(std[ok]):.3g} px", fontsize=9)
        ax.set_xlabel("u (px)")
        ax.set_ylabel("v (px)")
        fig.colorbar(mesh, ax=ax, label="σ of the projection (px)", shrink=0.8)
    fig.suptitle(f"{label}: projection uncertainty, σ̂ from the residuals (white line: {THRESHOLD_PX} px; "
                 "blank: outside the model's field)", fontsize=10)
    save_figure(fig, results / "figures" / f"uncertainty_map_{fixture}.png")
    plt.close(fig)
