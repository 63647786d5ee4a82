"""Section 5.3 reproduced: synthetic circle images, the centroid bias and Fig. 6.

Paper: Section 5.3. The truth is a full p23 camera from a real fisheye calibration, 640×480
pixels; 12 synthetic views of a plane of circles (gray 180 on 5), blurred (σ = 1 px) and
quantised; the control points are found by a fixed threshold and the gray-level-weighted
centre of mass; 10 calibrations at each noise level from 0 to 15 gray levels.

What kbref's set-up is (the paper gives only the numbers above; docs/section5.md):
- Truth: ``fixtures/synthetic/section53_truth.json`` — kbref's p23 calibration of OpenCV's JY
  left fisheye camera (``fixtures/observations/opencv-jy-left.json``, training views, made by
  ``make fixtures``: ``python -m kbref.compare.paper.fig6 --make-truth``), its pixel scale halved (1280×800 → 640×400) and
  the principal point moved down by 40 px to fit a 640×480 image. The paper used its own
  fisheye camera (Fig. 5), whose parameters it does not list.
- Target: 12 × 8 circles of radius 60 mm at 250 mm spacing (2.75 m × 1.75 m of centres) on a
  3 m × 2 m plane; 12 poses at 1.1 m (``poses``) covering the field of view up to about 85°.
- Detection: threshold 92.5 (midway between 5 and 180), plain gray levels as weights (the
  paper's), regions under 10 px or touching the border dropped.
- Identification: ``synthetic.identify_circles`` from four operator clicks per view (the
  true projected centres of four extreme circles plus a uniform ±2 px error).
- Calibration: ``calibration.calibrate(model="p23")`` from the nominal lens (equidistance,
  f = 280 px, θmax = 90°) with the centroid correction (Eq. 19) on the last stage
  (``centroid_stages="last"``), both p23 starts (relaxed and zero, the better kept:
  ``P23_STARTS``), K = 16 boundary samples (its quadrature error is measured and reported).
- Errors per trial (pixels, per point, √ of the mean squared distance): measurement =
  detected vs true centroid (Eq. 19 under the truth); residual = detected vs fitted; estimation
  = true vs fitted centroid, each under its own camera and poses. At a least-squares optimum
  the residual is orthogonal to the estimation error, so measurement² ≈ residual² + estimation²
  (Heikkilä's check, the paper's ref. [18]).
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

from kbref import compute
from kbref import backward, calibration, forward, geometry, models, synthetic
from kbref import centroid as C
from kbref import params as P
from kbref.io import atomic_write_json, atomic_write_text, open_output
from kbref.observations import Nominal, Observations, View
from kbref.prediction import problem_from
from kbref.compute import predict
from kbref.result import pose_pairs

from ..common import paper_values
from ..common.experiments import ROOT, field_error as field_error_of, process_pool, split_views
from ..common.section53 import GRID, IMAGE_SIZE, RADIUS, THETA_LIMIT, TRUTH_FILE, load_truth, poses, target

SOURCE_OBS = ROOT / "fixtures" / "observations" / "opencv-jy-left.json"
FG, BG = 180.0, 5.0
THRESHOLD = 92.5
MIN_AREA = 10
CLICK_ERROR_PX = 2.0
NOMINAL = Nominal("equidistance", 280.0, 90.0)
K_FIT = 16                               # boundary samples of Eq. (19) in the sweep's calibrations
P23_STARTS = ("relaxed", "zero")         # both of calibrate's p23 starts, the better kept
K_TRUE = 64                              # ... and for the true centroids
NOISE_LEVELS = tuple(range(16))
TRIALS = 10
QUICK_NOISE, QUICK_TRIALS = (0, 5, 10, 15), 2
PAPER_RMS_BIAS_PX = float(paper_values.CENTROID_BIAS)     # compare/common/paper_values.py


# ---------------------------------------------------------------------------------------
# The truth and the scene
# ---------------------------------------------------------------------------------------
def make_truth(path: Path = TRUTH_FILE, log=print) -> dict:
    """Calibrate p23 on JY left (training views, as in Section 5.2's comparison), scale it to
    640×480 and write the truth file. Run by ``make fixtures`` (``python -m kbref.compare.paper.fig6 --make-truth``)."""
    from kbref import observations
    obs = observations.load(SOURCE_OBS)
    train, _ = split_views(obs, obs.held_out or None)
    log(f"calibrating p23 on {SOURCE_OBS.name}: {len(train.views)} training views, {train.n_points} points")
    cal = calibration.calibrate(train, "p23", progress=log)
    from kbref.conversions import scale_image
    v = scale_image(P.Params.from_dict(cal.params), 0.5, (0.0, 40.0)).vector
    d = {"format": "kbref-camera-truth-1",
         "what": "ground truth of the Section 5.3 reproduction (compare/paper/fig6.py)",
         "source": {"observations": "fixtures/observations/opencv-jy-left.json",
                    "calibration": "kbref calibrate p23 on its training views (every 5th view held out)",
                    "calibration_rms_px": cal.rms_px, "calibration_params_1280x800": cal.params,
                    "command": "make fixtures (python -m kbref.compare.paper.fig6 --make-truth)"},
         "transform": "pixel scale halved (1280x800 -> 640x400: mu, mv / 2; u0, v0 -> (x + 0.5)/2 - 0.5), "
                      "then v0 + 40 px to centre it in a 640x480 image",
         "image_size": list(IMAGE_SIZE), "model": "p23",
         "params": {n: float(x) for n, x in zip(P.NAMES, v)}}
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(path, d)
    return d


def _boundaries(p, pose, X):
    """θ (M, 64) and pixels (M, 64, 2) of 64 boundary samples of every circle."""
    R = geometry.rotation_matrix(pose[0])
    Xb = C.boundary_points(X[:, :2], RADIUS, 64) @ R.T + pose[1]
    return forward.directions(Xb)[0], compute.project(Xb, p)


#: How far inside the image border a circle must lie to count as visible (px).
VISIBLE_MARGIN_PX = 1.5


def visible(p, pose, X, margin: float = VISIBLE_MARGIN_PX):
    """Circles wholly inside the image (``margin`` px from the border) and the field θ < 90°."""
    W, H = IMAGE_SIZE
    tb, mb = _boundaries(p, pose, X)
    ok = ((mb[..., 0] > margin) & (mb[..., 1] > margin) & (mb[..., 0] < W - 1 - margin)
          & (mb[..., 1] < H - 1 - margin) & (tb < THETA_LIMIT))
    return np.flatnonzero(np.all(ok, axis=1))


def in_field(p, pose, X):
    """Circles wholly inside θ < 90° (their centroids are defined), whether or not in the image."""
    return np.flatnonzero(np.all(_boundaries(p, pose, X)[0] < THETA_LIMIT, axis=1))


def true_centroids(p, pose, X, K: int = K_TRUE):
    """Eq. (19) under the truth for every circle in the field; NaN for the others. (M, 2)."""
    out = np.full((len(X), 2), np.nan)
    idx = in_field(p, pose, X)
    R = geometry.rotation_matrix(pose[0])
    out[idx] = C.centroid_boundary(lambda Xc: compute.project(Xc, p), R, pose[1], X[idx, :2], RADIUS, K)
    return out


# ---------------------------------------------------------------------------------------
# Worker state (filled before the process pool forks)
# ---------------------------------------------------------------------------------------
_S: dict = {}


def _unproject(uv):
    th, ph = compute.backproject(uv, _S["p"], _S["theta_range"], exact=True)
    return backward.ray(th, ph)


def _render(j):
    w, t = _S["poses"][j]
    return synthetic.render_circles(_unproject, geometry.rotation_matrix(w), t, _S["X"][:, :2], RADIUS,
                                    IMAGE_SIZE, supersample=16)


def _pool(n_jobs):
    return process_pool(n_jobs)


def _workers() -> int:
    return max(1, min(2, os.cpu_count() or 1))


def observe_images(images, rng, p_nominal=None):
    """Detect and identify the control points of every view: an Observations and the list of
    (det_index, circle_index) per view."""
    X = _S["X"]
    u0, v0 = forward.image_centre(IMAGE_SIZE)
    p_nominal = p_nominal or P.Params.from_named(k1=1.0, mu=NOMINAL.focal_length_px, mv=NOMINAL.focal_length_px,
                                                 u0=u0, v0=v0)
    views, ids = [], []
    for j, img in enumerate(images):
        det, _ = synthetic.detect_centroids(img, THRESHOLD, min_area=MIN_AREA, drop_border=True)
        marks = synthetic.mark_points(_S["visible"][j], GRID)
        clicks = _S["centres_px"][j][marks] + rng.uniform(-CLICK_ERROR_PX, CLICK_ERROR_PX, (4, 2))
        di, gi = synthetic.identify_circles(det, X, marks, clicks, p_nominal, THETA_LIMIT)
        views.append(View(str(j), X[gi], det[di]))
        ids.append(gi)
    return Observations("section53", IMAGE_SIZE, "circles", RADIUS, NOMINAL, views), ids


def _predicted(cal, obs, centroids: bool, K=K_TRUE):
    """The fitted camera's predictions for ``obs``: centroids (Eq. 19, K samples) or centres."""
    return predict(models.get("p23"), P.Params.from_dict(cal.params).vector, pose_pairs(cal.poses),
                   problem_from(obs, centroids, K))


def errors(cal, obs, ids, centroid_model: bool = True):
    """(rms_measurement, rms_residual, rms_estimation, n_points, n_misidentified) in pixels."""
    true = [_S["centroids"][j][gi] for j, gi in enumerate(ids)]
    meas = np.concatenate([v.image_points for v in obs.views])
    tru = np.concatenate(true)
    fit = np.concatenate(_predicted(cal, obs, centroid_model))

    def rms(a, b):
        return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))
    wrong = int(np.sum(np.linalg.norm(meas - tru, axis=1) > 3.0))
    return rms(meas, tru), rms(meas, fit), rms(tru, fit), len(meas), wrong


