"""The conformance files (fixtures/conformance) and the code agree; the files cover what
docs/conformance.md promises. Regenerate with `make conformance` (never during a test)."""
import json

import numpy as np
import pytest

from kbref import forward, vectors
from tests.conftest import CONFORMANCE

CASES = [name for name, _, _, _ in vectors.all_cases()]
KEYS = {"format", "description", "model", "convention", "params", "theta_max", "points", "pixels",
        "query_pixels", "backward_taylor", "backward_exact", "tolerance"}


def test_every_case_has_a_file_and_nothing_else():
    assert sorted(p.stem for p in CONFORMANCE.glob("*.json")) == sorted(CASES)
    assert len(CASES) == 6 * 3 + 6 * 2               # 6 lenses × (p6, p9, p23) + their p6, p9 in KB4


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
