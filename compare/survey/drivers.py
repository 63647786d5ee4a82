"""The conformance survey's drivers: third-party Kannala–Brandt (KB4) implementations run on the
conformance files, each driven as its documentation says. NOT IN PAPER.

Runs under ``.venv-survey`` (``make survey``: numpy ≥ 2 and the libraries from PyPI), so it
imports nothing from reference/ or the rest of compare/: only json, numpy and the library. It
reads the p6 and p9 files of both conventions (``fixtures/conformance/*_p6.json``, ``*_p9.json``,
``*_kb4.json``; p23 has asymmetric terms KB4 cannot hold) and writes, per implementation,
``OUT/<implementation>/<stem>.pixels.csv`` and ``<stem>.backward_exact.csv`` in the form
``kbref check`` reads (``unsupported`` where the library refuses an input), ``OUT/versions.json``
and ``OUT/probes.json``. A paper-convention file is converted to KB4 here, as a user of the
library would (``kb4_params``). Grading is done by compare/studies/survey.py in .venv.

Beside the PyPI libraries, two crates.io crates run through ``build/survey-rust`` (compare/survey/rust,
built by cargo) and Debian's ViSP through ``build/survey-visp`` (compare/survey/cpp, g++ against
libvisp-dev); OpenCV (PyPI and Debian's C++) is driven from .venv by compare/studies/survey.py.

One adapter per library, one contract: ``forward(c, X) → (N, 2)`` pixels with NaN rows for
"refused"; ``backward(c, uv, theta_max) → (N, 2)`` θ, φ (or ``None``: the library has no
unprojection); ``REGISTRY``; ``DOMAIN`` per direction ("front": the API takes or returns points on
the plane Z = 1, or documents a cheirality check; "full": 3-D points and rays), from the library's
documentation, never from its results; ``NOTES``; ``REPRO`` (the few lines a reader can run to see
one row); ``probes(c)`` (what the API does around the vectors: an unknown model name, the on-axis
point, its own tolerance and ε options).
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
RUST_BIN = ROOT / "build" / "survey-rust" / "release" / "kbref-survey-rust"
RUST_LOCK = ROOT / "compare" / "survey" / "rust" / "Cargo.lock"
VISP_BIN = ROOT / "build" / "survey-visp"
#: The file whose camera the API probes use: 190°, so both the axis and rays past 90° exist.
PROBE_FILE = "fisheye190_p9_kb4"


def survey_files():
    """The conformance files of the survey: p6 and p9, both conventions (KB4 has no asymmetric terms)."""
    return sorted(f for f in CONFORMANCE.glob("*.json") if f.stem.rsplit("_kb4", 1)[0].endswith(("_p6", "_p9")))


def kb4_params(case) -> dict:
    """A file's parameters in the KB4 convention: as written in a ``*_kb4.json`` file; from the paper's
    (Eq. 6: r = k1θ + k2θ³ + …, u = mu·r cos φ + u0) as a user converts them: fx = k1·mu, fy = k1·mv,
    cx = u0, cy = v0, KB4 k_n = paper k_(n+1)/k1 (OpenCV's and kbref's docs/conventions.md)."""
    p = case["params"]
    if case.get("convention") == "kb4":
        return {n: float(p[n]) for n in ("fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4")}
    k1 = p["k1"]
    return {"fx": k1 * p["mu"], "fy": k1 * p["mv"], "cx": p["u0"], "cy": p["v0"],
            **{f"k{n}": p[f"k{n + 1}"] / k1 for n in range(1, 5)}}


def _on_axis(name, fwd, bwd, c):
    return {"implementation": name, "probe": "on-axis point",
            "result": f"project (0, 0, 2.5) → {_pair(fwd)} (cx, cy = {c['cx']!r}, {c['cy']!r}); "
                      f"unproject (cx, cy) → θ, φ = {_pair(bwd)}"}


def _pair(x):
    x = np.asarray(x, float).ravel()
    return "refused" if not np.all(np.isfinite(x)) else "(" + ", ".join(repr(float(v)) for v in x) + ")"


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
    REGISTRY = "PyPI"
    DOMAIN = {"forward": "front", "backward": "front"}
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
    def _cal(c, tol=None):
        import gtsam
        args = (c["fx"], c["fy"], 0.0, c["cx"], c["cy"], c["k1"], c["k2"], c["k3"], c["k4"])
        return gtsam.Cal3Fisheye(*args) if tol is None else gtsam.Cal3Fisheye(*args, tol)

    @classmethod
    def probes(cls, c, case, variants: Path):
        K = cls._cal(c)
        out = [{"implementation": cls.name, "probe": "unknown model name",
                "result": "a class per model (Cal3Fisheye), no names to get wrong"},
               _on_axis(cls.name, K.uncalibrate(np.zeros(2)), theta_phi_from_plane([K.calibrate(np.array([c["cx"], c["cy"]]))]), c)]
        graded = []
        for label, tol in (("tol = 1e-5 (the default)", None), ("tol = 1e-12", 1e-12)):
            d = variants / cls.name / label.split(" (")[0].replace(" ", "")
            d.mkdir(parents=True, exist_ok=True)
            write_rows(d / f"{PROBE_FILE}.backward_exact.csv", ("theta", "phi"),
                       cls.backward(c, case["query_pixels"], case["theta_max"], tol))
            graded.append({"label": label, "dir": str(d), "file": PROBE_FILE, "what": "backward_exact",
                           "domain": cls.DOMAIN["backward"]})
        out.append({"implementation": cls.name, "probe": "tolerance and ε options",
                    "result": "Cal3Fisheye(…, tol): the tolerance of calibrate's iteration", "graded": graded})
        return out

    @classmethod
    def forward(cls, c, X):
        K = cls._cal(c)
        xy, front = _plane(X)
        out = np.full_like(xy, np.nan)
        for i in np.flatnonzero(front):
            out[i] = K.uncalibrate(xy[i])
        return out

    @classmethod
    def backward(cls, c, uv, theta_max, tol=None):
        K = cls._cal(c, tol)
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
    REGISTRY = "PyPI"
    # img_from_cam documents its cheirality check (no point behind the camera); cam_ray_from_img
    # returns 3-D rays, documented to face backwards for omnidirectional cameras: it claims them
    DOMAIN = {"forward": "front", "backward": "full"}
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

    @classmethod
    def probes(cls, c, case, variants: Path):
        import pycolmap
        try:
            pycolmap.Camera(model="NOT_A_MODEL", width=64, height=64, params=[1.0] * 8)
            unknown = "accepted"
        except Exception as e:                                  # what it raises is the finding
            unknown = f"refused: {type(e).__name__}: {str(e)[:80]}"
        return [{"implementation": cls.name, "probe": "unknown model name", "result": f"Camera(model='NOT_A_MODEL') → {unknown}"},
                _on_axis(cls.name, cls.forward(c, [[0.0, 0.0, 2.5]]), cls.backward(c, [[c["cx"], c["cy"]]], None), c),
                {"implementation": cls.name, "probe": "tolerance and ε options",
                 "result": "none in the Python API (the inverse's iteration limits are fixed)"}]


class PoseLib:
    name = "poselib"
    REGISTRY = "PyPI"
    DOMAIN = {"forward": "front", "backward": "front"}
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

    @classmethod
    def probes(cls, c, case, variants: Path):
        import poselib
        params = [c["fx"], c["fy"], c["cx"] + 0.5, c["cy"] + 0.5, c["k1"], c["k2"], c["k3"], c["k4"]]
        try:
            cam = poselib.Camera("NOT_A_MODEL", params, 4096, 4096)
            got = np.asarray(cam.project(np.array([[0.5, 0.25]])), float).ravel()
            unknown = (f"accepted as model {cam.model_name()!r}; project((0.5, 0.25)) → {_pair(got)}"
                       + (": subnormal numbers, memory never written" if np.any((got != 0) & (np.abs(got) < 2.2e-308)) else ""))
            # graded like any output: kbref check's hint must name uninitialised memory
            d = variants / cls.name / "NOT_A_MODEL"
            d.mkdir(parents=True, exist_ok=True)
            xy, front = _plane(case["points"])
            out = np.full_like(xy, np.nan)
            out[front] = np.asarray(cam.project(xy[front]), float) - 0.5
            write_rows(d / f"{PROBE_FILE}.pixels.csv", ("u", "v"), out)
            graded = [{"label": "model 'NOT_A_MODEL', forward", "dir": str(d), "file": PROBE_FILE, "what": "pixels",
                       "domain": cls.DOMAIN["forward"]}]
        except Exception as e:
            unknown, graded = f"refused: {type(e).__name__}: {str(e)[:80]}", []
        return [{"implementation": cls.name, "probe": "unknown model name",
                 "result": f"Camera('NOT_A_MODEL', …) → {unknown}", "graded": graded},
                _on_axis(cls.name, cls.forward(c, [[0.0, 0.0, 2.5]]), cls.backward(c, [[c["cx"], c["cy"]]], None), c),
                {"implementation": cls.name, "probe": "tolerance and ε options",
                 "result": "none in the Python API"}]


class Aria:
    name = "projectaria-tools"
    REGISTRY = "PyPI"
    DOMAIN = {"forward": "full", "backward": "full"}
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

    @classmethod
    def probes(cls, c, case, variants: Path):
        tm = case["theta_max"]
        return [{"implementation": cls.name, "probe": "unknown model name",
                 "result": "a typed enum (CameraModelType.KANNALA_BRANDT_K3), no names"},
                _on_axis(cls.name, cls.forward(c, [[0.0, 0.0, 2.5]], tm), cls.backward(c, [[c["cx"], c["cy"]]], tm), c),
                {"implementation": cls.name, "probe": "tolerance and ε options",
                 "result": "none in the Python API; max_solid_angle (θmax here) bounds only the checked project/unproject"}]


class SymForce:
    name = "symforce"
    REGISTRY = "PyPI"
    DOMAIN = {"forward": "full", "backward": "full"}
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

    @staticmethod
    def _cal(c, theta_max):
        """SymForce's camera of a KB4 parameter set, tangential terms 0 (as NOTES says)."""
        import sym
        return sym.SphericalCameraCal([c["fx"], c["fy"]], [c["cx"], c["cy"]], float(theta_max),
                                      [c["k1"], c["k2"], c["k3"], c["k4"], 0.0, 0.0])

    @classmethod
    def forward(cls, c, X, theta_max=None):
        import sym
        cal = cls._cal(c, theta_max)
        out = np.full((len(X), 2), np.nan)
        for i, x in enumerate(np.asarray(X, float)):
            uv, valid = cal.pixel_from_camera_point(x, sym.epsilon)
            if valid:
                out[i] = np.asarray(uv, float).ravel()
        return out

    backward = None

    @classmethod
    def probes(cls, c, case, variants: Path):
        import sym
        cal = cls._cal(c, case["theta_max"])
        res = []
        for eps in (sym.epsilon, 0.0):
            try:
                with np.errstate(all="ignore"):
                    uv, valid = cal.pixel_from_camera_point(np.array([0.0, 0.0, 2.5]), eps)
                res.append(f"epsilon = {eps!r}: {_pair(uv)} (valid = {float(valid):g})")
            except Exception as e:
                res.append(f"epsilon = {eps!r}: {type(e).__name__}: {e}")
        return [{"implementation": cls.name, "probe": "unknown model name", "result": "a class per model, no names"},
                {"implementation": cls.name, "probe": "on-axis point",
                 "result": "pixel_from_camera_point((0, 0, 2.5), epsilon) with " + "; ".join(res)},
                {"implementation": cls.name, "probe": "tolerance and ε options",
                 "result": "epsilon (SymForce's own code passes sym.epsilon): it keeps the on-axis point finite; "
                           "0 divides by zero there (above)"}]


