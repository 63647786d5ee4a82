"""Property-based tests of the command line's promises (issue: reliability), on generated CSV and
JSON inputs: the exit status is in the documented set, there is no traceback, stderr has at most
one line, there is no output file unless the command succeeded, and an existing output file is
left exactly as it was when the command fails. The command line runs in-process (kbref.cli.main)."""
import contextlib
import io as stdio
import json
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings, strategies as st

from kbref import cli
from tests.conftest import CONFORMANCE

BAD = Path(__file__).parent / "bad_inputs"
MODEL = BAD / "model_ok.json"
DOCUMENTED = {0, 1, 2, 3}
PRECIOUS = "an existing file that a failed command must not touch\n"

numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr),
                    st.integers(-10**400, 10**400).map(str),
                    st.floats(-2, 2).map(lambda x: f"{x:.6g}"))
junk = st.one_of(st.text(max_size=12), st.sampled_from(["nan", "inf", "unsupported", "1_0", "0x1f", " ", "",
                                                         "\u0661", "\uff11", "1e999", "--1", "1.2.3", "\x00"]))
cells = st.one_of(numbers, numbers, junk)
separators = st.sampled_from(["\n", "\n", "\r\n", "\r", "\v", "\f", "\u2028", "\n\n"])


# a valid row of each kind: points in front of the camera (θ < 90°) and pixels near the centre
VALID = {("X", "Y", "Z"): st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(0.2, 3)),
         ("u", "v"): st.tuples(st.floats(400, 880), st.floats(300, 660))}


@st.composite
def csv_files(draw, columns):
    """Mostly well-formed files (a right header, valid rows, \\n line ends) with hostile parts
    mixed in — junk cells, wrong column counts, other line breaks, raw bytes — so that both the
    success and the failure paths are exercised."""
    good_header = ",".join(columns)
    header = draw(st.one_of(*[st.just(good_header)] * 12, st.just(good_header.upper()), st.text(max_size=10)))
    valid = VALID[columns].map(lambda t: ",".join(f"{x:.9g}" for x in t))
    hostile = st.lists(cells, min_size=0, max_size=len(columns) + 1).map(",".join)
    rows = draw(st.lists(st.one_of(*[valid] * 20, hostile), min_size=0, max_size=6))
    seps = st.sampled_from(["\n"] * 60 + ["\r\n"] * 5 + ["\r", "\v", "\f", "\u2028", "\n\n"])
    text = "".join(p + draw(seps) for p in [header] + rows)
    raw = text.encode("utf-8", "surrogatepass")
    return draw(st.one_of(*[st.just(raw)] * 12, st.just(raw[: len(raw) // 2]), st.binary(max_size=40)))


json_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-10**30, 10**30), st.floats(), st.text(max_size=8)),
    lambda children: st.one_of(st.lists(children, max_size=4), st.dictionaries(st.text(max_size=6), children, max_size=4)),
    max_leaves=12)


def run(argv):
    err, out = stdio.StringIO(), stdio.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        status = cli.main([str(a) for a in argv])
    return status, err.getvalue()


def check_promises(status, stderr, out_file: Path, existed: bool, allowed=DOCUMENTED):
    assert status in allowed, (status, stderr)
    assert "Traceback" not in stderr, stderr
    # one line: the error, or the command's summary; warnings on what a result can be trusted for
    # (": warning: ") are extra lines, and only on success
    lines = stderr.strip().splitlines()
    assert len([ln for ln in lines if ": warning: " not in ln]) <= 1, stderr
    assert status == 0 or len(lines) <= 1, stderr
    if status != 0:
        if existed:
            assert out_file.read_text() == PRECIOUS
        else:
            assert not out_file.exists()
    assert not list(out_file.parent.glob(".kbref-*")), "a temporary file was left behind"


SETTINGS = dict(max_examples=150, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])


def _forward_or_backward(command, columns):
    @settings(**SETTINGS)
    @given(csv_files(columns), st.booleans())
    def prop(raw, existed):
        with tempfile.TemporaryDirectory() as d:
            f, out = Path(d) / "input.csv", Path(d) / "out.csv"
            f.write_bytes(raw)
            if existed:
                out.write_text(PRECIOUS)
            status, err = run([command, MODEL, f, "--out", out])
            check_promises(status, err, out, existed, {0, 2})
    return prop


test_project_on_generated_csv = _forward_or_backward("project", ("X", "Y", "Z"))
test_backproject_on_generated_csv = _forward_or_backward("backproject", ("u", "v"))


@settings(**SETTINGS)
@given(csv_files(("u", "v")))
def test_check_on_generated_csv(raw):
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "mine.csv"
        f.write_bytes(raw)
        status, err = run(["check", CONFORMANCE / "fisheye180_p9.json", f])
        check_promises(status, err, Path(d) / "none", False, {0, 1, 2})


@settings(**SETTINGS)
@given(st.sampled_from(["model", "params", "theta_max", "image_size", None]), json_values, st.booleans())
def test_project_on_generated_model_json(field, value, existed):
    model = json.loads(MODEL.read_text())
    if field is None:
        model = value
    else:
        model[field] = value
    with tempfile.TemporaryDirectory() as d:
        m, pts, out = Path(d) / "m.json", Path(d) / "p.csv", Path(d) / "out.csv"
        m.write_text(json.dumps(model))
        pts.write_text("X,Y,Z\n0.1,0.2,1\n")
        if existed:
            out.write_text(PRECIOUS)
        status, err = run(["project", m, pts, "--out", out])
        check_promises(status, err, out, existed, {0, 2})


@settings(**{**SETTINGS, "max_examples": 60})
@given(st.sampled_from(["format", "name", "image_size", "target", "nominal", "views", "held_out_views", None]),
       json_values, st.booleans())