def _trial(args):
    noise, trial = args
    t0 = time.perf_counter()
    rng = np.random.default_rng([53, int(round(noise * 10)), trial])
    images = [synthetic.add_noise(img, rng, noise) for img in _S["ideal"]]
    obs, ids = observe_images(images, rng)
    cal = calibration.calibrate(obs, "p23", centroid_correction=True, centroid_stages="last",
                                p23_starts=P23_STARTS, boundary_samples=K_FIT)
    m, r, e, n, wrong = errors(cal, obs, ids)
    return {"noise_std": noise, "trial": trial, "rms_measurement_px": m, "rms_residual_px": r,
            "rms_estimation_px": e, "n_points": n, "misidentified": wrong, "converged": cal.converged,
            "rms_reported_px": cal.rms_px, "wall_s": time.perf_counter() - t0}


# ---------------------------------------------------------------------------------------
# The experiment
# ---------------------------------------------------------------------------------------
def setup(log=print, n_jobs=None):
    """Truth, scene, true centroids and the rendered area fractions (in parallel)."""
    p, trange = load_truth()
    X = target()
    ps = poses()
    _S.update(p=p, theta_range=trange, X=X, poses=ps)
    _S["visible"] = [visible(p, q, X) for q in ps]
    _S["centroids"] = [true_centroids(p, q, X) for q in ps]
    _S["centres_px"] = [compute.project(X @ geometry.rotation_matrix(w).T + t, p) for w, t in ps]
    n_jobs = n_jobs or _workers()
    t0 = time.perf_counter()
    with _pool(n_jobs) as pool:
        frac = pool.map(_render, range(len(ps)))
    _S["frac"] = np.array(frac)
    _S["ideal"] = [synthetic.ideal_image(f, 1.0, FG, BG) for f in _S["frac"]]      # blurred and quantised, once
    log(f"    rendered {len(ps)} views of {IMAGE_SIZE[0]}x{IMAGE_SIZE[1]} px in {time.perf_counter() - t0:.1f} s "
        f"({n_jobs} processes); {sum(len(v) for v in _S['visible'])} circles wholly in the images")


