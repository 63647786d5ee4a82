"""The conformance survey: third-party Kannala–Brandt implementations graded by ``kbref check``.
NOT IN PAPER.

``make survey`` runs the drivers (compare/survey/drivers.py) in ``.venv-survey`` — GTSAM,
pycolmap, PoseLib, Project Aria tools and SymForce from PyPI, camera-intrinsic-model and
apex-camera-models from crates.io (build/survey-rust), ViSP from Debian (build/survey-visp) —
and then this module in ``.venv``: it adds OpenCV's ``cv::fisheye`` (the Python wheel and
Debian's C++ through the harness, the adapters of compare/peers/), grades every output with
``kbref.check`` under the domain each API documents, and writes ``results/survey.csv``,
``results/survey.md`` and the survey section of ``results/REPORT.md``.

Every implementation gets the p6 and p9 files of both conventions (8 lenses × 2 models × 2
conventions: the paper-convention ones converted to KB4 by the driver, as a user would), forward
(pixels) and, where it has one, the exact backward model. survey.csv has one row per
implementation × file × direction × domain tier; each FAIL says its kind: a bug (a silent wrong
answer) or a refusal of inputs the model defines (a domain narrower than the model's). mrcal is
not in the survey: it has no Kannala–Brandt model (its fisheye models are splined or OpenCV's
rational/thin-prism ones).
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
from kbref.compare.survey.drivers import PROBE_FILE, survey_files, theta_phi_from_plane, write_rows
from kbref import check
from kbref.vectors import all_cases
from kbref.io import atomic_write_text

CONFORMANCE = ROOT / "fixtures" / "conformance"
COLUMNS = ("implementation", "version", "registry", "lens", "model", "convention", "direction", "domain", "tier",
           "verdict", "kind", "worst_error_px", "rows", "unsupported_rows", "note")
DIRECTIONS = (("forward", "pixels"), ("backward", "backward_exact"))
TIER_LABEL = dict(check.TIERS)
#: What a FAIL is, by the kind check.Report gives its tier.
KIND = {"wrong answer": "bug: silent wrong answer", "refusal": "refusal: inputs the model defines, refused"}
OPENCV_DOMAIN = {"forward": "front", "backward": "front"}         # cv::fisheye works on the plane Z = 1


def run_opencv(out: Path) -> tuple[dict, list]:
    """OpenCV's fisheye model (Python and C++) on the survey's files, written like the drivers'
    outputs (rays with Z ≤ 0 have no point on the plane Z = 1 that cv::fisheye takes: unsupported),
    and its probes (the on-axis point; undistortPoints' own termination criteria)."""
    from kbref.compare.peers.opencv_fisheye import OpenCVFisheyeCpp, OpenCVFisheyePython, available_cpp
    from kbref.vectors import case_params
    found, probes = {}, []
    for peer, name in ((OpenCVFisheyePython, "opencv-python"), (OpenCVFisheyeCpp, "opencv-cpp")):
        registry = "PyPI" if peer is OpenCVFisheyePython else "Debian"
        if peer is OpenCVFisheyeCpp and not available_cpp():
            found[name] = {"error": "the C++ harness is not built (make setup builds it)", "registry": registry}
            continue
        d = out / name
        d.mkdir(parents=True, exist_ok=True)
        for f in survey_files():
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
            "version": peer.version(), "backward": True, "registry": registry, "domain": OPENCV_DOMAIN,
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
        if peer is OpenCVFisheyePython:
            probes += _opencv_probes(peer, out)
    return found, probes


def _opencv_probes(peer, out: Path) -> list:
    import cv2
    from kbref.vectors import case_params
    case = json.loads((CONFORMANCE / f"{PROBE_FILE}.json").read_text())
    p = case_params(case)
    fwd = peer.project_raw(p, [[0.0, 0.0, 2.5]])[0]
    bwd = theta_phi_from_plane(peer.unproject(p, [[p.u0, p.v0]]))[0]
    graded = []
    for label, crit in (("criteria: OpenCV's default (10 iterations, ε = 1e-8)", None),
                        ("criteria = (COUNT + EPS, 100, 1e-15)", (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-15))):
        d = out / "_variants" / "opencv-python" / ("default" if crit is None else "eps1e-15")
        d.mkdir(parents=True, exist_ok=True)
        write_rows(d / f"{PROBE_FILE}.backward_exact.csv", ("theta", "phi"),
                   theta_phi_from_plane(peer.unproject(p, case["query_pixels"], criteria=crit)))
        graded.append({"label": label, "dir": str(d), "file": PROBE_FILE, "what": "backward_exact",
                       "domain": OPENCV_DOMAIN["backward"]})
    return [{"implementation": "opencv-python", "probe": "unknown model name", "result": "no model names (one fisheye model)"},
            {"implementation": "opencv-python", "probe": "on-axis point",
             "result": f"projectPoints (0, 0, 2.5) → ({fwd[0]!r}, {fwd[1]!r}) (cx, cy = {p.u0!r}, {p.v0!r}); "
                       f"undistortPoints (cx, cy) → θ, φ = ({bwd[0]!r}, {bwd[1]!r})"},
            {"implementation": "opencv-python", "probe": "tolerance and ε options",
             "result": "undistortPoints(…, criteria): the iteration's termination", "graded": graded}]


#: stem → (lens, model, convention), as reference/vectors.py names its files
CASES = {name: (lens, model, convention) for name, lens, model, convention in all_cases()}


def _lens_model(stem: str):
    return CASES[stem]


def grade(out: Path, versions: dict) -> tuple[list[dict], list[dict]]:
    """survey.csv rows (one per implementation × file × direction × tier), and every FAIL's report."""
    rows, fails = [], []
    for name in sorted(versions):
        info = versions[name]
        for f in survey_files():
            lens, model, convention = _lens_model(f.stem)
            vec = None
            for direction, what in DIRECTIONS:
                base = {"implementation": name, "version": info.get("version", ""), "registry": info.get("registry", ""),
                        "lens": lens, "model": model, "convention": convention, "direction": direction,
                        "domain": (info.get("domain") or {}).get(direction, "")}
                empty = dict(tier="all", kind="", worst_error_px="", rows="", unsupported_rows="")
                if "error" in info:
                    rows.append(dict(base, verdict="not-applicable", note=info["error"], **empty))
                    continue
                if direction == "backward" and not info.get("backward"):
                    rows.append(dict(base, verdict="not-applicable", note="no unprojection in the library", **empty))
                    continue
                path = out / name / f"{f.stem}.{what}.csv"
                if not path.exists():
                    crash = next((c for c in info.get("crashes", []) if c.startswith(f.stem)), "no output")
                    rows.append(dict(base, verdict="fail", note=crash, **dict(empty, kind="bug: crashed")))
                    continue
                vec = vec or check.load_vectors(f)
                r = check.check_file(f, path, what, vectors=vec, domain=base["domain"] or "full")
                for t in r.tiers:
                    rows.append(dict(base, tier=t["tier"], verdict=t["verdict"], kind=KIND.get(t["kind"], ""),
                                     worst_error_px="" if t["max_error_px"] is None else f"{t['max_error_px']:.3g}",
                                     rows=t["rows"], unsupported_rows=t["unsupported"], note=_note(t)))
                if r.verdict == "fail":
                    fails.append({"implementation": name, "lens": lens, "model": model, "convention": convention,
                                  "direction": direction, "report": r, "info": info})
    return rows, fails


def _note(t: dict) -> str:
    if t["verdict"] == "not-graded":
        return f"not representable in this API ({t['rows']} rows)"
    parts = []
    if t["verdict"] == "pass":
        parts.append("not exact")
    if t["wrong"]:
        parts.append(f"{t['wrong']} rows wrong")
    if t["refused"]:
        parts.append(f"{t['refused']} rows refused")
    return "; ".join(parts)


def grade_probes(probes: list) -> list:
    """The probes, with each graded variant's verdict (check.check_file) appended to its result."""
    out = []
    for pr in probes:
        pr = dict(pr)
        for g in pr.get("graded", []):
            path = Path(g["dir"]) / f"{g['file']}.{g['what']}.csv"
            r = check.check_file(CONFORMANCE / f"{g['file']}.json", path, g["what"], domain=g["domain"])
            me = "" if r.max_error_px is None else f", max error {r.max_error_px:.2g} px"
            me += f" ({r.refused} rows refused)" if r.refused else ""
            hint = f"; hint: {r.hints[0].split(':')[0]}" if r.hints else ""
            pr["result"] += f"; {g['label']}: {r.verdict.upper()}{me}{hint}"
        pr.pop("graded", None)
        out.append(pr)
    return out


def write(results: Path, rows: list[dict], fails: list[dict], versions: dict, probes: list | None = None) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(results / "survey.csv", buf.getvalue())
    atomic_write_text(results / "survey.md", markdown(rows, fails, versions, probes or []))
    report = results / "REPORT.md"
    if report.exists():
        text = report.read_text()
        head = text.split(REPORT_HEADING)[0].rstrip("\n")
        atomic_write_text(report, head + "\n\n" + report_section(results) + "\n")


_ORDER = {"fail": 0, "pass": 1, "exact": 2, "not-compared": 3, "not-graded": 4, "not-applicable": 5}


def _cell(rs) -> str:
    """The worst verdict over rows (files, tiers) with the worst error; n/r: not representable."""
    if not rs:
        return "—"
    worst = min(rs, key=lambda r: _ORDER[r["verdict"]])
    v = worst["verdict"]
    if v == "not-applicable":
        return "n/a"
    if v == "not-graded":
        return "n/r"
    errs = [float(r["worst_error_px"]) for r in rs if r["worst_error_px"] != ""]
    kind = " (refused)" if v == "fail" and all(r["kind"].startswith("refusal") for r in rs if r["verdict"] == "fail") else ""
    return f"{v.upper()} {max(errs):.1g}{kind}" if errs else v.upper() + kind


def markdown(rows, fails, versions, probes) -> str:
    impls = sorted({r["implementation"] for r in rows})
    lenses = sorted({r["lens"] for r in rows})
    registries = {}
    for n in impls:
        registries.setdefault(versions[n].get("registry", "?"), []).append(n)
    out = ["# Conformance survey", "",
           "Each implementation driven as its documentation says on the p6 and p9 conformance files of both "
           "conventions (`fixtures/conformance/*_p6.json`, `*_p9.json`, `*_kb4.json`; the paper-convention ones "
           "converted to KB4 by the driver, as a user would), graded by `kbref check` (EXACT ≤ 1e-9 px, PASS ≤ "
           "1e-3 px; docs/conformance.md) under the domain its API documents. Made by `make survey`; "
           "`results/survey.csv` has one row per implementation × file × direction × tier.", "",
           "Registries: " + "; ".join(f"{k}: {', '.join(v)}" for k, v in sorted(registries.items())) + ".", ""]
    for title, tiers in (("Below 90° (on the axis and in front of the camera plane)", ("axis", "front")),
                         ("At and beyond 90°", ("back",))):
        out += [f"## {title}", "",
                "Cells: the worst verdict over the lens's files (p6, p9, both conventions) with the worst error in px; "
                "`n/r`: not representable in the API (its domain is the plane Z = 1); `n/a`: no such function; "
                "`—`: the lens has no such rows.", "",
                "| implementation | direction | " + " | ".join(lenses) + " |", "|---|---|" + "---|" * len(lenses)]
        for name in impls:
            for direction, _ in DIRECTIONS:
                cells = []
                for lens in lenses:
                    rs = [r for r in rows if r["implementation"] == name and r["lens"] == lens
                          and r["direction"] == direction and (r["tier"] in tiers or r["tier"] == "all")]
                    cells.append(_cell(rs))
                out.append(f"| {name} | {direction} | " + " | ".join(cells) + " |")
        out.append("")
    out += ["## Implementations and what their APIs express", "",
            "| implementation | version | registry | API as driven | domain (forward, backward) | notes |",
            "|---|---|---|---|---|---|"]
    for name in impls:
        info = versions[name]
        dom = info.get("domain") or {}
        out.append(f"| {name} | {info.get('version', '')} | {info.get('registry', '')} | "
                   f"{info.get('api', info.get('error', ''))} | {dom.get('forward', '')}, {dom.get('backward', '')} | "
                   f"{info.get('notes', '')} |")
    out += ["", "`front`: the API takes or returns points on the plane Z = 1 (or documents a cheirality check), so rays "
            "at or beyond 90° are not graded whatever it returns for them; `full`: 3-D points and rays, every tier "
            "graded — a wrong ray past 90° is then the library's failure, not a limitation.", "",
            "## API probes", "",
            "What each API does around the vectors: an unknown model name, the on-axis point, its own tolerance and ε "
            "options (where a variant is graded, its verdict on `" + PROBE_FILE + "` follows).", "",
            "| implementation | probe | result |", "|---|---|---|"]
    for pr in sorted(probes, key=lambda p: (p["implementation"], p["probe"])):
        out.append(f"| {pr['implementation']} | {pr['probe']} | {pr['result'].replace('|', '/')} |")
    if not probes:
        out.append("| — | — | no probes were run |")
    out += ["", "## Failures, with a minimal reproduction", "",
            "Grouped by implementation and direction; each says its kind — a bug (a silent wrong answer) or a "
            "refusal of inputs the model defines — and the reproduction runs the worst row of the group (its "
            "expected value is the conformance file's).", ""]
    if not fails:
        out.append("None.")
    groups = {}
    for f in fails:
        groups.setdefault((f["implementation"], f["direction"]), []).append(f)
    for (name, direction), fs in groups.items():
        worst = max(fs, key=lambda f: (f["report"].max_error_px or 0, f["report"].failed))
        r = worst["report"]
        bands, kinds, hints = {}, set(), []
        for f in fs:
            for b in f["report"].bands:
                if b["failed"]:
                    bands[b["band"]] = bands.get(b["band"], 0) + b["failed"]
            kinds |= {KIND[t["kind"]] for t in f["report"].tiers if t["kind"]}
            hints += [h.split(":")[0] for h in f["report"].hints if h.split(":")[0] not in hints]
        files = ", ".join(f"{f['lens']} {f['model']}{' (KB4)' if f['convention'] == 'kb4' else ''}" for f in fs)
        out += [f"### {name} {direction}", "",
                f"- fails on {len(fs)} files: {files}",
                "- failing rows by θ band, over those files: " + "; ".join(f"{k}: {n}" for k, n in bands.items()),
                "- kind: " + "; ".join(sorted(kinds)),
                "- hints: " + "; ".join(hints[:4]) if hints else "- hints: none"]
        w = next((x for x in r.worst if not x.get("refused")), r.worst[0])
        got = "refused" if w.get("refused") else f"got {_fmt(w['got'])} ({w['error_px']:.3g} px)"
        out.append(f"- worst: row {w['index']} of `{Path(r.vectors).name}` (θ = {w['theta_deg']:.6g}°), input "
                   f"{_fmt(w['input'])}, expected {_fmt(w['expected'])}, {got}")
        rep = worst["info"].get("repro")
        if rep and direction in rep:
            case = json.loads(Path(r.vectors).read_text())
            from kbref.compare.survey.drivers import kb4_params
            values = dict(kb4_params(case), theta_max=case["theta_max"])
            if direction == "forward":
                values.update(X=w["input"][0], Y=w["input"][1], Z=w["input"][2])
            else:
                values.update(u=w["input"][0], v=w["input"][1])
            lang = "python" if "import" in rep["setup"] else "cpp"
            out += ["", f"```{lang}", rep["setup"].format(**values), rep[direction].format(**values), "```"]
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
    pfile = a.drivers_out / "probes.json"
    probes = json.loads(pfile.read_text()) if pfile.exists() else []
    found, more = run_opencv(a.drivers_out)
    versions.update(found)
    rows, fails = grade(a.drivers_out, versions)
    a.out.mkdir(parents=True, exist_ok=True)
    write(a.out, rows, fails, versions, grade_probes(probes + more))
    n = {v: sum(r["verdict"] == v for r in rows) for v in _ORDER}
    outside = sorted({v.get("registry") for v in versions.values()} - {"PyPI"})
    print(f"survey: {len(versions)} implementations ({', '.join(outside)} beside PyPI), {len(rows)} rows: "
          + ", ".join(f"{k} {v}" for k, v in n.items() if v) + f" → {a.out / 'survey.csv'}, {a.out / 'survey.md'}",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
