"""The survey's grading and tables (compare/studies/survey.py) on implementations whose verdicts
are known by construction: the mutation study's correct KB4 and its "θ clamped at 90°" bug
(tests/mutants.py). The drivers themselves need .venv-survey (`make survey`); here we check
that they import nothing of kbref's, so they can run there."""
import ast
import csv
import json

import numpy as np

from kbref.compare.studies import survey
from kbref.compare.survey.drivers import write_rows
from tests import mutants
from tests.conftest import ROOT


def test_drivers_import_only_the_standard_library_numpy_and_the_libraries():
    tree = ast.parse((ROOT / "compare" / "survey" / "drivers.py").read_text())
    top = {a.name.split(".")[0] for n in tree.body if isinstance(n, ast.Import) for a in n.names}
    top |= {n.module.split(".")[0] for n in tree.body if isinstance(n, ast.ImportFrom) and n.module}
    assert top <= {"__future__", "argparse", "json", "sys", "traceback", "pathlib", "numpy"}, top
    inner = {n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert not any(m.startswith(("reference", "compare")) for m in inner)


def _fake_driver_output(tmp_path):
    out = tmp_path / "drivers"
    versions = {}
    for name, bug in (("kb4-correct", None), ("kb4-clamped", "θ clamped at 90°")):
        d = out / name
        d.mkdir(parents=True)
        for f in sorted((ROOT / "fixtures" / "conformance").glob("*_kb4.json")):
            case = json.loads(f.read_text())
            write_rows(d / f"{f.stem}.pixels.csv", ("u", "v"), mutants.kb4_project(case["points"], case["params"], bug))
            write_rows(d / f"{f.stem}.backward_exact.csv", ("theta", "phi"),
                               mutants.kb4_unproject(case["query_pixels"], case["params"], case["theta_max"], bug))
        versions[name] = {"version": "0", "api": "tests/mutants.py", "notes": "", "backward": True,
                          "repro": {"setup": "c = {fx!r}", "forward": "project({X!r}, {Y!r}, {Z!r})",
                                    "backward": "unproject({u!r}, {v!r})"}}
    versions["no-backward"] = dict(versions["kb4-correct"], backward=False)
    (out / "no-backward").symlink_to(out / "kb4-correct")
    return out, versions


def test_survey_tables_from_known_verdicts(tmp_path):
    out, versions = _fake_driver_output(tmp_path)
    rows, fails = survey.grade(out, versions)
    results = tmp_path / "results"
    results.mkdir()
    (results / "REPORT.md").write_text("# report\n\n" + survey.report_section(results))
    survey.write(results, rows, fails, versions)
    with open(results / "survey.csv") as fh:
        got = list(csv.DictReader(fh))
    assert list(got[0]) == list(survey.COLUMNS)
    assert len(got) == 3 * len(list((ROOT / "fixtures" / "conformance").glob("*_kb4.json"))) * 2
    correct = [r for r in got if r["implementation"] == "kb4-correct"]
    assert {r["verdict"] for r in correct} == {"exact"}
    clamped = {(r["lens"], r["model"], r["direction"]): r for r in got if r["implementation"] == "kb4-clamped"}
    failing = {k for k, r in clamped.items() if r["verdict"] == "fail"}
    assert failing == {(lens, m, "forward") for lens in ("fisheye190", "fisheye200mm", "turning112") for m in ("p6", "p9")}
    assert all("beyond 90°" in clamped[k]["note"] for k in failing)
    assert {r["verdict"] for r in got if r["implementation"] == "no-backward" and r["direction"] == "backward"} \
        == {"not-applicable"}
    md = (results / "survey.md").read_text()
    assert "### kb4-clamped forward" in md and "limitation: only rays at or beyond 90° fail" in md
    assert "project(" in md and "{X!r}" not in md                       # the reproduction is filled in
    report = (results / "REPORT.md").read_text()
    assert report.count(survey.REPORT_HEADING) == 1 and "kb4-clamped" in report and "Not run" not in report


def test_report_says_how_to_make_the_survey_when_it_is_missing(tmp_path):
    assert "`make survey`" in survey.report_section(tmp_path) and "Not run" in survey.report_section(tmp_path)


def test_the_survey_runs_in_its_own_environment():
    mk = (ROOT / "Makefile").read_text()
    req = (ROOT / "compare" / "survey" / "requirements.txt").read_text()
    assert "/usr/bin/python3 -m venv $(SURVEY_VENV)" in mk and "--system-site-packages $(SURVEY_VENV)" not in mk
    pins = dict(ln.split("==") for ln in req.splitlines() if ln and not ln.startswith("#"))
    assert int(pins["numpy"].split(".")[0]) >= 2
    assert {"gtsam", "pycolmap", "poselib", "symforce-sym"} <= set(pins)
    assert np.__version__.startswith("1.")                              # .venv keeps Debian's numpy
