"""Shared test helpers. Expected values in tests come from an independent source named next
to them: the paper, a peer run in the same session, a golden file, or mathematics."""
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
GOLDEN = ROOT / "fixtures" / "golden" / "kannala_toolbox"
CONFORMANCE = ROOT / "fixtures" / "conformance"


def load_golden(name: str):
    """A golden table (np.loadtxt) from fixtures/golden; fails, never skips, if missing."""
    path = GOLDEN / name
    assert path.exists(), f"golden file missing: {path} (copied from the toolbox run; see its README)"
    return np.loadtxt(path, comments="#", ndmin=2)


def jy_left_halves_as_mrcal(folder: Path) -> list[Path]:
    """kbref p9 on JY left's odd and on its even views, each exported as an mrcal splined model
    (``kbref export --to mrcal``) into folder: two calibrations of one camera, for comparing kbref
    diff with mrcal.projection_diff (tests/test_diff.py, docs/model-error.md's medians)."""
    import json
    import subprocess
    import sys
    from kbref import calibration, diff, observations
    obs = observations.load(ROOT / "fixtures" / "observations" / "opencv-jy-left.json")
    files = []
    for k, ids in enumerate(diff.splits([v.id for v in obs.views], "odd-even")[0][1:]):
        res = folder / f"half{k}.json"
        res.write_text(json.dumps(calibration.calibrate(obs.subset(ids), "p9").to_json()))
        out = folder / f"half{k}.cameramodel"
        r = subprocess.run([sys.executable, "-m", "kbref", "export", res, "--to", "mrcal", "--image-size",
                            *map(str, obs.image_size), out], capture_output=True, text=True, cwd=ROOT)
        assert r.returncode == 0, r.stderr
        files.append(out)
    return files


def lens_cases():
    from kbref import vectors
    return [(lens, model) for lens in vectors.LENSES for model in vectors.MODEL_NAMES]


@pytest.fixture(params=lens_cases(), ids=lambda c: f"{c[0]}-{c[1]}")
def lens(request):
    """(Params, θmax) for every conformance lens × {p6, p9, p23}."""
    from kbref import vectors
    return vectors.lens_params(*request.param)


#: The two implementations of the model (issue #19): the numpy reference and the compiled engine,
#: when built. kbref uses the compiled one whenever it is built (``kbref.compute.selected``), so
#: most tests run on it; the oracle's Jacobian and property tests (the ``project`` fixture) and
#: every test of the reference's own modules (BOTH_ENGINES, through ``kb_engine``) run on both.
ENGINES = ("numpy", "c")
BOTH_ENGINES = ("test_forward", "test_backward", "test_radial", "test_centroid", "test_golden_model")


def _engine_or_skip(name):
    from kbref import engine
    if name == "c" and not engine.available():
        pytest.skip("make setup builds build/libkbref_engine.so")
    return name


@pytest.fixture(scope="session", params=ENGINES)
def project(request):
    """``forward.project`` on one engine or the other (the compiled one skips when ``make setup``
    has not built it)."""
    import functools
    from kbref import compute
    return functools.partial(compute.project, engine=_engine_or_skip(request.param))


def pytest_generate_tests(metafunc):
    # once per engine only where the engine can make a difference: a test that computes through
    # kbref.compute (the one place the engine is chosen) or the ``project`` fixture; the reference's
    # own functions (forward, backward, radial, …) are numpy whatever the engine (issue #33: no twin
    # test that runs the same code)
    import inspect
    if metafunc.module.__name__.rsplit(".", 1)[-1] in BOTH_ENGINES and "project" not in metafunc.fixturenames:
        if "compute." in inspect.getsource(metafunc.function):
            metafunc.parametrize("kb_engine", ENGINES, indirect=True)


@pytest.fixture(autouse=True)
def kb_engine(request):
    """The engine of the modules in BOTH_ENGINES (each of their tests runs once per engine, through
    ``compute.using``); None elsewhere (the default engine)."""
    from kbref import compute
    name = getattr(request, "param", None)
    if name is None:
        yield None
        return
    with compute.using(_engine_or_skip(name)):
        yield name
