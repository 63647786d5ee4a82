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


def test_nan_rows_fail_unless_read_as_unsupported_and_refusals_fail_inside_a_graded_tier(tmp_path):
    c = _case()
    X = np.array(c["points"])
    behind = np.flatnonzero(X[:, 2] < 0)                 # rows of the tier "90° and beyond"
    rows = [list(map(repr, r)) for r in c["pixels"]]
    rows[behind[0]] = ["nan", "nan"]
    rows[behind[1]] = ["unsupported", "17.5"]            # any cell 'unsupported': the row is
    f = _write(tmp_path / "p.csv", ("u", "v"), rows)
    r = kbref("check", CASE, f)
    assert r.returncode == 1 and "non-finite: 1 compared rows" in r.stdout and "unsupported: 1 rows" in r.stdout
    assert f"row {behind[0]} (CSV line {behind[0] + 2})" in r.stdout
    # read as refusals: the model is defined there (θ < θmax), so on the full domain they fail ...
    r = kbref("check", CASE, f, "--nan-unsupported")
    assert r.returncode == 1 and "unsupported: 2 rows" in r.stdout and "FAIL (2 rows inside the field refused)" in r.stdout
    assert "FAIL 90° and beyond, refusal" in r.stdout and "EXACT below 90°" in r.stdout
    # ... and an API on the plane Z = 1 does not grade that tier at all
    r = kbref("check", CASE, f, "--nan-unsupported", "--domain", "front")
    assert r.returncode == 0 and r.stdout.rstrip().endswith("EXACT"), r.stdout
    back = np.sum(forward.directions(X)[0] >= np.pi / 2 - 1e-9)     # Z < 0, Z = 0, and the ladder's 90°
    assert back > behind.size and f"not graded: {back} rows at or beyond 90°" in r.stdout
    # a refusal below 90° fails whatever the domain, and is listed with its θ in full
    rows[40] = ["unsupported", "unsupported"]
    _write(f, ("u", "v"), rows)
    theta = np.degrees(forward.directions(X)[0][40])
    r = kbref("check", CASE, f, "--nan-unsupported", "--domain", "front")
    assert r.returncode == 1 and "FAIL below 90°, refusal" in r.stdout and f"θ {theta!r}°" in r.stdout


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


def test_a_plane_based_api_gets_the_same_tier_verdicts_whatever_its_driver_feeds(tmp_path):
    """OpenCV's cv::fisheye (x/z, y/z) on every KB4 file, driven two ways: every input fed and its
    answer written, or the inputs it cannot express (Z ≤ 0; pixels at or past θd(90°)) marked
    'unsupported'. With --domain front both get the same verdict in every tier; on the full
    domain the fed one fails with wrong answers and the marked one with refusals."""
    cv2 = pytest.importorskip("cv2")
    for path in sorted(CONFORMANCE.glob("*_kb4.json")):
        c = json.loads(path.read_text())
        p = c["params"]
        K = np.array([[p["fx"], 0, p["cx"]], [0, p["fy"], p["cy"]], [0, 0, 1.0]])
        D = np.array([p[f"k{n}"] for n in (1, 2, 3, 4)])
        X, q = np.array(c["points"]), np.array(c["query_pixels"])
        fed_uv, _ = cv2.fisheye.projectPoints(X.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
        xy = cv2.fisheye.undistortPoints(q.reshape(-1, 1, 2), K, D).reshape(-1, 2)
        fed_tp = np.stack([np.arctan(np.hypot(*xy.T)), np.arctan2(xy[:, 1], xy[:, 0])], -1)
        # the driver decides what it cannot express as a user would, from KB4's formula written out here
        # (on purpose independent of kbref's): θd of each pixel against θd(90°)
        td = np.hypot((q[:, 0] - p["cx"]) / p["fx"], (q[:, 1] - p["cy"]) / p["fy"])
        t90 = np.pi / 2 * (1 + sum(D[n] * (np.pi / 2) ** (2 * n + 2) for n in range(4)))
        verdicts = {}
        for policy in ("fed", "marked"):
            for what, cols, rows, cannot in (("pixels", ("u", "v"), fed_uv.reshape(-1, 2), X[:, 2] <= 0),
                                             ("backward_exact", ("theta", "phi"), fed_tp, td >= t90)):
                cells = [list(map(repr, r)) for r in rows]
                if policy == "marked":
                    cells = [["unsupported"] * 2 if m else r for r, m in zip(cells, cannot)]
                f = _write(tmp_path / f"{policy}.{what}.csv", cols, cells)
                for domain in ("front", "full"):
                    r = check.check_file(path, f, what, domain=domain)
                    verdicts[policy, what, domain] = r
        for what in ("pixels", "backward_exact"):
            fed, marked = verdicts["fed", what, "front"], verdicts["marked", what, "front"]
            assert [(t["tier"], t["verdict"]) for t in fed.tiers] == [(t["tier"], t["verdict"]) for t in marked.tiers]
            assert fed.verdict == marked.verdict and fed.tier_summary == marked.tier_summary, path.name
            if c["theta_max"] > np.pi / 2:
                back = {t["tier"]: t for t in fed.tiers}["back"]
                assert back["verdict"] == "not-graded" and "not representable" in fed.tier_summary
                full = {pol: {t["tier"]: t for t in verdicts[pol, what, "full"].tiers}["back"] for pol in ("fed", "marked")}
                # (the marked backward may hold a wrong answer too: a pixel of an exact 90° ray whose θd
                # rounds just below θd(90°) is answered, with the opposite azimuth)
                assert full["fed"]["kind"] == "wrong answer" and full["fed"]["refused"] == 0
                assert full["marked"]["refused"] > 0 and full["marked"]["verdict"] == "fail"


@pytest.mark.parametrize("garbage", ["subnormal", "constant", "half-nan"])
def test_output_never_written_is_named_and_the_misleading_hints_are_not_given(tmp_path, garbage):
    """Values no evaluation gives (subnormal numbers, as an unknown model name accepted by PoseLib
    returns them: 3.68e-315; NaN beside a number in every other row), or one value for every input
    (the same garbage shifted by a driver's −0.5 pixel origin): the hint says uninitialised memory,
    and only that (not the principal point and focal lengths the differences would otherwise suggest)."""
    n = len(_case()["pixels"])
    rows = {"subnormal": np.tile([3.68e-315, 0.0], (n, 1)), "constant": np.full((n, 2), -0.5),
            "half-nan": np.column_stack([np.array(_case()["pixels"])[:, 0] * np.nan ** (np.arange(n) % 2),
                                         np.array(_case()["pixels"])[:, 1] * 0.3])}[garbage]
    f = tmp_path / "p.csv"
    f.write_text("u,v\n" + "".join(f"{a!r},{b!r}\n" for a, b in rows))
    r = check.check_file(CASE, f, "pixels")
    assert r.verdict == "fail" and len(r.hints) == 1 and r.hints[0].startswith("uninitialised memory?"), r.hints
