"""The conformance survey: third-party Kannala–Brandt implementations graded by ``kbref check``.
NOT IN PAPER.

``make survey`` runs the drivers (compare/survey/drivers.py) in ``.venv-survey`` — GTSAM,
pycolmap, PoseLib, Project Aria tools, SymForce, from PyPI — and then this module in ``.venv``:
it adds OpenCV's ``cv::fisheye`` (the Python wheel and Debian's C++ through the harness, the
adapters of compare/peers/), grades every output with ``kbref.check`` and writes
``results/survey.csv``, ``results/survey.md`` and the survey section of ``results/REPORT.md``.

Every implementation gets the 12 KB4-convention files (6 lenses × p6, p9), forward (pixels)
and, where it has one, the exact backward model. mrcal is not in the survey: it has no
Kannala–Brandt model (its fisheye models are splined or OpenCV's rational/thin-prism ones).
"""
from __future__ import annotations

import argparse
import csv
import io
import json
import sys
from pathlib import Path

import numpy as np

from kbref.compare.common.experiments import ROOT
from kbref.compare.common.report import REPORT_HEADING, report_section
from kbref.compare.survey.drivers import theta_phi_from_plane, write_rows     # the drivers' own output form
from kbref import check, forward
from kbref.io import atomic_write_text

CONFORMANCE = ROOT / "fixtures" / "conformance"
COLUMNS = ("implementation", "version", "lens", "model", "direction", "verdict", "worst_error_px",
           "unsupported_rows", "note")
DIRECTIONS = (("forward", "pixels"), ("backward", "backward_exact"))


def run_opencv(out: Path) -> dict:
    """OpenCV's fisheye model (Python and C++) on the KB4 files, written like the drivers' outputs.
    Rays with Z ≤ 0 have no point on the plane Z = 1 that cv::fisheye takes: unsupported."""
    from kbref.compare.peers.opencv_fisheye import OpenCVFisheyeCpp, OpenCVFisheyePython, available_cpp
    from kbref.vectors import case_params
    found = {}
    for peer, name in ((OpenCVFisheyePython, "opencv-python"), (OpenCVFisheyeCpp, "opencv-cpp")):
        if peer is OpenCVFisheyeCpp and not available_cpp():
            found[name] = {"error": "the C++ harness is not built (make setup builds it)"}
            continue
        d = out / name
        d.mkdir(parents=True, exist_ok=True)
        for f in sorted(CONFORMANCE.glob("*_kb4.json")):
            case = json.loads(f.read_text())
            p = case_params(case)
            X = np.asarray(case["points"], float)
            uv = np.full((len(X), 2), np.nan)
            front = X[:, 2] > 0
            uv[front] = peer.project_raw(p, X[front])
            write_rows(d / f"{f.stem}.pixels.csv", ("u", "v"), uv)
            xy = peer.unproject(p, case["query_pixels"])
            write_rows(d / f"{f.stem}.backward_exact.csv", ("theta", "phi"), theta_phi_from_plane(xy))
        found[name] = {
            "version": peer.version(), "backward": True,
            "api": ("cv2.fisheye.projectPoints(X, rvec=0, tvec=0, K, D), cv2.fisheye.undistortPoints(uv, K, D)"
                    if peer is OpenCVFisheyePython else "cv::fisheye::projectPoints, cv::fisheye::undistortPoints "
                    "(Debian's libopencv-dev, build/kbref_ocv_harness)"),
            "notes": "K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], D = (k1..k4); θ = atan(r) on the plane Z = 1, "
                     "so rays with Z <= 0 are unsupported and undistortPoints returns θ < 90° for every pixel",
            "repro": {"setup": "import cv2, numpy as np\n"
                               "K = np.array([[{fx!r}, 0, {cx!r}], [0, {fy!r}, {cy!r}], [0, 0, 1.0]])\n"
                               "D = np.array([{k1!r}, {k2!r}, {k3!r}, {k4!r}])",
                      "forward": "uv, _ = cv2.fisheye.projectPoints(np.array([[[{X!r}, {Y!r}, {Z!r}]]]), np.zeros(3), "
                                 "np.zeros(3), K, D)\nprint(uv)",
                      "backward": "x, y = cv2.fisheye.undistortPoints(np.array([[[{u!r}, {v!r}]]]), K, D)[0, 0]\n"
                                  "print(np.arctan(np.hypot(x, y)), np.arctan2(y, x))   # θ, φ"}}
    return found


