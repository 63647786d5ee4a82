"""Conformance vectors: language-neutral inputs and expected outputs of the model.

NOT IN PAPER — the oracle kbref offers other implementations. ``make conformance`` runs
``python -m kbref.vectors --write fixtures/conformance``; ``--check`` (used by the
tests) recomputes every file and fails on any difference beyond the file's tolerance.
The lenses below are made-up but realistic; docs/conformance.md describes the format.

Each lens is given as p23; its p9 and p6 variants are restrictions of the same vector
(``Params.restricted``), with θmax re-derived so r(θ) stays monotonic.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from . import compute
from . import backward, forward, models, params as P, radial
from .io import atomic_write_json, load_json

FORMAT = "kbref-conformance-1"
TOLERANCE = {"pixels": 1e-9, "angles": 1e-12}

# name → (description, theta_max_deg, p23 parameters)
LENSES = {
    "conventional": (
        "conventional lens: 6 mm on 4.8 um pixels, 1280x1024, theta <= 40 deg (r close to f tan theta)",
        40.0,
        dict(k1=6.02, k2=1.35, k3=0.42, k4=-0.25, k5=0.06,
             l1=0.004, l2=-0.002, l3=0.0006, i1=0.8, i2=-0.5, i3=0.3, i4=0.2,
             m1=-0.003, m2=0.0015, m3=-0.0004, j1=-0.6, j2=0.4, j3=0.35, j4=-0.25,
             mu=208.3, mv=208.1, u0=641.3, v0=509.8)),
    "wideangle": (
        "wide-angle lens: 3.8 mm, 1280x960, theta <= 70 deg (between stereographic and equidistance)",
        70.0,
        dict(k1=3.8, k2=0.21, k3=-0.012, k4=0.0031, k5=-0.0004,
             l1=0.006, l2=-0.003, l3=0.0005, i1=0.5, i2=0.7, i3=-0.3, i4=0.25,
             m1=0.004, m2=-0.002, m3=0.0003, j1=0.45, j2=-0.6, j3=0.2, j4=0.3,
             mu=178.6, mv=178.9, u0=639.2, v0=478.6)),
    "fisheye180": (
        "equidistance-like fisheye, 180 deg field of view, 1280x960, theta <= 90 deg",
        90.0,
        dict(k1=1.0, k2=-0.02, k3=0.003, k4=-0.0004, k5=2e-05,
             l1=0.003, l2=-0.0008, l3=0.0001, i1=0.6, i2=-0.4, i3=0.3, i4=0.2,
             m1=-0.002, m2=0.0005, m3=-5e-05, j1=-0.5, j2=0.7, j3=0.25, j4=-0.15,
             mu=330.0, mv=331.5, u0=640.5, v0=480.25)),
    "fisheye190": (
        "ORIFL190-like fisheye, 190 deg field of view (rays behind the camera), 1024x768, theta <= 95 deg",
        95.0,
        dict(k1=1.0, k2=-0.035, k3=-0.004, k4=0.0009, k5=-6e-05,
             l1=0.004, l2=-0.001, l3=0.0002, i1=-0.5, i2=0.45, i3=0.35, i4=-0.2,
             m1=0.003, m2=-0.0007, m3=0.0001, j1=0.4, j2=0.5, j3=-0.3, j4=0.25,
             mu=236.0, mv=235.2, u0=511.7, v0=383.4)),
    "fisheye180mm": (
        "equidistance-like fisheye in millimetres (k1 = 1.55 mm, so KB4's fx = k1*mu), non-square "
        "pixels (mu != mv by 2 %), 180 deg field of view, 1280x960, theta <= 90 deg",
        90.0,
        dict(k1=1.55, k2=-0.04, k3=0.006, k4=-0.0008, k5=4e-05,
             l1=0.005, l2=-0.0012, l3=0.00015, i1=0.55, i2=-0.45, i3=0.25, i4=0.3,
             m1=-0.003, m2=0.0008, m3=-8e-05, j1=-0.45, j2=0.65, j3=0.3, j4=-0.2,
             mu=200.0, mv=196.0, u0=641.7, v0=478.9)),
    "fisheye200mm": (
        "fisheye in millimetres (k1 = 2.1 mm), non-square pixels (mu != mv by 1 %), 200 deg "
        "field of view (rays behind the camera), 1280x1024, theta <= 100 deg",
        100.0,
        dict(k1=2.1, k2=-0.07, k3=-0.01, k4=0.0025, k5=-0.00018,
             l1=0.006, l2=-0.0015, l3=0.0002, i1=-0.4, i2=0.5, i3=0.3, i4=-0.25,
             m1=0.004, m2=-0.0009, m3=0.00012, j1=0.35, j2=0.55, j3=-0.25, j4=0.3,
             mu=160.0, mv=158.4, u0=637.4, v0=515.2)),
    # Round 2 (#30): lenses on which real implementations went wrong where no earlier file looked.
    "turning112": (
        "fisheye whose r(theta) stops increasing just past the field (KB4 k1 = -0.08: the turning "
        "point is at 115.9 deg for p9, 117.0 deg for p6), 224 deg field of view, 1280x1024, theta <= 112 deg",
        112.0,
        dict(k1=1.8, k2=-0.144, k3=-0.00054, k4=3.6e-05, k5=-1.8e-06,
             l1=0.003, l2=-0.0008, l3=0.0001, i1=0.45, i2=-0.35, i3=0.2, i4=0.25,
             m1=-0.002, m2=0.0006, m3=-6e-05, j1=-0.4, j2=0.3, j3=0.25, j4=-0.2,
             mu=170.0, mv=168.6, u0=639.6, v0=512.3)),
    "radius85": (
        "wide fisheye whose distorted radius r(theta)/k1 passes pi/2 inside the field (at 75.8 deg "
        "for p9, 76.4 deg for p6; KB4 k1 = 0.1), 170 deg field of view, 1280x960, theta <= 85 deg",
        85.0,
        dict(k1=1.3, k2=0.13, k3=0.0052, k4=0.0, k5=0.0,
             l1=0.004, l2=-0.001, l3=0.00012, i1=-0.35, i2=0.4, i3=0.3, i4=-0.2,
             m1=0.003, m2=-0.0008, m3=9e-05, j1=0.3, j2=-0.45, j3=0.2, j4=0.35,
             mu=190.0, mv=191.9, u0=642.2, v0=477.7)),
}
#: Lenses whose files also carry the edge rows (``edge_points``): added in round 2, so that the
#: files published before keep every byte.
EDGE_ROW_LENSES = ("turning112", "radius85")
#: Ranges of the edge rows' points: far below and far above the 0.1 … 10 of the other rows, in one
#: file, so a threshold on the point's coordinates (rather than on θ) shows.
EDGE_RANGES = (1e-6, 1e6)
#: Offsets from 90° of the edge rows near the camera plane (radians): rays a plane-based API
#: meets at x/z ≈ 1e7 … 1e8, and, past 90°, rays just behind it.
NEAR_90_OFFSETS = (-1e-7, -1e-8, 1e-8, 1e-7)
#: Random seed of each lens (the first four: their order when the files were first published, so
#: that adding lenses leaves the published rows unchanged).
SEEDS = {"conventional": 0, "fisheye180": 1, "fisheye190": 2, "wideangle": 3, "fisheye180mm": 4, "fisheye200mm": 5,
         "turning112": 6, "radius85": 7}
#: Files in which parameters are given in the KB4 convention (OpenCV's fx, fy, cx, cy, k1..k4;
#: ``params.to_kb4``), beside the paper-convention files of the same lens: p6 and p9 only.
KB4_MODELS = ("p6", "p9")
#: The point whose θ differs between atan2(√(X²+Y²), Z) and acos(Z/‖X‖): cos(1e-8) = 1 − 5e-17 rounds to 1
#: in float64, so acos gives θ = 0 (a precision-only error of about f·1e-8 px).
ACOS_THETA = 1e-8
#: Random query pixels are drawn inside this fraction of r(θmax) (``sample_query_pixels``).
QUERY_RADIUS_FRACTION = 0.98
#: ``sample_points``: azimuths of the θ ladder, its last rung below θmax, the ring near the axis,
#: the random directions and the ranges of the points (the published files' values).
LADDER_AZIMUTHS, LADDER_RIM, AXIS_RING, RANDOM_DIRECTIONS, RANGES = 16, 1e-9, 1e-7, 120, (0.1, 10.0)
#: ``edge_points``: the θ ladder of the edge rows (radians; those inside the field), its rung at
#: the rim as a share of θmax, and their azimuths.
EDGE_THETAS, EDGE_RIM, EDGE_AZIMUTHS = (1e-4, float(np.radians(10)), float(np.radians(45)), float(np.radians(80))), 0.99, 4
#: ``sample_query_pixels``: the forward pixels of the rays up to this share of θmax are query
#: pixels (beyond, Eq. 16's first-order inverse can land just outside r's range), and this many
#: random pixels.
QUERY_THETA_FRACTION, RANDOM_PIXELS = 0.998, 200
MODEL_NAMES = models.names(generic=True)      # p6, p9, p23: the registry's Kannala–Brandt models


def lens_params(lens: str, model: str) -> tuple[P.Params, float]:
    """The lens's parameters restricted to ``model``, and its θmax (radians)."""
    _, tmax_deg, values = LENSES[lens]
    p = P.Params.from_named(**values).restricted(model)
    tm = np.radians(tmax_deg)
    radial.check_monotonic(p.k, tm, where=f"{lens}/{model}")
    return p, tm


