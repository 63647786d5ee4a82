"""Every number the documentation quotes has a source, and (slow) still equals it: the registry is
tests/doc_numbers.py, whose docstring gives the rules."""
import inspect
import re
from collections import Counter
from pathlib import Path

import pytest

from tests import doc_numbers as D
from tests.conftest import ROOT
from tests.doc_transcripts import transcripts

PAGES = sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]


def page_name(path: Path) -> str:
    return path.name


def printed_numbers(page: Path) -> list[float]:
    """Numbers on the checked lines of the page's console transcripts (tests/doc_transcripts.py
    runs every command and requires each line not reduced to an ellipsis)."""
    lines = [ln for _, _, out in transcripts(page) for ln in out if ln.strip() not in ("…", "...", "")]
    return [D.value(m.group()) for ln in lines for m in re.finditer(D.NUMBER, ln) if re.search(r"\d", m.group())]


def quotes_of(name: str):
    return [x for x in D.QUOTES if x.page == name]


def covered_spans(text: str, name: str):
    """(start, end) character spans of the numbers every quote's matches stand for (a number written
    in a quote's text is not accounted for by it), and the quotes that match nowhere."""
    spans, missing = [], []
    for quote in quotes_of(name):
        found = quote.matches(text)
        if not found:
            missing.append(quote.template)
        spans += [m.span(g) for m in found for g in range(1, len(quote.sources) + 1)]     # the numbers, not the text
    return spans, missing


def unaccounted(path: Path):
    text = path.read_text()
    offsets = [0]
    for line in text.splitlines(keepends=True):
        offsets.append(offsets[-1] + len(line))
    spans, missing = covered_spans(text, page_name(path))
    printed = printed_numbers(path)
    out = []
    for line, a, b, token in D.tokens(text):
        if token in D.MATH:
            continue
        at = offsets[line - 1]
        if any(s <= at + a + k < e for s, e in spans for k in (0, 1)):      # the number (after a sign) is a quote's
            continue
        if any(D.printed_as(token, x) for x in printed):
            continue
        out.append(f"{path.name}:{line}: {token}")
    return out, missing


@pytest.mark.parametrize("path", PAGES, ids=page_name)
def test_every_number_of_the_page_has_a_source(path):
    out, missing = unaccounted(path)
    assert not missing, f"{path.name}: quotes of tests/doc_numbers.py that no longer match the page: {missing}"
    assert not out, ("numbers with no source (add a quote to tests/doc_numbers.py, or take the number out):\n"
                     + "\n".join(out))


def test_the_scanner_finds_what_a_reader_calls_a_number():
    # the token rules on sentences of the kinds the pages hold (expected: read off by eye)
    text = ("p9 0.4815 px (held out 0.4746 px), 12 views at 1.1 m, Eq. (16) of Section 5.3, E7, mu/mv = 0.42,\n"
            "the ranges 10⁻⁶ and 1e6, p23 and OPENCV8, `--tolerance-px 0.5`, 1,977 px, Table 2, 34 views,\n"
            "Sections 4.1 and 5.1, Eqs. (8)–(9), in 10 of 12 cases\n"
            "## 2.1 Heading\n```\n0.25 px\n```\n")
    assert [t for *_, t in D.tokens(text)] == ["0.4815 px", "0.4746 px", "12 views", "1.1 m", "0.42", "10⁻⁶",
                                               "1e6", "1,977 px", "34 views", "10 of 12"]
    assert D.value("10⁻⁶") == 1e-6 and D.value("1,977 px") == 1977 and D.value("−0.649") == -0.649
    assert D.digits("0.4815 px") == 4 and D.digits("1,977 px") == 0


def test_code_paper_and_checked_sources_hold_now():
    paper = D.paper_strings()
    bad = []
    for quote in D.QUOTES:
        text = D.page_path(quote.page).read_text()
        for m in quote.matches(text):
            for written, src in zip(m.groups(), quote.sources):
                if src.kind == "code":
                    try:
                        got = src.render()
                    except (AssertionError, KeyError, OSError, ValueError, AttributeError) as e:
                        bad.append(f"{quote.page}: {quote.template!r}: its source fails: {e}")
                        continue
                    if not D.same(written, got):
                        bad.append(f"{quote.page}: {quote.template!r}: the page says {written}, kbref gives {got}")
                elif src.kind == "paper" and D.bare(written) not in paper:
                    bad.append(f"{quote.page}: {written} is not a number the paper prints")
                elif src.kind == "checked":
                    path, _, func = src.why.partition("::")
                    body = (ROOT / path).read_text()
                    if not re.search(rf"^def {func}\(", body, re.M) or quote.page not in inspect.cleandoc(body):
                        bad.append(f"{quote.page}: {src.why} does not exist or does not read the page")
    assert not bad, "\n".join(bad)


def test_given_numbers_say_why():
    kinds = Counter(s.why.split(":")[0] for x in D.QUOTES for s in x.sources if s.kind == "given")
    assert set(kinds) <= {g.rstrip(":") for g in D.GIVEN}, kinds


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """A full ``make tables`` run (the default, not QUICK) into a scratch folder: ~2 min on 2 cores."""
    from kbref.compare import tables
    out = tmp_path_factory.mktemp("results")
    assert tables.main(["--results", str(out), "--no-doc-figures"]) == 0
    return out


@pytest.mark.slow
def test_quoted_results_are_what_make_tables_prints_now(results):
    bad = []
    for quote in D.QUOTES:
        text = D.page_path(quote.page).read_text()
        for m in quote.matches(text):
            for written, src in zip(m.groups(), quote.sources):
                if src.kind in ("result", "study"):
                    try:
                        got = src.render(results) if src.kind == "result" else src.render()
                    except (AssertionError, KeyError, OSError, ValueError) as e:
                        bad.append(f"{quote.page}: {quote.template!r}: its source fails: {e}")
                        continue
                    if not D.same(written, got):
                        bad.append(f"{quote.page}: {quote.template!r}: the page says {written}, the run gives {got}")
    assert not bad, "\n".join(bad)


@pytest.mark.slow
def test_every_figure_of_the_run_passes_the_legibility_check(results):
    """REPORT.md's figures, as the same full run saved them: each plot is in figure_checks.md with no
    problem (compare/common/plotting.legibility), and no plot escaped the check (only the rendered
    sample images of Section 5.3, raw pixels, are not plots)."""
    rows = dict(re.findall(r"^\| (\S+\.png) \| (.*) \|$", (results / "figure_checks.md").read_text(), re.M))
    saved = {p.name for p in (results / "figures").glob("*.png") if not p.name.startswith("section53_view")}
    assert saved and saved <= set(rows), saved - set(rows)
    assert {k: v for k, v in rows.items() if v != "none"} == {}
