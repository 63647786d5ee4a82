"""The conformance files (fixtures/conformance) and the code agree; the files cover what
docs/conformance.md promises. Regenerate with `make conformance` (never during a test)."""
import json

import numpy as np
import pytest

from kbref import forward, radial, vectors
from tests.conftest import CONFORMANCE, ROOT

CASES = [name for name, _, _, _ in vectors.all_cases()]
KEYS = {"format", "description", "model", "convention", "params", "theta_max", "points", "pixels",
        "query_pixels", "backward_taylor", "backward_exact", "tolerance"}


def test_every_case_has_a_file_and_nothing_else():
    assert sorted(p.stem for p in CONFORMANCE.glob("*.json")) == sorted(CASES)
    assert len(CASES) == 8 * 3 + 8 * 2               # 8 lenses × (p6, p9, p23) + their p6, p9 in KB4


def _published():
    rows = [ln.split() for ln in (ROOT / "tests" / "published_conformance.sha256").read_text().splitlines()
            if ln and not ln.startswith("#")]
    return {name: digest for digest, name, _ in rows}


def test_published_files_keep_every_byte():
    """The 30 files of round 1 (their digests recorded from git when round 2 was added) are
    unchanged, and regenerating any file (make conformance) gives its bytes exactly: published
    rows keep their seeds, and the files come from the equations in Python, not the engine."""
    import hashlib
    published = _published()
    assert len(published) == 30 and not {n.split("_")[0] for n in published} & set(vectors.EDGE_ROW_LENSES)
    for name, digest in published.items():
        assert hashlib.sha256((CONFORMANCE / name).read_bytes()).hexdigest() == digest, name
    for name, lens, model, convention in vectors.all_cases():
        text = json.dumps(vectors.make_case(lens, model, convention), indent=1, allow_nan=False) + "\n"
        assert text == (CONFORMANCE / f"{name}.json").read_text(), f"{name}: make conformance would rewrite it"


@pytest.mark.parametrize("name", CASES)
def test_file_and_code_agree(name):
    case = json.loads((CONFORMANCE / f"{name}.json").read_text())
    assert set(case) == KEYS and case["format"] == "kbref-conformance-1"
    assert case["tolerance"] == {"pixels": 1e-9, "angles": 1e-12}
    assert len(case["params"]) == (8 if case["convention"] == "kb4" else 23)
    assert vectors.check_case(case) == []


@pytest.mark.parametrize("name", CASES)
def test_coverage(name):
    case = json.loads((CONFORMANCE / f"{name}.json").read_text())
    X = np.array(case["points"])
    tm = case["theta_max"]
    theta, phi = forward.directions(X)
    assert len(X) >= 500
    assert np.any(theta == 0)                                   # the optical axis
    assert theta.max() >= tm * (1 - 1e-8)                       # θ near θmax
    for q in range(4):                                          # every quadrant of φ
        lo = -np.pi + q * np.pi / 2
        assert np.sum((phi >= lo) & (phi < lo + np.pi / 2)) >= 50
    if tm > np.pi / 2:                                          # the 190° lens: rays behind
        assert np.sum(X[:, 2] < 0) >= 30
    assert len(case["query_pixels"]) == len(case["backward_exact"]) >= 500


def test_lens_coverage():
    tmax = {lens: v[1] for lens, v in vectors.LENSES.items()}          # degrees
    assert tmax["conventional"] <= 40 and tmax["wideangle"] <= 70
    assert tmax["fisheye180"] == 90 and tmax["fisheye190"] == 95
    # fisheyes of ≥ 180° whose k1 ≠ 1 and mu ≠ mv: a KB4 conversion that forgets to divide by k1,
    # or swaps fx and fy, fails on them (tests/test_mutations.py)
    wide = [lens for lens, v in vectors.LENSES.items() if v[1] >= 90 and v[2]["k1"] != 1
            and abs(v[2]["mu"] / v[2]["mv"] - 1) > 0.005]
    assert len(wide) >= 2 and any(tmax[w] > 90 for w in wide)


@pytest.mark.parametrize("name", CASES)
def test_special_rows(name):
    """The rows docs/conformance.md promises: exact 90° rays (Z = 0) and their pixels, the on-axis
    ray and the principal point, the θ = 1e-7 ring, the point where acos and atan2 part."""
    case = json.loads((CONFORMANCE / f"{name}.json").read_text())
    X = np.array(case["points"])
    theta, _ = forward.directions(X)
    p = vectors.case_params(case)
    assert np.sum(np.isclose(theta, 1e-7, rtol=1e-9, atol=0)) >= 16
    acos = np.arccos(X[:, 2] / np.linalg.norm(X, axis=1))
    assert np.any((acos == 0) & (theta > 0))                         # acos says 0, atan2 does not
    q = np.array(case["query_pixels"])
    assert np.any(np.all(q == [p.u0, p.v0], axis=1))                 # the principal point
    if case["theta_max"] >= np.pi / 2:
        at90 = (X[:, 2] == 0)
        assert at90.sum() == 16 and np.all(theta[at90] == np.pi / 2)
        back = np.array(case["backward_exact"])[:, 0]
        if case["theta_max"] > np.pi / 2 or case["model"] != "p23":
            assert np.sum(np.abs(back - np.pi / 2) < 1e-12) >= 16     # query pixels of exactly 90°


