"""Any camera kbref reads, behind one contract: project, unproject, image size, valid field.

NOT IN PAPER (input). ``kbref diff`` and ``kbref crossvalidate`` compare calibrations whatever tool
wrote them; every reader here returns a ``Camera`` whose ``project`` takes camera-frame points
X (N, 3) to pixels (N, 2) in kbref's pixel convention (pixel (0, 0) is the centre of the top-left
pixel) and whose ``unproject`` takes pixels to unit rays (N, 3); both give NaN outside the
camera's valid field (beyond θmax, or past 90° for a pinhole model), never a wrong finite value.

| file | read as | projection by |
|---|---|---|
| kbref calibration or model JSON | its model (p6, p9, p23, δ8) | kbref (``compute``); a calibration result with its observations also carries its covariance |
| OpenCV FileStorage YAML/XML with ``camera_matrix``/``K`` and ``distortion_coefficients``/``D`` | ``model: fisheye`` (or 4 coefficients without ``model``) as p9; ``model: standard`` or 5, 8, 12, 14 coefficients as OpenCV's standard model | kbref for the fisheye (exact, ``conversions``); ``cv2.projectPoints``/``cv2.undistortPointsIter`` otherwise |
| mrcal ``.cameramodel`` | its lens model | ``mrcal.project``/``mrcal.unproject`` (mrcal is needed) |
| Kalibr camchain YAML (pinhole-equi) | p9 | kbref |
| COLMAP ``cameras.txt`` | ``OPENCV_FISHEYE`` as p9, ``OPENCV``/``PINHOLE``/``SIMPLE_PINHOLE`` as OpenCV's standard model, principal point − 0.5 (COLMAP's origin is the corner) | kbref; cv2 |
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from . import backward, compute, conversions, forward, models, params as P, radial
from .errors import DomainError, InputError, KbrefError
from .io import MAX_IMAGE_SIDE, quote, read_text


@dataclass
class Camera:
    """One camera (module docstring). ``theta_max``: the largest valid incidence angle (rad);
    ``calibration`` and ``observations``: a kbref result and the views it was fitted to, when known
    (then ``projection_std`` gives its σ). ``params``: a Kannala–Brandt camera's Params, else None."""
    label: str
    kind: str
    image_size: tuple | None
    theta_max: float
    _project: Callable = field(repr=False)
    _unproject: Callable = field(repr=False)
    params: P.Params | None = None
    calibration: object = None
    observations: object = None

    def project(self, X) -> np.ndarray:
        X = np.asarray(X, float).reshape(-1, 3)
        out = np.full((len(X), 2), np.nan)
        n = np.linalg.norm(X, axis=1)
        ok = n > 0
        ok[ok] = forward.directions(X[ok])[0] <= self.theta_max
        if ok.any():
            out[ok] = self._project(X[ok])
        return out

    def unproject(self, uv) -> np.ndarray:
        uv = np.asarray(uv, float).reshape(-1, 2)
        v = np.asarray(self._unproject(uv), float).reshape(-1, 3)
        v = v / np.linalg.norm(v, axis=1, keepdims=True)
        th = np.arccos(np.clip(v[:, 2], -1, 1))
        v[~(th <= self.theta_max)] = np.nan
        return v

    def projection_std(self, X) -> np.ndarray | None:
        """σ_uv (px) of the pixel of each direction X (N, 3) (``uncertainty.projection_uncertainty``,
        mrcal's "boards" definition, directions at infinity); None without a calibration and its
        observations. NaN where X is outside the field."""
        if self.calibration is None or self.observations is None:
            return None
        from .uncertainty import projection_uncertainty
        X = np.asarray(X, float)
        out = np.full(len(X), np.nan)
        ok = np.all(np.isfinite(X), axis=1)
        ok[ok] = forward.directions(X[ok])[0] <= self.theta_max
        if ok.any():
            out[ok] = projection_uncertainty(self.calibration, self.observations, X[ok])
        return out


