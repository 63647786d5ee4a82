"""The compiled CSV rows (issue #28): csvio.c reads and writes kbref's CSV grammar with the same
values, chunks, line numbers, messages and characters as kbref.io's Python reader and Python's own
float formatting, which are the expected values here (the Python path is the reference: it is the
grammar as kbref.io writes it, and f"{x:.17g}" is Python's correctly rounded formatting)."""
import random

import numpy as np
import pytest

from kbref import compute, engine, io
from kbref.errors import InputError

pytestmark = pytest.mark.skipif(not engine.available(), reason="the compiled engine is not built")


def _python17(rows) -> str:
    return "".join(",".join(f"{v:.17g}" for v in r) + "\n" for r in rows)


def test_numbers_are_written_as_python_writes_them():
    rng = np.random.default_rng(0)
    n = 60_000
    x = np.concatenate([
        rng.uniform(0, 1280, n), rng.normal(size=n),
        10.0 ** rng.uniform(-320, 308, n) * rng.choice([-1, 1], n),           # every exponent: the snprintf path too
        rng.integers(1, 2 ** 20, n) * 2.0 ** rng.integers(-60, 40, n),       # exact dyadics: ties at the 18th digit
        2.0 ** np.arange(-80, 80), 10.0 ** np.arange(-30, 30),
        np.nextafter(10.0 ** np.arange(-30, 30), 0), np.nextafter(10.0 ** np.arange(-30, 30), np.inf),
        [0.0, -0.0, 1e16, 1e17, 99999999999999999.0, 9.999999999999999e16, 5e-324, 1.7976931348623157e308,
         np.inf, -np.inf, np.nan, 2.0 ** 53, 2.0 ** 53 + 2, 0.3, 2 / 3, 1e-5, 1e-6, 1e-7, 2.0 ** -25]])
    X = x[: len(x) // 3 * 3].reshape(-1, 3)
    assert engine.csv_format(X) == _python17(X)
    assert io.format_csv(("a", "b", "c"), X, fast=compute.csv_rows("c")) == io.format_csv(("a", "b", "c"), X)


def _cell(rnd, bad_rate):
    x = rnd.choice([rnd.uniform(-1e3, 1e3), rnd.expovariate(1) * 10 ** rnd.randint(-30, 30), 0.0,
                    2.0 ** rnd.randint(-70, 70)])
    if rnd.random() < bad_rate:
        s = rnd.choice(["1.", ".5", "+3", "-0", "00012", "1e5", "1E-5", "1e+400", "1e-400", "nan", "inf", "-Infinity",
                        "1e", "0x10", "1_0", "", " ", "1.5.5", "\u0661", "unsupported", "1,", "'1'"])
    else:
        s = rnd.choice(["%.17g", "%.9g", "%g", "%.3f", "%e", "%.20e", "%.25f"]) % x
    return rnd.choice(["", " ", "\t", "  "]) + s + rnd.choice(["", " ", "\t"])


def _read(path, fast, **kw):
    try:
        return [tuple(np.array(a) for a in ch) for ch in io.iter_csv(path, ("X", "Y", "Z"), fast=fast, **kw)]
    except InputError as e:
        return str(e)


@pytest.mark.parametrize("block,bad_rate", [(7, 0.002), (4096, 0.002), (13, 0.1), (io.READ_BLOCK, 0.02)])
def test_rows_are_read_as_the_python_reader_reads_them(tmp_path, monkeypatch, block, bad_rate):
    # random files: blank lines, CRLF, a missing final newline, a stray \r, cells of every form,
    # wrong column counts and bad words; blocks small enough that lines straddle them
    monkeypatch.setattr(io, "READ_BLOCK", block)
    rnd = random.Random(block)
    fast = compute.csv_rows("c")
    path = tmp_path / "t.csv"
    for trial in range(60):
        lines = [rnd.choice(["X,Y,Z", " X , Y,Z", "\ufeffX,Y,Z"]) if trial % 5 else "X,Y,Z"]
        for _ in range(rnd.randint(0, 50)):
            k = rnd.random()
            if k < 0.05:
                lines.append(rnd.choice(["", "  ", "\t"]))
            elif k < 0.05 + 10 * bad_rate:
                lines.append(",".join(_cell(rnd, bad_rate) for _ in range(rnd.choice([2, 4]))))
            else:
                lines.append(",".join(_cell(rnd, bad_rate) for _ in range(3)))
        sep = rnd.choice(["\n", "\r\n"])
        path.write_bytes((sep.join(lines) + rnd.choice(["", sep, "\r"])).encode("utf-8"))
        for kw in ({}, {"nonfinite": True}, {"unsupported": "unsupported"}, {"chunk_rows": 7}):
            a, b = _read(path, fast, **kw), _read(path, None, **kw)
            if isinstance(a, str) or isinstance(b, str):
                assert a == b
            else:
                assert len(a) == len(b)
                for ca, cb in zip(a, b):
                    assert all(np.array_equal(x, y, equal_nan=True) and x.dtype == y.dtype for x, y in zip(ca, cb))


def test_the_command_line_writes_the_same_bytes_and_stops_at_the_same_line(tmp_path):
    # `kbref project` on the compiled engine: its output is Python's formatting of the engine's pixels
    # of the rows Python's reader reads; a bad row past the first chunk gives the numpy engine's
    # one-line message, after the same rows on stdout
    import subprocess
    import sys
    from kbref.io import load_model
    from tests.conftest import ROOT
    model = ROOT / "tests" / "bad_inputs" / "model_ok.json"
    rng = np.random.default_rng(1)
    X = np.column_stack([rng.uniform(-1, 1, 150_000), rng.uniform(-1, 1, 150_000), rng.uniform(0.3, 3, 150_000)])
    good = tmp_path / "good.csv"
    good.write_text("X,Y,Z\r\n" + "".join(f"{a:.9g}, {b:.17g},\t{c:g}\r\n" + ("\n" if i % 1000 == 0 else "")
                                         for i, (a, b, c) in enumerate(X)))
    bad = tmp_path / "bad.csv"
    bad.write_text(good.read_text().replace(f"{X[120_000, 0]:.9g}, ", "0x1f, ", 1))
    out = {}
    for e in ("c", "numpy"):
        for f in (good, bad):
            r = subprocess.run([sys.executable, "-m", "kbref", "--engine", e, "project", str(model), str(f)],
                               capture_output=True, cwd=ROOT)
            out[e, f.name] = (r.returncode, r.stdout, r.stderr)
    Xr = io.read_csv(good, ("X", "Y", "Z"))                      # Python's reader
    p, tm, _, _ = load_model(model)
    assert out["c", "good.csv"] == (0, ("u,v\n" + _python17(compute.project(Xr, p, engine="c"))).encode(), b"")
    assert out["c", "bad.csv"][::2] == out["numpy", "bad.csv"][::2]
    code, stdout, stderr = out["c", "bad.csv"]
    assert code == 2 and b"0x1f" in stderr and stderr.count(b"\n") == 1
    assert stdout.count(b"\n") == out["numpy", "bad.csv"][1].count(b"\n") == 100_001   # the first chunk and its header
