"""Robustness of the calibrations: hard initialisations and gross outliers, kbref against the peers.

NOT IN PAPER. Two tables, written by ``make tables`` (part ``robustness``):

``results/init_robustness.csv`` — each tool calibrates the same data from a perturbed start:
the nominal focal length × 0.7 and × 1.3, the principal point guess moved by (±50, ±50) px,
the nominal θmax ± 20° (kbref only: no peer takes it), and 3-view subsets. Data: a synthetic
fisheye (the conformance lens ``fisheye180`` p9, 8 views, 0.1 px noise, truth known) and the
real JY left camera (``fixtures/observations/opencv-jy-left.json``). A run succeeds when it
converges to the tool's own minimum from the unperturbed start on the same data (RMS within
1 % + 1e-4 px). Each run is repeated on the data with every image point moved by at most
``JITTER_PX`` = 1e-10 px; a verdict that differs between the two is reported as flipping (the
peers' are chaotic on the hard starts: 2e-13 px of the synthetic data flips them). What each tool
is given:

- kbref p9: the perturbed nominal lens (Step 1 input; a principal point guess enters as the
  ``image_circle`` centre) — Steps 1–4 as always.
- OpenCV ``cv2.fisheye.calibrate`` with and without ``CALIB_RECOMPUTE_EXTRINSIC``: the perturbed
  K as ``CALIB_USE_INTRINSIC_GUESS`` (D = 0); its own extrinsic initialisation.
- mrcal ``LENSMODEL_OPENCV8``: the perturbed intrinsics (distortion 0) and the poses of kbref's
  Steps 2–3 under the same perturbed nominal (mrcal has no initialisation for point data).

``results/outliers.csv`` — 3 % of the synthetic fisheye's points moved by 5–30 px in random
directions: each tool plain, and with outlier handling where it has one (kbref
``calibrate_robust``, mrcal's ``do_apply_outlier_rejection`` on board observations, the form
its rejection works on; OpenCV has none). Reported: RMS
over the clean points, the largest error of the fitted camera over the image against the
truth, and how many of the injected points were rejected.
"""
from __future__ import annotations

import copy
import dataclasses
import math
from pathlib import Path

import numpy as np

from kbref import compute
from kbref import calibration, forward, geometry, initialization, radial, vectors
from kbref.conversions import p9_to_opencv_fisheye
from kbref.io import atomic_write_text
from kbref.observations import Nominal, Observations, View
from kbref.synthetic import synthetic_observations

from ..common.experiments import field_error, load_fixture
from ..peers.mrcal_models import splined_seed

LENS = ("fisheye180", "p9")
OUTLIER_FRACTION = 0.03


GRID, SPACING = (10, 8), 0.04


def synthetic_fisheye(seed=5, noise=0.1):
    p, tm = vectors.lens_params(*LENS)
    W, H = int(round(2 * p.u0 + 1)), int(round(2 * p.v0 + 1))
    nom = Nominal("equidistance", float(p.mu * p.k[0]), float(np.degrees(tm)))
    obs = synthetic_observations(lambda X: compute.project(X, p), tm * 0.95, (W, H), nom, n_views=8,
                                 grid=GRID, spacing=SPACING, distance=0.4, seed=seed, noise_px=noise,
                                 name="synthetic-fisheye180")
    return obs, p, tm


def jy_left():
    return load_fixture("opencv-jy-left")


def perturbations(obs):
    """(label, nominal, principal-point guess or None, view subset or None)."""
    nom = obs.nominal
    c = forward.image_centre(obs.image_size)
    n = len(obs.views)
    rng = np.random.default_rng(7)
    out = [("baseline", nom, None, None),
           ("f x 0.7", Nominal(nom.projection, nom.focal_length_px * 0.7, nom.theta_max_deg), None, None),
           ("f x 1.3", Nominal(nom.projection, nom.focal_length_px * 1.3, nom.theta_max_deg), None, None),
           ("pp +50,+50", nom, (c[0] + 50, c[1] + 50), None),
           ("pp -50,-50", nom, (c[0] - 50, c[1] - 50), None),
           ("theta_max -20", Nominal(nom.projection, nom.focal_length_px, nom.theta_max_deg - 20), None, None),
           ("theta_max +20", Nominal(nom.projection, nom.focal_length_px, nom.theta_max_deg + 20), None, None)]
    for k in range(2):
        out.append((f"3 views ({'ABCD'[k]})", nom, None, sorted(rng.choice(n, 3, replace=False).tolist())))
    return out


