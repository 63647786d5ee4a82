"""Every model, ours and the peers', on one camera's observations; and on every real camera.

NOT IN PAPER. Rows: kbref δ8/p6/p9/p23, OpenCV fisheye (KB4, Python wheel), OpenCV's standard
model (k1, k2, p1, p2 — the function of δ8), mrcal OPENCV4, OPENCV8 and (for wide lenses)
SPLINED_STEREOGRAPHIC. Each row: RMS residual (recomputed per point from the returned
parameters, ``peers.base.rms_per_point``), RMS on held-out views (intrinsics fixed, only each
held-out view's pose fitted: ``common.experiments.heldout_rms``), parameter count, wall time,
and a status (ok / failed: reason). A peer that is missing or fails gives an error row; one
row's failure never removes another's numbers.

How each peer is seeded (the same start for everyone where a peer needs one): OpenCV fisheye
from its own initialisation with ``CALIB_RECOMPUTE_EXTRINSIC``; OpenCV standard from its own
(non-planar targets: nominal focal length, image centre); mrcal OPENCV4/OPENCV8 from kbref's δ8
intrinsics and poses; mrcal's splined model from kbref's p9 (``splined_seed``).

``write`` (part ``realdata`` of make tables) writes results/comparison_<fixture>.csv,
results/comparison.md and results/calibrations/<fixture>/<model>_train.json, and returns the
per-camera results that Table 3 (compare/paper/table3.py) tabulates.
"""
from __future__ import annotations

import csv
import io
import json
import time
import traceback
from pathlib import Path

import numpy as np

from kbref import calibration, delta8, forward, models
from kbref.conversions import p9_to_opencv_fisheye
from kbref.io import atomic_write_json, atomic_write_text
from kbref.observations import Observations
from kbref.result import Calibration

from ..common.experiments import CAMERAS, QUICK_CAMERAS, heldout_rms, load_fixture, split_views
from ..peers.mrcal_models import splined_seed

#: Every real camera of the comparison: (label, fixture, wide lens).
#: A peer that "succeeds" this far above the best row (and above 5 px) has diverged.
DIVERGED_FACTOR, DIVERGED_MIN_PX = 100, 5.0


def _row(name, n_params, fn):
    t0 = time.perf_counter()
    try:
        out = fn()
        out.update({"model": name, "n_params": n_params,
                    "wall_s": out.pop("calib_wall_s", time.perf_counter() - t0),
                    "status": "ok" if out.get("status", "ok") == "ok" else out["status"]})
        return out
    except Exception as e:  # noqa: BLE001 - every failure becomes a visible error row
        text = str(e).strip().splitlines()
        last = text[-1] if text else ""
        msg = " ".join(f"{type(e).__name__}: {last}".split())             # whole: comparison.md notes a long one
        return {"model": name, "n_params": n_params, "rms_px": float("nan"), "heldout_rms_px": float("nan"),
                "wall_s": time.perf_counter() - t0, "status": f"failed: {msg}",
                "trace": traceback.format_exc(limit=2)}


def opencv_fisheye_culprits(train: Observations) -> list[str]:
    """The views whose removal alone lets ``cv2.fisheye.calibrate`` (CALIB_RECOMPUTE_EXTRINSIC, its own
    start) run on ``train`` where it fails on all of them: leave one out, one run per view. NOT IN
    PAPER (a diagnosis of a peer: OpenCV 4.10 asserts in InitExtrinsics and says on no view)."""
    from ..peers.opencv_fisheye import OpenCVFisheyePython
    ids = [v.id for v in train.views]
    found = []
    for v in ids:
        try:
            OpenCVFisheyePython.calibrate(train.subset([w for w in ids if w != v]), recompute_extrinsic=True,
                                          max_iter=200, eps=1e-14)
            found.append(v)
        except Exception:  # noqa: BLE001 - OpenCV's cv2.error or a conversion refusal: still failing
            pass
    return found


