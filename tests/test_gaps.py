"""Behaviours the suite did not hold (issue #33: eight realistic bugs that survived it, or were caught
only by the docs pages' transcripts). Each test names the behaviour and its independent source;
``make mutants`` (tests/suite_mutants.py) applies each bug and checks that these tests fail."""
import json

import numpy as np
import pytest

from kbref import backward, check, compute, engine, fits, io, params as P, radial
from tests.conftest import ROOT

CONF = ROOT / "fixtures" / "conformance"


def test_the_field_edge_is_inside_by_its_margin_not_outside():
    # backward.inside_field: ideal radius ≤ r(θmax)·(1 − FIELD_EDGE_REL) (its docstring): a point half a
    # margin inside r(θmax) is already out, one two margins inside is in
    k = np.array([1.0, -0.05, 0.002, 0.0, 0.0])
    tm = np.radians(80)
    rmax = radial.r_of_theta(tm, k)
    e = backward.FIELD_EDGE_REL
    x = np.array([[rmax * (1 - 0.5 * e), 0.0], [rmax * (1 - 2 * e), 0.0], [0.0, rmax * (1 + e)]])
    assert backward.inside_field(x, k, tm).tolist() == [False, True, False]


@pytest.mark.skipif(not engine.available(), reason="make setup builds the engine")
@pytest.mark.parametrize("family", ["radial (l, i) only", "tangential (m, j) only", "decentring only",
                                    "cos 2φ / sin 2φ only"])
def test_the_engine_keeps_every_asymmetric_family_on_its_own(family):
    # the compiled engine against the numpy reference (tests/test_engine.py's standard, 1e-9 px) on p23
    # cameras with whole families of Eqs. (8)–(9) at zero: kb.c must see the remaining terms
    d = {"k1": 1.0, "k2": -0.03, "k3": 0.004, "k4": 0.0, "k5": 0.0, "mu": 350.0, "mv": 351.0, "u0": 640.0,
         "v0": 400.0, "l1": 1.0, "l2": 0.1, "l3": -0.02, "m1": 1.0, "m2": -0.1, "m3": 0.01}
    i, j = [0.02, -0.01, 0.015, 0.005], [0.01, 0.02, -0.005, 0.01]
    if family == "radial (l, i) only":
        j = [0.0] * 4
    elif family == "tangential (m, j) only":
        i = [0.0] * 4
        d.update(l1=0.0, l2=0.0, l3=0.0)
    elif family == "decentring only":
        i, j = i[:2] + [0.0, 0.0], j[:2] + [0.0, 0.0]
    else:
        i, j = [0.0, 0.0] + i[2:], [0.0, 0.0] + j[2:]
    d.update({f"i{n + 1}": x for n, x in enumerate(i)}, **{f"j{n + 1}": x for n, x in enumerate(j)})
    p = P.Params.from_dict(d, "p23")
    rng = np.random.default_rng(4)
    th, ph = rng.uniform(0.01, np.radians(85), 2000), rng.uniform(-np.pi, np.pi, 2000)
    X = np.column_stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
    c, ref = compute.project(X, p, engine="c"), compute.project(X, p, engine="numpy")
    assert np.abs(c - compute.project(X, p.restricted("p9"), engine="numpy")).max() > 1e-3   # the terms matter
    assert np.abs(c - ref).max() <= 1e-9


@pytest.mark.parametrize("engine", ["numpy", "c"])
def test_each_chunk_has_its_own_unsupported_mask(tmp_path, engine):
    # io.iter_csv streams in chunks: a row is unsupported iff one of its cells is the word (its docstring),
    # whatever chunk it lands in, and whichever reader (Python, or csvio.c for the plain rows) reads it
    from kbref import compute
    if engine == "c" and compute.csv_rows() is None:
        pytest.skip("the compiled engine is not built")
    f = tmp_path / "out.csv"
    rows = ["unsupported,unsupported", "1,2", "3,4", "5,6", "unsupported,1", "7,8", "9,10"]
    f.write_text("u,v\n" + "\n".join(rows) + "\n")
    masks = [m for _, _, m in io.iter_csv(f, ("u", "v"), unsupported="unsupported", chunk_rows=2,
                                          fast=compute.csv_rows(engine))]
    assert np.concatenate(masks).tolist() == ["unsupported" in r for r in rows]


