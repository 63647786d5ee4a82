"""The compiled engine (reference/engine/kb.c) under the oracle: every conformance file graded by
`kbref check` (EXACT), the two engines held to 1e-12 px and 1e-14 rad of each other on every
file, its Jacobians against the reference's, and the same refusals. Its Jacobians against central
differences of its own projection (mathematics), and the property tests, are the reference's own
tests run on both engines (the ``project`` fixture of tests/conftest.py: test_jacobians.py,
test_properties.py). The expected values are the conformance files (written by
the numpy reference and checked against Octave and OpenCV) and the mathematics of derivatives.
Step 4's predictions (Eqs. 17-19, ``kb_predict``) are held to the reference's on points and on
circles, and a calibration on either engine reaches the same minimum."""
import json

import numpy as np
import pytest

from kbref import backward, check, compute, engine, forward, radial, vectors
from kbref.errors import DomainError, InputError, NonMonotonicError
from tests.conftest import CONFORMANCE

pytestmark = pytest.mark.skipif(not engine.available(), reason="make setup builds build/libkbref_engine.so")
CASES = [n for n, *_ in vectors.all_cases()]


def _write(path, cols, rows):
    path.write_text(",".join(cols) + "\n" + "".join(f"{a!r},{b!r}\n" for a, b in np.asarray(rows).tolist()))
    return path


@pytest.mark.parametrize("name", CASES)
def test_every_conformance_file_is_exact_through_the_checker(name, tmp_path):
    f = CONFORMANCE / f"{name}.json"
    case = json.loads(f.read_text())
    p, tm = vectors.case_params(case), case["theta_max"]
    uv = engine.project(np.array(case["points"]), p)
    r = check.check_file(f, _write(tmp_path / "p.csv", ("u", "v"), uv), "pixels")
    assert r.verdict == "exact" and r.max_error_px <= 1e-12, (r.verdict, r.max_error_px)
    for what, exact in (("backward_taylor", False), ("backward_exact", True)):
        th, ph = engine.backproject(np.array(case["query_pixels"]), p, tm, exact=exact)
        r = check.check_file(f, _write(tmp_path / "b.csv", ("theta", "phi"), np.stack([th, ph], -1)), what)
        assert r.verdict == "exact" and r.max_error_px <= 1e-12 and r.max_ray_angle_rad <= 1e-14, (what, r.max_error_px)


@pytest.mark.parametrize("name", CASES)
def test_the_two_engines_agree_and_so_do_their_jacobians(name):
    case = json.loads((CONFORMANCE / f"{name}.json").read_text())
    p, tm = vectors.case_params(case), case["theta_max"]
    X = np.array(case["points"])
    (m1, dX1, dp1), (m2, dX2, dp2) = (compute.project(X, p, jacobians=True, engine=e) for e in ("c", "numpy"))
    assert np.abs(m1 - m2).max() <= 1e-12
    for a, b in ((dX1, dX2), (dp1, dp2)):
        # relative to each point's largest entry: at a range of 1e-6 (round-2 edge rows) ∂m/∂X is ~1e8,
        # and its small cross terms carry that scale's rounding
        scale = np.maximum(1.0, np.nanmax(np.abs(b), axis=(-2, -1), keepdims=True))
        assert np.nanmax(np.abs(a - b) / scale) <= 1e-12
    q = np.array(case["query_pixels"])
    for exact in (False, True):
        (t1, f1), (t2, f2) = (compute.backproject(q, p, tm, exact, engine=e) for e in ("c", "numpy"))
        assert np.abs(t1 - t2).max() <= 1e-14 and np.abs(np.angle(np.exp(1j * (f1 - f2)))[t2 > 1e-6]).max() <= 1e-14


@pytest.mark.parametrize("fixture, circles, model", [("opencv-jy-left", False, "p23"),
                                                      ("heikkila-cosmicar", True, "p23")])
def test_the_two_engines_predict_step_4_alike(fixture, circles, model):
    # Eqs. (17)-(19) with their Jacobian blocks (the centroid correction for Heikkila's circles),
    # at a p23 camera with asymmetric terms: kb_predict against prediction.predict's numpy code
    from kbref.compare.common.experiments import load_fixture
    from kbref import calibration, models, params as P, prediction
    obs = load_fixture(fixture)
    p6, _, poses = calibration.initial_parameters(obs)             # Steps 1-3: the data's own poses
    v = p6.vector.copy()
    v[P.K] = [1.0, -0.05, 0.004, -2e-4, 1e-5]
    v[P.L], v[P.I], v[P.M], v[P.J] = [1e-3, -2e-4, 3e-5], [0.3, -0.2, 0.1, 0.05], [-1e-3, 1e-4, 2e-5], [0.2, 0.1, -0.3, 0.05]
    prob = prediction.problem_from(obs, circles)
    a = compute.predict(models.get(model), v, poses, prob, True, engine="c")
    b = compute.predict(models.get(model), v, poses, prob, True, engine="numpy")
    for (m1, dp1, dx1), (m2, dp2, dx2) in zip(a, b):
        assert np.abs(m1 - m2).max() <= 1e-11
        for x, y in ((dp1, dp2), (dx1, dx2)):
            assert np.abs(x - y).max() <= 1e-12 * np.abs(y).max()


