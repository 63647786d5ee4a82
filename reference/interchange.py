"""Interchange: kbref calibrations to and from the peers' camera files.

NOT IN PAPER. Every unit and convention change is in ``reference/conversions.py``; this module
only writes and reads the files:

| format | what is written | exact? |
|---|---|---|
| OpenCV FileStorage YAML (``opencv``) | fisheye: ``camera_matrix`` K and ``distortion_coefficients`` D (4) from p6/p9; standard model: K and D = (k1, k2, p1, p2) from δ8 | exact (p9 ≡ KB4 for θ < 90°, δ8 ≡ OpenCV's 4-term model) |
| mrcal ``.cameramodel`` (``mrcal``) | δ8 as ``LENSMODEL_OPENCV4``; p6/p9/p23 as a fitted ``LENSMODEL_SPLINED_STEREOGRAPHIC`` | δ8 exact; others fitted, the fit's error over the image in the file's note |
| Kalibr camchain (``kalibr``) | ``camera_model: pinhole``, ``distortion_model: equidistant`` (pinhole-equi) from p6/p9 | exact as OpenCV fisheye |
| COLMAP ``cameras.txt`` line (``colmap``) | ``OPENCV_FISHEYE`` from p6/p9, principal point + 0.5 (COLMAP's pixel origin is the top-left corner) | exact |

Imports (OpenCV fisheye YAML, Kalibr pinhole-equi) give p9 in the gauge k1 = 1.

Command line: ``kbref export CALIBRATION.json --to FORMAT OUT`` and
``kbref import FILE --from opencv|kalibr OUT.json`` (reference/cli.py) (model JSON as
``kbref project`` reads it). Exit 2 with one line on bad input; output written atomically.
"""
from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np

from kbref import backward, forward, models, observations, params as P, radial
from kbref.errors import InputError, KbrefError
from kbref.io import (MAX_IMAGE_SIDE, check_output, image_size as checked_size, load_json, open_output, quote,
                          read_text, write_output)

from . import compute
from . import conversions

FORMATS = ("opencv", "mrcal", "kalibr", "colmap")

#: The mrcal export fits its spline over the pixels whose rays lie within this fraction of
#: r(θmax) (the asymmetric terms move the boundary a little; the spline is free beyond it).
MRCAL_FIT_RADIUS_FRACTION = 0.98


# ---------------------------------------------------------------------------------------
# Reading a kbref calibration or model file
# ---------------------------------------------------------------------------------------
def load_calibration(path):
    """(model name, parameter vector, θmax or None, image size or None) from a calibration
    (``kbref calibrate`` output) or model JSON, validated as ``kbref project`` validates a model:
    a registered model, its own parameters (a minimal p6 file is complete), positive focal
    lengths, a θmax that keeps r(θ) monotonic."""
    d = load_json(path, "calibration or model JSON")
    if not isinstance(d, dict) or "params" not in d or "model" not in d:
        raise InputError(f"{path}: expected a JSON object with 'model' and 'params' (a kbref calibration or model)")
    model = d["model"]
    spec = models.get(model, f"{path}: field 'model'")
    if spec.generic:
        v = P.Params.from_dict(d["params"], model, where=f"{path}: params").vector
    else:
        v = spec.vector(d["params"], f"{path}: params")
    tm = d.get("theta_max")
    if tm is not None:
        if isinstance(tm, bool) or not isinstance(tm, (int, float)) or not np.isfinite(tm):
            raise InputError(f"{path}: field 'theta_max' must be a finite number (radians), got {quote(tm)}")
        if spec.generic:
            radial.check_monotonic(P.Params(v).k, float(tm), where=f"{path}")
    size = d.get("image_size")
    if size is not None:
        size = checked_size(size, f"{path}: field 'image_size'")
    elif isinstance(d.get("observations"), str):
        # a calibration result names its observations: their image size, read as observations
        # are (a regular kbref-observations-1 JSON file), else none (then --image-size is asked for)
        try:
            size = observations.load(d["observations"]).image_size
        except KbrefError:
            size = None
    return model, v, (float(tm) if tm is not None else None), size


def _p9(model, v, path, what):
    if not models.get(model).generic:
        raise InputError(f"{path}: {what} needs a p6/p9 calibration, got {model} (export it with --to opencv or mrcal)")
    p = P.Params(v)
    if p.has_asymmetric:
        raise InputError(f"{path}: {what} needs a p6/p9 calibration; this p23 one has asymmetric terms "
                         f"({conversions.OPENCV_FISHEYE_LIMITS[0]})")
    return p