def compare_camera(obs: Observations, held_out_ids=None, wide: bool = False, log=print,
                   kbref_results: dict | None = None, include_splined: bool = True,
                   precomputed: dict | None = None):
    """All rows for one camera. ``wide``: also mrcal's splined model, and OpenCV fisheye.
    ``precomputed``: kbref calibrations of exactly these training views, reused (not redone)."""
    from ..peers.mrcal_models import Mrcal
    from ..peers.opencv_fisheye import OpenCVFisheyePython
    from ..peers.opencv_standard import OpenCVStandard
    train, test = split_views(obs, held_out_ids)
    centroid = obs.target_type == "circles"
    rows = []

    def log_row(held=True):
        r = rows[-1]
        log(f"    {r['model']:<28} RMS {r['rms_px']:.4f} px" + (f"  held-out {r['heldout_rms_px']:.4f} px" if held else "")
            + f"  {r['status'][:60]}")

    def kb(model):
        def fn():
            c = (precomputed or {}).get(model) or calibration.calibrate(train, model, centroid_correction=centroid)
            held = heldout_rms(model, c.vector, test, centroid, c.theta_max) if test else float("nan")
            if kbref_results is not None:
                kbref_results[model] = c
            return {"rms_px": c.rms_px, "heldout_rms_px": held, "calib_wall_s": c.wall_s,
                    "status": "ok" if c.converged else f"not converged: {c.termination}",
                    "undetermined": sorted({n for f in c.undetermined for n in f["parameters"]})}
        return fn

    for model, spec in models.REGISTRY.items():
        rows.append(_row(f"kbref {model}", spec.n_params, kb(model)))
        log_row()

    # seeds for the peers: kbref's p9 / δ8 poses and intrinsics (the same start for everyone)
    seed9 = kbref_results.get("p9") if kbref_results else calibration.calibrate(train, "p9", centroid_correction=False)
    seed8 = kbref_results.get("delta8") if kbref_results else None

    def ocv_fisheye(views=None, K0=None):
        def fn():
            r = OpenCVFisheyePython.calibrate(views or train, recompute_extrinsic=True, max_iter=200, eps=1e-14, K0=K0)
            held = heldout_rms("p9", r.params.vector, test, False) if test else float("nan")
            return {"rms_px": r.rms_px, "heldout_rms_px": held}
        return fn

    def ocv_fisheye_rows():
        """OpenCV's own run; when it fails, the views whose removal lets it run (leave one out) and
        the run without the first of them; always a run seeded with kbref's p9 (each row says what it is)."""
        rows.append(_row("OpenCV fisheye (KB4)", 8, ocv_fisheye()))
        log_row(held=False)
        if rows[-1]["status"].startswith("failed"):
            culprits = opencv_fisheye_culprits(train)
            if culprits:
                rows[-1]["status"] += (f" — leaving out any one of these views lets it run: {', '.join(culprits[:6])}"
                                       + (f" and {len(culprits) - 6} more" if len(culprits) > 6 else ""))
                v = culprits[0]
                rows.append(_row(f"OpenCV fisheye (KB4) without view {v}", 8,
                                 ocv_fisheye(train.subset([w.id for w in train.views if w.id != v]))))
                log_row(held=False)
            else:
                rows[-1]["status"] += f" — no single view's removal lets it run (leave one out over {len(train.views)} views)"
        K0, _ = p9_to_opencv_fisheye(seed9.camera)          # the seed's K; D starts from zero
        rows.append(_row("OpenCV fisheye (KB4) seeded by kbref p9 (CALIB_USE_INTRINSIC_GUESS)", 8, ocv_fisheye(K0=K0)))
        log_row(held=False)

    def ocv_standard():
        r = OpenCVStandard.calibrate(train)
        held = heldout_rms("delta8", r.intrinsics, test, False) if test else float("nan")
        return {"rms_px": r.rms_px, "heldout_rms_px": held}

    def mrcal_row(lensmodel, intr0, poses0):
        def fn():
            regularize = "SPLINED" in lensmodel
            r = Mrcal.calibrate(train, lensmodel, intr0, poses0, regularization=regularize)
            held = mrcal_heldout(test, lensmodel, r.intrinsics, seed9) if test else float("nan")
            return {"rms_px": r.rms_px, "heldout_rms_px": held, "intrinsics": r.intrinsics}
        return fn

    def not_run(name, n_params):
        """A peer the lens's width left out: a row that says so (never a missing row)."""
        rows.append({"model": name, "n_params": n_params, "rms_px": float("nan"), "heldout_rms_px": float("nan"),
                     "wall_s": 0.0, "status": "not run: a lens taken as not wide (kbref compare --wide yes runs it)"})

    if wide:
        ocv_fisheye_rows()
    else:
        not_run("OpenCV fisheye (KB4)", 8)
    rows.append(_row("OpenCV standard (k1,k2,p1,p2)", 8, ocv_standard))
    log_row(held=False)
    if seed8:
        v8, p8 = seed8.vector, seed8.pose_pairs
    else:
        v8 = delta8.initial_vector(train.nominal.focal_length_px, forward.image_centre(train.image_size))
        p8 = seed9.pose_pairs
    rows.append(_row("mrcal OPENCV4", 8, mrcal_row("LENSMODEL_OPENCV4", v8, p8)))
    log_row(held=False)
    rows.append(_row("mrcal OPENCV8", 12, mrcal_row("LENSMODEL_OPENCV8", np.concatenate([v8, np.zeros(4)]), p8)))
    log_row(held=False)
    if wide and include_splined:
        lens, intr = splined_seed(train, seed9)
        rows.append(_row(f"mrcal {lens.replace('LENSMODEL_', '')}", len(intr), mrcal_row(lens, intr, seed9.pose_pairs)))
        log_row(held=False)
    elif not wide:
        not_run("mrcal SPLINED_STEREOGRAPHIC", 0)
    # a tool that "succeeds" with an absurd residual has diverged: say so in its row
    best = min((r["rms_px"] for r in rows if r["status"] == "ok" and np.isfinite(r["rms_px"])), default=np.nan)
    for r in rows:
        if (r["status"] == "ok" and np.isfinite(best) and r["rms_px"] > DIVERGED_FACTOR * best
                and r["rms_px"] > DIVERGED_MIN_PX):
            r["status"] = f"diverged: returned without error, RMS {r['rms_px']:.3g} px"
    # ... and one whose held-out RMS is absurd beside the best held-out RMS does not predict: not "ok" either
    held = [r.get("heldout_rms_px") for r in rows if r["status"] == "ok"]
    best_held = min((h for h in held if h is not None and np.isfinite(h)), default=np.nan)
    for r in rows:
        h = r.get("heldout_rms_px")
        if (r["status"] == "ok" and h is not None and np.isfinite(best_held) and np.isfinite(h)
                and h > DIVERGED_FACTOR * best_held and h > DIVERGED_MIN_PX):
            r["status"] = (f"does not predict: held-out RMS {h:.3g} px, {h / best_held:.0f} × the best "
                           f"({best_held:.3g} px)")
    return rows