class ViSP:
    """Debian's libvisp-dev 3.5 through build/survey-visp (compare/survey/cpp/visp_kb4.cpp)."""
    name = "visp"
    REGISTRY = "Debian"
    DOMAIN = {"forward": "front", "backward": "front"}
    api = ("vpCameraParameters::initProjWithKannalaBrandtDistortion(px, py, u0, v0, {k1..k4}); "
           "vpMeterPixelConversion::convertPoint(x/z, y/z), vpPixelMeterConversion::convertPoint(u, v)")
    NOTES = ("C++ (Debian's libvisp-dev), driven through a small program; takes and returns points on the plane "
             "Z = 1; pixel (0, 0) is the centre of the top-left pixel, as kbref's")
    REPRO = {"setup": "// vpCameraParameters cam; cam.initProjWithKannalaBrandtDistortion({fx!r}, {fy!r}, {cx!r}, {cy!r},\n"
                      "//     {{{k1!r}, {k2!r}, {k3!r}, {k4!r}}});",
             "forward": "// double u, v; vpMeterPixelConversion::convertPoint(cam, {X!r} / {Z!r}, {Y!r} / {Z!r}, u, v);",
             "backward": "// double x, y; vpPixelMeterConversion::convertPoint(cam, {u!r}, {v!r}, x, y);"
                         "  // θ = atan(√(x² + y²))"}

    @staticmethod
    def version():
        import subprocess
        if not VISP_BIN.exists():
            raise ImportError(f"{VISP_BIN} is not built (make survey builds it)")
        return subprocess.run(["dpkg-query", "-W", "-f", "${Version}", "libvisp-dev"], capture_output=True,
                              text=True, check=True).stdout.strip()

    @staticmethod
    def _run(c, xy, uv):
        import subprocess
        lines = [" ".join(repr(float(c[n])) for n in ("fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4")),
                 f"forward {len(xy)}", *(f"{a!r} {b!r}" for a, b in xy), f"backward {len(uv)}", *(f"{a!r} {b!r}" for a, b in uv)]
        r = subprocess.run([str(VISP_BIN)], input="\n".join(lines) + "\n", capture_output=True, text=True, check=True)
        vals = np.array([[float(t) for t in ln.split()] for ln in r.stdout.splitlines()]).reshape(-1, 2)
        return vals[:len(xy)], vals[len(xy):]

    @classmethod
    def forward(cls, c, X):
        xy, front = _plane(X)
        out = np.full_like(xy, np.nan)
        out[front] = cls._run(c, xy[front].tolist(), [])[0]
        return out

    @classmethod
    def backward(cls, c, uv, theta_max):
        return theta_phi_from_plane(cls._run(c, [], np.asarray(uv, float).tolist())[1])

    @classmethod
    def probes(cls, c, case, variants: Path):
        import subprocess
        r = subprocess.run([str(VISP_BIN), "--probe"], capture_output=True, text=True, check=True)
        return [json.loads(ln) for ln in r.stdout.splitlines()]


