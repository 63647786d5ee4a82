"""Exports and imports (reference/interchange.py), each checked by the peer's own reader where one
is installed (cv2.FileStorage, mrcal.cameramodel) and its projection of the conformance points
(cv2.fisheye.projectPoints, mrcal.project) against the conformance files' expected pixels."""
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from kbref import compute
from kbref import interchange
from kbref import delta8, forward, params as P, radial
from tests.conftest import CONFORMANCE, ROOT

SIZE = ["1280", "960"]


def run(*args):
    return subprocess.run([sys.executable, "-m", "kbref", *map(str, args)],
                          capture_output=True, text=True, cwd=ROOT)


def _model_file(tmp_path, name):
    case = json.loads((CONFORMANCE / f"{name}.json").read_text())
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps({k: case[k] for k in ("model", "params", "theta_max")}))
    X = np.array(case["points"])
    front = X[:, 2] > 1e-6 * np.linalg.norm(X, axis=1)      # OpenCV's fisheye cannot represent θ >= 90°
    return case, path, X, front


@pytest.mark.parametrize("name", ["fisheye180_p9", "wideangle_p9", "conventional_p6"])
def test_opencv_yaml_export_reprojects_through_cv2(tmp_path, name):
    import cv2
    case, model, X, front = _model_file(tmp_path, name)
    out = tmp_path / "cam.yml"
    r = run("export", model, "--to", "opencv", "--image-size", *SIZE, out)
    assert r.returncode == 0, r.stderr
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)
    K, D = fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat()
    assert int(fs.getNode("image_width").real()) == 1280
    fs.release()
    uv, _ = cv2.fisheye.projectPoints(X[front].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D.reshape(4))
    assert np.abs(uv.reshape(-1, 2) - np.array(case["pixels"])[front]).max() < 1e-9


def test_delta8_exports_exactly_to_opencv_and_mrcal(tmp_path):
    import cv2
    import mrcal
    v = np.array([812.5, 809.25, 640.3, 481.7, -0.21, 0.043, 4e-4, -7e-4])
    path = tmp_path / "d8.json"
    path.write_text(json.dumps({"model": "delta8", "params": dict(zip(delta8.NAMES, v.tolist())),
                                "image_size": [1280, 960]}))
    rng = np.random.default_rng(1)
    X = np.column_stack([rng.uniform(-0.6, 0.6, (200, 2)), np.ones(200)])
    ours = delta8.project(X, v)
    r = run("export", path, "--to", "opencv", tmp_path / "d8.yml")
    assert r.returncode == 0, r.stderr
    fs = cv2.FileStorage(str(tmp_path / "d8.yml"), cv2.FILE_STORAGE_READ)
    K, D = fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat()
    fs.release()
    uv, _ = cv2.projectPoints(X, np.zeros(3), np.zeros(3), K, D.ravel())
    assert np.abs(uv.reshape(-1, 2) - ours).max() < 1e-9
    r = run("export", path, "--to", "mrcal", tmp_path / "d8.cameramodel")
    assert r.returncode == 0, r.stderr
    m = mrcal.cameramodel(str(tmp_path / "d8.cameramodel"))
    assert m.intrinsics()[0] == "LENSMODEL_OPENCV4"
    assert np.abs(mrcal.project(X, *m.intrinsics()) - ours).max() < 1e-9


@pytest.mark.slow
def test_mrcal_fitted_export_states_its_error_truthfully(tmp_path):
    import mrcal
    from kbref import backward
    case, model, X, _ = _model_file(tmp_path, "fisheye190_p23")
    out = tmp_path / "cam.cameramodel"
    r = run("export", model, "--to", "mrcal", "--image-size", *SIZE, out)
    assert r.returncode == 0, r.stderr
    stated = re.search(r"error max ([0-9.]+) px, RMS ([0-9.]+) px", out.read_text())
    assert stated, out.read_text()[:400]
    m = mrcal.cameramodel(str(out))
    # independent check on other pixels (a grid offset by 4 px from the fit's)
    p = P.Params.from_dict(case["params"])
    tm = case["theta_max"] * 0.999
    uu, vv = np.meshgrid(np.arange(4, 1280, 16.0), np.arange(4, 960, 16.0))
    uv = np.stack([uu.ravel(), vv.ravel()], -1)
    x_d = forward.affine_inverse(uv, p)
    uv = uv[np.hypot(*x_d.T) < 0.98 * radial.r_of_theta(tm, p.k)]      # the region the note states
    th, ph = compute.backproject(uv, p, tm, exact=True)
    e = np.hypot(*(mrcal.project(backward.ray(th, ph), *m.intrinsics()) - uv).T)
    assert float(stated.group(2)) < 0.05                    # useful: well below a typical calibration RMS
    # and the conformance points (inside the fitted region) reproject within the stated maximum
    exp = np.array(case["pixels"])
    inside = np.hypot(*forward.affine_inverse(exp, p).T) < 0.98 * radial.r_of_theta(tm, p.k)
    ec = np.hypot(*(mrcal.project(X[inside], *m.intrinsics()) - exp[inside]).T)
    assert inside.sum() > 300 and ec.max() < 2 * float(stated.group(1)) + 1e-3
    assert np.sqrt(np.mean(e ** 2)) < 2 * float(stated.group(2)) + 1e-3
    assert e.max() < 2 * float(stated.group(1)) + 1e-3


