"""Projection and parameter uncertainty (reference/uncertainty.py) validated by Monte Carlo.
NOT IN PAPER (the paper reports no uncertainty; its Section 5.3 set-up is reused here).

For each synthetic truth — the Section 5.3 camera and views (compare/paper/fig6.py: the p23
truth, its 12 views of a 12 × 8 target, 640 × 480; control points observed as points, not circle
centroids, so that only the noise varies) and a 200° fisheye (the conformance lens
``fisheye200mm``, 10 views of a 12 × 12 chessboard reaching past 90°) — and each model (p9, p23:
the truth restricted to the model, so the model is right and only noise is in the residuals):

1. exact observations, then ``N`` draws of independent Gaussian noise σ = ``SIGMA_PX`` per
   image coordinate; each draw calibrated by Step 4 (Levenberg–Marquardt, Eq. 18) from the
   truth — the local spread of the estimate the covariance describes, not Steps 1–3;
2. the prediction from the first draw alone, as a user has it: σ̂ from its residuals and the
   covariance at its optimum (``kbref.uncertainty``), for the directions of a 9 × 9 grid of
   pixels inside the field, at infinity;
3. the empirical standard deviation over the draws of where each estimated camera maps the
   same direction — for the "boards" definition (the direction fixed relative to the
   calibration targets, kbref's default: ``moved_points`` with the true poses as reference)
   and for the "camera" definition (fixed in the camera frame);
4. the same for every free intrinsic parameter.

Writes ``results/uncertainty_montecarlo.csv`` (camera,model,u,v,predicted_std_px,
empirical_std_px,ratio; the "boards" definition), ``uncertainty_montecarlo_camera_frame.csv``
(the same for the "camera" definition), ``uncertainty_montecarlo_params.csv``, the summary
``uncertainty_montecarlo.md`` and ``figures/uncertainty_montecarlo.png``.
"""
from __future__ import annotations

import copy

import numpy as np

from kbref.compare.common.plotting import save_figure
from kbref import backward, compute, models, params as P, solver, synthetic, uncertainty, vectors
from kbref.io import atomic_write_text
from kbref.observations import Nominal, Observations
from kbref.prediction import problem_from

SIGMA_PX = 0.25
N_DRAWS, N_DRAWS_QUICK = 100, 20
GRID = 9
MODELS = ("p9", "p23")
TOLERANCE = 0.2                 # the criterion: within 20 % at ≥ 90 % of the points
COLUMNS = ("camera", "model", "u", "v", "predicted_std_px", "empirical_std_px", "ratio")


def cameras():
    """name → (p23 truth Params, θmax, poses [(w, t)], target points (M, 3), image size)."""
    from kbref.compare.common import section53 as s53
    p53, tr53 = s53.load_truth()
    out = {"section53": (p53, min(tr53, s53.THETA_LIMIT), s53.poses(), s53.target(), s53.IMAGE_SIZE)}
    p, tm = vectors.lens_params("fisheye200mm", "p23")
    out["fisheye200"] = (p, tm, synthetic.covering_poses(10, tm, 0.5, seed=7), synthetic.grid_target(12, 12, 0.05),
                         (1280, 1024))
    return out


def _exact(spec, v, poses, X, size, tm):
    views = synthetic.observe(lambda Xc: compute.model_project(spec, Xc, v), poses, X, size, tm)
    kept = [poses[int(vw.id)] for vw in views]
    return Observations("mc", tuple(size), "chessboard", None, Nominal("equidistance", 1.0, 90.0), views), kept