def test_the_same_refusals():
    p, tm = vectors.lens_params("fisheye190", "p23")
    with pytest.raises(DomainError, match="camera centre"):
        engine.project(np.zeros((1, 3)), p)
    many = np.tile([[0.1, 0.2, 1.0]], (3000, 1))
    many[2500] = 0.0                                   # past TABLE_MIN_POINTS: the blocked loop refuses it too
    with pytest.raises(DomainError, match="camera centre"):
        engine.project(many, p)
    with pytest.raises(DomainError, match="beyond the model's"):
        engine.project(np.array([[0.0, 1.0, -1.0]]), p, theta_max=np.radians(95))
    with pytest.raises(DomainError):
        engine.backproject(np.array([[5000.0, 5000.0]]), p, tm)
    with pytest.raises(NonMonotonicError):
        engine.backproject(np.array([[500.0, 400.0]]), p, np.pi)


def test_which_engine(monkeypatch):
    # the precedence compute's docstring states: argument, then use()/using(), then KBREF_ENGINE, then built
    monkeypatch.delenv("KBREF_ENGINE", raising=False)
    assert compute.selected() == "c" and compute.selected(None) == "c"        # built: the default
    monkeypatch.setenv("KBREF_ENGINE", "numpy")
    assert compute.selected() == "numpy" and compute.selected("c") == "c"     # an argument wins
    with compute.using("c"):
        assert compute.selected() == "c" and compute.selected("numpy") == "numpy"   # the setting beats the variable
    assert compute.selected() == "numpy"                                      # and ends with its block
    monkeypatch.setenv("KBREF_ENGINE", "fortran")
    with pytest.raises(InputError, match="KBREF_ENGINE"):
        compute.selected()
    with pytest.raises(InputError, match="engine"):
        compute.selected("gpu")
    with pytest.raises(InputError, match="engine"):
        compute.use("gpu")


def test_a_calibration_through_the_reference_reaches_the_engines_minimum(monkeypatch):
    # the same Steps 1-4 with every projection and Jacobian computed by numpy, then by kb.c
    from kbref.compare.common.experiments import load_fixture
    from kbref import calibration
    obs = load_fixture("opencv-jy-left")
    with compute.using("numpy"):
        a = calibration.calibrate(obs, "p9")
    with compute.using("c"):
        b = calibration.calibrate(obs, "p9")
    assert abs(a.rms_px - b.rms_px) < 1e-9 and a.converged and b.converged
    assert max(abs(a.params[k] - b.params[k]) / max(1.0, abs(a.params[k])) for k in a.params) < 1e-6


@pytest.mark.parametrize("lens", vectors.LENSES)
def test_many_points_take_the_tables_and_still_agree(lens):
    # from 1024 points on, kb.c starts θ(r) from an interpolated table and takes its own atan2
    # (kb.c: TABLE_MIN_POINTS): 20,000 rays over the whole field, and the pixels they project to,
    # held to the reference as the conformance files are (1e-12 px, 1e-14 rad)
    rng = np.random.default_rng(19)
    for model in ("p9", "p23"):
        p, tm = vectors.lens_params(lens, model)
        th = np.concatenate([rng.uniform(0, tm, 19_990), [0.0, 1e-12, 1e-8, tm, tm * (1 - 1e-12)] * 2])
        ph = np.concatenate([rng.uniform(-np.pi, np.pi, 19_990), [0.0, np.pi, -np.pi / 2, np.pi / 2, 3.0] * 2])
        X = backward.ray(th, ph)
        m1, m2 = (compute.project(X, p, engine=e) for e in ("c", "numpy"))
        assert np.abs(m1 - m2).max() <= 1e-12
        for exact in (False, True):
            out = {}
            for e in ("c", "numpy"):
                try:
                    out[e] = compute.backproject(m2, p, tm, exact, engine=e)
                except DomainError as err:        # a rim pixel Eq. (16) takes outside r's range
                    out[e] = str(err)
            if isinstance(out["numpy"], str):
                assert out["c"] == out["numpy"]           # both refuse, with the same words
                continue
            (t1, f1), (t2, f2) = out["c"], out["numpy"]
            assert np.abs(t1 - t2).max() <= 1e-14
            assert np.abs(np.angle(np.exp(1j * (f1 - f2)))[t2 > 1e-6]).max() <= 1e-14
    r = np.linspace(0, float(radial.r_of_theta(tm, p.k)), 5000)
    assert np.abs(engine.theta_of_r(r, p.k, tm) - radial.theta_of_r(r, p.k, tm)).max() <= 1e-14


