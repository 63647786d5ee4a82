"""Issue #31's cases for result files and the commands that read them (evaluate, uncertainty,
residuals, diff) and for the targets' scale: one line, exit 2, nothing written, where they were
internal errors (exit 70) or silently wrong answers (exit 0)."""
import copy
import json
import subprocess
import sys

import numpy as np
import pytest

from tests.conftest import ROOT

OBS = ROOT / "fixtures" / "observations" / "opencv-jy-left.json"


def kbref(*args):
    return subprocess.run([sys.executable, "-m", "kbref", *map(str, args)], capture_output=True, text=True, cwd=ROOT)


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    d = tmp_path_factory.mktemp("res")
    f = d / "p9.json"
    r = kbref("calibrate", OBS, "--model", "p9", "--out", f)
    assert r.returncode == 0, r.stderr
    return json.loads(f.read_text())


def _one_line_exit_2(r, says):
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert r.stderr.count("\n") == 1 and says in r.stderr and "Traceback" not in r.stderr, r.stderr


def _edit(d, path, value):
    d = copy.deepcopy(d)
    node = d
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return d


@pytest.mark.parametrize("path,value,says", [
    (("poses",), "not a list", "field 'poses'"),
    (("poses", 0, "rotation_vector"), [0.1, 0.2], "'poses'[0].rotation_vector: expected 3 finite numbers"),
    (("poses", 1, "translation"), ["a", 0, 1], "'poses'[1].translation"),
    (("poses", 2, "id"), 7, "'poses'[2]"),
    (("warnings",), 5, "field 'warnings'"),
    (("per_view",), "x", "field 'per_view'"),
    (("param_std",), [1, 2], "field 'param_std'"),
    (("param_correlation",), {"names": ["mu"], "matrix": "m"}, "field 'param_correlation'"),
    (("noise_sigma_px",), "0.2", "field 'noise_sigma_px'"),
    (("converged",), "yes", "field 'converged'"),
])
def test_a_result_field_of_the_wrong_type_is_named(tmp_path, result, path, value, says):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(_edit(result, path, value)))
    out = tmp_path / "out.csv"
    out.write_text("keep\n")
    for args in (("evaluate", bad, OBS, "--out", out), ("uncertainty", bad, OBS, "--grid", 5, "--out", out),
                 ("residuals", bad, OBS, "--out", tmp_path / "r.png")):
        _one_line_exit_2(kbref(*args), says)
        assert out.read_text() == "keep\n" and not (tmp_path / "r.png").exists()


def test_two_poses_of_one_view_are_refused(tmp_path, result):
    d = copy.deepcopy(result)
    d["poses"][1]["id"] = d["poses"][0]["id"]
    bad = tmp_path / "dup.json"
    bad.write_text(json.dumps(d))
    _one_line_exit_2(kbref("evaluate", bad, OBS), "has a pose already")


def test_a_pose_behind_the_camera_is_refused_by_evaluate(tmp_path, result):
    d = copy.deepcopy(result)
    d["poses"][3]["translation"] = [-t for t in d["poses"][3]["translation"]]       # the board behind the camera
    bad = tmp_path / "behind.json"
    bad.write_text(json.dumps(d))
    r = kbref("evaluate", bad, OBS)
    _one_line_exit_2(r, f"view {d['poses'][3]['id']!r}: the result's pose puts")


def test_observations_that_are_not_the_results_are_refused_by_uncertainty(tmp_path, result):
    # the same view ids, other image points (every point moved by 40 px): σ came out 291–1510 px
    o = json.loads(OBS.read_text())
    for v in o["views"]:
        v["image_points"] = [[u + 40.0 if 50 < u + 40 < 1230 else u, w] for u, w in v["image_points"]]
    other = tmp_path / "other.json"
    other.write_text(json.dumps(o))
    res = tmp_path / "p9.json"
    res.write_text(json.dumps(result))
    _one_line_exit_2(kbref("uncertainty", res, other, "--grid", 5), "not the observations the result was fitted to")


def test_uncertainty_of_points_beyond_the_field_is_refused(tmp_path, result):
    res = tmp_path / "p9.json"
    res.write_text(json.dumps(result))
    pts = tmp_path / "pts.csv"
    pts.write_text("X,Y,Z\n0.1,0.1,1\n0,0,-1\n1,0,-0.2\n")
    _one_line_exit_2(kbref("uncertainty", res, OBS, pts), "line 3: the point lies at θ = 180°, beyond the result's θmax")


@pytest.mark.parametrize("scale", [1e300, 1e100, 1e-150])
def test_a_target_at_an_absurd_scale_is_refused(tmp_path, scale):
    # issue #31: object points ×1e300 ended in "SVD did not converge" (exit 70); ×1e100 and ×1e-150
    # "converged" at 1.42–1.95 px instead of 0.26 px
    o = json.loads(OBS.read_text())
    for v in o["views"]:
        v["object_points"] = (np.array(v["object_points"]) * scale).tolist()
    f = tmp_path / "scaled.json"
    f.write_text(json.dumps(o))
    _one_line_exit_2(kbref("calibrate", f, "--model", "p9", "--out", tmp_path / "r.json"), "rescale them")
    assert not (tmp_path / "r.json").exists()