IMPLEMENTATIONS = (GTSAM, COLMAP, PoseLib, Aria, SymForce, ViSP)
#: The crates driven by build/survey-rust (compare/survey/rust/src/main.rs), each with its API, notes and
#: domain from its documentation; the binary writes their outputs and prints their probes.
RUST_CRATES = {
    "camera-intrinsic-model": {
        "api": "camera_intrinsic_model::KannalaBrandt4::new([fx, fy, cx, cy, k1..k4], w, h): CameraModel::project_one, "
               "unproject_one (project/unproject add image bounds)",
        "notes": "Rust, crates.io; 3-D points in, unit rays out; pixel (0, 0) at the centre of the top-left pixel",
        "domain": {"forward": "full", "backward": "full"}},
    "apex-camera-models": {
        "api": "apex_camera_models::KannalaBrandtCamera::new(PinholeParams, DistortionModel::KannalaBrandt): "
               "CameraModel::project, unproject (Result)",
        "notes": "Rust, crates.io; project documents PointBehindCamera for z < GEOMETRIC_PRECISION (front); unproject "
                 "returns unit rays (full)",
        "domain": {"forward": "front", "backward": "full"}},
}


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


def _crate_versions() -> dict:
    """name → version, from Cargo.lock (what cargo built)."""
    text = RUST_LOCK.read_text() if RUST_LOCK.exists() else ""
    found, name = {}, None
    for ln in text.splitlines():
        if ln.startswith("name = "):
            name = ln.split('"')[1]
        elif ln.startswith("version = ") and name in RUST_CRATES:
            found[name] = ln.split('"')[1]
    return found


