"""What the data determine (issue #26): the near-gauges of p23 derived and checked, the covariance's
correlations inside [−1, 1], the result naming what the data leave undetermined, and the
backward-model error of Eq. (16) inside the control points' hull and over the field."""
import json

import numpy as np
import pytest

from kbref import backward, compute, geometry, observations, params as P
from kbref.result import CORR_LIMIT, Calibration, undetermined
from tests.conftest import ROOT

OBS = ROOT / "fixtures" / "observations"


def _camera(seed=0, size=0.01, **over):
    """A p23 fisheye with generic asymmetric terms (every family non-zero, of the given size)."""
    rng = np.random.default_rng(seed)
    d = {"k1": 1.0, "k2": -0.03, "k3": 0.004, "k4": -0.0005, "k5": 0.00002, "mu": 350.0, "mv": 352.0,
         "u0": 640.0, "v0": 400.0, "l1": 1.0, "l2": -0.2, "l3": 0.05, "m1": 1.0, "m2": 0.1, "m3": -0.02}
    d.update({f"i{n}": float(x) for n, x in zip(range(1, 5), rng.normal(0, size, 4))})
    d.update({f"j{n}": float(x) for n, x in zip(range(1, 5), rng.normal(0, size, 4))})
    d.update(over)
    return P.Params.from_dict(d, "p23")


def _directions(theta_max, n=400, seed=1):
    rng = np.random.default_rng(seed)
    th, ph = rng.uniform(0, theta_max, n), rng.uniform(-np.pi, np.pi, n)
    return np.column_stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])


def _moved(p, d, eps, X):
    return float(np.max(np.hypot(*(compute.project(X, P.Params(p.vector + eps * d)) - compute.project(X, p)).T)))


def aspect_direction(p) -> np.ndarray:
    """The first-order aspect near-gauge (mathematics, docs/errata.md E7): mu → mu(1 + ε), mv → mv(1 − ε)
    moves x_d by ε(x_d, −y_d), whose radial part is ε r cos 2φ and tangential part −ε r sin 2φ; Eqs. (8)–(9)
    make −ε k1 θ cos 2φ and +ε k1 θ sin 2φ to first order in θ with δi3 = −ε k1/l1, δj4 = +ε k1/m1."""
    v = p.vector
    d = np.zeros(P.N_PARAMS)
    d[P.INDEX["mu"]], d[P.INDEX["mv"]] = v[P.INDEX["mu"]], -v[P.INDEX["mv"]]
    d[P.INDEX["i3"]] = -v[P.INDEX["k1"]] / v[P.INDEX["l1"]]
    d[P.INDEX["j4"]] = v[P.INDEX["k1"]] / v[P.INDEX["m1"]]
    return d


def test_the_aspect_direction_leaves_the_pixels_unchanged_to_first_order_in_theta():
    # along the constructed direction the pixels move by what first order leaves out: the θ³ terms,
    # relatively |l2/l1 − k2/k1| θ² (here 0.17 θ²), and the aspect change of the other asymmetric terms
    # (relatively their size, 1e-4 here); along mu, mv alone they move by O(ε θ)
    p = _camera(size=1e-4)
    d = aspect_direction(p)
    alone = d.copy()
    alone[[P.INDEX["i3"], P.INDEX["j4"]]] = 0
    third = abs(p.vector[P.INDEX["l2"]] - p.vector[P.INDEX["k2"]])
    ratios = []
    for tmax in np.radians([5.0, 20.0, 60.0]):
        X = _directions(tmax)
        ratio = _moved(p, d, 1e-4, X) / _moved(p, alone, 1e-4, X)
        assert ratio <= 2 * third * tmax ** 2 + 1e-3, (np.degrees(tmax), ratio)
        ratios.append(ratio)
    assert ratios[0] < 0.01 and ratios[0] < ratios[1] < ratios[2], ratios


