"""Every number the documentation quotes, and where it comes from: one source for the pages and
their tests (tests/test_doc_numbers.py).

A *number* is what `tokens` finds in a page's prose (fenced blocks, inline code and link targets
left out): a number with a unit (px, °, %, mm, s, ×, …), a count of views, points, circles, …,
a count "N of M", or any number written with a decimal point or an exponent. References (Eq. 16, Section 5.3,
Table 2, E7, #32, p23, OPENCV8, versions) are not numbers.

A number is accounted for when

- it is mathematics (0°, 90°, 180°: `MATH`);
- it is printed by a console transcript on the same page (tests/doc_transcripts.py runs it and
  checks the line), at the prose's precision;
- or a quote below covers it. A quote is a piece of the page's text with ``{}`` where numbers
  stand, and one source per ``{}``:

  ``code(f, fmt)``     kbref computes it now (a constant, a lens of the conformance files): fast
  ``result(f, fmt)``   read from the results of a full ``make tables`` run in the test (slow)
  ``study(f, fmt)``    computed by running a kbref function in the test (slow)
  ``paper()``          the paper prints it (compare/common/paper_values.py or Table 1)
  ``checked(test)``    a named test reads the page and checks it
  (``{*}`` in a template stands for any text within one table cell.)
  ``given(why)``       not checked, and why: an input the page chooses (``input:``), a definition
                       (``definition:``), what an earlier version printed (``history:``), a time
                       on one machine (``timing:``) or a reader's measurement (``reader:``)

``f`` returns the value (``result``'s takes the results folder); ``fmt`` formats it as the page
writes it (a format spec, or a callable). The test fails on a number no rule accounts for, on a
quote that no longer matches its page, and (slow) on a source whose value the page no longer
shows: a quoted value cannot drift from what its command prints.
"""
from __future__ import annotations

import functools
import importlib
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[1]

SUP = "⁰¹²³⁴⁵⁶⁷⁸⁹⁻"
NUMBER = rf"[-−+±]?(?:10[{SUP}]+|\d[\d,]*(?:\.\d+)?(?:e[-−+]?\d+)?|\.\d+)"
UNIT = (r"(?:\s?(?:px/mm|px|°|%|rad|mm|µm|cm|m(?![\w/])|s(?!\w)|ms|×|times)|\s(?:views?|points?|circles?|rows"
        r"|files|parameters|images|iterations|evaluations|seeds|lenses|pixels|corners|directions|calibrations"
        r"|samples|trials)(?!\w))")
_TOKEN = re.compile(rf"(?<![\w.#/\-])(?:\d[\d,]* of \d[\d,]*|{NUMBER}(?:{UNIT})?)(?![\w])")
_REFERENCE = re.compile(r"(?:Eqs?\.\s*\(?|Eqs?\.\s*\(\d+\),\s*\(?|Section\s|Sections\s|§|Table\s|Tables\s|Fig\.\s"
                        r"|Figs\.\s|Step\s|Steps\s|issue\s#?|\bE|#|\bp|δ|OPENCV|KB|\bv|Python\s|OpenCV\s|numpy\s"
                        r"|mrcal\s|ViSP\s|Octave\s|scipy\s|libopencv-dev\s|Debian\s"
                        r"|(?:Sections?|Eqs?\.|§)\s*(?:\(?[\d.]+\)?(?:[–-]|,\s*|\s+and\s+))+\(?"
                        r"|(?:Tables?|Figs?\.)\s*[\d.]+[–-])$")
MATH = {"0°", "90°", "180°", "360°"}


def prose(text: str) -> list[str]:
    """The page's lines with fenced blocks, inline code and link targets blanked (same length)."""
    out, fenced = [], False
    for line in text.splitlines():
        if line.startswith("```"):
            fenced = not fenced
            out.append("")
            continue
        if fenced:
            out.append("")
            continue
        line = re.sub(r"`[^`]*`", lambda m: " " * len(m.group()), line)
        out.append(re.sub(r"\]\([^)]*\)", lambda m: "]" + " " * (len(m.group()) - 1), line))
    return out


def tokens(text: str) -> list[tuple[int, int, int, str]]:
    """(line, start, end, token) of every number of the page's prose (line from 1; columns)."""
    out = []
    for i, line in enumerate(prose(text), 1):
        if line.startswith("#"):
            continue                                      # a heading: "## 2.1 …" is a section number
        for m in _TOKEN.finditer(line):
            t = m.group()
            if _REFERENCE.search(line[: m.start()]):
                continue
            if (not re.search(UNIT + "$", t) and not re.search(rf"[.e{SUP}]", t.replace(",", ""))
                    and " of " not in t):
                continue                                  # a bare integer: a label, not a quoted figure
            out.append((i, m.start(), m.end(), t))
    return out


def value(token: str) -> float:
    """The number a token writes (10⁻⁶ and 1,977 included), without its unit or ±."""
    t = token.replace("−", "-").replace(",", "").lstrip("±+")
    m = re.match(rf"-?10([{SUP}]+)", t)
    if m:
        return 10.0 ** int(m.group(1).translate(str.maketrans("⁰¹²³⁴⁵⁶⁷⁸⁹⁻", "0123456789-")))
    return float(re.match(r"-?(?:\d+(?:\.\d*)?|\.\d+)(?:e[-+]?\d+)?", t).group())


def digits(token: str) -> int:
    """Decimals the token is written with (its precision)."""
    t = re.match(r"[-−+±]?[\d,]*(?:\.(\d+))?", token)
    return len(t.group(1) or "") if t else 0


def printed_as(token: str, x: float) -> bool:
    """Does a printed number x read as the token? At the token's decimals; an integer or a number
    with an exponent only as itself; "±a" as a or −a."""
    v, d = value(token), digits(token)
    xs = (x, -x) if token.lstrip("−-+").startswith("±") else (x,)
    exact = d == 0 or re.search(r"e[-−+]?\d", token)
    return any((x == v) if exact else round(x, d) == v for x in xs)


# --- sources -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class Source:
    kind: str                   # code, result, study, paper, checked, given
    f: Callable | None = None
    fmt: str | Callable = ""
    why: str = ""

    def render(self, *args) -> str:
        v = self.f(*args)
        return self.fmt(v) if callable(self.fmt) else format(v, self.fmt)


def code(f, fmt=""):
    return Source("code", f, fmt)


def result(f, fmt=""):
    return Source("result", f, fmt)


def study(f, fmt=""):
    return Source("study", f, fmt)


def paper():
    return Source("paper")


def checked(test: str):
    return Source("checked", why=test)


GIVEN = ("input:", "definition:", "history:", "timing:", "reader:")


def given(why: str):
    assert why.startswith(GIVEN), why
    return Source("given", why=why)


@dataclass(frozen=True)
class Quote:
    page: str
    template: str
    sources: tuple = field(default_factory=tuple)
    until: str = ""             # a region: from ``template`` (a regular expression) to ``until``
    def pattern(self) -> re.Pattern:
        """The template as a regular expression: each {} a number (a group), {=text} that text (a
        group: a number the row is known by, still checked by its source), {*} any text within a
        table cell; any run of spaces or line breaks (the page's wrapping) as any other. A region
        is one group from its start to its end."""
        if self.until:
            return re.compile(f"({self.template}.*?{self.until})", re.S | re.M)
        pieces = re.split(r"(\{\}|\{=[^}]*\}|\{\*\})", self.template)
        slots = [x for x in pieces if x == "{}" or x.startswith("{=")]
        assert len(slots) == len(self.sources), (self.page, self.template)

        def literal(part):
            words = [re.escape(w) for w in part.split()]
            lead = r"\s+" if part[:1].isspace() else ""
            tail = r"\s+" if part[-1:].isspace() and words else ""
            return lead + r"\s+".join(words) + tail
        out = []
        for x in pieces:
            if x == "{}":
                out.append(f"({NUMBER})")
            elif x.startswith("{="):
                out.append(f"({re.escape(x[2:-1])})")
            elif x == "{*}":
                out.append(r"[^|\n]*?")
            else:
                out.append(literal(x))
        return re.compile("".join(out))

    def matches(self, text: str) -> list[re.Match]:
        return list(self.pattern().finditer(text))


def mod(name: str):
    """A kbref module, imported when a source is evaluated (the registry imports nothing of kbref)."""
    return importlib.import_module(name)


@functools.lru_cache(None)
def fixture(name: str):
    """fixtures/observations/<name>.json, loaded by kbref."""
    return mod("kbref.observations").load(ROOT / "fixtures" / "observations" / f"{name}.json")


def page_path(name: str) -> Path:
    """A page of the registry: README.md at the top, the others in docs/."""
    return ROOT / name if name == "README.md" else ROOT / "docs" / name


def q(page, template, *sources):
    return Quote(page, template, tuple(sources))


def region(page, start, until, test: str):
    """Every number from the line matching ``start`` to the one matching ``until`` (regular
    expressions), which a named test checks as a whole (a table that is a program's output)."""
    return Quote(page, start, (checked(test),), until)


# --- helpers for the sources -------------------------------------------------------------------

def rjson(name, *keys):
    def get(results):
        d = json.loads((Path(results) / name).read_text())
        for k in keys:
            d = d[k]
        return d
    return get


def rcsv(name, col, **where):
    def get(results):
        import csv
        with open(Path(results) / name, newline="") as fh:
            rows = [r for r in csv.DictReader(fh) if all(r[k] == str(v) for k, v in where.items())]
        assert rows, f"{name}: no row with {where}"
        return float(rows[0][col])
    return get


def rmd(name, regex, group=1):
    def get(results):
        m = re.search(regex, (Path(results) / name).read_text(), re.S)
        assert m, f"{name}: {regex!r} not found"
        return float(m.group(group))
    return get


def rmd_all(name, regex, reduce):
    """``reduce`` over every match of ``regex`` (group 1) in a results file."""
    def get(results):
        found = [float(x) for x in re.findall(regex, (Path(results) / name).read_text(), re.M)]
        assert found, f"{name}: {regex!r} not found"
        return reduce(found)
    return get


def sig(n):
    """Format to n significant digits, as %g does (``sig(3)(0.0945)`` → ``0.0945``)."""
    return lambda v: f"{v:.{n}g}"


def sci(n):
    """``7.3e-6`` style: n significant digits, exponent without a leading zero."""
    def f(v):
        m, e = f"{v:.{n - 1}e}".split("e")
        return f"{m}e{int(e)}"
    return f


def lens(name):
    """A conformance lens (kbref.vectors.LENSES) as {description, theta_max_deg, params}."""
    from kbref import vectors
    text, tmax, params = vectors.LENSES[name]
    return {"description": text, "theta_max_deg": tmax, "params": params}


QUOTES: list[Quote] = []


def attr(module, name, f=lambda v: v):
    """``code(attr("kbref.check", "EXACT_PX"))``: a constant of kbref, read when the test runs."""
    def get():
        import importlib
        return f(getattr(importlib.import_module(module), name))
    return get


def held(path, regex):
    """A tolerance a test file asserts (the page quotes what that test holds): ``regex``'s group 1."""
    def get():
        m = re.search(regex, (ROOT / path).read_text())
        assert m, f"{path}: {regex!r} not found"
        return float(m.group(1))
    return get


def cpp_opencv_version() -> str:
    """major.minor of the OpenCV the C++ harness is built against (its own report)."""
    from kbref.compare.peers.opencv_fisheye import OpenCVFisheyeCpp
    return ".".join(OpenCVFisheyeCpp.version().split(".")[:2])


def debian_version(package: str) -> str:
    """major.minor of an installed Debian package (dpkg-query)."""
    import subprocess
    v = subprocess.run(["dpkg-query", "-W", "-f=${Version}", package], capture_output=True, text=True, check=True).stdout
    return ".".join(re.match(r"[\d.]+", v).group().split(".")[:2])


def table2(model, camera="Cosmicar", corr="True", step4="staged"):
    return rcsv("table2.csv", "rms_px", camera=camera, model=model, centroid_correction=corr, step4=step4)


def fig6_pythagoras(results):
    """The Pythagoras ratio of fig6.md, one value when every noise level prints the same."""
    text = (Path(results) / "fig6.md").read_text()
    ratios = set(re.findall(r"^\| \d+ \| \d+ \|(?: [^|]+ \|){3} ([\d.]+) \|", text, re.M))
    assert len(ratios) == 1, ratios
    return float(ratios.pop())


def fig6_levels(results):
    return len(re.findall(r"^\| \d+ \| \d+ \|(?: [^|]+ \|){3} [\d.]+ \|", (Path(results) / "fig6.md").read_text(), re.M))


def px(fmt):
    return lambda v: f"{format(v, fmt)} px"


def deg(fmt):
    return lambda v: f"{format(v, fmt)}°"


def theta_max_deg(name):
    return lambda: lens(name)["theta_max_deg"]


def lens_range(key, f):
    """min/max over the conformance lenses of ``f(lens)``."""
    def get():
        from kbref import vectors
        vals = [f(lens(name)) for name in vectors.LENSES]
        return min(vals) if key == "min" else max(vals)
    return get


