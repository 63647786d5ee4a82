"""kbref diff and kbref crossvalidate (issue #29): a projection difference that is zero for one camera
in two files, that agrees with mrcal's on mrcal's own files, whose predicted σ matches a Monte Carlo of
independent noise draws, and a cross-validation that tells model error from sampling error."""
import copy
import subprocess
import sys

import numpy as np
import pytest

from kbref import calibration, cameras, compute, diff, params as P, vectors
from kbref.observations import Nominal
from kbref.synthetic import synthetic_observations
from tests.conftest import ROOT, jy_left_halves_as_mrcal

OBS = ROOT / "fixtures" / "observations"


def kbref(*args):
    return subprocess.run([sys.executable, "-m", "kbref", *map(str, args)], capture_output=True, text=True, cwd=ROOT)


@pytest.fixture(scope="module")
def jy_left(tmp_path_factory):
    """kbref p9 on JY left (odd views) as a result file naming its observations, and p23 beside it."""
    d = tmp_path_factory.mktemp("jy")
    out = {}
    for model in ("p9", "p23"):
        f = d / f"{model}.json"
        r = kbref("calibrate", OBS / "opencv-jy-left.json", "--model", model, "--out", f)
        assert r.returncode == 0, r.stderr
        out[model] = f
    return d, out


def test_one_camera_in_two_files_differs_by_nothing(jy_left):
    # mathematics: kbref p9 and its own exports (exact conversions) are the same camera: ≤ 1e-9 px
    # everywhere both cover, no rotation; the mrcal export is a fitted spline, within its stated error
    d, f = jy_left
    a = cameras.read_camera(f["p9"])
    assert a.calibration is not None and a.observations is not None
    for fmt, name in (("opencv", "p9.yaml"), ("kalibr", "camchain.yaml"), ("colmap", "cameras.txt")):
        assert kbref("export", f["p9"], "--to", fmt, d / name).returncode == 0
        b = cameras.read_camera(d / name)
        res = diff.difference(a, b, "image", with_sigma=False)
        assert res["max_px"] <= 1e-9 and res["rotation_deg"] <= 1e-9, (fmt, res["max_px"])
        assert np.isfinite(res["diff_px"]).sum() > 1000
    # δ8 and its OpenCV standard export: kbref's own δ8 projection against cv2.projectPoints
    r = kbref("calibrate", OBS / "heikkila-cosmicar.json", "--model", "delta8", "--out", d / "d8.json")
    assert r.returncode == 0, r.stderr
    assert kbref("export", d / "d8.json", "--to", "opencv", d / "d8.yaml").returncode == 0
    res = diff.difference(cameras.read_camera(d / "d8.json"), cameras.read_camera(d / "d8.yaml"), "image", with_sigma=False)
    assert "standard" in cameras.read_camera(d / "d8.yaml").kind
    assert res["max_px"] <= 1e-9 and np.isfinite(res["diff_px"]).sum() > 1000, res["max_px"]
    r = kbref("export", f["p9"], "--to", "mrcal", d / "p9.cameramodel")
    assert r.returncode == 0
    stated = float(r.stderr.split("reprojection error max ")[1].split(" px")[0])      # the export's own fit error
    res = diff.difference(a, cameras.read_camera(d / "p9.cameramodel"), "data", with_sigma=False)
    assert res["median_px"] <= stated


def test_the_difference_of_two_mrcal_files_is_mrcals(tmp_path):
    # the peer in the same test: two calibrations of one camera (JY left's odd and even views, kbref p9
    # exported as mrcal splined models) differenced by kbref diff and by mrcal.projection_diff on the
    # same grid (mrcal's 60 columns) and the same fit region (200 px around the centre, no uncertainties)
    import mrcal
    files = jy_left_halves_as_mrcal(tmp_path)
    A, B = (cameras.read_camera(f) for f in files)
    models = [mrcal.cameramodel(str(f)) for f in files]
    ours = diff.difference(A, B, with_sigma=False, focus_radius_px=200)
    d_mrcal, _, q0, Rt = mrcal.projection_diff(models, gridn_width=diff.GRID_COLUMNS, use_uncertainties=False,
                                               focus_radius=200)
    np.testing.assert_allclose(ours["q"], q0, atol=1e-9)
    both = np.isfinite(ours["diff_px"]) & np.isfinite(d_mrcal)
    assert both.sum() > 0.95 * both.size
    m_ours, m_mrcal = np.median(ours["diff_px"][both]), np.median(d_mrcal[both])
    assert abs(m_ours / m_mrcal - 1) < 0.01, (m_ours, m_mrcal)
    # and at mrcal's own rotation every grid pixel's difference is mrcal's (the fit's cost aside, the
    # same computation: unprojection by A, projection by B)
    q = ours["q"].reshape(-1, 2)
    at_theirs = np.hypot(*(B.project(A.unproject(q) @ Rt[:3].T) - q).T).reshape(d_mrcal.shape)
    np.testing.assert_allclose(at_theirs[both], d_mrcal[both], atol=1e-9)


def _fisheye_views(n_views=8, seed=3, p=None):
    p = p if p is not None else vectors.lens_params("fisheye180", "p9")[0]
    tm = vectors.lens_params("fisheye180", "p9")[1]
    nom = Nominal("equidistance", float(p.mu * p.k[0]), 90.0)
    return synthetic_observations(lambda X: compute.project(X, p), tm * 0.9, (1280, 960), nom, n_views=n_views, seed=seed)