def _lens_model(stem: str):
    lens, model, _ = stem.rsplit("_", 2)
    return lens, model


def grade(out: Path, versions: dict) -> tuple[list[dict], list[dict]]:
    """survey.csv rows, and the reports of every FAIL (for survey.md)."""
    rows, fails = [], []
    for name in sorted(versions):
        info = versions[name]
        for f in sorted(CONFORMANCE.glob("*_kb4.json")):
            lens, model = _lens_model(f.stem)
            vec = None
            for direction, what in DIRECTIONS:
                base = {"implementation": name, "version": info.get("version", ""), "lens": lens, "model": model,
                        "direction": direction}
                if "error" in info:
                    rows.append(dict(base, verdict="not-applicable", worst_error_px="", unsupported_rows="",
                                     note=info["error"]))
                    continue
                if direction == "backward" and not info.get("backward"):
                    rows.append(dict(base, verdict="not-applicable", worst_error_px="", unsupported_rows="",
                                     note="no unprojection in the library"))
                    continue
                path = out / name / f"{f.stem}.{what}.csv"
                if not path.exists():
                    crash = next((c for c in info.get("crashes", []) if c.startswith(f.stem)), "no output")
                    rows.append(dict(base, verdict="fail", worst_error_px="", unsupported_rows="", note=crash))
                    continue
                vec = vec or check.load_vectors(f)
                r = check.check_file(f, path, what, vectors=vec)
                verdict = "not-applicable" if r.verdict == "not-compared" else r.verdict
                rows.append(dict(base, verdict=verdict,
                                 worst_error_px="" if r.max_error_px is None else f"{r.max_error_px:.3g}",
                                 unsupported_rows=r.unsupported, note=_note(r)))
                if r.verdict == "fail":
                    fails.append({"implementation": name, "lens": lens, "model": model, "direction": direction,
                                  "report": r, "info": info})
    return rows, fails


def _note(r: check.Report) -> str:
    parts = []
    if r.unsupported:
        lo, hi = r.unsupported_theta_deg
        parts.append(f"unsupported θ {lo:.4g}–{hi:.4g}°")
    if r.verdict == "pass":
        parts.append("not exact")
    if r.verdict == "fail":
        bands = [b["band"] for b in r.bands if b["failed"]]
        parts.append(f"{r.failed} rows fail: " + "; ".join(bands))
    return "; ".join(parts)


def classify(r: check.Report) -> str:
    """A documented limitation or a defect, from where the rows fail and the API's own terms."""
    failing = {b["band"] for b in r.bands if b["failed"]}
    if failing <= {"θ = 90° (Z = 0)", "beyond 90° (Z < 0)"}:
        return ("limitation: only rays at or beyond 90° fail (KB4 is defined there, this API is not); the "
                "answer is a finite wrong ray, not a refusal (silent)")
    return "defect: rows below 90° are wrong beyond the tolerance"


def write(results: Path, rows: list[dict], fails: list[dict], versions: dict) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(results / "survey.csv", buf.getvalue())
    md = markdown(rows, fails, versions)
    atomic_write_text(results / "survey.md", md)
    report = results / "REPORT.md"
    if report.exists():
        text = report.read_text()
        head = text.split(REPORT_HEADING)[0].rstrip("\n")
        atomic_write_text(report, head + "\n\n" + report_section(results) + "\n")