E = "kbref.compare.studies.robustness"
QUOTES += [
    q("README.md", "C++ {}),", code(lambda: cpp_opencv_version())),
    q("README.md", "holds the two to {} px and {} rad", code(held("tests/test_engine.py", r"held to (1e-12) px"), "g"),
      code(held("tests/test_engine.py", r"px and (1e-14) rad"), "g")),
    q("README.md", "≥ {} points are split", code(attr("kbref.engine", "PARALLEL_MIN"), ",")),
    q("README.md", "command line on {} and\n{} rows beside", given("input: the row counts compare/studies/stream_bench.py runs"),
      given("input: the row counts compare/studies/stream_bench.py runs")),
    q("README.md", "({} noise levels × {} trials,", code(attr("kbref.compare.paper.fig6", "NOISE_LEVELS", len)),
      code(attr("kbref.compare.paper.fig6", "TRIALS"))),
    q("README.md", "(f {} %, principal point {} px, θmax {}°, {} views)",
      code(held("compare/studies/robustness.py", r'"f x 1\.3", Nominal\(nom\.projection, nom\.focal_length_px \* 1\.(\d+)'),
           lambda v: f"±{v * 10:g}"),
      code(held("compare/studies/robustness.py", r'"pp \+(\d+),\+\d+"'), lambda v: f"±{v:g}"),
      code(held("compare/studies/robustness.py", r'"theta_max \+(\d+)"'), lambda v: f"±{v:g}"),
      code(held("compare/studies/robustness.py", r'f"(\d+) views \('), "g")),
    q("README.md", "with {} % gross outliers", code(attr(E, "OUTLIER_FRACTION", lambda v: 100 * v), ".0f")),
    q("README.md", "θ = 0…{}° and past", code(attr("kbref.compare.studies.atlas", "THETAS_DEG", max), ".0f")),
    q("README.md", "camera, a {}° fisheye;", code(lambda: 2 * lens("fisheye200mm")["theta_max_deg"], "g")),
    q("README.md", "EXACT within {} px, PASS within {} px", code(attr("kbref.check", "EXACT_PX"), "g"),
      code(attr("kbref.check", "DEFAULT_TOLERANCE_PX"), "g")),
    q("README.md", "says why {} px.", code(attr("kbref.check", "DEFAULT_TOLERANCE_PX"), "g")),
    q("README.md", "(principal point + {}:", code(attr("kbref.conversions", "COLMAP_PIXEL_OFFSET"), "g")),
    q("README.md", "(θmax from {}° to\n{}°, fields of view of {}° to {}°;",
      code(lens_range("min", lambda v: v["theta_max_deg"]), ".0f"), code(lens_range("max", lambda v: v["theta_max_deg"]), ".0f"),
      code(lens_range("min", lambda v: 2 * v["theta_max_deg"]), ".0f"),
      code(lens_range("max", lambda v: 2 * v["theta_max_deg"]), ".0f")),
    q("README.md", "at ranges {} and {} and rays\nwithin {} rad of 90°", code(attr("kbref.vectors", "EDGE_RANGES", min), "g"),
      code(attr("kbref.vectors", "EDGE_RANGES", max), "g"), code(attr("kbref.vectors", "NEAR_90_OFFSETS", max), "g")),
    q("README.md", "(δ8, p6\nand p23 within {} px; p9 {} px above,",
      result(lambda r: max(abs(table2(m)(r) - float(paper_values("TABLE2")["Cosmicar"][m])) for m in ("delta8", "p6", "p23")),
             lambda v: "0.005" if v < 0.005 else f"{v:.4f}"),
      result(lambda r: table2("p9")(r) - float(paper_values("TABLE2")["Cosmicar"]["p9"]), ".3f")),
    q("README.md", "toolbox to {} px),", result(rmd_all("toolbox_parity.md", r"^\| centroid_\w+ [^|]*\| ([\d.e+-]+) px", max),
                                                 lambda v: sci(1)(float(f"{v:.0e}") if f"{v:.0e}"[0] != "0" else v))),
    q("README.md", "(centroid bias\n{} px against the paper's {} px for", result(rjson("centroid_bias.json", "rms_bias_px"), ".2f"),
      paper()),
    q("README.md", "check at\n{} on all {} noise levels", result(fig6_pythagoras, ".3f"), result(fig6_levels)),
    q("README.md", "({} against {} px)", result(table2("p9"), ".4f"), result(table2("delta8"), ".4f")),
    q("README.md", "(`python3-mrcal` {})", code(lambda: debian_version("python3-mrcal"))),
    q("README.md", "pinned to {}.0.84: later", code(held("Makefile", r"opencv-contrib-python-headless==(\d+\.\d+)\.0\.84"), ".2f")),
    q("README.md", "QR took {} s of a {} s p23 fit, and scipy's sparse `trf`/`lsmr` took {} s without",
      given("timing: measured once when the solver was chosen, not re-run"),
      given("timing: measured once when the solver was chosen, not re-run"),
      given("timing: measured once when the solver was chosen, not re-run")),
    q("README.md", "converges in about {} s.", given("timing: make bench measures it now (results/bench_scaling.md)")),
    q("README.md", "the sweep was\n{} % slower", given("timing: measured once when the thread setting was chosen")),
]


def paper_values(name):
    from kbref.compare.common import paper_values as pv
    return getattr(pv, name)


def paper_strings() -> set[str]:
    """Every number the paper prints, as printed (compare/common/paper_values.py, Table 1 in kbref.fits)."""
    from kbref import fits
    from kbref.compare.common import paper_values as pv
    out = set()

    def walk(x):
        if isinstance(x, dict):
            for v in x.values():
                walk(v)
        elif isinstance(x, (list, tuple)):
            for v in x:
                walk(v)
        elif isinstance(x, str):
            out.add(x)
        elif isinstance(x, float):
            out.add(repr(x))
    for name in dir(pv):
        if name.isupper():
            walk(getattr(pv, name))
    walk(fits.TABLE1_PAPER)
    return out


def bare(written: str) -> str:
    return written.replace("−", "-").lstrip("±+")


def same(written: str, rendered: str) -> bool:
    """The page writes what the source renders: equal numbers (1e-9 and 1e-09 alike; the
    rendering's format is where the rounding is decided)."""
    try:
        return value(written) == value(rendered)
    except (AttributeError, ValueError):
        return written == rendered

QUOTES += [
    q("README.md", "10, 50 and {} views and {} rows only", code(attr("kbref.compare.studies.scaling", "QUICK_VIEWS", max)),
      given("input: compare/studies/stream_bench.py's --rows under QUICK=1 (the Makefile)")),
]


def corrected(model, corr="True", step4="staged", camera="Cosmicar"):
    return result(table2(model, camera, corr, step4), ".4f")


def table3(camera, model, step4="staged"):
    return rcsv("table3.csv", "rms_px", camera=camera, model=model, step4=step4)


def backward(name, camera, col):
    return rcsv(name, col, camera=camera)


def comparison(camera_file, model, col="rms_px"):
    return rcsv(f"comparison_{camera_file}.csv", col, model=model)


def golden_log(name, regex):
    """A figure of the authors' toolbox's own run log (fixtures/golden/kannala_toolbox)."""
    def get():
        m = re.search(regex, (ROOT / "fixtures" / "golden" / "kannala_toolbox" / name).read_text())
        assert m, f"{name}: {regex!r}"
        return float(m.group(1))
    return get


def golden_rms(name):
    """The circle RMS of a toolbox result file (line 2, column 2: rms_circleerr; README of the goldens)."""
    from kbref.compare.peers.octave_toolbox import golden_result_lines
    return golden_result_lines(name)[1][1]


@functools.lru_cache(None)
def synthfish_p23_both_ways():
    """kbref's p23 with the centroid correction on the toolbox's synthetic fisheye, staged and as
    printed: the RMS when the two agree to the 6 decimals the page prints (else NaN, which no page
    number equals)."""
    from kbref import calibration
    from kbref.compare.peers.octave_toolbox import golden_observations
    obs = golden_observations("synthfish")
    a, b = (calibration.calibrate(obs, "p23", centroid_correction=True, step4=s).rms_px for s in ("staged", "paper"))
    return a if round(a, 6) == round(b, 6) else float("nan")


def fig6_level(level, column):
    """A mean of fig6.md's table at one noise level: column 0 measurement, 1 residual, 2 estimation."""
    def get(results):
        text = (Path(results) / "fig6.md").read_text()
        m = re.search(rf"^\| {level} \| \d+ \| ([\d.]+) [^|]*\| ([\d.]+) [^|]*\| ([\d.]+) ", text, re.M)
        assert m, f"fig6.md: no row for noise level {level}"
        return float(m.group(column + 1))
    return get