def _size(size, path):
    if size is None:
        raise InputError(f"{path}: no image_size in the file (nor in its observations): pass --image-size W H")
    return size


# ---------------------------------------------------------------------------------------
# Writers
# ---------------------------------------------------------------------------------------
def _cv_matrix(name, M):
    M = np.atleast_2d(np.asarray(M, float))
    data = ", ".join(repr(float(x)) for x in M.ravel())
    return (f"{name}: !!opencv-matrix\n   rows: {M.shape[0]}\n   cols: {M.shape[1]}\n   dt: d\n"
            f"   data: [ {data} ]\n")


def validity(theta_max, theta_data) -> dict:
    """The range a result is valid over, as exports carry it: θmax (the model's field, where r(θ) is
    monotonic) and the largest θ its calibration data reached (beyond it the model extrapolates),
    in degrees; None for what the result does not hold. NOT IN PAPER."""
    return {"theta_max_deg": None if theta_max is None else float(np.degrees(theta_max)),
            "theta_data_max_deg": None if theta_data is None else float(np.degrees(theta_data))}


def _validity_comment(val: dict) -> str:
    parts = []
    if val.get("theta_max_deg") is not None:
        parts.append(f"theta_max = {val['theta_max_deg']:.3f} deg (the model's field)")
    if val.get("theta_data_max_deg") is not None:
        parts.append(f"the calibration data reach theta = {val['theta_data_max_deg']:.3f} deg (extrapolated beyond)")
    return ("# valid: " + "; ".join(parts) + "\n") if parts else ""


def opencv_yaml(model, v, size, source="", val: dict | None = None) -> str:
    """OpenCV FileStorage YAML: fisheye (p6/p9) or the standard model (δ8); with ``val``
    (``validity``) the range as a comment and as keys kbref_theta_max_deg, kbref_theta_data_max_deg,
    which cv2.FileStorage reads and OpenCV's own readers ignore."""
    W, H = size
    if not models.get(model).generic:
        K, D = conversions.delta8_to_opencv(v)
        D = D.reshape(1, 4)
        kind = "standard (cv::calibrateCamera, 4 coefficients k1 k2 p1 p2)"
    else:
        K, D = conversions.p9_to_opencv_fisheye(P.Params(v))
        D = D.reshape(1, 4)
        kind = "fisheye (cv::fisheye, D = k1 k2 k3 k4)"
    val = val or {}
    keys = "".join(f"kbref_{k}: {val[k]!r}\n" for k in ("theta_max_deg", "theta_data_max_deg") if val.get(k) is not None)
    return ("%YAML:1.0\n---\n"
            f"# kbref export {source}\n# OpenCV camera model: {kind}; pixel (0, 0) = centre of the top-left pixel\n"
            + _validity_comment(val) +
            f"image_width: {W}\nimage_height: {H}\nmodel: {'fisheye' if models.get(model).generic else 'standard'}\n"
            + _cv_matrix("camera_matrix", K) + _cv_matrix("distortion_coefficients", D) + keys)


def _yaml_float(x) -> str:
    """A float YAML 1.1 reads as a float (PyYAML, hence Kalibr, reads 1e-05 as a string)."""
    s = repr(float(x))
    mant, e, ex = s.partition("e")
    return (mant if "." in mant else mant + ".0") + (e + ex if e else "")


def kalibr_yaml(p: P.Params, size, source="", val: dict | None = None) -> str:
    K, D = conversions.p9_to_opencv_fisheye(p)
    W, H = size
    f = lambda xs: "[" + ", ".join(_yaml_float(x) for x in xs) + "]"
    return (f"# kbref export {source} (Kalibr pinhole-equi = OpenCV fisheye)\n" + _validity_comment(val or {}) +
            "cam0:\n  camera_model: pinhole\n"
            f"  intrinsics: {f([K[0, 0], K[1, 1], K[0, 2], K[1, 2]])}\n"
            "  distortion_model: equidistant\n"
            f"  distortion_coeffs: {f(D)}\n"
            f"  resolution: [{W}, {H}]\n")


def colmap_line(p: P.Params, size, camera_id: int = 1, val: dict | None = None) -> str:
    K, D = conversions.p9_to_opencv_fisheye(p)
    W, H = size
    vals = [K[0, 0], K[1, 1], K[0, 2] + conversions.COLMAP_PIXEL_OFFSET, K[1, 2] + conversions.COLMAP_PIXEL_OFFSET, *D]
    return (f"# Camera list with one line of data per camera: CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
            + _validity_comment(val or {}) +
            f"{camera_id} OPENCV_FISHEYE {W} {H} " + " ".join(repr(float(x)) for x in vals) + "\n")