def test_with_l_and_m_equal_to_r_the_aspect_gauge_is_exact():
    # x_d = (r cos φ (1 + i3), r sin φ (1 − i3)) when l(θ) = m(θ) = r(θ), j4 = −i3 and the other Fourier
    # terms are 0 (mathematics: cos 2φ cos φ + sin 2φ sin φ = cos φ): only mu(1 + i3) and mv(1 − i3) are
    # determined, to rounding, however large i3 (JY right's p23 fit: l/r and m/r within 1.1 % of 1)
    k = dict(k1=1.0, k2=-0.03, k3=0.004)
    zero = {f"{a}{n}": 0.0 for a in "ij" for n in range(1, 5)}
    base = dict(k4=0.0, k5=0.0, l1=1.0, l2=-0.03, l3=0.004, m1=1.0, m2=-0.03, m3=0.004, **k, **zero)
    X = _directions(np.radians(95))
    ref = compute.project(X, P.Params.from_dict({**base, "mu": 400.0, "mv": 400.0, "u0": 600.0, "v0": 400.0}, "p23"))
    for i3 in (0.1, 0.41, -0.3):
        q = P.Params.from_dict({**base, "mu": 400.0 / (1 + i3), "mv": 400.0 / (1 - i3), "u0": 600.0, "v0": 400.0,
                                "i3": i3, "j4": -i3}, "p23")
        assert np.abs(compute.project(X, q) - ref).max() < 1e-9


def _fit(fixture, model):
    from kbref import calibration
    return calibration.calibrate(observations.load(OBS / f"{fixture}.json"), model)


@pytest.mark.slow
@pytest.mark.parametrize("fixture", sorted(p.stem for p in OBS.glob("*.json")))
@pytest.mark.parametrize("model", ["p6", "p9", "p23"])
def test_every_correlation_is_a_correlation(fixture, model):
    # mathematics: a correlation lies in [−1, 1], the matrix is symmetric with a unit diagonal
    # (before #26 Pulnix's p9 had corr(k4, k5) = 1.003, from numpy's pinv of the unscaled normal matrix)
    cal = _fit(fixture, model)
    M = np.array(cal.param_correlation["matrix"], float)
    assert M.shape == (len(cal.param_correlation["names"]),) * 2
    assert np.all(np.abs(M) <= 1.0) and np.allclose(np.diag(M), 1.0) and np.array_equal(M, M.T), fixture


@pytest.mark.slow
def test_the_result_names_the_aspect_near_gauge_and_the_moved_principal_point():
    # the measurements: untied (Step 4 as printed, all views), JY right's p23 slides into the
    # aspect near-gauge (mu/mv = 0.42, corr(i3, j4) = −1.0) and the result names it; the staged fit,
    # tied, names no aspect parameter; Pulnix's p23 moves the principal point from p9's (≥ 4 σ)
    from kbref import calibration
    obs = observations.load(OBS / "opencv-jy-right.json")
    paper = calibration.calibrate(obs, "p23", step4="paper")
    named = {n for f in paper.undetermined for n in f["parameters"]}
    assert paper.params["mu"] / paper.params["mv"] < 0.9 and {"mu", "mv", "i3", "j4"} <= named, paper.undetermined
    assert any("do not determine" in w and "i3" in w for w in paper.warnings)
    staged = calibration.calibrate(obs, "p23")
    assert not {"mu", "mv"} & {n for f in staged.undetermined for n in f["parameters"]}, staged.undetermined
    assert abs(staged.params["mu"] / staged.params["mv"] - 1) < 0.01
    pul = _fit("heikkila-pulnix", "p23")
    moved = [f for f in pul.undetermined if "moved" in f["why"]]
    assert {n for f in moved for n in f["parameters"]} == {"u0", "v0"}, pul.undetermined
    assert any("u0" in w and "v0" in w and "do not determine" in w for w in pul.warnings)
    jl = _fit("opencv-jy-left", "p9")                  # a well-determined fit: nothing named
    assert jl.undetermined == [] and Calibration.from_json(jl.to_json()).undetermined == []


def test_undetermined_reads_the_covariance_it_is_given():
    # the three rules on hand-made inputs (the thresholds are result.CORR_LIMIT, AFFINE_SIGMA_REL, STAGE_MOVE_SIGMA)
    from kbref import models
    spec = models.get("p23")
    v = _camera().vector
    corr = {"names": ["mu", "mv", "i3"], "matrix": [[1, -0.2, 0.1], [-0.2, 1, CORR_LIMIT], [0.1, CORR_LIMIT, 1]]}
    std = {n: 0.0 for n in spec.names}
    std.update(mu=0.5, mv=5.0, u0=0.3, v0=0.3)              # σ(mv) = 1.4 % of mv: undetermined
    prev = v.copy()
    prev[P.INDEX["u0"]] -= 0.2                              # 0.7 σ: not a move
    prev[P.INDEX["v0"]] -= 2.0                              # 6.7 σ: a move
    found = undetermined(spec, v, std, corr, prev)
    assert [f["parameters"] for f in found] == [["mv", "i3"], ["mv"], ["v0"]], found