def fig6_count(results, what):
    import csv
    with open(Path(results) / "fig6.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    if what == "trials":
        return len(rows)
    if what == "converged":
        return sum(r["converged"] == "True" for r in rows)
    return sum(int(r["misidentified"]) for r in rows)


def noise_free(which, key):
    return rjson("centroid_bias.json", "noise_free_calibration", which, key)


def rendering(key):
    return rjson("centroid_bias.json", "rendering", key)


def bound(digits=1):
    """'under X' / 'up to X': the measured value rounded up to ``digits`` significant digits."""
    def f(v):
        import math
        e = math.floor(math.log10(v)) - (digits - 1)
        m = math.ceil(v / 10 ** e - 1e-9)
        if m >= 10 ** digits:
            m, e = m // 10, e + 1
        return f"{m / 10 ** (digits - 1):g}e{e + digits - 1}"
    return f


T2 = "kbref.compare.paper.table2"


def restart(model, what):
    """From results/table2_restarts.json: how many of a model's restarts returned its fit's RMS
    ("same"), their largest distance from it ("spread"), how many stopped
    higher ("higher") and the lowest of those ("higher_rms"); none may go lower."""
    def f(results):
        import numpy as np
        s = rjson("table2_restarts.json", model)(results)
        d, same, lower, higher = mod("kbref.compare.common.experiments").restart_classes(s)
        assert not lower.any(), f"a {model} restart went below its fit"
        rms = np.array(s["rms_px"])
        return {"same": int(same.sum()), "spread": float(np.abs(d[same]).max()), "higher": int(higher.sum()),
                "higher_rms": float(rms[higher].min()) if higher.any() else float("nan")}[what]
    return f


def under(f, limit):
    """A bound the page states ("by less than X"): renders as X while the measured value is below
    it, and as the measured value (which then differs from the page) when it is not. ``f`` takes
    what its source passes (nothing for ``study``, the results folder for ``result``)."""
    def g(*args):
        v = f(*args)
        return format(limit, "g") if v < limit else format(v, ".3g")
    return g


#: The quadrature the default K of Eq. (19)'s Green form is checked against.
QUADRATURE_REFERENCE = 512


@functools.lru_cache(None)
def quadrature_gap_px():
    """Largest change of a predicted centroid (Eq. 19) on Cosmicar at kbref's p9 when the boundary
    samples go from kbref.prediction.BOUNDARY_SAMPLES to QUADRATURE_REFERENCE."""
    import numpy as np
    from kbref import calibration, prediction
    obs = fixture("heikkila-cosmicar")
    c = calibration.calibrate(obs, "p9")
    m = [prediction.predict(c.spec, c.vector, c.pose_pairs, prediction.problem_from(obs, True, K))
         for K in (prediction.BOUNDARY_SAMPLES, QUADRATURE_REFERENCE)]
    return max(float(np.abs(a - b).max()) for a, b in zip(*m))


F6 = "kbref.compare.paper.fig6"
S5 = "section5.md"
QUOTES += [
    # 5.1, the Cosmicar table
    q(S5, "| paper | {} | {} | {} | {} |", paper(), paper(), paper(), paper()),
    q(S5, "| kbref, centroid correction (Eq. 19) | {} | {} | {} | {} |", *(corrected(m) for m in ("delta8", "p6", "p9", "p23"))),
    q(S5, "| kbref, no correction | {} | {} | {} | {} |", *(corrected(m, "False") for m in ("delta8", "p6", "p9", "p23"))),
    q(S5, "(one LM run from Steps 1–3), correction | {} | {} | {} | {} |",
      *(corrected(m, step4="paper") for m in ("delta8", "p6", "p9", "p23"))),
    q(S5, "none of the four agrees: δ8 {} (paper {}),\np6 {} ({}), p9 {} ({}), p23 {} ({}).",
      corrected("delta8"), paper(), corrected("p6"), paper(), corrected("p9"), paper(), corrected("p23"), paper()),
    q(S5, "below δ8 ({} against {}), kbref has p9 above ({} against {}).", paper(), paper(), corrected("p9"), corrected("delta8")),
    q(S5, "p9 stays {} px above the paper.", result(lambda r: table2("p9")(r) - float(paper_values("TABLE2")["Cosmicar"]["p9"]), ".3f")),
    q(S5, "(k2…k5 ± {}, mu/mv ± {} %, u0/v0 ± {} px, uniform", code(attr(T2, "RESTART_BOUNDS", lambda b: b["k"]), "g"),
      code(attr(T2, "RESTART_BOUNDS", lambda b: 100 * b["mu_mv_relative"]), "g"),
      code(attr(T2, "RESTART_BOUNDS", lambda b: b["u0_v0_px"]), "g")),
    q(S5, "all {} p6 and all {} p9 restarts return\n  their fit's RMS (p9 {} px) to better than {} px; {} of {} p23 restarts return {} px,\n"
          "  {} stop at a higher minimum ({} px); none goes below its fit.",
      result(restart("p6", "same")), result(restart("p9", "same")), result(table2("p9"), ".6f"),
      result(under(lambda r: max(restart(m, "spread")(r) for m in ("p6", "p9", "p23")), 1e-9)),
      result(restart("p23", "same")), code(attr(T2, "RESTARTS")), result(table2("p23"), ".6f"), result(restart("p23", "higher")),
      result(restart("p23", "higher_rms"), ".6f")),
    q(S5, "exactly X = 0 instead of {} mm changes nothing;", given("history: plane B's offset in Heikkilä's file, tried 2026-12-13")),
    q(S5, "(at kbref's p9, K = {} vs {} boundary samples move no centroid by {} px).",
      code(attr("kbref.prediction", "BOUNDARY_SAMPLES")), code(lambda: QUADRATURE_REFERENCE),
      study(under(quadrature_gap_px, 1e-12))),
    q(S5, "(Cosmicar p9 {} px\nboth ways, p23 {} px both ways; the differences are in `results/table2.md`)",
      result(lambda r: table2("p9", step4="paper")(r) if table2("p9", step4="paper")(r) == table2("p9")(r) else -1, ".6f"),
      result(lambda r: table2("p23", step4="paper")(r) if table2("p23", step4="paper")(r) == table2("p23")(r) else -1, ".6f")),
    q(S5, "(p23\n{} px both ways; the toolbox's own stage 2: {})", study(synthfish_p23_both_ways, ".6f"),
      code(lambda: golden_rms("calib_synthfish_stage2_tight.txt"), ".5f")),
]


def observed_points(name):
    """Points (circles) of a fixture of fixtures/observations."""
    def get():
        obs = fixture(name)
        return sum(len(v.image_points) for v in obs.views)
    return get


def rtext(name, regex, group=1):
    """A number in a results file's text (``regex``'s group)."""
    def get(results):
        m = re.search(regex, (Path(results) / name).read_text(), re.S | re.M)
        assert m, f"{name}: {regex!r} not found"
        return float(m.group(group))
    return get


def opencv_equals_p9(results):
    """|OpenCV fisheye − kbref p9| RMS on JY left and right (comparison_*.csv, 6 decimals)."""
    return max(abs(comparison(c, "OpenCV fisheye (KB4)")(results) - comparison(c, "kbref p9")(results))
               for c in ("opencv-jy-left", "opencv-jy-right"))


@functools.lru_cache(None)
def section53_reach_deg():
    """The largest θ reached by the circles wholly inside Section 5.3's images (their edges, 64
    points each; compare/paper/fig6.py's ``visible``)."""
    import numpy as np
    from kbref import forward, geometry
    from kbref.compare.common import section53 as S
    from kbref.compare.paper import fig6
    p, _ = S.load_truth()
    X = S.target()
    out = 0.0
    for w, t in S.poses():
        vis = fig6.visible(p, (w, t), X)
        a = np.linspace(0.0, 2 * np.pi, 64, endpoint=False)
        ring = S.RADIUS * np.stack([np.cos(a), np.sin(a), 0 * a], -1)
        Xc = (X[vis][:, None, :] + ring[None]).reshape(-1, 3) @ geometry.rotation_matrix(np.asarray(w)).T + t
        out = max(out, float(np.degrees(forward.directions(Xc)[0]).max()))
    return out


def section53_default(name):
    import inspect
    from kbref.compare.common import section53 as S
    return lambda: inspect.signature(S.poses).parameters[name].default


S53 = "kbref.compare.common.section53"
REND = "rendering error: compare/paper/fig6.py, reported in results/fig6.md"
QUOTES += [
    q(S5, "The fixture has {} circles", code(observed_points("heikkila-cosmicar"))),
    q(S5, "({} circles here, 512 in", code(observed_points("heikkila-cosmicar"))),
    q(S5, "does not: p23 {} against {} px (JY left), {} against {} (JY right),\n{} against {} (BabelCalib OV);",
      *(result(table3(c, "p23", s), ".6f") for c in ("OpenCV JY left", "OpenCV JY right", "BabelCalib OV") for s in ("paper", "staged"))),
    q(S5, "(errata E7: σ = {} %, NOT IN PAPER)", code(attr("kbref.models", "ASPECT_SIGMA", lambda v: 100 * v), "g")),
    q(S5, "slid to mu/mv = {} at {} px.", given("history: JY right's staged p23 before the prior of E7 (session 6)"),
      given("history: JY right's staged p23 before the prior of E7 (session 6)")),
    q(S5, "page quoted {} px for the zero start", given("history: what an earlier version of this page printed")),
    q(S5, "field of view (θ ≤ {}°,", result(rtext("table2.md", r"Cosmicar: max [^\n]*?θ ≤ ([\d.]+)°"), ".1f")),
    q(S5, "control points cover) is {} px, below the paper's {} px, and {} px",
      result(backward("backward_error_table2.csv", "Cosmicar", "max_displacement_px"), sci(2)), paper(),
      result(backward("backward_error_table2.csv", "Cosmicar", "hull_max_displacement_px"), sci(2))),
    q(S5, "reported {} px: that came from {} pixels at", given("history: what an earlier version of this page printed"),
      result(rtext("table2.md", r"Cosmicar: max [^\n]*?; (\d+) pixels at the field's edge"))),
    q(S5, "each circle is represented by {} boundary samples", code(attr("kbref.prediction", "BOUNDARY_SAMPLES"))),
    q(S5, "{} vs {} samples differ by < {} px), so every evaluation projects {}× more points.",
      code(attr("kbref.prediction", "BOUNDARY_SAMPLES")), code(lambda: QUADRATURE_REFERENCE),
      study(under(quadrature_gap_px, 1e-12)), code(attr("kbref.prediction", "BOUNDARY_SAMPLES"))),
    q(S5, "p9 {} s\nwith the correction against {} s without; p23 {} s against {} s.",
      *(given("timing: measured 2026-12-24 on this machine (2 cores); make bench times the calibrations now") for _ in range(4))),
    q(S5, "refinement took {} s for {} iterations on its {}-circle synthetic set",
      code(golden_log("calib_synthfish_stage2_log_tight.txt", r"\(([\d.]+)s\)"), ".0f"),
      code(golden_log("calib_synthfish_stage2_log_tight.txt", r"iters=(\d+)")),
      code(golden_log("calib_synthfish_stage2_log_tight.txt", r" m=(\d+)"), lambda v: f"{v / 2:.0f}")),
    q(S5, "JY left {} / {}, JY right {} / {}, BabelCalib OV {} / {} (held-out\n{} / {} on",
      *(result(table3(c, m), ".3f") for c in ("OpenCV JY left", "OpenCV JY right", "BabelCalib OV") for m in ("p9", "p23")),
      result(comparison("babelcalib-ov", "kbref p9", "heldout_rms_px"), ".3f"),
      result(comparison("babelcalib-ov", "kbref p23", "heldout_rms_px"), ".3f")),
    q(S5, "minimum to the {} px that `results/comparison_*.csv` prints on JY", result(opencv_equals_p9, lambda v: "1e-6" if v <= 1e-6 else f"{v:g}")),
    q(S5, "without it: {}, {}\nor {} px as a reader measured them", given("reader: a reader's runs for issue #32"),
      given("reader: a reader's runs for issue #32"), given("reader: a reader's runs for issue #32")),
    q(S5, "fits best ({} px on JY\nleft)", result(comparison("opencv-jy-left", "mrcal SPLINED_STEREOGRAPHIC_order=3_Nx=16_Ny=10_fov_x_deg=142"), ".3f")),
    q(S5, "On JY\nright it is {} px over the field and {} px inside the hull.",
      result(backward("backward_error.csv", "OpenCV JY right", "max_displacement_px"), sci(2)),
      result(backward("backward_error.csv", "OpenCV JY right", "hull_max_displacement_px"), sci(2))),
    q(S5, "Earlier versions reported\n{} px there", given("history: what an earlier version of this page printed")),
    q(S5, "(errata E7; mu/mv = {}, i3 = −j4 = {})", given("history: JY right's staged p23 before the prior of E7 (session 6)"),
      given("history: JY right's staged p23 before the prior of E7 (session 6)")),
    # 5.3
    q(S5, "pixel scale halved and moved into a {}×480 frame", code(attr(S53, "IMAGE_SIZE", lambda v: v[0]))),
    q(S5, "**Scene**: {} × {} circles of radius {} mm, {} mm apart, on a {} m × {} m plane; {} views at\n{} m",
      code(attr(S53, "GRID", lambda v: v[0])), code(attr(S53, "GRID", lambda v: v[1])),
      code(attr(S53, "RADIUS", lambda v: 1000 * v), ".0f"), code(attr(S53, "SPACING", lambda v: 1000 * v), ".0f"),
      code(lambda: mod(S53).GRID[0] * mod(S53).SPACING, "g"),
      code(lambda: mod(S53).GRID[1] * mod(S53).SPACING, "g"),
      code(lambda: len(mod(S53).poses())), code(section53_default("distance"), "g")),
    q(S5, "(centre directions 0°, {}° and {}–{}°, planes turned {}–{}°)", *(given("input: compare/common/section53.py, poses()")
                                                                          for _ in range(5))),
    q(S5, "{} circles wholly inside\nthe images (paper: 680), up to θ ≈ {}°.", result(rjson("centroid_bias.json", "n_circles")),
      study(section53_reach_deg, ".0f")),
    q(S5, "Gaussian blur σ = {} px,", code(held("compare/paper/fig6.py", r"synthetic\.ideal_image\(f, ([\d.]+), FG, BG\)"), "g")),
    q(S5, "fixed threshold {},", code(attr(F6, "THRESHOLD"), "g")),
    q(S5, "regions under {} px or touching", code(attr(F6, "MIN_AREA"))),
    q(S5, "(true centre + uniform {} px,", code(attr(F6, "CLICK_ERROR_PX"), lambda v: f"±{v:g}")),
    q(S5, "with a gate of {} × the local grid spacing", code(lambda: inspect_default("kbref.synthetic", "identify_circles", "gate"), "g")),
    q(S5, "(a detection more than {} px from its circle's true", code(held("compare/paper/fig6.py", r"axis=1\) > ([\d.]+)\)\)"), "g")),
    q(S5, "images the relaxed start alone ends at RMS {} px with u0 {} px off, above the\ntruth's own cost ({} px), i.e. in a "
          "local minimum; the zero start reaches {} px,",
      result(noise_free("relaxed_start_alone", "rms_residual_px"), ".4f"),
      result(noise_free("relaxed_start_alone", "u0_minus_truth"), lambda v: f"{abs(v):.1f}"),
      result(noise_free("with_correction", "rms_measurement_px"), ".4f"), result(noise_free("with_correction", "rms_residual_px"), ".4f")),
    q(S5, "differs by\nunder {} px in centroid; K = 16 vs 512 boundary samples by {} px.",
      result(rendering("renderer_vs_exact_subsamples_centroid_max_px"), bound()), result(rendering("eq19_K16_vs_K512_max_px"), sci(1))),
    q(S5, "contributes up to {} px,", result(rendering("pixel_discretisation_max_px"), bound())),
    q(S5, "**Bias**: {} px RMS (largest {} px) over {} circles, against the paper's {} px",
      result(rjson("centroid_bias.json", "rms_bias_px"), ".3f"), result(rjson("centroid_bias.json", "max_bias_px"), ".3f"),
      result(rjson("centroid_bias.json", "n_circles")), paper()),
    q(S5, "correction leaves residual {} px ({} with it), estimation error {} px ({}), and\na camera up to {} px off over the image ({}).",
      result(noise_free("without_correction", "rms_residual_px"), ".3f"), result(noise_free("with_correction", "rms_residual_px"), ".3f"),
      result(noise_free("without_correction", "rms_estimation_px"), ".3f"), result(noise_free("with_correction", "rms_estimation_px"), ".3f"),
      result(noise_free("without_correction", "field_error_max_px"), ".2f"), result(noise_free("with_correction", "field_error_max_px"), ".2f")),
    q(S5, "measurement error {} px at σ = 0 rising to {} px at σ = 15, residual\n{} → {} px, estimation error {} → {} px;",
      result(fig6_level(0, 0), ".3f"), result(fig6_level(15, 0), ".3f"), result(fig6_level(0, 1), ".3f"),
      result(fig6_level(15, 1), ".3f"), result(fig6_level(0, 2), ".3f"), result(fig6_level(15, 2), ".3f")),
    q(S5, "= {} at every level (all {} trials converged, no point misidentified)", result(fig6_pythagoras, ".3f"),
      result(lambda r: fig6_count(r, "converged") if fig6_count(r, "converged") == fig6_count(r, "trials") and
             fig6_count(r, "misidentified") == 0 else -1)),
    q(S5, "centroids of\n~{}-pixel blobs", given("history: the blob size, read off the rendered images 2026-12-13")),
    q(S5, "σ = 15 gray levels moves them by only\n~{} px.",
      result(lambda r: (fig6_level(15, 0)(r) ** 2 - fig6_level(0, 0)(r) ** 2) ** 0.5, ".2f")),
]


def inspect_default(module, function, name):
    import importlib
    import inspect
    return inspect.signature(getattr(importlib.import_module(module), function)).parameters[name].default


def calfile(camera, name, *keys):
    """A field of a calibration ``make tables`` wrote (results/calibrations/<camera>/<name>.json)."""
    return rjson(f"calibrations/{camera}/{name}.json", *keys)


def aspect(camera, name):
    def get(results):
        p = calfile(camera, name, "params")(results)
        return p["mu"] / p["mv"]
    return get


@functools.lru_cache(None)
def jy_right_as_printed():
    """E7's valley: p23 with Step 4 as the paper prints it, and p9, on all 34 views of OpenCV's JY
    right (``kbref calibrate --step4 paper``): aspect, (i3, j4), how close l(θ)/r(θ) and m(θ)/r(θ)
    stay to their values at the axis over the data's θ, the RMS and Eq. (16)'s error."""
    import numpy as np
    from kbref import asymmetric, calibration, radial
    obs = fixture("opencv-jy-right")
    c = calibration.calibrate(obs, "p23", step4="paper")
    p, q = c.params, c.camera
    th = np.linspace(1e-3, c.theta_data_max, 500)
    r = radial.r_of_theta(th, q.k)                                     # Eq. (6); l(θ), m(θ) of Eqs. (8)-(9)
    ratio = max(float(np.abs(asymmetric.poly(th, q.l) / r / (q.l[0] / q.k[0]) - 1).max()),
                float(np.abs(asymmetric.poly(th, q.m) / r / (q.m[0] / q.k[0]) - 1).max()))
    p9 = calibration.calibrate(obs, "p9")
    return {"aspect": p["mu"] / p["mv"], "i3": p["i3"], "j4": p["j4"], "ratio_pct": 100 * ratio, "rms": c.rms_px,
            "p9_rms": p9.rms_px, "hull": c.backward_error_px["hull"]["max_px"],
            "field": c.backward_error_px["field"]["max_px"]}


def fish6_fallback_root():
    """√(−k1/k2) of the toolbox's golden fish6 camera: the θ its backward model returns at the principal point."""
    from tests.conftest import load_golden
    k1, k2 = load_golden("param_fish6.txt")[0][:2]
    return (-k1 / k2) ** 0.5


def e7(key, f=lambda v: v):
    return lambda: f(jy_right_as_printed()[key])


ER = "errata.md"
JYR = "opencv-jy-right"
QUOTES += [
    q(ER, "relaxed start took {} evaluations in a stale gauge", given("history: measured when the gauge re-choice was added (session 5)")),
    q(ER, "point for {} parameters, and for p6 with k2 < 0 returns θ = √(−k1/k2) ≈ {} rad",
      code(attr("kbref.params", "N_PARAMS")),
      code(fish6_fallback_root, ".2f")),
    q(ER, "p23 is presented as having {} parameters", code(attr("kbref.params", "N_PARAMS"))),
    q(ER, "it does: mu/mv = {} (pixels {} times as\ntall as wide), i3 = −j4 = {}, l/r and m/r within {} % of 1, training RMS "
          "{} px against\n{} px for p9.",
      study(e7("aspect"), ".2f"), study(e7("aspect", lambda v: 1 / v), ".1f"),
      study(lambda: jy_right_as_printed()["i3"] if round(jy_right_as_printed()["i3"], 2) == round(-jy_right_as_printed()["j4"], 2)
            else float("nan"), ".2f"),
      study(e7("ratio_pct"), ".1f"), study(e7("rms"), ".4f"), study(e7("p9_rms"), ".4f")),
    q(ER, "is then wrong by up to {} px inside the control points'\nconvex hull and {} px over the field",
      study(e7("hull"), ".1f"), study(e7("field"), ".1f")),
    q(ER, "deviation {} %, one residual row (ε/{})·σ̂", code(attr("kbref.models", "ASPECT_SIGMA", lambda v: 100 * v), "g"),
      code(attr("kbref.models", "ASPECT_SIGMA"), "g")),
    q(ER, "cost held-out accuracy ({} px against {} px\nuntied)", given("history: the hard constraint ε = 0, tried and rejected in session 6"),
      given("history: the same split without any tie, session 6 (kbref.models.ASPECT_SIGMA's comment has today's sweep)")),
    q(ER, "σ = {} % was chosen by held-out RMS", code(attr("kbref.models", "ASPECT_SIGMA", lambda v: 100 * v), "g")),
    q(ER, "p23 then has mu/mv = {}\n(p9: {}) at RMS {} px and held-out RMS {} px (Step 4 as printed on the same views:\n{} px; "
          "p9 {} / {} px), and Eq. (16) is exact to {} px inside the",
      result(aspect(JYR, "p23_train"), ".4f"), result(aspect(JYR, "p9_train"), ".4f"),
      result(comparison(JYR, "kbref p23"), ".6f"), result(comparison(JYR, "kbref p23", "heldout_rms_px"), ".6f"),
      result(table3("OpenCV JY right", "p23", "paper"), ".6f"),
      result(comparison(JYR, "kbref p9"), ".6f"), result(comparison(JYR, "kbref p9", "heldout_rms_px"), ".6f"),
      result(calfile(JYR, "p23_train", "backward_error_px", "hull", "max_px"), sci(2))),
    q(ER, "correlations\nof {}, an affine σ above {} % of the focal length,", code(attr("kbref.result", "CORR_LIMIT"), lambda v: f"±{v:g}"),
      code(attr("kbref.result", "AFFINE_SIGMA_REL", lambda v: 100 * v), "g")),
    q(ER, "moved more than\n{}σ from its p9 stage's (Pulnix: u0 {} ± {} against p9's {} ± {};",
      code(attr("kbref.result", "STAGE_MOVE_SIGMA"), "g"),
      result(calfile("heikkila-pulnix", "p23", "params", "u0"), ".0f"), result(calfile("heikkila-pulnix", "p23", "param_std", "u0"), ".0f"),
      result(calfile("heikkila-pulnix", "p9", "params", "u0"), ".0f"), result(calfile("heikkila-pulnix", "p9", "param_std", "u0"), ".1f")),
]

QUOTES += [
    q(ER, "on a narrow lens seen in {} views,", code(lambda: len(fixture("heikkila-pulnix").views))),
    q(ER, "caps the fit\ninterval at {}°", code(attr("kbref.fits", "PERSPECTIVE_FIT_MAX_DEG"), "g")),
    q(ER, "projected centers of the original circles was {} pixels\", for its fisheye camera and {} views.", paper(), paper()),
    q(ER, "so {} px cannot be reproduced exactly.\nkbref's set-up gives {} px RMS (largest {} px) over {} circles.", paper(),
      result(rjson("centroid_bias.json", "rms_bias_px"), ".3f"), result(rjson("centroid_bias.json", "max_bias_px"), ".3f"),
      result(rjson("centroid_bias.json", "n_circles"))),
    q(ER, "(OpenCV's JY fisheye, scaled to\n{}×480)", code(attr(S53, "IMAGE_SIZE", lambda v: v[0]))),
    q(ER, "and not tuned toward {} px.", paper()),
    q(ER, "(noise-free images: residual {} against\n{} px, estimation error {} against {} px, largest error over the image {} "
          "against\n{} px, mu {} px off;",
      result(noise_free("without_correction", "rms_residual_px"), ".3f"), result(noise_free("with_correction", "rms_residual_px"), ".3f"),
      result(noise_free("without_correction", "rms_estimation_px"), ".3f"), result(noise_free("with_correction", "rms_estimation_px"), ".3f"),
      result(noise_free("without_correction", "field_error_max_px"), ".2f"), result(noise_free("with_correction", "field_error_max_px"), ".2f"),
      result(noise_free("without_correction", "mu_minus_truth"), ".1f")),
    q(ER, "varied between 0 and {} pixels\"", paper()),
    q(ER, "a positional noise\nof {} pixels would give", paper()),
    q(ER, "the RMS measurement error at σ = 15 is {} px", result(fig6_level(15, 0), ".3f")),
    q(ER, "(a wall beside the camera at t_z = {} seen up to θ ≈ {}°:",
      given("input: the wall of tests/test_calibration.py::test_paper_step3_sign_rule_fails_when_the_target_origin_is_behind_the_camera"),
      given("input: that wall's farthest point, (0.5, 0, −0.2): θ = 90° + atan(0.2/0.5); the test asserts θ > 100°")),
]


def views(name):
    return lambda: len(fixture(name).views)


def robustness_rate(tool):
    """(successes, starts) of one tool in robustness.md's success-rate line."""
    def get(results):
        text = (Path(results) / "robustness.md").read_text()
        m = re.search(rf"{re.escape(tool)} \d+ % \((\d+)/(\d+)\)", text)
        assert m, f"robustness.md: no success rate for {tool}"
        return int(m.group(1)), int(m.group(2))
    return get


def robustness_flips(tool):
    def get(results):
        m = re.search(rf"{re.escape(tool)} (\d+)/(\d+)", (Path(results) / "robustness.md").read_text().split("flip when")[1])
        assert m, f"robustness.md: no flip count for {tool}"
        return int(m.group(1))
    return get


def robustness_failures(tool):
    """RMS of a tool's failed perturbed starts (init_robustness.csv)."""
    def get(results):
        import csv
        with open(Path(results) / "init_robustness.csv", newline="") as fh:
            return [float(r["rms_px"]) for r in csv.DictReader(fh)
                    if r["tool"] == tool and r["perturbation"] != "baseline" and r["success"] == "0"]
    return get


@functools.lru_cache(None)
def jy_left_p9_point():
    """kbref p9 on all of JY left, projecting (0.4, −0.3, 0.5): the pixel docs/from-opencv.md prints."""
    import numpy as np
    from kbref import calibration, compute, params as P
    c = calibration.calibrate(fixture("opencv-jy-left"), "p9")
    return compute.project(np.array([[0.4, -0.3, 0.5]]), P.Params.from_dict(c.params))[0]


def mrcal_pixel_on_the_page():
    """The pixel mrcal prints in docs/from-mrcal.md's transcript (a checked line: tests/doc_transcripts.py)."""
    from tests.doc_transcripts import transcripts
    for cmd, _, out in transcripts(ROOT / "docs" / "from-mrcal.md"):
        if "mrcal.project" in cmd:
            return [float(x) for x in out[-1].strip("[]").split()]
    raise AssertionError("from-mrcal.md: no mrcal.project command")


FM, FO, RB = "from-mrcal.md", "from-opencv.md", "kbref.compare.studies.robustness"
CV_R, CV_N = "OpenCV fisheye + RECOMPUTE_EXTRINSIC", "OpenCV fisheye (no RECOMPUTE_EXTRINSIC)"
SPLINED = "mrcal SPLINED_STEREOGRAPHIC_order=3_Nx=16_Ny=10_fov_x_deg=142"
QUOTES += [
    q(FM, "On OpenCV's JY left ({} views, the", code(views("opencv-jy-left"))),
    *(q(FM, f"| {label} | {{}} | {{}} |", result(comparison("opencv-jy-left", model), ".4f"),
        result(comparison("opencv-jy-left", model, "heldout_rms_px"), ".4f"))
      for label, model in (("9 (8 free)", "kbref p9"), ("| kbref p23 | 23", "kbref p23"), ("| mrcal OPENCV8 | 12", "mrcal OPENCV8"),
                           ("324", SPLINED))),
    q(FM, "its baseline fit has ended at {}, {} and {} px for data that\ndiffer by {} px;",
      *(given("history: mrcal OPENCV8's baseline on the synthetic fisheye in three runs of session 4 (results/robustness.md now)")
        for _ in range(3)),
      given("history: the data's difference between those runs")),
    q(FM, "when the data move by {} px.)", code(attr(RB, "JITTER_PX"), "g")),
    q(FM, "with {} parameters", given("definition: mrcal's splined model, 16 × 10 knots × 2 (mrcal's documentation), + 4")),
    q(FM, "(θ ≤ {}°) kbref p23 and the mrcal model", result(rtext("comparison.md", r"JY left: kbref p23 vs mrcal OPENCV8[^\n]*?θ ≤ ([\d.]+)°"), ".1f")),
    q(FM, "differ by {} px in the median and {} px at most, against a predicted σ of {} px",
      result(rtext("comparison.md", r"JY left: kbref p23 vs mrcal OPENCV8[^\n]*?median ([\d.]+) px"), ".3f"),
      result(rtext("comparison.md", r"JY left: kbref p23 vs mrcal OPENCV8[^\n]*?max ([\d.]+) px"), ".2f"),
      result(rtext("comparison.md", r"JY left: kbref p23 vs mrcal OPENCV8[^\n]*?RMS ([\d.]+) px for kbref p23"), ".2f")),
    q(FM, "the 9 or {} parameters of Kannala–Brandt", code(attr("kbref.params", "N_PARAMS"))),
    q(FM, "the medians are {} px for kbref p9 and {} px for", result(rcsv("uncertainty_maps.csv", "median_std_px", camera="opencv-jy-left",
                                                                        model="kbref p9"), ".2f"),
      result(rcsv("uncertainty_maps.csv", "median_std_px", camera="opencv-jy-left", model="mrcal splined"), ".2f")),
    q(FM, "kbref's pixel for that point is ({}, {})", study(lambda: jy_left_p9_point()[0], ".4f"), study(lambda: jy_left_p9_point()[1], ".4f")),
    q(FM, "exported model is {} px away here", study(lambda: float(sum((a - b) ** 2 for a, b in zip(jy_left_p9_point(),
                                                                                                 mrcal_pixel_on_the_page())) ** 0.5), ".3f")),
    q(FM, "the {}° BabelCalib lens with 9 or {} parameters", given("definition: BabelCalib's OV lens (fixtures/real/babelcalib-ov-plane/PROVENANCE.md)"),
      code(attr("kbref.params", "N_PARAMS"))),
    q(FO, "cx, cy\n+ {}).", code(attr("kbref.conversions", "COLMAP_PIXEL_OFFSET"), "g")),
    q(FO, "(k1 = {} mm, mu = {} px/mm)", code(lambda: lens("wideangle")["params"]["k1"], "g"),
      code(lambda: lens("wideangle")["params"]["mu"], "g")),
    q(FO, "holds the two within\n{} px, the EXACT grade", code(held("tests/test_opencv_parity.py", r"<= (1e-9)\s+# the issue's parity"), "g")),
    q(FO, "reaches the same RMS, {} px, to 6 decimals",
      result(lambda r: comparison("opencv-jy-left", "kbref p9")(r) if comparison("opencv-jy-left", "kbref p9")(r) ==
             comparison("opencv-jy-left", "OpenCV fisheye (KB4)")(r) else float("nan"), ".6f")),
    q(FO, "kbref projects and back-projects {}° and {}°\nlenses.", code(lambda: 2 * lens("fisheye190")["theta_max_deg"], "g"),
      code(lambda: 2 * lens("fisheye200mm")["theta_max_deg"], "g")),
    q(FO, "minimum in {} of {} cases with", result(lambda r: robustness_rate(CV_R)(r)[0]), result(lambda r: robustness_rate(CV_R)(r)[1])),
    q(FO, "image points move by {} px, so", code(attr(RB, "JITTER_PX"), "g")),
    q(FO, "and {} of {} without it\n(ending {} to {} px off, silently); kbref in {} of {}, none flipping.",
      result(lambda r: robustness_rate(CV_N)(r)[0]), result(lambda r: robustness_rate(CV_N)(r)[1]),
      result(lambda r: min(robustness_failures(CV_N)(r)), lambda v: f"{int(v)}"),
      result(lambda r: max(robustness_failures(CV_N)(r)), lambda v: f"{round(v, -2):.0f}"),
      result(lambda r: robustness_rate("kbref p9")(r)[0]),
      result(lambda r: robustness_rate("kbref p9")(r)[1] if robustness_flips("kbref p9")(r) == 0 else -1)),
    q(FO, "on BabelCalib's {}° OV camera", given("definition: BabelCalib's OV lens (fixtures/real/babelcalib-ov-plane/PROVENANCE.md)")),
]

@functools.lru_cache(None)
def whole_image_medians():
    """Median difference over the whole image of tests/test_diff.py's two mrcal files: kbref diff
    --region image (rotation fitted in pixels) and mrcal.projection_diff with a focus radius past the
    image's corners (rotation fitted from the rays' angles), on the pixels both cover."""
    import tempfile
    import numpy as np
    import mrcal
    from kbref import cameras, diff
    from tests.conftest import jy_left_halves_as_mrcal
    with tempfile.TemporaryDirectory() as d:
        files = jy_left_halves_as_mrcal(Path(d))
        ours = diff.difference(*(cameras.read_camera(f) for f in files), "image", with_sigma=False)
        size = cameras.read_camera(files[0]).image_size
        theirs = mrcal.projection_diff([mrcal.cameramodel(str(f)) for f in files], gridn_width=diff.GRID_COLUMNS,
                                       use_uncertainties=False, focus_radius=2 * max(size))[0]
    both = np.isfinite(ours["diff_px"]) & np.isfinite(theirs)
    return float(np.median(ours["diff_px"][both])), float(np.median(theirs[both]))


ME = "model-error.md"
QUOTES += [
    q(ME, "(OpenCV's fisheye sample: {} views of {} corners)", code(views("opencv-jy-left")),
      code(lambda: {len(v.image_points) for v in fixture("opencv-jy-left").views}.pop())),
    q(ME, "(`--focus-radius 200`, mrcal's `focus_radius`) to {} % in the median, and at\nmrcal's own fitted rotation to {} px",
      code(held("tests/test_diff.py", r"abs\(m_ours / m_mrcal - 1\) < ([\d.]+)"), lambda v: f"{100 * v:g}"),
      code(held("tests/test_diff.py", r"d_mrcal\[both\], atol=(1e-9)"), "g")),
    q(ME, "the medians are {} px (kbref) and {} px (mrcal).",
      study(lambda: whole_image_medians()[0], ".2f"), study(lambda: whole_image_medians()[1], ".2f")),
    q(ME, "(the ratio's median and its pooled value within {} % of 1) and ≥ {} %",
      code(held("tests/test_diff.py", r"abs\(pooled - 1\) < ([\d.]+)"), lambda v: f"{100 * v:g}"),
      code(held("tests/test_diff.py", r"CONSISTENT_RATIO for r in ratios\]\) >= ([\d.]+)"), lambda v: f"{100 * v:g}")),
]


def correlation(camera, name, a, b):
    def get(results):
        c = calfile(camera, name, "param_correlation")(results)
        return c["matrix"][c["names"].index(a)][c["names"].index(b)]
    return get


def jy_left_p23(name):
    return result(calfile("opencv-jy-left", "p23_train", "params", name), sig(3))


def _parameter_rows():
    from kbref import params as P
    return [q("parameters.md", f"| {s.name} | {s.symbol} |{{*}}|{{*}}| {{}} |", jy_left_p23(s.name)) for s in P.LAYOUT]


PA = "parameters.md"
QUOTES += _parameter_rows() + [
    q(PA, "The full model p23 has {} parameters", code(attr("kbref.params", "N_PARAMS"))),
    q(PA, "(COLMAP: cx + {})", code(attr("kbref.conversions", "COLMAP_PIXEL_OFFSET"), "g")),
    q(PA, "(COLMAP: cy + {})", code(attr("kbref.conversions", "COLMAP_PIXEL_OFFSET"), "g")),
    q(PA, "(k1 = {} mm, mu = {} px/mm for the wide-angle lens, below)", code(lambda: lens("wideangle")["params"]["k1"], "g"),
      code(lambda: lens("wideangle")["params"]["mu"], "g")),
    q(PA, "(k1 = {} mm for the wide-angle lens, mu = {} px/mm)", code(lambda: lens("wideangle")["params"]["k1"], "g"),
      code(lambda: lens("wideangle")["params"]["mu"], "g")),
    q(PA, "(Cosmicar's k5 is {}, Pulnix's p9 k5 {}, on one narrow view each)",
      result(calfile("heikkila-cosmicar", "p9", "params", "k5"), sig(3)), result(calfile("heikkila-pulnix", "p9", "params", "k5"), sig(3))),
    q(PA, "(one\nview, θ ≤ {}°) p9's k4 is {} ± {} with the centroid correction and {} ± {}\nwithout",
      result(rtext("table2.md", r"Cosmicar: max [^\n]*?θ ≤ ([\d.]+)°"), ".0f"),
      result(calfile("heikkila-cosmicar", "p9", "params", "k4"), ".3f"), result(calfile("heikkila-cosmicar", "p9", "param_std", "k4"), ".3f"),
      result(calfile("heikkila-cosmicar", "p9_no_centroid_correction", "params", "k4"), lambda v: f"{v:+.3f}"),
      result(calfile("heikkila-cosmicar", "p9_no_centroid_correction", "param_std", "k4"), ".3f")),
    q(PA, "k4 and k5 are\ncorrelated at {}", result(correlation("heikkila-cosmicar", "p9", "k4", "k5"), ".3f")),
]



def calibrations(results):
    """Every calibration make tables writes (results/calibrations/*/*.json), as dicts."""
    return [json.loads(f.read_text()) for f in sorted((Path(results) / "calibrations").glob("*/*.json"))]


@functools.lru_cache(None)
def conditioning_cases():
    """The condition numbers at the solution of the weak and degenerate cases of
    tests/test_calibration.py::test_degenerate_and_weak_geometry_is_explained, made the same way:
    p9 on each of the six views alone, p9 on one fronto-parallel view, δ8 on one view (refused)."""
    import copy
    import numpy as np
    from kbref import calibration as cal, compute, vectors
    from kbref.errors import DegenerateError
    from kbref.observations import Nominal, Observations
    from kbref.synthetic import grid_target, observe, synthetic_observations
    p, tm = vectors.lens_params("fisheye190", "p9")
    nom = Nominal("equidistance", float(p.mu * p.k[0]), 95.0)
    obs = synthetic_observations(lambda X: compute.project(X, p), tm, (1024, 768), nom, n_views=6, seed=3)
    single = []
    for k in range(len(obs.views)):
        one = copy.deepcopy(obs)
        one.views = one.views[k:k + 1]
        single.append(cal.calibrate(one, "p9").condition_number)
    one = copy.deepcopy(obs)
    one.views = one.views[:1]
    try:
        cal.calibrate(one, "delta8")
        delta8 = float("nan")
    except DegenerateError as e:
        delta8 = float(re.search(r"condition number (\S+) after", str(e)).group(1))
    fronto = observe(lambda Y: compute.project(Y, p), [(np.zeros(3), np.array([0.0, 0.0, 0.5]))],
                     grid_target(10, 10, 0.05), (1024, 768), tm)
    c = cal.calibrate(Observations("fronto", (1024, 768), "chessboard", None, nom, fronto), "p9")
    return {"single_min": min(single), "single_max": max(single), "fronto": c.condition_number, "delta8": delta8}


def cond(key):
    return lambda: conditioning_cases()[key]


S4 = "section4.md"
REAL_COND = (result(lambda r: min(c["condition_number"] for c in calibrations(r)), ".0f"),
             result(lambda r: max(c["condition_number"] for c in calibrations(r)), sci(2)))
QUOTES += [
    q(S4, "Measured at the solution: {} to {} over every calibration", *REAL_COND),
    q(S4, "a plane, p9, {} to {} over the six views", study(cond("single_min"), ".0f"), study(cond("single_max"), sci(2))),
    q(S4, "recovers the truth to {} px);", code(held("tests/test_calibration.py", r"forward\.project_directions\(th\[sel\], ph\[sel\], p\)\)"
                                                                               r"\.max\(\) < (1e-6)"), "g")),
    q(S4, "one fronto-parallel\nview, p9, {};", study(cond("fronto"), sci(2))),
    q(S4, "δ8 from one view of a plane {} (a pinhole's", study(cond("delta8"), sci(2))),
    q(S4, "Above {} kbref refuses", code(attr("kbref.result", "COND_REFUSE"), lambda v: f"1e{round(math.log10(v))}")),
    q(S4, "above {} it warns.", code(attr("kbref.result", "COND_WARN"), lambda v: f"1e{round(math.log10(v))}")),
    q(S4, "on a board of circles tilted {}°", code(lambda: inspect_default("kbref.compare.docs_figures", "centroid_bias", "tilt_deg"), "g")),
    q("own-camera.md", "on the summary line: {} to {} for the real\nfixtures' calibrations", *REAL_COND),
]


def held_out(name):
    return lambda: len(fixture(name).held_out)


OC = "own-camera.md"
FOCALS = "kbref.calibration"
QUOTES += [
    q(OC, "shipped in `fixtures/real/` ({} views of a planar board, {} of them held out", code(views("babelcalib-ov")),
      code(held_out("babelcalib-ov"))),
    q(OC, "tries eight equidistance focal lengths from {} to {} × the image's short side",
      code(attr(FOCALS, "NOMINAL_FOCAL_MULTIPLES", lambda v: min(v) / math.pi if len(v) == 8 else -1), ".2f"),
      code(attr(FOCALS, "NOMINAL_FOCAL_MULTIPLES", lambda v: max(v) / math.pi), ".1f")),
    q(OC, "On this camera: p9 {} px (held out {} px), p23 {} px ({} px).",
      result(comparison("babelcalib-ov", "kbref p9"), ".4f"), result(comparison("babelcalib-ov", "kbref p9", "heldout_rms_px"), ".4f"),
      result(comparison("babelcalib-ov", "kbref p23"), ".4f"), result(comparison("babelcalib-ov", "kbref p23", "heldout_rms_px"), ".4f")),
]


def shown(page, regex, group=1):
    """A number on a checked transcript line of a page (tests/doc_transcripts.py runs the command
    and requires the line): what a quote derived from it, a difference say, is computed from."""
    def get():
        from tests.doc_transcripts import transcripts
        for _, _, out in transcripts(ROOT / "docs" / page):
            for line in out:
                if line.strip() in ("…", "...", ""):
                    continue
                m = re.search(regex, line)
                if m:
                    return float(m.group(group))
        raise AssertionError(f"{page}: no checked transcript line matches {regex!r}")
    return get


@functools.lru_cache(None)
def taylor_error_rad():
    """Eq. (16)'s first-order inverse against the exact one at the tutorial's pixel (fisheye190_p23):
    the angle between the two rays."""
    import numpy as np
    from kbref import backward, compute, vectors
    case = json.loads((ROOT / "fixtures" / "conformance" / "fisheye190_p23.json").read_text())
    p, tmax = vectors.case_params(case), case["theta_max"]
    uv = np.array([[656.30308703795731, 275.1323716575298]])
    a, b = (backward.ray(*compute.backproject(uv, p, tmax, exact=e)) for e in (False, True))
    return float(np.arctan2(np.linalg.norm(np.cross(a, b)), np.sum(a * b)))      # accurate for tiny angles


def board(name):
    """(columns, rows) of a chessboard fixture: its distinct target x and y."""
    def get():
        v = fixture(name).views[0]
        return len(set(v.object_points[:, 0].round(9))), len(set(v.object_points[:, 1].round(9)))
    return get


TU = "tutorial.md"
QUOTES += [
    q(TU, "{} views of an {} × {} chessboard, {} × {})", code(views("opencv-jy-left")),
      code(lambda: board("opencv-jy-left")()[0]), code(lambda: board("opencv-jy-left")()[1]),
      code(lambda: fixture("opencv-jy-left").image_size[0]),
      code(lambda: fixture("opencv-jy-left").image_size[1])),
    q(TU, "which is\n{} rad off here.", study(taylor_error_rad, bound())),
    q(TU, "The 14 extra parameters lower the training RMS by {} px and raise the held-out RMS by\n{} px",
      code(lambda: shown(TU, r"^p9  ([\d.]+)")() - shown(TU, r"^p23 ([\d.]+)")(), ".3f"),
      code(lambda: shown(TU, r"^p23 [\d.]+ ([\d.]+)")() - shown(TU, r"^p9  [\d.]+ ([\d.]+)")(), ".3f")),
    q(TU, "p23 is {} px better held out", code(lambda: shown(TU, r"^kbref p9 +[\d.]+ ([\d.]+)")() -
                                              shown(TU, r"^kbref p23 +[\d.]+ ([\d.]+)")(), ".3f")),
    q(TU, "On this equidistance fisheye (f = {} px) a board of circles of radius {} m tilted {}° is\nbiased by {} px RMS and up to {} px",
      code(attr("kbref.compare.docs_figures", "F_PX"), "g"), given("input: kbref.compare.docs_figures.centroid_bias's circles"),
      code(lambda: inspect_default("kbref.compare.docs_figures", "centroid_bias", "tilt_deg"), "g"),
      checked("tests/test_docs_pages.py::test_the_centroid_bias_the_tutorial_quotes"),
      checked("tests/test_docs_pages.py::test_the_centroid_bias_the_tutorial_quotes")),
    q(TU, "![Centroid bias, board tilted {}°]", code(lambda: inspect_default("kbref.compare.docs_figures", "centroid_bias", "tilt_deg"), "g")),
]


def mc_row(camera, model, definition, column):
    """A cell of results/uncertainty_montecarlo.md's table (columns from 'points': 0 points,
    1 within 20 %, 2 median ratio, 3 min, 4 max)."""
    def get(results):
        text = (Path(results) / "uncertainty_montecarlo.md").read_text()
        m = re.search(rf"^\| {camera} \| {model} \| {definition} \| (\d+) \| (\d+) % \| ([\d.]+) \| ([\d.]+) \| ([\d.]+) \|",
                      text, re.M)
        assert m, f"uncertainty_montecarlo.md: no row {camera} {model} {definition}"
        return float(m.group(column + 1))
    return get


def mc_rows(column, reduce, **only):
    def get(results):
        rows = [(c, m, d) for c in ("section53", "fisheye200") for m in ("p9", "p23") for d in ("boards", "camera")]
        rows = [r for r in rows if all(dict(zip(("camera", "model", "definition"), r))[k] == v for k, v in only.items())]
        return reduce(mc_row(*r, column)(results) for r in rows)
    return get


def mc_params_within(model, limit=0.1):
    """Do all the parameter σ of ``model`` agree with Monte Carlo within ``limit``? The largest |ratio − 1|."""
    def get(results):
        import csv
        with open(Path(results) / "uncertainty_montecarlo_params.csv", newline="") as fh:
            return max(abs(float(r["ratio"]) - 1) for r in csv.DictReader(fh) if r["model"] == model)
    return get


FM_ = "formats.md"
QUOTES += [
    q(FM_, "the equidistance focal lengths\n({}, {}, 1, {}, {}, {}, 5, 8) × min(W, H)/π",
      *(code(attr(FOCALS, "NOMINAL_FOCAL_MULTIPLES", lambda v, i=i: v[i]), "g") for i in (0, 1, 3, 4, 5))),
    q(FM_, "documented nominal lens, to {} px (`tests/test_own_camera.py`)", code(held("tests/test_own_camera.py", r'abs\(a\["rms_px"\] - b\["rms_px"\]\) < (1e-6)'), "g")),
    q(FM_, "whose correlation reaches {}, an affine parameter (mu, mv, u0, v0) whose σ exceeds {} % of",
      code(attr("kbref.result", "CORR_LIMIT"), lambda v: f"±{v:g}"), code(attr("kbref.result", "AFFINE_SIGMA_REL", lambda v: 100 * v), "g")),
    q(FM_, "than {} px worse than its own p9 stage", code(attr("kbref.evaluation", "HELDOUT_MARGIN_PX"), "g")),
    q(FM_, "on the Section 5.3 camera and a {}° fisheye,", code(lambda: 2 * lens("fisheye200mm")["theta_max_deg"], "g")),
    q(FM_, "is within {} % of the Monte Carlo spread at {}–{} % of the grid directions in all four cases.",
      code(attr("kbref.compare.studies.uncertainty_mc", "TOLERANCE", lambda v: 100 * v), "g"),
      result(mc_rows(1, min, definition="boards"), ".0f"), result(mc_rows(1, max, definition="boards"), ".0f")),
    q(FM_, "fails for p23 ({} % and {} % of the directions within {} %, ratios\n{}–{})",
      result(mc_row("fisheye200", "p23", "camera", 1), ".0f"), result(mc_row("section53", "p23", "camera", 1), ".0f"),
      code(attr("kbref.compare.studies.uncertainty_mc", "TOLERANCE", lambda v: 100 * v), "g"),
      result(mc_rows(3, min, model="p23", definition="camera"), ".1f"), result(mc_rows(4, max, model="p23", definition="camera"), ".1f")),
    q(FM_, "in a one-off run that {*}: {} px predicted against {} px over 40 Monte Carlo calibrations)",
      given("history: measured in session 6 (40 Monte Carlo calibrations of JY left's p23, camera frame)"),
      given("history: measured in session 6 (40 Monte Carlo calibrations of JY left's p23, camera frame)")),
    q(FM_, "p9's parameter σ agree within {} %;", result(lambda r: 10 if mc_params_within("p9")(r) <= 0.1 else -1)),
    q(FM_, "the nominal θmax × {} (`THETA_MAX_MARGIN`)", code(attr("kbref.calibration", "THETA_MAX_MARGIN"), "g")),
    q(FM_, "(p9 on the training views of OpenCV's JY left: `theta_max` {}°, the data reach {}°)",
      result(calfile("opencv-jy-left", "p9_train", "theta_max"), lambda v: f"{math.degrees(v):.1f}"),
      result(calfile("opencv-jy-left", "p9_train", "theta_data_max"), lambda v: f"{math.degrees(v):.1f}")),
]

XS = "exit-status.md"
QUOTES += [
    q(XS, "a target whose points span less than {} or more than {} of their own unit",
      code(attr("kbref.observations", "TARGET_SPAN", lambda v: v[0]), "g"), code(attr("kbref.observations", "TARGET_SPAN", lambda v: v[1]), "g")),
    q(XS, "With fewer than {} views of a planar", code(attr("kbref.result", "MIN_PLANAR_VIEWS"))),
    q(XS, "of an {} × {} grid of the image the lens sees", code(attr("kbref.result", "IMAGE_COVERAGE_CELLS")),
      code(attr("kbref.result", "IMAGE_COVERAGE_CELLS"))),
    q(XS, "more than twice its RMS\nplus {} px", code(attr("kbref.evaluation", "FOREIGN_RMS_PX"), "g")),
    q(XS, "mu, mv not positive, or more than {} apart)", code(attr("kbref.result", "ASPECT_MAX"), "g")),
    q(XS, "whole image sides in 1 … {}; Kalibr", code(attr("kbref.io", "MAX_IMAGE_SIDE"))),
    q(XS, "stream in chunks of {} rows", code(attr("kbref.io", "CHUNK_ROWS"), ",")),
    q(XS, "is among the first {} — and", code(attr("kbref.io", "CHUNK_ROWS"), ",")),
]

QUOTES += [
    q("conventions.md", "= OpenCV fisheye with cx + {}, cy + {} (COLMAP's", code(attr("kbref.conversions", "COLMAP_PIXEL_OFFSET"), "g"),
      code(attr("kbref.conversions", "COLMAP_PIXEL_OFFSET"), "g")),
    q("conventions.md", "two radial and two tangential terms ({} parameters)", code(attr("kbref.delta8", "N_PARAMS"))),
    q("section3.md", "for a focal length f = {} px (Table 1)", code(attr("kbref.fits", "TABLE1_F"), "g")),
    q("section3.md", "(e.g. P9 perspective {} printed as {})", result(rcsv("table1.csv", "max_error_px", projection="perspective", model="P9"),
                                                                     ".3f"), paper()),
]


def collect(setting, column):
    """A cell of results/data_collection.csv (compare/studies/data_collection.py)."""
    return rcsv("data_collection.csv", column, setting=setting)


DC, CD = "kbref.compare.studies.data_collection", "collecting-data.md"
G3 = sig(3)
QUOTES += [
    q(CD, "**Set-up.** A {}° p9 fisheye ({} × {}, θmax = {}°); a {} × {} chessboard ({} cm squares) at\n{} m; every corner moved by "
          "σ = {} px of noise",
      code(attr(DC, "THETA_MAX", lambda v: 2 * math.degrees(v)), ".0f"), code(attr(DC, "SIZE", lambda v: v[0])),
      code(attr(DC, "SIZE", lambda v: v[1])), code(attr(DC, "THETA_MAX", lambda v: math.degrees(v)), ".0f"),
      code(lambda: inspect_default("kbref.synthetic", "synthetic_observations", "grid")[0]),
      code(lambda: inspect_default("kbref.synthetic", "synthetic_observations", "grid")[1]),
      code(lambda: 100 * inspect_default("kbref.synthetic", "synthetic_observations", "spacing"), "g"),
      code(lambda: inspect_default("kbref.synthetic", "synthetic_observations", "distance"), "g"),
      code(attr(DC, "NOISE_PX"), "g")),
    q(CD, "| views spread up to | the data reach θ | error at {}° | error at {}° | σ predicted at 90° |",
      code(attr(DC, "THETAS_DEG", lambda v: v[2])), code(attr(DC, "THETAS_DEG", lambda v: v[3]))),
    *(q(CD, f"| {{={share}}}·θmax | {{}}° | {{}} px | {{}} px | {{}} px |",
        code(lambda s=share: next(x[4] for x in mod(DC).SETS if x[1] == f"views up to {s}·θmax"), "g"),
        result(collect(f"views up to {share}·θmax", "theta_data_deg"), ".1f"),
        result(collect(f"views up to {share}·θmax", "error_80_px"), G3), result(collect(f"views up to {share}·θmax", "error_90_px"), G3),
        result(collect(f"views up to {share}·θmax", "sigma_90_px"), G3)) for share in ("0.3", "0.55", "0.8")),
]


def tilt_label(deg):
    return f"tilt ≤ {deg}°"


QUOTES += [
    q(CD, "The same twelve views, only kept near the centre, leave the rim {} times worse ({} against\n{} px at 90°) for the same "
          "fit RMS ({} px in all three).",
      result(lambda r: collect("views up to 0.3·θmax", "error_90_px")(r) / collect("views up to 0.8·θmax", "error_90_px")(r), ".0f"),
      result(collect("views up to 0.3·θmax", "error_90_px"), G3), result(collect("views up to 0.8·θmax", "error_90_px"), G3),
      result(lambda r: (lambda v: v[0] if len({round(x, 3) for x in v}) == 1 else float("nan"))(
          [collect(f"views up to {s}·θmax", "rms_px")(r) for s in ("0.3", "0.55", "0.8")]), ".3f")),
    q(CD, "| tilt of the views | error at {}° | error at {}° | σ predicted at 90° |",
      code(attr(DC, "THETAS_DEG", lambda v: v[1])), code(attr(DC, "THETAS_DEG", lambda v: v[3]))),
    *(q(CD, f"| up to {{={t}}}° | {{}} px | {{}} px | {{}} px |",
        code(lambda t=t: round(math.degrees(next(x[3] for x in mod(DC).SETS
                                                               if x[1] == tilt_label(t))))),
        result(collect(tilt_label(t), "error_50_px"), G3), result(collect(tilt_label(t), "error_90_px"), G3),
        result(collect(tilt_label(t), "sigma_90_px"), G3)) for t in (6, 17, 34)),
    q(CD, "the rim twice the error the covariance predicts ({}\nagainst {} px)", result(collect(tilt_label(6), "error_90_px"), G3),
      result(collect(tilt_label(6), "sigma_90_px"), G3)),
    q(CD, "Tilt the board by {}° or more", given("input: the advice; the tilts measured are the table's")),
    q(CD, "| views | points | error at {}° | error at {}° | σ predicted at 90° |",
      code(attr(DC, "THETAS_DEG", lambda v: v[0])), code(attr(DC, "THETAS_DEG", lambda v: v[3]))),
    *(q(CD, f"| {{={n}}} | {{}} | {{}} px | {{}} px | {{}} px |", code(lambda n=n: next(x[2] for x in mod(DC).SETS
                                                                                   if x[1] == f"{n} views")),
        result(collect(f"{n} views", "points"), ".0f"), result(collect(f"{n} views", "error_20_px"), G3),
        result(collect(f"{n} views", "error_90_px"), G3), result(collect(f"{n} views", "sigma_90_px"), G3)) for n in (4, 8, 16, 32)),
    q(CD, "with\n{} views the covariance is wide ({} px at 90°)", code(lambda: min(x[2] for x in mod(DC).SETS)),
      result(collect("4 views", "sigma_90_px"), G3)),
    q(CD, "warns when the data cover less than {} % of the\nnominal θmax", code(attr("kbref.result", "THETA_COVERAGE_WARN", lambda v: 100 * v), "g")),
]


WE = "worked-example.md"
WORKED_TEST = "tests/test_docs.py::test_worked_number_matches_the_papers_formulas"
WORKED_ROWS = ("theta", "theta_deg", "phi", "cos_phi", "sin_phi", "cos_2phi", "sin_2phi", "r", "l_poly", "i_fourier", "delta_r",
               "m_poly", "j_fourier", "delta_t", "x_d", "y_d", "u", "v")


@functools.lru_cache(None)
def worked():
    """The worked point through kbref: its pixel, r(θ), the asymmetric shift (the pixel against the
    same camera with the asymmetric terms at zero), and Eq. (16)'s way back."""
    import numpy as np
    from kbref import backward, compute, radial, vectors
    case = json.loads((ROOT / "fixtures" / "conformance" / "fisheye190_p23.json").read_text())
    p, tmax = vectors.case_params(case), case["theta_max"]
    X = np.array([[0.4, -0.3, 0.5]])
    uv = compute.project(X, p)[0]
    d = uv - compute.project(X, p.restricted("p9"))[0]     # the same camera without Eqs. (8)-(9)
    th, ph = compute.backproject(uv[None], p, tmax)
    back = compute.project(backward.ray(th, ph), p)[0]
    return {"u": uv[0], "v": uv[1], "r": float(radial.r_of_theta(np.pi / 4, p.k)),
            "shift_units": float(np.hypot(d[0] / p.mu, d[1] / p.mv)), "shift_px": float(np.hypot(*d)),
            "theta_taylor_deg": float(np.degrees(th[0])), "theta_error_deg": abs(float(np.degrees(th[0])) - 45.0),
            "reprojection_px": float(np.hypot(*(back - uv)))}


def wk(key):
    return lambda: worked()[key]


def worked_params():
    from kbref import params as P
    return [(n, lens("fisheye190")["params"][n]) for n in P.NAMES]


QUOTES += [
    q(WE, "The camera is the {}° conformance lens", code(lambda: 2 * lens("fisheye190")["theta_max_deg"], "g")),
    q(WE, ", ".join(f"{n} = {{}}" for n, _ in worked_params()), *(code(lambda v=v: v, "g") for _, v in worked_params())),
    *(q(WE, f"| `{name}` | {{}} |", checked(WORKED_TEST)) for name in WORKED_ROWS),
    q(WE, "**X = ({}, {}, {})**. It was chosen so that\n√(X² + Y²) = {} = Z: θ is exactly {}°, and cos φ = {}, sin φ = {} exactly.",
      *(given("input: the worked point, chosen by the page") for _ in range(3)),
      *(given("definition: mathematics of that point (√(0.4² + 0.3²) = 0.5, atan2(0.5, 0.5) = 45°, 0.4/0.5, −0.3/0.5)")
        for _ in range(4))),
    q(WE, "**(u, v) = ({}, {})**", code(wk("u"), ".6f"), code(wk("v"), ".6f")),
    q(WE, "this fisheye has {}).", code(wk("r"), ".4f")),
    q(WE, "Here they move it by {} units, about\n{} px.", code(wk("shift_units"), lambda v: f"{v:.2e}"), code(wk("shift_px"), ".2f")),
    q(WE, "θ = {}°, {}° from the truth (reprojection error {} px); `--exact` iterates to {}°",
      code(wk("theta_taylor_deg"), ".8f"), code(wk("theta_error_deg"), sci(1)), code(wk("reprojection_px"), sci(1)),
      given("definition: the truth, θ = 45°")),
]


def theta_d_crossing_deg(name, model="p9"):
    """Where a lens's KB4 distorted radius θd = r(θ)/k1 reaches π/2, by bisection (mathematics)."""
    import math
    from kbref import radial, vectors
    p, tm = vectors.lens_params(name, model)
    f = lambda t: float(radial.r_of_theta(t, p.k)) / float(p.k[0]) - math.pi / 2          # noqa: E731
    lo, hi = 0.0, tm
    assert f(lo) < 0 < f(hi), name
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(mid) < 0 else (lo, mid)
    return math.degrees(lo)


@functools.lru_cache(None)
def opencv_clip_error_px():
    """OpenCV's undistortPoints, driven by docs/examples/test_opencv_with_kbref_oracle.py's own
    ``unproject``, graded by kbref.oracle on the radius85 KB4 files: the largest error."""
    import importlib.util
    from kbref import oracle
    spec = importlib.util.spec_from_file_location("oracle_example", ROOT / "docs" / "examples" / "test_opencv_with_kbref_oracle.py")
    ex = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ex)
    v = oracle.check_implementation(unproject=ex.unproject, vectors=ex.CLIPPED, domain="front")
    return max(r.max_error_px for r in v.reports)


