"""docs/equations.md is the index of the paper's equations; this test checks it both ways:
every function it names exists and cites that equation in its ``Paper:`` line, and every
function in reference/ that cites an equation is named in that equation's row."""
import importlib
import inspect
import re

import pytest

from tests.conftest import ROOT

PAPER_MODULES = ["params", "models", "projections", "radial", "asymmetric", "forward", "backward", "fits",
                 "geometry", "initialization", "prediction", "solver", "calibration", "result", "evaluation",
                 "uncertainty", "centroid", "delta8", "synthetic"]
ROW = re.compile(r"^\|\s*\((\d+)\)\s*\|(.*?)\|(.*?)\|(.*?)\|\s*$")
CITE = re.compile(r"\((\d+)\)(?:\s*[–-]\s*\((\d+)\))?")


def paper_paragraph(doc: str) -> str:
    m = re.search(r"Paper:(.*?)(?:\n\s*\n|Deviations from the paper|$)", doc or "", re.S)
    return m.group(1) if m else ""


def cited(doc: str) -> set[int]:
    out = set()
    for a, b in CITE.findall(paper_paragraph(doc)):
        out.update(range(int(a), int(b or a) + 1))
    return out


def modules():
    for name in PAPER_MODULES:
        try:
            yield importlib.import_module(f"kbref.{name}")
        except ModuleNotFoundError:
            continue


def functions():
    for mod in modules():
        for name, fn in inspect.getmembers(mod, inspect.isfunction):
            if fn.__module__ == mod.__name__ and not name.startswith("_"):
                yield f"{mod.__name__}.{name}", fn


def index():
    rows = {}
    for line in (ROOT / "docs" / "equations.md").read_text().splitlines():
        m = ROW.match(line)
        if m:
            eq = int(m.group(1))
            funcs = re.findall(r"`(kbref\.[\w.]+)`", m.group(3))
            tests = re.findall(r"`(tests/[\w/]+\.py::\w+)`", m.group(4))
            rows[eq] = (funcs, tests)
    return rows


def test_every_public_function_has_a_paper_line():
    missing = [n for n, f in functions()
               if "Paper:" not in (f.__doc__ or "") and "NOT IN PAPER" not in (f.__doc__ or "")]
    assert not missing, f"functions with neither a Paper: line nor NOT IN PAPER: {missing}"


def test_index_rows_point_to_functions_that_cite_them():
    rows = index()
    assert set(range(1, 20)) <= set(rows), f"equations missing from the index: {set(range(1, 20)) - set(rows)}"
    for eq, (funcs, tests) in rows.items():
        assert funcs, f"({eq}) names no function"
        for dotted in funcs:
            mod, name = dotted.rsplit(".", 1)
            fn = getattr(importlib.import_module(mod), name)
            assert eq in cited(fn.__doc__), f"{dotted} is listed under ({eq}) but its Paper: line cites {sorted(cited(fn.__doc__))}"
        assert tests, f"({eq}) names no test"
        for t in tests:
            path, func = t.split("::")
            assert (ROOT / path).exists(), t
            assert re.search(rf"^def {func}\(", (ROOT / path).read_text(), re.M), t


def test_every_citing_function_is_in_the_index():
    rows = index()
    for dotted, fn in functions():
        for eq in cited(fn.__doc__):
            assert eq in rows and dotted in rows[eq][0], f"{dotted} cites ({eq}) but docs/equations.md does not list it there"


SECTION_PAGES = ["section2.md", "section3.md", "section4.md"]
PAGE_ROW = re.compile(r"^\|\s*([^|]+?)\s*\|[^|]*\|([^|]*)\|([^|]*)\|([^|]*)\|\s*$")


@pytest.mark.parametrize("page", SECTION_PAGES)
def test_section_pages_name_real_functions_tests_and_figures(page):
    text = (ROOT / "docs" / page).read_text()
    rows = [PAGE_ROW.match(ln) for ln in text.splitlines()]
    rows = [m for m in rows if m and m.group(1) not in ("Eq.", "Item", "Eq. / step") and not m.group(1).startswith("---")]
    assert rows, f"{page} has no equation table"
    for m in rows:
        item, funcs, tests, figs = m.group(1), m.group(2), m.group(3), m.group(4)
        eqs = [int(a) for a in re.findall(r"\((\d+)\)", item)]
        names = re.findall(r"`(kbref\.[\w.]+)`", funcs)
        assert names, f"{page}: row {item} names no function"
        for dotted in names:
            mod, name = dotted.rsplit(".", 1)
            fn = getattr(importlib.import_module(mod), name)
            if len(eqs) == 1:
                assert eqs[0] in cited(fn.__doc__), f"{page}: {dotted} under {item} does not cite it"
        for t in re.findall(r"`(tests/[\w/]+\.py(?:::\w+)?)`", tests):
            path, _, func = t.partition("::")
            assert (ROOT / path).exists(), t
            if func:
                assert re.search(rf"^def {func}\(", (ROOT / path).read_text(), re.M), t
        for fig in re.findall(r"\((figures/[\w.]+\.png)\)", figs):
            assert (ROOT / "docs" / fig).exists(), f"{page}: {fig} is not in docs/ (make tables copies it)"


