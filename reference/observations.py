"""Calibration observations: the ``kbref-observations-1`` format (docs/formats.md).

NOT IN PAPER (kbref's file format). Section 4.1's notation: M control points X^i observed
in N views as m_j^i; here each view carries its own list of target points and pixels.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError
from .forward import outside_image
from .io import image_size, load_json, number as _num, number_rows as _array, quote
from .projections import PROJECTIONS

FORMAT = "kbref-observations-1"
#: Per-point weights (a view's optional ``weights``): each point's residual in Step 4 is multiplied by
#: its weight, so the cost is Σ (w |m − m̂|)², w = σ_ref/σ_i — mrcal's convention (its
#: ``observations_board[..., 2]``), in which mrgingham's decimation level l gives w = 2^−l.
#: NOT IN PAPER (Eq. 18 weighs every point alike). Only relative values matter: a common factor changes no
#: estimate and no covariance; Step 4 divides them by the largest (``prediction.problem_from``), so σ̂ is
#: the noise of the best-weighted points.
WEIGHTS = "weights"


@dataclass
class View:
    id: str
    object_points: np.ndarray      # (N, 3) target frame
    image_points: np.ndarray       # (N, 2) pixels, (0, 0) = centre of the top-left pixel
    normals: np.ndarray | None = None   # (N, 3) unit normals of the target surface (circles on non-planar targets)
    weights: np.ndarray | None = None   # (N,) > 0: each point's residual is multiplied by its weight (``WEIGHTS``)


@dataclass
class Nominal:
    projection: str
    focal_length_px: float
    theta_max_deg: float
    image_circle: dict | None = None     # optional {"u0", "v0", "a", "b"} (pixels): Step 1's ellipse


@dataclass
class Observations:
    name: str
    image_size: tuple[int, int]
    target_type: str
    circle_radius: float | None
    nominal: Nominal
    views: list[View] = field(default_factory=list)
    held_out: list[str] = field(default_factory=list)   # ids of views kept for evaluation only

    @property
    def n_points(self) -> int:
        return sum(len(v.image_points) for v in self.views)

    def to_json(self) -> dict:
        nom = None if self.nominal is None else {
            "projection": self.nominal.projection, "focal_length_px": self.nominal.focal_length_px,
            "theta_max_deg": self.nominal.theta_max_deg}
        if self.nominal is not None and self.nominal.image_circle:
            nom["image_circle"] = self.nominal.image_circle
        views = []
        for v in self.views:
            d = {"id": v.id, "object_points": v.object_points.tolist(), "image_points": v.image_points.tolist()}
            if v.normals is not None:
                d["object_normals"] = v.normals.tolist()
            if v.weights is not None:
                d[WEIGHTS] = v.weights.tolist()
            views.append(d)
        d = {"format": FORMAT, "name": self.name, "image_size": list(self.image_size),
             "target": {"type": self.target_type, "circle_radius": self.circle_radius},
             "nominal": nom, "views": views}
        if self.held_out:
            d["held_out_views"] = list(self.held_out)
        return d

    def subset(self, view_ids) -> "Observations":
        keep = [v for v in self.views if v.id in set(view_ids)]
        return Observations(self.name, self.image_size, self.target_type, self.circle_radius,
                            self.nominal, keep, [h for h in self.held_out if h in set(view_ids)])


def parse(d, path="observations") -> Observations:
    """Validate a decoded kbref-observations-1 object; every error names the field."""
    if not isinstance(d, dict):
        raise InputError(f"{path}: expected a JSON object ({FORMAT})")
    if d.get("format") != FORMAT:
        raise InputError(f"{path}: field 'format' is {d.get('format')!r}, expected {FORMAT!r}")
    for key in ("name", "image_size", "target", "views"):         # nominal: optional (ensure_nominal)
        if key not in d:
            raise InputError(f"{path}: missing field {key!r}")
    size = list(image_size(d["image_size"], f"{path}: image_size"))
    tg = d["target"]
    if not isinstance(tg, dict) or tg.get("type") not in ("chessboard", "circles"):
        raise InputError(f"{path}: target.type must be 'chessboard' or 'circles', got {tg!r}")
    radius = tg.get("circle_radius")
    if tg["type"] == "circles":
        if radius is None:
            raise InputError(f"{path}: target.circle_radius is missing; circle targets need the "
                             f"radius (same unit as object_points) for the centroid correction")
        radius = _num(radius, f"{path}: target.circle_radius")
        if radius <= 0:
            raise InputError(f"{path}: target.circle_radius must be > 0, got {radius}")
    elif radius is not None:
        radius = _num(radius, f"{path}: target.circle_radius")
    nominal = _nominal(d.get("nominal"), path)
    views = d["views"]
    if not isinstance(views, list) or not views:
        raise InputError(f"{path}: views must be a non-empty list")
    out = []
    seen = set()
    for j, v in enumerate(views):
        where = f"{path}: views[{j}]"
        if not isinstance(v, dict):
            raise InputError(f"{where}: expected an object with id, object_points, image_points")
        for key in ("id", "object_points", "image_points"):
            if key not in v:
                raise InputError(f"{where}: missing field {key!r}")
        vid = str(v["id"])
        where = f"{path}: view {vid!r}"
        if vid in seen:
            raise InputError(f"{where}: duplicate view id")
        seen.add(vid)
        X = _array(v["object_points"], ("X", "Y", "Z"), f"{where}.object_points")
        m = _array(v["image_points"], ("u", "v"), f"{where}.image_points")
        if len(X) != len(m):
            raise InputError(f"{where}: {len(X)} object_points but {len(m)} image_points (expected equal counts)")
        if len(X) == 0:
            raise InputError(f"{where}: no points")
        _, first = np.unique(X, axis=0, return_index=True)
        if len(first) != len(X):
            dup = sorted(set(range(len(X))) - set(first))[0]
            raise InputError(f"{where}: object_points[{dup}] repeats an earlier point {X[dup].tolist()}")
        W, H = size
        outside = np.flatnonzero(outside_image(m, size))
        if outside.size:
            i = outside[0]
            raise InputError(f"{where}.image_points[{i}] = ({m[i, 0]:g}, {m[i, 1]:g}) is outside the "
                             f"{W}x{H} image")
        normals = None
        if v.get("object_normals") is not None:
            normals = _array(v["object_normals"], ("nX", "nY", "nZ"), f"{where}.object_normals")
            if len(normals) != len(X):
                raise InputError(f"{where}: {len(normals)} object_normals but {len(X)} object_points")
            norm = np.linalg.norm(normals, axis=1)
            if np.any(np.abs(norm - 1) > 1e-6):
                i = int(np.argmax(np.abs(norm - 1)))
                raise InputError(f"{where}.object_normals[{i}] has length {norm[i]:.6g}, expected a unit vector")
        weights = None
        if v.get(WEIGHTS) is not None:
            w = v[WEIGHTS]
            if not isinstance(w, list) or len(w) != len(X):
                raise InputError(f"{where}.{WEIGHTS}: expected a list of {len(X)} numbers (one per point), got "
                                 f"{quote(w) if not isinstance(w, list) else f'{len(w)} values'}")
            weights = np.array([_num(x, f"{where}.{WEIGHTS}[{i}]") for i, x in enumerate(w)])
            if np.any(weights <= 0):
                i = int(np.flatnonzero(weights <= 0)[0])
                raise InputError(f"{where}.{WEIGHTS}[{i}] = {weights[i]!r}: weights must be > 0 (leave a point out "
                                 "instead of weighting it 0)")
        out.append(View(vid, X, m, normals, weights))
    span = max((float(np.ptp(v.object_points, axis=0).max()) for v in out), default=1.0)
    if not TARGET_SPAN[0] <= span <= TARGET_SPAN[1]:
        raise InputError(f"{path}: the target's points span {span:.3g} (in their own unit), outside "
                         f"{TARGET_SPAN[0]:g} … {TARGET_SPAN[1]:g}: rescale them (metres or millimetres both work)")
    held = d.get("held_out_views", [])
    if not isinstance(held, list) or not all(str(h) in seen for h in held):
        raise InputError(f"{path}: held_out_views must list ids of views in this file, got {held!r}")
    return Observations(str(d["name"]), (size[0], size[1]), tg["type"], radius,
                        nominal, out, [str(h) for h in held])


def natural_key(view_id: str):
    """Sort key of a view id with its digit runs compared as numbers ("image_9" before "image_10").
    NOT IN PAPER."""
    import re
    return [(0, int(t), "") if t.isdigit() else (1, 0, t) for t in re.split(r"(\d+)", str(view_id))]


def every_kth(view_ids, k: int) -> list[str]:
    """The held-out views of ``--held-out-every K``: with the ids in natural order (``natural_key``),
    the K-th, 2K-th, … (positions K − 1, 2K − 1, … from 0), whatever order the file lists them in,
    so that every command, and every run, holds out the same views. NOT IN PAPER."""
    if not isinstance(k, int) or k < 2:
        raise InputError(f"--held-out-every: expected a whole number ≥ 2, got {k!r}")
    ordered = sorted(map(str, view_ids), key=natural_key)
    return [vid for i, vid in enumerate(ordered) if i % k == k - 1]


#: The span of a view's target points (largest extent along an axis, in the file's unit) must lie in
#: this range: any real target in metres, millimetres or micrometres does; 1e100 or 1e-150 (issue #31:
#: "converged" at 1.4–1.95 px instead of 0.26, or an SVD that does not converge) is no target.
TARGET_SPAN = (1e-6, 1e9)


def _nominal(nom, path) -> Nominal | None:
    """The ``nominal`` object, or None when absent or null (NOT IN PAPER: the paper's Step 1 needs
    the manufacturer's values; ``calibration.ensure_nominal`` estimates them when not given)."""
    if nom is None:
        return None
    if not isinstance(nom, dict):
        raise InputError(f"{path}: nominal must be an object (or absent: kbref calibrate then estimates it)")
    for key in ("projection", "focal_length_px", "theta_max_deg"):
        if key not in nom:
            raise InputError(f"{path}: missing field nominal.{key}")
    if nom["projection"] not in PROJECTIONS:
        raise InputError(f"{path}: nominal.projection is {nom['projection']!r}, expected one of {list(PROJECTIONS)}")
    f = _num(nom["focal_length_px"], f"{path}: nominal.focal_length_px")
    tmax = _num(nom["theta_max_deg"], f"{path}: nominal.theta_max_deg")
    if f <= 0:
        raise InputError(f"{path}: nominal.focal_length_px must be > 0, got {f}")
    if not 0 < tmax <= 180:
        raise InputError(f"{path}: nominal.theta_max_deg must be in (0, 180], got {tmax}")
    circle = nom.get("image_circle")
    if circle is not None:
        if not isinstance(circle, dict) or set(circle) != {"u0", "v0", "a", "b"}:
            raise InputError(f"{path}: nominal.image_circle must be {{\"u0\", \"v0\", \"a\", \"b\"}}, got {circle!r}")
        circle = {k: _num(circle[k], f"{path}: nominal.image_circle.{k}") for k in ("u0", "v0", "a", "b")}
    return Nominal(nom["projection"], f, tmax, circle)


def load(path) -> Observations:
    path = Path(path)
    return parse(load_json(path, "observations"), str(path))