@pytest.mark.parametrize("projection", ["equisolid", "stereographic", "orthogonal", "equidistance"])
def test_the_image_circle_gives_the_focal_scale_of_step_1(projection):
    # Paper, Section 4.1 Step 1: r_max = k1 θmax + k2 θmax³ and mu = a / r_max, mv = b / r_max for an
    # image circle with half-axes a, b (k1, k2 from fits.initial_k, the cubic fit to the nominal projection)
    from kbref import initialization
    from kbref.observations import Nominal, Observations
    tm = np.radians(80 if projection == "orthogonal" else 95)
    circle = {"u0": 480.0, "v0": 300.0, "a": 290.0, "b": 288.0}
    nom = Nominal(projection, 200.0, float(np.degrees(tm)), image_circle=circle)
    obs = Observations(name="circle", image_size=(960, 600), target_type="chessboard", circle_radius=None,
                       nominal=nom, views=[])
    p, _ = initialization.initial_internal(obs)
    k = fits.initial_k(projection, 1.0, tm)
    rmax = k[0] * tm + k[1] * tm ** 3
    assert abs(p.mu - circle["a"] / rmax) < 1e-9 * p.mu and abs(p.mv - circle["b"] / rmax) < 1e-9 * p.mv


def test_the_staged_step4_runs_the_registrys_stages():
    # models.REGISTRY declares p6 → p9 → p23 (two p23 starts); the result's stages list them in order
    from kbref import calibration, models
    from kbref.compare.common.experiments import load_fixture
    obs = load_fixture("opencv-jy-left")
    p9 = calibration.calibrate(obs, "p9")
    assert [s["model"] for s in p9.stages] == list(models.get("p9").stages) == ["p6", "p9"]
    first = [s["model"] for s in calibration.calibrate(obs, "p23").stages][:4]
    assert first == ["p6", "p9", "p23 (relaxed start)", "p23 (zero start)"]


def test_the_pass_tolerance_is_a_thousandth_of_a_pixel():
    # docs/conformance.md#grades: PASS up to 1e-3 px by default; an output 2e-3 px off fails, 5e-4 px passes
    v = check.load_vectors(CONF / "conventional_p9.json")
    exp = np.asarray(v["pixels"], float)
    lines, unsup = np.arange(len(exp)) + 2, np.zeros(len(exp), bool)
    for shift, verdict in ((5e-4, "pass"), (2e-3, "fail")):
        out = exp + [shift, 0.0]
        assert check.grade(v, out, lines, unsup, "pixels").verdict == verdict, shift


def test_csv_numbers_round_trip_to_the_last_bit(tmp_path):
    # IEEE 754: 17 significant digits identify every double; what kbref writes it reads back unchanged
    rng = np.random.default_rng(1)
    data = np.column_stack([rng.normal(0, 1e3, 500), rng.uniform(-1, 1, 500) * 10.0 ** rng.integers(-12, 12, 500)])
    f = tmp_path / "x.csv"
    f.write_text(io.format_csv(("u", "v"), data))
    back = io.read_csv(f, ("u", "v"))
    assert np.array_equal(back, data)


def test_the_noise_estimate_divides_by_the_degrees_of_freedom():
    # kbref.uncertainty's docstring (standard least squares): σ̂² = Σ r² / (2N − n), n the unknowns (free
    # intrinsics and 6 per view); the residuals recomputed here from the calibration's own camera
    from kbref import calibration, models
    from kbref.compare.common.experiments import load_fixture
    from kbref.prediction import problem_from
    from kbref.uncertainty import covariance
    obs = load_fixture("opencv-jy-left").subset([f"image_{i}" for i in range(6)])
    c = calibration.calibrate(obs, "p9")
    spec = models.get("p9")
    prob = problem_from(obs, False)
    pred = compute.predict(spec, c.vector, c.pose_pairs, prob)
    ssr = sum(float(np.sum((p - m) ** 2)) for p, m in zip(pred, prob.m))
    n = int(spec.free(spec.gauge(c.vector, c.theta_max)[1]).sum()) + 6 * len(obs.views)
    cov = covariance(spec, c.vector, c.pose_pairs, prob, c.theta_max)
    assert cov["dof"] == 2 * obs.n_points - n
    assert abs(cov["sigma"] - np.sqrt(ssr / (2 * obs.n_points - n))) <= 1e-12 * cov["sigma"]


