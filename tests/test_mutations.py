"""The mutation study (issue: the oracle on real implementations). A small KB4 written from
OpenCV's documented formulas (tests/mutants.py), correct and then with one realistic bug at a
time, graded by `kbref check` on the 12 KB4-convention conformance files, forward and exact
backward. Every gross bug must FAIL with a hint that points at it; every precision-only bug must
PASS, "not exact". The table in docs/conformance.md is this test's output (one source:
`python -m tests.mutants` prints it)."""
import pytest

from tests import mutants
from tests.conftest import ROOT

SUMMARIES = {}


def _summary(bug):
    if bug not in SUMMARIES:
        SUMMARIES[bug] = mutants.summary(bug)
    return SUMMARIES[bug]


@pytest.mark.parametrize("bug,kind,hint", mutants.MUTATIONS, ids=[m[0] for m in mutants.MUTATIONS])
def test_each_bug_gets_the_verdict_its_kind_deserves(bug, kind, hint):
    s = _summary(bug)
    if kind == "correct":
        assert s["verdict"] == "EXACT" and s["worst_px"] <= 1e-9
    elif kind == "precision":
        assert s["verdict"] == "PASS (not exact)" and 1e-9 < s["worst_px"] <= 1e-3
        assert all("not exact" in mutants.check.report_text(r) for r in s["reports"] if r.verdict == "pass")
    elif kind == "precision on round 1":
        assert s["round1"] == "PASS (not exact)" and s["round2"] == "FAIL"
        assert {w.split("_")[0] for w in s["where"]} == {"turning112"}         # dr/dθ small near θmax
    elif kind == "round 2":
        # the reason for the round-2 files: invisible on every file published before them
        assert s["round1"] in ("EXACT", "PASS (not exact)") and s["round2"] == "FAIL"
        assert hint in s["hint"], s["hint"]
    else:
        assert s["verdict"] == "FAIL"
        assert hint in s["hint"], s["hint"]


def test_a_bug_hidden_beyond_90_degrees_fails_only_where_the_lens_reaches_there():
    s = _summary("θ clamped at 90°")
    assert {w.split()[0] for w in s["where"]} == {f"{lens}_{m}" for lens in ("fisheye190", "fisheye200mm", "turning112")
                                                  for m in ("p6", "p9")}


def test_k1_not_divided_fails_on_the_new_fisheyes_and_passes_on_the_k1_1_ones():
    # the reason for lenses with k1 ≠ 1: with k1 = 1 this conversion bug is invisible
    where = {w.split("_")[0] for w in _summary("KB4 k's not divided by k1 (a converter bug)")["where"]}
    assert {"fisheye180mm", "fisheye200mm"} <= where and not where & {"fisheye180", "fisheye190"}


def test_the_docs_table_is_this_studys_output():
    table = mutants.table([_summary(b) for b, _, _ in mutants.MUTATIONS])
    assert table in (ROOT / "docs" / "conformance.md").read_text(), "regenerate: python -m tests.mutants"


def test_round_2_hints_name_the_cause_in_numbers():
    """Each round-2 bug's hint against mathematics: r's turning point (dr/dθ = 0, radial.py), the θ
    where θd = r(θ)/k1 reaches π/2, and the range of the points that fail."""
    import numpy as np
    from kbref import radial, vectors
    p, tm = vectors.lens_params("turning112", "p9")
    hint = _summary("bisection over [0, π] in the inverse")["hint"]
    assert f"θ = {np.degrees(radial.stationary_theta(p.k)):.6g}°" in hint and "got up to 180°" in hint
    r = [r for r in _summary("domain check θ_d ≤ π/2 in the inverse")["reports"] if r.verdict == "fail"]
    assert all(w["refused"] for x in r for w in x.worst) and all(x.refused == x.failed for x in r)
    p, _ = vectors.lens_params("radius85", "p9")
    q = np.array(mutants.check.load_vectors(mutants.CONFORMANCE / "radius85_p9_kb4.json")["backward_exact"])[:, 0]
    td = radial.r_of_theta(q, p.k) / p.k[0]
    rep = next(x for x in r if "radius85_p9" in x.vectors)
    assert rep.refused == np.sum(td > np.pi / 2)                              # every row with θd > π/2, no other
    hint = _summary("on-axis branch for √(X² + Y²) < 1e-6")["hint"]
    assert "‖X‖ = 1e-06" in hint and "principal point" in hint and "1e+06" not in hint
