"""kbref as another project installs it (issue #25): the wheel and the sdist, each in a fresh virtual
environment from Debian's python3 with PyPI only (numpy 2, no Debian python packages), run every
command on the shipped fixtures, and give the numbers the suite's .venv gives (the same commands,
run here with Debian's numpy 1.24: the independent run each number is held to). A small foreign
project with its own KB4 uses the oracle API (kbref.oracle) in its own pytest file.

Slow (it downloads and installs numpy, scipy, matplotlib and OpenCV twice): marked, run in CI.
"""
import json
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import ROOT


#: Numbers printed by the two environments agree to 1e-9 of max(1, |x|): pixels and RMS to 1e-9 px
#: below 1 px and to 1e-9 relative above (a pixel near 700 to 7e-7 px). Both compute on their own
#: build of kb.c and on different numpy/LAPACK builds.
REL = 1e-9
#: What comes from the covariance (param_std, the projection σ of ``uncertainty``) passes through a
#: nearly singular normal matrix: 1e-6 relative (issue #28's standard for param_std; measured
#: between Debian's numpy 1.24 and PyPI's numpy 2: 2.9e-8 on JY left's σ(mu)); correlations are
#: printed to 6 digits, so one may round the other way (1e-6). Wall times are not compared.
SIGMA_REL, CORRELATION_ABS = 1e-6, 1.5e-6
OBS = ROOT / "fixtures" / "observations" / "opencv-jy-left.json"
MODEL = ROOT / "tests" / "bad_inputs" / "model_ok.json"


def _run(cmd, cwd=None, check=True, timeout=1200):
    r = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, cwd=cwd, timeout=timeout)
    if check and r.returncode != 0:
        raise AssertionError(f"{' '.join(map(str, cmd))} → exit {r.returncode}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}")
    return r


@pytest.fixture(scope="module")
def dists(tmp_path_factory):
    """The wheel and the sdist, built from a copy of the tracked files (the work tree is not touched)."""
    src = tmp_path_factory.mktemp("src")
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout.split(b"\0")
    for f in filter(None, files):
        f = f.decode()
        if (ROOT / f).is_file():
            (src / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / f, src / f)
    out = tmp_path_factory.mktemp("dist")
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--disable-pip-version-check", "-q", "-w", out, src])
    _run([sys.executable, "-W", "ignore", "setup.py", "-q", "sdist", "-d", out], cwd=src)
    wheel, = out.glob("kbref-*.whl")
    sdist, = out.glob("kbref-*.tar.gz")
    return wheel, sdist


#: The wheel's environment gets whatever pip resolves from PyPI (what `pip install kbref` gives a user:
#: measured 2026-12-17, numpy 2.4.6, scipy 1.17.1, matplotlib 3.11.2, OpenCV 4.14.0.94, all of whose
#: numbers equal the suite's); the sdist's pins the suite's OpenCV (4.10.0.84, built against numpy 2).
#: The chessboard corners of ``kbref observations images`` are OpenCV's own sub-pixel detection: 4.10
#: and 4.14 agree to 1e-9 px, 5.1 moved them by up to 3e-5 px (hence opencv < 5 in pyproject.toml).
SAME_OPENCV = "opencv-contrib-python-headless==4.10.0.84"


def _fresh_venv(where: Path, package: Path, *pins) -> Path:
    _run(["/usr/bin/python3", "-m", "venv", where])                       # no system site packages
    py = where / "bin" / "python"
    _run([py, "-m", "pip", "install", "-q", "--disable-pip-version-check", package, *pins, "pytest"])
    return py


@pytest.fixture(scope="module")
def wheel_env(dists, tmp_path_factory):
    return _fresh_venv(tmp_path_factory.mktemp("venv-wheel"), dists[0])


@pytest.fixture(scope="module")
def sdist_env(dists, tmp_path_factory):
    return _fresh_venv(tmp_path_factory.mktemp("venv-sdist"), dists[1], SAME_OPENCV)


