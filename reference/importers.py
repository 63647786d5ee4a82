"""The importers of ``kbref observations``: anyone's corner data → kbref-observations-1.

mrgingham's corners.vnl, chessboard images (OpenCV's detector), a BabelCalib dataset, OpenCV
FileStorage point lists and Bouguet's MATLAB calib_data.mat; each function's docstring states its
format's conventions (pixel origin, units, order). NOT IN PAPER. The converters that made the
committed fixtures/observations/ with these importers are ``kbref.compare.common.fixture_import``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .observations import FORMAT


def nominal_dict(projection, f_px, tmax_deg) -> dict:
    return {"projection": projection, "focal_length_px": f_px, "theta_max_deg": tmax_deg}


def observations_dict(name, size, target, radius, nominal: dict | None, views):
    """A kbref-observations-1 object; ``nominal`` None leaves the lens to be estimated
    (``kbref.calibration.ensure_nominal``)."""
    out = []
    for vid, X, m, *rest in views:           # rest: normals, then weights (each optional, None for none)
        d = {"id": vid, "object_points": np.asarray(X, float).tolist(),
             "image_points": np.asarray(m, float).tolist()}
        if rest and rest[0] is not None:
            d["object_normals"] = np.asarray(rest[0], float).tolist()
        if len(rest) > 1 and rest[1] is not None:
            d["weights"] = np.asarray(rest[1], float).tolist()
        out.append(d)
    return {"format": FORMAT, "name": name, "image_size": list(size),
            "target": {"type": target, "circle_radius": radius},
            "nominal": nominal, "views": out}


def _filestorage_points(path, cols: int) -> dict:
    """{key: (n, cols) array} of every entry of an OpenCV FileStorage file (XML, YAML or JSON, read by
    ``cv2.FileStorage`` itself) that holds points: an opencv-matrix (n × cols, cols × n, or n × 1 with
    cols channels), a flat sequence of numbers, a sequence of point sequences, or a sequence of such
    matrices (one per view: keys ``KEY[0]``, ``KEY[1]``, …). NOT IN PAPER."""
    import cv2
    from .errors import InputError
    from .io import read_text
    read_text(path, "OpenCV FileStorage file", 256 * 1024 * 1024)   # a regular, readable, bounded text file
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except Exception as e:  # noqa: BLE001 - cv2 raises cv2.error or SystemError on any malformed file
        raise InputError(f"{path}: not an OpenCV FileStorage file ({' '.join(str(e).split())[-100:]})") from None

    def points(node, where):
        if node.isMap():
            m = node.mat()
            if m is None:
                raise InputError(f"{path}: {where}: a map that is not an opencv-matrix")
            a = np.asarray(m, float)
        elif node.isSeq():
            items = [node.at(i) for i in range(node.size())]
            if all(it.isReal() or it.isInt() for it in items):
                a = np.array([it.real() for it in items], float)
            elif all(it.isSeq() for it in items):
                a = np.array([[it.at(j).real() for j in range(it.size())] for it in items], float)
            elif all(it.isString() for it in items):
                return None                            # a list of names (image files, …): not points
            else:
                raise InputError(f"{path}: {where}: a sequence of numbers and text mixed (e.g. "
                                 f"{next(it.string() for it in items if it.isString())[:20]!r}), not points")
        else:
            return None
        if a.ndim == 3:
            a = a.reshape(-1, a.shape[-1])
        if a.ndim == 2 and a.shape[1] != cols and a.shape[0] == cols:
            a = a.T
        if a.size == 0 or a.size % cols or not np.all(np.isfinite(a)):
            raise InputError(f"{path}: {where}: {a.size} numbers, expected a positive multiple of {cols} finite ones")
        return a.reshape(-1, cols)
    out = {}
    where = "its root"
    try:
        root = fs.root()
        for key in root.keys():
            where = key
            node = fs.getNode(key)
            if node.isSeq() and node.size() and node.at(0).isMap():        # one matrix per view
                for i in range(node.size()):
                    where = f"{key}[{i}]"
                    a = points(node.at(i), where)
                    if a is not None:
                        out[where] = a
            else:
                a = points(node, key)
                if a is not None:
                    out[key] = a
            if node.isString() and node.string().strip():
                try:
                    vals = np.array(node.string().split(), float)
                except ValueError:
                    raise InputError(f"{path}: {key}: text, not numbers ({node.string().strip()[:40]!r})") from None
                raise InputError(f"{path}: {key}: {vals.size} numbers written as text, not an opencv-matrix or a "
                                 "sequence (cv2.FileStorage writes matrices as opencv-matrix)")
    except cv2.error as e:
        raise InputError(f"{path}: {where}: OpenCV cannot read it as a matrix or a sequence of numbers "
                         f"({' '.join(str(e).split())[-80:]})") from None
    finally:
        fs.release()
    return out


def from_opencv(object_file, image_file, image_size, nominal: dict, name: str, keys=None) -> dict:
    """Target points and pixels per view from OpenCV FileStorage files, XML, YAML or JSON (``_filestorage_points``):
    the views are the entries ``keys`` names (``--keys``), else every entry present in both files, in
    natural order of their names (OpenCV's fisheye test data: ``image_0`` …; or ``KEY[i]`` of a
    sequence of matrices, where the two files' sequences pair up by position). OpenCV's pixel (0, 0)
    is the centre of the top-left pixel, as kbref's. NOT IN PAPER."""
    from .errors import InputError
    from .observations import natural_key
    obj = _filestorage_points(object_file, 3)
    img = _filestorage_points(image_file, 2)
    if keys is None:
        keys = sorted(set(obj) & set(img), key=natural_key)
        if not keys:
            seq_o = sorted((k for k in obj if k.endswith("]")), key=natural_key)
            seq_i = sorted((k for k in img if k.endswith("]")), key=natural_key)
            if seq_o and len(seq_o) == len(seq_i):
                pairs = list(zip(seq_o, seq_i))
            else:
                raise InputError(f"{image_file}: no entry holds pixels under a name {object_file} also uses for target "
                                 f"points (found {sorted(img)[:3]} and {sorted(obj)[:3]}); name them with --keys")
        else:
            pairs = [(k, k) for k in keys]
    else:
        missing = [k for k in keys if k not in obj or k not in img]
        if missing:
            raise InputError(f"--keys: {missing[0]!r} is not an entry of points in both {object_file} and {image_file}")
        pairs = [(k, k) for k in keys]
    views = []
    for ko, ki in pairs:
        if len(obj[ko]) != len(img[ki]):
            raise InputError(f"{image_file}: {ki}: {len(img[ki])} pixels, but {object_file}: {ko} has {len(obj[ko])} points")
        views.append((ki, obj[ko], img[ki]))
    d = observations_dict(name, image_size, "chessboard", None, nominal, views)
    return _validated(d, str(image_file))


def from_babelcalib(base, image_size, nominal: dict, name: str, scale: float = 10.0) -> dict:
    """A BabelCalib dataset folder: the target description ``*.dsc`` (boards of corner nodes,
    coordinates × ``scale`` — BabelCalib's are in cm, × 10 gives mm), the boards' poses in the target
    ``*.tp`` (``_babelcalib_poses``: several boards, a cube for instance, become one target, planar or
    not) and ``corners/{train,test}/*.orpc`` (per image: rows of board id, node id, …, u, v, 0-based
    pixels = kbref's); the dataset's test split becomes ``held_out_views``."""
    from .errors import InputError
    base = Path(base)
    dsc = sorted(base.glob("*.dsc"))
    if len(dsc) != 1:
        raise InputError(f"{base}: expected one BabelCalib .dsc file, found {len(dsc)}")
    from .io import read_text
    nodes = {}
    lines = read_text(dsc[0], "BabelCalib .dsc file").splitlines()

    def numbers(text, path, line, at_least):
        try:
            vals = [float(x) for x in text.split(",")]
        except ValueError:
            raise InputError(f"{path}: line {line}: expected comma-separated numbers, got {text[:40]!r}") from None
        if len(vals) < at_least or not np.all(np.isfinite(vals)):
            raise InputError(f"{path}: line {line}: expected at least {at_least} finite numbers, got {text[:40]!r}")
        return vals
    k = 0
    while k < len(lines):
        head = [x.strip() for x in lines[k].split(",")]
        if len(head) == 4 and head[0].lstrip("-").isdigit():
            if not (head[1].isdigit() and head[2].isdigit() and int(head[1]) >= 2 and int(head[2]) >= 2):
                raise InputError(f"{dsc[0]}: line {k + 1}: a board header needs whole sizes ≥ 2, got {lines[k][:40]!r}")
            bid, n, m = int(head[0]), int(head[1]), int(head[2])
            count = (n - 1) * (m - 1)
            if k + 2 + count > len(lines):
                raise InputError(f"{dsc[0]}: board {bid}: {count} corner nodes announced at line {k + 1}, the file "
                                 f"ends after {len(lines) - k - 2}")
            rows = [numbers(ln, dsc[0], k + 3 + j, 6) for j, ln in enumerate(lines[k + 2:k + 2 + count])]
            nodes[bid] = np.array([[r[3] * scale, r[4] * scale, r[5] * scale] for r in rows])
            k += 2 + count
        else:
            k += 1
    if 0 not in nodes:
        raise InputError(f"{dsc[0]}: no board 0")
    poses = _babelcalib_poses(base, dsc[0], set(nodes), numbers)
    for bid in nodes:                                  # every board into the target's frame (.tp)
        R, t = poses.get(bid, (np.eye(3), np.zeros(3)))
        nodes[bid] = nodes[bid] @ R.T + t * scale
    views = {"train": [], "test": []}
    for split in ("train", "test"):
        for f in sorted((base / "corners" / split).glob("*.orpc")):
            text = read_text(f, "BabelCalib .orpc file").splitlines()
            rows = [numbers(ln, f, j + 6, 5) for j, ln in enumerate(text[5:]) if ln.strip()]
            if not rows:
                raise InputError(f"{f}: no corner rows after its 5 header lines")
            a = np.array([r[:5] for r in rows])
            X = np.empty((len(a), 3))
            for k, (b, node) in enumerate(a[:, :2]):
                if b not in nodes:
                    raise InputError(f"{f}: line {k + 6}: board {b:g} is not a board of {dsc[0].name} "
                                     f"(boards {sorted(nodes)})")
                if node != round(node) or not 0 <= node < len(nodes[b]):
                    raise InputError(f"{f}: line {k + 6}: node id {node:g} is not a node of board {b:g} "
                                     f"(0 … {len(nodes[b]) - 1})")
                X[k] = nodes[b][int(node)]
            views[split].append((f"{split}/{f.stem}", X, a[:, 3:5]))
    obs = observations_dict(name, image_size, "chessboard", None, nominal, views["train"] + views["test"])
    obs["held_out_views"] = [v[0] for v in views["test"]]
    return _validated(obs, str(base))


#: A Bouguet file's n_ima above this is no calibration (issue #31: a too-large n_ima was looped over).
BOUGUET_MAX_IMAGES = 100_000


def _babelcalib_poses(base, dsc, boards, numbers) -> dict:
    """{board id: (R (3, 3), t (3,))} from the dataset's ``.tp`` file: per board a line with its id,
    then the 3 × 4 [R | t] taking board coordinates into the target's frame (t in the .dsc's unit).
    Without a .tp file a single board 0 is the target itself; with several boards the file is needed.
    R must be a rotation (RᵀR = I to 1e-6). NOT IN PAPER (BabelCalib's format)."""
    from .errors import InputError
    from .io import read_text
    tp = sorted(Path(base).glob("*.tp"))
    if not tp:
        if boards != {0}:
            raise InputError(f"{dsc}: {len(boards)} boards but no .tp file with their poses in the target")
        return {}
    lines = [ln for ln in read_text(tp[0], "BabelCalib .tp file").splitlines() if ln.strip()]
    out, k = {}, 0
    while k < len(lines):
        head = lines[k].strip()
        if not head.lstrip("-").isdigit():
            raise InputError(f"{tp[0]}: line {k + 1}: expected a board id, then 3 lines of [R | t], got {head[:40]!r}")
        rows = [numbers(",".join(lines[k + 1 + r].split()), tp[0], k + 2 + r, 4)
                if k + 1 + r < len(lines) else None for r in range(3)]
        if any(r is None for r in rows):
            raise InputError(f"{tp[0]}: board {head}: the file ends inside its 3 × 4 pose")
        M = np.array([r[:4] for r in rows])
        R, t = M[:, :3], M[:, 3]
        if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
            raise InputError(f"{tp[0]}: board {head}: its R is not a rotation (RᵀR ≠ I or det R < 0)")
        out[int(head)] = (R, t)
        k += 4
    missing = sorted(boards - set(out))
    if missing and boards != {0}:
        raise InputError(f"{tp[0]}: no pose for board(s) {missing}")
    return out


def from_bouguet(mat_path, nominal: dict | None, name: str | None = None) -> dict:
    """Jean-Yves Bouguet's MATLAB calibration toolbox's ``calib_data.mat`` (or ``Calib_Results.mat``)
    → kbref-observations-1: for every active image i, ``x_i`` (2 × N pixels) and ``X_i`` (3 × N
    target points, the toolbox's unit: mm for its example), ``nx`` × ``ny`` the image size. The
    toolbox puts (0, 0) at the centre of the upper-left pixel, as kbref does: no shift (unlike
    files written 1-based by other MATLAB code)."""
    import scipy.io as sio
    from .errors import InputError
    from .io import JSON_MAX_BYTES, regular_file
    regular_file(mat_path, "MATLAB .mat file", JSON_MAX_BYTES)        # not /dev/zero, a FIFO, …: never read forever
    try:
        m = sio.loadmat(str(mat_path))
    except Exception as e:  # noqa: BLE001 - scipy raises several types for a bad file
        raise InputError(f"{mat_path}: not a MATLAB .mat file scipy can read ({type(e).__name__})") from None
    for key in ("n_ima", "nx", "ny"):
        if key not in m:
            raise InputError(f"{mat_path}: no variable {key!r} (expected the Bouguet toolbox's calib_data.mat)")
    def whole(key, lo, hi):
        try:
            v = np.ravel(np.asarray(m[key], float))
        except (TypeError, ValueError):
            raise InputError(f"{mat_path}: {key} must be a number, got {str(m[key])[:40]!r}") from None
        if v.size != 1 or not np.isfinite(v[0]) or v[0] != round(v[0]) or not lo <= v[0] <= hi:
            raise InputError(f"{mat_path}: {key} must be a whole number in {lo} … {hi}, got {str(m[key].tolist())[:40]}")
        return int(v[0])
    from .io import MAX_IMAGE_SIDE
    n = whole("n_ima", 1, BOUGUET_MAX_IMAGES)
    try:
        active = np.ravel(np.asarray(m.get("active_images", np.ones(n)), float)).astype(bool)
    except (TypeError, ValueError):
        raise InputError(f"{mat_path}: active_images must be numbers") from None
    if active.size < n:
        raise InputError(f"{mat_path}: active_images has {active.size} entries for n_ima = {n} images")
    views = []
    for i in range(1, n + 1):
        if not active[i - 1]:
            continue
        if f"x_{i}" not in m or f"X_{i}" not in m:
            raise InputError(f"{mat_path}: image {i} is active but x_{i} or X_{i} is missing")
        try:
            x, X = np.asarray(m[f"x_{i}"], float), np.asarray(m[f"X_{i}"], float)
        except (TypeError, ValueError):
            raise InputError(f"{mat_path}: x_{i} and X_{i} must be numeric arrays") from None
        if x.ndim != 2 or X.ndim != 2:
            raise InputError(f"{mat_path}: x_{i} is {x.shape}, X_{i} is {X.shape}; expected 2 x N and 3 x N")
        if x.shape[0] != 2 or X.shape[0] != 3 or x.shape[1] != X.shape[1]:
            raise InputError(f"{mat_path}: x_{i} is {x.shape}, X_{i} is {X.shape}; expected 2 x N and 3 x N")
        if np.all(np.isnan(x)):
            continue                                      # the toolbox's placeholder for a skipped image
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(X))):
            raise InputError(f"{mat_path}: x_{i} or X_{i} holds NaN or infinite entries (an image is skipped only "
                             "when all of x_{i} is NaN)")
        views.append((f"Image{i}", X.T, x.T))
    if not views:
        raise InputError(f"{mat_path}: no active image with corners")
    size = (whole("nx", 1, MAX_IMAGE_SIDE), whole("ny", 1, MAX_IMAGE_SIDE))
    d = observations_dict(name or Path(mat_path).stem, size, "chessboard", None, nominal, views)
    return _validated(d, str(mat_path))


