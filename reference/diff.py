"""Are two calibrations the same camera? The projection difference over the image, against the
difference their noise alone would make.

NOT IN PAPER (the paper compares models by their RMS on the same data). The question mrcal answers
with ``mrcal.projection_diff`` and cross-validation, for cameras from any tool kbref reads
(``cameras``):

1. A grid of pixels q over camera A's image (``grid``: mrcal's, N columns from 0 to W − 1 and
   round((H − 1)/(W − 1)·(N − 1)) + 1 rows from 0 to H − 1), unprojected by A to unit rays v(q).
2. The two camera frames differ by a rotation the intrinsics imply (each calibration's frame is
   only defined through its own views): R̂ = argmin Σ_{q ∈ region} |m_B(R v(q)) − q|², a
   least-squares fit of three rotation parameters over the fit region (pixels, the unit the
   difference is reported in; mrcal fits the same rotation from the angles between the rays).
   Directions at infinity: no translation is fitted.
3. The difference d(q) = |m_B(R̂ v(q)) − q| px at every grid pixel that both cameras cover.

The fit region: ``region="data"`` (default), the pixels whose ray lies within the incidence angle
the calibration data of A (else of B) reach; ``"image"``, every pixel both cameras cover;
``focus_deg``, the pixels within that incidence angle of A's axis; ``focus_radius_px``, the pixels
within that distance of the image centre (mrcal's ``focus_radius``).

The fit's cost decides the rotation where the two cameras disagree: on JY left's two halves
(kbref p9, exported as mrcal splines) over the whole image, kbref's pixel fit gives a median
difference of 1.20 px and mrcal's angle fit 1.31 px; at mrcal's rotation kbref's difference is
mrcal's to 1e-13 px, and within 200 px of the centre the two fits' medians agree to 0.1 %
(tests/test_diff.py).

Where both cameras carry a covariance (kbref results with their observations), the predicted σ of
the difference, σ_d(q), is the first-order propagation of both calibrations' intrinsics
covariances through the difference as computed, the fitted rotation's share removed
(``predicted_sigma``; the two calibrations independent: from separate data). The verdict compares
the RMS of d over the region with the RMS of σ_d: ratio = √(mean d²) / √(mean σ_d²). "consistent with
noise" when ratio ≤ ``CONSISTENT_RATIO``. The σ are noise only: a ratio well above 1 is model error
(a model too lean for the lens, or data that pull the two fits apart), never counted in σ.
"""
from __future__ import annotations

import numpy as np

from . import geometry
from .errors import InputError

#: The verdict's threshold on √(mean d²)/√(mean σ_d²) over the fit region. Two independent noise draws
#: of one camera give ratios of about 1 (tests/test_diff.py: a Monte Carlo of 60 pairs); 2 leaves room
#: for the spread of a ratio estimated from one pair, and flags a difference twice what noise makes.
CONSISTENT_RATIO = 2.0
#: The grid's columns, mrcal's default.
GRID_COLUMNS = 60


def grid(image_size, columns: int = GRID_COLUMNS) -> np.ndarray:
    """Pixels (rows, columns, 2) over a W × H image (module docstring, step 1)."""
    W, H = image_size
    rows = int(round((H - 1) / (W - 1) * (columns - 1))) + 1
    u, v = np.meshgrid(np.linspace(0, W - 1, columns), np.linspace(0, H - 1, rows))
    return np.stack([u, v], -1)


def fit_rotation(cam_b, rays, q):
    """R̂ (3, 3) minimising Σ |m_B(R v) − q|² over the rays v (N, 3) and pixels q (N, 2)
    (module docstring, step 2): Gauss–Newton on the rotation vector from 0, by central differences."""
    from scipy.optimize import least_squares

    def resid(w):
        m = cam_b.project(rays @ geometry.rotation_matrix(w).T)
        r = (m - q).ravel()
        return np.where(np.isfinite(r), r, 0.0)
    if len(rays) < 3:
        raise InputError("fewer than 3 pixels in the fit region")
    w = least_squares(resid, np.zeros(3), method="lm", x_scale=1e-3, xtol=1e-15, ftol=1e-15, gtol=1e-15).x
    return geometry.rotation_matrix(w)