def centroid_bias():
    """The RMS distance between the centroid of each projected circle (Eq. 19) and the projected
    centre, over the circles wholly inside the images (the paper: 0.45 px)."""
    d = []
    for j, vis in enumerate(_S["visible"]):
        d.append(np.linalg.norm(_S["centroids"][j][vis] - _S["centres_px"][j][vis], axis=1))
    d = np.concatenate(d)
    return {"rms_bias_px": float(np.sqrt(np.mean(d ** 2))), "max_bias_px": float(d.max()),
            "median_bias_px": float(np.median(d)), "n_circles": int(len(d)), "n_views": len(_S["visible"])}


def rendering_error(log=print):
    """How exact the images are: (a) pixel discretisation — the area-weighted centroid of each
    rendered circle (no blur, no quantisation) against Eq. (19), an error of any image, part
    of the zero-noise measurement error; (b) the renderer's own error — its bilinear sub-pixels
    against exact back-projection of every sub-pixel, on six circles of the most oblique view;
    (c) the Green-form quadrature with K = 16 against K = 512."""
    from scipy import ndimage
    out = {}
    worst = []
    for j, f in enumerate(_S["frac"]):
        lab, n = ndimage.label(f > 0, structure=np.ones((3, 3)))
        com = np.array(ndimage.center_of_mass(f, lab, np.arange(1, n + 1)))[:, ::-1]
        vis = _S["visible"][j]
        truth = _S["centroids"][j][vis]
        dd = np.linalg.norm(com[:, None] - truth[None], axis=2)
        worst.append(dd.min(axis=0))
    a = np.concatenate(worst)
    out["pixel_discretisation_max_px"] = float(a.max())
    out["pixel_discretisation_rms_px"] = float(np.sqrt(np.mean(a ** 2)))
    # (b) on the view whose visible circles are seen most obliquely: the renderer (16² bilinear
    # sub-pixels) against exact back-projection of 32² sub-pixels per edge pixel
    j = 9
    w, t = _S["poses"][j]
    R = geometry.rotation_matrix(w)
    sel = _S["X"][_S["visible"][j][:6], :2]
    fa = synthetic.render_circles(_unproject, R, t, sel, RADIUS, IMAGE_SIZE, supersample=16)
    fb = synthetic.render_circles(_unproject, R, t, sel, RADIUS, IMAGE_SIZE, supersample=32, exact_subsamples=True)
    fc = synthetic.render_circles(_unproject, R, t, sel, RADIUS, IMAGE_SIZE, supersample=32)

    def coms(f):
        lab, n = ndimage.label(fb > 0, structure=np.ones((3, 3)))
        return np.array(ndimage.center_of_mass(f, lab, np.arange(1, n + 1)))
    out["renderer_vs_exact_subsamples_centroid_max_px"] = float(np.abs(coms(fa) - coms(fb)).max())
    out["supersample_16_vs_32_centroid_max_px"] = float(np.abs(coms(fa) - coms(fc)).max())
    # (c) quadrature
    q = 0.0
    for jj, (w, t) in enumerate(_S["poses"]):
        vis = _S["visible"][jj]
        Rj = geometry.rotation_matrix(w)
        pr = (lambda Xc: compute.project(Xc, _S["p"]))
        a16 = C.centroid_boundary(pr, Rj, t, _S["X"][vis, :2], RADIUS, K_FIT)
        a512 = C.centroid_boundary(pr, Rj, t, _S["X"][vis, :2], RADIUS, 512)
        q = max(q, float(np.abs(a16 - a512).max()))
    out["eq19_K16_vs_K512_max_px"] = q
    log(f"    pixel discretisation (ideal image) vs Eq. 19: max {out['pixel_discretisation_max_px']:.2e} px; "
        f"renderer vs exact sub-pixels {out['renderer_vs_exact_subsamples_centroid_max_px']:.1e} px; "
        f"K=16 quadrature {q:.1e} px")
    return out