def test_backward_error_inside_the_hull_and_over_the_field():
    # with the whole image as the hull both summaries are the same pixels; with a square as the hull,
    # exactly the tested pixels inside it (counted here independently) and an error no larger
    p = _camera(i3=0.02, j4=0.015)
    size = (1280, 800)
    corners = np.array([[-1.0, -1.0], [size[0], -1.0], [size[0], size[1]], [-1.0, size[1]]])
    e = backward.backward_model_error(p, np.radians(85), size, step=8, hull_points=corners)
    assert e["hull"] == {k: e[k] for k in ("max_px", "rms_px", "n_pixels", "argmax")}
    square = np.array([[500.5, 300.5], [780.5, 300.5], [780.5, 500.5], [500.5, 500.5]])
    e = backward.backward_model_error(p, np.radians(85), size, step=8, hull_points=square)
    u, v = np.meshgrid(np.arange(size[0]), np.arange(size[1]))
    on_grid = ((u % 8 == 0) | (u == size[0] - 1)) & ((v % 8 == 0) | (v == size[1] - 1))
    inside = on_grid & (u > 500.5) & (u < 780.5) & (v > 300.5) & (v < 500.5)
    assert e["hull"]["n_pixels"] == int(inside.sum()) and e["hull"]["max_px"] <= e["max_px"]