@pytest.mark.parametrize("fixture, circles", [("opencv-jy-left", False), ("heikkila-cosmicar", True)])
def test_the_engines_normal_equations_are_the_references(fixture, circles):
    # kb_normal's blocks against solver.normal_equations from the numpy reference's Jacobian rows
    # (the same sums: mathematics), p23 with asymmetric terms over the free parameters of its gauge
    from kbref.compare.common.experiments import load_fixture
    from kbref import calibration, models, params as P, prediction, solver
    obs = load_fixture(fixture)
    p6, _, poses = calibration.initial_parameters(obs)
    v = p6.vector.copy()
    v[P.L], v[P.I], v[P.M], v[P.J] = [1e-3, -2e-4, 3e-5], [0.3, -0.2, 0.1, 0.05], [-1e-3, 1e-4, 2e-5], [0.2, 0.1, -0.3, 0.05]
    spec = models.get("p23")
    free = np.flatnonzero(spec.free(("k1",)))
    prob = prediction.problem_from(obs, circles)
    Xt, first, K, D = prediction.engine_inputs(prob)
    r, *blocks = engine.normal(v, poses, Xt, first, np.concatenate(prob.m), free, K, D)
    with compute.using("numpy"):
        rn, A, B = prediction.stacked_blocks(spec, v, poses, prob, free)        # rn = m − m̂ (numpy)
    ref = solver.normal_equations(A, B, -rn, prob.row_offsets)
    assert np.abs(r.ravel() + rn).max() <= 1e-11
    for got, want in zip(blocks, ref):
        assert np.abs(got - want).max() <= 1e-12 * np.abs(want).max()


def test_many_views_are_split_in_fixed_groups_the_same_bits_on_any_number_of_threads(monkeypatch):
    # issue #28: a call over ≥ PARALLEL_MIN points is cut into VIEW_GROUPS groups of whole views
    # whatever threads() says: kb_normal's sums then add the same partial sums in the same order
    # (1 thread and 2 give identical bits), and equal the reference's normal equations (mathematics)
    from kbref import calibration, models, prediction, solver, vectors
    from kbref.observations import Nominal
    from kbref.synthetic import synthetic_observations
    p, tm = vectors.lens_params("fisheye180", "p9")
    obs = synthetic_observations(lambda X: compute.project(X, p), tm * 0.9, (1280, 960),
                                 Nominal("equidistance", float(p.mu * p.k[0]), 90.0), n_views=120, seed=3)
    prob = prediction.problem_from(obs, False)
    monkeypatch.setattr(engine, "PARALLEL_MIN", 10_000)             # 16,776 points: a large call here
    assert prob.row_offsets[-1] // 2 >= engine.PARALLEL_MIN
    poses = calibration.initial_parameters(obs)[2]
    spec = models.get("p9")
    free = np.flatnonzero(spec.free(("k1",)))
    Xt, first, K, D = prediction.engine_inputs(prob)
    real = engine._split_views
    out = {}
    for k in (1, 2):
        engine.set_threads(k)
        try:
            out[k] = engine.normal(p.vector, poses, Xt, first, np.concatenate(prob.m), free, K, D)
            out[k, "m"] = engine.predict(p.vector, poses, Xt, first, K, D)
        finally:
            engine.set_threads(None)
    for a, b in zip(out[1], out[2]):
        assert np.array_equal(a, b)
    assert np.array_equal(out[1, "m"], out[2, "m"])
    _, groups = real(first, lambda a, b, f: (0, -1))
    assert len(groups) == engine.VIEW_GROUPS
    with compute.using("numpy"):
        rn, A, B = prediction.stacked_blocks(spec, p.vector, poses, prob, free)
    ref = solver.normal_equations(A, B, -rn, prob.row_offsets)
    for got, want in zip(out[1][1:], ref):
        assert np.abs(got - want).max() <= 1e-11 * np.abs(want).max()