def _with_nominal(obs, nominal, pp, subset):
    o = copy.copy(obs)
    nom = nominal
    if pp is not None:
        # Step 1's principal point comes from the image circle: give it with the nominal size
        from kbref import fits
        tm = math.radians(nom.theta_max_deg)
        k = fits.initial_k(nom.projection, 1.0, tm)
        rmax = radial.r_of_theta(tm, np.array([k[0], k[1], 0, 0, 0])) * nom.focal_length_px
        nom = Nominal(nom.projection, nom.focal_length_px, nom.theta_max_deg,
                      {"u0": pp[0], "v0": pp[1], "a": rmax, "b": rmax})
    o.nominal = nom
    if subset is not None:
        o = o.subset([obs.views[j].id for j in subset])
        o.nominal = nom
    return o


def _kbref(o):
    c = calibration.calibrate(o, "p9", centroid_correction=False)
    return c.rms_px, c.converged


def _cv(o, pp, recompute):
    from ..peers.opencv_fisheye import OpenCVFisheyePython as CV
    f = o.nominal.focal_length_px
    c = pp or forward.image_centre(o.image_size)
    K0 = [[f, 0, c[0]], [0, f, c[1]], [0, 0, 1]]
    r = CV.calibrate(o, recompute_extrinsic=recompute, K0=K0)
    return r.rms_px, bool(np.isfinite(r.rms_px))


def _mrcal(o, pp):
    from ..peers.mrcal_models import Mrcal
    f = o.nominal.focal_length_px
    c = pp or forward.image_centre(o.image_size)
    p0, tmax = initialization.initial_internal(o)
    poses = initialization.initial_poses(o.views, p0, tmax)
    intr = np.zeros(12)
    intr[:4] = [f, f, c[0], c[1]]
    r = Mrcal.calibrate(o, "LENSMODEL_OPENCV8", intr, poses)
    return r.rms_px, bool(np.isfinite(r.rms_px))


TOOLS = (("kbref p9", lambda o, pp: _kbref(o)),
         ("OpenCV fisheye + RECOMPUTE_EXTRINSIC", lambda o, pp: _cv(o, pp, True)),
         ("OpenCV fisheye (no RECOMPUTE_EXTRINSIC)", lambda o, pp: _cv(o, pp, False)),
         ("mrcal OPENCV8", lambda o, pp: _mrcal(o, pp)))


#: Every verdict is taken twice: on the data, and on the data with every image point moved by at
#: most JITTER_PX (uniform, seeded). A verdict that differs between the two is chaotic, not a
#: property of the start: OpenCV's fisheye calibrate and mrcal's OPENCV8 flip on changes of 2e-13 px
#: of the synthetic fixture (the rounding difference of kbref's two engines).
JITTER_PX = 1e-10


def jittered(obs, seed: int = 19):
    """obs with its image points moved by at most JITTER_PX. NOT IN PAPER."""
    rng = np.random.default_rng(seed)
    o = copy.copy(obs)
    o.views = [dataclasses.replace(v, image_points=v.image_points + rng.uniform(-JITTER_PX, JITTER_PX, v.image_points.shape))
               for v in obs.views]
    return o


def _attempt(fn, o, pp, ref):
    """(rms, success, error text) of one tool from one start; success: its own minimum within 1 %."""
    try:
        rms, ok = fn(o, pp)
        err = ""
    except Exception as e:              # noqa: BLE001 - peers' exceptions are data here
        rms, ok, err = float("nan"), False, f"{type(e).__name__}: {str(e).strip().splitlines()[-1][:100]}"
    return rms, bool(ok and np.isfinite(ref) and rms <= ref * 1.01 + 1e-4), err


