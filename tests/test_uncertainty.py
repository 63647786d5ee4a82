"""The parameter uncertainty of a calibration (reference/uncertainty.py) against a Monte Carlo
experiment: the same synthetic views calibrated under 150 independent draws of the noise. The
reference is the empirical spread of the estimates (an independent source: no covariance is
computed for it); σ̂ is checked against the noise actually drawn."""
import copy

import numpy as np
import pytest

from kbref import compute
from kbref import calibration, forward, vectors
from kbref.observations import Nominal
from kbref.synthetic import synthetic_observations

SIGMA = 0.3


def noisy_views():
    """A function giving the same six synthetic views of the p9 fisheye (truth known) with fresh
    noise of σ = SIGMA px per coordinate at each call."""
    p, tm = vectors.lens_params("fisheye180", "p9")
    nom = Nominal("equidistance", float(p.mu * p.k[0]), 90.0)
    base = synthetic_observations(lambda X: compute.project(X, p), tm * 0.9, (1280, 960), nom, n_views=6, seed=3)
    rng = np.random.default_rng(0)

    def noisy():
        o = copy.deepcopy(base)
        for v in o.views:
            v.image_points = v.image_points + rng.normal(0, SIGMA, v.image_points.shape)
        return o
    return noisy


@pytest.mark.slow
def test_predicted_standard_deviations_match_a_monte_carlo():
    noisy = noisy_views()
    one = calibration.calibrate(noisy(), "p9")
    assert one.noise_sigma_px == pytest.approx(SIGMA, rel=0.05)          # ~1,700 degrees of freedom
    assert one.param_std["k1"] == 0.0 and one.param_std["l1"] == 0.0       # held fixed: a choice, not an estimate
    names = one.param_correlation["names"]
    draws = np.array([[c.params[n] for n in names] for c in (calibration.calibrate(noisy(), "p9") for _ in range(150))])
    empirical = draws.std(axis=0, ddof=1)
    ratio = np.array([one.param_std[n] for n in names]) / empirical
    # the criterion, within 20 %; the standard error of a standard deviation from 150 draws is ~6 %
    assert np.all((ratio > 0.8) & (ratio < 1.25)), dict(zip(names, np.round(ratio, 3)))


