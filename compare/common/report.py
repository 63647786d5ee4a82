"""results/REPORT.md: the paper's tables and figures in order, ours beside the paper's."""
from __future__ import annotations

import datetime
import re
import subprocess
from pathlib import Path

from kbref.io import atomic_write_text, write_output


def versions() -> dict:
    import cv2
    import numpy
    import scipy
    import kbref
    v = {"kbref": kbref.__version__, "numpy": numpy.__version__, "scipy": scipy.__version__,
         "OpenCV (Python wheel)": cv2.__version__}
    try:
        from ..peers.opencv_fisheye import OpenCVFisheyeCpp
        v["OpenCV (C++, Debian)"] = OpenCVFisheyeCpp.version()
    except Exception as e:  # noqa: BLE001 - reported, not hidden
        v["OpenCV (C++, Debian)"] = f"unavailable ({e})"
    try:
        out = subprocess.run(["dpkg-query", "-W", "-f=${Version}", "python3-mrcal"],
                             capture_output=True, text=True)
        v["mrcal"] = out.stdout.strip() or "unknown"
    except OSError:
        v["mrcal"] = "unknown"
    try:
        out = subprocess.run(["octave-cli", "--version"], capture_output=True, text=True)
        v["GNU Octave"] = out.stdout.splitlines()[0].replace("GNU Octave, version ", "") if out.stdout else "unknown"
    except OSError:
        v["GNU Octave"] = "not installed"
    try:
        v["git commit"] = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                                         text=True).stdout.strip() or "unknown"
    except OSError:
        pass
    return v


def _include(results: Path, name: str) -> list[str]:
    path = results / name
    if not path.exists():
        return [f"*{name} was not produced in this run.*"]
    lines = path.read_text().splitlines()
    if lines and lines[0].startswith("# "):
        lines[0] = "#" + lines[0]             # demote the part's title one level
    return lines


