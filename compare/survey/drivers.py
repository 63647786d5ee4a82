"""The conformance survey's drivers: third-party Kannala–Brandt (KB4) implementations run on the
conformance files, each driven as its documentation says. NOT IN PAPER.

Runs under ``.venv-survey`` (``make survey``: numpy ≥ 2 and the libraries from PyPI), so it
imports nothing from reference/ or the rest of compare/: only json, numpy and the library. It
reads the KB4-convention files (``fixtures/conformance/*_kb4.json``: fx, fy, cx, cy, k1..k4,
pixel (0, 0) at the centre of the top-left pixel), and writes, per implementation,
``OUT/<implementation>/<stem>.pixels.csv`` and ``<stem>.backward_exact.csv`` in the form
``kbref check`` reads (``unsupported`` where the library refuses an input or its API cannot
express it), and ``OUT/versions.json``. Grading is done by compare/studies/survey.py in .venv.

One adapter per library, one contract: ``forward(c, X) → (N, 2)`` pixels with NaN rows for
"refused"; ``backward(c, uv, theta_max) → (N, 2)`` θ, φ (or ``None``: the library has no
unprojection); ``NOTES`` (conventions and API facts the survey reports), ``REPRO`` (the few
lines a reader can run to see one row: templates filled with a file's parameters and one input).
"""
from __future__ import annotations

import argparse
import json
import sys
import traceback
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
CONFORMANCE = ROOT / "fixtures" / "conformance"


def _theta_phi_from_ray(ray):
    ray = np.asarray(ray, float)
    return np.stack([np.arctan2(np.hypot(ray[:, 0], ray[:, 1]), ray[:, 2]), np.arctan2(ray[:, 1], ray[:, 0])], -1)


def theta_phi_from_plane(xy):
    """A point (x, y) on the plane Z = 1 → θ = atan(√(x² + y²)), φ: such APIs cannot return θ ≥ 90°."""
    xy = np.asarray(xy, float)
    return np.stack([np.arctan(np.hypot(xy[:, 0], xy[:, 1])), np.arctan2(xy[:, 1], xy[:, 0])], -1)


def _plane(X):
    """(X/Z, Y/Z) for Z > 0; NaN rows where the ray has no point on the plane Z = 1 (Z ≤ 0)."""
    X = np.asarray(X, float)
    out = np.full((len(X), 2), np.nan)
    front = X[:, 2] > 0
    out[front] = X[front, :2] / X[front, 2:3]
    return out, front


class GTSAM:
    name = "gtsam"
    api = "gtsam.Cal3Fisheye(fx, fy, s=0, u0, v0, k1..k4): uncalibrate(x/z, y/z), calibrate(pixel)"
    NOTES = ("takes and returns points on the plane Z = 1: rays at or beyond 90° cannot be expressed "
             "(forward rows with Z <= 0 are unsupported; backward returns θ < 90° for every pixel)")
    REPRO = {"setup": "import gtsam, numpy as np\n"
                      "K = gtsam.Cal3Fisheye({fx!r}, {fy!r}, 0.0, {cx!r}, {cy!r}, {k1!r}, {k2!r}, {k3!r}, {k4!r})",
             "forward": "print(K.uncalibrate(np.array([{X!r} / {Z!r}, {Y!r} / {Z!r}])))",
             "backward": "x, y = K.calibrate(np.array([{u!r}, {v!r}]))\n"
                         "print(np.arctan(np.hypot(x, y)), np.arctan2(y, x))   # θ, φ"}

    @staticmethod
    def version():
        import gtsam
        return getattr(gtsam, "__version__", None) or _dist_version("gtsam")

    @staticmethod
    def _cal(c):
        import gtsam
        return gtsam.Cal3Fisheye(c["fx"], c["fy"], 0.0, c["cx"], c["cy"], c["k1"], c["k2"], c["k3"], c["k4"])

    @classmethod
    def forward(cls, c, X):
        K = cls._cal(c)
        xy, front = _plane(X)
        out = np.full_like(xy, np.nan)
        for i in np.flatnonzero(front):
            out[i] = K.uncalibrate(xy[i])
        return out

    @classmethod
    def backward(cls, c, uv, theta_max):
        K = cls._cal(c)
        out = np.full((len(uv), 2), np.nan)
        for i, q in enumerate(np.asarray(uv, float)):
            try:
                out[i] = K.calibrate(q)
            except RuntimeError:                           # GTSAM raises when its iteration fails
                pass
        ok = np.isfinite(out[:, 0])
        tp = np.full_like(out, np.nan)
        tp[ok] = theta_phi_from_plane(out[ok])
        return tp


