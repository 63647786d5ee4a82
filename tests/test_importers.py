"""The corner-data importers (``kbref observations``) on rendered chessboard images whose truth is
known: mrgingham's corners.vnl (Debian's mrgingham, run here) and OpenCV's detector through the
images importer. Expected values: the true projections of the board's corners (mathematics:
the renderer's camera and poses), against which each detector's corners are measured."""
import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from kbref import compute
from kbref import backward, forward, geometry, params as P, synthetic
from tests.conftest import ROOT

CAM = P.Params.from_named(k1=1.0, k2=-0.04, k3=0.001, mu=350.0, mv=351.0, u0=319.5, v0=239.5)
CORNERS, SPACING = (10, 10), 0.03


def kbref(*args):
    return subprocess.run([sys.executable, "-m", "kbref", *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT)


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy import ndimage
    d = tmp_path_factory.mktemp("boards")
    rng = np.random.default_rng(0)
    truth = {}
    for k in range(8):
        c = np.array([rng.uniform(-0.15, 0.15), rng.uniform(-0.1, 0.1), rng.uniform(0.35, 0.5)])
        w = rng.uniform(-0.5, 0.5, 3) * np.array([1, 1, 0.3])
        R = geometry.rotation_matrix(w)
        t = c - R @ np.array([4.5 * SPACING, 4.5 * SPACING, 0])
        g = synthetic.render_chessboard(lambda uv: backward.ray(*compute.backproject(uv, CAM, 1.4, exact=True)),
                                        R, t, CORNERS, SPACING, (640, 480), supersample=6)
        g = ndimage.gaussian_filter(g, 1.0)               # blurred by σ = 1 px, as Section 5.3's synthetic images
        plt.imsave(d / f"view{k}.png", np.clip(np.round(20 + 215 * g), 0, 255).astype(np.uint8), cmap="gray",
                   vmin=0, vmax=255)
        truth[f"view{k}"] = compute.project(synthetic.board_points(CORNERS, SPACING) @ R.T + t, CAM)
    return d, truth


def _errors(obs_file, truth):
    d = json.loads(obs_file.read_text())
    e = []
    for v in d["views"]:
        m, tr = np.array(v["image_points"]), truth[v["id"]]
        j = np.linalg.norm(m[:, None] - tr[None], axis=2).argmin(1)      # detectors may start the grid at any corner
        e.append(m - tr[j])
    return np.concatenate(e), len(d["views"])


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("mrgingham") is None, reason="Debian's mrgingham is installed by make setup")
def test_mrgingham_and_opencv_corners_import_with_kbrefs_pixel_convention(rendered, tmp_path):
    d, truth = rendered
    vnl = tmp_path / "corners.vnl"
    vnl.write_text(subprocess.run(["mrgingham", "--gridn", "10", *sorted(map(str, d.glob("*.png")))],
                                  capture_output=True, text=True, check=True).stdout)
    common = ["--board", "10x10", "--spacing", SPACING, "--nominal", "equidistance:350:80"]
    assert kbref("observations", "mrgingham", vnl, *common, "--image-size", 640, 480, "--out", tmp_path / "mg.json").returncode == 0
    r = kbref("observations", "images", *sorted(d.glob("*.png")), *common, "--out", tmp_path / "cv.json")
    assert r.returncode == 0, r.stderr
    # issue #27: mrgingham writes the images in the order its threads finish; the same corners.vnl
    # with its images' blocks shuffled gives the same observations (views by file name)
    import random
    lines = vnl.read_text().splitlines()
    head, body = [ln for ln in lines if ln.startswith("#")], [ln for ln in lines if not ln.startswith("#")]
    blocks = {}
    for ln in body:
        blocks.setdefault(ln.split()[0], []).append(ln)
    names = list(blocks)
    random.Random(1).shuffle(names)
    shuffled = tmp_path / "shuffled.vnl"
    shuffled.write_text("\n".join(head + [ln for n in names for ln in blocks[n]]) + "\n")
    assert names != list(blocks)
    assert kbref("observations", "mrgingham", shuffled, *common, "--image-size", 640, 480, "--name", "corners",
                 "--out", tmp_path / "mg2.json").returncode == 0
    assert (tmp_path / "mg2.json").read_text() == (tmp_path / "mg.json").read_text()
    # measured on these images: mrgingham's corners err by 0.062 px RMS, OpenCV's by 0.041 px, so p9
    # fits to them end 0.060 and 0.040 px apart from each other (not within 0.01 px: the detectors differ).
    # The bounds below are those measurements with ~60 % margin: a regression guard on the importers'
    # geometry, not a property of the detectors.
    for name, worst_rms in (("mg", 0.1), ("cv", 0.07)):
        e, n_views = _errors(tmp_path / f"{name}.json", truth)
        # no half-pixel shift: both put (0, 0) at the centre of the top-left pixel, as kbref does
        assert np.abs(e.mean(axis=0)).max() < 0.03, (name, e.mean(axis=0))
        rms = np.sqrt((e ** 2).sum(1).mean())
        assert rms < worst_rms and n_views == 8, (name, rms, n_views)
        # a p9 calibration of the detections fits to about the detector's own error: at most that
        # error (mathematics: the true camera with the true poses already has cost rms²; the 5 %
        # is the slack of the nearest-corner matching above), and not far below it (the fit has
        # 9 + 6·8 unknowns against 1,600 coordinates, so it can absorb only a small part)
        c = kbref("calibrate", tmp_path / f"{name}.json", "--model", "p9", "--out", tmp_path / f"{name}.p9.json")
        assert c.returncode == 0, c.stderr
        fit = json.loads((tmp_path / f"{name}.p9.json").read_text())["rms_px"]
        assert 0.5 * rms < fit <= rms * 1.05, (name, fit, rms)
    # issue #27 (in place of #15's "the same RMS within 0.01 px", wrong for two detectors of different
    # accuracy): the two calibrations agree within their predicted uncertainty, each of mu, mv, u0, v0
    # within 3 combined σ (the σ from each result's covariance, σ̂ its own noise estimate)
    mg, cv = (json.loads((tmp_path / f"{n}.p9.json").read_text()) for n in ("mg", "cv"))
    for k in ("mu", "mv", "u0", "v0"):
        both = np.hypot(mg["param_std"][k], cv["param_std"][k])
        assert abs(mg["params"][k] - cv["params"][k]) <= 3 * both, (k, mg["params"][k], cv["params"][k], both)