def mrcal_fit(p: P.Params, theta_max: float, size, nx: int = 16, ny: int = 10, step: int = 8):
    """A ``LENSMODEL_SPLINED_STEREOGRAPHIC`` fitted to kbref's p6/p9/p23 over the image: a grid of
    pixels is back-projected exactly by kbref and mrcal's intrinsics are fitted (LM, mrcal's own
    gradients) to reproject them. Returns (lensmodel, intrinsics, max error px, RMS error px)."""
    import mrcal
    W, H = size
    uu, vv = np.meshgrid(np.arange(0, W, step, dtype=float), np.arange(0, H, step, dtype=float))
    uv = np.stack([uu.ravel(), vv.ravel()], -1)
    theta_fit = float(radial.theta_of_r(MRCAL_FIT_RADIUS_FRACTION * radial.r_of_theta(theta_max, p.k), p.k, theta_max))
    uv = uv[backward.pixels_in_field(uv, p, theta_fit)]
    th, ph = compute.backproject(uv, p, theta_max, exact=True)
    rays = backward.ray(th, ph)
    fov = float(np.degrees(2 * th.max())) + 5
    lens = f"LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx={nx}_Ny={ny}_fov_x_deg={int(np.ceil(min(fov, 230)))}"
    n = mrcal.lensmodel_num_params(lens)
    x0 = np.zeros(n)
    x0[:4] = conversions.mrcal_core(p)

    def resid(x):
        return (mrcal.project(rays, lens, x) - uv).ravel()

    def normal(x):
        # each pixel depends on the 4 core parameters and order+1 squared knots: J is sparse, and
        # JᵀJ (n × n) from its non-zeros costs what MINPACK's dense QR of J (2N × n) does not
        from scipy import sparse
        _, _, dq_di = mrcal.project(rays, lens, x, get_gradients=True)
        J = sparse.csr_matrix(dq_di.reshape(-1, n))
        return (J.T @ J).toarray(), J.T @ resid(x)
    x = levenberg_marquardt(resid, normal, x0, tol=1e-12, max_iter=200)
    e = np.hypot(*resid(x).reshape(-1, 2).T)
    return lens, x, float(e.max()), float(np.sqrt(np.mean(e ** 2)))


def levenberg_marquardt(resid, normal, x0, tol: float = 1e-12, max_iter: int = 200):
    """A plain Levenberg–Marquardt on the normal equations: resid(x) → r, normal(x) → (JᵀJ, Jᵀr);
    Marquardt's damping λ·diag(JᵀJ); stops when the cost or the step changes by less than ``tol``
    (relative) or after ``max_iter`` Jacobians. For fits whose Jacobian is sparse (``mrcal_fit``)."""
    x = np.array(x0, float)
    r = resid(x)
    cost, lam = r @ r, 1e-3
    for _ in range(max_iter):
        A, g = normal(x)
        d = np.maximum(np.diag(A), 1e-300 + 1e-12 * np.diag(A).max())
        while True:
            step = np.linalg.solve(A + lam * np.diag(d), -g)
            rn = resid(x + step)
            cn = rn @ rn
            if cn <= cost:
                break
            lam *= 4
            if lam > 1e30:
                return x
        done = cost - cn <= tol * cost or np.linalg.norm(step) <= tol * (np.linalg.norm(x) + tol)
        x, r, cost, lam = x + step, rn, cn, lam / 3
        if done:
            return x
    return x


def data_region(p: P.Params, theta_data: float, size, n: int = 72):
    """The image region the calibration data reached — the pixels of rays at θ = ``theta_data``, at
    ``n`` azimuths, clipped to the image — as a closed polygon (n + 1, 2): mrcal's
    ``valid_intrinsics_region``. NOT IN PAPER."""
    phi = np.linspace(-np.pi, np.pi, n, endpoint=False)
    uv = forward.project_directions(np.full(n, theta_data), phi, p)
    W, H = size
    uv = np.column_stack([np.clip(uv[:, 0], -0.5, W - 0.5), np.clip(uv[:, 1], -0.5, H - 0.5)])
    return np.vstack([uv, uv[:1]])