def sample_points(theta_max: float, seed: int):
    """Camera-frame points: θ = 0, a ladder up to θmax·(1 − 1e-9) × 16 azimuths (all
    quadrants), plus 120 random directions, at ranges 0.1 … 10."""
    rng = np.random.default_rng(seed)
    ladder = np.concatenate([np.linspace(0, theta_max, 31)[1:-1],
                             theta_max * np.array([0.999, 1 - LADDER_RIM]), [AXIS_RING]])
    az = np.radians(np.arange(LADDER_AZIMUTHS) * (360.0 / LADDER_AZIMUTHS) + 7.5)
    T, A = np.meshgrid(ladder, az, indexing="ij")
    theta = np.concatenate([[0.0], T.ravel(), rng.uniform(0, theta_max, RANDOM_DIRECTIONS)])
    phi = np.concatenate([[0.0], A.ravel(), rng.uniform(-np.pi, np.pi, RANDOM_DIRECTIONS)])
    rng_ = rng.uniform(*RANGES, theta.size)
    X = backward.ray(theta, phi) * rng_[:, None]
    X[0] = [0.0, 0.0, 2.5]                     # exactly on the optical axis
    return np.concatenate([X, extra_points(theta_max)])


def extra_points(theta_max: float):
    """Rows appended to every file: the ACOS_THETA ray (θ where acos and atan2 part), and for
    lenses reaching 90°, rays at exactly θ = 90° (Z = 0 exactly, 16 azimuths, ranges 0.5 … 8)."""
    rows = [[np.sin(ACOS_THETA) * 0.6, np.sin(ACOS_THETA) * 0.8, np.cos(ACOS_THETA)]]
    if theta_max >= np.pi / 2:
        az = np.radians(np.arange(16) * 22.5 + 3.75)
        rng_ = np.linspace(0.5, 8.0, 16)
        rows += np.stack([rng_ * np.cos(az), rng_ * np.sin(az), np.zeros(16)], -1).tolist()
    return np.array(rows)


