"""Convert the real fixtures (fixtures/real/*, copied from their sources with PROVENANCE.md)
into kbref-observations-1 files under fixtures/observations/.

``make fixtures`` (``python -m kbref.compare.common.fixture_import``) rewrites them;
tests/test_table2.py::test_committed_observations_equal_a_fresh_conversion checks that the
committed files equal a fresh conversion. Nominal
values (focal length, field of view) come from each fixtures/real/*/PROVENANCE.md; each
conversion's choices (pixel origin, units, split) are in its function's docstring below.
"""
from __future__ import annotations

import argparse
import math

import numpy as np

from kbref.io import atomic_write_json
from kbref.importers import (detect_chessboard, from_babelcalib, from_opencv, nominal_dict,
                             observations_dict)

from .experiments import OBSERVATIONS as OUT, ROOT

REAL = ROOT / "fixtures" / "real"


def heikkila() -> dict:
    """cademo.mat: 'cosmicar' (data3d, two planes, one view, r = 5 mm, 768×576, f = 8.5 mm on a
    6.2031 × 4.6515 mm CCD) and 'pulnix' (data1..3, planar, r = 15 mm, 512×512, f = 16 mm on
    4.3569 × 4.2496 mm). Pixel coordinates are taken as given (Heikkilä's origin at the top-left;
    a half-pixel offset would only shift u0, v0)."""
    import scipy.io as sio
    m = sio.loadmat(REAL / "heikkila-cademo" / "cademo.mat")
    d = m["data3d"]
    fx = 8.5 / (6.2031 / 768)
    half_diag = math.hypot(6.2031, 4.6515) / 2
    cos = observations_dict("heikkila-cosmicar", (768, 576), "circles", 5.0,
               nominal_dict("perspective", fx, round(math.degrees(math.atan(half_diag / 8.5)) + 5, 1)),
               [("data3d", d[:, :3], d[:, 3:5], m["snorm"])])
    fp = 16 / (4.3569 / 512)
    half_diag = math.hypot(4.3569, 4.2496) / 2
    pul = observations_dict("heikkila-pulnix", (512, 512), "circles", 15.0,
               nominal_dict("perspective", fp, round(math.degrees(math.atan(half_diag / 16)) + 5, 1)),
               [(f"data{i}", m[f"data{i}"][:, :3], m[f"data{i}"][:, 3:5]) for i in (1, 2, 3)])
    return {"heikkila-cosmicar": cos, "heikkila-pulnix": pul}


def opencv_jy() -> dict:
    """OpenCV's fisheye test data "calib-3_stereo_from_JY": 1280×800, 34 chessboard views per
    camera (8×6 corners, 24.4 mm; object points in metres). The lens is undocumented: the
    nominal values (equidistance, f = 500 px, θmax = 90°) are a rough guess, which Step 1 only
    needs to start from (the robustness study varies them: results/init_robustness.csv,
    tests/test_robustness.py)."""
    nominal = {"projection": "equidistance", "focal_length_px": 500.0, "theta_max_deg": 90.0}
    return {f"opencv-jy-{side}": from_opencv(REAL / "opencv-fisheye-jy" / "object.xml",
                                             REAL / "opencv-fisheye-jy" / f"{side}.xml", (1280, 800), nominal,
                                             f"opencv-jy-{side}")
            for side in ("left", "right")}


def babelcalib() -> dict:
    """BabelCalib's "ov_plane": 1280×800 fisheye-type camera, AprilTag checkerboard
    (22×22 corners, 7.5 mm), corners from the deltille detector (0-based pixels), with the
    dataset's own train (18) / test (7) split. The lens is undocumented: nominal equidistance,
    f = 400 px, θmax = 90° (rough; Step 1 only starts from it). Object points in mm."""
    nominal = {"projection": "equidistance", "focal_length_px": 400.0, "theta_max_deg": 90.0}
    return {"babelcalib-ov": from_babelcalib(REAL / "babelcalib-ov-plane", (1280, 800), nominal, "babelcalib-ov")}


def bouguet_provided() -> dict:
    """Bouguet's calib_example: 20 images, 640×480, 30 mm chessboard, corners after the
    toolbox's "recompute corners" step (corners_final.txt; (0, 0) = centre of the top-left pixel,
    as kbref). The lens is undocumented: nominal perspective, f = 640 px, θmax = 35° (rough)."""
    rows = [ln.split() for ln in (REAL / "bouguet-calib-example" / "corners_final.txt").read_text().splitlines()
            if ln.strip() and not ln.startswith("#")]
    views = {}
    for name, u, v, X, Y, Z in rows:
        views.setdefault(name, []).append([float(X), float(Y), float(Z), float(u), float(v)])
    order = sorted(views, key=lambda n: int(n.replace("Image", "").split(".")[0]))
    vs = [(n.split(".")[0], np.array(views[n])[:, :3], np.array(views[n])[:, 3:5]) for n in order]
    return {"bouguet-provided": observations_dict("bouguet-provided", (640, 480), "chessboard", None, nominal_dict("perspective", 640.0, 35.0), vs)}


def detect_bouguet(log=None):
    """Our own corners: OpenCV's cv2.findChessboardCornersSB on each TIFF (12×13 inner corners),
    then cv2.cornerSubPix (5×5 window, Bouguet's wintx = winty = 5). Object points are assigned
    from the detected grid (row-major, 30 mm); the board's origin may differ from the toolbox's,
    which only changes each view's pose. Returns (views, per-image comparison with the provided
    corners: nearest-neighbour distances)."""
    import cv2
    from kbref.synthetic import board_points
    provided = bouguet_provided()["bouguet-provided"]
    prov = {v["id"]: np.array(v["image_points"]) for v in provided["views"]}
    views, report = [], []
    for i in range(1, 21):
        name = f"Image{i}"
        img = cv2.imread(str(REAL / "bouguet-calib-example" / f"{name}.tif"), cv2.IMREAD_GRAYSCALE)
        c, shape, _ = detect_chessboard(img, (12, 13), also_transposed=True)       # the sector-based detector only, as the fixture was made
        if c is None:
            report.append((name, None, None, "not detected"))
            continue
        views.append((name, board_points(shape, 30.0), c))
        d = np.min(np.linalg.norm(c[:, None, :] - prov[name][None, :, :], axis=2), axis=1)
        report.append((name, float(np.median(d)), float(d.max()), "ok"))
    return views, report


def bouguet_detected() -> dict:
    views, _ = detect_bouguet()
    return {"bouguet-detected": observations_dict("bouguet-detected", (640, 480), "chessboard", None, nominal_dict("perspective", 640.0, 35.0), views)}


CONVERTERS = [heikkila, opencv_jy, babelcalib, bouguet_provided, bouguet_detected]


def convert_all() -> dict:
    out = {}
    for fn in CONVERTERS:
        out.update(fn())
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m kbref.compare.common.fixture_import")
    ap.parse_args(argv)
    for name, obs in convert_all().items():
        path = OUT / f"{name}.json"
        atomic_write_json(path, obs)
        print(f"wrote {path}: {len(obs['views'])} view(s), {sum(len(v['image_points']) for v in obs['views'])} points")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