def write_mrcal(model, v, theta_max, size, out: Path, source="", theta_data=None):
    import mrcal
    W, H = size
    if not models.get(model).generic:
        lens, intr, note = "LENSMODEL_OPENCV4", np.asarray(v, float), f"kbref export {source}: delta8 = LENSMODEL_OPENCV4 exactly"
    else:
        p = P.Params(v)
        tm = theta_max or float(radial.stationary_theta(p.k)) * 0.999
        lens, intr, emax, erms = mrcal_fit(p, tm, size)
        note = (f"kbref export {source}: kbref {model} FITTED by {lens.split('_order')[0]} over the image "
                f"(pixels every 8 px inside {100 * MRCAL_FIT_RADIUS_FRACTION:g} % of r(theta_max = {np.degrees(tm):.2f} deg)): "
                f"reprojection error max {emax:.4f} px, RMS {erms:.4f} px")
    region = None
    if theta_data is not None and models.get(model).generic:
        region = data_region(P.Params(v), theta_data, size)
        note += f"; valid_intrinsics_region: where the calibration data reach, theta <= {np.degrees(theta_data):.2f} deg"
    m = mrcal.cameramodel(intrinsics=(lens, intr), imagersize=np.array([W, H]), extrinsics_rt_fromref=np.zeros(6),
                          valid_intrinsics_region=region)
    with open_output(out) as f:
        m.write(f, note=note)
    return note


def export(path, fmt: str, out, image_size=None) -> str:
    """Write ``out`` in ``fmt`` from the kbref calibration/model JSON ``path``; returns a one-line summary."""
    if fmt not in FORMATS:
        raise InputError(f"--to: unknown format {fmt!r}, expected one of {', '.join(FORMATS)}")
    check_output(out)
    model, v, tm, size = load_calibration(path)
    td = load_json(path, "calibration or model JSON").get("theta_data_max")      # a result's field, or absent
    if td is not None:
        if isinstance(td, bool) or not isinstance(td, (int, float)) or not np.isfinite(td) or td <= 0:
            raise InputError(f"{path}: field 'theta_data_max' must be a positive number (radians), got {quote(td)}")
        td = float(td) if tm is None else min(float(td), tm)        # the data cannot reach past the field
    val = validity(tm, td)
    size = checked_size(list(image_size), "--image-size") if image_size else size
    size = _size(size, path)
    out = Path(out)
    src = Path(path).name
    if fmt == "opencv":
        if models.get(model).generic:
            _p9(model, v, path, "the OpenCV fisheye export")
        write_output(out, opencv_yaml(model, v, size, src, val))
        return f"wrote {out} (OpenCV {'fisheye' if models.get(model).generic else 'standard'} model)"
    if fmt == "mrcal":
        return f"wrote {out}: " + write_mrcal(model, v, tm, size, out, src, td)
    p = _p9(model, v, path, f"the {fmt} export")
    if fmt == "kalibr":
        write_output(out, kalibr_yaml(p, size, src, val))
    else:
        write_output(out, colmap_line(p, size, val=val))
    return f"wrote {out} ({fmt}, from {model})"


# ---------------------------------------------------------------------------------------
# Readers
# ---------------------------------------------------------------------------------------
def read_opencv_fisheye(path):
    """(p9 Params, image size or None) from an OpenCV FileStorage YAML/XML with ``camera_matrix``
    (or ``K``) and ``distortion_coefficients`` (or ``D``) of 4 entries. Validated: a 3×3 K of
    the form [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0 (a non-zero skew s is refused
    by the conversion: the paper's model has none), finite D, whole positive image sides."""
    import cv2
    path = Path(path)
    read_text(path, "OpenCV FileStorage file", 64 * 1024 * 1024)        # a regular, readable text file
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except Exception as e:  # noqa: BLE001 - cv2 raises cv2.error or SystemError on any malformed file
        raise InputError(f"{path}: not an OpenCV FileStorage file ({str(e).strip().splitlines()[-1][:120]})") from None
    try:
        if not fs.isOpened():
            raise InputError(f"{path}: OpenCV cannot open it as FileStorage YAML/XML")

        def mat(*names):
            for n in names:
                node = fs.getNode(n)
                if not node.empty():
                    M = node.mat() if node.isMap() else None
                    if M is None:
                        raise InputError(f"{path}: field {n!r} is not an opencv-matrix")
                    return np.asarray(M, float)
            raise InputError(f"{path}: missing field {' or '.join(repr(n) for n in names)}")
        K = mat("camera_matrix", "K")
        D = mat("distortion_coefficients", "D")

        def side(name):
            node = fs.getNode(name)
            if node.empty():
                return None
            if not node.isInt() or not 1 <= node.real() <= MAX_IMAGE_SIDE:
                shown = node.string() if node.isString() else node.real()
                raise InputError(f"{path}: {name} must be a whole number of pixels in 1 … {MAX_IMAGE_SIDE}, "
                                 f"got {quote(shown)}")
            return int(node.real())
        w, h = side("image_width"), side("image_height")
    finally:
        fs.release()
    if K.shape != (3, 3):
        raise InputError(f"{path}: camera_matrix must be 3x3, got {K.shape}")
    if D.size != 4:
        raise InputError(f"{path}: distortion_coefficients has {D.size} entries; an OpenCV fisheye model has 4")
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(D))):
        raise InputError(f"{path}: camera_matrix and distortion_coefficients must be finite")
    if K[2, 2] != 1 or K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0:
        raise InputError(f"{path}: camera_matrix must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]]; its last row is "
                         f"{K[2].tolist()} and K[1,0] = {K[1, 0]!r}")
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise InputError(f"{path}: camera_matrix focal lengths fx = {K[0, 0]!r}, fy = {K[1, 1]!r} must be > 0")
    if (w is None) != (h is None):
        raise InputError(f"{path}: give both image_width and image_height, or neither")
    return conversions.opencv_fisheye_to_p9(K, D), ((w, h) if w is not None else None)