@pytest.mark.slow
def test_two_noise_draws_of_one_camera_differ_by_their_predicted_sigma():
    # Monte Carlo (60 pairs): the same truth, independent noise (σ = 0.25 px) for each calibration;
    # the RMS difference over the data's field against the RMS predicted σ_d (the expected value is
    # 1 for a right prediction: E d² = σ_d²)
    base = _fisheye_views()
    rng = np.random.default_rng(0)

    def fit():
        o = copy.deepcopy(base)
        for v in o.views:
            v.image_points = v.image_points + rng.normal(0, 0.25, v.image_points.shape)
        return cameras.from_calibration("draw", calibration.calibrate(o, "p9"), o)
    ratios, d2, s2 = [], [], []
    for _ in range(60):
        r = diff.difference(fit(), fit(), "data", columns=30)
        ratios.append(r["ratio"])
        inside = r["in_region"]
        d2.append(np.nanmean(r["diff_px"][inside] ** 2))
        s2.append(np.nanmean(r["sigma_px"][inside] ** 2))
    pooled = np.sqrt(np.mean(d2) / np.mean(s2))
    assert abs(np.median(ratios) - 1) < 0.2, np.median(ratios)
    assert abs(pooled - 1) < 0.2, pooled
    assert np.mean([r <= diff.CONSISTENT_RATIO for r in ratios]) >= 0.9


def test_crossvalidation_flags_a_model_too_lean_for_the_lens():
    # data from a p23 camera with strong asymmetric terms (the fisheye180 p23 lens's, ×10): p9's halves
    # (the first and the second half of views that sweep the field outwards) disagree beyond their σ;
    # p23's agree within it
    p, tm = vectors.lens_params("fisheye180", "p23")
    v = p.vector.copy()
    for fam in (P.L, P.I, P.M, P.J):
        v[fam] *= 10
    q = P.Params(v)
    nom = Nominal("equidistance", float(q.mu * q.k[0]), 90.0)
    obs = synthetic_observations(lambda X: compute.project(X, q), tm * 0.9, (1280, 960), nom, n_views=16, seed=3,
                                 noise_px=0.25)
    lean = diff.crossvalidate(obs, "p9", "halves", centroid=False, columns=30)
    rich = diff.crossvalidate(obs, "p23", "halves", centroid=False, columns=30)
    assert lean[0]["diff"]["ratio"] > diff.CONSISTENT_RATIO and "MODEL ERROR" in diff.crossvalidate_verdict("p9", lean)
    assert rich[0]["diff"]["ratio"] <= diff.CONSISTENT_RATIO and "agree" in diff.crossvalidate_verdict("p23", rich)


def test_the_commands_write_their_folder_and_one_summary_line(jy_left, tmp_path):
    d, f = jy_left
    out = tmp_path / "diff"
    r = kbref("diff", f["p9"], f["p23"], "--out", out)
    assert r.returncode == 0 and r.stderr.count("\n") == 1 and "fitted rotation" in r.stderr
    text = (out / "diff.csv").read_text().splitlines()
    assert text[0] == "u,v,theta_deg,diff_px,sigma_px,in_region" and len(text) > 2000
    assert (out / "diff.png").stat().st_size > 10_000
    r = kbref("crossvalidate", OBS / "opencv-jy-left.json", "--model", "p9", "--out", tmp_path / "cv")
    assert r.returncode == 0, r.stderr
    assert "split odd-even" in r.stderr and "kbref crossvalidate: p9:" in r.stderr.splitlines()[-1]
    assert (tmp_path / "cv" / "diff.csv").exists()


@pytest.mark.parametrize("content,expect", [
    ("{}", "expected a JSON object with 'model' and 'params'"),
    ("not a camera\n", "not a camera file kbref reads"),
    ("1 THIN_PRISM_FISHEYE 640 480 1 2 3\n", "is not one kbref reads"),
    ("1 OPENCV_FISHEYE 640 480 300 300 320\n", "takes 8 finite parameters"),
    ("%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [1,0,0,0,1,0,0,0,1]\n",
     "distortion_coefficients"),
    ("cam0:\n  camera_model: omni\n  distortion_model: radtan\n", "expected camera_model: pinhole"),
])
def test_a_bad_camera_file_is_one_line_and_exit_2(tmp_path, jy_left, content, expect):
    bad = tmp_path / "bad.txt"
    bad.write_text(content)
    r = kbref("diff", jy_left[1]["p9"], bad)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and expect in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


def test_a_garbage_cameramodel_and_a_missing_file_are_refused(tmp_path, jy_left):
    bad = tmp_path / "x.cameramodel"
    bad.write_text("{ 'lensmodel': 'LENSMODEL_NOPE', }")
    for b in (bad, tmp_path / "missing.json"):
        r = kbref("diff", jy_left[1]["p9"], b)
        assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr


def test_the_summary_says_where_the_data_end_and_what_they_leave_undetermined(jy_left):
    # a difference over the whole image includes pixels beyond the θ the calibration data reach (JY
    # left's boards end near 62°: the share is counted here from the grid's own θ); a result that
    # lists parameters as undetermined is named in the line
    d, f = jy_left
    a, b = cameras.read_camera(f["p9"]), cameras.read_camera(f["p23"])
    b.calibration.undetermined = [{"parameters": ["u0", "v0"], "why": "moved from its p9 stage"}]
    res = diff.difference(a, b, "image", with_sigma=False)
    frac, lim = res["beyond_data"]
    inside = res["in_region"]
    assert abs(frac - np.mean(res["theta_deg"][inside] > lim)) < 1e-12 and 0 < frac < 1
    line = diff.summary(res, "A", "B")
    assert f"{100 * frac:.0f} % of the region lies beyond θ = {lim:.1f}°" in line
    assert "B's data leave u0, v0 undetermined" in line