def test_calibrate_on_generated_observations_json(field, value, existed):
    obs = json.loads((BAD / "obs_ok.json").read_text())
    if field is None:
        obs = value
    else:
        obs[field] = value
    with tempfile.TemporaryDirectory() as d:
        f, out = Path(d) / "obs.json", Path(d) / "result.json"
        f.write_text(json.dumps(obs))
        if existed:
            out.write_text(PRECIOUS)
        status, err = run(["calibrate", f, "--model", "p6", "--max-nfev", "50", "--out", out])
        # a calibration that did not converge (3) writes its result; every other failure writes nothing
        if status == 3:
            assert out.exists() and "NOT CONVERGED" in out.read_text()
            status = 0
        check_promises(status, err, out, existed, {0, 2})


# issue #31: the commands added since — evaluate, uncertainty, residuals on a result file; the
# observations importers — under the same promises, on generated fields and files
_RESULT = {}


def _a_result() -> dict:
    """A real p6 result of obs_ok.json, made once (kbref calibrate in-process)."""
    if not _RESULT:
        with tempfile.TemporaryDirectory() as d:
            out = Path(d) / "r.json"
            status, err = run(["calibrate", BAD / "obs_ok.json", "--model", "p6", "--out", out])
            assert status == 0, err
            _RESULT.update(json.loads(out.read_text()))
    return json.loads(json.dumps(_RESULT))


RESULT_FIELDS = ["model", "params", "theta_max", "rms_px", "n_views", "n_points", "poses", "centroid_correction",
                 "iterations", "termination", "converged", "stages", "warnings", "per_view", "param_std",
                 "param_correlation", "noise_sigma_px", "priors", "previous_stage", "held_out_views",
                 ("poses", 0, "id"), ("poses", 0, "rotation_vector"), ("poses", 0, "translation"), ("poses", 0)]


@settings(**{**SETTINGS, "max_examples": 80})
@given(st.sampled_from(RESULT_FIELDS), json_values, st.sampled_from(["evaluate", "uncertainty", "residuals"]),
       st.booleans())
def test_result_commands_on_generated_result_fields(field, value, command, existed):
    res = _a_result()
    path = field if isinstance(field, tuple) else (field,)
    node = res
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    with tempfile.TemporaryDirectory() as d:
        f, out = Path(d) / "r.json", Path(d) / ("out.png" if command == "residuals" else "out.csv")
        f.write_text(json.dumps(res))
        if existed:
            out.write_text(PRECIOUS)
        extra = ["--grid", "3"] if command == "uncertainty" else []
        status, err = run([command, f, BAD / "obs_ok.json", *extra, "--out", out])
        check_promises(status, err, out, existed, {0, 2})


@settings(**{**SETTINGS, "max_examples": 60})
@given(st.lists(st.one_of(numbers, junk), min_size=0, max_size=7), st.integers(0, 40))
def test_babelcalib_import_on_generated_corner_rows(cells, row):
    import shutil
    from tests.conftest import ROOT
    with tempfile.TemporaryDirectory() as d:
        base = Path(d) / "bc"
        shutil.copytree(ROOT / "fixtures" / "real" / "babelcalib-ov-plane", base)
        f = sorted((base / "corners" / "train").glob("*.orpc"))[0]
        lines = f.read_text().splitlines()
        lines[5 + row % (len(lines) - 5)] = ",".join(cells)
        f.write_text("\n".join(lines) + "\n")
        out = Path(d) / "obs.json"
        status, err = run(["observations", "babelcalib", base, "--image-size", "1280", "800", "--out", out])
        check_promises(status, err, out, False, {0, 2})


@settings(**{**SETTINGS, "max_examples": 60})
@given(st.text(max_size=40), st.sampled_from(["object", "image"]))
def test_opencv_xml_import_on_generated_matrices(body, which):
    from tests.conftest import ROOT
    jy = ROOT / "fixtures" / "real" / "opencv-fisheye-jy"
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "m.xml"
        f.write_text(f"<?xml version=\"1.0\"?>\n<opencv_storage>\n<image_1>{body}</image_1>\n</opencv_storage>\n",
                     errors="surrogatepass") if "\ud800" not in body else f.write_bytes(b"\xff")
        obj, img = (f, jy / "left.xml") if which == "object" else (jy / "object.xml", f)
        out = Path(d) / "obs.json"
        status, err = run(["observations", "opencv-xml", obj, img, "--image-size", "1280", "800", "--out", out])
        check_promises(status, err, out, False, {0, 2})


@settings(**{**SETTINGS, "max_examples": 60})
@given(st.sampled_from(["n_ima", "nx", "ny", "x_1", "X_1", "active_images"]),
       st.one_of(st.floats(), st.integers(-10**6, 10**6), st.text(max_size=5),
                 st.lists(st.one_of(st.floats(-1e3, 1e3), st.just(float("nan"))), min_size=0, max_size=8)))
def test_bouguet_import_on_generated_variables(name, value):
    import numpy as np
    import scipy.io as sio
    m = {"n_ima": 1, "nx": 640, "ny": 480, "x_1": np.array([[100.0, 200, 100, 200], [100, 100, 200, 200]]),
         "X_1": np.array([[0.0, 30, 0, 30], [0, 0, 30, 30], [0, 0, 0, 0]])}
    m[name] = value
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "calib_data.mat"
        try:
            sio.savemat(f, m)
        except Exception:                                  # a value scipy cannot write is no .mat file to test
            return
        out = Path(d) / "obs.json"
        status, err = run(["observations", "bouguet", f, "--out", out])
        check_promises(status, err, out, False, {0, 2})
