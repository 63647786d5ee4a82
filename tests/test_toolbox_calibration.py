"""kbref's calibration against the authors' toolbox run under Octave on the same synthetic data
(golden files calib_synth*; tolerances from the golden README: compare pixels, not p)."""
import numpy as np
import pytest

from kbref import conversions as cv
from kbref.compare.peers.octave_toolbox import golden_observations, golden_result_lines
from kbref import calibration, forward, params as P
from tests.conftest import load_golden


def _fsample(c, case):
    g = load_golden(f"calib_{case}_truth_fsample.txt")
    p = P.Params(np.array([c.params[n] for n in P.NAMES]))
    return forward.project_directions(g[:, 0], g[:, 1], p), g


def test_synthconv_p9_reaches_the_toolbox_optimum():
    obs = golden_observations("synthconv")
    c = calibration.calibrate(obs, "p9")
    tight = golden_result_lines("calib_synthconv_result_tight.txt")
    rms_tb = tight[1][6]                                 # rms_pointerr of the tight toolbox run
    assert c.converged and abs(c.rms_px - rms_tb) <= 1e-6      # README: RMS to 1e-6 px
    # the function within the data: fsample of the toolbox's tight result, to 1e-3 px
    ours, g = _fsample(c, "synthconv")
    tb = forward.project_directions(g[:, 0], g[:, 1], cv.params_from_toolbox(tight[0]))
    assert np.abs(ours - tb).max() <= 1e-3
    tb_file = cv.pixels_from_toolbox(load_golden("calib_synthconv_result_tight_fsample.txt")[:, 2:4])
    assert np.abs(tb - tb_file).max() <= 1e-9            # (our reading of the toolbox vector)


@pytest.mark.slow
def test_synthfish_p23_circles_reach_a_lower_cost_and_the_toolboxs_camera():
    obs = golden_observations("synthfish")
    # stage 1 (points): close to the toolbox's stage-1 RMS (projerrs with radius 0)
    pts = calibration.calibrate(obs, "p23", centroid_correction=False)
    stage1 = golden_result_lines("calib_synthfish_result_tight.txt")[1][6]
    assert abs(pts.rms_px - stage1) <= 0.01
    # stage 2 (circle centroids): our RMS ≤ the toolbox's stage-2 RMS + 1e-3 px
    circ = calibration.calibrate(obs, "p23", centroid_correction=True)
    stage2 = golden_result_lines("calib_synthfish_stage2_tight.txt")[1][1]
    assert circ.converged and circ.rms_px <= stage2 + 1e-3
    # and the estimated camera against the truth over the toolbox's ray grid: its error is what the
    # noise allows, 2σ of kbref's own predicted projection σ (camera frame, the frame of the truth's
    # directions; the covariance is held to Monte Carlo in tests/test_uncertainty.py), and it is the
    # same estimate as the toolbox's converged ("tight") stage 2 up to the optimiser: the two differ
    # by less than one σ (two minimisers of one cost on one data set; measured 0.0037 px against
    # σ 0.090 px, errors 0.0747 and 0.0734 px). The "asis" run's 0.0541 px stops early on a flat valley.
    from kbref import backward
    from kbref.uncertainty import projection_uncertainty
    ours, g = _fsample(circ, "synthfish")
    truth = cv.pixels_from_toolbox(g[:, 2:4])
    tight = cv.pixels_from_toolbox(load_golden("calib_synthfish_stage2_tight_fsample.txt")[:, 2:4])
    rms = lambda d: float(np.sqrt(np.mean(np.sum(d ** 2, 1))))          # noqa: E731
    sigma = float(np.sqrt(np.mean(projection_uncertainty(circ, obs, backward.ray(g[:, 0], g[:, 1]),
                                                         frame="camera") ** 2)))
    assert circ.rms_px < stage2                          # a lower minimum of the same cost
    assert rms(ours - truth) <= 2 * sigma and rms(tight - truth) <= 2 * sigma
    assert rms(ours - tight) <= sigma
