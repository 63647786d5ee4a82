"""Issue #31's malformed importer inputs: each was an internal error (exit 70) or, for a BabelCalib
node id −1, a silently wrong calibration (the board's last node). Now one line naming the file and
the line or variable, exit 2, no output."""
import shutil
import subprocess
import sys

import numpy as np
import pytest

from tests.conftest import ROOT

REAL = ROOT / "fixtures" / "real"


def kbref(*args):
    return subprocess.run([sys.executable, "-m", "kbref", *map(str, args)], capture_output=True, text=True, cwd=ROOT)


def _refused(r, says, out):
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and says in r.stderr and "Traceback" not in r.stderr, \
        (r.returncode, r.stderr)
    assert not out.exists()


@pytest.mark.parametrize("body,says", [
    ("<image_0>1 2 three 4 5 6</image_0>", "a sequence of numbers and text mixed"),
    ("<image_0><data>1 2 3</data></image_0>", "OpenCV cannot read it as a matrix or a sequence of numbers"),
    ("<image_0>1 2 3 4</image_0>", "a positive multiple of 3"),
])
def test_opencv_xml_that_is_not_a_point_list(tmp_path, body, says):
    obj = tmp_path / "object.xml"
    obj.write_text(f"<?xml version=\"1.0\"?>\n<opencv_storage>\n{body}\n</opencv_storage>\n")
    out = tmp_path / "obs.json"
    r = kbref("observations", "opencv-xml", obj, REAL / "opencv-fisheye-jy" / "left.xml", "--image-size", 1280, 800,
              "--out", out)
    _refused(r, says, out)


def _babelcalib(tmp_path):
    d = tmp_path / "bc"
    shutil.copytree(REAL / "babelcalib-ov-plane", d)
    return d


@pytest.mark.parametrize("edit,says", [
    ("truncate", "the file ends after"),
    ("binary", "not UTF-8 text"),
    ("text", "expected comma-separated numbers"),
])
def test_a_broken_babelcalib_target_file(tmp_path, edit, says):
    d = _babelcalib(tmp_path)
    dsc = next(d.glob("*.dsc"))
    lines = dsc.read_text().splitlines()
    if edit == "truncate":
        dsc.write_text("\n".join(lines[:len(lines) // 2]) + "\n")
    elif edit == "binary":
        dsc.write_bytes(b"\x00\xff\xfe" * 100)
    else:
        i = next(k for k, ln in enumerate(lines) if ln.count(",") >= 5)
        lines[i] = "a,b,c,d,e,f"
        dsc.write_text("\n".join(lines) + "\n")
    out = tmp_path / "obs.json"
    _refused(kbref("observations", "babelcalib", d, "--image-size", 1280, 800, "--out", out), says, out)


@pytest.mark.parametrize("node,says", [("-1", "node id -1 is not a node of board 0"),
                                       ("99999", "node id 99999 is not a node"), ("x", "comma-separated numbers")])
def test_a_babelcalib_corner_of_no_node(tmp_path, node, says):
    d = _babelcalib(tmp_path)
    f = sorted((d / "corners" / "train").glob("*.orpc"))[0]
    lines = f.read_text().splitlines()
    cells = lines[7].split(",")
    cells[1] = node
    lines[7] = ",".join(cells)
    f.write_text("\n".join(lines) + "\n")
    out = tmp_path / "obs.json"
    _refused(kbref("observations", "babelcalib", d, "--image-size", 1280, 800, "--out", out), says, out)


@pytest.mark.parametrize("n_ima,says", [(-3, "n_ima must be a whole number"), (np.nan, "n_ima must be a whole number"),
                                        ("five", "n_ima must be a number"), (10 ** 9, "n_ima must be a whole number")])
def test_a_bouguet_file_with_a_bad_image_count(tmp_path, n_ima, says):
    import scipy.io as sio
    m = {"n_ima": n_ima, "nx": 640, "ny": 480, "x_1": np.ones((2, 4)), "X_1": np.ones((3, 4))}
    f = tmp_path / "calib_data.mat"
    sio.savemat(f, m)
    out = tmp_path / "obs.json"
    _refused(kbref("observations", "bouguet", f, "--out", out), says, out)


@pytest.mark.parametrize("x,says", [("corners", "must be numeric arrays"),
                                    (np.array([[1.0, np.nan, 3, 4], [1, 2, 3, 4]]), "NaN or infinite")])
def test_a_bouguet_file_with_bad_corners(tmp_path, x, says):
    import scipy.io as sio
    X = np.array([[0.0, 30, 0, 30], [0, 0, 30, 30], [0, 0, 0, 0]])
    f = tmp_path / "calib_data.mat"
    sio.savemat(f, {"n_ima": 1, "nx": 640, "ny": 480, "x_1": x, "X_1": X})
    out = tmp_path / "obs.json"
    _refused(kbref("observations", "bouguet", f, "--out", out), says, out)


@pytest.mark.slow
def test_an_image_too_large_for_the_detectors_is_refused(tmp_path):
    # issue #31: a 20000 × 20000 image ran the chessboard detectors for minutes (killed at 120 s here)
    import cv2
    img = np.zeros((20000, 20000), np.uint8)
    img[::50] = 255
    f = tmp_path / "huge.png"
    cv2.imwrite(str(f), img)
    del img
    out = tmp_path / "obs.json"
    r = kbref("observations", "images", f, "--board", "9x6", "--spacing", 1, "--out", out)
    _refused(r, "400 megapixels, above the 150", out)
