"""Section 3, Table 1: every fit evaluated independently of the fit code, exact cases, and
the paper's printed values (Table 1) as the independent expectation."""
import csv

import numpy as np
import pytest

from kbref import fits, projections as pr

F = 200.0


@pytest.fixture(scope="module")
def table():
    return fits.table1_fits()


def _grid(name):
    # written out here: 0, 0.1°, …, θmax (Section 3)
    n = int(round(fits.TABLE1_THETA_MAX_DEG[name] * 10))
    return np.radians(np.arange(n + 1) / 10)


def _independent_error(name, model, params):
    theta = _grid(name)
    target = {"perspective": F * np.tan(theta), "stereographic": 2 * F * np.tan(theta / 2),
              "equidistance": F * theta, "equisolid": 2 * F * np.sin(theta / 2),
              "orthogonal": F * np.sin(theta)}[name]
    a = params
    if model == "M1":
        approx = a[0] / a[1] * np.sin(a[1] * theta)
    elif model == "M2" and a[1] == 0:
        approx = theta / a[0]              # the printed form's limit as b → 0
    elif model == "M2":
        with np.errstate(invalid="ignore", divide="ignore"):
            approx = (a[0] - np.sqrt(a[0] ** 2 - 4 * a[1] * theta ** 2)) / (2 * a[1] * theta)
        approx[0] = 0.0                    # the limit at θ = 0
    else:
        approx = sum(c * theta ** (2 * i + 1) for i, c in enumerate(a))
    return np.max(np.abs(approx - target))


@pytest.mark.parametrize("name", pr.PROJECTIONS)
@pytest.mark.parametrize("model", ["M1", "M2", "P3", "P9"])
def test_fit_error_recomputed_independently(table, name, model):
    fit = table[name][model]
    assert _independent_error(name, model, fit.params) == pytest.approx(fit.max_error, rel=1e-6, abs=1e-9)


def test_exact_cases_reach_zero(table):
    # M1 is exact for equidistance (b → 0), equisolid (b = 1/2) and orthogonal (b = 1);
    # M2 (b = 0, a = 1/f) and P3/P9 (k1 = f) are exact for equidistance.
    for name in ("equidistance", "equisolid", "orthogonal"):
        assert table[name]["M1"].max_error < 1e-5
    for model in ("M2", "P3", "P9"):
        assert table["equidistance"][model].max_error < 1e-9
    assert table["equisolid"]["M1"].params[1] == pytest.approx(0.5, abs=1e-9)
    assert table["orthogonal"]["M1"].params[1] == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("name", pr.PROJECTIONS)
@pytest.mark.parametrize("model", ["M1", "M2", "P3", "P9"])
def test_agrees_with_paper_table1(table, name, model):
    # expected: Table 1 of the paper, to its printed rounding
    printed = fits.TABLE1_PAPER[name][model]
    assert fits.agrees_with_printed(table[name][model].max_error, printed), (table[name][model].max_error, printed)


def test_fits_are_deterministic(table):
    again = fits.table1_fits()
    for name in pr.PROJECTIONS:
        for m in ("M1", "M2"):
            assert again[name][m].max_error == table[name][m].max_error


def test_step1_initial_k_uses_the_same_fit():
    # Step 1 of Section 4.1 for an equidistance lens: exactly k1 = f, k2 = 0
    k = fits.initial_k("equidistance", 1.178, np.radians(90))
    np.testing.assert_allclose(k, [1.178, 0, 0, 0, 0], atol=1e-12)
    # and for equisolid equals the Table 1 P3 fit scaled by f
    k = fits.initial_k("equisolid", F, np.radians(110))
    np.testing.assert_allclose(k[:2], fits.table1_fits()["equisolid"]["P3"].params, rtol=1e-12)


def test_table1_csv(tmp_path, table):
    # the file carries the numbers the fits give (the ``table`` fixture, held to an independent
    # recomputation and to the paper above) to its printed precision, the paper's column is the paper's
    # Table 1 (fits.TABLE1_PAPER), and the figures are images of the size matplotlib was asked for
    from kbref.compare.paper import table1
    table1.write(tmp_path, log=lambda s: None)
    rows = list(csv.DictReader((tmp_path / "table1.csv").open()))
    assert list(rows[0]) == ["projection", "model", "max_error_px", "paper_max_error_px"]
    assert len(rows) == 20
    assert {r["projection"] for r in rows} == set(pr.PROJECTIONS)
    assert {r["model"] for r in rows} == {"M1", "M2", "P3", "P9"}
    for r in rows:
        want = table[r["projection"]][r["model"]].max_error
        assert abs(float(r["max_error_px"]) - want) <= 5e-6 * max(1.0, abs(want)), r
        assert r["paper_max_error_px"] == str(fits.TABLE1_PAPER[r["projection"]][r["model"]]), r
    import matplotlib.image as mpimg
    for name in ("fig1a.png", "fig2.png"):
        img = mpimg.imread(tmp_path / "figures" / name)
        assert img.ndim == 3 and min(img.shape[:2]) >= 300 and img.std() > 0.01, (name, img.shape)


PROJ_BY_TOOLBOX_ID = {1: "perspective", 2: "stereographic", 3: "equidistance", 4: "equisolid", 5: "orthogonal"}


def test_polyfitoddlsq_golden():
    # the authors' toolbox polyfitoddlsq_dh on θ = 0:0.1°:viewfield/2 (README tolerances:
    # n = 3 to 1e-12, n = 9 to 1e-8 absolute; n = 5 in between, we use 1e-10)
    from tests.conftest import load_golden
    for row in load_golden("polyfitoddlsq.txt"):
        _, proj, f, view, n = row[:5]
        theta = fits.theta_grid(np.radians(view / 2))
        assert len(theta) == int(row[11])
        r = pr.projection_r(PROJ_BY_TOOLBOX_ID[int(proj)], theta, f)
        k = fits.fit_odd_polynomial(theta, r, int(n + 1) // 2)
        want = row[6:6 + len(k)]
        tol = {3: 1e-12, 5: 1e-10, 9: 1e-8}[int(n)]
        np.testing.assert_allclose(k, want, rtol=0, atol=tol * max(1, f), err_msg=str(row[:5]))


def test_initialiseinternalp_golden():
    # Step 1 (Section 4.1) against the toolbox's initialiseinternalp_dh (cubic fit, n = 3)
    from tests.conftest import load_golden
    for row in load_golden("initialiseinternalp.txt"):
        _, proj, f, view = row[:4]
        k = fits.initial_k(PROJ_BY_TOOLBOX_ID[int(proj)], f, np.radians(view / 2))
        np.testing.assert_allclose(k[:2], row[4:6], rtol=0, atol=1e-12 * max(1, f))
