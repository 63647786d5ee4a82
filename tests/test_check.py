"""`kbref check`: grades in pixels, failing rows and θ bands, unsupported and non-finite rows,
radians, JSON, batch, --help. Expected outputs are the conformance files' own values (written
by reference/vectors.py and checked against Octave and OpenCV in tests/test_octave.py and
tests/test_opencv_parity.py); the perturbations are made here, so the expected errors are known
by construction."""
import json
import subprocess
import sys

import numpy as np
import pytest

from kbref import check, forward
from kbref.io import format_csv
from tests.conftest import CONFORMANCE, ROOT

CASE = CONFORMANCE / "fisheye200mm_p9.json"


def kbref(*args):
    return subprocess.run([sys.executable, "-m", "kbref", *map(str, args)],
                          capture_output=True, text=True, cwd=ROOT)


def _case():
    return json.loads(CASE.read_text())


def _write(path, cols, rows):
    path.write_text(",".join(cols) + "\n" + "\n".join(",".join(map(str, r)) for r in rows) + "\n")
    return path


def test_backward_is_graded_in_pixels_through_the_reference_model(tmp_path):
    # a ray δ off in θ moves the pixel by about δ·mu·r'(θ): the grade is that many pixels
    c = _case()
    tp = np.array(c["backward_exact"])
    i = 300
    tp[i, 0] += 1e-6
    f = tmp_path / "b.csv"
    f.write_text(format_csv(("theta", "phi"), tp))
    r = check.check_file(CASE, f, "backward_exact")
    p = check.load_vectors(CASE)["_params"]
    e = np.array(c["backward_exact"])[i]
    moved = np.hypot(*(forward.project_directions(e[0] + 1e-6, e[1], p) - forward.project_directions(e[0], e[1], p)))
    assert r.verdict == "pass" and r.max_error_px == pytest.approx(moved, rel=1e-6)
    assert r.max_ray_angle_rad == pytest.approx(1e-6, rel=1e-6)


def test_nan_rows_fail_unless_read_as_unsupported(tmp_path):
    c = _case()
    rows = [list(map(repr, r)) for r in c["pixels"]]
    rows[5] = ["nan", "nan"]
    rows[9] = ["unsupported", "17.5"]                    # any cell 'unsupported': the row is
    f = _write(tmp_path / "p.csv", ("u", "v"), rows)
    r = kbref("check", CASE, f)
    assert r.returncode == 1 and "non-finite: 1 compared rows" in r.stdout and "unsupported: 1 rows" in r.stdout
    assert "row 5 (CSV line 7)" in r.stdout
    r = kbref("check", CASE, f, "--nan-unsupported")
    assert r.returncode == 0 and "unsupported: 2 rows" in r.stdout and r.stdout.rstrip().endswith("EXACT")


def test_nothing_compared_is_said_so(tmp_path):
    n = len(_case()["pixels"])
    f = _write(tmp_path / "p.csv", ("u", "v"), [["unsupported", "unsupported"]] * n)
    r = kbref("check", CASE, f)
    assert r.returncode == 1 and r.stdout.rstrip().endswith(f"NOT-COMPARED: no row was compared ({n} of {n} unsupported)")


def test_degrees_are_refused_with_a_hint_and_negative_theta_fails(tmp_path):
    tp = np.array(_case()["backward_exact"])
    f = tmp_path / "deg.csv"
    f.write_text(format_csv(("theta", "phi"), np.degrees(tp)))
    r = kbref("check", CASE, f, "--what", "backward_exact")
    assert r.returncode == 2 and "radians — degrees?" in r.stderr and r.stderr.count("\n") == 1
    neg = tp.copy()
    neg[40, 0] = -neg[40, 0]                            # a diverged inverse, not a unit mistake
    f.write_text(format_csv(("theta", "phi"), neg))
    r = kbref("check", CASE, f, "--what", "backward_exact")
    assert r.returncode == 1 and "1 rows have θ < 0" in r.stdout and "row 40 " in r.stdout


def test_json_report_and_bands(tmp_path):
    c = _case()
    uv = np.array(c["pixels"])
    X = np.array(c["points"])
    theta, _ = forward.directions(X)
    behind = X[:, 2] < 0
    uv[behind] += 3.0                                   # every ray behind the camera 4.24 px off
    f = tmp_path / "p.csv"
    f.write_text(format_csv(("u", "v"), uv))
    r = kbref("check", CASE, f, "--json")
    assert r.returncode == 1
    d = json.loads(r.stdout)
    assert d["verdict"] == "fail" and d["failed"] == behind.sum() and d["compared"] == len(X)
    assert d["max_error_px"] == pytest.approx(3 * np.sqrt(2), rel=1e-9)
    band = {b["band"]: b for b in d["bands"]}
    assert band["beyond 90° (Z < 0)"]["failed"] == behind.sum() == band["beyond 90° (Z < 0)"]["rows"]
    assert all(b["failed"] == 0 for k, b in band.items() if k != "beyond 90° (Z < 0)")
    w = d["worst"][0]
    assert behind[w["index"]] and w["line"] == w["index"] + 2 and w["theta_deg"] == pytest.approx(np.degrees(theta[w["index"]]))
    assert any("beyond 90°" in h for h in d["hints"])


def test_batch_over_folders(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    for stem in ("fisheye180mm_p6", "wideangle_p9_kb4"):
        c = json.loads((CONFORMANCE / f"{stem}.json").read_text())
        (out / f"{stem}.pixels.csv").write_text(format_csv(("u", "v"), c["pixels"]))
        (out / f"{stem}_backward_exact.csv").write_text(format_csv(("theta", "phi"), c["backward_exact"]))
    r = kbref("check", "--batch", CONFORMANCE, out, "--json")
    d = json.loads(r.stdout)
    assert r.returncode == 0 and [x["verdict"] for x in d["results"]] == ["exact"] * 4
    assert len(d["without_output"]) == len(list(CONFORMANCE.glob("*.json"))) - 2
    bad = np.array(c["pixels"])
    bad[0] += 0.5
    (out / "wideangle_p9_kb4.pixels.csv").write_text(format_csv(("u", "v"), bad))
    r = kbref("check", "--batch", CONFORMANCE, out)
    assert r.returncode == 1 and "4 outputs: 3 exact, 1 fail" in r.stdout
    (out / "fisheye180mm_p6.pixels.csv").write_text("u,v\n1,2\n")          # malformed: others still graded
    r = kbref("check", "--batch", CONFORMANCE, out)
    assert r.returncode == 2 and "1 rows, expected" in r.stderr and "3 outputs:" in r.stdout
    (out / "nosuchlens_p9.pixels.csv").write_text("u,v\n")
    r = kbref("check", "--batch", CONFORMANCE, out)
    assert r.returncode == 2 and "no conformance file nosuchlens_p9.json" in r.stderr


def test_help_documents_headers_unsupported_tolerances_and_exit_statuses():
    r = kbref("check", "--help")
    assert r.returncode == 0
    for words in ("header u,v", "header theta,phi", "'unsupported'", "--nan-unsupported", "1e-9 px",
                  "default 1e-3 px", "Exit status: 0 EXACT or PASS", "1 FAIL or NOT-COMPARED", "2 malformed",
                  "--batch", "--json", "--tolerance-px", "--exact", "kb4"):
        assert words in r.stdout, words