def without_correction(log=print):
    """Calibrate the noise-free detections with and without the centroid correction, and with the
    correction from the relaxed p23 start alone (``relaxed_start_alone``: why both starts are run)."""
    rng = np.random.default_rng([53, 999])
    images = [synthetic.image_from_fraction(f, rng, 0.0, 1.0, FG, BG) for f in _S["frac"]]
    obs, ids = observe_images(images, rng)
    rows = {}
    truth = _S["p"]
    for label, corr, starts in (("with_correction", True, P23_STARTS), ("without_correction", False, P23_STARTS),
                                ("relaxed_start_alone", True, ("relaxed",))):
        cal = calibration.calibrate(obs, "p23", centroid_correction=corr, centroid_stages="last",
                                    p23_starts=starts, boundary_samples=K_FIT)
        m, r, e, n, wrong = errors(cal, obs, ids, centroid_model=corr)
        est = P.Params.from_dict(cal.params)
        rows[label] = {"rms_residual_px": r, "rms_estimation_px": e, "rms_measurement_px": m, "n_points": n,
                       **{f"{k}_minus_truth": float(getattr(est, k) - getattr(truth, k))
                          for k in ("mu", "mv", "u0", "v0")},
                       "field_error_max_px": field_error(est, truth)}
        log(f"    noise-free, {label.replace('_', ' ')}: residual {r:.4f} px, estimation {e:.4f} px, "
            f"u0 {rows[label]['u0_minus_truth']:+.3f} px, field error max {rows[label]['field_error_max_px']:.3f} px")
    return rows


