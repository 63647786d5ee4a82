"""Table 2's Cosmicar row (Section 5.1) on Heikkilä's own data, against the paper's figures and
claims, and the fixture conversion."""
import json

import numpy as np
import pytest

from kbref.compare.common import fixture_import
from kbref import calibration, observations
from tests.conftest import ROOT

OBS = ROOT / "fixtures" / "observations"


def test_committed_observations_equal_a_fresh_conversion():
    for name, obs in fixture_import.convert_all().items():
        committed = json.loads((OBS / f"{name}.json").read_text())
        assert committed == json.loads(json.dumps(obs)), name
        observations.parse(committed, name)                      # and they are valid


@pytest.fixture(scope="module")
def cosmicar():
    obs = observations.load(OBS / "heikkila-cosmicar.json")
    return {(m, cc): calibration.calibrate(obs, m, centroid_correction=cc)
            for m in ("delta8", "p6", "p9", "p23") for cc in (True, False)}


@pytest.mark.slow
def test_cosmicar_row_against_the_paper(cosmicar):
    # Table 2 (paper): δ8 0.061, p6 0.107, p9 0.055, p23 0.052 px. One criterion for every model,
    # 0.005 px; p9 is a known difference (docs/section5.md and results/table2.md, "Where we differ"),
    # held as one: if it ever reproduces, those pages must change
    paper = {"delta8": 0.061, "p6": 0.107, "p9": 0.055, "p23": 0.052}
    known_difference = {"p9"}
    for m, value in paper.items():
        c = cosmicar[(m, True)]
        assert c.converged
        assert (abs(c.rms_px - value) <= 0.005) != (m in known_difference), (m, c.rms_px, value)


@pytest.mark.slow
def test_cosmicar_claims_of_section_5_1(cosmicar):
    rms = {m: cosmicar[(m, True)].rms_px for m in ("delta8", "p6", "p9", "p23")}
    assert rms["p23"] == min(rms.values())          # "The full model p23 gave the smallest residuals"
    assert rms["p9"] < rms["p6"] and rms["delta8"] < rms["p6"]
    for m in rms:                                   # Section 4.2: the correction matters
        assert cosmicar[(m, True)].rms_px < cosmicar[(m, False)].rms_px
