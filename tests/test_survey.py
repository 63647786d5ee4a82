"""The survey's grading and tables (compare/studies/survey.py) on implementations whose verdicts
are known by construction: the mutation study's correct KB4 and its "θ clamped at 90°" bug
(tests/mutants.py). The drivers themselves need .venv-survey (`make survey`); here we check
that they import nothing of kbref's, so they can run there."""
import ast
import csv
import json

import numpy as np
import pytest

from kbref import check, forward, params as P, vectors
from kbref.compare.studies import survey
from kbref.compare.survey.drivers import kb4_params, write_rows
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
    """Implementations whose verdicts are known by construction (tests/mutants.py): the correct KB4 on
    the full domain, its "θ clamped at 90°" bug on the full domain (wrong answers past 90°), the same
    clamped bug declared plane-based (front: that tier not graded), and one with no unprojection."""
    out = tmp_path / "drivers"
    versions = {}
    for name, bug, domain in (("kb4-correct", None, "full"), ("kb4-clamped", "θ clamped at 90°", "full"),
                              ("kb4-clamped-plane", "θ clamped at 90°", "front")):
        d = out / name
        d.mkdir(parents=True)
        for f in survey.survey_files():
            case = json.loads(f.read_text())
            c = kb4_params(case)
            write_rows(d / f"{f.stem}.pixels.csv", ("u", "v"), mutants.kb4_project(case["points"], c, bug))
            write_rows(d / f"{f.stem}.backward_exact.csv", ("theta", "phi"),
                       mutants.kb4_unproject(case["query_pixels"], c, case["theta_max"], bug))
        versions[name] = {"version": "0", "registry": "test", "api": "tests/mutants.py", "notes": "", "backward": True,
                          "domain": {"forward": domain, "backward": domain},
                          "repro": {"setup": "import mutants\nc = {fx!r}", "forward": "project({X!r}, {Y!r}, {Z!r})",
                                    "backward": "unproject({u!r}, {v!r})"}}
    versions["no-backward"] = dict(versions["kb4-correct"], backward=False)
    (out / "no-backward").symlink_to(out / "kb4-correct")
    return out, versions


def test_survey_files_are_p6_and_p9_of_both_conventions_and_the_drivers_convert_like_kbref():
    files = survey.survey_files()
    assert len(files) == 8 * 2 * 2 and not any("_p23" in f.stem for f in files)
    for f in files:
        case = json.loads(f.read_text())
        mine = kb4_params(case)                                  # the drivers' own conversion
        ref = P.to_kb4(vectors.case_params(case))                # kbref's (reference/params.py)
        assert mine.keys() == ref.keys()
        for k in mine:
            assert mine[k] == pytest.approx(ref[k], rel=1e-15, abs=1e-18), (f.stem, k)


def test_survey_tables_from_known_verdicts(tmp_path):
    out, versions = _fake_driver_output(tmp_path)
    rows, fails = survey.grade(out, versions)
    results = tmp_path / "results"
    results.mkdir()
    (results / "REPORT.md").write_text("# report\n\n" + survey.report_section(results))
    probes = [{"implementation": "kb4-correct", "probe": "on-axis point", "result": "(cx, cy)"},
              {"implementation": "kb4-correct", "probe": "tolerance and ε options", "result": "none",
               "graded": [{"label": "as is", "dir": str(out / "kb4-correct"), "file": "fisheye190_p9_kb4",
                           "what": "pixels", "domain": "full"}]}]
    survey.write(results, rows, fails, versions, survey.grade_probes(probes))
    with open(results / "survey.csv") as fh:
        got = list(csv.DictReader(fh))
    assert list(got[0]) == list(survey.COLUMNS)
    by = lambda impl: [r for r in got if r["implementation"] == impl]          # noqa: E731
    assert {r["verdict"] for r in by("kb4-correct")} == {"exact"}
    assert {r["tier"] for r in by("kb4-correct")} == {"axis", "front", "back"}
    # one row per file × direction × tier the file has
    n_tiers = sum(len({t for t in check.tier_of(forward.directions(np.array(json.loads(f.read_text())["points"]))[0])})
                  for f in survey.survey_files())
    assert sum(r["direction"] == "forward" for r in by("kb4-correct")) == n_tiers
    failing = {(r["lens"], r["model"], r["convention"], r["direction"], r["tier"]) for r in by("kb4-clamped")
               if r["verdict"] == "fail"}
    assert failing == {(lens, m, conv, "forward", "back") for lens in ("fisheye190", "fisheye200mm", "turning112")
                       for m in ("p6", "p9") for conv in ("paper", "kb4")}
    assert {r["kind"] for r in by("kb4-clamped") if r["verdict"] == "fail"} == {"bug: silent wrong answer"}
    # the same outputs from an API declared plane-based: that tier is not graded, nothing fails
    plane = by("kb4-clamped-plane")
    assert {r["verdict"] for r in plane if r["tier"] == "back"} == {"not-graded"}
    assert "fail" not in {r["verdict"] for r in plane}
    assert {r["verdict"] for r in by("no-backward") if r["direction"] == "backward"} == {"not-applicable"}
    md = (results / "survey.md").read_text()
    assert "### kb4-clamped forward" in md and "kind: bug: silent wrong answer" in md
    assert "### kb4-clamped-plane" not in md and "n/r" in md
    assert "project(" in md and "{X!r}" not in md                       # the reproduction is filled in
    assert "| kb4-correct | tolerance and ε options | none; as is: EXACT" in md
    report = (results / "REPORT.md").read_text()
    assert report.count(survey.REPORT_HEADING) == 1 and "kb4-clamped" in report and "Not run" not in report


