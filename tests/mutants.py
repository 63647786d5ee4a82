"""A small KB4 written from its documentation (OpenCV's cv::fisheye formulas, not from
reference/), with realistic bugs injected one at a time: the mutation study of
docs/conformance.md. ``python -m tests.mutants`` prints the table that the docs show and
tests/test_mutations.py checks.

KB4 (fx, fy, cx, cy, k1..k4): θ = atan2(√(X² + Y²), Z), θ_d = θ(1 + k1θ² + k2θ⁴ + k3θ⁶ + k4θ⁸),
u = fx·θ_d·X/ρ + cx, v = fy·θ_d·Y/ρ + cy; the inverse solves θ_d(θ) = √(x² + y²) by Newton.
"""
from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np

from kbref import check, params as P

ROOT = Path(__file__).resolve().parents[1]
CONFORMANCE = ROOT / "fixtures" / "conformance"


def _kb4(c, bug, dt):
    """The parameters as the implementation holds them, with the parameter bugs applied."""
    fx, fy, cx, cy, k1, k2, k3, k4 = (dt(c[n]) for n in P.KB4_NAMES)
    if bug == "swapped coefficients":
        k1, k2 = k2, k1
    if bug == "a sign flipped":
        k1 = -k1
    if bug == "principal point +0.5 px":
        cx = cx + dt(0.5)
    if bug == "fx/fy swapped":
        fx, fy = fy, fx
    return fx, fy, cx, cy, (k1, k2, k3, k4)


def _theta_d(theta, k, bug):
    """θ_d(θ) and dθ_d/dθ."""
    k1, k2, k3, k4 = k
    t2 = theta * theta
    if bug == "θ² for θ³":
        return (theta + k1 * t2 + theta * (k2 * t2 ** 2 + k3 * t2 ** 3 + k4 * t2 ** 4),
                1 + 2 * k1 * theta + 5 * k2 * t2 ** 2 + 7 * k3 * t2 ** 3 + 9 * k4 * t2 ** 4)
    return (theta * (1 + k1 * t2 + k2 * t2 ** 2 + k3 * t2 ** 3 + k4 * t2 ** 4),
            1 + 3 * k1 * t2 + 5 * k2 * t2 ** 2 + 7 * k3 * t2 ** 3 + 9 * k4 * t2 ** 4)


def _dtype(bug):
    return np.float32 if bug == "float32 arithmetic" else np.float64


def kb4_project(X, c, bug=None):
    dt = _dtype(bug)
    X = np.asarray(X, dt)
    fx, fy, cx, cy, k = _kb4(c, bug, dt)
    rho = np.hypot(X[:, 0], X[:, 1])
    tiny = rho < dt(1e-6) if bug == "on-axis branch for √(X² + Y²) < 1e-6" else np.zeros(len(X), bool)
    if bug == "acos instead of atan2":
        theta = np.arccos(X[:, 2] / np.linalg.norm(X, axis=1))
    else:
        theta = np.arctan2(rho, X[:, 2])
    if bug == "θ clamped at 90°":
        theta = np.minimum(theta, dt(np.pi / 2))
    td, _ = _theta_d(theta, k, bug)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where((rho > 0) & ~tiny, td / rho, 0)        # the bug: an absolute ε sends such points to (cx, cy)
    return np.stack([fx * s * X[:, 0] + cx, fy * s * X[:, 1] + cy], -1).astype(float)


def kb4_unproject(uv, c, theta_max, bug=None):
    """θ_d(θ) = √(x² + y²) solved by Newton from θ = θ_d, kept inside the bracket [0, θmax] where
    θ_d is monotonic (a step leaving it is replaced by bisection); 60 steps, or 3 (a bug). Refused
    inputs are NaN rows (written ``unsupported``)."""
    dt = _dtype(bug)
    uv = np.asarray(uv, dt)
    fx, fy, cx, cy, k = _kb4(c, bug, dt)
    x, y = (uv[:, 0] - cx) / fx, (uv[:, 1] - cy) / fy
    td = np.hypot(x, y)
    if bug == "bisection over [0, π] in the inverse":
        lo, hi = np.zeros_like(td), np.full_like(td, dt(np.pi))       # past r's turning point, if any
        for _ in range(80):
            mid = (lo + hi) / 2
            below = _theta_d(mid, k, bug)[0] < td
            lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
        return np.stack([(lo + hi) / 2, np.arctan2(y, x)], -1).astype(float)
    lo, hi = np.zeros_like(td), np.full_like(td, dt(theta_max))
    theta = np.minimum(td, hi)
    for _ in range(3 if bug == "three Newton steps in the inverse" else 60):
        f, df = _theta_d(theta, k, bug)
        f = f - td
        lo, hi = np.where(f < 0, theta, lo), np.where(f > 0, theta, hi)
        with np.errstate(invalid="ignore", divide="ignore"):
            step = theta - f / df
        theta = np.where((step >= lo) & (step <= hi), step, (lo + hi) / 2)
    if bug == "domain check θ_d ≤ π/2 in the inverse":
        theta = np.where(td > dt(np.pi / 2), np.nan, theta)          # refuses what its projection gives
    return np.stack([theta, np.arctan2(y, x)], -1).astype(float)


