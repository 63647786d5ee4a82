"""The interchange commands at the boundary (issue: reliability): ``kbref export`` and ``kbref
import`` validate camera files as every other reader does — exit 2, one line naming the file
and field, no file written — and accept what is valid."""
import json
import subprocess
import sys

import pytest

from tests.conftest import ROOT

YML = """%YAML:1.0
---
image_width: {w}
image_height: 800
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 300., 0., 640., 0., 300., 400., 0., 0., {k22} ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 4
   dt: d
   data: [ 0.1, 0.01, 0., 0. ]
"""
KALIBR = """cam0:
  camera_model: pinhole
  intrinsics: [{fu}, 300.0, 640.0, 400.0]
  distortion_model: equidistant
  distortion_coeffs: [0.1, 0.01, 0.0, 0.0]
  resolution: [{w}, {h}]
"""
P6 = {"model": "p6", "params": {"k1": 1.0, "k2": -0.02, "mu": 300, "mv": 300, "u0": 640, "v0": 400}}


def kbref(*args):
    return subprocess.run([sys.executable, "-m", "kbref", *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT)


def refused(r, *says):
    assert r.returncode == 2 and "Traceback" not in r.stderr, (r.returncode, r.stderr)
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    for s in says:
        assert s in r.stderr, r.stderr


@pytest.mark.parametrize("w,k22,says", [
    ("wide", "1.", "image_width must be a whole number of pixels"),
    ("-640", "1.", "image_width must be a whole number of pixels"),
    ("1" + "0" * 308, "1.", "image_width must be a whole number of pixels"),
    ("1280", "2.", "camera_matrix must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]]"),
])
def test_opencv_import_validates_the_file(tmp_path, w, k22, says):
    f = tmp_path / "cam.yml"
    f.write_text(YML.format(w=w, k22=k22))
    out = tmp_path / "m.json"
    refused(kbref("import", f, "--from", "opencv", out), "cam.yml", says)
    assert not out.exists()


@pytest.mark.parametrize("content", ["not yaml at all {{{\n", "\x00\x01binary", "[1, 2, 3]\n"])
def test_opencv_import_of_a_non_filestorage_file(tmp_path, content):
    f = tmp_path / "junk.yml"
    f.write_bytes(content.encode())
    r = kbref("import", f, "--from", "opencv", tmp_path / "m.json")
    refused(r, "junk.yml")


@pytest.mark.parametrize("fu,w,h,says", [(300.0, 0, 0, "resolution"), (-300.0, 1280, 800, "must be > 0"),
                                         (300.0, 1280.5, 800, "whole numbers")])
def test_kalibr_import_validates_the_file(tmp_path, fu, w, h, says):
    f = tmp_path / "camchain.yaml"
    f.write_text(KALIBR.format(fu=fu, w=w, h=h))
    refused(kbref("import", f, "--from", "kalibr", tmp_path / "m.json"), "camchain.yaml", says)


def test_valid_imports_round_trip(tmp_path):
    f = tmp_path / "cam.yml"
    f.write_text(YML.format(w=1280, k22="1."))
    out = tmp_path / "m.json"
    r = kbref("import", f, "--from", "opencv", out)
    assert r.returncode == 0, r.stderr
    d = json.loads(out.read_text())
    assert d["model"] == "p9" and d["image_size"] == [1280, 800] and d["params"]["mu"] == 300.0


@pytest.mark.parametrize("model_json,extra,says", [
    ({"model": "banana", "params": {}}, [], "unknown model 'banana'"),
    ({"model": ["p6"], "params": {}}, [], "unknown model ['p6']"),
    (P6, ["--image-size", "-5", "-5"], "argument --image-size"),
    ({**P6, "params": {**P6["params"], "mu": -300}}, ["--image-size", "10", "10"], "params.mu: expected > 0"),
    ({"model": "delta8", "params": {"fx": -3, "fy": 3, "cx": 1, "cy": 1, "k1": 0, "k2": 0, "p1": 0, "p2": 0}},
     ["--image-size", "10", "10"], "params.fx: a focal length must be > 0"),
    ({"model": "delta8", "params": {"fx": "3", "fy": 3, "cx": 1, "cy": 1, "k1": 0, "k2": 0, "p1": 0, "p2": 0}},
     ["--image-size", "10", "10"], "params.fx: expected a finite number"),
    ({**P6, "image_size": [0, 800]}, [], "image size must be [W, H]"),
])
def test_export_validates_the_model(tmp_path, model_json, extra, says):
    f = tmp_path / "m.json"
    f.write_text(json.dumps(model_json))
    out = tmp_path / "cam.yml"
    refused(kbref("export", f, "--to", "opencv", out, *extra), says)
    assert not out.exists()


def test_a_minimal_p6_model_exports(tmp_path):
    f = tmp_path / "m.json"
    f.write_text(json.dumps(P6))
    r = kbref("export", f, "--to", "opencv", tmp_path / "cam.yml", "--image-size", "1280", "800")
    assert r.returncode == 0, r.stderr
    assert "camera_matrix" in (tmp_path / "cam.yml").read_text()


def test_export_does_not_follow_observations_into_a_device(tmp_path):
    # a result's "observations" field is read only as an observations file: /dev/zero is not one
    f = tmp_path / "m.json"
    f.write_text(json.dumps({**P6, "observations": "/dev/zero"}))
    r = subprocess.run([sys.executable, "-m", "kbref", "export", str(f), "--to", "opencv", str(tmp_path / "c.yml")],
                       capture_output=True, text=True, cwd=ROOT, timeout=60)
    refused(r, "pass --image-size")