def mrcal_heldout(test: Observations, lensmodel, intrinsics, seed9: Calibration) -> float:
    """Held-out RMS for a mrcal model: mrcal.optimize with the intrinsics fixed, poses seeded
    by Steps 2–3 with kbref's p9."""
    from kbref import initialization
    from ..peers.mrcal_models import Mrcal
    p = seed9.camera
    tm = seed9.theta_max or np.pi / 2
    poses = initialization.initial_poses(test.views, p, tm)
    return Mrcal.calibrate(test, lensmodel, intrinsics, poses, fix_intrinsics=True).rms_px


def _fmt(x, d=4):
    return "—" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.{d}f}"


COLUMNS = ("camera", "model", "n_params", "rms_px", "heldout_rms_px", "wall_s", "status")


INTRO = ("RMS residual on the calibration views and on held-out views (intrinsics fixed, only each "
         "held-out view's pose fitted: the paper's \"additional image\" protocol), recomputed per point "
         "by kbref from the parameters each tool returned. Held-out views: the observations' own "
         "`held_out_views` (BabelCalib's test split); otherwise every 5th view when there are ≥ 6 views "
         "(none for Heikkilä's sets). Circle targets use the centroid correction in kbref's models only "
         "(the peers have none). Wall time: kbref's calibration as its result reports it; a peer's call "
         "including its held-out fit.")
DIFF_INTRO = ("`kbref diff` on each pair (kbref.diff): each pixel of mrcal's 60-column grid within the data's "
              "field of view is back-projected by kbref p23, rotated by the rotation between the two "
              "calibrations' camera frames fitted over that field (least squares in pixels), and projected by the "
              "other model. The σ beside each line is kbref's predicted projection σ over the same pixels "
              "(noise only, never model error).")