# ---------------------------------------------------------------------------------------------
def _kb_camera(label, kind, p: P.Params, theta_max: float, size, **kw) -> Camera:
    tm = float(theta_max)

    def rays_of(uv):
        """Exact back-projection; a pixel where it refuses (no convergence near the rim) gets NaN,
        found by halving the batch."""
        try:
            th, ph = compute.backproject(uv, p, tm, exact=True)
            return backward.ray(th, ph)
        except DomainError:
            if len(uv) == 1:
                return np.full((1, 3), np.nan)
            h = len(uv) // 2
            return np.vstack([rays_of(uv[:h]), rays_of(uv[h:])])

    def unproject(uv):
        rays = np.full((len(uv), 3), np.nan)
        inside = backward.pixels_in_field(uv, p, tm, exact=False)         # Eq. (16): a cheap, safe screen
        if inside.any():
            rays[inside] = rays_of(uv[inside])
        return rays
    return Camera(label, kind, size, tm, lambda X: compute.project(X, p), unproject, params=p, **kw)


#: An OpenCV standard-model unprojection (cv2.undistortPointsIter) is kept only where the ray projects
#: back to its pixel within this distance: the iteration can settle on a wrong root far from the axis.
UNDISTORT_CHECK_PX = 1e-9


def _opencv_standard(label, kind, K, D, size, project_fn=None) -> Camera:
    """OpenCV's standard (pinhole) model K, D as a Camera, valid below 90°: projected by
    ``cv2.projectPoints`` (or ``project_fn``, kbref's own δ8 for a kbref δ8 file), unprojected by
    ``cv2.undistortPointsIter`` to the last bit, each ray checked by projecting it back."""
    import cv2
    K = np.asarray(K, float)
    D = np.asarray(D, float).ravel()

    def cv_project(X):
        uv, _ = cv2.projectPoints(np.ascontiguousarray(X).reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
        return uv.reshape(-1, 2)
    fn = project_fn or cv_project

    def project(X):
        out = np.full((len(X), 2), np.nan)
        front = X[:, 2] > 0
        if front.any():
            out[front] = fn(X[front])
        return out

    def unproject(uv):
        crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-15)
        xy = cv2.undistortPointsIter(np.ascontiguousarray(uv).reshape(-1, 1, 2), K, D, None, None, crit).reshape(-1, 2)
        rays = np.column_stack([xy, np.ones(len(xy))])
        back = project(rays)
        rays[~(np.hypot(*(back - uv).T) <= UNDISTORT_CHECK_PX * max(1.0, float(np.abs(uv).max(initial=1.0))))] = np.nan
        return rays
    return Camera(label, kind, size, np.pi / 2 * (1 - 1e-9), project, unproject)


def _mrcal_camera(path: Path) -> Camera:
    try:
        import mrcal
    except ImportError:
        raise InputError(f"{path}: reading a mrcal .cameramodel needs mrcal (Debian: python3-mrcal)") from None
    try:
        m = mrcal.cameramodel(str(path))
    except Exception as e:  # noqa: BLE001 - mrcal raises plain exceptions on a malformed file
        raise InputError(f"{path}: not a mrcal .cameramodel ({' '.join(str(e).split())[:120]})") from None
    lens, intr = m.intrinsics()
    W, H = (int(x) for x in m.imagersize())
    return mrcal_camera(path.name, lens, intr, (W, H))


def mrcal_camera(label: str, lens: str, intr, size) -> Camera:
    """A mrcal lens model (``lens``, ``intr``) as a Camera, projected by mrcal; valid to 90° for a
    model that cannot project behind the camera, to half the spline's fov_x_deg for a splined one."""
    import mrcal
    intr = np.asarray(intr, float)
    meta = mrcal.lensmodel_metadata_and_config(lens)
    tm = np.pi if meta.get("can_project_behind_camera") else np.pi / 2 * (1 - 1e-9)
    if lens.startswith("LENSMODEL_SPLINED"):
        tm = min(tm, np.radians(float(re.search(r"fov_x_deg=(\d+)", lens).group(1)) / 2))

    def unproject(uv):
        from .io import signals_held
        with signals_held():                          # mrcal's iterative unprojection swaps SIGINT's handler
            return mrcal.unproject(np.ascontiguousarray(uv), lens, intr, normalize=True)
    return Camera(label, f"mrcal {lens.replace('LENSMODEL_', '')[:40]}", tuple(size), float(tm),
                  lambda X: mrcal.project(np.ascontiguousarray(X), lens, intr), unproject)