#: The chessboard detectors ``detect_chessboard`` tries, in order (``--detector auto``): OpenCV's
#: sector-based detector with its defaults, then with its exhaustive and accuracy flags, then the
#: classic detector (adaptive threshold, normalised image, no fast check), which still finds boards
#: the sector-based one misses on strongly curved fisheye views (issue #27: all views of a set where
#: the first found 1 of 15).
DETECTORS = ("sb", "sb-exhaustive", "classic")


def _sub_pixel_window(c, shape) -> int:
    """The half-size of ``cv2.cornerSubPix``'s window for the classic detector's corners: 0.35 of the
    smallest distance between neighbouring corners, 2 … 11 px (a window wider than half a square
    would take in the next corner). NOT IN PAPER."""
    nx, ny = shape
    g = c.reshape(ny, nx, 2)
    d = min(np.linalg.norm(np.diff(g, axis=1), axis=-1).min(), np.linalg.norm(np.diff(g, axis=0), axis=-1).min())
    return int(np.clip(0.35 * d, 2, 11))


def detect_chessboard(img, corners, also_transposed: bool = False, detectors=("sb",)):
    """(corners (nx·ny, 2) in pixels, (nx, ny), detector) of a chessboard in a grayscale image, or
    (None, None, None): each of ``detectors`` (``DETECTORS``) in turn — ``cv2.findChessboardCornersSB``
    then ``cv2.cornerSubPix`` with a 5×5 window (as Bouguet's toolbox, wintx = winty = 5); the
    classic ``cv2.findChessboardCorners`` then ``cv2.cornerSubPix`` with ``_sub_pixel_window``. With
    ``also_transposed`` an (ny, nx) board is tried when the (nx, ny) one is not found. OpenCV's pixel
    (0, 0) is the centre of the top-left pixel, as kbref's. The corners come row by row, x fastest:
    the order of ``synthetic.board_points``."""
    import cv2
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
    shapes = [tuple(corners)] + ([tuple(corners)[::-1]] if also_transposed else [])
    for det in detectors:
        for shape in shapes:
            if det == "classic":
                flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
                ok, c = cv2.findChessboardCorners(img, shape, flags=flags)
                if ok:
                    w = _sub_pixel_window(c.reshape(-1, 2), shape)
                    c = cv2.cornerSubPix(img, c.astype(np.float32), (w, w), (-1, -1), crit)
            else:
                flags = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY if det == "sb-exhaustive" else 0
                ok, c = cv2.findChessboardCornersSB(img, shape, flags=flags)
                if ok:
                    c = cv2.cornerSubPix(img, c.astype(np.float32), (5, 5), (-1, -1), crit)
            if ok:
                return c.reshape(-1, 2).astype(float), shape, det
    return None, None, None