def run_rust(out: Path, files, versions: dict, probes: list) -> int:
    if not RUST_BIN.exists():
        for name in RUST_CRATES:
            versions[name] = {"error": f"not built: {RUST_BIN} (make survey builds it with cargo)", "registry": "crates.io"}
        return 1
    import subprocess
    r = subprocess.run([str(RUST_BIN), str(out), *map(str, files)], capture_output=True, text=True)
    if r.returncode:
        for name in RUST_CRATES:
            versions[name] = {"error": f"{RUST_BIN} failed: {r.stderr.strip()[-200:]}", "registry": "crates.io"}
        return 1
    have = _crate_versions()
    for name, info in RUST_CRATES.items():
        versions[name] = {"version": have.get(name, "?"), "registry": "crates.io", "api": info["api"],
                          "notes": info["notes"], "domain": info["domain"], "backward": True, "repro": None}
    probes += [json.loads(ln) for ln in r.stdout.splitlines() if ln.startswith("{")]
    print(f"survey: Rust crates {have}: {len(files)} files", file=sys.stderr)
    return 0


def run(out: Path, only=None) -> int:
    files = survey_files()
    if not files:
        print(f"survey: no conformance files in {CONFORMANCE}", file=sys.stderr)
        return 2
    versions, probes, status = {}, [], 0
    variants = out / "_variants"
    for impl in IMPLEMENTATIONS:
        if only and impl.name not in only:
            continue
        d = out / impl.name
        d.mkdir(parents=True, exist_ok=True)
        try:
            versions[impl.name] = {"version": impl.version(), "registry": impl.REGISTRY, "api": impl.api,
                                   "notes": impl.NOTES, "repro": impl.REPRO, "backward": impl.backward is not None,
                                   "domain": impl.DOMAIN}
        except ImportError as e:
            versions[impl.name] = {"error": f"not available: {e}", "registry": impl.REGISTRY}
            print(f"survey: {impl.name}: not available ({e})", file=sys.stderr)
            status = 1
            continue
        for f in files:
            case = json.loads(f.read_text())
            c, tm = kb4_params(case), case["theta_max"]
            try:
                fwd = impl.forward(c, case["points"], tm) if impl in (Aria, SymForce) else impl.forward(c, case["points"])
                write_rows(d / f"{f.stem}.pixels.csv", ("u", "v"), fwd)
                if impl.backward is not None:
                    write_rows(d / f"{f.stem}.backward_exact.csv", ("theta", "phi"),
                               impl.backward(c, case["query_pixels"], tm))
            except Exception:                                  # a library crash is a finding, recorded
                versions[impl.name].setdefault("crashes", []).append(
                    f"{f.stem}: {traceback.format_exc().strip().splitlines()[-1]}")
            if f.stem == PROBE_FILE:
                try:
                    probes += impl.probes(c, case, variants)
                except Exception:
                    probes.append({"implementation": impl.name, "probe": "probes",
                                   "result": "crashed: " + traceback.format_exc().strip().splitlines()[-1]})
        print(f"survey: {impl.name} {versions[impl.name]['version']}: {len(files)} files", file=sys.stderr)
    if not only or set(only) & set(RUST_CRATES):
        status |= run_rust(out, files, versions, probes)
    (out / "versions.json").write_text(json.dumps(versions, indent=1) + "\n")
    (out / "probes.json").write_text(json.dumps(probes, indent=1) + "\n")
    return status


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m kbref.compare.survey.drivers", description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--only", nargs="*", help="implementation names (default: all)")
    a = ap.parse_args(argv)
    return run(a.out, a.only)


if __name__ == "__main__":
    sys.exit(main())