def test_kalibr_and_colmap_exports_and_the_round_trip(tmp_path):
    import yaml
    case, model, X, front = _model_file(tmp_path, "fisheye180_p9")
    expected = np.array(case["pixels"])[front]
    r = run("export", model, "--to", "kalibr", "--image-size", *SIZE, tmp_path / "camchain.yaml")
    assert r.returncode == 0, r.stderr
    cam = yaml.safe_load((tmp_path / "camchain.yaml").read_text())["cam0"]
    assert cam["camera_model"] == "pinhole" and cam["distortion_model"] == "equidistant"
    assert cam["resolution"] == [1280, 960]
    # Kalibr's pinhole-equi projection, written out here from its documentation (= OpenCV fisheye)
    fu, fv, pu, pv = cam["intrinsics"]
    k = cam["distortion_coeffs"]

    def equi(X, f, c):
        x, y = X[:, 0] / X[:, 2], X[:, 1] / X[:, 2]
        rr = np.hypot(x, y)
        th = np.arctan(rr)
        thd = th * (1 + k[0] * th ** 2 + k[1] * th ** 4 + k[2] * th ** 6 + k[3] * th ** 8)
        s = np.where(rr > 0, thd / np.where(rr > 0, rr, 1), 1.0)
        return np.column_stack([f[0] * s * x + c[0], f[1] * s * y + c[1]])
    assert np.abs(equi(X[front], (fu, fv), (pu, pv)) - expected).max() < 1e-6
    # COLMAP: the same model, principal point + 0.5 (its pixel origin is the image corner)
    r = run("export", model, "--to", "colmap", "--image-size", *SIZE, tmp_path / "cameras.txt")
    assert r.returncode == 0, r.stderr
    line = [ln for ln in (tmp_path / "cameras.txt").read_text().splitlines() if not ln.startswith("#")][0].split()
    assert line[1:4] == ["OPENCV_FISHEYE", "1280", "960"]
    fx, fy, cx, cy, *kc = map(float, line[4:])
    assert np.allclose(kc, k, rtol=0, atol=0)
    assert np.abs(equi(X[front], (fx, fy), (cx, cy)) - 0.5 - expected).max() < 1e-6
    # import back: the p9 model projects the conformance points as the original does
    r = run("import", tmp_path / "camchain.yaml", "--from", "kalibr", tmp_path / "back.json")
    assert r.returncode == 0, r.stderr
    back = json.loads((tmp_path / "back.json").read_text())
    pb = P.Params.from_dict(back["params"], model="p9")
    assert np.abs(compute.project(X[front], pb) - expected).max() < 1e-9
    assert back["image_size"] == [1280, 960]