def _colmap_camera(path: Path, text: str) -> Camera:
    rows = [ln.split() for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not rows:
        raise InputError(f"{path}: no camera line (CAMERA_ID MODEL WIDTH HEIGHT PARAMS…)")
    r = rows[0]
    n_params = {"OPENCV_FISHEYE": 8, "OPENCV": 8, "PINHOLE": 4, "SIMPLE_PINHOLE": 3}
    if len(r) < 4 or r[1] not in n_params:
        raise InputError(f"{path}: line 1: camera model {quote(r[1] if len(r) > 1 else '')} is not one kbref reads "
                         f"({', '.join(n_params)})")
    try:
        W, H = int(r[2]), int(r[3])
        vals = [float(x) for x in r[4:]]
    except ValueError:
        raise InputError(f"{path}: camera line: WIDTH, HEIGHT and PARAMS must be numbers") from None
    if len(vals) != n_params[r[1]] or not np.all(np.isfinite(vals)) or not (1 <= W <= MAX_IMAGE_SIDE and 1 <= H <= MAX_IMAGE_SIDE):
        raise InputError(f"{path}: camera line: {r[1]} takes {n_params[r[1]]} finite parameters and a whole image size, "
                         f"got {len(vals)} parameters, {W}x{H}")
    if r[1] == "SIMPLE_PINHOLE":
        f, cx, cy = vals
        fx, fy, D = f, f, np.zeros(4)
    else:
        fx, fy, cx, cy = vals[:4]
        D = np.array(vals[4:] or [0.0] * 4)
    if not (fx > 0 and fy > 0):
        raise InputError(f"{path}: camera line: focal lengths must be > 0, got {fx!r}, {fy!r}")
    K = np.array([[fx, 0, cx - conversions.COLMAP_PIXEL_OFFSET], [0, fy, cy - conversions.COLMAP_PIXEL_OFFSET], [0, 0, 1]])
    if r[1] == "OPENCV_FISHEYE":
        p = conversions.opencv_fisheye_to_p9(K, D)
        return _kb_camera(path.name, "COLMAP OPENCV_FISHEYE (p9)", p, _fisheye_theta_max(p), (W, H))
    return _opencv_standard(path.name, f"COLMAP {r[1]} (OpenCV standard)", K, D, (W, H))


def _fisheye_theta_max(p: P.Params) -> float:
    """An imported KB4 lens: valid up to r(θ)'s turning point and 90° (OpenCV's fisheye model is
    defined through x/z), as ``kbref import`` states."""
    return float(min(radial.stationary_theta(p.k), np.pi / 2))


def _filestorage(path: Path) -> Camera:
    import cv2
    from .interchange import read_opencv_fisheye
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except Exception as e:  # noqa: BLE001 - cv2 raises cv2.error or SystemError on any malformed file
        raise InputError(f"{path}: not an OpenCV FileStorage file ({str(e).strip().splitlines()[-1][:120]})") from None
    try:
        kind = fs.getNode("model").string() if not fs.getNode("model").empty() else ""
        Dn = fs.getNode("distortion_coefficients") if not fs.getNode("distortion_coefficients").empty() else fs.getNode("D")
        Kn = fs.getNode("camera_matrix") if not fs.getNode("camera_matrix").empty() else fs.getNode("K")
        D = Dn.mat() if Dn.isMap() else None
        K = Kn.mat() if Kn.isMap() else None
    finally:
        fs.release()
    nD = None if D is None else np.asarray(D).size
    if kind == "fisheye" or (kind == "" and nD == 4):
        p, size = read_opencv_fisheye(path)
        return _kb_camera(path.name, "OpenCV fisheye (p9)", p, _fisheye_theta_max(p), size)
    if kind not in ("", "standard") or nD not in (4, 5, 8, 12, 14) or K is None or np.asarray(K).shape != (3, 3):
        raise InputError(f"{path}: expected an OpenCV camera: camera_matrix 3x3 and distortion_coefficients of 4 "
                         f"(fisheye), or 4, 5, 8, 12 or 14 (standard) entries, model {quote(kind)}")
    K, D = np.asarray(K, float), np.asarray(D, float).ravel()
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(D)) and K[0, 0] > 0 and K[1, 1] > 0):
        raise InputError(f"{path}: camera_matrix and distortion_coefficients must be finite, focal lengths > 0")
    return _opencv_standard(path.name, "OpenCV standard", K, D, _filestorage_size(path))