#: A tool whose own nominal-start RMS is this many times the best tool's on the same fixture has no sensible
#: minimum to return to: its "ok" says so (OpenCV's fisheye baseline at 32.8 px on a set others fit to 0.3 px).
BASELINE_ABSURD_FACTOR = 10


def init_rows(log=print):
    """Rows (fixture, perturbation, tool, rms, reference rms, success, error, success on the
    jittered data)."""
    rows = []
    for name, obs in (("synthetic-fisheye180", synthetic_fisheye()[0]), ("opencv-jy-left", jy_left())):
        base = {}
        obs_j = jittered(obs)
        for label, nom, pp, subset in perturbations(obs):
            o, o_j = _with_nominal(obs, nom, pp, subset), _with_nominal(obs_j, nom, pp, subset)
            for tool, fn in TOOLS:
                if label.startswith("theta_max") and not tool.startswith("kbref"):
                    continue                         # θmax is an input of kbref's Step 1 only
                key = (tool, tuple(subset) if subset else None)
                if key not in base:                  # the tool's own minimum on these views
                    try:
                        base[key] = fn(_with_nominal(obs, obs.nominal, None, subset), None)[0]
                    except Exception:                # noqa: BLE001 - a failed reference is a row too
                        base[key] = float("nan")
                ref = base[key]
                rms, success, err = _attempt(fn, o, pp, ref)
                rows.append((name, label, tool, rms, ref, success, err, _attempt(fn, o_j, pp, ref)[1]))
            log(f"    init robustness {name:22s} {label:14s}: "
                + ", ".join(f"{r[2].split(' (')[0].split(' +')[0]} {'ok' if r[5] else 'FAIL'}{'' if r[5] == r[7] else ' (flips)'}"
                            for r in rows if r[0] == name and r[1] == label))
    return rows


def _field_error(project_est, p_true, tm, image_size, n=31):
    """Largest error of a fitted camera against the truth within the data's θ range."""
    return field_error(project_est, p_true, tm, image_size, n)


def inject_outliers(obs, fraction: float, seed: int = 3):
    """(Observations with ``fraction`` of the points moved 5–30 px in random directions, the set
    of (view id, index) moved)."""
    rng = np.random.default_rng(seed)
    bad, views = set(), []
    for v in obs.views:
        m = v.image_points.copy()
        k = rng.random(len(m)) < fraction
        ang = rng.uniform(0, 2 * np.pi, k.sum())
        m[k] += rng.uniform(5, 30, k.sum())[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])
        bad |= {(v.id, int(i)) for i in np.flatnonzero(k)}
        views.append(View(v.id, v.object_points, m))
    return Observations(obs.name + "+outliers", obs.image_size, obs.target_type, None, obs.nominal, views), bad


