"""``make bench``: points per second of kbref against OpenCV fisheye and mrcal, one process.

NOT A TEST (timings are noisy on a 2-core machine). Writes results/bench.csv with the
best of ``--repeat`` runs and prints ratios (speed of kbref / speed of the peer, issue #19's aims
beside them) for both of kbref's engines. Each peer runs on the same 10⁶ inputs: kbref p9 / p23
forward, Taylor (Eq. 16) and exact backward; ``cv2.fisheye.projectPoints`` / ``undistortPoints``
(KB4, the p9 lens converted); ``mrcal.project`` / ``mrcal.unproject`` (LENSMODEL_OPENCV4 with
comparable intrinsics). Then whole calibrations of JY left (34 views): kbref p9 and p23 (Steps
1–4) against ``cv2.fisheye.calibrate`` (CALIB_RECOMPUTE_EXTRINSIC, its own start) and mrcal's
splined model (seeded from kbref's p9 as in the comparison tables), each RMS recomputed per point.
"""
from __future__ import annotations

import argparse
import csv
import io
import platform
import time
from pathlib import Path

import numpy as np

from kbref import compute
from kbref import backward, forward, vectors
from kbref.io import atomic_write_text


def _best(fn, repeat):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m kbref.compare.studies.bench")
    ap.add_argument("--n", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default="results/bench.csv")
    a = ap.parse_args(argv)
    import cv2
    import mrcal
    from kbref.conversions import p9_to_opencv_fisheye

    n = a.n
    p9, tm = vectors.lens_params("fisheye180", "p9")
    p23, _ = vectors.lens_params("fisheye180", "p23")
    rng = np.random.default_rng(0)
    th = rng.uniform(0, np.radians(85), n)        # < 90°: every peer can represent these rays
    ph = rng.uniform(-np.pi, np.pi, n)
    X = backward.ray(th, ph)
    m9 = compute.project(X, p9)
    m23 = compute.project(X, p23)
    K, D = p9_to_opencv_fisheye(p9)
    Xcv = np.ascontiguousarray(X.reshape(-1, 1, 3))
    m9cv = np.ascontiguousarray(m9.reshape(-1, 1, 2))
    zero = np.zeros(3)
    lens_cv4 = ("LENSMODEL_OPENCV4", np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2], -0.05, 0.002, 1e-4, -1e-4]))
    Xm = X.copy()
    Xm[:, 2] = np.maximum(Xm[:, 2], 0.1)          # keep OPENCV4 (a pinhole model) in its domain
    mm = mrcal.project(Xm, *lens_cv4)

    rows = []
    def run(op, impl, fn):
        t = _best(fn, a.repeat)
        rows.append({"operation": op, "implementation": impl, "points": n, "seconds": t,
                     "points_per_second": n / t})
        print(f"  {op:<20} {impl:<38} {n / t / 1e6:8.2f} M points/s", flush=True)

    print(f"kbref bench: {n} points, best of {a.repeat}")
    from kbref import engine
    nthreads = engine.threads() if engine.available() else 1
    # (label, engine, threads): the numpy reference, kb.c on one thread — like for like with
    # the peers, which use one — and kb.c as kbref runs it by default (its calls split over the cores)
    engines = [("numpy", "numpy", "1")]
    if engine.available():
        engines.append(("C engine, 1 thread", "c", "1"))
        if nthreads > 1:
            engines.append((f"C engine, {nthreads} threads", "c", str(nthreads)))

    def each_engine(fn):
        for L, e, k in engines:
            engine.set_threads(int(k))
            fn(L, e)
        engine.set_threads(None)

    def fwd(L, e):
        run("forward", f"kbref p9 ({L})", lambda: compute.project(X, p9, engine=e))
        run("forward", f"kbref p23 ({L})", lambda: compute.project(X, p23, engine=e))
    each_engine(fwd)
    run("forward", "cv2.fisheye.projectPoints (KB4)", lambda: cv2.fisheye.projectPoints(Xcv, zero, zero, K, D))
    run("forward", "mrcal.project (OPENCV4)", lambda: mrcal.project(Xm, *lens_cv4))

    def bwd(L, e):
        run("backward", f"kbref p9 ({L})", lambda: compute.backproject(m9, p9, tm, engine=e))
        run("backward", f"kbref p23 Taylor ({L})", lambda: compute.backproject(m23, p23, tm, engine=e))
        run("backward", f"kbref p23 exact ({L})", lambda: compute.backproject(m23, p23, tm, exact=True, engine=e))
    each_engine(bwd)
    run("backward", "cv2.fisheye.undistortPoints (KB4)", lambda: cv2.fisheye.undistortPoints(m9cv, K, D))
    run("backward", "mrcal.unproject (OPENCV4)", lambda: mrcal.unproject(mm, *lens_cv4))

    # whole calibrations on the same real data (JY left, 34 views × 48 corners): wall time from each
    # tool's own start, the RMS recomputed per point (Mrcal, OpenCVFisheyePython) beside it
    from kbref import calibration
    from ..common.experiments import load_fixture
    from ..peers.mrcal_models import Mrcal
    from ..peers.opencv_fisheye import OpenCVFisheyePython
    from ..peers.mrcal_models import splined_seed
    obs = load_fixture("opencv-jy-left")
    seed = calibration.calibrate(obs, "p9", centroid_correction=False)
    lens, intr = splined_seed(obs, seed)

    def run_cal(impl, fn, repeat=max(1, a.repeat - 1)):
        out = {}
        def once():
            out["rms"] = fn().rms_px
        t = _best(once, repeat)
        rows.append({"operation": "calibrate", "implementation": impl, "points": obs.n_points, "seconds": t,
                     "points_per_second": obs.n_points / t, "rms_px": out["rms"]})
        print(f"  {'calibrate':<20} {impl:<38} {t:8.3f} s   RMS {out['rms']:.6f} px", flush=True)
    cal_engines = [(L, e) for L, e, k in engines if k == "1"]        # a calibration's calls are small: one thread
    for L, e in cal_engines:
        with compute.using(e):
            run_cal(f"kbref p9 ({L})", lambda: calibration.calibrate(obs, "p9", centroid_correction=False))
            run_cal(f"kbref p23 ({L})", lambda: calibration.calibrate(obs, "p23", centroid_correction=False))
    run_cal("cv2.fisheye.calibrate (KB4)", lambda: OpenCVFisheyePython.calibrate(obs))
    run_cal(f"mrcal.optimize ({lens.replace('LENSMODEL_', '')[:28]})",
            lambda: Mrcal.calibrate(obs, lens, intr, seed.pose_pairs, regularization=True))

    rate = {(r["operation"], r["implementation"]): r["points_per_second"] for r in rows}
    splined = [k for k in rate if k[1].startswith("mrcal.optimize")][0]
    ratios = []
    for L, e, k in engines:
        Lc = L if k == "1" else next(c for c, _ in cal_engines if c.startswith("C engine"))
        ratios += [
            (f"{L}: p23 forward / mrcal.project", rate["forward", f"kbref p23 ({L})"] / rate["forward", "mrcal.project (OPENCV4)"], ">= 1"),
            (f"{L}: p9 forward / cv2.fisheye.projectPoints", rate["forward", f"kbref p9 ({L})"] / rate["forward", "cv2.fisheye.projectPoints (KB4)"], ">= 2"),
            (f"{L}: p9 backward / cv2.fisheye.undistortPoints", rate["backward", f"kbref p9 ({L})"] / rate["backward", "cv2.fisheye.undistortPoints (KB4)"], ">= 1"),
            (f"{L}: p23 Taylor backward / cv2.fisheye.undistortPoints", rate["backward", f"kbref p23 Taylor ({L})"] / rate["backward", "cv2.fisheye.undistortPoints (KB4)"], ">= 1"),
            (f"{L}: p23 exact backward / mrcal.unproject", rate["backward", f"kbref p23 exact ({L})"] / rate["backward", "mrcal.unproject (OPENCV4)"], ">= 2"),
        ]
        if k == "1":
            ratios += [
                (f"{L}: p9 calibrate / cv2.fisheye.calibrate", rate["calibrate", f"kbref p9 ({Lc})"] / rate["calibrate", "cv2.fisheye.calibrate (KB4)"], ">= 1"),
                (f"{L}: p23 calibrate / mrcal splined", rate["calibrate", f"kbref p23 ({Lc})"] / rate[splined], ">= 1"),
            ]
    print("\nratios (speed of kbref / speed of peer; aim in the last column)")
    for name, r, aim in ratios:
        print(f"  {name:<50} {r:6.2f}   aim {aim}")
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]) + ["rms_px"])
    w.writeheader()
    w.writerows(rows)
    buf.write(f"# machine: {platform.machine()} {platform.processor()} | numpy {np.__version__} | "
              f"opencv {cv2.__version__}\n")
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(a.out, buf.getvalue())
    print(f"\nwrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