def test_validate_example_runs_as_documented(tmp_path):
    # docs/validate-your-implementation.md: OpenCV as "the other implementation" is EXACT where it
    # can represent the ray, lists the rows it cannot, and fails when fed them anyway. The
    # commands and the printed lines are the page's own console blocks (tests/doc_transcripts.py).
    from tests.doc_transcripts import check_page, run
    page = ROOT / "docs" / "validate-your-implementation.md"
    check_page(page, tmp_path, minimum=6)
    # on the default full domain the 71 refusals inside the field fail (the page says so), and
    # --require-all grades every tier whatever --domain says
    for extra in ("", " --domain front --require-all"):
        r = run("kbref check fixtures/conformance/fisheye190_p9.json mine/pixels.csv" + extra, tmp_path)
        assert r.returncode == 1 and "FAIL (71 rows inside the field refused)" in r.stdout, r.stdout
        assert ("plane-based API?" in r.stdout) == (extra == "")
    r = run("python docs/examples/opencv_as_implementation.py fixtures/conformance/fisheye190_p23.json x", tmp_path)
    assert r.returncode == 1


def test_worked_number_matches_the_papers_formulas():
    # docs/worked-example.md: every row recomputed from Eqs. (6), (8)-(11) written out here in
    # plain numpy (not kbref's functions), then kbref's projection against the result
    import json

    import numpy as np
    page = (ROOT / "docs" / "worked-example.md").read_text()
    table = dict(re.findall(r"^\| [^|]+ \| `(\w+)` \| ([-+0-9.e]+) \|$", page, re.M))
    d = json.loads((ROOT / "fixtures" / "conformance" / "fisheye190_p23.json").read_text())["params"]
    X, Y, Z = 0.4, -0.3, 0.5
    th, ph = np.arctan2(np.hypot(X, Y), Z), np.arctan2(Y, X)
    c, s = np.cos(ph), np.sin(ph)
    c2, s2 = c * c - s * s, 2 * c * s
    r = sum(d[f"k{n + 1}"] * th ** (2 * n + 1) for n in range(5))                                  # Eq. (6)
    lp = d["l1"] * th + d["l2"] * th ** 3 + d["l3"] * th ** 5
    fi = d["i1"] * c + d["i2"] * s + d["i3"] * c2 + d["i4"] * s2
    mp = d["m1"] * th + d["m2"] * th ** 3 + d["m3"] * th ** 5
    fj = d["j1"] * c + d["j2"] * s + d["j3"] * c2 + d["j4"] * s2
    dr, dt = lp * fi, mp * fj                                                                     # Eqs. (8), (9)
    xd, yd = (r + dr) * c - dt * s, (r + dr) * s + dt * c                                         # Eq. (10)
    u, v = d["mu"] * xd + d["u0"], d["mv"] * yd + d["v0"]                                         # Eq. (11)
    expect = {"theta": th, "theta_deg": np.degrees(th), "phi": ph, "cos_phi": c, "sin_phi": s, "cos_2phi": c2,
              "sin_2phi": s2, "r": r, "l_poly": lp, "i_fourier": fi, "delta_r": dr, "m_poly": mp, "j_fourier": fj,
              "delta_t": dt, "x_d": xd, "y_d": yd, "u": u, "v": v}
    assert set(table) == set(expect), set(table) ^ set(expect)
    for name, value in expect.items():
        assert abs(float(table[name]) - value) <= 1e-11 * max(1.0, abs(value)), (name, table[name], value)
    from kbref import compute, params as P
    uv = compute.project(np.array([[X, Y, Z]]), P.Params.from_dict(d, "p23"))[0]
    assert np.abs(uv - [u, v]).max() < 1e-9


def test_parameter_page_follows_the_layout():
    # docs/parameters.md lists every parameter once, in the layout's order, with its symbol, its
    # unit and the models that have it (reference/params.py is the one source)
    from kbref import params as P
    rows = re.findall(r"^\| (\w+) \| (\w+) \| [^|]+ \| ([^|]+) \|[^|]*\|\s*(✓?)\s*\|\s*(✓?)\s*\|\s*(✓?)\s*\|",
                      (ROOT / "docs" / "parameters.md").read_text(), re.M)
    assert [r[0] for r in rows] == list(P.NAMES)
    for (name, symbol, unit, in6, in9, in23), spec in zip(rows, P.LAYOUT):
        assert symbol == spec.symbol and unit.strip() == spec.unit, name
        assert (bool(in6), bool(in9), bool(in23)) == tuple(bool(P.MASKS[m][P.INDEX[name]]) for m in ("p6", "p9", "p23"))