def charuco_board(squares, square: float, marker: float, dictionary: str):
    """OpenCV's ChArUco board of ``squares`` = (nx, ny) squares, square and marker sides in the unit of
    the result, ArUco ``dictionary`` (a cv2.aruco name, e.g. DICT_4X4_50). NOT IN PAPER."""
    import cv2
    from .errors import InputError
    if not hasattr(cv2.aruco, dictionary) or not dictionary.startswith("DICT_"):
        raise InputError(f"--dictionary: {dictionary!r} is not an ArUco dictionary of cv2.aruco (e.g. DICT_4X4_50)")
    if not 0 < marker < square:
        raise InputError(f"--marker-size {marker:g} must lie between 0 and the square size {square:g}")
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    return cv2.aruco.CharucoBoard(tuple(squares), float(square), float(marker), d)


#: A ChArUco view needs this many corners to count (a pose needs 4; a few more guard against a wrong
#: marker read).
CHARUCO_MIN_CORNERS = 6


def detect_charuco(img, board):
    """(corners (n, 2) px, their object points (n, 3)) of a ChArUco board in a grayscale image, or
    (None, None) with fewer than ``CHARUCO_MIN_CORNERS``: ``cv2.aruco.CharucoDetector`` (markers,
    then the chessboard corners between them, interpolated and refined by OpenCV). A partial board
    is a view: the markers name its corners. NOT IN PAPER."""
    import cv2
    cc, ci, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(img)
    if cc is None or ci is None or len(ci) < CHARUCO_MIN_CORNERS:
        return None, None
    X = np.asarray(board.getChessboardCorners(), float)[np.asarray(ci).ravel()]
    # OpenCV's ChArUco corners carry a +0.5 px bias in both coordinates (its refinement shifts them by
    # half a pixel: OpenCV issue #25539, fixed after 4.10 by pull request #28380); refined again here
    # by cv2.cornerSubPix, which converges to the saddle point in OpenCV's (and kbref's) convention
    # whatever the start, so the result does not depend on the OpenCV version
    c = np.asarray(cc, np.float32).reshape(-1, 2)
    d = np.linalg.norm(c[:, None] - c[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    w = int(np.clip(0.35 * np.median(d.min(axis=1)), 2, 11))
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
    c = cv2.cornerSubPix(img, c.reshape(-1, 1, 2), (w, w), (-1, -1), crit)
    return np.asarray(c, float).reshape(-1, 2), X


# ---------------------------------------------------------------------------------------
# ---------------------------------------------------------------------------------------
def parse_nominal(text: str | None):
    """``PROJECTION:F_PX:THETA_MAX_DEG`` (e.g. ``equidistance:500:90``) → the observations'
    ``nominal`` object, validated as the observations reader validates it; None (not given) →
    None: the lens is estimated at calibration (``kbref.calibration.ensure_nominal``)."""
    from .errors import InputError
    if text is None:
        return None
    parts = str(text).split(":")
    if len(parts) != 3:
        raise InputError(f"--nominal: expected PROJECTION:F_PX:THETA_MAX_DEG, got {text!r}")
    try:
        f, tmax = float(parts[1]), float(parts[2])
    except ValueError:
        raise InputError(f"--nominal: focal length and θmax must be numbers, got {text!r}") from None
    return {"projection": parts[0], "focal_length_px": f, "theta_max_deg": tmax}


def _validated(d: dict, where: str) -> dict:
    """Every importer's output goes through the observations reader's checks."""
    from . import observations
    observations.parse(d, where)
    return d


#: mrgingham's decimation levels run from 0 (full resolution) to a few; above this a level is not one
#: (2^−60 is below every weight ratio a fit can use).
MAX_LEVEL = 60


def level_weight(level: float) -> float:
    """mrgingham's decimation level l → the point's weight 2^−l (mrcal's ``weight_column_kind='level'``):
    a corner found only at half resolution is known half as well. Level '-' or < 0: the corner was
    not detected (mrcal-cull-corners writes it so), and the point is left out. NOT IN PAPER."""
    return 0.5 ** level


def from_mrgingham(vnl, corners, spacing: float, image_size, nominal: dict, name: str | None = None) -> dict:
    """mrgingham's ``corners.vnl`` (vnlog: ``filename x y [level]``, one row per corner, ``-`` for
    an image without a board) → kbref-observations-1. mrgingham reports the nx·ny corners of a
    square grid row by row in pixels whose (0, 0) is the centre of the top-left pixel (mrcal's
    convention, kbref's too: no shift). Object points: ``synthetic.board_points`` order. With a
    level column each point gets the weight ``level_weight(level)`` (observations ``weights``,
    honoured by Step 4, the residuals and the uncertainty), and a corner whose level is ``-`` or
    negative is left out. The views come in natural order of their file names (mrgingham writes
    them in the order its threads finish: the same images give the same observations, and the same
    held-out views, on every run)."""
    from .errors import InputError
    from .io import read_text
    from .synthetic import board_points
    text = read_text(vnl, "mrgingham corners.vnl")
    by_image, order = {}, []
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.startswith("#"):
            continue
        cells = line.split()
        if len(cells) < 3:
            raise InputError(f"{vnl}: line {n}: expected 'filename x y [level]', got {line[:60]!r}")
        if cells[0] not in by_image:
            by_image[cells[0]] = []
            order.append(cells[0])
        if cells[1] == "-":
            continue
        try:
            x, y = float(cells[1]), float(cells[2])
            level = None if len(cells) < 4 else (-1.0 if cells[3] == "-" else float(cells[3]))
        except ValueError:
            raise InputError(f"{vnl}: line {n}: x, y (and level) must be numbers, got {' '.join(cells[1:4])!r}") from None
        if level is not None and not (np.isfinite(level) and level <= MAX_LEVEL):
            raise InputError(f"{vnl}: line {n}: level {cells[3]!r} is not a decimation level (a number from 0 to "
                             f"{MAX_LEVEL}, or '-' for a corner not detected)")
        by_image[cells[0]].append((x, y, level))
    nx, ny = corners
    X = board_points(corners, spacing)
    views = []
    from .observations import natural_key
    for img in sorted(order, key=natural_key):         # by file name: mrgingham's own order varies run to run
        pts = by_image[img]
        if not pts:
            continue                                    # mrgingham found no board in this image
        if len(pts) != nx * ny:
            raise InputError(f"{vnl}: image {img}: {len(pts)} corners, expected {nx}x{ny} = {nx * ny}")
        levels = [lv for _, _, lv in pts]
        m = np.array([(x, y) for x, y, _ in pts])
        if all(lv is None for lv in levels):
            views.append((Path(img).stem, X, m))
            continue
        lv = np.array([0.0 if lv is None else lv for lv in levels])
        keep = lv >= 0
        if keep.sum() == 0:
            continue                                    # every corner of this board culled
        views.append((Path(img).stem, X[keep], m[keep], None, level_weight(lv[keep])))
    if not views:
        raise InputError(f"{vnl}: no image with a detected board")
    d = observations_dict(name or Path(vnl).stem, image_size, "chessboard", None, nominal, views)
    return _validated(d, str(vnl))


#: Images above this many pixels are refused by ``from_images`` (issue #31: a 20000 × 20000 image ran
#: for minutes); the largest camera sensors in use have about 100 megapixels.
MAX_IMAGE_PIXELS = 150_000_000
MAX_IMAGE_SIDE_NOTE = (f"{MAX_IMAGE_PIXELS // 1_000_000} the chessboard detectors are run on (they take minutes "
                       "there); downscale the images and the result's pixels with them")


def circle_grid_points(grid: tuple[int, int], spacing: float, asymmetric: bool = False) -> np.ndarray:
    """The centres of a circle grid of (n per row, n rows), row by row, in OpenCV's layout
    (``findCirclesGrid``'s order): symmetric (i·s, j·s, 0); asymmetric ((2i + j mod 2)·s, j·s, 0),
    s the distance between neighbours of a row's diagonal (OpenCV's sample calibration). NOT IN PAPER."""
    from .synthetic import board_points
    X = board_points(grid, spacing)                         # (i·s, j·s, 0), row by row: the symmetric grid
    if asymmetric:
        X[:, 0] = 2 * X[:, 0] + (np.rint(X[:, 1] / spacing) % 2) * spacing
    return X


def detect_circle_grid(img, grid, asymmetric: bool = False):
    """(centres (N, 2), detector) of a circle grid — ``cv2.findCirclesGrid`` with its default blob
    detector, then with CALIB_CB_CLUSTERING (which copes with the perspective and distortion of
    wide lenses) — or (None, None). The centres are the blobs' centroids: the image of a circle's
    centroid, not of its centre, which the centroid correction of Section 4.2 (target type
    "circles") accounts for. Pixel (0, 0) is the centre of the top-left pixel (OpenCV's and
    kbref's). NOT IN PAPER."""
    import cv2
    base = cv2.CALIB_CB_ASYMMETRIC_GRID if asymmetric else cv2.CALIB_CB_SYMMETRIC_GRID
    for label, flags in (("circles", base), ("circles-clustering", base | cv2.CALIB_CB_CLUSTERING)):
        ok, c = cv2.findCirclesGrid(img, tuple(grid), flags=flags)
        if ok and c is not None and len(c) == grid[0] * grid[1]:
            return c.reshape(-1, 2).astype(float), label
    return None, None


def from_images(paths, corners, spacing: float, nominal: dict | None, name: str = "images", log=None,
                detectors=DETECTORS, charuco=None, circles=None) -> dict:
    """Images of a chessboard (or, with ``charuco`` = ``charuco_board(...)``, of a ChArUco board;
    with ``circles`` = {"radius", "asymmetric"}, of a circle grid of ``corners`` circles) →
    kbref-observations-1, the corners found by ``detect_chessboard`` with ``detectors`` in order
    (or ``detect_charuco``, ``detect_circle_grid``). Images without a board are skipped; ``log`` gets one line per image
    (found by which detector, corners, sharpness — the variance of the image's Laplacian — or not
    found by any), and the observations' ``import_notes`` the same as records. All images must have
    one size. NOT IN PAPER."""
    import cv2
    from .errors import InputError
    from .synthetic import board_points
    X = board_points(corners, spacing) if charuco is None else None
    if circles is not None:
        X = circle_grid_points(corners, spacing, circles.get("asymmetric", False))
    views, size, notes = [], None, []
    for path in sorted(map(str, paths)):
        img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise InputError(f"{path}: not an image OpenCV can read")
        if img.size > MAX_IMAGE_PIXELS:
            raise InputError(f"{path}: {img.shape[1]}x{img.shape[0]} px = {img.size / 1e6:.0f} megapixels, above the "
                             f"{MAX_IMAGE_SIDE_NOTE}")
        if size is None:
            size = (img.shape[1], img.shape[0])
        elif size != (img.shape[1], img.shape[0]):
            raise InputError(f"{path}: {img.shape[1]}x{img.shape[0]} px, the other images are {size[0]}x{size[1]}")
        sharp = float(cv2.Laplacian(img, cv2.CV_64F).var())
        if circles is not None:
            c, det = detect_circle_grid(img, corners, circles.get("asymmetric", False))
            Xv = X
        elif charuco is None:
            c, _, det = detect_chessboard(img, corners, detectors=detectors)
            Xv = X
        else:
            c, Xv = detect_charuco(img, charuco)
            det = "charuco"
        if c is None:
            tried = ("ChArUco markers and corners" if charuco is not None else
                     "findCirclesGrid, then with clustering" if circles is not None else ", ".join(detectors))
            notes.append({"image": Path(path).name, "found": False, "tried": tried, "sharpness": round(sharp, 1)})
            if log:
                log(f"{path}: no board found (tried {tried}; sharpness {sharp:.0f}); skipped")
            continue
        notes.append({"image": Path(path).name, "found": True, "detector": det, "corners": len(c),
                      "sharpness": round(sharp, 1)})
        if log:
            log(f"{path}: {len(c)} corners by {det} (sharpness {sharp:.0f})")
        views.append((Path(path).stem, Xv, c))
    if not views:
        what = ("ChArUco board" if charuco is not None else
                f"{corners[0]}x{corners[1]} circle grid" if circles is not None else f"{corners[0]}x{corners[1]} chessboard")
        tried = ("the ChArUco detector" if charuco is not None else
                 "findCirclesGrid, with and without clustering" if circles is not None else ", ".join(detectors))
        raise InputError(f"none of the {len(list(paths))} images shows a {what} (tried {tried})")
    d_circle = None
    if nominal is None:
        circle, why = find_image_circle([cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in sorted(map(str, paths))])
        d_circle = {"found": circle is not None, "why": why}
        if circle is not None:
            # Step 1 with the image circle (Section 4.1): an equidistance lens of 180° whose circle
            # this is; Step 4 refines it. NOT IN PAPER: the paper measures the ellipse by hand.
            nominal = nominal_dict("equidistance", float((circle["a"] + circle["b"]) / np.pi), 90.0)
            nominal["image_circle"] = circle
            if log:
                log(f"no --nominal: a circular fisheye, image circle centre ({circle['u0']:.1f}, {circle['v0']:.1f}), "
                    f"semi-axes {circle['a']:.1f} x {circle['b']:.1f} px ({why}); nominal equidistance 180° from it")
        elif log:
            log(f"no --nominal and no image circle found: {why}; kbref calibrate estimates the lens from the data")
    if circles is None:
        d = observations_dict(name, size, "chessboard", None, nominal, views)
    else:
        d = observations_dict(name, size, "circles", float(circles["radius"]), nominal, views)
    d["import_notes"] = {"images": notes}
    if d_circle is not None:
        d["import_notes"]["image_circle"] = d_circle
    return _validated(d, name)


#: ``image_circle``: the lit region's boundary (where it is not the image's edge) must follow one
#: axis-aligned ellipse to CIRCLE_FIT_TOL of its size (RMS, over the points kept), the region cover
#: CIRCLE_AREA of the image (a full-frame lens lights everything), and at least CIRCLE_INLIERS of the
#: boundary lie within CIRCLE_BAND of that ellipse, spread over CIRCLE_SPAN_DEG of its angle: the rest
#: may be dents (a dark object at the rim) or a cut (the circle clipped by the image's edges).
CIRCLE_FIT_TOL, CIRCLE_AREA = 0.01, (0.2, 0.92)
CIRCLE_BAND, CIRCLE_INLIERS, CIRCLE_SPAN_DEG = 0.03, 0.6, 180.0


def image_circle(images):
    """``find_image_circle``'s ellipse, or None."""
    return find_image_circle(images)[0]


def find_image_circle(images):
    """The image circle of a circular fisheye — the ellipse ((u − u0)/a)² + ((v − v0)/b)² = 1 that
    bounds the lit part of the images (Section 4.1, Step 1) — and why not, when the images do not
    show one: (circle or None, reason). The per-pixel maximum over the images, thresholded at a tenth
    of its range; its largest region's boundary, less the pixels on the image's edge (a circle cut by
    the edges), fitted by ``cv2.fitEllipse`` and refitted to the points within CIRCLE_BAND of the fit
    (dents: dark objects at the rim) until the set settles. NOT IN PAPER (the paper leaves how the
    ellipse is found open)."""
    import cv2
    stack = np.max(np.stack([np.asarray(i, float) for i in images]), axis=0)
    lo, hi = np.percentile(stack, 1), np.percentile(stack, 99)
    if hi - lo < 10:
        if lo > 127:                                  # bright everywhere: lit to the corners
            return None, (f"the per-pixel maximum of the images is bright everywhere ({lo:.0f}–{hi:.0f}, 1st–99th "
                          "percentile): no dark surround, a full-frame lens")
        return None, f"the images have almost no contrast (1st–99th percentile {lo:.0f}–{hi:.0f} of the per-pixel maximum)"
    mask = (stack > lo + 0.1 * (hi - lo)).astype(np.uint8)
    H, W = mask.shape
    ch, cw = max(1, H // 20), max(1, W // 20)
    lit_corners = sum(float(np.mean(mask[sl])) > 0.5 for sl in ((slice(0, ch), slice(0, cw)), (slice(0, ch), slice(W - cw, W)),
                                                               (slice(H - ch, H), slice(0, cw)), (slice(H - ch, H), slice(W - cw, W))))
    if lit_corners >= 3:
        return None, (f"{lit_corners} of the image's 4 corners are lit: no dark surround, a full-frame lens (or a circle "
                      "larger than the image)")
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask)
    if n < 2:
        return None, "nothing is lit in the per-pixel maximum of the images"
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    region = (lab == k).astype(np.uint8)
    frac = region.sum() / region.size
    if frac > CIRCLE_AREA[1]:
        return None, (f"the lit region covers {100 * frac:.0f} % of the image (above {100 * CIRCLE_AREA[1]:.0f} %): no dark "
                      "surround, a full-frame lens")
    if frac < CIRCLE_AREA[0]:
        return None, (f"the lit region covers only {100 * frac:.0f} % of the image (below {100 * CIRCLE_AREA[0]:.0f} %): "
                      "too little to be an image circle")
    contours, _ = cv2.findContours(region, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    c = max(contours, key=len).reshape(-1, 2).astype(float)
    inside = (c[:, 0] > 0) & (c[:, 1] > 0) & (c[:, 0] < W - 1) & (c[:, 1] < H - 1)   # not the image border
    c = c[inside]
    if len(c) < 50:
        return None, f"the lit region's boundary inside the image is only {len(c)} pixels long: the edges cut it away"
    keep = np.ones(len(c), bool)
    for _ in range(10):
        (u0, v0), (d1, d2), ang = cv2.fitEllipse(c[keep].astype(np.float32))
        a, b = (d1 / 2, d2 / 2) if abs(((ang + 45) % 180) - 45) < 45 else (d2 / 2, d1 / 2)
        if not (np.all(np.isfinite([u0, v0, a, b])) and a > 1 and b > 1):
            return None, "the lit region's boundary has no ellipse (a straight or degenerate edge)"
        r = np.hypot((c[:, 0] - u0) / a, (c[:, 1] - v0) / b)
        new = np.abs(r - 1) <= CIRCLE_BAND
        if new.sum() < 5 or np.array_equal(new, keep):
            break
        keep = new
    share = keep.mean()
    ang_deg = np.degrees(np.arctan2((c[keep, 1] - v0) / b, (c[keep, 0] - u0) / a)) if keep.any() else np.zeros(0)
    span = 360.0 - _largest_gap_deg(ang_deg)
    rms = float(np.sqrt(np.mean((r[keep] - 1) ** 2))) if keep.any() else np.inf
    if share < CIRCLE_INLIERS:
        return None, (f"the lit region's boundary is not an ellipse: only {100 * share:.0f} % of it lies within "
                      f"{100 * CIRCLE_BAND:.0f} % of the best one (at least {100 * CIRCLE_INLIERS:.0f} % needed)")
    if span < CIRCLE_SPAN_DEG:
        return None, (f"the ellipse-like part of the boundary spans only {span:.0f}° of the ellipse (at least "
                      f"{CIRCLE_SPAN_DEG:.0f}° needed to fix it)")
    if rms > CIRCLE_FIT_TOL:
        return None, f"the boundary follows the best ellipse only to {100 * rms:.1f} % RMS (within {100 * CIRCLE_FIT_TOL:.0f} % needed)"
    # the region's boundary runs through the outermost lit pixel centres: half a pixel inside the edge
    return {"u0": float(u0), "v0": float(v0), "a": float(a + 0.5), "b": float(b + 0.5)}, (
        f"{100 * share:.0f} % of the boundary inside the image on the ellipse, over {span:.0f}°"
        + (f"; the image's edges cut it" if (~inside).any() else ""))


def _largest_gap_deg(angles) -> float:
    """The largest angular gap (degrees) between sorted angles on the circle (360 for none)."""
    if len(angles) == 0:
        return 360.0
    a = np.sort(np.mod(angles, 360.0))
    gaps = np.diff(np.concatenate([a, [a[0] + 360.0]]))
    return float(gaps.max())