def test_special_files_are_refused_not_read_forever(tmp_path):
    # issue #31: a .mat that is /dev/zero was read forever; `check --batch` blocked on a FIFO without a writer
    import os
    import subprocess
    import sys
    from kbref.errors import InputError
    from kbref.importers import from_bouguet
    with pytest.raises(InputError, match="not a regular file"):
        from_bouguet("/dev/zero", None)
    out = tmp_path / "outs"
    out.mkdir()
    case = json.loads((CONF / "fisheye190_p9.json").read_text())
    (out / "fisheye190_p9.pixels.csv").write_text("u,v\n" + "".join(f"{u!r},{v!r}\n" for u, v in case["pixels"]))
    os.mkfifo(out / "wideangle_p9.pixels.csv")
    r = subprocess.run([sys.executable, "-m", "kbref", "check", "--batch", CONF, out], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "wideangle_p9.pixels.csv: not a regular file, skipped" in r.stderr and "1 outputs: 1 exact" in r.stdout


def test_few_views_of_a_plane_and_repeated_views_are_warned():
    # issue #31/#27: one view of a planar board "converged" without a word; six copies of a view counted as
    # six views. Heikkilä's one view of a 3-D target is no such case (a non-planar target determines it)
    import dataclasses
    from kbref import calibration
    from kbref.compare.common.experiments import load_fixture
    jy = load_fixture("opencv-jy-left")
    one = calibration.calibrate(jy.subset(["image_0"]), "p6")
    assert any("only 1 view(s) of a planar target" in w for w in one.warnings)
    copies = dataclasses.replace(jy, views=jy.views[:4] + [dataclasses.replace(jy.views[3], id=f"copy{k}")
                                                           for k in range(2)])
    dup = calibration.calibrate(copies, "p6")
    assert any("2 view(s) repeat an earlier view exactly" in w and "'copy0' repeats 'image_3'" in w for w in dup.warnings)
    cos = calibration.calibrate(load_fixture("heikkila-cosmicar"), "p6")
    assert not any("planar target" in w or "repeat an earlier view" in w for w in cos.warnings)


def test_out_dev_stdout_on_a_pipe_is_written_through():
    # issue #31: `--out /dev/stdout` with stdout a pipe failed ("No such file or directory": the link was
    # resolved to the pipe's "pipe:[…]" label); the rows reach the pipe, as `--out -` writes them
    import subprocess
    import sys
    args = [sys.executable, "-m", "kbref", "project", ROOT / "tests" / "bad_inputs" / "model_ok.json",
            ROOT / "tests" / "bad_inputs" / "points_ok.csv"]
    a = subprocess.run(args + ["--out", "/dev/stdout"], capture_output=True, text=True)
    b = subprocess.run(args, capture_output=True, text=True)
    assert a.returncode == 0 and a.stdout == b.stdout and a.stdout.startswith("u,v\n"), a.stderr


def test_the_oracle_reads_rays_and_fails_a_zero_ray():
    # kbref.oracle accepts rays (N, 3) for backward outputs, their direction by forward.directions; a NaN
    # row is unsupported, a zero "ray" (no direction) a failure, never the optical axis
    from kbref import oracle
    v = check.load_vectors(CONF / "fisheye180_p9.json")
    exp = np.asarray(v["backward_exact"], float)
    rays = backward.ray(exp[:, 0], exp[:, 1])
    ok = oracle.check_implementation(unproject=lambda p, uv: rays, vectors=[CONF / "fisheye180_p9.json"])
    assert ok.ok and ok.reports[0].verdict == "exact"
    bad = rays.copy()
    bad[0] = 0.0
    bad[1] = np.nan
    r = oracle.check_implementation(unproject=lambda p, uv: bad, vectors=[CONF / "fisheye180_p9.json"]).reports[0]
    assert r.verdict == "fail" and r.unsupported == 1 and r.nonfinite == 1
