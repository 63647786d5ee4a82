"""Inputs at the boundary (issue: reliability): the CSV grammar, JSON structure, numbers near the
limits of double precision, and arguments. Each bad input: exit 2, one line naming the file,
line or field, no traceback, no output file."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import CONFORMANCE, ROOT

BAD = Path(__file__).parent / "bad_inputs"
MODEL = BAD / "model_ok.json"


def kbref(*args):
    return subprocess.run([sys.executable, "-m", "kbref", *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT)


def refused(r, *says):
    assert r.returncode == 2, (r.returncode, r.stdout[:200], r.stderr)
    assert "Traceback" not in r.stderr and "Warning" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    for s in says:
        assert s in r.stderr, r.stderr
    return r.stderr


# ---- the CSV grammar: plain ASCII decimal/scientific numbers, rows split on \n and \r\n only ----
@pytest.mark.parametrize("body,says", [
    ("1_0,2,3", "'1_0' is not a number"),                               # Python's float() would read 10
    ("\u0661,2,3", "is not ASCII"),                                     # Arabic-Indic digit one
    ("\uff11,2,3", "is not ASCII"),                                     # full-width digit one
    ("1,\u00a02,3", "is not ASCII"),                                    # no-break space
    ("1,2,3\v4,5,6", "5 columns, expected 3"),                          # \v does not split a row (5 cells, one line)…
    ("1,2,3\f4,5,6", "5 columns, expected 3"),                          # …nor \f…
    ("1,2,3\u20284,5,6", "is not ASCII"),                               # …nor U+2028
    ("1,2,3\r4,5,6", "5 columns, expected 3"),                          # a lone \r is not a line break
    ("nan,2,3", "'nan' is not a number"),
    ("1e999,2,3", "'1e999' is not finite"),
    ("0x10,2,3", "'0x10' is not a number"),
])
def test_csv_grammar(tmp_path, body, says):
    f = tmp_path / "p.csv"
    f.write_bytes(("X,Y,Z\n" + body + "\n").encode())
    out = tmp_path / "out.csv"
    refused(kbref("project", MODEL, f, "--out", out), "p.csv: line 2", says)
    assert not out.exists()


def test_line_numbers_count_only_real_line_breaks(tmp_path):
    # \r\n and \n both end a line; blank lines count; the bad row is reported at its own line
    f = tmp_path / "p.csv"
    f.write_bytes(b"X,Y,Z\r\n0.1,0.2,1\r\n\r\n0.2,0.1,1\nbad,1,1\n")
    refused(kbref("project", MODEL, f), "line 5, column X")


def test_a_huge_bad_cell_is_not_echoed_whole(tmp_path):
    f = tmp_path / "p.csv"
    f.write_bytes(b"X,Y,Z\n1,2," + b"7" * 5_000_000 + b"x\n")
    err = refused(kbref("project", MODEL, f))
    assert len(err) < 400 and "5000001 characters" in err


# ---- JSON structure ------------------------------------------------------------------------
def _model(tmp_path, text):
    f = tmp_path / "m.json"
    f.write_text(text)
    return f


@pytest.mark.parametrize("text,says", [
    ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
    ('{"model": "p6", "params": {"k1": 1' + "0" * 400 + ', "k2": 0, "mu": 1, "mv": 1, "u0": 0, "v0": 0}}',
     "integer of 401 digits"),
    ('{"model": ["p6"], "params": {}}', "field 'model' is ['p6']"),
    ('{"model": "p6", "params": {"k1": "1", "k2": 0, "mu": 1, "mv": 1, "u0": 0, "v0": 0}}', "params.k1: expected a number"),
    ('{"model": "p6", "params": [1, 2]}', "expected an object of parameter names"),
])
def test_json_structure_of_a_model(tmp_path, text, says):
    pts = tmp_path / "p.csv"
    pts.write_text("X,Y,Z\n0.1,0.2,1\n")
    refused(kbref("project", _model(tmp_path, text), pts), "m.json", says)


@pytest.mark.parametrize("change,says", [
    (lambda d: d.update(tolerance="1e-9"), "tolerance must be an object"),
    (lambda d: d["tolerance"].update(pixels="tight"), "tolerance.pixels: expected a finite number"),
    (lambda d: d["pixels"][3].append(1.0), "pixels[3]: expected 2 numbers"),
    (lambda d: d["pixels"].pop(), "pixels (expected one per point)"),
    (lambda d: d.update(model=["p9"]), "unknown model"),
])
def test_json_structure_of_a_conformance_file(tmp_path, change, says):
    d = json.loads((CONFORMANCE / "fisheye180_p9.json").read_text())
    change(d)
    f = tmp_path / "case.json"
    f.write_text(json.dumps(d))
    out = tmp_path / "mine.csv"
    out.write_text("u,v\n1,2\n")
    refused(kbref("check", f, out), "case.json", says)


# ---- numbers near the limits of double precision -------------------------------------------
def test_a_far_point_beyond_theta_max_is_refused_not_projected(tmp_path):
    # (1.7e308, −1.7e308, −1.7e308) lies at θ = 125.26° (mathematics: atan2(√2, −1)); θmax = 90°
    f = tmp_path / "p.csv"
    f.write_text("X,Y,Z\n1.7e308,-1.7e308,-1.7e308\n")
    refused(kbref("project", MODEL, f), "line 2: the point lies at θ = 125.264°")


def test_parameters_too_large_for_double_precision_give_no_inf(tmp_path):
    m = _model(tmp_path, '{"model": "p6", "params": {"k1": 1e300, "k2": 0, "mu": 1e300, "mv": 1e300, '
                         '"u0": 0, "v0": 0}, "theta_max": 1.0}')
    f = tmp_path / "p.csv"
    f.write_text("X,Y,Z\n0.5,0.2,1\n")
    out = tmp_path / "out.csv"
    refused(kbref("project", m, f, "--out", out), "line 2: the pixel is not a finite number")
    assert not out.exists()


# ---- arguments ------------------------------------------------------------------------------
@pytest.mark.parametrize("args,says", [
    (("--max-nfev", "0"), "0 is not a positive number"),
    (("--max-nfev", "-1"), "-1 is not a positive number"),
    (("--max-nfev", "ten"), "'ten' is not a whole number"),
    (("--reject-outliers", "nan"), "'nan' is not a positive finite number"),
    (("--out", ""), "empty file name"),
])
def test_calibrate_arguments(args, says):
    refused(kbref("calibrate", BAD / "obs_ok.json", "--model", "p6", *args), says)


def test_a_calibration_output_is_checked_before_the_work(tmp_path):
    # a folder as --out is refused at once, not after the fit
    refused(kbref("calibrate", BAD / "obs_ok.json", "--model", "p9", "--out", tmp_path), "is a folder")
