"""The parameter uncertainty of a calibration (reference/uncertainty.py) against a Monte Carlo
experiment: the same synthetic views calibrated under 150 independent draws of the noise. The
reference is the empirical spread of the estimates (an independent source: no covariance is
computed for it); σ̂ is checked against the noise actually drawn."""
import copy

import numpy as np
import pytest

from reference import calibration, forward, vectors
from reference.observations import Nominal
from reference.synthetic import synthetic_observations

SIGMA = 0.3


def noisy_views():
    """A function giving the same six synthetic views of the p9 fisheye (truth known) with fresh
    noise of σ = SIGMA px per coordinate at each call."""
    p, tm = vectors.lens_params("fisheye180", "p9")
    nom = Nominal("equidistance", float(p.mu * p.k[0]), 90.0)
    base = synthetic_observations(lambda X: forward.project(X, p), tm * 0.9, (1280, 960), nom, n_views=6, seed=3)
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
def test_projection_uncertainty_matches_a_monte_carlo_and_the_command(tmp_path):
    # directions fixed in the camera frame (reference.uncertainty's definition), θ from 0 to 75°:
    # the predicted σ of their pixels against the spread of 120 calibrations' pixels
    import json
    import subprocess
    import sys
    from reference import backward
    from reference.uncertainty import projection_uncertainty
    from tests.conftest import ROOT
    noisy = noisy_views()
    th, ph = np.meshgrid(np.radians([0, 15, 30, 45, 60, 75]), np.radians([0, 60, 120, 180, 240, 300]))
    X = backward.ray(th.ravel(), ph.ravel())
    obs = noisy()
    cal = calibration.calibrate(obs, "p9")
    pred = projection_uncertainty(cal, obs, X)
    pixels = np.array([forward.project(X, calibration.calibrate(noisy(), "p9").camera) for _ in range(120)])
    empirical = np.sqrt(pixels[..., 0].var(0, ddof=1) + pixels[..., 1].var(0, ddof=1))
    ratio = pred / empirical
    assert np.mean(np.abs(ratio - 1) < 0.2) >= 0.9, np.round(ratio, 3)       # the criterion
    # the command gives the same numbers for the same result and directions
    (tmp_path / "obs.json").write_text(json.dumps(obs.to_json()))
    (tmp_path / "r.json").write_text(json.dumps(cal.to_json()))
    from reference.io import format_csv
    (tmp_path / "dirs.csv").write_text(format_csv(("X", "Y", "Z"), X))
    r = subprocess.run([sys.executable, "-m", "compare.cli", "uncertainty", tmp_path / "r.json", tmp_path / "obs.json",
                        tmp_path / "dirs.csv"], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    got = np.array([[float(x) for x in ln.split(",")] for ln in r.stdout.strip().splitlines()[1:]])
    assert np.abs(got[:, 5] - pred).max() < 1e-9
    r = subprocess.run([sys.executable, "-m", "compare.cli", "uncertainty", tmp_path / "r.json", tmp_path / "obs.json",
                        "--grid", "9"], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0 and r.stdout.startswith("u,v,std_px\n"), r.stderr
