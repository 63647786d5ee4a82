"""Calibrating one's own camera: held-out views, ``kbref evaluate``, the warnings that say what a
result can be trusted for, and Step 1 on 3-D targets from a poor nominal focal length.

Expected values: an independent pose-only fit with scipy's MINPACK (for the held-out RMS), the
truth of noise-free synthetic data (mathematics), and the calibration's own definition of RMS."""
import copy
import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import least_squares

from kbref import compute
from kbref import calibration, evaluation, forward, geometry, params as P, vectors
from kbref.errors import DegenerateError
from kbref.observations import Nominal, Observations, View
from kbref.synthetic import synthetic_observations
from tests.conftest import ROOT

OBS = ROOT / "fixtures" / "observations"


def kbref(*args):
    return subprocess.run([sys.executable, "-m", "kbref", *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT)


@pytest.mark.slow
def test_calibrate_honours_held_out_views_and_reports_their_rms(tmp_path):
    out = tmp_path / "r.json"
    r = kbref("calibrate", OBS / "babelcalib-ov.json", "--model", "p9", "--out", out)
    assert r.returncode == 0, r.stderr
    d = json.loads(out.read_text())
    src = json.loads((OBS / "babelcalib-ov.json").read_text())
    held = set(src["held_out_views"])
    assert d["n_views"] == len(src["views"]) - len(held) == 18          # the 7 test views are not fitted
    assert {p["id"] for p in d["poses"]}.isdisjoint(held) and set(d["held_out_views"]) == held
    # independent reference: each held-out view's pose fitted by MINPACK (numerical Jacobian),
    # intrinsics fixed, from the same start; the RMS over all held-out points
    from kbref import observations
    from kbref.result import Calibration
    cal = Calibration.from_json(d)
    test = observations.load(OBS / "babelcalib-ov.json")
    test = test.subset([v.id for v in test.views if v.id in held])
    seeds = evaluation.seed_poses("p9", cal.vector, test, cal.theta_max)
    d2 = []
    for view, (w, t) in zip(test.views, seeds):
        def resid(x):
            Xc = view.object_points @ geometry.rotation_matrix(x[:3]).T + x[3:]
            return (compute.project(Xc, cal.camera) - view.image_points).ravel()
        sol = least_squares(resid, np.concatenate([w, t]), method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
        d2.append(np.sum(sol.fun.reshape(-1, 2) ** 2, axis=1))
    ref = float(np.sqrt(np.mean(np.concatenate(d2))))
    assert abs(d["heldout_rms_px"] - ref) < 1e-6, (d["heldout_rms_px"], ref)
    # per-view rows for all 25 views; the held-out ones combine to the held-out RMS
    rows = {v["id"]: v for v in d["per_view"]}
    assert len(rows) == 25 and all(rows[h]["held_out"] for h in held)
    hv = [rows[h] for h in held]
    combined = np.sqrt(sum(v["n_points"] * v["rms_px"] ** 2 for v in hv) / sum(v["n_points"] for v in hv))
    assert abs(combined - d["heldout_rms_px"]) < 1e-9


def test_evaluate_reproduces_a_results_own_rms_and_evaluates_other_views(tmp_path):
    # noise-free synthetic data: the fitted views reproduce the result's RMS (same camera, same
    # poses), and views the result never saw fit its camera to ~0 (the camera is the truth)
    p, tm = vectors.lens_params("fisheye180", "p9")
    nom = Nominal("equidistance", float(p.mu * p.k[0]), 90.0)
    obs = synthetic_observations(lambda X: compute.project(X, p), tm * 0.9, (1280, 960), nom, n_views=8, seed=2)
    train = obs.subset([v.id for v in obs.views[:6]])
    f_train, f_all = tmp_path / "train.json", tmp_path / "all.json"
    f_train.write_text(json.dumps(train.to_json()))
    f_all.write_text(json.dumps(obs.to_json()))
    res = tmp_path / "r.json"
    assert kbref("calibrate", f_train, "--model", "p9", "--out", res).returncode == 0
    rep = tmp_path / "e.json"
    r = kbref("evaluate", res, f_all, "--out", rep)
    assert r.returncode == 0, r.stderr
    e = json.loads(rep.read_text())
    assert abs(e["rms_px"] - json.loads(res.read_text())["rms_px"]) < 1e-12
    assert e["heldout_rms_px"] < 1e-8 and sum(v["held_out"] for v in e["per_view"]) == 2


def _fisheye_covering(theta_data_deg, model="p23"):
    p, tm = vectors.lens_params("fisheye190", "p9")
    nom = Nominal("equidistance", float(p.mu * p.k[0]), 95.0)
    obs = synthetic_observations(lambda X: compute.project(X, p), np.radians(theta_data_deg), (1024, 768), nom,
                                 n_views=8, seed=4, noise_px=0.1)
    return obs, calibration.calibrate(obs, model)


@pytest.mark.slow
def test_a_fit_that_covers_less_than_the_lens_says_so_and_held_out_views_still_evaluate():
    # a 190° lens whose views reach ~65°: a warning on coverage (or on r(θ) turning before the
    # nominal θmax), and the held-out evaluation starts inside the fitted θmax (the old start at
    # 1.2 × nominal raised a raw scipy error beyond r's turning point)
    obs, cal = _fisheye_covering(60.0)
    assert any("control points reach" in w or "stops increasing" in w for w in cal.warnings), cal.warnings
    more = synthetic_observations(lambda X: compute.project(X, vectors.lens_params("fisheye190", "p9")[0]),
                                  np.radians(60), (1024, 768), obs.nominal, n_views=3, seed=9, noise_px=0.1)
    held, per, _ = evaluation.heldout_fit(cal, more)
    assert held < 0.2 and len(per) == len(more.views)            # noise σ = 0.1 px per coordinate


def test_a_fit_dominated_by_outliers_says_so():
    from kbref.compare.studies.robustness import inject_outliers
    p, tm = vectors.lens_params("fisheye180", "p9")
    nom = Nominal("equidistance", float(p.mu * p.k[0]), 90.0)
    clean = synthetic_observations(lambda X: compute.project(X, p), tm * 0.9, (1280, 960), nom, n_views=8, seed=5,
                                   noise_px=0.1)
    assert not any("median residual" in w for w in calibration.calibrate(clean, "p9").warnings)
    dirty, _ = inject_outliers(clean, 0.03, seed=3)
    assert any("median residual" in w and "outliers" in w for w in calibration.calibrate(dirty, "p9").warnings)


def test_a_pinhole_model_on_rays_behind_the_camera_names_the_views():
    # a view of a target centred at θ = 90°, half behind the camera plane (seen by the 190° lens):
    # under any pose that fits it, its points have Z < 0, which δ8 (a pinhole) cannot project
    from kbref.synthetic import grid_target, observe
    p, tm = vectors.lens_params("fisheye190", "p9")
    nom = Nominal("equidistance", float(p.mu * p.k[0]), 95.0)
    good = synthetic_observations(lambda X: compute.project(X, p), np.radians(60), (1024, 768), nom, n_views=4, seed=3)
    th, ph = np.radians(90.0), np.radians(30.0)
    centre = 0.5 * np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
    zax = centre / np.linalg.norm(centre)
    xax = np.cross([0.0, 0.0, 1.0], zax)
    xax /= np.linalg.norm(xax)
    R = np.column_stack([xax, np.cross(zax, xax), zax])
    back = observe(lambda X: compute.project(X, p), [(geometry.rotation_vector(R), centre)], grid_target(8, 8, 0.04),
                   (1024, 768), tm)[0]
    back.id = "behind"
    obs = Observations("mixed", (1024, 768), "chessboard", None, nom, good.views + [back])
    # the true pose puts part of that view behind the camera (Z < 0): a pinhole model refuses,
    # naming the view, its count and θ, and the stage (Steps 1–3 keep the target along its
    # observed rays, errata E11, so this is met when a pose comes from elsewhere, e.g. a peer)
    from kbref.result import check_in_front
    Xc = back.object_points @ R.T + centre
    assert np.sum(Xc[:, 2] <= 0) > 0
    poses = [(np.zeros(3), np.array([0, 0, 1.0]))] * len(good.views) + [(geometry.rotation_vector(R), centre)]
    with pytest.raises(DegenerateError, match=r"pinhole model.*the given poses.*'behind' \(\d+ points, θ up to 9\d°\)"):
        check_in_front(obs, "delta8", poses, "the given poses")
    check_in_front(obs, "p9", poses, "the given poses")            # a fisheye model sees behind the camera
    assert calibration.calibrate(obs, "p9").converged


def _cube(nominal_factor, f=350.0):
    g = (np.arange(6) + 0.5) / 6 * 0.3
    A, B = np.meshgrid(g, g)
    a, b, z = A.ravel(), B.ravel(), np.zeros(A.size)
    X = np.concatenate([np.column_stack([a, b, z]), np.column_stack([a, z, b]), np.column_stack([z, a, b])])
    N = np.concatenate([np.tile(n, (A.size, 1)) for n in ([0, 0, 1.0], [0, 1.0, 0], [1.0, 0, 0])])
    p = P.Params.from_named(k1=1.0, k2=-0.05, k3=0.002, mu=f, mv=f * 1.01, u0=511.5, v0=383.5)
    rng = np.random.default_rng(0)
    views = []
    for j in range(3):
        c = np.array([0.15, 0.15, 0.15])
        d = np.array([1.0, 1.0, 1.0]) + rng.uniform(-0.3, 0.3, 3)
        cam = c + 0.9 * d / np.linalg.norm(d)
        zax = (c - cam) / np.linalg.norm(c - cam)
        xax = np.cross([0.0, 0.0, 1.0], zax)
        xax /= np.linalg.norm(xax)
        R = np.stack([xax, np.cross(zax, xax), zax])
        views.append(View(str(j), X, compute.project(X @ R.T - R @ cam, p), N))
    return Observations("cube", (1024, 768), "chessboard", None, Nominal("equidistance", f * nominal_factor, 70.0), views), p


@pytest.mark.parametrize("factor", [1 / 3, 3.0])
def test_step1_on_a_synthetic_cube_from_a_poor_focal_length(factor):
    obs, p = _cube(factor)
    c = calibration.calibrate(obs, "p9")
    th, ph = np.meshgrid(np.linspace(0, c.theta_data_max, 10), np.linspace(-np.pi, np.pi, 12))
    assert c.converged and c.rms_px < 1e-9
    assert np.abs(forward.project_directions(th, ph, c.camera) - forward.project_directions(th, ph, p)).max() < 1e-6


@pytest.mark.parametrize("factor", [1 / 3, 3.0])
def test_step1_on_heikkilas_two_planes_from_a_poor_focal_length(factor):
    from kbref import observations
    obs = observations.load(OBS / "heikkila-cosmicar.json")
    ref = calibration.calibrate(obs, "p9", centroid_correction=False)
    o = copy.deepcopy(obs)
    o.nominal = Nominal(obs.nominal.projection, obs.nominal.focal_length_px * factor, obs.nominal.theta_max_deg)
    c = calibration.calibrate(o, "p9", centroid_correction=False)
    assert c.converged and abs(c.rms_px - ref.rms_px) < 1e-9      # the same minimum as from the nominal lens


@pytest.mark.slow
def test_kbref_compare_on_ones_own_observations(tmp_path):
    # synthetic p9 camera + 0.1 px noise per coordinate, one view held out: every model and peer in
    # one command; kbref's rows are what `kbref calibrate` (another command) gives on the same file
    p, tm = vectors.lens_params("fisheye180", "p9")
    obs = synthetic_observations(lambda X: compute.project(X, p), np.radians(45), (1280, 960),
                                 Nominal("equidistance", 330.0, 90.0), n_views=8, seed=4, noise_px=0.1)
    obs.held_out = [obs.views[-1].id]
    f = tmp_path / "mine.json"
    f.write_text(json.dumps(obs.to_json()))
    out = tmp_path / "cmp"
    r = kbref("compare", f, "--out", out)
    assert r.returncode == 0, r.stderr
    import csv
    rows = {row["model"]: row for row in csv.DictReader((out / "comparison.csv").open())}
    assert list(next(csv.reader((out / "comparison.csv").open()))) == \
        ["camera", "model", "n_params", "rms_px", "heldout_rms_px", "wall_s", "status"]
    for name in ("kbref delta8", "kbref p6", "kbref p9", "kbref p23", "OpenCV fisheye (KB4)",
                 "OpenCV standard (k1,k2,p1,p2)", "mrcal OPENCV4", "mrcal OPENCV8"):
        assert name in rows, name                          # a failing peer is a row with a status, not a gap
    res = tmp_path / "p9.json"
    assert kbref("calibrate", f, "--model", "p9", "--out", res).returncode == 0
    d = json.loads(res.read_text())
    assert abs(float(rows["kbref p9"]["rms_px"]) - d["rms_px"]) < 1e-6
    assert abs(float(rows["kbref p9"]["heldout_rms_px"]) - d["heldout_rms_px"]) < 1e-6
    assert float(rows["kbref p9"]["rms_px"]) == pytest.approx(0.1 * np.sqrt(2), rel=0.15)   # the noise
    for part in ("comparison.md", "per_view.csv", "calibrations/p23.json", "figures/residuals_p23.png"):
        assert (out / part).exists(), part
    assert kbref("compare", f, "--out", tmp_path / "missing" / "x").returncode == 2


@pytest.mark.slow
def test_the_own_camera_page_runs_as_written(tmp_path):
    # the commands are the page's own shell blocks (one source); `mycam/` is a temporary folder
    import re
    page = (ROOT / "docs" / "own-camera.md").read_text()
    commands = [ln for block in re.findall(r"```sh\n(.*?)```", page, re.S) for ln in block.splitlines() if ln.strip()]
    assert len(commands) >= 6
    (tmp_path / "mycam").mkdir()
    for cmd in commands:
        words = cmd.split()
        assert words[0] == "kbref", cmd
        args = [w.replace("mycam/", f"{tmp_path}/mycam/") for w in words[1:]]
        args = [str(ROOT / a) if a.startswith("fixtures/") else a for a in args]
        r = kbref(*args)
        assert r.returncode == 0, (cmd, r.stderr)
    # the numbers the page quotes are what its commands print: read from the page's text, held to the
    # results the commands just wrote (the page is the claim, the commands the source)
    import re
    quoted = re.search(r"p9 ([0-9.]+) px \(held out ([0-9.]+) px\), p23 ([0-9.]+) px \(([0-9.]+) px\)", page)
    assert quoted, "docs/own-camera.md no longer quotes p9's and p23's RMS in the form this test reads"
    p9, p23 = (json.loads((tmp_path / "mycam" / f"{m}.json").read_text()) for m in ("p9", "p23"))
    got = [p9["rms_px"], p9["heldout_rms_px"], p23["rms_px"], p23["heldout_rms_px"]]
    assert [f"{x:.4f}" for x in got] == list(quoted.groups()), (got, quoted.groups())


@pytest.mark.slow
@pytest.mark.parametrize("fixture", ["opencv-jy-left", "heikkila-cosmicar", "babelcalib-ov"])
def test_calibrate_without_a_nominal_lens_reaches_the_same_minimum(tmp_path, fixture):
    # the expected value is the calibration with the fixture's documented nominal lens; without
    # one, kbref tries several focal starts (calibration.ensure_nominal) and must end at the same
    # minimum — on a planar chessboard set and on Heikkilä's 3-D circle target
    d = json.loads((ROOT / "fixtures" / "observations" / f"{fixture}.json").read_text())
    with_nominal = kbref("calibrate", ROOT / "fixtures" / "observations" / f"{fixture}.json", "--model", "p9",
                         "--out", tmp_path / "a.json")
    del d["nominal"]
    (tmp_path / "obs.json").write_text(json.dumps(d))
    without = kbref("calibrate", tmp_path / "obs.json", "--model", "p9", "--out", tmp_path / "b.json")
    assert with_nominal.returncode == 0 and without.returncode == 0, without.stderr
    a, b = (json.loads((tmp_path / f"{n}.json").read_text()) for n in "ab")
    assert abs(a["rms_px"] - b["rms_px"]) < 1e-6, (a["rms_px"], b["rms_px"])
    # babelcalib-ov holds views out: their evaluation starts the poses without a nominal lens too
    # (it ended in an internal error before), and reaches the same held-out RMS
    if d.get("held_out_views"):
        assert abs(a["heldout_rms_px"] - b["heldout_rms_px"]) < 1e-6, (a["heldout_rms_px"], b["heldout_rms_px"])
    assert a["nominal_estimated"] is None and len(b["nominal_estimated"]["starts"]) >= 6
    assert any(w.startswith("no nominal lens given") for w in b["warnings"]) and "no nominal lens given" in without.stderr


def test_the_image_circle_of_a_circular_fisheye():
    # images lit inside r(θmax) only (a 190° equidistance-like lens whose circle fits the image):
    # the ellipse found is the truth's, mu·r(θmax) by mv·r(θmax) about (u0, v0), to half a pixel
    # (mathematics: the lit pixels are exactly those whose back-projected θ is below θmax)
    from kbref.importers import image_circle
    from kbref import backward, params as P, radial
    p = P.Params.from_named(k1=1.0, k2=-0.02, mu=140.0, mv=137.0, u0=331.2, v0=242.7)
    tm = np.radians(95.0)
    u, v = np.meshgrid(np.arange(640.0), np.arange(480.0))
    uv = np.column_stack([u.ravel(), v.ravel()])
    lit = backward.pixels_in_field(uv, p, tm).reshape(480, 640)
    rng = np.random.default_rng(0)
    imgs = [np.where(lit, rng.uniform(60, 230, lit.shape), 3.0) for _ in range(3)]
    c = image_circle(imgs)
    rmax = radial.r_of_theta(tm, p.k)
    assert c is not None
    assert abs(c["u0"] - p.u0) < 0.5 and abs(c["v0"] - p.v0) < 0.5
    assert abs(c["a"] - p.mu * rmax) < 0.5 and abs(c["b"] - p.mv * rmax) < 0.5, (c, p.mu * rmax, p.mv * rmax)
    # a full-frame image (everything lit) and a union of boards are not an image circle
    assert image_circle([rng.uniform(60, 230, (480, 640))]) is None
    board = np.zeros((480, 640))
    board[100:300, 150:420] = 200.0
    assert image_circle([board]) is None


def test_a_clipped_image_circle_with_a_dark_object_at_its_rim_is_found():
    """Issue #27: a circle cut by the image's top and bottom edges, with a dark object covering part
    of its rim (the rig's case), is still found — the ellipse fitted to the boundary left inside the
    image, the dent dropped — to half a pixel of the truth (the lit pixels are exactly those inside
    the ellipse: mathematics); and when no circle is found, the reason says which test failed."""
    from kbref.importers import find_image_circle
    W, H, u0, v0, a, b = 960, 600, 481.3, 298.6, 352.0, 347.5          # cut: v0 ± b leaves the image
    u, v = np.meshgrid(np.arange(float(W)), np.arange(float(H)))
    lit = ((u - u0) / a) ** 2 + ((v - v0) / b) ** 2 <= 1
    rng = np.random.default_rng(3)
    dark = np.hypot(u - (u0 + 0.93 * a * np.cos(0.6)), v - (v0 + 0.93 * b * np.sin(0.6))) < 40   # an object at the rim
    imgs = [np.where(lit & ~dark, rng.uniform(60, 230, lit.shape), 3.0) for _ in range(3)]
    c, why = find_image_circle(imgs)
    assert c is not None, why
    assert abs(c["u0"] - u0) < 0.5 and abs(c["v0"] - v0) < 0.5 and abs(c["a"] - a) < 0.5 and abs(c["b"] - b) < 0.5, c
    assert "the image's edges cut it" in why
    # the reasons when there is none
    assert "full-frame lens" in find_image_circle([rng.uniform(60, 230, (H, W))])[1]      # lit to every corner
    assert "full-frame lens" in find_image_circle([np.full((H, W), 235.0)])[1]              # white everywhere (a circle grid)
    board = np.zeros((H, W))
    board[100:400, 150:700] = 200.0
    assert "not an ellipse" in find_image_circle([board])[1]
    half = np.where(lit & (u < u0 - 0.5 * a), 200.0, 3.0)               # a sliver: too small
    assert "covers only" in find_image_circle([half])[1]


def test_compare_and_calibrate_hold_out_the_same_views_by_one_rule(tmp_path):
    # issue #27's "one split": kbref compare's default (every 5th view, ids in natural order) is
    # kbref calibrate --held-out-every 5: the same views, and p9's held-out RMS to 1e-9 px; a file
    # listing its views shuffled holds out the same ones
    import json
    import random
    import subprocess
    import sys
    from kbref import observations
    from kbref.compare.studies.comparison import run_camera
    src = ROOT / "fixtures" / "observations" / "opencv-jy-left.json"
    d = json.loads(src.read_text())
    random.Random(0).shuffle(d["views"])
    shuffled = tmp_path / "shuffled.json"
    shuffled.write_text(json.dumps(d))
    out = {}
    for name, f in (("file", src), ("shuffled", shuffled)):
        res = tmp_path / f"{name}.json"
        r = subprocess.run([sys.executable, "-m", "kbref", "calibrate", f, "--model", "p9", "--held-out-every", "5",
                            "--out", res], capture_output=True, text=True, cwd=ROOT)
        assert r.returncode == 0, r.stderr
        out[name] = json.loads(res.read_text())
    assert sorted(out["file"]["held_out_views"]) == sorted(out["shuffled"]["held_out_views"])
    obs = observations.load(src)
    obs.held_out = observations.every_kth([v.id for v in obs.views], 5)
    _, _, rows = run_camera(obs, False, log=lambda s: None)
    row = next(r for r in rows if r["model"] == "kbref p9")
    assert sorted(obs.held_out) == sorted(out["file"]["held_out_views"]) == sorted(f"image_{i}" for i in (4, 9, 14, 19, 24, 29))
    assert abs(row["heldout_rms_px"] - out["file"]["heldout_rms_px"]) <= 1e-9


def test_a_3d_target_calibrates_without_a_nominal_lens_and_from_a_third_to_three_times_its_focal(tmp_path):
    # issue #27: a cube of boards without a nominal lens ended in an internal error; with the focal
    # length ×1/3 it "converged" at 8.9 px, ×3 refused. Three faces of a cube (8 × 8 points each) seen
    # by the fisheye180 p9 lens in 6 views, σ = 0.2 px per coordinate: every start reaches the same fit,
    # whose RMS is the noise's (mathematics: σ√2 = 0.283 px for 2-D noise, less the fitted share)
    import json
    import subprocess
    import sys
    from kbref import compute, geometry, vectors
    from kbref.observations import Nominal, Observations
    from kbref.synthetic import observe
    p, tm = vectors.lens_params("fisheye180", "p9")
    g = (np.arange(8) - 3.5) * 0.03
    a, b = (m.ravel() for m in np.meshgrid(g, g))
    h = 0.15
    X = np.vstack([np.column_stack([a, b, np.full_like(a, -h)]), np.column_stack([a, np.full_like(a, -h), b]),
                   np.column_stack([np.full_like(a, -h), a, b])])
    rng = np.random.default_rng(1)
    corner = np.array([-1.0, -1.0, -1.0]) / np.sqrt(3)              # the cube's corner turned to the camera
    axis = np.cross(corner, [0, 0, -1.0])
    Rc = geometry.rotation_matrix(axis / np.linalg.norm(axis) * np.arccos(corner @ [0, 0, -1.0]))
    poses = [(geometry.rotation_vector(geometry.rotation_matrix(rng.uniform(-0.4, 0.4, 3)) @ Rc),
              np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), 0.6])) for _ in range(6)]
    views = observe(lambda Xc: compute.project(Xc, p), poses, X, (1280, 960), tm, min_points=40)
    assert len(views) == 6
    for v in views:
        assert np.ptp(v.object_points, axis=0).min() > 0.1                # not planar: three faces seen
        v.image_points = v.image_points + rng.normal(0, 0.2, v.image_points.shape)
    f0 = float(p.mu * p.k[0])
    d = Observations("cube", (1280, 960), "chessboard", None, Nominal("equidistance", f0, 90.0), views).to_json()
    rms = {}
    for label, scale in (("none", None), ("third", 1 / 3), ("triple", 3.0), ("true", 1.0)):
        d["nominal"] = None if scale is None else {"projection": "equidistance", "focal_length_px": f0 * scale,
                                                   "theta_max_deg": 90.0}
        f = tmp_path / f"{label}.json"
        f.write_text(json.dumps(d))
        r = subprocess.run([sys.executable, "-m", "kbref", "calibrate", f, "--model", "p9", "--out", tmp_path / "r.json"],
                           capture_output=True, text=True, cwd=ROOT)
        assert r.returncode == 0, r.stderr
        rms[label] = json.loads((tmp_path / "r.json").read_text())["rms_px"]
    best = min(rms.values())
    assert all(x <= 1.01 * best for x in rms.values()), rms
    assert abs(best / (0.2 * np.sqrt(2)) - 1) < 0.03, best


def test_a_warning_when_the_corners_cover_little_of_the_image():
    # issue #27: the image area the corners cover (mrcal's docs: cover the whole imager). JY left's
    # 34 views cover 52 of the 64 cells of an 8 × 8 grid (counted here from the corners: mathematics),
    # no warning; its first view alone covers few, and is warned about
    from kbref import calibration, observations
    from kbref.result import IMAGE_COVERAGE_CELLS
    obs = observations.load(ROOT / "fixtures" / "observations" / "opencv-jy-left.json")
    one = obs.subset([obs.views[0].id])
    W, H = obs.image_size
    n = IMAGE_COVERAGE_CELLS
    m = one.views[0].image_points
    cells = {(int((u + 0.5) * n / W), int((v + 0.5) * n / H)) for u, v in m}
    warned = [w for w in calibration.calibrate(one, "p6").warnings if "cells of an 8 × 8 grid" in w]
    assert len(warned) == 1 and f"cover {len(cells)} of the" in warned[0]
    assert not [w for w in calibration.calibrate(obs, "p6").warnings if "cells of an 8 × 8 grid" in w]