@pytest.mark.parametrize("fixture,args", [
    ("babelcalib-ov", ["babelcalib", "fixtures/real/babelcalib-ov-plane", "--nominal", "equidistance:400:90"]),
    ("opencv-jy-left", ["opencv-xml", "fixtures/real/opencv-fisheye-jy/object.xml",
                        "fixtures/real/opencv-fisheye-jy/left.xml", "--nominal", "equidistance:500:90"]),
])
def test_importers_reproduce_the_shipped_observations(tmp_path, fixture, args):
    # the committed fixtures/observations/*.json (made by `make fixtures`) are what the importers give
    out = tmp_path / "obs.json"
    r = kbref("observations", *[str(ROOT / a) if a.startswith("fixtures/") else a for a in args],
              "--image-size", 1280, 800, "--name", fixture, "--out", out)
    assert r.returncode == 0, r.stderr
    assert json.loads(out.read_text()) == json.loads((ROOT / "fixtures" / "observations" / f"{fixture}.json").read_text())


def test_bouguet_matlab_corner_file(tmp_path):
    # Bouguet's calib_data.mat read as its PROVENANCE.md says (scipy.io.loadmat: x_i 2 × N pixels,
    # X_i 3 × N mm, (0, 0) the centre of the upper-left pixel): the importer gives exactly those
    # arrays. Against the toolbox's recomputed corners (corners_final.txt → bouguet-provided.json)
    # 17 images agree within 0.01 px; images 16, 18 and 19 were stored before the recomputation
    # and differ by 5-8 px, which a p9 calibration's per-view RMS shows.
    import scipy.io as sio
    mat = ROOT / "fixtures" / "real" / "bouguet-calib-example" / "calib_data.mat"
    out = tmp_path / "bq.json"
    r = kbref("observations", "bouguet", mat, "--out", out)
    assert r.returncode == 0, r.stderr
    d = json.loads(out.read_text())
    m = sio.loadmat(mat)
    assert d["image_size"] == [640, 480] and d["nominal"] is None and len(d["views"]) == 20
    for v in d["views"]:
        i = int(v["id"].replace("Image", ""))
        assert np.array_equal(np.array(v["image_points"]), m[f"x_{i}"].T)
        assert np.array_equal(np.array(v["object_points"]), m[f"X_{i}"].T)
    final = {v["id"]: np.array(v["image_points"])
             for v in json.loads((ROOT / "fixtures" / "observations" / "bouguet-provided.json").read_text())["views"]}
    diff = {v["id"]: np.abs(np.array(v["image_points"]) - final[v["id"]]).max() for v in d["views"]}
    assert {k for k, x in diff.items() if x > 0.01} == {"Image16", "Image18", "Image19"}
    assert min(diff[k] for k in ("Image16", "Image18", "Image19")) > 5
    c = kbref("calibrate", out, "--model", "p9", "--out", tmp_path / "p9.json")     # no nominal: estimated
    assert c.returncode == 0, c.stderr
    per = {v["id"]: v["rms_px"] for v in json.loads((tmp_path / "p9.json").read_text())["per_view"]}
    worst = sorted(per, key=per.get)[-3:]
    assert set(worst) == {"Image16", "Image18", "Image19"}
    r = kbref("observations", "bouguet", ROOT / "fixtures" / "observations" / "opencv-jy-left.json", "--out", tmp_path / "x.json")
    assert r.returncode == 2 and "not a MATLAB .mat file" in r.stderr and not (tmp_path / "x.json").exists()