def camera_csv(label: str, rows) -> str:
    """One camera's rows in the columns of results/comparison_<camera>.csv (``COLUMNS``)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for r in rows:
        w.writerow([label, r["model"], r["n_params"], _fmt(r.get("rms_px"), 6), _fmt(r.get("heldout_rms_px"), 6),
                    f"{r['wall_s']:.2f}", r["status"]])
    return buf.getvalue()


def views_line(obs: Observations, train: Observations, table2: bool = False) -> str:
    """Which views the rows below were fitted to and which held out. Table 2 fits every view of its
    cameras, so their RMS there differs when views are held out here (Table 3 fits the same
    training views as here)."""
    held = [v.id for v in obs.views if v.id not in {t.id for t in train.views}]
    n = len(obs.views)
    if not held:
        return f"Fitted to {'the one view' if n == 1 else f'all {n} views'} ({obs.n_points} points); none held out."
    shown = ", ".join(held[:4]) + (f" and {len(held) - 4} more" if len(held) > 4 else "")
    return (f"Fitted to {len(train.views)} of the {n} views ({train.n_points} of {obs.n_points} points); "
            f"held out: {len(held)} ({shown})."
            + (f" Table 2 fits all {n}, so its RMS differs from the column *RMS* here." if table2 else ""))


def camera_markdown(label: str, rows, views: str = "") -> list[str]:
    md = [f"## {label}", "", *([views, ""] if views else []), "| model | params | RMS (px) | held-out RMS (px) | wall time (s) | status | "
          "undetermined (kbref's covariance) |", "|---|---|---|---|---|---|---|"]
    notes = []
    for r in rows:
        und = ", ".join(r.get("undetermined") or []) or ("—" if r["model"].startswith("kbref") else "not computed")
        status = r["status"]
        if len(status) > STATUS_CELL:                  # never cut: the whole message goes to a note under the table
            notes.append(status)
            head = status[:STATUS_CELL].rsplit(" ", 1)[0]
            status = f"{head} … (note {len(notes)})"
        md.append(f"| {r['model']} | {r['n_params']} | {_fmt(r.get('rms_px'))} | {_fmt(r.get('heldout_rms_px'))} | "
                  f"{r['wall_s']:.1f} | {status.replace('|', '/')} | {und} |")
    md += [""] + [f"Note {k}: {n.replace('|', '/')}" + "  " for k, n in enumerate(notes, 1)]
    return md + ["", "*undetermined*: the parameters kbref's result names as not determined by these views "
                 "(correlations of ±0.9995, an affine σ above 1 % of the focal length, a p23 principal point "
                 "moved over 3σ from its p9 stage's; `kbref.result.undetermined`, NOT IN PAPER).", ""]


#: A status longer than this many characters is shown in full in a note under the table.
STATUS_CELL = 90


def run_camera(obs: Observations, wide: bool, log=print, precomputed=None):
    """The comparison of one camera as ``make tables`` and ``kbref compare`` run it: (training
    views, kbref results, rows)."""
    held = obs.held_out or None
    res = {}
    train, _ = split_views(obs, held)
    rows = compare_camera(obs, held_out_ids=held, wide=wide, log=log, kbref_results=res, include_splined=wide,
                          precomputed=precomputed)
    return train, res, rows


def write(results: Path, log=print, quick=False) -> dict:
    """Every camera of ``CAMERAS``: {label: (training Observations, kbref results, rows)}."""
    out, fixtures_obs, wide_of = {}, {}, {}
    cams = CAMERAS if not quick else [c for c in CAMERAS if c[1] in QUICK_CAMERAS]
    for label, fixture, wide in cams:
        obs = load_fixture(fixture)
        log(f"  {label}: {len(obs.views)} views, {obs.n_points} points")
        pre = {}
        if split_views(obs, obs.held_out or None)[1] is None:     # the same views as Table 2's: reuse them
            for model in models.names():
                f = results / "calibrations" / fixture / f"{model}.json"
                if f.exists():
                    pre[model] = Calibration.from_json(json.loads(f.read_text()))
        train, res, rows = run_camera(obs, wide, log, pre)
        for model, c in res.items():
            d = c.to_json()
            d["observations"] = f"fixtures/observations/{fixture}.json"
            atomic_write_json(results / "calibrations" / fixture / f"{model}_train.json", d)
        out[label] = (train, res, rows)
        fixtures_obs[label], wide_of[label] = obs, wide            # the conventional cameras are Table 2's
        atomic_write_text(results / f"comparison_{fixture}.csv", camera_csv(label, rows))
    md = ["# Every model on every camera", "", INTRO, ""]
    for label, (train, _, rows) in out.items():
        md += camera_markdown(label, rows, views_line(fixtures_obs[label], train, table2=not wide_of[label]))
    diff = p23_against_mrcal(out)
    if diff:
        md += ["## kbref p23 against kbref p9 and mrcal's best model, across the image", "", DIFF_INTRO, ""] + diff
    atomic_write_text(results / "comparison.md", "\n".join(md) + "\n")
    return out


def write_user_camera(obs: Observations, out_dir: Path, label: str, wide: bool, log=print) -> list:
    """``kbref compare``: the same comparison as make tables on the user's observations, into
    ``out_dir``: comparison.csv (the columns of results/comparison_<camera>.csv), comparison.md,
    per_view.csv (every kbref model's RMS per view, held-out views marked), calibrations/<model>.json
    (kbref's results on the training views), figures/residuals_<model>.png. Returns the rows."""
    from kbref.evaluation import evaluate
    from kbref.evaluation import fitted_views
    from ..common.plotting import residual_figure
    train, res, rows = run_camera(obs, wide, log)
    write_output = atomic_write_text
    write_output(out_dir / "comparison.csv", camera_csv(label, rows))
    per_view = ["model,view,held_out,n_points,rms_px"]
    for model, c in res.items():
        d = c.to_json()
        d["observations"] = obs.name
        atomic_write_json(out_dir / "calibrations" / f"{model}.json", d)
        ev = evaluate(c, obs)
        per_view += [f"{model},{v['id']},{int(v['held_out'])},{v['n_points']},{v['rms_px']:.6f}" for v in ev["per_view"]]
        residual_figure(fitted_views(c, train), c, out_dir / "figures" / f"residuals_{model}.png", f"kbref {model}")
    write_output(out_dir / "per_view.csv", "\n".join(per_view) + "\n")
    md = [f"# kbref compare: {label}", "", INTRO, ""] + camera_markdown(label, rows, views_line(obs, train))
    diff = p23_against_mrcal({label: (train, res, rows)})
    if diff:
        md += ["## kbref p23 against kbref p9 and mrcal's best model, across the image", "", DIFF_INTRO, ""] + diff + [""]
    md += ["Per-view RMS of kbref's models: `per_view.csv`; residual plots: `figures/`; the calibrations: "
           "`calibrations/`."]
    write_output(out_dir / "comparison.md", "\n".join(md) + "\n")
    return rows


def p23_against_mrcal(cameras: dict) -> list[str]:
    """Per camera: kbref p9 against kbref p23, and kbref p23 against mrcal's best model (the lowest
    held-out RMS where every mrcal row has one, else the lowest fit RMS, said in the line), over the
    data's field (``kbref.diff.difference``, region "data", mrcal's 60-column grid), each beside the
    predicted σ of the kbref calibrations (noise only; ``kbref.cameras.Camera.projection_std``)."""
    from kbref import cameras as cams, diff
    lines = []
    for label, (obs, res, rows) in cameras.items():
        if "p23" not in res:
            continue
        c23 = cams.from_calibration("kbref p23", res["p23"], obs)
        pairs = []
        if "p9" in res:
            pairs.append(("kbref p9", cams.from_calibration("kbref p9", res["p9"], obs), "the same views"))
        best = [r for r in rows if r["model"].startswith("mrcal") and r["status"] == "ok" and "intrinsics" in r]
        if best:
            by_held = all(np.isfinite(r.get("heldout_rms_px", np.nan)) for r in best)
            r = min(best, key=lambda r: r["heldout_rms_px"] if by_held else r["rms_px"])
            lens = "LENSMODEL_" + r["model"].replace("mrcal ", "")
            why = "lowest held-out RMS of the mrcal rows" if by_held else "lowest fit RMS of the mrcal rows (no held-out views)"
            pairs.append((r["model"], cams.mrcal_camera(r["model"], lens, r["intrinsics"], obs.image_size), why))
        s23 = None
        for name, cam, why in pairs:
            try:
                d = diff.difference(c23, cam, "data", with_sigma=False)
                rays = c23.unproject(d["q"].reshape(-1, 2)[d["in_region"].ravel()])
                if s23 is None:
                    s23 = float(np.sqrt(np.nanmean(c23.projection_std(rays) ** 2)))
                sig = f"predicted σ (noise only) RMS {s23:.3f} px for kbref p23"
                if cam.calibration is not None:
                    s_other = float(np.sqrt(np.nanmean(cam.projection_std(rays) ** 2)))
                    sig += (f", {s_other:.3f} px for {name}; both fitted to the same views, so noise moves them "
                            "together: a difference above these σ is a difference of the models")
                else:
                    sig += f"; none for {name} (a peer's fit has no kbref covariance)"
                lines.append(f"- {label}: kbref p23 vs {name} ({why}): median {d['median_px']:.3f} px, 95th percentile "
                             f"{d['p95_px']:.3f} px, max {d['max_px']:.3f} px over {d['region']}; {sig}")
            except Exception as e:  # noqa: BLE001 - reported in the table, not hidden
                lines.append(f"- {label}: kbref p23 vs {name}: could not compare ({' '.join(str(e).split())[:160]})")
    return lines
