"""Per-point weights (issue #27: mrgingham's decimation level kept as a weight). Each point's
residual is multiplied by its weight (observations.WEIGHTS, mrcal's convention), in Step 4, the
residuals it reports and the covariance. Every expected value here is mathematics:

- a common factor on every weight changes no estimate and no covariance (σ̂ becomes the noise of
  unit weight, JᵀWJ scales by the factor squared, and the two cancel);
- a view given twice is the same cost as that view once with weight √2 on each point (its two
  copies take the same pose at the optimum), so the intrinsics agree;
- mrgingham's level l gives 2^−l, and a level '-' leaves the corner out (mrcal's reading)."""
import json

import numpy as np
import pytest

from kbref import calibration, importers, observations
from kbref.errors import InputError
from tests.conftest import ROOT

FIXTURE = ROOT / "fixtures" / "observations" / "opencv-jy-left.json"


def _obs(weights_of=None):
    d = json.loads(FIXTURE.read_text())
    if weights_of is not None:
        for v in d["views"]:
            v["weights"] = weights_of(v)
    return observations.parse(d, str(FIXTURE))


def _fit(obs):
    return calibration.calibrate(obs, "p9")


@pytest.mark.parametrize("factor", [3.0, 1e250, 1e-250])
def test_a_common_factor_on_the_weights_changes_nothing(factor):
    # 1e250 and 1e-250: (w r)² would overflow or vanish; only the ratios may count
    plain = _fit(_obs())
    scaled = _fit(_obs(lambda v: [factor] * len(v["image_points"])))
    # the same minimum, reached by other LM steps (the weighted problem goes through the numpy normal
    # equations, the plain one through the compiled engine's): the cost to 1e-9, each parameter within
    # 1e-3 of its own σ (the stopping point may slide along a flat valley by far less than σ)
    assert scaled.rms_px == pytest.approx(plain.rms_px, rel=1e-9)          # the RMS stays unweighted
    for k, x in plain.params.items():
        assert abs(scaled.params[k] - x) <= 1e-3 * plain.param_std[k] + 1e-12, k
    for k, s in plain.param_std.items():
        assert scaled.param_std[k] == pytest.approx(s, rel=1e-6, abs=1e-15), k


def test_a_view_given_twice_is_that_view_with_weight_root_2():
    d = json.loads(FIXTURE.read_text())
    k = 3
    twice = dict(d, views=d["views"] + [dict(d["views"][k], id=d["views"][k]["id"] + "-again")])
    weighted = json.loads(FIXTURE.read_text())
    for j, v in enumerate(weighted["views"]):
        v["weights"] = [np.sqrt(2.0) if j == k else 1.0] * len(v["image_points"])
    a = _fit(observations.parse(twice, "twice"))
    b = _fit(observations.parse(weighted, "weighted"))
    np.testing.assert_allclose(b.vector, a.vector, rtol=1e-7, atol=1e-9)
    # and the weight matters: without it the same data fit differently
    c = _fit(_obs())
    assert np.max(np.abs(c.vector - a.vector) / np.maximum(np.abs(a.vector), 1e-9)) > 1e-6


def test_weights_round_trip_and_bad_weights_name_the_field():
    obs = _obs(lambda v: [0.5] * len(v["image_points"]))
    again = observations.parse(obs.to_json(), "again")
    assert all(np.array_equal(a.weights, b.weights) for a, b in zip(obs.views, again.views))
    d = json.loads(FIXTURE.read_text())
    v0 = d["views"][0]
    for bad, says in (([1.0], "expected a list of"), ([0.0] * len(v0["image_points"]), "weights must be > 0"),
                      ("heavy", "expected a list of")):
        v0["weights"] = bad
        with pytest.raises(InputError, match=says) as e:
            observations.parse(d, "obs.json")
        assert f"view {v0['id']!r}.weights" in str(e.value)


def test_mrgingham_levels_become_weights_and_culled_corners_are_left_out(tmp_path):
    # a 3x2 board in two images: levels 0, 1, 2 and one corner culled ('-', as mrcal-cull-corners writes)
    rows = ["# filename x y level"]
    rng = np.random.default_rng(0)
    for img, levels in (("b.png", ["0", "1", "2", "0", "-", "1"]), ("a.png", ["0"] * 6)):
        for i, lv in enumerate(levels):
            rows.append(f"{img} {100 + 30 * (i % 3) + rng.uniform():.6f} {200 + 30 * (i // 3) + rng.uniform():.6f} {lv}")
    rows.append("c.png - - -")
    vnl = tmp_path / "corners.vnl"
    vnl.write_text("\n".join(rows) + "\n")
    d = importers.from_mrgingham(vnl, (3, 2), 0.05, (640, 480), {"projection": "equidistance",
                                                                   "focal_length_px": 300, "theta_max_deg": 80})
    a, b = d["views"]
    assert [a["id"], b["id"]] == ["a", "b"]
    assert a["weights"] == [1.0] * 6
    assert b["weights"] == [1.0, 0.5, 0.25, 1.0, 0.5] and len(b["object_points"]) == 5
    assert importers.level_weight(1) == 0.5                        # mrcal: weight = 1/2^level
    vnl.write_text("\n".join(rows).replace("a.png 100", "a.png 100", 1).replace(" 2\n", " 1e300\n", 1) + "\n")
    with pytest.raises(InputError, match="is not a decimation level"):
        importers.from_mrgingham(vnl, (3, 2), 0.05, (640, 480), None)