@pytest.mark.parametrize("ext", ["xml", "yml", "json"])
@pytest.mark.parametrize("form", ["named", "sequence", "rows"])
def test_opencv_filestorage_in_every_form_cv2_writes(tmp_path, ext, form):
    # issue #27: `kbref observations opencv` reads what cv2.FileStorage writes — XML, YAML, JSON; one
    # opencv-matrix per view under its own name, a sequence of matrices, or (rows) a sequence of
    # point sequences — through cv2.FileStorage itself; the expected values are JY left's fixture,
    # whose points these files are written from (float64: exact)
    import cv2
    import json
    import subprocess
    import sys
    fx = json.loads((ROOT / "fixtures" / "observations" / "opencv-jy-left.json").read_text())
    views = fx["views"][:5]
    files = {}
    for what, key, cols in (("object", "object_points", 3), ("image", "image_points", 2)):
        f = tmp_path / f"{what}.{ext}"
        fs = cv2.FileStorage(str(f), cv2.FILE_STORAGE_WRITE)
        if form == "named":
            for v in views:
                fs.write(v["id"], np.array(v[key], float).reshape(-1, 1, cols))      # Point3d/2d vectors
        elif form == "sequence":
            fs.startWriteStruct("points", cv2.FileNode_SEQ)
            for v in views:
                fs.write("", np.array(v[key], float))
            fs.endWriteStruct()
        else:
            for v in views:
                fs.startWriteStruct(v["id"], cv2.FileNode_SEQ)
                for pt in v[key]:
                    fs.startWriteStruct("", cv2.FileNode_SEQ | cv2.FileNode_FLOW)
                    for x in pt:
                        fs.write("", float(x))
                    fs.endWriteStruct()
                fs.endWriteStruct()
        fs.write("image_width", 1280)                                 # other entries are not points
        fs.release()
        files[what] = f
    out = tmp_path / "obs.json"
    r = subprocess.run([sys.executable, "-m", "kbref", "observations", "opencv", files["object"], files["image"],
                        "--image-size", "1280", "800", "--out", out], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    got = json.loads(out.read_text())["views"]
    assert len(got) == len(views)
    for g, v in zip(got, views):
        assert g["object_points"] == v["object_points"] and g["image_points"] == v["image_points"]
        assert form == "sequence" or g["id"] == v["id"]


def test_a_babelcalib_target_of_several_boards_becomes_one_3d_target(tmp_path):
    # issue #27: a BabelCalib cube (three boards, their poses in the .tp file) was refused ("object_points
    # repeats an earlier point": the boards' own coordinates, without their poses). Written here in
    # BabelCalib's formats from a known cube — board 0 the face z = −h, board 1 y = −h, board 2 x = −h —
    # it imports as that cube (the expected points, built face by face) and calibrates to the noise
    from kbref import compute, geometry, vectors
    p, tm = vectors.lens_params("fisheye180", "p9")
    h = 15.0                                                            # cm, as BabelCalib's files
    g = (np.arange(8) - 3.5) * 3.0
    a, b = (m.ravel() for m in np.meshgrid(g, g))
    board = np.column_stack([a, b, np.zeros_like(a)])
    poses = {0: (np.eye(3), [0, 0, -h]),
             1: (np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float), [0, -h, 0]),
             2: (np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0]], float), [-h, 0, 0])}
    faces = {0: np.column_stack([a, b, np.full_like(a, -h)]), 1: np.column_stack([a, np.full_like(a, -h), b]),
             2: np.column_stack([np.full_like(a, -h), a, b])}
    for k, (R, t) in poses.items():                                     # the poses do place each face
        np.testing.assert_allclose(board @ R.T + t, faces[k], atol=1e-12)
    d = tmp_path / "cube"
    (d / "corners" / "train").mkdir(parents=True)
    (d / "corners" / "test").mkdir()
    dsc = []
    for k in poses:
        dsc += [f"{k},9,9,3.000000", "t25h7,2.000000"] + [f"-1,{i},9,{x:.6f},{y:.6f},0.000000" for i, (x, y, _) in enumerate(board)]
    (d / "cube.dsc").write_text("\n".join(dsc) + "\n")
    (d / "cube.tp").write_text("".join(f"{k}\n" + "\n".join(" ".join(f"{x:g}" for x in row) for row in
                                                              np.column_stack([R, t])) + "\n" for k, (R, t) in poses.items()))
    X = np.vstack([faces[k] for k in poses]) * 10                       # mm: the importer's scale
    ids = [(k, i) for k in poses for i in range(len(board))]
    rng = np.random.default_rng(1)
    corner = np.array([-1.0, -1.0, -1.0]) / np.sqrt(3)
    axis = np.cross(corner, [0, 0, -1.0])
    Rc = geometry.rotation_matrix(axis / np.linalg.norm(axis) * np.arccos(corner @ [0, 0, -1.0]))
    cams = [(geometry.rotation_vector(geometry.rotation_matrix(rng.uniform(-0.4, 0.4, 3)) @ Rc),
             np.array([rng.uniform(-300, 300), rng.uniform(-300, 300), 600.0])) for _ in range(6)]
    for j, (w, t) in enumerate(cams):
        Xc = X @ geometry.rotation_matrix(w).T + t
        uv = compute.project(Xc, p) + rng.normal(0, 0.2, (len(X), 2))
        rows = [f"{k},{i},1,{u:.6f},{v:.6f}" for (k, i), (u, v) in zip(ids, uv)]
        (d / "corners" / "train" / f"v{j}.orpc").write_text(
            f"filename: v{j}.png\nwidth: 1280\nheight: 960\nnum_corners: {len(rows)}\nencoding: ascii\n" + "\n".join(rows) + "\n")
    out = tmp_path / "obs.json"
    r = kbref("observations", "babelcalib", d, "--image-size", 1280, 960, "--out", out)
    assert r.returncode == 0, r.stderr
    views = json.loads(out.read_text())["views"]
    assert len(views) == 6
    np.testing.assert_allclose(np.array(views[0]["object_points"]), X, atol=1e-9)
    c = kbref("calibrate", out, "--model", "p9", "--out", tmp_path / "r.json")
    assert c.returncode == 0, c.stderr
    rms = json.loads((tmp_path / "r.json").read_text())["rms_px"]
    assert abs(rms / (0.2 * np.sqrt(2)) - 1) < 0.03, rms