VA = "validate-your-implementation.md"
QUOTES += [
    q(VA, "the pixel of the θ = {} point", code(attr("kbref.vectors", "ACOS_THETA"), "g")),
    q(VA, "when the distorted radius θd is at most {}, and this\npixel's θd is {} less a rounding error.",
      given("definition: cv::fisheye::undistortPoints's threshold (fisheye.cpp: theta_d > 1e-8)"), code(attr("kbref.vectors", "ACOS_THETA"), "g")),
    q(VA, "(θ = 0, {}, {}, 90, {}, 180, {}° and past", *(code(attr("kbref.compare.studies.atlas", "THETAS_DEG", lambda v, i=i: v[i]), "g")
                                                      for i in (1, 2, 4, 6))),
    q(VA, "(`radius85`, KB4 k1 = {}) its rays from {}° on are wrong by up to {} px,",
      code(lambda: lens("radius85")["params"]["k2"] / lens("radius85")["params"]["k1"], "g"),
      code(lambda: min(theta_d_crossing_deg("radius85"), 90.0), ".0f"), study(opencv_clip_error_px, ".0f")),
]


CF = "conformance.md"
V = "kbref.vectors"


def kb4_twin_gap_px():
    """The largest pixel difference between a *_kb4.json file and its paper-convention twin."""
    import numpy as np
    from kbref import vectors
    out = 0.0
    for name, lens_, model, conv in vectors.all_cases():
        if conv == "kb4":
            a = json.loads((ROOT / "fixtures" / "conformance" / f"{name}.json").read_text())["pixels"]
            b = json.loads((ROOT / "fixtures" / "conformance" / f"{lens_}_{model}.json").read_text())["pixels"]
            out = max(out, float(np.abs(np.array(a) - np.array(b)).max()))
    return out


