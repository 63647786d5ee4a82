"""The conformance files (fixtures/conformance) and the code agree; the files cover what
docs/conformance.md promises. Regenerate with `make conformance` (never during a test)."""
import json

import numpy as np
import pytest

from reference import forward, vectors
from tests.conftest import CONFORMANCE

CASES = [name for name, _, _ in vectors.all_cases()]
KEYS = {"format", "description", "model", "params", "theta_max", "points", "pixels",
        "query_pixels", "backward_taylor", "backward_exact", "tolerance"}


def test_every_case_has_a_file_and_nothing_else():
    assert sorted(p.stem for p in CONFORMANCE.glob("*.json")) == sorted(CASES)
    assert len(CASES) == 12


@pytest.mark.parametrize("name", CASES)
def test_file_and_code_agree(name):
    case = json.loads((CONFORMANCE / f"{name}.json").read_text())
    assert set(case) == KEYS and case["format"] == "kbref-conformance-1"
    assert case["tolerance"] == {"pixels": 1e-9, "angles": 1e-12}
    assert len(case["params"]) == 23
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


def test_a_wrong_file_is_detected(tmp_path):
    case = json.loads((CONFORMANCE / "fisheye190_p23.json").read_text())
    case["pixels"][3][0] += 2e-9
    assert any("pixels" in p for p in vectors.check_case(case))
    case = json.loads((CONFORMANCE / "fisheye190_p23.json").read_text())
    case["backward_taylor"][10][0] += 1e-11
    assert any("backward_taylor" in p for p in vectors.check_case(case))
