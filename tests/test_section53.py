"""Section 5.3 end to end (compare/fig6.py): the truth's provenance and one full noise-free trial.

Independent references: the truth file (fixtures/synthetic/section53_truth.json, regenerated
here from its source fixture by the command it names) and mathematics (at a least-squares
optimum the residual is orthogonal to the estimation error, so measurement² = residual² +
estimation² — the Pythagorean check the paper uses, after its ref. [18])."""
import json

import numpy as np
import pytest

from kbref import compute
from kbref.compare.paper import fig6
from kbref import backward, forward, params as P


@pytest.mark.slow
def test_truth_file_is_reproduced_by_its_command(tmp_path):
    d = fig6.make_truth(tmp_path / "truth.json", log=lambda s: None)
    stored = json.loads(fig6.TRUTH_FILE.read_text())
    a, b = P.Params.from_dict(d["params"]), P.Params.from_dict(stored["params"])
    tm = np.radians(85)
    th, ph = np.meshgrid(np.linspace(0, tm, 30), np.linspace(-np.pi, np.pi, 24))
    # the regenerated p23 agrees to 1e-4 px: LM's stopping point on this problem depends on the
    # process's memory layout at the 1e-13 level (measured: the same calibration's stage RMS differs
    # in the 15th digit with what ran before it), which the near-gauge of errata E7 amplifies to
    # ~1e-5 px in projections (7.2e-6 px seen in a CI run); 1e-4 px is 100× below the smallest
    # error Section 5.3 reports (0.012 px)
    assert np.abs(forward.project_directions(th, ph, a) - forward.project_directions(th, ph, b)).max() < 1e-4
    # what the file says it is: 640×480, the whole image inside the monotonic part of r(θ)
    p, trange = fig6.load_truth()
    th, _ = compute.backproject(np.array([[0.0, 0.0], [639.0, 479.0]]), p, trange, exact=True)
    assert stored["image_size"] == [640, 480] and np.all(th < np.radians(90))


@pytest.fixture(scope="module")
def scene():
    fig6.setup(lambda s: None)
    return fig6._S


@pytest.mark.slow
def test_scene_matches_the_paper_setup(scene):
    n = sum(len(v) for v in scene["visible"])
    assert len(scene["poses"]) == 12 and 640 <= n <= 720          # paper: 680 circles in 12 images
    bias = fig6.centroid_bias()
    assert 0.1 < bias["rms_bias_px"] < 1.0                          # paper: 0.45 px (other lens and poses)


@pytest.mark.slow
def test_noise_free_trial_recovers_the_truth(scene):
    row = fig6._trial((0.0, 0))
    assert row["converged"] and row["misidentified"] == 0 and row["n_points"] >= 640
    # zero noise still has the pixel/quantisation error (the paper says so); the fit must sit at
    # the global minimum: residual below the measurement error, and Pythagoras holding
    m, r, e = row["rms_measurement_px"], row["rms_residual_px"], row["rms_estimation_px"]
    # r <= m: the truth itself has cost m², so the global minimum cannot cost more; e < m/2: the
    # paper's "low values of the RMS estimation error" (Fig. 6), made a bound
    assert r <= m and e < 0.5 * m
    assert abs(np.hypot(r, e) / m - 1) < 0.03


@pytest.mark.slow
def test_noise_is_in_gray_levels_the_measurement_error_stays_sub_pixel(scene):
    # errata E10: σ = 15 is added to the image's gray levels (180 on 5). Positional noise of
    # σ = 15 px per coordinate would give an RMS measurement error of 15·√2 ≈ 21 px
    # (mathematics); noise in gray levels leaves the centroids within a fraction of a pixel.
    row = fig6._trial((15.0, 0))
    assert row["converged"] and row["misidentified"] == 0
    assert row["rms_measurement_px"] < 0.5 < 15 * np.sqrt(2)