def stationary_deg(name, model):
    import math
    from kbref import radial, vectors
    return lambda: math.degrees(radial.stationary_theta(vectors.lens_params(name, model)[0].k))


@functools.lru_cache(None)
def bisection_failures_deg():
    """(min, max) expected θ of the query pixels that tests/mutants.py's "bisection over [0, π]"
    inverse gets wrong on turning112 (p6 and p9, KB4 files)."""
    import math
    import numpy as np
    from tests import mutants
    bad = []
    for m in ("p6", "p9"):
        c = json.loads((ROOT / "fixtures" / "conformance" / f"turning112_{m}_kb4.json").read_text())
        out = np.asarray(mutants.kb4_unproject(c["query_pixels"], c["params"], c["theta_max"], "bisection over [0, π] in the inverse"))
        exp = np.array(c["backward_exact"])[:, 0]
        bad += list(exp[np.abs(out[:, 0] - exp) > 1e-6])
    return math.degrees(min(bad)), math.degrees(max(bad))


def r_deg(name, deg):
    import math
    from kbref import radial, vectors
    return float(radial.r_of_theta(math.radians(deg), vectors.lens_params(name, "p9")[0].k))


def lens_row(name):
    L = lens(name)
    k1 = L["params"]["k1"]
    cell = "{} mm" if k1 != 1 else "{}"
    return q(CF, f"| `{name}` | {{}}° | {cell} | {{}} |", code(lambda: lens(name)["theta_max_deg"], "g"),
             code(lambda: lens(name)["params"]["k1"], "g"),
             code(lambda: lens(name)["params"]["mu"] / lens(name)["params"]["mv"], ".3f"))