def test_the_survey_reaches_beyond_pypi():
    """≥ 3 implementations from outside PyPI, each built by make survey in its own place: two crates
    (cargo, pinned by Cargo.lock, its own target folder), ViSP and OpenCV's C++ from Debian (apt, g++)."""
    from kbref.compare.survey import drivers
    outside = {n for n, c in drivers.RUST_CRATES.items()} | {i.name for i in drivers.IMPLEMENTATIONS
                                                              if i.REGISTRY != "PyPI"} | {"opencv-cpp"}
    assert len(outside) >= 3
    mk = (ROOT / "Makefile").read_text()
    assert "cargo build -q --release --locked --manifest-path compare/survey/rust/Cargo.toml --target-dir build/survey-rust" in mk
    assert "SURVEY_APT  := libvisp-dev" in mk and "pkg-config --cflags --libs visp" in mk
    lock = (ROOT / "compare" / "survey" / "rust" / "Cargo.lock").read_text()
    for name in drivers.RUST_CRATES:
        assert f'name = "{name}"' in lock
    for impl in drivers.IMPLEMENTATIONS:
        assert set(impl.DOMAIN) == {"forward", "backward"} and set(impl.DOMAIN.values()) <= set(check.DOMAINS)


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


@pytest.mark.slow
def test_make_survey_runs_and_finds_what_the_docs_report(tmp_path):
    """`make survey` end to end (its environments built once, as from a clean clone: PyPI wheels in
    .venv-survey, the crates by cargo, ViSP through apt), into a scratch folder. The findings are
    the peers' own outputs graded in this run; docs/conformance.md#survey reports them."""
    import subprocess
    b, r = tmp_path / "build", tmp_path / "results"
    p = subprocess.run(["make", "-s", "survey", f"SURVEY_BUILD={b}", f"SURVEY_RESULTS={r}"], cwd=ROOT,
                       capture_output=True, text=True, timeout=1800)
    assert p.returncode == 0, p.stderr[-3000:]
    with open(r / "survey.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert "tier" in rows[0] and "kind" in rows[0]
    graded = {x["implementation"]: x["registry"] for x in rows if x["verdict"] in ("exact", "pass", "fail")}
    assert sum(reg != "PyPI" for reg in graded.values()) >= 3, graded
    fail = {(x["implementation"], x["lens"], x["direction"], x["tier"], x["kind"]) for x in rows if x["verdict"] == "fail"}
    # OpenCV's clip of θd at π/2, below 90°, a silent wrong answer
    assert ("opencv-python", "radius85", "backward", "front", "bug: silent wrong answer") in fail
    # the plane-based APIs' tier past 90° is never graded, never failed
    for impl in ("opencv-python", "opencv-cpp", "poselib", "gtsam", "visp"):
        assert {x["verdict"] for x in rows if x["implementation"] == impl and x["tier"] == "back"} == {"not-graded"}
    md = (r / "survey.md").read_text()
    assert "## API probes" in md and "| poselib | unknown model name |" in md
    # every figure docs/conformance.md quotes from the survey is this run's (tests/doc_numbers.py)
    from tests import doc_numbers
    assert not doc_numbers.check_survey(r), "\n".join(doc_numbers.check_survey(r))
    assert "### camera-intrinsic-model backward" in md and "turning point" in md.split("### camera-intrinsic-model backward")[1][:1500]