def outlier_rows(log=print):
    from ..peers.mrcal_models import calibrate_board
    from ..peers.opencv_fisheye import OpenCVFisheyePython as CV
    import mrcal
    obs, p, tm = synthetic_fisheye(seed=11)
    dirty, bad = inject_outliers(obs, OUTLIER_FRACTION, seed=3)
    clean_mask = [np.array([(v.id, i) not in bad for i in range(len(v.image_points))]) for v in obs.views]
    n_bad = len(bad)
    # the field the data cover: the largest θ of any observed point (truth's back-projection)
    th_all = np.concatenate([compute.backproject(v.image_points, p, tm, exact=True)[0] for v in obs.views])
    tm = float(th_all.max())

    def clean_rms(pred_per_view):
        d2 = [np.sum((pv - v.image_points) ** 2, axis=1)[k] for pv, v, k in zip(pred_per_view, dirty.views, clean_mask)]
        return float(np.sqrt(np.mean(np.concatenate(d2))))
    rows = []

    def kb_row(label, cal):
        q = cal.camera
        by = cal.poses_by_id()
        pred = [compute.project(v.object_points @ geometry.rotation_matrix(by[v.id][0]).T + by[v.id][1], q)
                for v in dirty.views]
        found = len({(o["view"], o["index"]) for o in cal.outliers} & bad)
        rows.append((label, clean_rms(pred), _field_error(lambda X: compute.project(X, q), p, tm, obs.image_size),
                     len(cal.outliers), found, n_bad))
    kb_row("reference: kbref p9 on the data without outliers",
           calibration.calibrate(obs, "p9", centroid_correction=False))
    dirty_p9 = calibration.calibrate(dirty, "p9", centroid_correction=False)
    kb_row("kbref p9 (all points, the paper's fit)", dirty_p9)
    kb_row("kbref p9 + reject_outliers 5σ", calibration.calibrate_robust(dirty, "p9", 5.0, centroid_correction=False))
    def cv_row(label, K0=None):
        try:
            r = CV.calibrate(dirty, recompute_extrinsic=True, K0=K0)
        except Exception as e:                # noqa: BLE001
            import re
            m = re.search(r"\(-\d+:[^)]*\)[^\n]*", str(e))
            msg = (m.group(0) if m else str(e).strip().splitlines()[-1])[:90]
            rows.append((f"{label}: {type(e).__name__} {msg}", float("nan"), float("nan"), 0, 0, n_bad))
            return
        q = r.params
        pred = [compute.project(v.object_points @ geometry.rotation_matrix(rv).T + tv, q)
                for v, (rv, tv) in zip(dirty.views, r.poses)]
        rows.append((label, clean_rms(pred), _field_error(lambda X: compute.project(X, q), p, tm, obs.image_size),
                     0, 0, n_bad))
    cv_row("OpenCV fisheye + RECOMPUTE_EXTRINSIC (no outlier option)")
    # as the comparison does when OpenCV's own start fails: seeded with kbref's p9 on the same data
    cv_row("OpenCV fisheye + RECOMPUTE_EXTRINSIC seeded by kbref p9 (CALIB_USE_INTRINSIC_GUESS; no outlier option)",
           K0=p9_to_opencv_fisheye(dirty_p9.camera)[0])
    # mrcal from kbref's p9 seed on the same data (mrcal has no initialisation of its own here),
    # with board observations: its outlier rejection works on those
    for label, data, rej in (("reference: mrcal SPLINED_STEREOGRAPHIC on the data without outliers", obs, False),
                             ("mrcal SPLINED_STEREOGRAPHIC", dirty, False),
                             ("mrcal SPLINED_STEREOGRAPHIC + do_apply_outlier_rejection", dirty, True)):
        seed = calibration.calibrate(data, "p9", centroid_correction=False)
        lens, intr0 = splined_seed(data, seed)
        try:
            r = calibrate_board(data, GRID, SPACING, lens, intr0, seed.pose_pairs, outlier_rejection=rej)
            pred = [mrcal.project(Xc, lens, r.intrinsics) for Xc in r.extra["camera_points"]]
            fe = _field_error(r.project, p, tm, obs.image_size)
            flagged = set(r.extra["rejected"])
            rows.append((label, clean_rms(pred), fe, len(flagged), len(flagged & bad), n_bad))
        except Exception as e:                # noqa: BLE001
            rows.append((f"{label}: {type(e).__name__}", float("nan"), float("nan"), 0, 0, n_bad))
    for r in rows:
        log(f"    outliers: {r[0][:60]:60s} " + ("no calibration" if not np.isfinite(r[1]) else
            f"clean RMS {r[1]:.4f} px, field error {r[2]:.3f} px, rejected {r[3]} ({r[4]} of {r[5]} injected)"))
    return rows


def _csv(header, rows) -> str:
    """CSV text by the csv module: labels such as "pp +50,+50" are quoted, not split into columns."""
    import csv
    import io
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    return buf.getvalue()