@pytest.mark.slow
def test_the_wheel_has_one_import_name(dists, wheel_env):
    names = zipfile.ZipFile(dists[0]).namelist()
    tops = {n.split("/")[0] for n in names}
    assert tops == {"kbref", f"{dists[0].name.split('-')[0]}-{dists[0].name.split('-')[1]}.dist-info"}, tops
    assert any(re.match(r"kbref/engine/_kb\..*\.so$", n) for n in names), "the compiled engine is not in the wheel"
    assert sum(n.startswith("kbref/conformance/") and n.endswith(".json") for n in names) == \
        len(list((ROOT / "fixtures" / "conformance").glob("*.json")))
    shown = _run([wheel_env, "-m", "pip", "show", "-f", "kbref"]).stdout
    files = [ln.strip() for ln in shown.split("Files:")[1].splitlines() if ln.strip()]
    assert files and not any(f.startswith(("reference/", "compare/", "reference\\", "compare\\")) for f in files)
    ver = _run([wheel_env, "-c", "import numpy, kbref.engine as E, kbref.compute as c; "
                                 "print(numpy.__version__, E.available(), c.selected())"]).stdout.split()
    assert int(ver[0].split(".")[0]) >= 2 and ver[1:] == ["True", "c"], ver      # PyPI's numpy 2, the engine built


