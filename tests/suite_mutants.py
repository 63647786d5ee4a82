"""The suite's mutation study (``make mutants``; issue #33): realistic bugs put into kbref one at a
time, each in a scratch copy of the repository, and the test files that must catch each run
against it. A mutant is *killed* when those tests fail. Prints one line per mutant, the survivors
and the score; exit 1 if any mutant survives.

Each entry: (name, file, the text replaced (exactly once), the replacement, pytest arguments).
The scratch copy is imported as ``kbref`` (a ``kbref`` link to its reference/, ``kbref/compare`` to
its compare/, ahead of the editable install on PYTHONPATH) and has its engine built from its own
(possibly mutated) kb.c. The tests named are those that hold the behaviour each bug breaks, never
tests/test_docs.py or tests/test_docs_pages.py (a transcript catching a bug is not a test of it).
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

MUTANTS = [
    ("field edge outside r(θmax) instead of inside", "reference/backward.py",
     "radial.r_of_theta(theta_max, k) * (1 - FIELD_EDGE_REL)", "radial.r_of_theta(theta_max, k) * (1 + FIELD_EDGE_REL)",
     ["tests/test_gaps.py", "-k", "field_edge"]),
    ("kb.c has_asymmetric looks at l and i only", "reference/engine/kb.c",
     "for (int i = L1; i < MU; i++)", "for (int i = L1; i < M1; i++)",
     ["tests/test_gaps.py", "-k", "asymmetric_family"]),
    ("csvio.c rounds a tie at the 18th digit up instead of to even", "reference/engine/csvio.c",
     "if (r > half || (r == half && (q & 1))) q++;", "if (r >= half) q++;",
     ["tests/test_csv_fast.py", "-k", "written_as_python"]),
    ("the unsupported mask not reset between CSV chunks", "reference/io.py",
     "                yield chunk()\n                vals, where, unsup = fresh()",
     "                yield chunk()\n                vals, where, _ = fresh()",
     ["tests/test_gaps.py", "-k", "chunk"]),
    ("image-circle radius with θ² for θ³", "reference/initialization.py",
     "rmax = k[0] * tmax + k[1] * tmax ** 3", "rmax = k[0] * tmax + k[1] * tmax ** 2",
     ["tests/test_gaps.py", "-k", "image_circle"]),
    ("the staged Step 4 skips its first stage", "reference/calibration.py",
     'for stage in (spec.stages if step4 == "staged" else (model,)):',
     'for stage in (spec.stages[1:] if step4 == "staged" and len(spec.stages) > 1 else (model,)):',
     ["tests/test_gaps.py", "-k", "staged_step4"]),
    ("PASS tolerance 1e-2 px instead of 1e-3", "reference/check.py",
     "DEFAULT_TOLERANCE_PX = 1e-3", "DEFAULT_TOLERANCE_PX = 1e-2",
     ["tests/test_gaps.py", "-k", "pass_tolerance"]),
    ("CSV written with 15 significant digits", "reference/io.py",
     'f"{v:.17g}" for v in row', 'f"{v:.15g}" for v in row',
     ["tests/test_gaps.py", "-k", "round_trip"]),
    ("σ̂² = SSR/(2N) instead of SSR/dof", "reference/uncertainty.py",
     "return float(np.sqrt(ssr / dof)) if dof > 0", "return float(np.sqrt(ssr / n_residuals)) if dof > 0",
     ["tests/test_gaps.py", "-k", "degrees_of_freedom"]),
    ("aspect component with the tangential term's sign flipped", "reference/models.py",
     'num = (k @ self.G @ v[P.L]) * v[P.INDEX["i3"]] - (k @ self.G @ v[P.M]) * v[P.INDEX["j4"]]',
     'num = (k @ self.G @ v[P.L]) * v[P.INDEX["i3"]] + (k @ self.G @ v[P.M]) * v[P.INDEX["j4"]]',
     ["tests/test_determinedness.py", "-k", "aspect_component"]),
    ("the propagated covariance without the poses' coupling to the intrinsics", "reference/reduced.py",
     'ga - np.einsum("jla,mkjl->mka", self.Rba, yb)', "ga",
     ["tests/test_reduced.py", "-k", "dense_jacobian"]),
    ("the backward error counting pixels where Eq. (16) is undefined", "reference/backward.py",
     "            inside &= in_d", "            pass",
     ["tests/test_determinedness.py", "-k", "undefined"]),
    ("the engine choice ignoring an explicit argument", "reference/compute.py",
     "    if engine is not None:\n        return _checked(engine, \"engine\")",
     "    if engine is not None and _setting is None:\n        return _checked(engine, \"engine\")",
     ["tests/test_engine.py", "-k", "which_engine"]),
]


def scratch_copy(dest: Path) -> None:
    """The work tree as git sees it (tracked files, and untracked ones it does not ignore), a ``kbref``
    package layout over it."""
    files = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                           capture_output=True, check=True).stdout.split(b"\0")
    for f in filter(None, (x.decode() for x in files)):
        if (ROOT / f).is_file():
            (dest / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / f, dest / f)
    (dest / "_pkg").mkdir()
    (dest / "_pkg" / "kbref").symlink_to(dest / "reference")
    (dest / "reference" / "compare").symlink_to(dest / "compare")


def build_engine(dest: Path) -> None:
    subprocess.run([sys.executable, "-W", "ignore", "setup.py", "-q", "build_ext", "--inplace"], cwd=dest,
                   capture_output=True, check=True)


def run_one(base: Path, mutant, log=print) -> tuple[bool, str]:
    """Apply one mutant to a fresh copy of ``base``; (killed, the tests' last line)."""
    name, file, old, new, tests = mutant
    with tempfile.TemporaryDirectory(prefix="kbref-mutant-") as tmp:
        d = Path(tmp) / "repo"
        shutil.copytree(base, d, symlinks=True)
        (d / "reference" / "compare").unlink()
        (d / "_pkg" / "kbref").unlink()
        (d / "_pkg" / "kbref").symlink_to(d / "reference")
        (d / "reference" / "compare").symlink_to(d / "compare")
        path = d / file
        text = path.read_text()
        if text.count(old) != 1:
            raise SystemExit(f"mutant {name!r}: {file} has {text.count(old)} copies of the text to replace (expected 1)")
        path.write_text(text.replace(old, new))
        if file.endswith((".c", ".h")):
            build_engine(d)
        env = {**os.environ, "PYTHONPATH": f"{d / '_pkg'}{os.pathsep}{d}"}
        r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", *tests], cwd=d,
                           capture_output=True, text=True, env=env)
        last = (r.stdout.strip().splitlines() or [""])[-1]
        return r.returncode != 0, last


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.suite_mutants", description=__doc__.split("\n")[0])
    ap.add_argument("-k", default=None, help="only the mutants whose name contains this text")
    a = ap.parse_args(argv)
    chosen = [m for m in MUTANTS if a.k is None or a.k in m[0]]
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="kbref-mutants-") as tmp:
        base = Path(tmp) / "base"
        scratch_copy(base)
        build_engine(base)
        # the unmutated copy must pass every listed test, or a "kill" would mean nothing
        for m in chosen:
            killed, last = run_one(base, (m[0], m[1], m[2], m[2], m[4]))      # the text replaced by itself
            if killed:
                print(f"kbref mutants: the unmutated copy fails {' '.join(m[4])}: {last}", file=sys.stderr)
                return 2
        survivors = []
        for k, m in enumerate(chosen, 1):
            killed, last = run_one(base, m)
            print(f"[{k}/{len(chosen)}] {'killed  ' if killed else 'SURVIVED'} {m[0]}  ({m[1]}; {last})", flush=True)
            if not killed:
                survivors.append(m[0])
    print(f"kbref mutants: {len(chosen) - len(survivors)} of {len(chosen)} killed"
          + (f"; survivors: {'; '.join(survivors)}" if survivors else "") + f" ({time.perf_counter() - t0:.0f} s)")
    return 1 if survivors else 0


if __name__ == "__main__":
    sys.exit(main())