class COLMAP:
    name = "pycolmap"
    api = "pycolmap.Camera(model='OPENCV_FISHEYE'): img_from_cam(points), cam_ray_from_img(pixels)"
    NOTES = ("COLMAP's pixel origin is the image corner: cx, cy + 0.5 in, pixels − 0.5 out; "
             "img_from_cam with its default cheirality check refuses points behind the camera (NaN)")
    REPRO = {"setup": "import pycolmap, numpy as np\n"
                      "cam = pycolmap.Camera(model='OPENCV_FISHEYE', width=4096, height=4096,\n"
                      "    params=[{fx!r}, {fy!r}, {cx!r} + 0.5, {cy!r} + 0.5, {k1!r}, {k2!r}, {k3!r}, {k4!r}])",
             "forward": "print(cam.img_from_cam(np.array([[{X!r}, {Y!r}, {Z!r}]])) - 0.5)",
             "backward": "x, y, z = cam.cam_ray_from_img(np.array([[{u!r} + 0.5, {v!r} + 0.5]]))[0]\n"
                         "print(np.arctan2(np.hypot(x, y), z), np.arctan2(y, x))   # θ, φ"}

    @staticmethod
    def version():
        import pycolmap
        return pycolmap.__version__

    @staticmethod
    def _cam(c):
        import pycolmap
        return pycolmap.Camera(model="OPENCV_FISHEYE", width=4096, height=4096,
                               params=[c["fx"], c["fy"], c["cx"] + 0.5, c["cy"] + 0.5, c["k1"], c["k2"], c["k3"], c["k4"]])

    @classmethod
    def forward(cls, c, X):
        return np.asarray(cls._cam(c).img_from_cam(np.asarray(X, float)), float) - 0.5

    @classmethod
    def backward(cls, c, uv, theta_max):
        ray = np.asarray(cls._cam(c).cam_ray_from_img(np.asarray(uv, float) + 0.5), float)
        return _theta_phi_from_ray(ray)


class PoseLib:
    name = "poselib"
    api = "poselib.Camera('OPENCV_FISHEYE', params, w, h): project(x/z, y/z), unproject(pixels)"
    NOTES = ("COLMAP's camera models and pixel origin (the image corner: cx, cy + 0.5); project and "
             "unproject work on the plane Z = 1, so rays at or beyond 90° cannot be expressed")
    REPRO = {"setup": "import poselib, numpy as np\n"
                      "cam = poselib.Camera('OPENCV_FISHEYE', [{fx!r}, {fy!r}, {cx!r} + 0.5, {cy!r} + 0.5, "
                      "{k1!r}, {k2!r}, {k3!r}, {k4!r}], 4096, 4096)",
             "forward": "print(cam.project(np.array([[{X!r} / {Z!r}, {Y!r} / {Z!r}]])) - 0.5)",
             "backward": "x, y = cam.unproject(np.array([[{u!r} + 0.5, {v!r} + 0.5]]))[0]\n"
                         "print(np.arctan(np.hypot(x, y)), np.arctan2(y, x))   # θ, φ"}

    @staticmethod
    def version():
        return _dist_version("poselib")

    @staticmethod
    def _cam(c):
        import poselib
        return poselib.Camera("OPENCV_FISHEYE", [c["fx"], c["fy"], c["cx"] + 0.5, c["cy"] + 0.5,
                                                 c["k1"], c["k2"], c["k3"], c["k4"]], 4096, 4096)

    @classmethod
    def forward(cls, c, X):
        xy, front = _plane(X)
        out = np.full_like(xy, np.nan)
        out[front] = np.asarray(cls._cam(c).project(xy[front]), float) - 0.5
        return out

    @classmethod
    def backward(cls, c, uv, theta_max):
        xy = np.asarray(cls._cam(c).unproject(np.asarray(uv, float) + 0.5), float)
        return theta_phi_from_plane(xy)


