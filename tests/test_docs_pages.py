"""The teaching pages run as written: every console command of docs/tutorial.md,
docs/from-opencv.md, docs/from-mrcal.md and docs/model-error.md, and every line they show printed
(tests/doc_transcripts.py: one source for the page and the test). The teaching figures are
made by `make docs` (compare/docs_figures.py) and are in docs/figures."""
import pytest

from kbref.compare import docs_figures
from tests.conftest import ROOT
from tests.doc_transcripts import check_page

PAGES = ("tutorial.md", "from-opencv.md", "from-mrcal.md", "model-error.md")


@pytest.mark.slow
@pytest.mark.parametrize("page", PAGES)
def test_page_runs_as_written(page, tmp_path):
    check_page(ROOT / "docs" / page, tmp_path, minimum=3)


def test_teaching_figures_exist_and_are_shown():
    text = "".join((ROOT / "docs" / p).read_text() for p in PAGES + ("section2.md", "section4.md"))
    for name in docs_figures.FIGURES:
        assert (ROOT / "docs" / "figures" / name).exists(), f"{name}: run make docs"
        assert f"figures/{name}" in text, f"{name} is shown on no page"


def test_the_centroid_bias_the_tutorial_quotes(tmp_path):
    # the tutorial's 0.40 px RMS and 1.09 px maximum for a board tilted 45° come from this figure's
    # computation (kbref.centroid, Eq. 19)
    rms, mx = docs_figures.centroid_bias(tmp_path / "c.png")
    text = (ROOT / "docs" / "tutorial.md").read_text()
    assert f"{rms:.2f} px RMS" in text and f"up to {mx:.2f} px" in text