def difference(cam_a, cam_b, region: str = "data", focus_deg: float | None = None,
               columns: int = GRID_COLUMNS, with_sigma: bool = True, focus_radius_px: float | None = None) -> dict:
    """The projection difference of B against A over A's image (module docstring). Returns {"q"
    (rows, cols, 2), "theta_deg" (rows, cols) A's incidence angle, "diff_px" (rows, cols) NaN where
    not both cameras cover q, "sigma_px" (rows, cols) or None, "in_region" (rows, cols) bool,
    "region" (a description), "R" (3, 3), "rotation_deg", "median_px", "p95_px", "max_px",
    "ratio" or None, "consistent" or None, "beyond_data" (share of the region beyond the θ the
    calibration data reach, that θ) or None, "undetermined" {"A"/"B": names the result lists}}."""
    if cam_a.image_size is None:
        raise InputError(f"{cam_a.label}: no image size in the file: the grid of pixels needs one")
    q = grid(cam_a.image_size, columns)
    shape = q.shape[:2]
    qf = q.reshape(-1, 2)
    v = cam_a.unproject(qf)
    theta = np.degrees(np.arccos(np.clip(v[:, 2], -1, 1)))
    covered = np.all(np.isfinite(v), axis=1) & np.all(np.isfinite(cam_b.project(v)), axis=1)
    if focus_radius_px is not None:
        centre = (np.asarray(cam_a.image_size, float) - 1) / 2
        region_mask = covered & (np.hypot(*(qf - centre).T) < focus_radius_px)
        desc = f"the pixels within {focus_radius_px:g} px of the image centre"
    elif focus_deg is not None:
        region_mask, desc = covered & (theta <= focus_deg), f"θ ≤ {focus_deg:g}° of A's axis"
    elif region == "image":
        region_mask, desc = covered, "every pixel both cameras cover"
    elif region == "data":
        lim, who = _data_theta_deg(cam_a), "A"
        if lim is None:
            lim, who = _data_theta_deg(cam_b), "B"
        if lim is None:
            region_mask, desc = covered, "every pixel both cameras cover (neither names its calibration data)"
        else:
            region_mask, desc = covered & (theta <= lim), f"θ ≤ {lim:.2f}°, the field {who}'s calibration data reach"
    else:
        raise InputError(f"--region {region!r}: expected data or image")
    if region_mask.sum() < 3:
        raise InputError(f"the fit region ({desc}) holds {int(region_mask.sum())} grid pixels: fewer than 3")
    R = fit_rotation(cam_b, v[region_mask], qf[region_mask])
    vb = v @ R.T
    d = np.hypot(*(cam_b.project(vb) - qf).T)
    d[~covered] = np.nan
    sig = None
    if with_sigma and _has_covariance(cam_a) and _has_covariance(cam_b):
        sig = np.full(len(qf), np.nan)
        sig[covered] = predicted_sigma(cam_a, cam_b, v[covered], vb[covered], region_mask[covered])
    dr = d[region_mask]
    out = {"q": q, "theta_deg": theta.reshape(shape), "diff_px": d.reshape(shape),
           "sigma_px": None if sig is None else sig.reshape(shape), "in_region": region_mask.reshape(shape),
           "region": desc, "R": R, "rotation_deg": float(np.degrees(np.linalg.norm(geometry.rotation_vector(R)))),
           "median_px": float(np.median(dr)), "p95_px": float(np.percentile(dr, 95)), "max_px": float(dr.max()),
           "ratio": None, "consistent": None, "beyond_data": None,
           "undetermined": {w: sorted({n for f in (c.calibration.undetermined or []) for n in f["parameters"]})
                            for w, c in (("A", cam_a), ("B", cam_b)) if c.calibration is not None
                            and c.calibration.undetermined}}
    lim = _data_theta_deg(cam_a) or _data_theta_deg(cam_b)
    if lim is not None:                                # how much of the region the calibration data never saw
        out["beyond_data"] = (float(np.mean(theta[region_mask] > lim)), lim)
    if sig is not None:
        s = sig[region_mask]
        ok = np.isfinite(s)
        out["ratio"] = float(np.sqrt(np.mean(dr[ok] ** 2)) / np.sqrt(np.mean(s[ok] ** 2)))
        out["consistent"] = bool(out["ratio"] <= CONSISTENT_RATIO)
    return out


def _has_covariance(cam) -> bool:
    return cam.calibration is not None and cam.observations is not None and cam.params is not None


