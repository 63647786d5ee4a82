"""The kbref command line: results against the conformance files, and the bad-input corpus."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from kbref.io import format_csv
from tests.conftest import CONFORMANCE, ROOT

BAD = Path(__file__).parent / "bad_inputs"


def kbref(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "kbref", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd or ROOT)


def _case_files(tmp_path, name):
    case = json.loads((CONFORMANCE / f"{name}.json").read_text())
    model = tmp_path / "model.json"
    model.write_text(json.dumps({k: case[k] for k in ("model", "params", "theta_max")}))
    pts = tmp_path / "points.csv"
    pts.write_text(format_csv(("X", "Y", "Z"), case["points"]))
    pix = tmp_path / "pixels.csv"
    pix.write_text(format_csv(("u", "v"), case["query_pixels"]))
    return case, model, pts, pix


def _parse(stdout):
    lines = stdout.strip().splitlines()
    return lines[0].split(","), np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]])


@pytest.mark.parametrize("name", ["fisheye190_p23", "conventional_p6"])
def test_project_and_backproject_match_the_conformance_files(tmp_path, name):
    case, model, pts, pix = _case_files(tmp_path, name)
    r = kbref("project", model, pts)
    assert r.returncode == 0, r.stderr
    header, uv = _parse(r.stdout)
    assert header == ["u", "v"]
    assert np.abs(uv - np.array(case["pixels"])).max() <= case["tolerance"]["pixels"]
    for flag, key in (([], "backward_taylor"), (["--exact"], "backward_exact")):
        r = kbref("backproject", model, pix, *flag)
        assert r.returncode == 0, r.stderr
        header, out = _parse(r.stdout)
        assert header == ["theta", "phi", "x", "y", "z"]
        from kbref.vectors import ray_angle
        assert ray_angle(out[:, :2], np.array(case[key])).max() <= case["tolerance"]["angles"]
        np.testing.assert_allclose(np.linalg.norm(out[:, 2:], axis=1), 1.0, atol=1e-15)


def test_either_engine_from_the_command_line(tmp_path):
    # --engine numpy runs the reference, --engine c the compiled engine: the conformance file's
    # pixels from both (its tolerance), and an unknown engine is one line and exit 2
    from kbref import engine
    case, model, pts, _ = _case_files(tmp_path, "fisheye190_p23")
    for e in ("numpy", "c") if engine.available() else ("numpy",):
        r = kbref("--engine", e, "project", model, pts)
        assert r.returncode == 0, r.stderr
        assert np.abs(_parse(r.stdout)[1] - np.array(case["pixels"])).max() <= case["tolerance"]["pixels"]
    r = kbref("--engine", "fortran", "project", model, pts)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "engine" in r.stderr


def test_check_passes_on_correct_output_and_fails_on_wrong(tmp_path):
    case, *_ = _case_files(tmp_path, "fisheye180_p9")
    good = tmp_path / "good.csv"
    good.write_text(format_csv(("u", "v"), case["pixels"]))
    r = kbref("check", CONFORMANCE / "fisheye180_p9.json", good)
    assert r.returncode == 0 and r.stdout.splitlines()[-1] == "EXACT"
    bad = np.array(case["pixels"])
    bad[7] += [1e-6, 0]                                     # 1e-6 px: beyond EXACT (1e-9), within PASS (1e-3)
    wrong = tmp_path / "wrong.csv"
    wrong.write_text(format_csv(("u", "v"), bad))
    r = kbref("check", CONFORMANCE / "fisheye180_p9.json", wrong)
    assert r.returncode == 0 and r.stdout.splitlines()[-1].startswith("PASS (not exact: max error 1.000e-06 px")
    r = kbref("check", CONFORMANCE / "fisheye180_p9.json", wrong, "--exact")
    assert r.returncode == 1 and "FAIL (1 of 650 rows beyond 1e-09 px)" in r.stdout
    assert "row 7 (CSV line 9)" in r.stdout                 # 0-based index; line 1 is the header
    bad[7] += [0.01, 0]
    wrong.write_text(format_csv(("u", "v"), bad))
    r = kbref("check", CONFORMANCE / "fisheye180_p9.json", wrong)
    assert r.returncode == 1 and "FAIL" in r.stdout and "row 7 (CSV line 9)" in r.stdout
    r = kbref("check", CONFORMANCE / "fisheye180_p9.json", wrong, "--tolerance-px", "0.02")
    assert r.returncode == 0, r.stdout
    back = tmp_path / "back.csv"
    tp = np.array(case["backward_exact"])
    tp[:, 1] = np.mod(tp[:, 1], 2 * np.pi)                  # φ in [0, 2π) is accepted
    back.write_text(format_csv(("theta", "phi"), tp))
    r = kbref("check", CONFORMANCE / "fisheye180_p9.json", back, "--what", "backward_exact")
    assert r.returncode == 0, r.stdout


OK_MODEL, OK_PTS, OK_PIX = BAD / "model_ok.json", BAD / "points_ok.csv", BAD / "pixels_ok.csv"

BAD_CASES = [
    (("project", BAD / "model_truncated.json", OK_PTS), "not valid JSON"),
    (("project", BAD / "model_missing_k5.json", OK_PTS), "missing parameter 'k5'"),
    (("project", BAD / "model_wrong_type.json", OK_PTS), "params.k1: expected a number"),
    (("project", BAD / "model_nan.json", OK_PTS), "non-standard JSON constant NaN"),
    (("project", BAD / "model_unknown_model.json", OK_PTS), "field 'model' is 'p7'"),
    (("project", BAD / "model_no_model_key.json", OK_PTS), "missing field 'model'"),
    (("project", BAD / "model_non_monotonic.json", OK_PTS), "stops increasing"),
    (("project", BAD / "model_negative_mu.json", OK_PTS), "params.mu: expected > 0"),
    (("project", BAD / "model_not_object.json", OK_PTS), "expected a JSON object"),
    (("project", BAD / "no_such_model.json", OK_PTS), "no such file"),
    (("project", OK_MODEL, BAD / "points_two_columns.csv"), "header is 'X,Y', expected 'X,Y,Z'"),
    (("project", OK_MODEL, BAD / "points_short_row.csv"), "line 3: 2 columns, expected 3"),
    (("project", OK_MODEL, BAD / "points_nan.csv"), "line 2, column Y: 'nan' is not a number"),
    (("project", OK_MODEL, BAD / "points_text.csv"), "'abc' is not a number"),
    (("project", OK_MODEL, BAD / "points_empty.csv"), "no points"),
    (("project", OK_MODEL, BAD / "points_origin.csv"), "line 3: the point (0,0,0) is the camera centre"),
    (("project", OK_MODEL, BAD / "points_behind.csv"), "line 2: the point lies at θ = 167.396°"),
    (("backproject", OK_MODEL, BAD / "pixels_outside_image.csv"), "line 3: pixel (5000, 500) is outside the 1280x960 image"),
    (("backproject", OK_MODEL, BAD / "pixels_outside_fov.csv"), "line 3: pixel (0, 0) is outside the field of view"),
    (("backproject", OK_MODEL, BAD / "pixels_wrong_header.csv"), "expected 'u,v'"),
    (("backproject", OK_MODEL, BAD / "pixels_inf.csv"), "'inf' is not a number"),
    (("check", OK_MODEL, OK_PIX), "field 'format'"),
    (("check", CONFORMANCE / "fisheye180_p9.json", OK_PIX), "2 rows, expected"),
    (("project",), "the following arguments are required"),
    (("calibrate", BAD / "obs_nan.json", "--model", "p9"), "non-standard JSON constant NaN"),
    (("calibrate", BAD / "obs_mismatched.json", "--model", "p9"), "object_points but"),
    (("calibrate", BAD / "obs_too_few.json", "--model", "p23"), "fewer than the"),
    (("calibrate", BAD / "obs_collinear.json", "--model", "p9"), "collinear"),
    (("calibrate", BAD / "obs_no_radius.json", "--model", "p9"), "circle_radius is missing"),
    (("calibrate", BAD / "obs_empty_view.json", "--model", "p9"), "no points"),
    (("calibrate", BAD / "obs_duplicate.json", "--model", "p9"), "repeats an earlier point"),
    (("calibrate", BAD / "obs_outside.json", "--model", "p9"), "outside the 1024x768 image"),
    (("calibrate", BAD / "obs_truncated.json", "--model", "p9"), "not valid JSON"),
    (("calibrate", BAD / "obs_wrong_format.json", "--model", "p9"), "field 'format'"),
    (("calibrate", BAD / "obs_ok.json", "--model", "p12"), "invalid choice"),
    (("calibrate", BAD / "obs_ok.json", "--model", "p9", "--reject-outliers", "-2"), "'-2' is not a positive finite number"),
    (("backproject", BAD / "model_non_monotonic.json", OK_PIX), "stops increasing"),
    (("backproject", BAD / "model_truncated.json", OK_PIX), "not valid JSON"),
    (("check", BAD / "model_truncated.json", OK_PIX), "not valid JSON"),
]


@pytest.mark.parametrize("args,message", BAD_CASES, ids=[f"{a[0]}-{Path(str(a[-1])).name}" for a, _ in BAD_CASES])
def test_bad_input_exits_2_with_one_line(tmp_path, args, message):
    out = tmp_path / "out.csv"
    r = kbref(*args, *(["--out", out] if (len(args) == 3 and args[0] != "check") or args[0] == "calibrate" else []))
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    assert message in r.stderr, r.stderr
    assert not out.exists()
    if len(args) == 3 or args[0] == "calibrate":
        assert len(r.stderr.strip().splitlines()) == 1
        # the message names what was wrong: the file, or the argument
        assert any(str(x).split("/")[-1] in r.stderr for x in args[1:] if str(x).strip("-")), r.stderr


def test_huge_but_valid_values_project(tmp_path):
    # 1e308 is a valid coordinate: the ray is at θ just under 90°, inside θmax = 90°
    r = kbref("project", OK_MODEL, BAD / "points_huge.csv")
    assert r.returncode == 0, r.stderr
    _, uv = _parse(r.stdout)
    # the same rays scaled down (mathematics: a central camera sees only the direction) give the same
    # pixels, computed here without the huge values
    from kbref import compute
    from kbref.io import load_model, read_csv
    X = read_csv(BAD / "points_huge.csv", ("X", "Y", "Z"))
    scale = np.max(np.abs(X), axis=1, keepdims=True)
    p, _, _, _ = load_model(OK_MODEL)
    want = compute.project(X / scale, p)
    assert np.all(np.isfinite(uv)) and np.abs(uv - want).max() <= 1e-9 * max(1.0, np.abs(want).max())


def test_out_file_written_atomically(tmp_path):
    out = tmp_path / "uv.csv"
    r = kbref("project", OK_MODEL, OK_PTS, "--out", out)
    assert r.returncode == 0 and r.stdout == ""
    assert out.read_text().startswith("u,v\n")
    assert not list(tmp_path.glob(".*.tmp"))


def test_calibrate_writes_the_documented_result(tmp_path):
    out = tmp_path / "r.json"
    r = kbref("calibrate", BAD / "obs_ok.json", "--model", "p9", "--out", out)
    assert r.returncode == 0, r.stderr
    d = json.loads(out.read_text())
    for key in ("model", "params", "rms_px", "n_views", "n_points", "poses", "centroid_correction",
                "iterations", "termination", "wall_s"):
        assert key in d
    assert d["model"] == "p9" and len(d["params"]) == 23 and d["rms_px"] < 1e-6


def test_calibrate_that_does_not_converge_says_so(tmp_path):
    out = tmp_path / "r.json"
    r = kbref("calibrate", BAD / "obs_ok.json", "--model", "p9", "--max-nfev", "2", "--out", out)
    assert r.returncode == 3 and "NOT CONVERGED" in r.stderr
    d = json.loads(out.read_text())
    assert d["converged"] is False and d["termination"].startswith("NOT CONVERGED")


def test_points_beyond_theta_max_name_the_first_row_with_its_own_theta(tmp_path):
    # θ of each row from its coordinates (mathematics): row 1 at 90°, row 2 inside, row 3 at 98.05°
    model = tmp_path / "m.json"
    model.write_text(json.dumps({"model": "p6", "params": {"k1": 1.0, "k2": -0.02, "mu": 300.0, "mv": 300.0,
                                                             "u0": 320.0, "v0": 240.0},
                                 "theta_max": float(np.radians(85))}))
    pts = tmp_path / "p.csv"
    t3 = np.radians(98.05)
    pts.write_text(format_csv(("X", "Y", "Z"), [[1.0, 0.0, 0.0], [0.1, 0.0, 1.0], [np.sin(t3), 0.0, np.cos(t3)]]))
    r = kbref("project", model, pts)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "line 2: the point lies at θ = 90°" in r.stderr, r.stderr
    assert "2 rows beyond θmax; the largest, θ = 98.05°, at line 4" in r.stderr, r.stderr


def test_held_out_views_from_the_command_line_and_residuals(tmp_path):
    # --held-out-views replaces the file's list; the held-out RMS is the evaluate protocol's on
    # those views (reference/evaluation.py); `kbref residuals` reprints the result's per-view RMS
    import json
    import subprocess
    import sys
    obs = ROOT / "fixtures" / "observations" / "opencv-jy-left.json"
    out = tmp_path / "p9.json"
    r = kbref("calibrate", obs, "--model", "p9", "--held-out-views", "image_3,image_9", "--out", out)
    assert r.returncode == 0, r.stderr
    res = json.loads(out.read_text())
    assert res["held_out_views"] == ["image_3", "image_9"] and res["n_views"] == 32
    ev = subprocess.run([sys.executable, "-m", "kbref", "evaluate", out, obs], capture_output=True, text=True)
    held = [v for v in json.loads(ev.stdout)["per_view"] if v["held_out"]]
    assert {v["id"] for v in held} == {"image_3", "image_9"}
    r = kbref("calibrate", obs, "--model", "p9", "--held-out-views", "image_3,nope", "--out", tmp_path / "x.json")
    assert r.returncode == 2 and "'nope' is not a view" in r.stderr and not (tmp_path / "x.json").exists()
    png = tmp_path / "res.png"
    r = subprocess.run([sys.executable, "-m", "kbref", "residuals", out, obs, "--out", png],
                       capture_output=True, text=True)
    assert r.returncode == 0 and png.read_bytes()[:4] == b"\x89PNG", r.stderr
    rows = {ln.split(",")[0]: float(ln.split(",")[2]) for ln in r.stdout.strip().splitlines()[1:]}
    expected = {v["id"]: v["rms_px"] for v in res["per_view"] if not v["held_out"]}
    assert rows.keys() == expected.keys() and all(abs(rows[k] - expected[k]) < 1e-4 for k in rows)
