"""``make mutants`` in CI (issue #33): every curated mutant of tests/suite_mutants.py is killed by the
tests named for it, and the unmutated copy passes them (the study's own check)."""
import subprocess
import sys

import pytest

from tests.conftest import ROOT


@pytest.mark.slow
def test_every_curated_mutant_is_killed():
    r = subprocess.run([sys.executable, "-m", "tests.suite_mutants"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    from tests.suite_mutants import MUTANTS
    assert f"{len(MUTANTS)} of {len(MUTANTS)} killed" in r.stdout