def kb4_k1(name):
    return lambda: lens(name)["params"]["k2"] / lens(name)["params"]["k1"]


def n_cases(round1=None):
    def get():
        from kbref import vectors
        cases = list(vectors.all_cases())
        if round1 is None:
            return len(cases)
        return sum((lens_ not in vectors.EDGE_ROW_LENSES) == round1 for _, lens_, _, _ in cases)
    return get


def pixels_per_radian_max():
    """The largest image-plane speed |∂uv/∂θ| over the lenses' fields (px/rad, on a θ grid, p9)."""
    import numpy as np
    from kbref import radial, vectors
    out = 0.0
    for name in vectors.LENSES:
        p, tm = vectors.lens_params(name, "p9")
        th = np.linspace(1e-6, tm, 2000)
        out = max(out, float(np.max(np.asarray(radial.dr_dtheta(th, p.k)) * max(p.mu, p.mv))),
                  float(np.max(np.asarray(radial.r_of_theta(th, p.k)) / np.sin(th) * max(p.mu, p.mv))))
    return out


@functools.lru_cache(None)
def mutant(bug):
    """tests/mutants.py's study of one bug (the same run test_mutations.py compares with the page)."""
    from tests import mutants
    return mutants.summary(bug)


def mutant_round1_worst(bug):
    from tests import mutants
    return lambda: max(r.max_error_px for r in mutant(bug)["reports"] if not mutants.is_round2(r) and r.max_error_px is not None)


