"""The behaviour atlas (compare/atlas.py): kbref never answers silently wrong, and what the atlas
says of the peers is checked against kbref's mathematics in the same run."""
import math

import numpy as np
import pytest

from kbref.compare.studies import atlas
from kbref.compare.peers import opencv_fisheye as ocv
from kbref import forward, vectors


@pytest.fixture(scope="module")
def rows():
    return atlas.atlas_rows()


def test_kbref_answers_right_or_refuses(rows):
    for tool, op, deg, outcome, detail, note in rows:
        if tool.startswith("kbref"):
            assert outcome in ("value", "error", "n/a"), (tool, op, deg, outcome, detail)
    # beyond θmax (95°) and past r(θ)'s turning point kbref refuses with a reason
    errs = [r for r in rows if r[0].startswith("kbref") and r[3] == "error"]
    assert any("beyond the model's" in r[4] for r in errs) and any("stops increasing" in r[4] for r in errs)


def test_opencv_fold_back_is_the_mirror_ray(rows):
    # a ray at 120° (Z < 0) goes through OpenCV as if it were the ray at 60° in front (x = X/Z)
    p, _ = vectors.lens_params(*atlas.LENS)
    r120 = [r for r in rows if r[0].startswith("OpenCV fisheye (Python") and r[1] == "project" and r[2] == 120.0][0]
    assert r120[3] == "fold-back"
    uv = ocv.OpenCVFisheyePython.project_raw(p, atlas._ray(math.radians(120)))
    mirror = forward.project_directions(np.array([math.radians(60)]), np.array([atlas.PHI + math.pi]), p)
    assert np.abs(uv - mirror).max() < 1e-6


def test_every_tool_gets_every_angle(rows):
    tools = {r[0] for r in rows if "turning" not in r[0]}
    assert len(tools) >= 5
    for t in tools:
        for op in ("project", "unproject"):
            assert sorted(r[2] for r in rows if r[0] == t and r[1] == op) == sorted(atlas.THETAS_DEG)


def test_opencv_at_190_degrees_is_the_antipodal_fold_not_an_extrapolation(rows):
    # the "190°" ray is θ = 170° at φ + 180°; OpenCV's x = X/Z, y = Y/Z maps it to the antipode −X,
    # θ = 10° at φ: the lens's own pixel there (forward model, independent of the atlas's classifier)
    p, _ = vectors.lens_params(*atlas.LENS)
    X = atlas._ray(math.radians(190))
    uv = ocv.OpenCVFisheyePython.project_raw(p, X)
    antipode = forward.project_directions(np.array([math.radians(10)]), np.array([atlas.PHI]), p)
    assert np.abs(uv - antipode).max() < 1e-6
    r190 = [r for r in rows if r[0].startswith("OpenCV fisheye (Python") and r[1] == "project" and r[2] == 190.0][0]
    assert r190[3] == "fold-back"