@pytest.mark.slow
def test_kbref_calibrate_reports_the_backward_error_for_p23(tmp_path):
    import subprocess
    import sys
    out = tmp_path / "r.json"
    r = subprocess.run([sys.executable, "-m", "kbref", "calibrate", OBS / "heikkila-cosmicar.json", "--model", "p23",
                        "--out", out], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "Eq. (16) backward-model error: max" in r.stderr and "inside the control points' hull" in r.stderr
    b = json.loads(out.read_text())["backward_error_px"]
    assert b["hull"]["n_pixels"] < b["field"]["n_pixels"] and b["hull"]["max_px"] <= b["field"]["max_px"]


def test_the_aspect_components_gradient_is_its_derivative():
    # the analytic ∂ε/∂v of AspectComponent against central differences
    from kbref import models
    comp = models.aspect_component(np.radians(80))
    v = _camera(i3=0.01, j4=-0.02).vector
    g = comp.gradient(v)
    for i in list(range(15)) + [P.INDEX["i3"], P.INDEX["j4"]]:
        e = np.zeros(P.N_PARAMS)
        e[i] = 1e-6 * max(1.0, abs(v[i]))
        num = (comp.amplitude(v + e) - comp.amplitude(v - e)) / (2 * e[i])
        assert abs(num - g[i]) <= 1e-7 * max(1.0, abs(g[i])), (P.NAMES[i], num, g[i])


def test_the_aspect_component_is_the_aspect_change_and_ignores_the_gauges():
    # mathematics: with l = m = r and j4 = −i3 the terms make exactly the aspect change i3 (ε = i3); the
    # gauges (s·l, i/s), (s·m, j/s), (s·k, s·i, s·j, mu/s, mv/s) leave ε unchanged; the weights are the integrals stated
    from kbref import models
    tm = np.radians(100)
    comp = models.aspect_component(tm)
    k = np.array([1.0, -0.03, 0.004, 0.0, 0.0])
    v = _camera().vector.copy()
    v[P.K], v[P.L], v[P.M] = k, k[:3], k[:3]
    v[P.I], v[P.J] = [0, 0, 0.37, 0], [0, 0, 0, -0.37]
    assert abs(comp.amplitude(v) - 0.37) < 1e-12
    w = _camera(i3=0.01, j4=0.004).vector.copy()
    e = comp.amplitude(w)
    for sl, four, s in ((P.L, P.I, 2.5), (P.M, P.J, -0.7)):
        u = w.copy()
        u[sl] *= s
        u[four] /= s
        assert abs(comp.amplitude(u) - e) <= 1e-13, (sl, s)
    u = w.copy()                       # x_d scaled by s (r and the asymmetric terms), mu, mv by 1/s
    u[P.K] *= 1.3
    u[P.I] *= 1.3
    u[P.J] *= 1.3
    assert abs(comp.amplitude(u) - e) <= 1e-13
    th = np.linspace(0, tm, 200001)
    b5, b3 = th[:, None] ** np.array([1, 3, 5, 7, 9]), th[:, None] ** np.array([1, 3, 5])
    assert np.allclose(comp.G, 0.5 * np.trapz(b5[:, :, None] * b3[:, None, :], th, axis=0), rtol=1e-8)
    assert np.allclose(comp.Gr, np.trapz(b5[:, :, None] * b5[:, None, :], th, axis=0), rtol=1e-8)


@pytest.mark.slow
def test_jy_right_p23_stays_off_the_valley():
    # issue #26's must-show on the comparison's split (kbref.compare.common.experiments.split_views): the
    # staged p23's aspect component within 3 σ_ε of zero, mu/mv within 1 % of p9's, Eq. (16) exact to
    # 1e-3 px inside the hull, training RMS no worse than Step 4 as printed (which has no prior)
    from kbref import calibration, models
    from kbref.compare.common.experiments import load_fixture, split_views
    from kbref.uncertainty import result_prior
    train, _ = split_views(load_fixture("opencv-jy-right"), None)
    p9, p23 = calibration.calibrate(train, "p9"), calibration.calibrate(train, "p23")
    paper = calibration.calibrate(train, "p23", step4="paper")
    prior = result_prior(p23)
    assert prior is not None and paper.priors == []
    assert abs(prior.component.amplitude(p23.vector)) <= 3 * models.ASPECT_SIGMA
    ratio = lambda c: c.params["mu"] / c.params["mv"]             # noqa: E731
    assert abs(ratio(p23) / ratio(p9) - 1) < 0.01, (ratio(p23), ratio(p9))
    assert p23.backward_error_px["hull"]["max_px"] <= 1e-3
    assert p23.rms_px <= paper.rms_px and p23.rms_px <= p9.rms_px


@pytest.mark.slow
def test_p23_worse_held_out_than_its_p9_stage_is_warned(tmp_path):
    # JY left on the tutorial's split: p23's held-out RMS against its own p9 stage's, which must equal a
    # separate `kbref calibrate --model p9` run's (the same stages p6 → p9: an independent run of them)
    import subprocess
    import sys
    held = "image_3,image_9,image_15,image_21,image_27,image_33"
    out = {}
    for m in ("p9", "p23"):
        f = tmp_path / f"{m}.json"
        r = subprocess.run([sys.executable, "-m", "kbref", "calibrate", OBS / "opencv-jy-left.json", "--model", m,
                            "--held-out-views", held, "--out", f], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        out[m] = (json.loads(f.read_text()), r.stderr)
    p9, (p23, err) = out["p9"][0], out["p23"]
    prev = p23["previous_stage"]
    assert prev["model"] == "p9" and abs(prev["heldout_rms_px"] - p9["heldout_rms_px"]) < 1e-9
    worse = p23["heldout_rms_px"] - p9["heldout_rms_px"]
    warned = any("predicts the 6 held-out view(s) worse than its own p9 stage" in w for w in p23["warnings"])
    assert warned == (worse > 0.005) and ("worse than its own p9 stage" in err) == warned, (worse, p23["warnings"])


def test_pixels_where_eq16_is_undefined_are_left_out_and_counted():
    # Eq. (16) evaluates S at F⁻¹(x_d): a pixel whose distorted point x_d = A⁻¹(m) lies beyond r(θmax) is
    # left out (counted in n_boundary, here against an independent count of the same pixels)
    from kbref import radial
    p = _camera(i3=0.03, j4=0.02)
    tm, size = np.radians(70), (1280, 800)
    e = backward.backward_model_error(p, tm, size, step=4)
    m = backward.pixel_grid(size)
    m = m[((m[:, 0] % 4 == 0) | (m[:, 0] == size[0] - 1)) & ((m[:, 1] % 4 == 0) | (m[:, 1] == size[1] - 1))]
    edge = radial.r_of_theta(tm, p.k) * (1 - backward.FIELD_EDGE_REL)
    x = backward.undistort(m, p, tm, False)
    xd = np.column_stack([(m[:, 0] - p.u0) / p.mu, (m[:, 1] - p.v0) / p.mv])
    undist_in, dist_in = np.hypot(*x.T) <= edge, np.hypot(*xd.T) <= edge
    assert e["n_boundary"] == int(np.sum(undist_in & ~dist_in)) > 0
    assert e["n_pixels"] == int(np.sum(undist_in & dist_in))