#: (bug, kind, the words its hint must contain when it fails). kind "gross": must FAIL on some
#: file; "precision": must PASS everywhere and be not exact somewhere; "precision on round 1": so
#: on the round-1 files, but FAIL on a round-2 file (three Newton steps are not enough where
#: dr/dθ is small, near turning112's turning point); "round 2": must PASS on every round-1 file
#: and FAIL on a round-2 file with the hint naming the cause.
MUTATIONS = (
    ("none (correct)", "correct", None),
    ("swapped coefficients", "gross", "r(θ)"),
    ("principal point +0.5 px", "gross", "principal point"),
    ("fx/fy swapped", "gross", "focal lengths"),
    ("a sign flipped", "gross", "r(θ)"),
    ("θ² for θ³", "gross", "r(θ)"),
    ("θ clamped at 90°", "gross", "beyond 90°"),
    ("KB4 k's not divided by k1 (a converter bug)", "gross", "r(θ)"),
    ("float32 arithmetic", "precision", None),
    ("acos instead of atan2", "precision", None),
    ("three Newton steps in the inverse", "precision on round 1", None),
    # round 2 (#30): bugs found in real implementations that the round-1 files cannot trigger
    ("bisection over [0, π] in the inverse", "round 2", "turning point"),
    ("domain check θ_d ≤ π/2 in the inverse", "round 2", "distorted radius"),
    ("on-axis branch for √(X² + Y²) < 1e-6", "round 2", "range threshold"),
)
#: The files published in round 1 (before #30) and those added in round 2.
ROUND2_LENSES = ("turning112", "radius85")


def kb4_files():
    return sorted(CONFORMANCE.glob("*_kb4.json"))


def _params_for(case, bug):
    if bug == "KB4 k's not divided by k1 (a converter bug)":
        # converts the paper-convention file of the same lens, forgetting to divide by k1
        paper = json.loads((CONFORMANCE / (case["_stem"].replace("_kb4", "") + ".json")).read_text())["params"]
        c = P.to_kb4(P.Params.from_dict(paper, case["model"]))
        c.update({f"k{n}": paper[f"k{n + 1}"] for n in range(1, 5)})
        return c
    return case["params"]


def run(bug):
    """Reports (check.Report) of every KB4 file, pixels and backward_exact, for one bug."""
    from kbref.compare.survey.drivers import write_rows       # refusals (NaN rows) written 'unsupported'
    reports = []
    with tempfile.TemporaryDirectory() as d:
        for f in kb4_files():
            case = json.loads(f.read_text())
            case["_stem"] = f.stem
            c = _params_for(case, bug)
            for what, src, cols in (("pixels", "points", ("u", "v")), ("backward_exact", "query_pixels", ("theta", "phi"))):
                out = kb4_project(case[src], c, bug) if what == "pixels" else \
                    kb4_unproject(case[src], c, case["theta_max"], bug)
                path = Path(d) / f"{f.stem}.{what}.csv"
                write_rows(path, cols, out)
                reports.append(check.check_file(f, path, what))
    return reports


def is_round2(report) -> bool:
    return Path(report.vectors).stem.split("_")[0] in ROUND2_LENSES


def _verdict(reports) -> str:
    if any(r.verdict == "fail" for r in reports):
        return "FAIL"
    return "PASS (not exact)" if any(r.verdict == "pass" for r in reports) else "EXACT"


def summary(bug):
    reports = run(bug)
    failed = [r for r in reports if r.verdict == "fail"]
    worst = max(r.max_error_px for r in reports if r.max_error_px is not None)
    refused = sum(r.refused for r in reports)
    hint = ""
    if failed:
        r = max(failed, key=lambda r: (r.max_error_px or 0, r.failed))
        hint = r.hints[0] if r.hints else ""
    where = sorted({Path(r.vectors).stem.replace("_kb4", "") + f" {r.what}" for r in failed})
    old = [r for r in reports if not is_round2(r)]
    new = [r for r in reports if is_round2(r)]
    return {"bug": bug, "verdict": _verdict(reports), "round1": _verdict(old), "round2": _verdict(new),
            "worst_px": worst, "refused": refused, "failed": len(failed), "files": len(reports),
            "failed_round1": sum(r.verdict == "fail" for r in old), "files_round1": len(old),
            "failed_round2": sum(r.verdict == "fail" for r in new), "files_round2": len(new),
            "where": where, "hint": hint, "reports": reports}


def table(summaries) -> str:
    s0 = summaries[0]
    lines = [f"| bug injected | round-1 files ({s0['files_round1'] // 2} × 2 directions) | round-2 files "
             f"({s0['files_round2'] // 2} × 2) | worst error of the rows answered (px) | first hint of the worst "
             "failure |",
             "|---|---|---|---|---|"]
    for s in summaries:
        hint = s["hint"].split(":")[0] if s["hint"] else "—"
        cell1 = s["round1"] + (f", {s['failed_round1']} of {s['files_round1']}" if s["failed_round1"] else "")
        cell2 = s["round2"] + (f", {s['failed_round2']} of {s['files_round2']}" if s["failed_round2"] else "")
        worst = f"{s['worst_px']:.1e}" + (f"; {s['refused']} rows refused" if s["refused"] else "")
        lines.append(f"| {s['bug']} | {cell1} | {cell2} | {worst} | {hint} |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(table([summary(b) for b, _, _ in MUTATIONS]))