def _yaml_list(text, key, n, path):
    m = re.search(rf"^\s*{key}\s*:\s*\[([^\]]*)\]", text, re.M)
    if not m:
        raise InputError(f"{path}: missing field {key!r} (a [list] of {n} numbers)")
    try:
        vals = [float(x) for x in m.group(1).split(",") if x.strip()]
    except ValueError:
        raise InputError(f"{path}: field {key!r} must hold numbers") from None
    if len(vals) != n:
        raise InputError(f"{path}: field {key!r} has {len(vals)} entries, expected {n}")
    if not np.all(np.isfinite(vals)):
        raise InputError(f"{path}: field {key!r} must be finite")
    return vals


def read_kalibr(path, camera: str = "cam0"):
    """(p9 Params, image size) from a Kalibr camchain YAML (``pinhole`` + ``equidistant``)."""
    path = Path(path)
    text = read_text(path, "Kalibr camchain YAML")
    block = re.search(rf"^{camera}\s*:\s*\n((?:[ \t]+.*\n?)*)", text, re.M)
    if not block:
        raise InputError(f"{path}: no camera {camera!r} in the camchain")
    body = block.group(1)
    model = re.search(r"^\s*camera_model\s*:\s*(\S+)", body, re.M)
    dist = re.search(r"^\s*distortion_model\s*:\s*(\S+)", body, re.M)
    if not model or model.group(1) != "pinhole" or not dist or dist.group(1) != "equidistant":
        raise InputError(f"{path}: {camera}: expected camera_model: pinhole and distortion_model: equidistant "
                         f"(Kalibr pinhole-equi), got {model.group(1) if model else None!r} / "
                         f"{dist.group(1) if dist else None!r}")
    fu, fv, pu, pv = _yaml_list(body, "intrinsics", 4, f"{path}: {camera}")
    D = _yaml_list(body, "distortion_coeffs", 4, f"{path}: {camera}")
    W, H = _yaml_list(body, "resolution", 2, f"{path}: {camera}")
    if not (fu > 0 and fv > 0):
        raise InputError(f"{path}: {camera}: intrinsics fu = {fu!r}, fv = {fv!r} must be > 0")
    if not all(float(x).is_integer() for x in (W, H)):
        raise InputError(f"{path}: {camera}: resolution must be whole numbers of pixels, got [{W!r}, {H!r}]")
    size = checked_size([int(W), int(H)], f"{path}: {camera}: resolution")
    K = np.array([[fu, 0, pu], [0, fv, pv], [0, 0, 1.0]])
    return conversions.opencv_fisheye_to_p9(K, D), size


def import_model(path, fmt: str, out) -> str:
    if fmt == "opencv":
        p, size = read_opencv_fisheye(path)
    elif fmt == "kalibr":
        p, size = read_kalibr(path)
    else:
        raise InputError(f"--from: unknown format {fmt!r}, expected opencv or kalibr")
    check_output(out)
    tm = float(radial.stationary_theta(p.k))
    d = {"model": "p9", "params": {n: float(p.vector[P.INDEX[n]]) for n in P.NAMES if P.MASKS["p9"][P.INDEX[n]]},
         "theta_max": min(tm, np.pi / 2),
         "source": f"imported from {Path(path).name} ({fmt}); theta_max limited to 90 deg, the range "
                   "OpenCV's fisheye model can represent"}
    if size:
        d["image_size"] = list(size)
    import json
    write_output(out, json.dumps(d, indent=1, allow_nan=False) + "\n")
    return f"wrote {out} (p9 from {fmt})"