def test_import_of_a_file_written_by_opencv(tmp_path):
    import cv2
    K = np.array([[560.2, 0, 629.1], [0, 562.1, 380.1], [0, 0, 1.0]])
    D = np.array([0.021, -0.004, 0.0011, -0.0002])
    path = tmp_path / "left.yml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)     # OpenCV's own writer
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", D.reshape(4, 1))
    fs.release()
    r = run("import", path, "--from", "opencv", tmp_path / "m.json")
    assert r.returncode == 0, r.stderr
    p = P.Params.from_dict(json.loads((tmp_path / "m.json").read_text())["params"], model="p9")
    rng = np.random.default_rng(2)
    X = np.column_stack([rng.uniform(-2, 2, (300, 2)), np.ones(300)])
    uv, _ = cv2.fisheye.projectPoints(X.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
    assert np.abs(compute.project(X, p) - uv.reshape(-1, 2)).max() < 1e-9


BAD_CASES = [
    ("export", "p23", "--to", "opencv", "asymmetric terms"),
    ("export", "p23", "--to", "kalibr", "asymmetric terms"),
    ("export", "p9", "--to", "colmap-x", "invalid choice"),
    ("export", "nosize", "--to", "colmap", "no image_size"),
    ("export", "truncated", "--to", "opencv", "not valid JSON"),
    ("export", "noparams", "--to", "opencv", "expected a JSON object with 'model' and 'params'"),
    ("import", "cv5", "--from", "opencv", "has 5 entries"),
    ("import", "cvmissing", "--from", "opencv", "missing field 'distortion_coefficients' or 'D'"),
    ("import", "radtan", "--from", "kalibr", "distortion_model: equidistant"),
    ("import", "kalibr3", "--from", "kalibr", "'distortion_coeffs' has 3 entries"),
    ("import", "missing", "--from", "kalibr", "no such file"),
]


def _bad_file(tmp_path, kind):
    case = json.loads((CONFORMANCE / "fisheye190_p23.json").read_text())
    p9 = json.loads((CONFORMANCE / "fisheye180_p9.json").read_text())
    files = {
        "p23": json.dumps({k: case[k] for k in ("model", "params", "theta_max")} | {"image_size": [1280, 960]}),
        "p9": json.dumps({k: p9[k] for k in ("model", "params", "theta_max")} | {"image_size": [1280, 960]}),
        "nosize": json.dumps({k: p9[k] for k in ("model", "params", "theta_max")}),
        "truncated": '{"model": "p9", "params": {"k1": 1.0,',
        "noparams": '{"model": "p9"}',
        "cv5": "%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
               "   data: [ 500., 0., 320., 0., 500., 240., 0., 0., 1. ]\n"
               "distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ 0., 0., 0., 0., 0. ]\n",
        "cvmissing": "%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
                     "   data: [ 500., 0., 320., 0., 500., 240., 0., 0., 1. ]\n",
        "radtan": "cam0:\n  camera_model: pinhole\n  intrinsics: [500, 500, 320, 240]\n  distortion_model: radtan\n"
                  "  distortion_coeffs: [0, 0, 0, 0]\n  resolution: [640, 480]\n",
        "kalibr3": "cam0:\n  camera_model: pinhole\n  intrinsics: [500, 500, 320, 240]\n  distortion_model: equidistant\n"
                   "  distortion_coeffs: [0, 0, 0]\n  resolution: [640, 480]\n",
    }
    path = tmp_path / (kind + (".yml" if kind in ("cv5", "cvmissing", "radtan", "kalibr3") else ".json"))
    if kind in files:
        path.write_text(files[kind])
    return path


@pytest.mark.parametrize("verb,kind,flag,fmt,message", BAD_CASES, ids=[f"{c[0]}-{c[1]}-{c[3]}" for c in BAD_CASES])
def test_bad_interchange_input_exits_2_with_one_line(tmp_path, verb, kind, flag, fmt, message):
    src = _bad_file(tmp_path, kind)
    out = tmp_path / "out.file"
    r = run(verb, src, flag, fmt, out)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and message in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not out.exists() and not list(tmp_path.glob("*.tmp"))


def test_exports_carry_the_validity_range(tmp_path):
    """Issue #32: an export says where the model holds — θmax and the θ its data reached — in every
    format that can: keys cv2.FileStorage reads back (OpenCV), comments (Kalibr, COLMAP), and mrcal's
    valid_intrinsics_region, whose corners unproject to θ = theta_data_max (mathematics: the polygon
    is that ring of rays projected) wherever the image does not clip it."""
    import cv2
    mrcal = pytest.importorskip("mrcal")
    case = json.loads((CONFORMANCE / "fisheye190_p9.json").read_text())
    td = np.radians(80.0)
    res = tmp_path / "res.json"
    res.write_text(json.dumps({"model": "p9", "params": case["params"], "theta_max": case["theta_max"],
                               "theta_data_max": td, "image_size": [1024, 768]}))
    assert run("export", res, "--to", "opencv", tmp_path / "cv.yaml").returncode == 0
    fs = cv2.FileStorage(str(tmp_path / "cv.yaml"), cv2.FILE_STORAGE_READ)
    assert fs.getNode("kbref_theta_max_deg").real() == pytest.approx(np.degrees(case["theta_max"]), rel=1e-15)
    assert fs.getNode("kbref_theta_data_max_deg").real() == pytest.approx(80.0, rel=1e-15)
    assert fs.getNode("camera_matrix").mat().shape == (3, 3)                  # the model itself still reads
    for fmt in ("kalibr", "colmap"):
        assert run("export", res, "--to", fmt, tmp_path / f"x.{fmt}").returncode == 0
        assert "the calibration data reach theta = 80.000 deg" in (tmp_path / f"x.{fmt}").read_text()
    assert run("export", res, "--to", "mrcal", tmp_path / "m.cameramodel").returncode == 0
    region = mrcal.cameramodel(str(tmp_path / "m.cameramodel")).valid_intrinsics_region()
    assert region is not None and np.allclose(region[0], region[-1])
    p = P.Params.from_dict(case["params"], "p9")
    inside = (region[:, 0] > -0.5) & (region[:, 0] < 1023.5) & (region[:, 1] > -0.5) & (region[:, 1] < 767.5)
    theta, _ = compute.backproject(region[inside], p, case["theta_max"], exact=True)
    np.testing.assert_allclose(theta, td, atol=1e-9)
    res.write_text(json.dumps({"model": "p9", "params": case["params"], "theta_max": case["theta_max"],
                               "theta_data_max": "far", "image_size": [1024, 768]}))
    r = run("export", res, "--to", "opencv", tmp_path / "bad.yaml")
    assert r.returncode == 2 and "theta_data_max" in r.stderr and r.stderr.count("\n") == 1
    assert not (tmp_path / "bad.yaml").exists()