def test_charuco_renders_are_found_without_opencvs_half_pixel_bias(tmp_path):
    # issue #27: ChArUco boards (cv2.aruco). A board drawn by OpenCV (square edges on pixel boundaries:
    # its inner corners at the half-integer pixel positions read off the drawing here) is warped by a
    # known homography into three views; the imported corners sit on the warped truth (no +0.5 px bias:
    # OpenCV 4.10's CharucoDetector returns its corners half a pixel off, kbref refines them again) and
    # their object points are the board's corners of the same ids
    import cv2
    board = cv2.aruco.CharucoBoard((7, 5), 0.04, 0.03, cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50))
    src = board.generateImage((700, 500), marginSize=20)
    row, col = src[110], src[:, 60]
    x0 = np.flatnonzero(np.diff(row[100:140].astype(int)))[0] + 100 + 0.5      # the first vertical edge
    y0 = np.flatnonzero(np.diff(col[100:140].astype(int)))[0] + 100 + 0.5
    sq = min(660 / 7, 460 / 5)
    ij = np.array([[i, j] for j in range(4) for i in range(6)], float)
    corners_src = np.column_stack([x0 + sq * ij[:, 0], y0 + sq * ij[:, 1]])
    rng = np.random.default_rng(0)
    truth, files = {}, []
    for k in range(3):
        dst = np.float32([[100, 80], [860, 60], [880, 650], [90, 640]]) + rng.uniform(-60, 60, (4, 2)).astype(np.float32)
        H = cv2.getPerspectiveTransform(np.float32([[0, 0], [699, 0], [699, 499], [0, 499]]), dst)
        img = cv2.GaussianBlur(cv2.warpPerspective(src, H, (960, 720), flags=cv2.INTER_LINEAR, borderValue=255), (0, 0), 0.7)
        f = tmp_path / f"charuco{k}.png"
        cv2.imwrite(str(f), img)
        files.append(f)
        q = np.column_stack([corners_src, np.ones(len(corners_src))]) @ H.T
        truth[f"charuco{k}"] = q[:, :2] / q[:, 2:]
    out = tmp_path / "obs.json"
    r = kbref("observations", "images", *files, "--charuco", "--board", "7x5", "--spacing", 0.04, "--marker-size", 0.03,
              "--nominal", "perspective:800:40", "--out", out)
    assert r.returncode == 0, r.stderr
    d = json.loads(out.read_text())
    assert [n["detector"] for n in d["import_notes"]["images"]] == ["charuco"] * 3
    errors = []
    for v in d["views"]:
        X = np.array(v["object_points"])
        idx = np.round(X[:, 0] / 0.04).astype(int) - 1 + 6 * (np.round(X[:, 1] / 0.04).astype(int) - 1)
        errors.append(np.array(v["image_points"]) - truth[v["id"]][idx])
    e = np.concatenate(errors)
    assert len(e) == 72 and np.abs(e.mean(axis=0)).max() < 0.03 and np.sqrt((e ** 2).sum(1).mean()) < 0.1, e.mean(axis=0)