def _intrinsics_covariance(cam):
    """(free parameter indices, their covariance σ̂² S⁻¹) of a kbref calibration (``uncertainty``)."""
    from .prediction import problem_from
    from .uncertainty import covariance, result_prior
    cal = cam.calibration
    c = covariance(cal.spec, cal.vector, cal.pose_pairs, problem_from(cam.observations, cal.centroid_correction),
                   cal.theta_max or np.pi, prior=result_prior(cal))
    return c["free"], c["intrinsics"]


def predicted_sigma(cam_a, cam_b, v, vb, in_region) -> np.ndarray:
    """σ_d (N,) px of the fitted difference at the rays v (A's) and vb = R̂ v (B's), first order
    (module docstring): δd = G_B δp_B − G_A δp_A (G the pixels' gradients over each calibration's
    free intrinsics, the directions fixed in its camera frame), the fitted rotation's share removed
    as the fit removes it — L G = G − G_w (Σ_region G_wᵀ G_w)⁻¹ Σ_region G_wᵀ G with G_w = ∂m_B/∂w,
    the pixels' change under a small rotation — and σ_d² = tr(L G_A C_A (L G_A)ᵀ) + tr(L G_B C_B (L G_B)ᵀ),
    the two calibrations independent. NOT IN PAPER."""
    from . import compute
    _, dXb, _ = compute.model_project(cam_b.calibration.spec, vb, cam_b.calibration.vector, jacobians=True)
    Gw = dXb @ -geometry.skew(vb)                                     # ∂m_B(R(w) vb)/∂w at w = 0 (N, 2, 3)
    Gr = Gw[in_region].reshape(-1, 3)
    var = np.zeros(len(v))
    for cam, X in ((cam_a, v), (cam_b, vb)):
        free, C = _intrinsics_covariance(cam)
        _, _, dp = compute.model_project(cam.calibration.spec, X, cam.calibration.vector, jacobians=True)
        G = dp[..., free]                                              # (N, 2, n_free)
        M = np.linalg.lstsq(Gr, G[in_region].reshape(-1, len(free)), rcond=None)[0]   # (3, n_free)
        LG = G - Gw @ M
        var += np.einsum("nik,kl,nil->n", LG, C, LG)
    return np.sqrt(np.maximum(var, 0.0))


def _data_theta_deg(cam):
    """The largest incidence angle of a kbref calibration's own data (``result.data_theta_max``), or None."""
    if cam.calibration is None or cam.observations is None:
        return None
    from .result import data_theta_max
    return float(np.degrees(data_theta_max(cam.calibration, cam.observations)))


def summary(res: dict, a_label: str, b_label: str) -> str:
    """The one line ``kbref diff`` prints."""
    line = (f"{b_label} against {a_label}: over {res['region']}: median {res['median_px']:.3g} px, "
            f"95th percentile {res['p95_px']:.3g} px, max {res['max_px']:.3g} px; fitted rotation "
            f"{res['rotation_deg']:.4g}°")
    if res["beyond_data"] is not None and res["beyond_data"][0] > 0:
        line += (f"; {100 * res['beyond_data'][0]:.0f} % of the region lies beyond θ = {res['beyond_data'][1]:.1f}°, "
                 "where the calibration data end: the models extrapolate there")
    for who, names in res["undetermined"].items():
        line += f"; {who}'s data leave {', '.join(names)} undetermined (its σ there is a linearisation, loose)"
    if res["ratio"] is None:
        return line + "; no verdict (a covariance is known for neither or one camera only: σ needs both)"
    verdict = ("consistent with noise" if res["consistent"] else
               "NOT consistent with noise: a difference beyond what the calibrations' noise makes (model error?)")
    return line + f"; {verdict} (RMS difference / RMS predicted σ = {res['ratio']:.3g}, threshold {CONSISTENT_RATIO:g})"


def splits(view_ids, split: str):
    """The disjoint halves of a view list for ``crossvalidate``: [(name, ids_a, ids_b)]. "odd-even":
    views 0, 2, 4, … against 1, 3, 5, …; "halves": the first half against the second (views taken
    in order often sweep the field, so the halves see different parts of it); an integer K: K
    random halvings, seeded 0 … K − 1 (the same on every run)."""
    ids = list(view_ids)
    if split == "odd-even":
        return [("odd-even", ids[0::2], ids[1::2])]
    if split == "halves":
        h = (len(ids) + 1) // 2
        return [("halves", ids[:h], ids[h:])]
    if split.isdigit() and int(split) >= 1:
        out = []
        for k in range(int(split)):
            perm = np.random.default_rng(k).permutation(len(ids))
            h = (len(ids) + 1) // 2
            out.append((f"random halving {k}", [ids[i] for i in sorted(perm[:h])], [ids[i] for i in sorted(perm[h:])]))
        return out
    raise InputError(f"--split {split!r}: expected halves, odd-even or a whole number K ≥ 1")


