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
    for vid, X, m, *rest in views:
        d = {"id": vid, "object_points": np.asarray(X, float).tolist(),
             "image_points": np.asarray(m, float).tolist()}
        if rest and rest[0] is not None:
            d["object_normals"] = np.asarray(rest[0], float).tolist()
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


def from_mrgingham(vnl, corners, spacing: float, image_size, nominal: dict, name: str | None = None) -> dict:
    """mrgingham's ``corners.vnl`` (vnlog: ``filename x y [level]``, one row per corner, ``-`` for
    an image without a board) → kbref-observations-1. mrgingham reports the nx·ny corners of a
    square grid row by row in pixels whose (0, 0) is the centre of the top-left pixel (mrcal's
    convention, kbref's too: no shift). Object points: ``synthetic.board_points`` order. The views come
    in natural order of their file names (mrgingham writes them in the order its threads finish: the
    same images give the same observations, and the same held-out views, on every run)."""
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
            by_image[cells[0]].append((float(cells[1]), float(cells[2])))
        except ValueError:
            raise InputError(f"{vnl}: line {n}: x, y must be numbers, got {cells[1]!r} {cells[2]!r}") from None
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
        views.append((Path(img).stem, X, np.array(pts)))
    if not views:
        raise InputError(f"{vnl}: no image with a detected board")
    d = observations_dict(name or Path(vnl).stem, image_size, "chessboard", None, nominal, views)
    return _validated(d, str(vnl))


#: Images above this many pixels are refused by ``from_images`` (issue #31: a 20000 × 20000 image ran
#: for minutes); the largest camera sensors in use have about 100 megapixels.
MAX_IMAGE_PIXELS = 150_000_000
MAX_IMAGE_SIDE_NOTE = (f"{MAX_IMAGE_PIXELS // 1_000_000} the chessboard detectors are run on (they take minutes "
                       "there); downscale the images and the result's pixels with them")


def from_images(paths, corners, spacing: float, nominal: dict | None, name: str = "images", log=None,
                detectors=DETECTORS, charuco=None) -> dict:
    """Images of a chessboard (or, with ``charuco`` = ``charuco_board(...)``, of a ChArUco board) →
    kbref-observations-1, the corners found by ``detect_chessboard`` with ``detectors`` in order
    (or ``detect_charuco``). Images without a board are skipped; ``log`` gets one line per image
    (found by which detector, corners, sharpness — the variance of the image's Laplacian — or not
    found by any), and the observations' ``import_notes`` the same as records. All images must have
    one size. NOT IN PAPER."""
    import cv2
    from .errors import InputError
    from .synthetic import board_points
    X = board_points(corners, spacing) if charuco is None else None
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
        if charuco is None:
            c, _, det = detect_chessboard(img, corners, detectors=detectors)
            Xv = X
        else:
            c, Xv = detect_charuco(img, charuco)
            det = "charuco"
        if c is None:
            tried = "ChArUco markers and corners" if charuco is not None else ", ".join(detectors)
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
        what = "ChArUco board" if charuco is not None else f"{corners[0]}x{corners[1]} chessboard"
        raise InputError(f"none of the {len(list(paths))} images shows a {what} (tried "
                         f"{'the ChArUco detector' if charuco is not None else ', '.join(detectors)})")
    if nominal is None:
        circle = image_circle([cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in sorted(map(str, paths))])
        if circle is not None:
            # Step 1 with the image circle (Section 4.1): an equidistance lens of 180° whose circle
            # this is; Step 4 refines it. NOT IN PAPER: the paper measures the ellipse by hand.
            nominal = nominal_dict("equidistance", float((circle["a"] + circle["b"]) / np.pi), 90.0)
            nominal["image_circle"] = circle
            if log:
                log(f"no --nominal: a circular fisheye, image circle centre ({circle['u0']:.1f}, {circle['v0']:.1f}), "
                    f"semi-axes {circle['a']:.1f} x {circle['b']:.1f} px; nominal equidistance 180° from it")
        elif log:
            log("no --nominal and no image circle found (the corners of the images are not dark: a full-frame "
                "lens, or a circle cut by the image's edges): kbref calibrate estimates the lens from the data")
    d = observations_dict(name, size, "chessboard", None, nominal, views)
    d["import_notes"] = {"images": notes}
    return _validated(d, name)


#: ``image_circle``: the lit region must be one ellipse to within this fraction of its size, and
#: cover between these fractions of the image (a full-frame lens lights everything).
CIRCLE_FIT_TOL, CIRCLE_AREA = 0.01, (0.2, 0.92)


def image_circle(images):
    """The image circle of a circular fisheye — the ellipse ((u − u0)/a)² + ((v − v0)/b)² = 1 that
    bounds the lit part of the images (Section 4.1, Step 1) — or None when the images do not show
    one. The per-pixel maximum over the images, thresholded at a tenth of its range, its largest
    region's boundary fitted by ``cv2.fitEllipse``; refused unless the region is an axis-aligned
    ellipse to ``CIRCLE_FIT_TOL`` of its size and covers ``CIRCLE_AREA`` of the image. NOT IN PAPER
    (the paper leaves how the ellipse is found open)."""
    import cv2
    stack = np.max(np.stack([np.asarray(i, float) for i in images]), axis=0)
    lo, hi = np.percentile(stack, 1), np.percentile(stack, 99)
    if hi - lo < 10:
        return None
    mask = (stack > lo + 0.1 * (hi - lo)).astype(np.uint8)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask)
    if n < 2:
        return None
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    region = (lab == k).astype(np.uint8)
    frac = region.sum() / region.size
    if not CIRCLE_AREA[0] <= frac <= CIRCLE_AREA[1]:
        return None
    contours, _ = cv2.findContours(region, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    c = max(contours, key=len).reshape(-1, 2).astype(float)
    H, W = region.shape
    inside = (c[:, 0] > 0) & (c[:, 1] > 0) & (c[:, 0] < W - 1) & (c[:, 1] < H - 1)   # not the image border
    if inside.sum() < 50:
        return None
    (u0, v0), (d1, d2), ang = cv2.fitEllipse(c[inside].astype(np.float32))
    a, b = (d1 / 2, d2 / 2) if abs(((ang + 45) % 180) - 45) < 45 else (d2 / 2, d1 / 2)
    r = np.hypot((c[inside, 0] - u0) / a, (c[inside, 1] - v0) / b)
    if np.max(np.abs(r - 1)) > CIRCLE_FIT_TOL * 10 or np.sqrt(np.mean((r - 1) ** 2)) > CIRCLE_FIT_TOL:
        return None
    # the region's boundary runs through the outermost lit pixel centres: half a pixel inside the edge
    return {"u0": float(u0), "v0": float(v0), "a": float(a + 0.5), "b": float(b + 0.5)}