QUOTES += [lens_row(n) for n in ("conventional", "wideangle", "fisheye180", "fisheye190", "fisheye180mm", "fisheye200mm",
                                 "turning112", "radius85")] + [
    q(CF, "(`*_kb4.json`): {} files.", code(n_cases())),
    q(CF, "| a {} mm lens, r ≈ f tan θ |", given("definition: the lens's design (kbref.vectors.LENSES, its description)")),
    q(CF, "equidistance-like, {}° field of view", code(lambda: 2 * lens("fisheye180")["theta_max_deg"], "g")),
    q(CF, "| {}°: rays behind the camera plane", code(lambda: 2 * lens("fisheye190")["theta_max_deg"], "g")),
    q(CF, "| {}° in millimetres: KB4's", code(lambda: 2 * lens("fisheye180mm")["theta_max_deg"], "g")),
    q(CF, "| {}° in millimetres, rays up to {}° behind", code(lambda: 2 * lens("fisheye200mm")["theta_max_deg"], "g"),
      code(lambda: lens("fisheye200mm")["theta_max_deg"] - 90, "g")),
    q(CF, "(KB4 k1 = {}; dr/dθ = 0 at {}° for p9, {}° for p6), and r({}°) is below r({}°):",
      code(kb4_k1("turning112"), "g"), code(stationary_deg("turning112", "p9"), ".1f"), code(stationary_deg("turning112", "p6"), ".1f"),
      code(lambda: 180 if r_deg("turning112", 180) < r_deg("turning112", 100) else -1),
      code(lambda: 100 if r_deg("turning112", 180) < r_deg("turning112", 100) else -1)),
    q(CF, "returns θ = 180° for rays of {}–{}° |", study(lambda: bisection_failures_deg()[0], ".0f"),
      study(lambda: bisection_failures_deg()[1], ".0f")),
    q(CF, "(KB4: θ(1 + k1θ² + …), k1 = {}) passes π/2 at {}° (p9) and {}° (p6)", code(kb4_k1("radius85"), "g"),
      code(lambda: theta_d_crossing_deg("radius85", "p9"), ".1f"), code(lambda: theta_d_crossing_deg("radius85", "p6"), ".1f")),
    q(CF, "none of the first {} files could trigger.", code(n_cases(round1=True))),
    q(CF, "The\n{} files of round 1 keep every byte", code(n_cases(round1=True))),
    q(CF, "a ladder up to θmax·(1 − {}) at {}\nazimuths in every quadrant, with a ring at θ = {}; {} random directions; at ranges {} … {}.",
      code(attr(V, "LADDER_RIM"), "g"), code(attr(V, "LADDER_AZIMUTHS")), code(attr(V, "AXIS_RING"), "g"),
      code(attr(V, "RANDOM_DIRECTIONS")), code(attr(V, "RANGES", lambda v: v[0]), "g"), code(attr(V, "RANGES", lambda v: v[1]), "g")),
    q(CF, "Then one point at θ = {}, where", code(attr(V, "ACOS_THETA"), "g")),
    q(CF, "the axis and rays at θ = {} rad, {}°,\n{}°, {}° and {}·θmax, {} azimuths each, at ranges **{} and {} in the same file** (a {}° ray\n"
          "at {} µm has √(X² + Y²) = {}·{}:",
      code(attr(V, "EDGE_THETAS", lambda v: v[0]), "g"),
      *(code(attr(V, "EDGE_THETAS", lambda v, i=i: math.degrees(v[i])), ".0f") for i in (1, 2, 3)),
      code(attr(V, "EDGE_RIM"), "g"), code(attr(V, "EDGE_AZIMUTHS")), code(attr(V, "EDGE_RANGES", min), "g"),
      code(attr(V, "EDGE_RANGES", max), "g"), code(attr(V, "EDGE_THETAS", lambda v: math.degrees(v[2])), ".0f"),
      code(attr(V, "EDGE_RANGES", lambda v: min(v) * 1e6), "g"),
      code(lambda: math.sin(math.radians(45)) * 1e-6 / 1e-7, ".0f"),
      code(lambda: 1e-7, "g")),
    q(CF, "rays **within {} rad of 90°** on both sides (90° ∓ {},\n∓ {}), forward and as query pixels: x/z ≈ {} … {} for",
      code(attr(V, "NEAR_90_OFFSETS", max), "g"), code(attr(V, "NEAR_90_OFFSETS", max), "g"),
      code(attr(V, "NEAR_90_OFFSETS", lambda v: min(abs(x) for x in v)), "g"),
      code(attr(V, "NEAR_90_OFFSETS", lambda v: 1 / max(v)), ".0e"), code(attr(V, "NEAR_90_OFFSETS", lambda v: 1 / min(abs(x) for x in v)), ".0e")),
    q(CF, "the forward pixels of the rays up to {}·θmax", code(attr(V, "QUERY_THETA_FRACTION"), "g")),
    q(CF, "and {} random pixels inside the field", code(attr(V, "RANDOM_PIXELS"))),
    q(CF, "(they differ from the twin's by ≤ {} px)", code(kb4_twin_gap_px, bound())),
    q(CF, "a ray\n{} rad off is {} px on these lenses at most.", given("input: a precision-only error, for scale"),
      code(lambda: 1e-11 * pixels_per_radian_max(), bound())),
    q(CF, "| EXACT | every compared row within {} px (what two float64 implementations of the same formulas agree to: the authors' "
          "toolbox under Octave reaches {} px here)",
      code(attr("kbref.check", "EXACT_PX"), "g"),
      result(rmd_all("toolbox_parity.md", r"^\| forwardproj_\w+ \| ([\d.e+-]+) px", max), bound())),
    q(CF, "| PASS | within the tolerance, {} px by default (`--tolerance-px X`; `--exact` makes it {})",
      code(attr("kbref.check", "DEFAULT_TOLERANCE_PX"), "g"), code(attr("kbref.check", "EXACT_PX"), "g")),
    q(CF, "**Why {} px.** The best real calibrations in this repository end at {} px RMS (Cosmicar\np9, [section5.md](section5.md)) and the "
          "fisheyes of Table 3 at {}–{} px: an implementation within\n{} px of the model changes such a calibration's error by less "
          "than {} % (errors add in\nquadrature).",
      code(attr("kbref.check", "DEFAULT_TOLERANCE_PX"), "g"), result(table2("p9"), ".3f"),
      result(lambda r: min(table3(c, m)(r) for c in ("OpenCV JY left", "OpenCV JY right", "BabelCalib OV") for m in ("p9", "p23")), ".2f"),
      result(lambda r: max(table3(c, m)(r) for c in ("OpenCV JY left", "OpenCV JY right", "BabelCalib OV") for m in ("p9", "p23")), ".2f"),
      code(attr("kbref.check", "DEFAULT_TOLERANCE_PX"), "g"),
      result(lambda r: 100 * ((1 + (1e-3 / table2("p9")(r)) ** 2) ** 0.5 - 1), bound())),
    q(CF, "A correct float32 implementation ({} px at worst, in the study below) and an\ninverse stopped after a few Newton steps ({} px) "
          "pass; a principal point off by {} px fails",
      study(lambda: mutant("float32 arithmetic")["worst_px"], sci(2)),
      study(mutant_round1_worst("three Newton steps in the inverse"), sci(2)),
      code(held("tests/mutants.py", r"cx = cx \+ dt\(([\d.]+)\)"), "g")),
]


def band(i, j):
    return attr("kbref.check", "BANDS", lambda v: v[i][j])