def run_case(p, tm, poses, X, size, model: str, n: int, seed: int = 0):
    spec = models.get(model)
    v_true = p.restricted(model).vector
    obs, poses_true = _exact(spec, v_true, poses, X, size, tm)
    _, fixed = spec.gauge(v_true, tm)
    fit = solver.fit_spec(spec, fixed)
    rng = np.random.default_rng(seed)
    draws = []
    for k in range(n):
        o = copy.deepcopy(obs)
        for vw in o.views:
            vw.image_points = vw.image_points + rng.normal(0, SIGMA_PX, vw.image_points.shape)
        r = solver.optimise(fit, v_true, poses_true, problem_from(o, False))
        draws.append((r.v, r.poses, o))
    # the prediction from the first draw (what one calibration tells its user)
    v0, poses0, o0 = draws[0]
    cov = uncertainty.covariance(spec, v0, poses0, problem_from(o0, False), tm, fixed)   # the fits' gauge
    uv, Xd = backward.grid_rays(size, P.Params(v_true), tm, GRID, backproject_fn=compute.backproject)
    out = {"uv": uv, "sigma_hat": cov["sigma"]}
    for frame in uncertainty.FRAMES:
        pred = uncertainty.projection_std(spec, v0, poses0, cov, Xd, frame)
        if frame == "boards":
            pix = np.array([compute.model_project(spec, uncertainty.moved_points(Xd, poses_true, ps, True), vk) for vk, ps, _ in draws])
        else:
            pix = np.array([compute.model_project(spec, Xd, vk) for vk, _, _ in draws])
        emp = np.sqrt(pix[..., 0].var(0, ddof=1) + pix[..., 1].var(0, ddof=1))
        out[frame] = (pred, emp)
    free = cov["free"]
    est = np.array([vk[free] for vk, _, _ in draws])
    # σ of every free intrinsic: predicted, the draws' standard deviation and a robust one
    # (1.4826 × median absolute deviation: the spread of the bulk when a few draws run along a
    # near-gauge valley)
    mad = 1.4826 * np.median(np.abs(est - np.median(est, 0)), 0)
    out["params"] = [(spec.names[i], float(np.sqrt(cov["intrinsics"][j, j])), float(est[:, j].std(ddof=1)), float(mad[j]))
                     for j, i in enumerate(free)]
    return out


def _case(args):
    cam, model, n, seed = args
    p, tm, poses, X, size = cameras()[cam]
    return run_case(p, tm, poses, X, size, model, n, seed)


def write(results, log=print, quick=False) -> dict:
    n = N_DRAWS_QUICK if quick else N_DRAWS
    jobs = [(cam, model, n, k) for k, (cam, model) in enumerate((c, m) for c in cameras() for m in MODELS)]
    log(f"  {len(jobs)} cases × {n} calibrations from resampled noise (σ = {SIGMA_PX} px), 2 processes")
    from ..common.experiments import process_pool
    with process_pool() as pool:
        done = pool.map(_case, jobs)
    rows = {f: [] for f in uncertainty.FRAMES}
    prows, summary, cases = [], [], {}
    for (cam, model, _, _), r in zip(jobs, done):
        cases[(cam, model)] = r
        for frame in uncertainty.FRAMES:
            pred, emp = r[frame]
            for (u, v), a, b in zip(r["uv"], pred, emp):
                rows[frame].append((cam, model, u, v, a, b, a / b))
            ratio = pred / emp
            summary.append((cam, model, frame, len(ratio), float(np.mean(np.abs(ratio - 1) <= TOLERANCE)),
                            float(np.median(ratio)), float(ratio.min()), float(ratio.max()), r["sigma_hat"]))
        for name, a, b, robust in r["params"]:
            prows.append((cam, model, name, a, b, robust))
        log(f"  {cam} {model}: projection σ within 20 % at "
            f"{100 * next(s[4] for s in summary if s[:3] == (cam, model, 'boards')):.0f} % of {len(r['uv'])} directions")
    _write_csv(results / "uncertainty_montecarlo.csv", rows["boards"])
    _write_csv(results / "uncertainty_montecarlo_camera_frame.csv", rows["camera"])
    text = "camera,model,param,predicted_std,empirical_std,ratio,empirical_robust_std,robust_ratio\n" + "".join(
        f"{c},{m},{nm},{a:.6g},{b:.6g},{_q(a, b)},{rb:.6g},{_q(a, rb)}\n" for c, m, nm, a, b, rb in prows)
    atomic_write_text(results / "uncertainty_montecarlo_params.csv", text)
    atomic_write_text(results / "uncertainty_montecarlo.md", markdown(summary, prows, n))
    figure(results, cases)
    return {"montecarlo_within_20pc": {f"{c}/{m}/{f}": round(s, 3) for c, m, f, _, s, *_ in summary}}


def _q(a, b):
    return f"{a / b:.4f}" if b > 0 else "nan"


def _write_csv(path, rows):
    body = "".join(f"{c},{m},{u:.2f},{v:.2f},{a:.6g},{b:.6g},{q:.4f}\n" for c, m, u, v, a, b, q in rows)
    atomic_write_text(path, ",".join(COLUMNS) + "\n" + body)