def markdown(rows, fails, versions) -> str:
    impls = sorted({r["implementation"] for r in rows})
    lenses = sorted({r["lens"] for r in rows})
    out = ["# Conformance survey", "",
           "Each implementation driven as its documentation says on the 12 KB4-convention conformance files "
           "(`fixtures/conformance/*_kb4.json`), graded by `kbref check` (EXACT ≤ 1e-9 px, PASS ≤ 1e-3 px; "
           "docs/conformance.md). Cells: the verdict over p6 and p9 — the worse of the two — with the worst "
           "error in px; `n/a`: the library has no such function. Made by `make survey`; "
           "`results/survey.csv` has one row per file and direction.", ""]
    out += ["| implementation | version | direction | " + " | ".join(lenses) + " |",
            "|---|---|---|" + "---|" * len(lenses)]
    order = {"fail": 0, "pass": 1, "exact": 2, "not-applicable": 3}
    for name in impls:
        for direction, _ in DIRECTIONS:
            cells = []
            for lens in lenses:
                rs = [r for r in rows if r["implementation"] == name and r["lens"] == lens and r["direction"] == direction]
                worst = min(rs, key=lambda r: order[r["verdict"]])
                if worst["verdict"] == "not-applicable":
                    cells.append("n/a")
                else:
                    errs = [float(r["worst_error_px"]) for r in rs if r["worst_error_px"] != ""]
                    cells.append(f"{worst['verdict'].upper()} {max(errs):.1g}" if errs else worst["verdict"].upper())
            version = next(r["version"] for r in rows if r["implementation"] == name)
            out.append(f"| {name} | {version} | {direction} | " + " | ".join(cells) + " |")
    out += ["", "## What each implementation cannot represent", "",
            "| implementation | API as driven | unsupported inputs (θ range over all files) | notes |", "|---|---|---|---|"]
    for name in impls:
        info = versions[name]
        th = [r["note"] for r in rows if r["implementation"] == name and "unsupported θ" in r["note"]]
        lo = min((float(t.split("unsupported θ ")[1].split("–")[0]) for t in th), default=None)
        hi = max((float(t.split("unsupported θ ")[1].split("–")[1].split("°")[0]) for t in th), default=None)
        rng = "none" if lo is None else (f"θ = {lo:.4g}°" if lo == hi else f"θ {lo:.4g}° to {hi:.4g}°")
        out.append(f"| {name} | {info.get('api', info.get('error', ''))} | {rng} | {info.get('notes', '')} |")
    out += ["", "## Failures, with a minimal reproduction", "",
            "Grouped by implementation and direction; the reproduction runs the worst row of the group "
            "(its expected value is the conformance file's).", ""]
    if not fails:
        out.append("None.")
    groups = {}
    for f in fails:
        groups.setdefault((f["implementation"], f["direction"]), []).append(f)
    for (name, direction), fs in groups.items():
        worst = max(fs, key=lambda f: f["report"].max_error_px)
        r = worst["report"]
        bands = {}
        for f in fs:
            for b in f["report"].bands:
                if b["failed"]:
                    bands[b["band"]] = bands.get(b["band"], 0) + b["failed"]
        out += [f"### {name} {direction}", "",
                f"- fails on {len(fs)} files: " + ", ".join(f"{f['lens']} {f['model']}" for f in fs),
                "- failing rows by θ band, over those files: " + "; ".join(f"{k}: {n}" for k, n in bands.items()),
                f"- {classify(r)}"]
        w = r.worst[0]
        out.append(f"- worst: row {w['index']} of `{Path(r.vectors).name}`, input {_fmt(w['input'])}, expected "
                   f"{_fmt(w['expected'])}, got {_fmt(w['got'])} ({w['error_px']:.3g} px)")
        rep = worst["info"].get("repro")
        if rep:
            values = dict(json.loads(Path(r.vectors).read_text())["params"], theta_max=json.loads(
                Path(r.vectors).read_text())["theta_max"])
            if direction == "forward":
                values.update(X=w["input"][0], Y=w["input"][1], Z=w["input"][2])
            else:
                values.update(u=w["input"][0], v=w["input"][1])
            out += ["", "```python", rep["setup"].format(**values), rep[direction].format(**values), "```"]
        out.append("")
    return "\n".join(out) + "\n"


def _fmt(v):
    return "(" + ", ".join(f"{x:.10g}" for x in v) + ")"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m kbref.compare.studies.survey", description=__doc__.split("\n")[0])
    ap.add_argument("drivers_out", type=Path, help="the folder kbref.compare.survey.drivers wrote")
    ap.add_argument("--out", type=Path, default=ROOT / "results")
    a = ap.parse_args(argv)
    vfile = a.drivers_out / "versions.json"
    if not vfile.exists():
        print(f"survey: {vfile} is missing: run the drivers first (make survey)", file=sys.stderr)
        return 2
    versions = json.loads(vfile.read_text())
    versions.update(run_opencv(a.drivers_out))
    rows, fails = grade(a.drivers_out, versions)
    a.out.mkdir(parents=True, exist_ok=True)
    write(a.out, rows, fails, versions)
    n = {v: sum(r["verdict"] == v for r in rows) for v in ("exact", "pass", "fail", "not-applicable")}
    print(f"survey: {len(versions)} implementations, {len(rows)} rows: " + ", ".join(f"{k} {v}" for k, v in n.items())
          + f" → {a.out / 'survey.csv'}, {a.out / 'survey.md'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
