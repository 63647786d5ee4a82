"""Robustness (issue 8): outlier rejection off by default and recovering the clean fit when asked,
and kbref's Steps 1-4 reaching the same minimum from hard starts. Independent references: the
truth of the synthetic data, and the fit of the same data without outliers / from the nominal
start (the same cost function has the same minimum: mathematics)."""
import numpy as np
import pytest

from kbref.compare.studies import robustness as R
from kbref import calibration, forward, params as P
from kbref.errors import InputError


def _max_pixel_difference(a, b, tm):
    th, ph = np.meshgrid(np.linspace(0, 0.9 * tm, 30), np.linspace(-np.pi, np.pi, 24))
    return np.abs(forward.project_directions(th, ph, a) - forward.project_directions(th, ph, b)).max()


def test_outlier_rejection_recovers_the_clean_fit():
    obs, p, tm = R.synthetic_fisheye(seed=11)
    dirty, bad = R.inject_outliers(obs, 0.05)
    clean = calibration.calibrate(obs, "p9", centroid_correction=False)
    plain = calibration.calibrate(dirty, "p9", centroid_correction=False)
    robust = calibration.calibrate_robust(dirty, "p9", 5.0, centroid_correction=False)
    assert plain.outliers == [] and len(bad) > 10                      # off by default: the paper's fit
    found = {(o["view"], o["index"]) for o in robust.outliers}
    assert found >= bad and len(found - bad) <= 0.01 * obs.n_points   # all injected, ≤ 1 % clean ones
    pc, pr, pp_ = (P.Params.from_dict(c.params) for c in (clean, robust, plain))
    d_robust = _max_pixel_difference(pr, pc, tm)
    d_plain = _max_pixel_difference(pp_, pc, tm)
    # the reference is the same data without the outliers (clean fit); 0.1 px is the noise σ per
    # coordinate: rejection must bring the camera within it, the plain fit is pulled beyond it
    assert d_robust < 0.1 < d_plain
    assert any("outlier rejection" in w for w in robust.warnings)
    with pytest.raises(InputError):
        calibration.calibrate_robust(dirty, "p9", -1.0)


@pytest.mark.slow
def test_kbref_reaches_the_same_minimum_from_hard_starts():
    obs, p, tm = R.synthetic_fisheye()
    rows = []
    base = calibration.calibrate(obs, "p9", centroid_correction=False).rms_px
    for label, nom, pp, subset in R.perturbations(obs):
        if subset is not None:
            continue
        c = calibration.calibrate(R._with_nominal(obs, nom, pp, None), "p9", centroid_correction=False)
        rows.append((label, c.converged, c.rms_px))
    assert all(ok and abs(rms - base) < 1e-6 for _, ok, rms in rows), rows


def test_a_tool_that_failed_has_no_numbers_in_the_outlier_table():
    # issue #32's status words: a run that raised (OpenCV's InitExtrinsics assertion) reports no RMS,
    # field error or rejection count — not "nan px" and "0 (0/21)", which read as a result
    table = R.markdown([], [("OpenCV fisheye: error (-215:Assertion failed) in InitExtrinsics", float("nan"),
                             float("nan"), 0, 0, 21), ("kbref p9", 0.1, 0.2, 3, 3, 21)])
    failed, ok = table.strip().splitlines()[-2:]
    assert failed.endswith("| — (no calibration) | — | — |") and "nan" not in failed and "0/21" not in failed
    assert ok == "| kbref p9 | 0.1000 px | 0.200 px | 3 (3/21) |"