def _filestorage_size(path: Path):
    import cv2
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        w, h = fs.getNode("image_width"), fs.getNode("image_height")
        if w.empty() or h.empty():
            return None
        if not (w.isInt() and h.isInt() and 1 <= w.real() <= MAX_IMAGE_SIDE and 1 <= h.real() <= MAX_IMAGE_SIDE):
            raise InputError(f"{path}: image_width and image_height must be whole numbers of pixels in 1 … {MAX_IMAGE_SIDE}")
        return int(w.real()), int(h.real())
    finally:
        fs.release()


def from_calibration(label: str, cal, obs=None, image_size=None) -> Camera:
    """A kbref calibration (``result.Calibration``, a Kannala–Brandt model) as a Camera; with the
    observations it was fitted to (its own views), it carries its covariance."""
    tm = cal.theta_max if cal.theta_max is not None else float(radial.stationary_theta(cal.camera.k))
    size = image_size or (obs.image_size if obs is not None else None)
    return _kb_camera(label, f"kbref {cal.model}", cal.camera, tm, size,
                      calibration=cal if obs is not None else None, observations=obs)


def _kbref_camera(path: Path, observations_path=None) -> Camera:
    from .interchange import load_calibration
    model, v, tm, size = load_calibration(path)
    spec = models.get(model)
    cal = obs = None
    d = json.loads(read_text(path, "calibration or model JSON"))
    if "poses" in d:
        from .result import Calibration
        try:
            cal = Calibration.from_json(d)
            cal.vector
        except KbrefError as e:
            raise type(e)(f"{path}: {str(e).replace('calibration result: ', '')}") from None
        obs_path = observations_path or d.get("observations")
        if obs_path and Path(obs_path).is_file() and spec.generic:
            from . import observations as O
            from .evaluation import fitted_views
            obs = fitted_views(cal, O.load(obs_path), obs_path)
        elif observations_path:
            raise InputError(f"{observations_path}: no such file")
        if obs is None:
            cal = None
    if not spec.generic:
        K, D = conversions.delta8_to_opencv(v)
        return _opencv_standard(path.name, f"kbref {model}", K, D, size, project_fn=lambda X: spec.project(X, v))
    p = P.Params(v)
    tm = tm if tm is not None else float(radial.stationary_theta(p.k))
    return _kb_camera(path.name, f"kbref {model}", p, tm, size, calibration=cal, observations=obs)


def read_camera(path, observations_path=None) -> Camera:
    """The camera in ``path``, whatever tool wrote it (module docstring); ``observations_path``: the
    observations a kbref calibration result was fitted to, when its own ``observations`` field does
    not name them (for its σ). Bad files: InputError naming the file."""
    path = Path(path)
    text = read_text(path, "camera file", 64 * 1024 * 1024)
    head = text.lstrip()[:4096]
    if path.suffix == ".cameramodel":
        return _mrcal_camera(path)
    if head.startswith("{"):
        if '"lensmodel"' in head or "'lensmodel'" in head:
            return _mrcal_camera(path)
        return _kbref_camera(path, observations_path)
    if re.search(r"^\s*cam\d+\s*:", text, re.M) and "camera_model" in text:
        from .interchange import read_kalibr
        p, size = read_kalibr(path)
        return _kb_camera(path.name, "Kalibr pinhole-equi (p9)", p, _fisheye_theta_max(p), size)
    if head.startswith("%YAML") or head.startswith("<?xml") or "<opencv_storage>" in head or "camera_matrix" in head:
        return _filestorage(path)
    if re.search(r"^\s*\d+\s+(OPENCV_FISHEYE|OPENCV|PINHOLE|SIMPLE_PINHOLE|[A-Z_]+)\s+\d+\s+\d+", text, re.M):
        return _colmap_camera(path, text)
    raise InputError(f"{path}: not a camera file kbref reads (a kbref calibration or model JSON, OpenCV FileStorage, "
                     "mrcal .cameramodel, Kalibr camchain or COLMAP cameras.txt)")