def _numbers(text: str) -> np.ndarray:
    return np.array([float(x) for x in re.findall(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?", text)])


def _same_numbers(a: str, b: str, what: str, rel: float = REL):
    x, y = _numbers(a), _numbers(b)
    assert len(x) == len(y) and len(x) > 0, f"{what}: {len(x)} numbers against {len(y)}"
    bad = np.abs(x - y) > rel * np.maximum(1.0, np.abs(y))
    assert not bad.any(), f"{what}: {bad.sum()} numbers differ, e.g. {x[bad][:3]} against {y[bad][:3]}"


def _same_result(a: dict, b: dict, path: str = ""):
    """Two calibration results field by field, with the tolerances above."""
    if isinstance(b, dict):
        assert isinstance(a, dict) and set(a) == set(b), f"{path}: keys {set(a) ^ set(b)}"
        for k in b:
            if k != "wall_s":
                _same_result(a[k], b[k], f"{path}.{k}")
    elif isinstance(b, list):
        assert isinstance(a, list) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _same_result(x, y, f"{path}[{i}]")
    elif isinstance(b, float):
        tol = (CORRELATION_ABS if "param_correlation" in path else
               SIGMA_REL * max(1.0, abs(b)) if "param_std" in path else REL * max(1.0, abs(b)))
        assert abs(a - b) <= tol, f"{path}: {a!r} against {b!r}"
    else:
        assert a == b or path.endswith(".observations"), f"{path}: {a!r} against {b!r}"


def _commands(d: Path):
    """(name, argv, the file it writes or None for stdout) — every command on the shipped fixtures."""
    conf = ROOT / "fixtures" / "conformance"
    real = ROOT / "fixtures" / "real"
    res = d / "p9.json"
    return [
        ("project", ["project", MODEL, ROOT / "tests" / "bad_inputs" / "points_ok.csv"], None),
        ("backproject", ["backproject", MODEL, ROOT / "tests" / "bad_inputs" / "pixels_ok.csv", "--exact"], None),
        ("check", ["check", conf / "fisheye190_p9.json", d / "exp.csv"], None),
        ("check --batch", ["check", "--batch", conf, d / "batch", "--json"], None),
        ("calibrate", ["calibrate", OBS, "--model", "p9", "--held-out-views", "image_0,image_5", "--out", res], res),
        ("evaluate", ["evaluate", res, OBS], None),
        ("uncertainty", ["uncertainty", res, OBS, "--grid", "4"], None),
        ("residuals", ["residuals", res, OBS, "--out", d / "res.png"], None),
        ("export opencv", ["export", res, "--to", "opencv", d / "cam.yml"], d / "cam.yml"),
        ("export kalibr", ["export", res, "--to", "kalibr", d / "camchain.yaml"], d / "camchain.yaml"),
        ("export colmap", ["export", res, "--to", "colmap", d / "cameras.txt"], d / "cameras.txt"),
        ("import", ["import", d / "cam.yml", "--from", "opencv", d / "imported.json"], d / "imported.json"),
        ("observations images", ["observations", "images", *sorted((real / "bouguet-calib-example").glob("Image*.tif"))[:4],
                                 "--board", "12x13", "--spacing", "30", "--nominal", "perspective:640:35",
                                 "--out", d / "img.json"], d / "img.json"),
        ("observations babelcalib", ["observations", "babelcalib", real / "babelcalib-ov-plane", "--image-size", "1280",
                                     "800", "--nominal", "equidistance:350:90", "--out", d / "bc.json"], d / "bc.json"),
        ("observations opencv-xml", ["observations", "opencv-xml", real / "opencv-fisheye-jy" / "object.xml",
                                     real / "opencv-fisheye-jy" / "left.xml", "--image-size", "1280", "800",
                                     "--nominal", "equidistance:350:90", "--out", d / "xml.json"], d / "xml.json"),
    ]


def _prepare(d: Path):
    d.mkdir(parents=True, exist_ok=True)
    case = json.loads((ROOT / "fixtures" / "conformance" / "fisheye190_p9.json").read_text())
    (d / "exp.csv").write_text("u,v\n" + "".join(f"{u!r},{v!r}\n" for u, v in case["pixels"]))
    (d / "batch").mkdir(exist_ok=True)
    shutil.copy(d / "exp.csv", d / "batch" / "fisheye190_p9.pixels.csv")


def _run_all(kbref_cmd, d: Path) -> dict:
    _prepare(d)
    out = {}
    for name, argv, written in _commands(d):
        r = _run([*kbref_cmd, *argv])
        out[name] = Path(written).read_text() if written else r.stdout
    return out


@pytest.fixture(scope="module")
def suite_outputs(tmp_path_factory):
    return _run_all([sys.executable, "-m", "kbref"], tmp_path_factory.mktemp("suite"))


@pytest.mark.slow
@pytest.mark.parametrize("env", ["wheel_env", "sdist_env"])
def test_every_command_gives_the_suites_numbers(env, request, suite_outputs, tmp_path):
    py = request.getfixturevalue(env)
    got = _run_all([py.parent / "kbref"], tmp_path)
    for name, text in suite_outputs.items():
        if name == "observations images":           # the source path of each image is in the file: compare views
            a, b = json.loads(got[name]), json.loads(text)
            assert [v["id"] for v in a["views"]] == [v["id"] for v in b["views"]]
            _same_numbers(json.dumps([v["image_points"] for v in a["views"]]),
                          json.dumps([v["image_points"] for v in b["views"]]), name)
            continue
        if name == "calibrate":
            _same_result(json.loads(got[name]), json.loads(text))
        else:
            _same_numbers(_strip_paths(got[name]), _strip_paths(text), name, SIGMA_REL if name == "uncertainty" else REL)

def _strip_paths(text: str) -> str:
    """Paths and dates differ between the two runs; the numbers that matter do not."""
    text = re.sub(r"(/[^\s\"',]+)+", "PATH", text)
    return re.sub(r"\d{4}-\d\d-\d\d[T ][\d:.]+", "DATE", text)


@pytest.mark.slow
def test_a_missing_peer_is_one_line_and_exit_2(wheel_env, tmp_path):
    # mrcal is not on PyPI: kbref compare needs it, and says so
    r = _run([wheel_env.parent / "kbref", "compare", OBS, "--out", tmp_path / "c"], check=False)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "mrcal" in r.stderr, r.stderr
    assert not (tmp_path / "c").exists()
    info = _run([wheel_env.parent / "kbref", "info"]).stdout
    assert "engine: c" in info and "mrcal: not found" in info and f"{len(list((ROOT / 'fixtures' / 'conformance').glob('*.json')))} files" in info


FOREIGN_KB4 = '''\
import numpy as np

SWAP = False       # the bug of variant "swapped": k2 and k3 exchanged
NO_K1 = False      # the bug of variant "k1": paper k's not divided by k1


def project(fx, fy, cx, cy, k, X):
    """OpenCV's KB4: θ_d = θ(1 + k1θ² + k2θ⁴ + k3θ⁶ + k4θ⁸), then the pinhole affine."""
    k1, k2, k3, k4 = (k[0], k[2], k[1], k[3]) if SWAP else k
    x, y, z = X[:, 0], X[:, 1], X[:, 2]
    rho = np.hypot(x, y)
    th = np.arctan2(rho, z)
    t2 = th * th
    thd = th * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
    s = np.divide(thd, rho, out=np.ones_like(rho), where=rho > 0)
    return np.column_stack([fx * s * x + cx, fy * s * y + cy])


def from_paper(p):
    """The paper's k1..k5, mu, mv, u0, v0 as KB4: fx = mu k1, d_n = k_(n+1) / k1."""
    k1 = 1.0 if NO_K1 else p["k1"]
    return p["mu"] * p["k1"], p["mv"] * p["k1"], p["u0"], p["v0"], [p[f"k{n}"] / k1 for n in (2, 3, 4, 5)]
'''

FOREIGN_TEST = '''\
import numpy as np
from kbref import oracle

import kb4mini


def kb4_file(p, X):
    return kb4mini.project(p["fx"], p["fy"], p["cx"], p["cy"], [p[f"k{n}"] for n in (1, 2, 3, 4)], X)


def paper_file(p, X):
    fx, fy, cx, cy, k = kb4mini.from_paper(p)
    return kb4mini.project(fx, fy, cx, cy, k, X)


def test_kb4_files():
    oracle.assert_conforms(kb4_file, oracle.vector_files(convention="kb4", model="p9"))


def test_paper_p9_files():
    oracle.assert_conforms(paper_file, oracle.vector_files(convention="paper", model="p9"))
'''


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["correct", "swapped", "k1"])
def test_a_foreign_project_uses_the_api_in_its_own_tests(wheel_env, tmp_path, variant):
    src = FOREIGN_KB4.replace("SWAP = False", f"SWAP = {variant == 'swapped'}").replace(
        "NO_K1 = False", f"NO_K1 = {variant == 'k1'}")
    (tmp_path / "kb4mini.py").write_text(src)
    (tmp_path / "test_kb4mini.py").write_text(FOREIGN_TEST)
    assert len(src.split("def project")[1].split("def from_paper")[0].strip().splitlines()) <= 20
    r = _run([wheel_env, "-m", "pytest", "-q", "-p", "no:cacheprovider", tmp_path], cwd=tmp_path, check=False)
    out = r.stdout
    if variant == "correct":
        assert r.returncode == 0 and "2 passed" in out, out[-3000:]
        return
    assert r.returncode == 1, out[-3000:]
    if variant == "swapped":                     # every file with k2 or k3 ≠ 0 fails, both conventions
        assert "2 failed" in out
    else:                                        # the KB4 files pass; of the paper files, exactly those whose k1 ≠ 1
        assert "1 failed, 1 passed" in out
        failing = set(re.findall(r"(\w+_p9\.json)\s+pixels\s+FAIL", out))
        k1_not_1 = {f.name for f in (ROOT / "fixtures" / "conformance").glob("*_p9.json")
                    if json.loads(f.read_text())["params"]["k1"] != 1.0}
        assert k1_not_1 and failing == k1_not_1, (failing, k1_not_1)
    # the diagnosis kbref check prints: the θ bands, failing rows with their input, and the verdict line
    assert "by θ band:" in out and "failing rows, largest first" in out and re.search(r"FAIL \(\d+ of \d+ rows", out)


EXAMPLE = ROOT / "docs" / "examples" / "test_opencv_with_kbref_oracle.py"
PAGE = ROOT / "docs" / "validate-your-implementation.md"


def _section6():
    return PAGE.read_text().split("## 6. In your own test suite")[1]


def test_the_pages_example_file_passes_and_its_quoted_failure_is_what_pytest_prints(tmp_path):
    # the page's Python block is the example file's own lines; the file passes (one strict xfail: OpenCV's
    # clip of θd at π/2); without the xfail mark the failure pytest prints contains every line the page
    # quotes (issue #25: the API's diagnosis; #30: the per-tier verdict)
    block = _section6().split("```python\n")[1].split("```")[0]
    code = EXAMPLE.read_text()
    for line in block.splitlines():
        assert line.split("#")[0].rstrip() in code, f"the page's line is not in {EXAMPLE.name}: {line!r}"
    r = _run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", EXAMPLE], cwd=tmp_path, check=False)
    assert r.returncode == 0 and "2 passed, 1 xfailed" in r.stdout, r.stdout[-2000:]
    broken = tmp_path / "test_broken.py"                  # the xfail mark removed: OpenCV's clip of θd shows
    xfail = next(ln for ln in code.splitlines() if ln.startswith("@pytest.mark.xfail"))
    broken.write_text(code.replace(xfail + "\n", ""))
    r = _run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", broken], cwd=tmp_path, check=False)
    assert r.returncode == 1
    quoted = _section6().split("```text\n")[1].split("```")[0]
    for line in quoted.splitlines():
        if line.strip() != "…":
            assert line.strip() in r.stdout, f"the page quotes {line!r}, pytest printed:\n{r.stdout[-3000:]}"


@pytest.mark.slow
def test_without_a_c_compiler_kbref_installs_and_computes_on_numpy(dists, wheel_env, tmp_path):
    # setup.py's extension is optional: with a compiler that fails, the wheel has no engine, and the
    # installed kbref says so and projects with the numpy reference, to the same pixels (1e-9 px)
    src = dists[1].parent / "src-nocc"
    import tarfile
    with tarfile.open(dists[1]) as tf:
        tf.extractall(src)
    root, = src.iterdir()
    fake = tmp_path / "bin"
    fake.mkdir()
    for name in ("gcc", "cc"):
        (fake / name).write_text("#!/bin/sh\nexit 1\n")
        (fake / name).chmod(0o755)
    import os
    env = {**os.environ, "CC": str(fake / "gcc")}
    out = tmp_path / "w"
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", out, root], capture_output=True,
                       text=True, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    wheel, = out.glob("kbref-*.whl")
    assert not any("_kb." in n for n in zipfile.ZipFile(wheel).namelist())
    target = tmp_path / "site"
    _run([wheel_env, "-m", "pip", "install", "-q", "--no-deps", "--target", target, wheel])
    env2 = {**os.environ, "PYTHONPATH": str(target)}
    info = subprocess.run([wheel_env, "-m", "kbref", "info"], capture_output=True, text=True, env=env2, cwd=tmp_path)
    assert info.returncode == 0 and "engine: numpy (compiled engine not built" in info.stdout, info.stdout + info.stderr
    got = subprocess.run([wheel_env, "-m", "kbref", "project", MODEL, ROOT / "tests" / "bad_inputs" / "points_ok.csv"],
                         capture_output=True, text=True, env=env2, cwd=tmp_path)
    want = _run([sys.executable, "-m", "kbref", "project", MODEL, ROOT / "tests" / "bad_inputs" / "points_ok.csv"])
    assert got.returncode == 0
    _same_numbers(got.stdout, want.stdout, "project on the numpy reference")