def markdown(summary, prows, n) -> str:
    out = ["# Projection uncertainty against Monte Carlo", "",
           f"{n} calibrations per case from resampled noise (σ = {SIGMA_PX} px per coordinate), each refined by "
           "Step 4 from the truth; the prediction from the first calibration alone (its σ̂ and covariance); "
           f"directions of a {GRID} × {GRID} pixel grid inside the field, at infinity. Ratio = predicted / "
           "empirical standard deviation of the pixel (√(σ_u² + σ_v²)). The criterion: within 20 % at ≥ 90 % of "
           "the points. \"boards\": the direction fixed relative to the calibration targets (kbref's default, "
           "mrcal's choice); \"camera\": fixed in the camera frame.", "",
           "| camera | model | definition | points | within 20 % | median ratio | min | max | σ̂ (px) | criterion |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for c, m, f, k, frac, med, lo, hi, s in summary:
        out.append(f"| {c} | {m} | {f} | {k} | {100 * frac:.0f} % | {med:.3f} | {lo:.3f} | {hi:.3f} | {s:.4f} | "
                   f"{'met' if frac >= 0.9 else 'NOT met'} |")
    out += ["", "Parameters (the free intrinsics, in the gauge of the fits): predicted σ from the covariance "
            "against the draws' standard deviation (`results/uncertainty_montecarlo_params.csv` also has a robust "
            "spread, 1.4826 × MAD).", "",
            "| camera | model | parameters | within 20 % | outside 20 % (ratio) |", "|---|---|---|---|---|"]
    for c in dict.fromkeys(r[0] for r in prows):
        for m in dict.fromkeys(r[1] for r in prows if r[0] == c):
            rs = [(r[2], r[3] / r[4] if r[4] > 0 else np.inf) for r in prows if r[0] == c and r[1] == m]
            bad = [f"{nm} {q:.2g}" for nm, q in rs if not abs(q - 1) <= TOLERANCE]
            out.append(f"| {c} | {m} | {len(rs)} | {len(rs) - len(bad)} | {', '.join(bad) or '—'} |")
    out += ["", WHY]
    return "\n".join(out) + "\n"


#: Where the prediction and the Monte Carlo part, and why (docs/formats.md repeats it).
WHY = ("Where they part. (1) The \"camera\" definition for p23: a principal-point shift is nearly "
       "absorbed by a small camera rotation together with the cos φ / sin φ asymmetric terms; along that "
       "curved valley first-order propagation is far off, in either direction (the table's camera rows, and "
       "u0, v0 among the parameters). The \"boards\" definition moves the direction with the camera's "
       "rotation, the valley cancels out, and the prediction holds. (2) p23's parameters one by one: Δr and "
       "Δt are products (l·i, m·j) whose factors trade against each other and against mu, mv and the "
       "radial terms on a finite field of view; where a Fourier factor is nearly zero (Section 5.3's truth "
       "has j ≈ 1e-4) its polynomial is undetermined and a few draws run far along the valley (the ratios "
       "near 0). Those parameters mean nothing on their own and their σ should not be quoted; the pixels "
       "they make are predicted within 20 %. p9's parameters are.")


#: The cameras' names as a reader knows them (``cameras``' keys are file names).
TITLES = {"section53": "the Section 5.3 camera (truth: JY left's p23, scaled)",
          "fisheye200": "a 200° fisheye (conformance lens fisheye200mm, p23)"}


def figure(results, cases):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.8))
    for ax, cam in zip(axes, dict.fromkeys(c for c, _ in cases)):
        lo, hi = np.inf, 0
        for (c, model), r in cases.items():
            if c != cam:
                continue
            for frame, mk in (("boards", "o"), ("camera", "x")):
                pred, emp = r[frame]
                ax.loglog(emp, pred, mk, ms=4, alpha=0.7, label=f"{model}, {frame}",
                          mfc="none" if mk == "o" else None)
                lo, hi = min(lo, emp.min(), pred.min()), max(hi, emp.max(), pred.max())
        x = np.array([lo * 0.8, hi * 1.25])
        ax.plot(x, x, "k-", lw=0.8, label="predicted = empirical")
        ax.fill_between(x, 0.8 * x, 1.2 * x, color="0.85", zorder=0, label="±20 %")
        ax.set_xlabel("empirical σ over the calibrations (px)")
        ax.set_ylabel("predicted σ from one calibration (px)")
        ax.set_title(TITLES.get(cam, cam), fontsize=10)
        ax.legend(fontsize=7)
    fig.suptitle(f"Projection uncertainty: prediction against Monte Carlo (σ = {SIGMA_PX} px)", y=0.99)
    fig.tight_layout()
    save_figure(fig, results / "figures" / "uncertainty_montecarlo.png")
    plt.close(fig)