def edge_points(theta_max: float):
    """The edge rows of round-2 lenses (``EDGE_ROW_LENSES``), appended after ``extra_points``:

    - the optical axis and rays at θ = 1e-4 rad, 10°, 45°, 80° (where inside the field) and
      0.99·θmax, at 4 azimuths, each at both ``EDGE_RANGES`` (1e-6 and 1e6);
    - for lenses reaching past 90°, rays within 1e-7 rad of 90° on either side
      (``NEAR_90_OFFSETS``), at 4 azimuths, range 1.

    NOT IN PAPER (test inputs).
    """
    az = np.radians(np.arange(EDGE_AZIMUTHS) * (360.0 / EDGE_AZIMUTHS) + 31.0)
    ladder = [t for t in EDGE_THETAS if t < theta_max] + [EDGE_RIM * theta_max]
    T, A = np.meshgrid(ladder, az, indexing="ij")
    unit = np.concatenate([[[0.0, 0.0, 1.0]], backward.ray(T.ravel(), A.ravel())])
    rows = [unit * r for r in EDGE_RANGES]
    if theta_max > np.pi / 2:
        T, A = np.meshgrid(np.pi / 2 + np.array(NEAR_90_OFFSETS), az, indexing="ij")
        rows.append(backward.ray(T.ravel(), A.ravel()))
    return np.concatenate(rows)