def test_kb4_files_are_the_paper_files_in_another_convention():
    for name, lens, model, conv in vectors.all_cases():
        if conv != "kb4":
            continue
        kb4 = json.loads((CONFORMANCE / f"{name}.json").read_text())
        paper = json.loads((CONFORMANCE / f"{lens}_{model}.json").read_text())
        assert kb4["points"] == paper["points"] and kb4["query_pixels"] == paper["query_pixels"]
        # the same camera: fx = k1·mu, KB4 k_n = paper k_(n+1)/k1 (OpenCV's docs), to rounding
        pp = paper["params"]
        assert kb4["params"]["fx"] == pytest.approx(pp["k1"] * pp["mu"], rel=1e-15)
        assert kb4["params"]["k2"] == pytest.approx(pp["k3"] / pp["k1"], rel=1e-15)
        np.testing.assert_allclose(kb4["pixels"], paper["pixels"], rtol=0, atol=1e-9)


def test_a_wrong_file_is_detected(tmp_path):
    case = json.loads((CONFORMANCE / "fisheye190_p23.json").read_text())
    case["pixels"][3][0] += 2e-9
    assert any("pixels" in p for p in vectors.check_case(case))
    case = json.loads((CONFORMANCE / "fisheye190_p23.json").read_text())
    case["backward_taylor"][10][0] += 1e-11
    assert any("backward_taylor" in p for p in vectors.check_case(case))


def test_round_2_lenses_are_what_their_descriptions_say():
    """turning112: r(θ) stops increasing just past θmax (within 5°) in p6 and p9; radius85: the
    distorted radius θd = r(θ)/k1 passes π/2 inside the field, between 70° and θmax. Figures from
    the roots of dr/dθ (radial.stationary_theta) and of θd(θ) = π/2 (bisection here)."""
    for model in ("p6", "p9"):
        p, tm = vectors.lens_params("turning112", model)
        ts = radial.stationary_theta(p.k)
        assert tm < ts < tm + np.radians(5)
        assert f"{np.degrees(ts):.1f} deg for {model}" in vectors.LENSES["turning112"][0]
        assert radial.r_of_theta(np.pi, p.k) < radial.r_of_theta(np.radians(100), p.k)   # a search to π goes astray
        p, tm = vectors.lens_params("radius85", model)
        lo, hi = 0.0, tm
        for _ in range(60):
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if radial.r_of_theta(mid, p.k) / p.k[0] < np.pi / 2 else (lo, mid)
        assert np.radians(70) < lo < tm
        assert f"{np.degrees(lo):.1f} deg for {model}" in vectors.LENSES["radius85"][0]
    for lens in vectors.LENSES:                       # and no round-1 lens has either property
        if lens in vectors.EDGE_ROW_LENSES:
            continue
        for model in ("p6", "p9"):
            p, tm = vectors.lens_params(lens, model)
            assert radial.r_of_theta(tm, p.k) / p.k[0] < np.pi / 2
            assert radial.r_of_theta(np.pi, p.k) > radial.r_of_theta(tm, p.k)


@pytest.mark.parametrize("name", [n for n in CASES if n.split("_")[0] in vectors.EDGE_ROW_LENSES])
def test_edge_rows(name):
    """Points at ranges 1e-6 and 1e6 in one file (with the axis at both), and, past 90°, rays
    within 1e-7 rad of 90° on both sides, forward and as query pixels."""
    case = json.loads((CONFORMANCE / f"{name}.json").read_text())
    X = np.array(case["points"])
    rng = np.linalg.norm(X, axis=1)
    theta, _ = forward.directions(X)
    for r in (1e-6, 1e6):
        at = np.isclose(rng, r, rtol=1e-12)
        assert at.sum() >= 16 and np.any(theta[at] == 0) and np.any(np.isclose(theta[at], np.pi / 4))
    back = np.array(case["backward_exact"])[:, 0]
    if case["theta_max"] > np.pi / 2:
        for side in (-1, 1):
            near = (side * (theta - np.pi / 2) > 0) & (np.abs(theta - np.pi / 2) <= 1e-7 * (1 + 1e-6))
            assert near.sum() >= 8
            qnear = (side * (back - np.pi / 2) > 0) & (np.abs(back - np.pi / 2) <= 1.01e-7)
            assert qnear.sum() >= 8