"""Degenerate geometry at the boundary (issue: reliability): data that cannot determine the model
are refused with exit 2 and a reason naming the views, not "converged". Decided by the geometry
(kbref.result: coinciding image points, the conditioning of Eq. 18, a collapsed camera) and
never by the RMS: noise-free synthetic data legitimately fit to 1e-14 px.

Expected outcomes come from mathematics: a camera is determined by its data or not, and when it
is, the noise-free fit recovers the truth that made the data."""
import copy
import json
import subprocess
import sys

import numpy as np
import pytest

from kbref import compute
from kbref import calibration as cal, forward, geometry, vectors
from kbref.errors import DegenerateError
from kbref.observations import Nominal, Observations, View
from kbref.synthetic import grid_target, synthetic_observations
from tests.conftest import ROOT

P9, TM = vectors.lens_params("fisheye180", "p9")
NOM = Nominal("equidistance", float(P9.mu * P9.k[0]), 90.0)


@pytest.fixture(scope="module")
def good():
    return synthetic_observations(lambda X: compute.project(X, P9), TM * 0.9, (1280, 960), NOM, n_views=6, seed=3)


def _run_cli(tmp_path, obs, model):
    f = tmp_path / "obs.json"
    f.write_text(json.dumps(obs.to_json()))
    out = tmp_path / "result.json"
    r = subprocess.run([sys.executable, "-m", "kbref", "calibrate", str(f), "--model", model, "--out", str(out)],
                       capture_output=True, text=True, cwd=ROOT)
    return r, out


def test_coinciding_image_points_are_refused_naming_the_view(tmp_path, good):
    o = copy.deepcopy(good)
    o.views[2].image_points[:] = [640.0, 480.0]
    r, out = _run_cli(tmp_path, o, "p9")
    assert r.returncode == 2 and "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert f"view '{o.views[2].id}'" in r.stderr and "coincide" in r.stderr and not out.exists()


@pytest.mark.parametrize("model", ["p9", "p23"])
def test_image_points_on_one_line_are_refused_not_converged(tmp_path, good, model):
    # every view's points squashed onto the line v = 480: the fit would end at mv → 0, RMS 1e-14
    o = copy.deepcopy(good)
    for v in o.views:
        v.image_points[:, 1] = 480.0
    r, out = _run_cli(tmp_path, o, model)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert ("collapsed" in r.stderr and "every view lie on one line" in r.stderr) or "rank-deficient" in r.stderr, r.stderr
    assert not out.exists()


def test_one_view_of_a_plane_is_refused_for_delta8_whatever_the_copies(good):
    # a pinhole's focal length is never determined by one view of a plane (Zhang); ten copies of
    # the view add no information, so they are refused the same way
    one = copy.deepcopy(good)
    one.views = one.views[:1]
    copies = copy.deepcopy(good)
    copies.views = [View(f"copy{k}", good.views[0].object_points, good.views[0].image_points) for k in range(10)]
    for o in (one, copies):
        with pytest.raises(DegenerateError, match="rank-deficient"):
            cal.calibrate(o, "delta8")


def test_one_view_and_its_copies_agree_for_the_fisheye_model(good):
    # one oblique view determines p23 (measured), so ten copies of it do too: the same camera
    one = copy.deepcopy(good)
    one.views = one.views[:1]
    copies = copy.deepcopy(good)
    copies.views = [View(f"copy{k}", good.views[0].object_points, good.views[0].image_points) for k in range(10)]
    a, b = cal.calibrate(one, "p23"), cal.calibrate(copies, "p23")
    th, ph = np.meshgrid(np.linspace(0, a.theta_data_max, 12), np.linspace(-np.pi, np.pi, 12))
    for c in (a, b):
        assert c.converged and c.rms_px < 1e-9
        assert np.abs(forward.project_directions(th, ph, c.camera) - forward.project_directions(th, ph, P9)).max() < 1e-6


def test_planes_through_the_camera_centre_in_general_position_are_not_degenerate_for_a_fisheye():
    # every view's target plane contains the camera centre (its rays span one plane), but at
    # varied angles: the fisheye model is still determined, and the fit recovers the truth
    rng = np.random.default_rng(1)
    X = grid_target(8, 6, 0.05)
    views = []
    for j in range(5):
        R = geometry.rotation_matrix(rng.normal(size=3) * 0.6)
        n = R[:, 2]
        f = np.array([0.0, 0.0, 1.0]) - n[2] * n
        Xc = X @ R.T + 0.6 * f / np.linalg.norm(f)
        assert np.abs(Xc @ n).max() < 1e-12
        keep = forward.directions(Xc)[0] < TM * 0.95
        views.append(View(str(j), X[keep], compute.project(Xc[keep], P9)))
    c = cal.calibrate(Observations("through", (1280, 960), "chessboard", None, NOM, views), "p9")
    assert c.converged and c.rms_px < 1e-9
    np.testing.assert_allclose([c.params["mu"], c.params["mv"]], [P9.mu, P9.mv], rtol=1e-8)