#: The report's sections in order: (part of make tables, title, intro, items). An item is the name
#: of a Markdown file the part wrote (included), ("figure", caption, file under figures/), or
#: ("code", heading, intro, file) for a CSV shown as it is.
SECTIONS = (
    ("table1", "Section 3 — Table 1 and Figs. 1–2",
     "Command: `make tables` (part `table1`; code `reference/fits.py`, tabulated by `compare/paper/table1.py`). "
     "Fixture: none (the projections are analytic).",
     ("table1.md", ("figure", "Fig. 1(a)", "fig1a.png"), ("figure", "Fig. 2", "fig2.png"))),
    ("toolbox", "The authors' toolbox, parity (NOT IN PAPER)",
     "Command: `make tables` (part `toolbox`; `compare/paper/toolbox_parity.py`). Fixture: "
     "`fixtures/golden/kannala_toolbox` (README: provenance).",
     ("toolbox_parity.md",)),
    ("table2", "Section 5.1 — Table 2 and Fig. 3",
     "Command: `make tables` (part `table2`; `compare/paper/table2.py`, `kbref calibrate` on "
     "`fixtures/observations/heikkila-cosmicar.json`, converted from Heikkilä's `cademo.mat`: "
     "see `fixtures/real/heikkila-cademo/PROVENANCE.md`). Calibrations: `results/calibrations/`.",
     ("table2.md", ("figure", "Fig. 3", "fig3.png"), "bouguet_corners.md")),
    ("realdata", "Section 5.1–5.2 — backward-model error, Fig. 4, Table 3 and Fig. 5",
     "Command: `make tables` (part `realdata`; `compare/paper/table3.py` on the calibrations of "
     "`compare/studies/comparison.py`). Fixtures: `fixtures/real/opencv-fisheye-jy` (OpenCV's fisheye test data), "
     "`fixtures/real/babelcalib-ov-plane` (BabelCalib's OV camera, its own train/test split), "
     "`fixtures/real/heikkila-cademo`; each folder's PROVENANCE.md gives source, commit and licence. Fig. 4 repeats the "
     "paper's one-view p6 calibration from 60 points on a RENDERED view (no real one-view fisheye image ships with "
     "our fixtures) and corrects the image with the estimate (table3.md says how straight the lines come out).",
     (("figure", "Fig. 4", "fig4.png"), "table3.md", ("figure", "Fig. 5", "fig5.png"))),
    ("synthetic", "Section 5.3 — synthetic data, the centroid bias and Fig. 6",
     "Command: `make tables` (part `synthetic`; `reference/synthetic.py`, `compare/paper/fig6.py`).",
     ("fig6.md", ("figure", "Fig. 6", "fig6.png"))),
    ("robustness", "Robustness — hard initialisations and outliers (NOT IN PAPER)",
     "Command: `make tables` (part `robustness`; `compare/studies/robustness.py`, whose docstring says what each "
     "tool is given).",
     ("robustness.md",)),
    ("atlas", "Behaviour atlas — what each tool does at the edges of the field (NOT IN PAPER)",
     "Command: `make tables` (part `atlas`; `compare/studies/atlas.py`). `value` = right, `wrong` = a finite "
     "but wrong answer (silent), `nan`, `error` = refused with a message (`results/atlas.csv` has the "
     "values and messages).",
     ("atlas.md", ("figure", "atlas", "atlas.png"))),
    ("realdata", "Every model on every camera, p23 against mrcal, OpenCV's undistortPoints (NOT IN PAPER)",
     "Command: `make tables` (part `realdata`; `compare/studies/comparison.py`): kbref's models and the peers on "
     "every data set, with held-out views; the field difference of p23 against p9 and against mrcal.",
     ("comparison.md",
      ("code", "OpenCV's `cv2.fisheye.undistortPoints` against kbref's exact inverse",
       "θ error of OpenCV's undistortion (Python wheel and C++ harness) for a 190° lens converted to KB4 "
       "(`results/opencv_undistort.csv`); not a pass/fail:", "opencv_undistort.csv"))),
    ("uncertainty", "Uncertainty — predicted against Monte Carlo (NOT IN PAPER)",
     "**Noise only.** Every σ below is what the image noise does to a calibration (first-order propagation "
     "of the covariance, as mrcal's); it excludes the model's error, which `kbref diff` and `kbref crossvalidate` "
     "measure (docs/model-error.md). Command: `make tables` (part `uncertainty`; `reference/uncertainty.py`, validated by "
     "`compare/studies/uncertainty_mc.py`, whose docstring gives the protocol). Tables: "
     "`uncertainty_montecarlo.csv` (the \"boards\" definition), `uncertainty_montecarlo_camera_frame.csv`, "
     "`uncertainty_montecarlo_params.csv`.",
     ("uncertainty_montecarlo.md", ("figure", "uncertainty against Monte Carlo", "uncertainty_montecarlo.png"),
      "uncertainty_maps.md", ("figures", "uncertainty map", "uncertainty_map_*.png"))),
    ("collect", "Collecting data for a fisheye (NOT IN PAPER)",
     "Command: `make tables` (part `collect`; `compare/studies/data_collection.py`, whose docstring gives the "
     "set-up); the page docs/collecting-data.md reads it.",
     ("data_collection.md",)),
)


def _item(results: Path, item) -> list[str]:
    if isinstance(item, str):
        return _include(results, item) + [""]
    if item[0] == "figure":
        return [f"![{item[1]}](figures/{item[2]})", ""]
    if item[0] == "figures":                      # every figure of this run matching a pattern
        return [ln for f in sorted((results / "figures").glob(item[2]))
                for ln in (f"![{item[1]} {f.stem}](figures/{f.name})", "")]
    _, heading, intro, name = item
    return [f"### {heading}", "", intro, "", "```"] + (results / name).read_text().splitlines() + ["```", ""]