def field_error(est, truth, n: int = 41) -> float:
    """Largest error of the estimated camera against the truth over the whole image
    (``common.experiments.field_error``; every pixel of the 640×480 image is inside the truth's
    field: the field's limit is 0.999 of its back-projection range, r(θ)'s turning point)."""
    return field_error_of(lambda Xc: compute.project(Xc, est), truth, _S["theta_range"] * 0.999, IMAGE_SIZE, n)


def sweep(noise_levels, trials, log=print, n_jobs=None):
    jobs = [(float(s), k) for s in noise_levels for k in range(trials)]
    rows = []
    t0 = time.perf_counter()
    with _pool(n_jobs or _workers()) as pool:
        for n, row in enumerate(pool.imap(_trial, jobs), 1):
            rows.append(row)
            if row["trial"] == trials - 1:
                lvl = [r for r in rows if r["noise_std"] == row["noise_std"]]
                log(f"    [{n}/{len(jobs)}] noise σ = {row['noise_std']:4.1f}: measurement "
                    f"{np.mean([r['rms_measurement_px'] for r in lvl]):.4f}, residual "
                    f"{np.mean([r['rms_residual_px'] for r in lvl]):.4f}, estimation "
                    f"{np.mean([r['rms_estimation_px'] for r in lvl]):.4f} px ({time.perf_counter() - t0:.0f} s)")
    return rows


def summarise(rows):
    """Per noise level: mean, min and max of the three errors, and the Pythagorean ratio
    √(residual² + estimation²) / measurement (1 at a global minimum)."""
    out = []
    for s in sorted({r["noise_std"] for r in rows}):
        lvl = [r for r in rows if r["noise_std"] == s]
        d = {"noise_std": s, "trials": len(lvl)}
        for k in ("rms_measurement_px", "rms_residual_px", "rms_estimation_px"):
            x = np.array([r[k] for r in lvl])
            d[k] = (float(x.mean()), float(x.min()), float(x.max()))
        pyth = [np.hypot(r["rms_residual_px"], r["rms_estimation_px"]) / r["rms_measurement_px"] for r in lvl]
        d["pythagoras"] = (float(np.mean(pyth)), float(np.min(pyth)), float(np.max(pyth)))
        d["n_points"] = (min(r["n_points"] for r in lvl), max(r["n_points"] for r in lvl))
        d["misidentified"] = sum(r["misidentified"] for r in lvl)
        d["not_converged"] = sum(not r["converged"] for r in lvl)
        out.append(d)
    return out