def crossvalidate(obs, model: str, split: str = "odd-even", centroid: bool | None = None, columns: int = GRID_COLUMNS):
    """Calibrate ``model`` on each half of every split (``splits``) and difference the two
    (``difference``, region "data"): [{"split", "labels", "diff", "calibrations"}]. ``centroid``: as
    ``calibration.calibrate`` takes it (None: on for circles). NOT IN PAPER
    (mrcal's cross-validation: sampling error shows as a difference within σ, model error beyond it)."""
    from . import calibration
    from .cameras import from_calibration
    out = []
    for name, ia, ib in splits([v.id for v in obs.views], split):
        if min(len(ia), len(ib)) < 2:
            raise InputError(f"{obs.name}: {len(obs.views)} views: each half of a split needs at least 2 views")
        cams, labels, cals = [], [], []
        for ids in (ia, ib):
            sub = obs.subset(ids)
            cal = calibration.calibrate(sub, model, centroid_correction=centroid)
            label = f"views {', '.join(ids[:3])}{', …' if len(ids) > 3 else ''} ({len(ids)} views)"
            cams.append(from_calibration(label, cal, sub))
            labels.append(label)
            cals.append(cal)
        out.append({"split": name, "labels": labels, "diff": difference(cams[0], cams[1], "data", columns=columns),
                    "calibrations": cals})
    return out


def crossvalidate_verdict(model: str, results) -> str:
    """One line: is the model's difference between halves what noise makes (``CONSISTENT_RATIO``)?"""
    ratios = [r["diff"]["ratio"] for r in results]
    worst = max(ratios)
    if worst <= CONSISTENT_RATIO:
        return (f"kbref crossvalidate: {model}: the halves agree within their noise (RMS difference / RMS σ "
                f"{', '.join(f'{x:.3g}' for x in ratios)} ≤ {CONSISTENT_RATIO:g}): no sign of model error")
    return (f"kbref crossvalidate: {model}: MODEL ERROR: the halves disagree beyond their predicted σ (RMS difference / "
            f"RMS σ {', '.join(f'{x:.3g}' for x in ratios)}, threshold {CONSISTENT_RATIO:g}); the σ are noise only — a "
            "richer model, or more views where the halves differ, may be needed")


def plot_difference(res: dict, path, title: str) -> None:
    """A heat map of the difference over the image with contours (as mrcal-show-projection-diff draws
    it), the fit region's edge dashed; written atomically."""
    import io as _io
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from .io import write_output
    q, d = res["q"], res["diff_px"]
    fig, ax = plt.subplots(figsize=(7.2, 5.0))
    top = float(np.nanpercentile(d, 99)) if np.isfinite(d).any() else 1.0
    im = ax.pcolormesh(q[..., 0], q[..., 1], d, shading="nearest", cmap="viridis", vmin=0, vmax=max(top, 1e-12))
    fin = np.isfinite(d)
    if fin.sum() > 4 and np.nanmax(d) > np.nanmin(d):
        cs = ax.contour(q[..., 0], q[..., 1], np.where(fin, d, np.nan), levels=6, colors="w", linewidths=0.6)
        ax.clabel(cs, fontsize=7, fmt="%.3g")
    ax.contour(q[..., 0], q[..., 1], res["in_region"].astype(float), levels=[0.5], colors="r", linestyles="--",
               linewidths=1.0)
    ax.set_xlim(q[..., 0].min(), q[..., 0].max())
    ax.set_ylim(q[..., 1].max(), q[..., 1].min())
    ax.set_aspect("equal")
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    fig.colorbar(im, ax=ax, label="projection difference (px)")
    ax.set_title(title if len(title) < 70 else title[:67] + "…", fontsize=9)
    fig.text(0.01, 0.01, f"fit region (red dashes): {res['region']}; median {res['median_px']:.3g} px"
             + (f"; RMS diff / RMS σ = {res['ratio']:.3g}" if res["ratio"] is not None else ""), fontsize=7)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    buf = _io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    write_output(path, buf.getvalue())