def write(results: Path, log=print, quick: bool = False) -> dict:
    results = Path(results)
    irows = init_rows(log)
    atomic_write_text(results / "init_robustness.csv", _csv(
        ("fixture", "perturbation", "tool", "rms_px", "reference_rms_px", "success", "error", "success_jittered"),
        [(a, b, c, f"{d:.6f}", f"{e:.6f}", int(f), g, int(h)) for a, b, c, d, e, f, g, h in irows]))
    orows = outlier_rows(log)
    atomic_write_text(results / "outliers.csv", _csv(
        ("tool", "clean_rms_px", "field_error_max_px", "rejected", "injected_found", "injected"),
        [(a, f"{b:.6f}", f"{c:.6f}", d, e, f) for a, b, c, d, e, f in orows]))
    atomic_write_text(results / "robustness.md", markdown(irows, orows))
    rate = {t: np.mean([r[5] for r in irows if r[2] == t and r[1] != "baseline"]) for t, _ in TOOLS}
    return {"success_rate": rate}


def markdown(irows, orows) -> str:
    tools = [t for t, _ in TOOLS]
    out = ["Each tool from a perturbed start; **ok** = it reached its own minimum from the nominal start on the "
           "same views (RMS within 1 %), else its RMS (px) or the error. `results/init_robustness.csv`. Each "
           f"verdict is taken twice, on the data and on the data with every image point moved by at most "
           f"{JITTER_PX:g} px; **(flips)** marks a verdict that differs between the two: chaos, not the start.", "",
           "| fixture | perturbation | " + " | ".join(tools) + " |", "|---|---|" + "---|" * len(tools)]
    keys = list(dict.fromkeys((r[0], r[1]) for r in irows))

    def best_ref(fx):
        """The lowest nominal-start RMS of any tool on this fixture (px)."""
        return min((r[4] for r in irows if r[0] == fx and np.isfinite(r[4])), default=np.inf)
    for fx, lab in keys:
        cells = []
        for t in tools:
            r = [x for x in irows if x[0] == fx and x[1] == lab and x[2] == t]
            if not r:
                cells.append("—")
            else:
                cell = "ok" if r[0][5] else (r[0][6].split(":")[0] if r[0][6] else f"{r[0][3]:.3g} px")
                if r[0][5] and np.isfinite(r[0][4]) and r[0][4] > BASELINE_ABSURD_FACTOR * best_ref(fx):
                    cell = f"ok, its own minimum being {r[0][4]:.3g} px"      # "ok" is relative to an absurd baseline
                cells.append(cell + ("" if r[0][5] == r[0][7] else " (flips)"))
        out.append(f"| {fx} | {lab} | " + " | ".join(cells) + " |")
    pert = [r for r in irows if r[1] != "baseline"]
    out += ["", "Success rate over the perturbed starts (baselines excluded): " + "; ".join(
        f"{t} {100 * np.mean([r[5] for r in pert if r[2] == t]):.0f} % "
        f"({sum(r[5] for r in pert if r[2] == t)}/{sum(1 for r in pert if r[2] == t)})"
        for t in tools if any(r[2] == t for r in pert)),
        "", "Verdicts that flip when the image points move by at most " f"{JITTER_PX:g} px (all rows): " + "; ".join(
        f"{t} {sum(r[5] != r[7] for r in irows if r[2] == t)}/{sum(1 for r in irows if r[2] == t)}" for t in tools), "",
        f"Outliers: {100 * OUTLIER_FRACTION:.0f} % of the synthetic fisheye's points moved by 5–30 px "
        "(`results/outliers.csv`):", "",
        "Compare each tool with its own reference row (the same tool on the data without outliers): mrcal's "
        "splined model is free wherever no point falls, so its largest error over the data's θ range is large "
        "even without outliers.", "",
        "| tool | RMS over the clean points | largest error vs truth (within the data's θ range) | rejected (injected found / injected) |",
        "|---|---|---|---|"]
    for a, b, c, d, e, f in orows:
        out.append(f"| {a} | — (no calibration) | — | — |" if not np.isfinite(b) else
                   f"| {a} | {b:.4f} px | {c:.3f} px | {d} ({e}/{f}) |")
    return "\n".join(out) + "\n"