def sample_query_pixels(p: P.Params, theta_max: float, X, pixels, seed: int):
    """Query pixels: the forward pixels of rays up to 0.998·θmax (beyond that the Taylor
    inverse of Eq. 16 can land just outside r's range) and of the exact 90° rays, the principal
    point, and 200 random
    pixels whose undistorted radius lies inside QUERY_RADIUS_FRACTION·r(θmax) (a sampling region,
    not an in-field test: the Taylor inverse needs room at the edge)."""
    rng = np.random.default_rng(seed + 1)
    rmax = radial.r_of_theta(theta_max, p.k)
    rad = QUERY_RADIUS_FRACTION * rmax * np.sqrt(rng.uniform(0, 1, RANDOM_PIXELS))
    ang = rng.uniform(-np.pi, np.pi, RANDOM_PIXELS)
    th = radial.theta_of_r(rad, p.k, theta_max)
    rand = forward.project_directions(th, ang, p)
    theta, _ = forward.directions(X)
    # exact 90° rays: their pixels too, but where θmax = 90° only without asymmetric terms (at the
    # rim the first-order inverse of Eq. 16 lands just outside r's range, beyond θmax)
    rim_ok = theta_max > np.pi / 2 or not p.has_asymmetric
    keep = (theta <= QUERY_THETA_FRACTION * theta_max) | ((theta == np.pi / 2) & rim_ok)
    return np.concatenate([pixels[keep], [[p.u0, p.v0]], rand])


#: The files are computed by the equations as written in Python (``compute``'s "numpy" engine), never
#: the compiled engine: its last bits may change with a compiler or a refactoring, the files' must not.
ENGINE = "numpy"


def outputs(p: P.Params, theta_max: float, points, query_pixels, engine: str = ENGINE) -> dict:
    """The expected outputs for given inputs: forward pixels, Taylor and exact backward."""
    m = compute.project(np.asarray(points, float), p, theta_max=theta_max, engine=engine)
    q = np.asarray(query_pixels, float)
    tt, pt = compute.backproject(q, p, theta_max, exact=False, engine=engine)
    te, pe = compute.backproject(q, p, theta_max, exact=True, engine=engine)
    return {"pixels": m, "backward_taylor": np.stack([tt, pt], -1),
            "backward_exact": np.stack([te, pe], -1)}


def make_case(lens: str, model: str, convention: str = "paper") -> dict:
    """One conformance file. ``convention`` "kb4" gives the same inputs with the parameters in
    the KB4 convention (``params.to_kb4``); its outputs are computed from those parameters as
    written (``params.from_kb4``), so the file is exact about what it states."""
    desc, _, _ = LENSES[lens]
    p, tm = lens_params(lens, model)
    seed = SEEDS[lens] * 10 + MODEL_NAMES.index(model)
    X = sample_points(tm, seed)
    if lens in EDGE_ROW_LENSES:
        X = np.concatenate([X, edge_points(tm)])
    m = compute.project(X, p, engine=ENGINE)
    q = sample_query_pixels(p, tm, X, m, seed)
    if convention == "kb4":
        written = P.to_kb4(p)
        p = P.from_kb4(written)
        desc += "; parameters in the KB4 convention (fx = k1*mu, fy = k1*mv, KB4 k_n = paper k_(n+1)/k1)"
    else:
        written = p.to_dict()
    out = outputs(p, tm, X, q)
    return {
        "format": FORMAT,
        "description": f"{desc}; model {model}",
        "model": model,
        "convention": convention,
        "params": written,
        "theta_max": float(tm),
        "points": X.tolist(),
        "pixels": out["pixels"].tolist(),
        "query_pixels": q.tolist(),
        "backward_taylor": out["backward_taylor"].tolist(),
        "backward_exact": out["backward_exact"].tolist(),
        "tolerance": dict(TOLERANCE),
    }