def test_each_chessboard_detector_alone_and_the_per_image_notes(rendered, tmp_path):
    # issue #27: --detector picks one of the detectors the default tries in order; each finds these
    # rendered boards to the truth's 0.1 px, and the observations' import_notes say which found each
    d, truth = rendered
    for det in ("sb", "sb-exhaustive", "classic"):
        out = tmp_path / f"{det}.json"
        r = kbref("observations", "images", *sorted(d.glob("*.png")), "--board", "10x10", "--spacing", SPACING,
                  "--nominal", "equidistance:350:80", "--detector", det, "--out", out)
        assert r.returncode == 0, r.stderr
        notes = json.loads(out.read_text())["import_notes"]["images"]
        assert len(notes) == 8 and all(n["found"] and n["detector"] == det and n["corners"] == 100 for n in notes)
        e, n_views = _errors(out, truth)
        assert n_views == 8 and np.sqrt((e ** 2).sum(1).mean()) < 0.1, (det, np.sqrt((e ** 2).sum(1).mean()))


@pytest.mark.slow
def test_circle_grid_images_calibrate_to_the_rendering_camera(tmp_path):
    """Issue #27: circle grids. Rendered dark circles (radius 0.3 of their spacing, area-exact
    supersampling: synthetic.render_circles) in 8 views through CAM; `kbref observations images
    --circle-grid` finds them with cv2.findCirclesGrid, writes a 'circles' target with the radius,
    and a p9 calibration with the centroid correction (Section 4.2) recovers CAM: the focal lengths
    and principal point within 3 σ of its own covariance (mathematics: the renderer's camera)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy import ndimage
    grid, s, radius = (7, 6), 0.03, 0.009
    from kbref.importers import circle_grid_points
    X = circle_grid_points(grid, s)
    rng = np.random.default_rng(5)
    for k in range(8):
        c = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.07, 0.07), rng.uniform(0.3, 0.42)])
        w = rng.uniform(-0.5, 0.5, 3) * np.array([1, 1, 0.3])
        R = geometry.rotation_matrix(w)
        t = c - R @ X.mean(axis=0)
        frac = synthetic.render_circles(lambda uv: backward.ray(*compute.backproject(uv, CAM, 1.4, exact=True)),
                                        R, t, X[:, :2], radius, (640, 480), supersample=6)
        g = ndimage.gaussian_filter(1.0 - frac, 0.7)
        plt.imsave(tmp_path / f"view{k}.png", np.clip(np.round(20 + 215 * g), 0, 255).astype(np.uint8), cmap="gray",
                   vmin=0, vmax=255)
    out = tmp_path / "obs.json"
    r = kbref("observations", "images", *sorted(tmp_path.glob("view*.png")), "--board", "7x6", "--spacing", s,
              "--circle-grid", "--circle-radius", radius, "--nominal", "equidistance:350:80", "--out", out)
    assert r.returncode == 0, r.stderr
    d = json.loads(out.read_text())
    assert d["target"] == {"type": "circles", "circle_radius": radius} and len(d["views"]) >= 6, r.stderr
    c = kbref("calibrate", out, "--model", "p9", "--out", tmp_path / "p9.json")
    assert c.returncode == 0, c.stderr
    fit = json.loads((tmp_path / "p9.json").read_text())
    assert fit["centroid_correction"] is True
    for k in ("mu", "mv", "u0", "v0"):
        truth = getattr(CAM, k) * (CAM.k[0] / fit["params"]["k1"] if k in ("mu", "mv") else 1.0)
        assert abs(fit["params"][k] - truth) <= 3 * fit["param_std"][k] + 1e-9, (k, fit["params"][k], truth, fit["param_std"][k])
    # and a circle-grid option outside its format is refused in one line
    r = kbref("observations", "mrgingham", out, "--board", "7x6", "--spacing", s, "--circle-grid", "--image-size", 640, 480,
              "--out", tmp_path / "x.json")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--circle-grid" in r.stderr


def _edge_scenes(n_wanted):
    """Boards near the rim of a 180°-class fisheye (θ 50–88°, 0.12–0.3 away, facing the camera then
    tilted), blurred, vignetted and noisy, whole in the image: the scene generator of the detector
    study below. Yields (index, image-maker, true corners) for accepted scenes; drawing the random
    numbers of every scene but rendering only when asked keeps the sequence the same."""
    from scipy import ndimage
    cam = P.Params.from_named(k1=1.0, k2=-0.04, k3=0.001, mu=285.0, mv=285.0, u0=319.5, v0=239.5)
    rng = np.random.default_rng(2)
    S = 0.02
    X = synthetic.board_points((7, 6), S)
    ctr = X.mean(0)
    u, v = np.meshgrid(np.arange(640.), np.arange(480.))
    vig = 1 - 0.5 * (np.hypot(u - 319.5, v - 239.5) / 400) ** 2
    k = 0
    while k < n_wanted:
        th, ph, d = np.radians(rng.uniform(50, 88)), rng.uniform(-np.pi, np.pi), rng.uniform(0.12, 0.3)
        c = d * np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
        z = -c / np.linalg.norm(c)
        x = np.cross([0, 0, 1.0], z)
        x /= np.linalg.norm(x)
        R = np.column_stack([x, np.cross(z, x), z]) @ geometry.rotation_matrix(rng.uniform(-0.7, 0.7, 3) * [1, 1, 0.5])
        t = c - R @ ctr
        m = compute.project(X @ R.T + t, cam)
        if not (np.all(m > 8) and np.all(m[:, 0] < 632) and np.all(m[:, 1] < 472)):
            continue
        k += 1
        blur, lo, hi = rng.uniform(0.8, 2.0), rng.uniform(30, 80), rng.uniform(110, 200)
        noise = rng.normal(0, 2, (480, 640))

        def make(R=R, t=t, blur=blur, lo=lo, hi=hi, noise=noise):
            g = synthetic.render_chessboard(lambda uv: backward.ray(*compute.backproject(uv, cam, 1.6, exact=True)),
                                            R, t, (7, 6), S, (640, 480), supersample=4)
            g = ndimage.gaussian_filter(g, blur)
            return np.clip(np.round((lo + (hi - lo) * g) * vig + noise), 0, 255).astype(np.uint8)
        yield k, make, m


@pytest.mark.slow
def test_a_board_at_the_fisheye_rim_that_sb_misses_is_found_by_the_fallback():
    """Issue #27: in 60 rendered rim scenes (seed 2) findChessboardCornersSB found 56 and the classic
    detector 52; scene 45 is one SB misses, with and without its exhaustive flags, and the classic
    detector with adaptive threshold finds. The chain (importers.DETECTORS) returns it, and its
    corners are the true ones (the renderer's camera: mathematics): each within half a pixel of its
    own true corner, a tenth of the distance to the nearest other corner at most."""
    from kbref.importers import DETECTORS, detect_chessboard
    for k, make, truth in _edge_scenes(45):
        if k != 45:
            continue
        img = make()
        for det in ("sb", "sb-exhaustive"):
            assert detect_chessboard(img, (7, 6), detectors=(det,))[0] is None, det
        c, _, det = detect_chessboard(img, (7, 6), detectors=DETECTORS)
        assert det == "classic" and c is not None and len(c) == 42
        dist = np.linalg.norm(c[:, None] - truth[None], axis=2)
        err = dist.min(axis=1)                                                 # either corner order
        gap = np.sort(np.linalg.norm(truth[:, None] - truth[None], axis=2), axis=1)[:, 1].min()
        assert err.max() < min(0.5, gap / 10), (err.max(), gap)
        assert len(set(dist.argmin(axis=1))) == 42                             # every true corner, once