def plot(summary, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from ..common.plotting import save_figure
    s = np.array([d["noise_std"] for d in summary])
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for k, label, mk in (("rms_measurement_px", "RMS measurement error", "o"),
                         ("rms_residual_px", "RMS residual error", "s"),
                         ("rms_estimation_px", "RMS estimation error", "^")):
        m = np.array([d[k] for d in summary])
        # mean − min can be −1 ulp when every trial gives the same value (the mean of equal floats rounds)
        yerr = np.maximum(0.0, [m[:, 0] - m[:, 1], m[:, 2] - m[:, 0]])
        ax.errorbar(s, m[:, 0], yerr=yerr, marker=mk, ms=4, capsize=3, label=label)
    pyth = np.array([np.hypot(d["rms_residual_px"][0], d["rms_estimation_px"][0]) for d in summary])
    ax.plot(s, pyth, "k:", lw=1.6, zorder=5, label="√(residual² + estimation²): on the measurement curve\n"
                                                  "when the Pythagorean equality holds")
    ax.set_xlabel("noise standard deviation (gray levels)")
    ax.set_ylabel("error (pixels)")
    trials = sorted({d["trials"] for d in summary})
    ax.set_title(f"Fig. 6 (kbref): {'–'.join(map(str, trials))} calibration trials per noise level; bars = min/max")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    save_figure(fig, path)
    plt.close(fig)


def sample_images(fig_dir: Path, views=(0, 9), noise=(0.0, 15.0)):
    """A few of the synthetic images as 8-bit PNG (the exact pixels a trial detects on)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    written = []
    for j in views:
        for s in noise:
            rng = np.random.default_rng([53, int(round(s * 10)), 0])
            img = synthetic.image_from_fraction(_S["frac"][j], rng, s, 1.0, FG, BG)
            path = fig_dir / f"section53_view{j:02d}_noise{int(s):02d}.png"
            with open_output(path, binary=True, create_parents=True) as f:
                plt.imsave(f, img, cmap="gray", vmin=0, vmax=255, format="png")
            written.append(path.name)
    return written


def write(results: Path, log=print, quick: bool = False) -> dict:
    """The ``synthetic`` part of make tables."""
    results = Path(results)
    fig_dir = results / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    setup(log)
    bias = centroid_bias()
    log(f"    centroid bias: RMS {bias['rms_bias_px']:.3f} px over {bias['n_circles']} circles "
        f"(paper {PAPER_RMS_BIAS_PX} px), max {bias['max_bias_px']:.3f} px")
    bias["paper_rms_bias_px"] = PAPER_RMS_BIAS_PX
    bias["rendering"] = rendering_error(log)
    bias["noise_free_calibration"] = without_correction(log)
    bias["truth"] = "fixtures/synthetic/section53_truth.json"
    atomic_write_json(results / "centroid_bias.json", bias)
    levels, trials = (QUICK_NOISE, QUICK_TRIALS) if quick else (NOISE_LEVELS, TRIALS)
    log(f"    Fig. 6 sweep: {len(levels)} noise levels x {trials} trials ({_workers()} processes)")
    rows = sweep(levels, trials, log)
    cols = ("noise_std", "trial", "rms_measurement_px", "rms_residual_px", "rms_estimation_px",
            "n_points", "misidentified", "converged")
    lines = [",".join(cols)]
    for r in rows:
        lines.append(",".join(f"{r[c]:.6f}" if isinstance(r[c], float) else str(r[c]) for c in cols))
    atomic_write_text(results / "fig6.csv", "\n".join(lines) + "\n")
    summary = summarise(rows)
    plot(summary, fig_dir / "fig6.png")
    samples = sample_images(fig_dir)
    atomic_write_text(results / "fig6.md", markdown(summary, bias, samples, quick))
    return {"rms_bias_px": bias["rms_bias_px"], "trials": len(rows),
            "misidentified": sum(r["misidentified"] for r in rows)}


def markdown(summary, bias, samples, quick) -> str:
    nf = bias["noise_free_calibration"]
    rd = bias["rendering"]
    out = ["Truth: kbref's p23 calibration of OpenCV's JY left fisheye (`fixtures/synthetic/section53_truth.json`, "
           f"scaled to {IMAGE_SIZE[0]}×{IMAGE_SIZE[1]}; the paper used its own fisheye camera). {len(poses())} views of "
           f"{GRID[0]} × {GRID[1]} circles (r = {1000 * RADIUS:g} mm). "
           f"Two counts, two quantities: {bias['n_circles']} circles lie wholly inside the images with a {VISIBLE_MARGIN_PX:g}-px margin "
           "(`visible`: the set the centroid bias below is taken over); the detector, which drops only blobs that "
           f"touch the border, finds and identifies {summary[0]['n_points'][1]} control points in the noise-free "
           "images (column *control points* of the Fig. 6 table; the paper: 680 control points). Set-up and every "
           "choice the paper leaves open: `compare/paper/fig6.py`'s docstring.", "",
           "### The centroid bias (Section 5.3, first experiment)", "",
           "| quantity | kbref | paper |", "|---|---|---|",
           f"| RMS distance, centroid of the projected circle (Eq. 19) − projected centre | {bias['rms_bias_px']:.3f} px "
           f"| {PAPER_RMS_BIAS_PX} px |",
           f"| largest such distance | {bias['max_bias_px']:.3f} px | — |", "",
           "Calibrating the noise-free images with and without the correction (p23, same detections):", "",
           "| | RMS residual | RMS estimation | u0 − true | v0 − true | mu − true | largest field error |",
           "|---|---|---|---|---|---|---|"]
    labels = {"with_correction": "with correction", "without_correction": "without correction",
              "relaxed_start_alone": "with correction, the relaxed p23 start alone (NOT IN PAPER)"}
    for k in (k for k in labels if k in nf):
        d = nf[k]
        out.append(f"| {labels[k]} | {d['rms_residual_px']:.4f} px | {d['rms_estimation_px']:.4f} px | "
                   f"{d['u0_minus_truth']:+.3f} | {d['v0_minus_truth']:+.3f} | {d['mu_minus_truth']:+.3f} | "
                   f"{d['field_error_max_px']:.3f} px |")
    out += ["", "Without the correction the model's prediction is the projected centre, so the estimation error "
            "is measured against the true centroids it should have predicted; the field error compares the two "
            "cameras over the whole image (rotation between frames fitted out). kbref runs two p23 starts and "
            "keeps the better (NOT IN PAPER); the last row is the relaxed one alone: a residual above the "
            "truth's own cost (the RMS measurement error) is a local minimum.", "",
            f"Rendering error (far below the effects measured): the renderer's area centroids against exact "
            f"back-projection of 32² sub-pixels per edge pixel differ by at most "
            f"{rd['renderer_vs_exact_subsamples_centroid_max_px']:.1e} px, 16² against 32² sub-pixels by "
            f"{rd['supersample_16_vs_32_centroid_max_px']:.1e} px; Eq. (19) with K = 16 against 512 boundary samples "
            f"by {rd['eq19_K16_vs_K512_max_px']:.1e} px. For comparison, pixel discretisation alone (area centroid "
            f"of an ideal unblurred image vs Eq. 19) is up to {rd['pixel_discretisation_max_px']:.1e} px "
            f"(RMS {rd['pixel_discretisation_rms_px']:.1e}): an error of any image, part of the zero-noise "
            "measurement error the paper mentions.", "",
            "### Fig. 6 — errors against image noise" + (" (QUICK sweep)" if quick else ""), "",
            "Mean (min–max) over the trials, pixels. Pythagoras = √(residual² + estimation²) / measurement.", "",
            "| noise σ (gray levels) | trials | RMS measurement | RMS residual | RMS estimation | Pythagoras | control points detected | misidentified | not converged |",
            "|---|---|---|---|---|---|---|---|---|"]
    for d in summary:
        f = lambda t: f"{t[0]:.4f} ({t[1]:.4f}–{t[2]:.4f})"
        out.append(f"| {d['noise_std']:g} | {d['trials']} | {f(d['rms_measurement_px'])} | {f(d['rms_residual_px'])} | "
                   f"{f(d['rms_estimation_px'])} | {d['pythagoras'][0]:.3f} | {d['n_points'][0]}–{d['n_points'][1]} | "
                   f"{d['misidentified']} | {d['not_converged']} |")
    out += ["", "Sample images (the pixels the detector sees): " + ", ".join(f"[{s}](figures/{s})" for s in samples), ""]
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    import argparse
    ap = argparse.ArgumentParser(prog="python -m kbref.compare.paper.fig6")
    ap.add_argument("--make-truth", action="store_true", help="regenerate fixtures/synthetic/section53_truth.json")
    ap.add_argument("--results", default="results")
    ap.add_argument("--quick", type=int, default=0)
    a = ap.parse_args(argv)
    if a.make_truth:
        make_truth()
        print(f"wrote {TRUTH_FILE}")
        return 0
    write(Path(a.results), print, bool(a.quick))
    return 0


if __name__ == "__main__":
    sys.exit(main())
