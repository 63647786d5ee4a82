"""kbref's Octave implementation (compare/octave/, a second implementation in another
language) against the conformance files and the authors' toolbox outputs (golden files)."""
import json

import numpy as np
import pytest

from kbref import compute
from kbref.compare.peers.octave_toolbox import OctaveKB
from kbref import vectors
from tests.conftest import CONFORMANCE, load_golden


@pytest.fixture(scope="module")
def octave_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("octave")
    OctaveKB.run_all(out)
    return out


def _csv(path):
    return np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


@pytest.mark.parametrize("name", [n for n, _, _, _ in vectors.all_cases()])
def test_octave_matches_conformance(octave_out, name):
    case = json.loads((CONFORMANCE / f"{name}.json").read_text())
    got = {k: _csv(octave_out / f"{name}_{k}.csv") for k in ("pixels", "backward_taylor", "backward_exact")}
    assert vectors.compare_outputs(case, got) == []


@pytest.mark.parametrize("name", ["conv9", "conv23", "fish6", "fish9", "fish23"])
def test_octave_matches_the_toolbox_forward(octave_out, name):
    # same parameter layout and pixel origin as the toolbox: compare directly (README: 1e-9 px)
    g = load_golden(f"forwardproj_{name}.txt")
    m = np.loadtxt(octave_out / f"golden_forwardproj_{name}.csv", delimiter=",", ndmin=2)
    assert np.abs(m - g[:, 2:4]).max() <= 1e-9
    g = load_golden(f"forward_cam_{name}.txt")
    m = np.loadtxt(octave_out / f"golden_forward_cam_{name}.csv", delimiter=",", ndmin=2)
    assert np.abs(m - g[:, 3:5]).max() <= 1e-9


def test_octave_adapter_project():
    p, _ = vectors.lens_params("fisheye190", "p23")
    X = vectors.sample_points(np.radians(95), 3)[:50]
    from kbref import forward
    assert np.abs(OctaveKB.project(p, X) - compute.project(X, p)).max() <= 1e-9