class Aria:
    name = "projectaria-tools"
    api = ("projectaria_tools.core.calibration.CameraCalibration(KANNALA_BRANDT_K3, "
           "[fx, fy, cx, cy, k0..k3], …): project_no_checks, unproject_no_checks")
    NOTES = ("pixel (0, 0) is the centre of the top-left pixel, as kbref's; the _no_checks functions, since "
             "the checked project/unproject also refuse pixels outside the image [−0.5, W − 0.5) (most "
             "conformance pixels of the conventional lens) and rays beyond max_solid_angle")
    REPRO = {"setup": "import numpy as np\n"
                      "from projectaria_tools.core import calibration\n"
                      "from projectaria_tools.core.sophus import SE3\n"
                      "cam = calibration.CameraCalibration('cam', calibration.CameraModelType.KANNALA_BRANDT_K3,\n"
                      "    np.array([{fx!r}, {fy!r}, {cx!r}, {cy!r}, {k1!r}, {k2!r}, {k3!r}, {k4!r}]), SE3(), 4096, 4096,\n"
                      "    None, {theta_max!r}, 'serial')",
             "forward": "print(cam.project_no_checks(np.array([{X!r}, {Y!r}, {Z!r}])))",
             "backward": "x, y, z = cam.unproject_no_checks(np.array([{u!r}, {v!r}]))\n"
                         "print(np.arctan2(np.hypot(x, y), z), np.arctan2(y, x))   # θ, φ"}

    @staticmethod
    def version():
        return _dist_version("projectaria-tools")

    @staticmethod
    def _cam(c, theta_max):
        from projectaria_tools.core import calibration
        from projectaria_tools.core.sophus import SE3
        p = np.array([c["fx"], c["fy"], c["cx"], c["cy"], c["k1"], c["k2"], c["k3"], c["k4"]], float)
        return calibration.CameraCalibration("survey", calibration.CameraModelType.KANNALA_BRANDT_K3, p, SE3(),
                                             4096, 4096, None, float(theta_max), "survey")

    @classmethod
    def forward(cls, c, X, theta_max=None):
        cam = cls._cam(c, theta_max)
        out = np.full((len(X), 2), np.nan)
        for i, x in enumerate(np.asarray(X, float)):
            r = cam.project_no_checks(x)
            if r is not None:
                out[i] = np.asarray(r, float).ravel()
        return out

    @classmethod
    def backward(cls, c, uv, theta_max):
        cam = cls._cam(c, theta_max)
        out = np.full((len(uv), 3), np.nan)
        for i, q in enumerate(np.asarray(uv, float)):
            r = cam.unproject_no_checks(q)
            if r is not None:
                out[i] = np.asarray(r, float).ravel()
        ok = np.isfinite(out[:, 0])
        tp = np.full((len(uv), 2), np.nan)
        tp[ok] = _theta_phi_from_ray(out[ok])
        return tp