def all_cases():
    """(file stem, lens, model, convention) of every conformance file."""
    for lens in LENSES:
        for model in MODEL_NAMES:
            yield f"{lens}_{model}", lens, model, "paper"
        for model in KB4_MODELS:
            yield f"{lens}_{model}_kb4", lens, model, "kb4"


def case_params(case: dict, where: str = "params") -> P.Params:
    """A conformance file's parameters as a p23 vector, whatever its convention."""
    if case.get("convention", "paper") == "kb4":
        return P.from_kb4(case["params"], where=where)
    return P.Params.from_dict(case["params"], case["model"], where=where)


def ray_angle(tp_a, tp_b):
    """Angle (rad) between the rays of two (θ, φ) arrays (..., 2): immune to φ's wrap and to
    φ's arbitrariness on the axis."""
    a = backward.ray(tp_a[..., 0], tp_a[..., 1])
    b = backward.ray(tp_b[..., 0], tp_b[..., 1])
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    return np.arctan2(cross, np.sum(a * b, -1))


def check_case(case: dict, engine: str | None = None) -> list[str]:
    """Recompute a conformance file's outputs from its own inputs with this code (by default the
    engine ``compute`` has selected: the compiled one where built, so the files check it too); list
    every difference beyond the file's tolerance (pixels: max |Δ| in px; rays: max angle in rad)."""
    p = case_params(case)
    got = outputs(p, case["theta_max"], case["points"], case["query_pixels"], engine=engine)
    return compare_outputs(case, got)


def compare_outputs(expected: dict, got: dict, what=("pixels", "backward_taylor", "backward_exact")):
    problems = []
    tol = expected["tolerance"]
    for key in what:
        e, g = np.asarray(expected[key], float), np.asarray(got[key], float)
        if e.shape != g.shape:
            problems.append(f"{key}: shape {g.shape}, expected {e.shape}")
            continue
        if key == "pixels":
            err = np.nanmax(np.hypot(*(e - g).T)) if len(e) else 0.0
            if not (err <= tol["pixels"] and np.all(np.isfinite(g))):
                problems.append(f"pixels: max error {err:.3g} px > {tol['pixels']}")
        else:
            err = np.max(ray_angle(e, g)) if len(e) else 0.0
            if not (err <= tol["angles"] and np.all(np.isfinite(g))):
                problems.append(f"{key}: max ray angle {err:.3g} rad > {tol['angles']}")
    return problems


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m kbref.vectors", description=__doc__.split("\n")[0])
    ap.add_argument("--write", metavar="DIR", help="(re)generate the conformance files into DIR")
    ap.add_argument("--check", metavar="DIR", help="recompute and compare with the files in DIR")
    a = ap.parse_args(argv)
    if not (a.write or a.check):
        ap.error("give --write DIR or --check DIR")
    status = 0
    for name, lens, model, convention in all_cases():
        if a.write:
            case = make_case(lens, model, convention)
            path = Path(a.write) / f"{name}.json"
            atomic_write_json(path, case)
            print(f"wrote {path} ({len(case['points'])} points, {len(case['query_pixels'])} query pixels)")
        if a.check:
            path = Path(a.check) / f"{name}.json"
            problems = check_case(load_json(path)) if path.exists() else ["missing file"]
            print(f"{path}: {'ok' if not problems else '; '.join(problems)}")
            status |= bool(problems)
    return status


if __name__ == "__main__":
    sys.exit(main())