def mutant_worst_on(bug, lens_name):
    return lambda: max(r.max_error_px for r in mutant(bug)["reports"]
                       if Path(r.vectors).stem.startswith(lens_name) and r.max_error_px is not None)


def dr_ratio_at_theta_max(model):
    """dr/dθ at θmax over dr/dθ on the axis (= k1), turning112 (mathematics: radial.dr_dtheta)."""
    from kbref import radial, vectors
    p, tm = vectors.lens_params("turning112", model)
    return lambda: float(radial.dr_dtheta(tm, p.k)) / float(p.k[0])


VAL = "validate-your-implementation.md"
QUOTES += [
    q(CF, "**90° and\nbeyond** (from 90° − {} rad, where the θ = 90° band starts)",
      code(lambda: float(math.pi / 2 - mod("kbref.check").BANDS[6][1]), sci(1))),
    q(CF, "(θ < θmax; within {} rad of θmax is the field's boundary", code(attr("kbref.check", "THETA_MAX_BOUNDARY"), "g")),
    q(CF, "(`unsupported: {} rows (θ from {}° to\n{}°)`)", code(shown(VAL, r"^unsupported: (\d+) rows \(θ from [\d.]+° to 94\.31")),
      code(shown(VAL, r"^unsupported: \d+ rows \(θ from ([\d.]+)° to 94\.31"), ".1f"),
      code(shown(VAL, r"^unsupported: 46 rows \(θ from [\d.]+° to ([\d.]+)°"), lambda v: repr(v))),
    q(CF, "(on the\naxis, θ < {} rad, …, {}°–90°, exactly 90°, beyond 90°:", code(band(1, 2), "g"),
      code(attr("kbref.check", "BANDS", lambda v: math.degrees(v[5][1])), ".0f")),
    q(CF, "(subnormal values such\nas {}, pixels beyond {}, rows of zeros:", given("input: an example of a subnormal number (below "
                                                                                  "kbref.check.SUBNORMAL)"),
      code(attr("kbref.check", "HUGE_PIXEL"), "g")),
    q(CF, "the points at **ranges outside {} … {}** failing", code(attr("kbref.check", "ORDINARY_RANGE", lambda v: v[0]), "g"),
      code(attr("kbref.check", "ORDINARY_RANGE", lambda v: v[1]), "g")),
    region(CF, r"^\| bug injected \|", r"^\| on-axis branch[^\n]*\|$", "tests/test_mutations.py::test_the_docs_table_is_this_studys_output"),
    q(CF, "(the axis row is {} px off)", code(held("tests/mutants.py", r"cx = cx \+ dt\(([\d.]+)\)"), "g")),
    q(CF, "for the pixels of rays of {}–{}° on `turning112` (\"turning point: … r stops increasing at θ = {}°\");",
      study(lambda: bisection_failures_deg()[0], ".0f"), study(lambda: bisection_failures_deg()[1], ".0f"),
      code(stationary_deg("turning112", "p9"), ".6g")),
    q(CF, "the on-axis branch taken when √(X² + Y²) < {} sends the {} µm\npoints", given("input: the mutant's threshold, tests/mutants.py"),
      code(attr(V, "EDGE_RANGES", lambda v: min(v) * 1e6), "g")),
    q(CF, "it costs at most\n{} px, on the θ = {} ring)", study(mutant_round1_worst("on-axis branch for √(X² + Y²) < 1e-6"), sci(2)),
      code(attr(V, "AXIS_RING"), "g")),
    q(CF, "fail on\n`turning112` ({} px), where dr/dθ falls to {}–{} % of its value on the axis near θmax",
      study(mutant_worst_on("three Newton steps in the inverse", "turning112"), ".2f"),
      code(lambda: 100 * min(dr_ratio_at_theta_max(m)() for m in ("p6", "p9")), ".0f"),
      code(lambda: 100 * max(dr_ratio_at_theta_max(m)() for m in ("p6", "p9")), ".0f")),
]


def survey(f, fmt=""):
    """A figure of ``make survey``'s results (survey.csv, survey.md): checked where the survey runs,
    tests/test_survey.py's end-to-end test (``check_survey``)."""
    return Source("survey", f, fmt)


def survey_rows(results):
    import csv
    with open(Path(results) / "survey.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def survey_worst(reduce=max, **where):
    def get(results):
        v = [float(r["worst_error_px"]) for r in survey_rows(results)
             if all(r[k] == x for k, x in where.items()) and r["worst_error_px"]]
        assert v, f"survey.csv: no rows with {where}"
        return reduce(v)
    return get


def survey_count(verdict=None):
    return lambda r: sum(1 for x in survey_rows(r) if verdict is None or x["verdict"] == verdict)


def survey_version(impl):
    def get(results):
        versions = {x["version"] for x in survey_rows(results) if x["implementation"] == impl}
        assert len(versions) == 1, (impl, versions)
        return versions.pop()
    return get


def survey_md(regex, group=1):
    return lambda results: re.search(regex, (Path(results) / "survey.md").read_text(), re.S).group(group)


def check_survey(results) -> list[str]:
    """The survey quotes against ``make survey``'s results: the mismatches (tests/test_survey.py)."""
    bad = []
    for quote in QUOTES:
        for m in quote.matches(page_path(quote.page).read_text()):
            for written, src in zip(m.groups(), quote.sources):
                if src.kind == "survey":
                    try:
                        got = src.render(results)
                    except (AssertionError, AttributeError, KeyError, OSError, ValueError) as e:
                        bad.append(f"{quote.page}: {quote.template!r}: its source fails: {e}")
                        continue
                    if not same(written, got):
                        bad.append(f"{quote.page}: {quote.template!r}: the page says {written}, the survey gives {got}")
    return bad


VERSIONS = ("gtsam", "pycolmap", "poselib", "projectaria-tools", "symforce")
QUOTES += [
    q(CF, "(`libvisp-dev` {}, `vpCameraParameters::", survey(lambda r: survey_version("visp")(r).split("-")[0].rsplit(".", 1)[0])),
    q(CF, "and OpenCV's C++ {} (the\nsetup's harness)", survey(lambda r: survey_version("opencv-cpp")(r).rsplit(".", 1)[0])),
    q(CF, "What the run of 2026-12-17 found ({} implementations, {} rows: {} exact, {} pass, {} fail,\n{} not graded, {} not compared, "
          "{} not applicable; gtsam {=" + "4.3.0" + "}, pycolmap {=4.2.1}, poselib {=2.0.5},\nprojectaria-tools {=2.3.0}, symforce-sym "
          "{=0.12.0}, OpenCV {=4.10.0} and Debian's {=4.6.0}, ViSP {=3.5.0},\ncamera-intrinsic-model {=0.8.1}, apex-camera-models {=0.4.0}):",
      survey(lambda r: len({x["implementation"] for x in survey_rows(r)})), survey(survey_count(), ","),
      *(survey(survey_count(v), ",") for v in ("exact", "pass", "fail", "not-graded", "not-compared", "not-applicable")),
      *(survey(survey_version(i)) for i in VERSIONS), survey(survey_version("opencv-python")),
      survey(survey_version("opencv-cpp")), survey(lambda r: survey_version("visp")(r).split("-")[0]),
      survey(survey_version("camera-intrinsic-model")), survey(survey_version("apex-camera-models"))),
    q(CF, "on `radius85` its rays from {}° on are wrong by up to\n{} px, silently", code(lambda: theta_d_crossing_deg("radius85"), ".0f"),
      survey(survey_worst(implementation="opencv-python", lens="radius85", direction="backward", tier="front"), ".1f")),
    q(CF, "Elsewhere EXACT forward, PASS\nbackward (≤ {} px), and with `criteria = (COUNT + EPS, 100, 1e-15)` EXACT ({} px)",
      survey(lambda r: max(float(x["worst_error_px"]) for x in survey_rows(r) if x["implementation"].startswith("opencv")
                           and x["direction"] == "backward" and x["verdict"] == "pass"), lambda v: bound(2)(v)),
      survey(survey_md(r"criteria = \(COUNT \+ EPS, 100, 1e-15\): EXACT, max error ([\d.e+-]+) px"))),
    q(CF, "sends every point with √(X² + Y²) ≤ {} to the principal point (the {} µm points, up to {} px\noff:",
      survey(survey_md(r"camera-intrinsic-model \| tolerance and ε options \| none: the on-axis branch \(√\(x² \+ y²\) ≤ ([\de.-]+),")),
      code(attr(V, "EDGE_RANGES", lambda v: min(v) * 1e6), "g"),
      survey(survey_worst(implementation="camera-intrinsic-model", direction="forward"), ".0f")),
    q(CF, "come back as θ = 180° (up to {} px:", survey(survey_worst(implementation="camera-intrinsic-model", lens="turning112",
                                                                     direction="backward"), ".0f")),
    q(CF, "Z < {} absolutely, so rays at {}° and every {} µm point are refused below 90°",
      survey(survey_md(r"GEOMETRIC_PRECISION = ([\de.-]+) \(absolute")), code(lambda: 90 * (1 - mod(V).LADDER_RIM), ".8f"),
      code(attr(V, "EDGE_RANGES", lambda v: min(v) * 1e6), "g")),
    q(CF, "is EXACT everywhere except the {} µm points (forward, up to {} px);", code(attr(V, "EDGE_RANGES", lambda v: min(v) * 1e6), "g"),
      survey(survey_worst(implementation="projectaria-tools", direction="forward"), ",.0f")),
    q(CF, "fails the same rows by up to {} px: its ε = {} under the square\nroot is absolute, and at ‖X‖ = {}, X² + Y² ≈ {} is only {} "
          "times larger.",
      survey(survey_worst(implementation="symforce", verdict="fail"), ".2f"),
      survey(survey_md(r"epsilon = ([\d.e+-]+): \(511"), lambda v: f"{float(v):.2g}"),
      code(attr(V, "EDGE_RANGES", min), "g"), code(attr(V, "EDGE_RANGES", lambda v: min(v) ** 2), "g"),
      survey(lambda r: 1e-12 / float(survey_md(r"epsilon = ([\d.e+-]+): \(511")(r)), lambda v: f"{round(v, -1):.0f}")),
    q(CF, "(up to {} px off on every\nlens past 90°)", survey(survey_worst(implementation="pycolmap", direction="backward", tier="back"),
                                                            ".0f")),
    q(CF, "the worst listed in `results/survey.md` at θ = {}° on `radius85`)",
      survey(survey_md(r"### gtsam backward.*?worst: row \d+ of `radius85_p9.json` \(θ = ([\d.]+)°"), lambda v: f"{float(v):.1f}")),
    q(CF, "Its `tol` option: {} (the default) gives\n{} px, {} gives {} px but refuses {} pixels instead of {}.",
      survey(survey_md(r"tol = ([\de.-]+) \(the default\)"), lambda v: v),
      survey(survey_md(r"tol = [\de.-]+ \(the default\): FAIL, max error ([\d.e+-]+) px"), lambda v: f"{float(v):.2g}"),
      survey(survey_md(r"tol = (1e-12): FAIL"), lambda v: v),
      survey(survey_md(r"tol = 1e-12: FAIL, max error ([\d.e+-]+) px"), lambda v: f"{float(v):.2g}"),
      survey(survey_md(r"tol = 1e-12: FAIL, max error [\d.e+-]+ px \((\d+) rows refused")),
      survey(survey_md(r"\(the default\): FAIL, max error [\d.e+-]+ px \((\d+) rows refused"))),
    q(CF, "**PoseLib** passes every graded tier (≤ {} px)", survey(survey_worst(implementation="poselib"), bound(2))),
    q(CF, "subnormal numbers (below {}, a different\none each run)", code(attr("kbref.check", "SUBNORMAL"), ".2g")),
]


T3 = "kbref.compare.paper.table3"
QUOTES += [
    q(S5, "(a fish-eye calibrated from one view of the plane, p6 and {} points)", paper()),
    q(S5, "rendered view of a {} × {} grid seen through JY left's p23 with {} px of noise", code(attr(T3, "FIG4_GRID", lambda v: v[0])),
      code(attr(T3, "FIG4_GRID", lambda v: v[1])), code(attr(T3, "FIG4_NOISE_PX"), "g")),
    q(S5, "p6 from those {} points reaches RMS {} px, and the image corrected to a pinhole\nwith that p6 has the board's lines "
          "straight to {} px",
      result(rjson("fig4.json", "n_points")), result(rjson("fig4.json", "rms_px"), ".3f"), result(rjson("fig4.json", "worst_px"), ".2f")),
]


QUOTES += [
    q(FM_, "the same p9 on the same camera gives {}° on\nthe tutorial's {} views", code(shown(TU, r"theta_max ([\d.]+)$"), ".1f"),
      code(shown(TU, r"^kbref residuals: (\d+) views"))),
    q(FM_, "{}° on all 34\n([from-mrcal.md](from-mrcal.md)) and {}° on the comparison's 28 (above), because the data stop at\n"
          "about {}°",
      code(shown("from-mrcal.md", r"r\(theta_max = ([\d.]+) deg\)"), ".2f"),
      result(calfile("opencv-jy-left", "p9_train", "theta_max"), lambda v: f"{math.degrees(v):.1f}"),
      result(calfile("opencv-jy-left", "p9_train", "theta_data_max"), lambda v: f"{math.degrees(v):.0f}")),
]


def shown_range(page, first):
    """The range ‖X‖ of a point printed on a checked transcript line starting with ``first``."""
    def get():
        from tests.doc_transcripts import transcripts
        for _, _, out in transcripts(ROOT / "docs" / page):
            for line in out:
                if line.startswith(first):
                    return math.hypot(*(float(x) for x in line.split(",")[:3]))
        raise AssertionError(f"{page}: no checked line starts with {first!r}")
    return get


QUOTES += [
    q(TU, "px at {} m, 0.340 px at {} m, for one pixel", code(shown_range(TU, "0.2999"), ".2f"), code(shown_range(TU, "300,100"), ".0f")),
]