def write(results: Path, timings: dict, summaries: dict, total_s: float, quick: bool) -> None:
    v = versions()
    out = ["# kbref report — Kannala & Brandt (TPAMI 2006) reproduced", "",
           f"- date: {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M UTC}",
           "- versions: " + "; ".join(f"{k} {val}" for k, val in v.items()),
           "- wall time: " + "; ".join(f"{k} {t:.1f} s" for k, t in timings.items()) + f"; total {total_s:.1f} s",
           f"- mode: {'QUICK (reduced sweeps: not the paper in full)' if quick else 'full'}",
           "- made by: `make tables` (python -m kbref.compare.tables)", ""]
    from ..paper.numbers import markdown as at_a_glance
    out += at_a_glance(results).splitlines() + [""]
    paper = [sec for sec in SECTIONS if "NOT IN PAPER" not in (sec[1] or "")]
    beyond = [sec for sec in SECTIONS if "NOT IN PAPER" in (sec[1] or "")]
    for group, heading in ((paper, "The paper, section by section"),
                           (beyond, "Beyond the paper — everything in this part is NOT IN PAPER")):
        out += [f"# {heading}", ""]
        for part, title, intro, items in group:
            if part not in timings:
                continue
            if title:
                out += [f"## {title}", "", intro, ""]
            for item in items:
                out += _item(results, item)
        if group is beyond:
            out += [report_section(results)]
    out += figure_checks(results)
    atomic_write_text(results / "REPORT.md", "\n".join(out) + "\n")


def figure_checks(results: Path) -> list[str]:
    """REPORT.md's last part: every figure this run saved and what ``plotting.legibility`` found on it
    (also results/figure_checks.md). NOT IN PAPER."""
    from .plotting import CHECKED
    lines = ["## Figure checks (NOT IN PAPER)", "",
             "Each figure saved by this run, checked as laid out (`compare/common/plotting.legibility`): axis labels; "
             "titles, texts, axis labels and legends inside the canvas; legends off the tick labels; arrows inside "
             "their axes and no longer than the spacing of their bases. The rendered sample images "
             "(`section53_*.png`) are pixels, not plots, and are not checked.", "",
             "| figure | problems |", "|---|---|"]
    for path, problems in sorted(CHECKED.items()):
        lines.append(f"| {Path(path).name} | {'; '.join(problems) if problems else 'none'} |")
    if not CHECKED:
        lines.append("| — | no figure was saved in this run |")
    atomic_write_text(results / "figure_checks.md", "\n".join(lines) + "\n")
    return [""] + lines + [""]


DOC_FIGURES = ("fig1a.png", "fig2.png", "fig3.png", "fig4.png", "fig5.png", "fig6.png", "atlas.png",
               "uncertainty_map_opencv-jy-left.png")


def copy_doc_figures(results: Path, docs_figures: Path, since: float = 0.0) -> list[str]:
    """Copy the figures the docs pages show from results/figures, atomically — only those written
    since ``since`` (a time stamp: this run's figures, never a QUICK run's left in results/)."""
    copied = []
    for name in DOC_FIGURES:
        src = Path(results) / "figures" / name
        if src.exists() and src.stat().st_mtime >= since:
            write_output(docs_figures / name, src.read_bytes(), create_parents=True)
            copied.append(name)
    return copied


#: The heading of REPORT.md's survey section (written by compare/studies/survey.py, kept by make tables).
REPORT_HEADING = "## Conformance survey — other libraries' Kannala–Brandt (KB4) models (NOT IN PAPER)"


def report_section(results: Path) -> str:
    """REPORT.md's survey section: results/survey.md when it exists, else how to make it."""
    md = results / "survey.md"
    # survey.md's own sections become subsections here
    body = re.sub(r"^## ", "### ", md.read_text().split("\n", 1)[1].strip(), flags=re.M) if md.exists() else (
        "Not run. `make survey` builds each implementation in its own place (`.venv-survey` from PyPI: GTSAM, "
        "pycolmap, PoseLib, Project Aria tools, SymForce; two crates from crates.io with cargo in "
        "`build/survey-rust`; Debian's ViSP through apt) and writes `results/survey.csv` and `results/survey.md`, "
        "which this section then shows.")
    return f"{REPORT_HEADING}\n\n{body}\n"