@pytest.mark.slow
def test_projection_uncertainty_matches_a_small_monte_carlo_and_the_command(tmp_path):
    # a tiny problem: the p9 fisheye, 6 views; 60 draws refined by Step 4 from the truth; the
    # prediction from the first draw; the empirical spread of where each draw maps the directions
    # of a 9 × 9 pixel grid, for both definitions (compare/studies/uncertainty_mc.py)
    import json
    import subprocess
    import sys
    from kbref.compare.studies.uncertainty_mc import run_case
    from kbref import synthetic
    from tests.conftest import ROOT
    p, tm = vectors.lens_params("fisheye180", "p9")
    poses = synthetic.covering_poses(6, tm * 0.9, 0.5, seed=3)
    r = run_case(p, tm, poses, synthetic.grid_target(12, 12, 0.05), (1280, 960), "p9", 60, seed=1)
    for frame in ("boards", "camera"):
        pred, emp = r[frame]
        ratio = pred / emp
        # the criterion; the standard error of a standard deviation from 60 draws is ~9 %
        assert np.mean(np.abs(ratio - 1) < 0.2) >= 0.9, (frame, np.round(ratio, 3))
    # the command gives projection_uncertainty's numbers for a calibration and its observations
    from kbref.uncertainty import projection_uncertainty
    noisy = noisy_views()
    obs = noisy()
    cal = calibration.calibrate(obs, "p9")
    th, ph = np.meshgrid(np.radians([0, 30, 60, 75]), np.radians([0, 120, 240]))
    X = 2.0 * backward_ray(th.ravel(), ph.ravel())
    (tmp_path / "obs.json").write_text(json.dumps(obs.to_json()))
    (tmp_path / "r.json").write_text(json.dumps(cal.to_json()))
    from kbref.io import format_csv
    (tmp_path / "dirs.csv").write_text(format_csv(("X", "Y", "Z"), X))
    for frame in ("boards", "camera"):
        r = subprocess.run([sys.executable, "-m", "kbref", "uncertainty", tmp_path / "r.json", tmp_path / "obs.json",
                            tmp_path / "dirs.csv", "--frame", frame], capture_output=True, text=True, cwd=ROOT)
        assert r.returncode == 0, r.stderr
        got = np.array([[float(x) for x in ln.split(",")] for ln in r.stdout.strip().splitlines()[1:]])
        assert np.abs(got[:, 5] - projection_uncertainty(cal, obs, X, frame, at_infinity=False)).max() < 1e-9
    r = subprocess.run([sys.executable, "-m", "kbref", "uncertainty", tmp_path / "r.json", tmp_path / "obs.json",
                        "--grid", "9"], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0 and r.stdout.startswith("u,v,std_px\n"), r.stderr


def backward_ray(theta, phi):
    from kbref import backward
    return backward.ray(theta, phi)


@pytest.mark.slow
def test_uncertainty_maps_of_a_real_camera_beside_mrcal(tmp_path):
    # OpenCV's JY left (one planar 8 × 6 board: mrcal's board form applies) and Heikkilä's Cosmicar
    # (circles on a 3-D target: it does not). The kbref maps equal `kbref uncertainty --grid`'s
    # numbers (one code path); mrcal's are its own projection_uncertainty, finite and positive.
    import csv
    import json
    import subprocess
    import sys
    from kbref.compare.common import experiments
    from kbref.compare.studies import uncertainty_maps
    from tests.conftest import ROOT
    cams = [c for c in experiments.CAMERAS if c[1] in ("opencv-jy-left", "heikkila-cosmicar")]
    saved = list(experiments.CAMERAS)
    experiments.CAMERAS[:] = cams
    try:
        uncertainty_maps.write(tmp_path, log=lambda s: None)
    finally:
        experiments.CAMERAS[:] = saved
    with open(tmp_path / "uncertainty_maps.csv") as fh:
        rows = {(r["camera"], r["model"]): r for r in csv.DictReader(fh)}
    assert set(rows) == {("opencv-jy-left", "kbref p9"), ("opencv-jy-left", "kbref p23"),
                         ("opencv-jy-left", "mrcal splined"), ("heikkila-cosmicar", "kbref p9"),
                         ("heikkila-cosmicar", "kbref p23")}
    for r in rows.values():
        assert 0 < float(r["median_std_px"]) <= float(r["max_std_px"]) and int(r["n_pixels"]) > 100
    assert (tmp_path / "figures" / "uncertainty_map_opencv-jy-left.png").exists()
    # the same numbers through the command, from a result file and the observations
    from kbref.compare.common.experiments import load_fixture, split_views
    from kbref.evaluation import fitted_views
    obs = load_fixture("opencv-jy-left")
    train, _ = split_views(obs, None)
    cal = calibration.calibrate(train, "p9")
    (tmp_path / "r.json").write_text(json.dumps(cal.to_json()))
    r = subprocess.run([sys.executable, "-m", "kbref", "uncertainty", tmp_path / "r.json",
                        ROOT / "fixtures" / "observations" / "opencv-jy-left.json", "--grid", "41"],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    got = np.array([[float(x) for x in ln.split(",")] for ln in r.stdout.strip().splitlines()[1:]])
    from kbref.uncertainty import projection_uncertainty
    from kbref import backward
    X = backward.ray(*compute.backproject(got[:, :2], cal.camera, cal.theta_max, exact=True))
    # 1e-6: the σ carry the covariance's conditioning; a process with one BLAS thread against one
    # with two (OPENBLAS_NUM_THREADS, which make tables sets) differs by 4e-8 relative (measured)
    np.testing.assert_allclose(got[:, 2], projection_uncertainty(cal, fitted_views(cal, train), X),
                               rtol=1e-6)