class SymForce:
    name = "symforce"
    api = ("sym.SphericalCameraCal(focal_length, principal_point, critical_theta = θmax, "
           "[k1..k4, 0, 0]): pixel_from_camera_point(point, epsilon = sym.epsilon)")
    NOTES = ("the generated numeric class (package symforce-sym); tangential terms set to 0; epsilon "
             "as SymForce's own code passes it (sym.epsilon = 2.2e-15); it has no unprojection")
    REPRO = {"setup": "import sym, numpy as np\n"
                      "cal = sym.SphericalCameraCal([{fx!r}, {fy!r}], [{cx!r}, {cy!r}], {theta_max!r}, "
                      "[{k1!r}, {k2!r}, {k3!r}, {k4!r}, 0.0, 0.0])",
             "forward": "print(cal.pixel_from_camera_point(np.array([{X!r}, {Y!r}, {Z!r}]), sym.epsilon))"}

    @staticmethod
    def version():
        return _dist_version("symforce-sym")

    @classmethod
    def forward(cls, c, X, theta_max=None):
        import sym
        cal = sym.SphericalCameraCal([c["fx"], c["fy"]], [c["cx"], c["cy"]], float(theta_max),
                                     [c["k1"], c["k2"], c["k3"], c["k4"], 0.0, 0.0])
        out = np.full((len(X), 2), np.nan)
        for i, x in enumerate(np.asarray(X, float)):
            uv, valid = cal.pixel_from_camera_point(x, sym.epsilon)
            if valid:
                out[i] = np.asarray(uv, float).ravel()
        return out

    backward = None


IMPLEMENTATIONS = (GTSAM, COLMAP, PoseLib, Aria, SymForce)


def _dist_version(dist):
    from importlib.metadata import version
    return version(dist)


def write_rows(path: Path, cols, rows):
    """A CSV ``kbref check`` reads: the header, then one row per input, ``unsupported`` where the
    library gave no finite answer (NaN rows). compare/studies/survey.py writes OpenCV's with it too."""
    lines = [",".join(cols)]
    for a, b in rows:
        lines.append("unsupported,unsupported" if not (np.isfinite(a) and np.isfinite(b)) else f"{float(a)!r},{float(b)!r}")
    path.write_text("\n".join(lines) + "\n")


def run(out: Path, only=None) -> int:
    files = sorted(CONFORMANCE.glob("*_kb4.json"))
    if not files:
        print(f"survey: no *_kb4.json in {CONFORMANCE}", file=sys.stderr)
        return 2
    versions, status = {}, 0
    for impl in IMPLEMENTATIONS:
        if only and impl.name not in only:
            continue
        d = out / impl.name
        d.mkdir(parents=True, exist_ok=True)
        try:
            versions[impl.name] = {"version": impl.version(), "api": impl.api, "notes": impl.NOTES,
                                   "repro": impl.REPRO, "backward": impl.backward is not None}
        except ImportError as e:
            versions[impl.name] = {"error": f"not importable: {e}"}
            print(f"survey: {impl.name}: not importable ({e})", file=sys.stderr)
            status = 1
            continue
        for f in files:
            case = json.loads(f.read_text())
            c, tm = case["params"], case["theta_max"]
            try:
                fwd = impl.forward(c, case["points"], tm) if impl in (Aria, SymForce) else impl.forward(c, case["points"])
                write_rows(d / f"{f.stem}.pixels.csv", ("u", "v"), fwd)
                if impl.backward is not None:
                    write_rows(d / f"{f.stem}.backward_exact.csv", ("theta", "phi"),
                           impl.backward(c, case["query_pixels"], tm))
            except Exception:                                  # a library crash is a finding, recorded
                versions[impl.name].setdefault("crashes", []).append(
                    f"{f.stem}: {traceback.format_exc().strip().splitlines()[-1]}")
        print(f"survey: {impl.name} {versions[impl.name]['version']}: {len(files)} files", file=sys.stderr)
    (out / "versions.json").write_text(json.dumps(versions, indent=1) + "\n")
    return status


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m kbref.compare.survey.drivers", description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--only", nargs="*", help="implementation names (default: all)")
    a = ap.parse_args(argv)
    return run(a.out, a.only)


if __name__ == "__main__":
    sys.exit(main())
