"""The conformance check as a Python API, for another project's test suite. NOT IN PAPER.

``kbref check`` grades an implementation's CSV outputs against a conformance file; this module
grades the implementation itself, called in-process on the same files, with the same grades
(EXACT, PASS, FAIL, NOT-COMPARED: ``check.grade``) and the same diagnosis (``check.report_text``:
θ bands, failing rows, hints). The conformance files ship with kbref (``vector_dir``).

An implementation is one or two functions of the file's parameters, exactly as the file writes
them (``params``: paper symbols k1…k5, mu, mv, u0, v0, … or, in ``*_kb4.json``, OpenCV's fx, fy,
cx, cy, k1…k4):

    project(params: dict, points: (N, 3) array) -> (N, 2) pixels
    unproject(params: dict, pixels: (N, 2) array) -> (N, 2) (θ, φ) in radians, or (N, 3) rays

A row the implementation cannot answer is NaN: a refusal, which fails inside the file's field in
a graded tier (the model is defined there). ``domain="front"`` says the API works on the plane
Z = 1 (x/z, y/z, as OpenCV's and PoseLib's do): rays at or beyond 90° are then not graded,
whatever it returns for them (``check.TIERS``, docs/conformance.md). Pixels have their origin at the centre of the
top-left pixel (docs/conventions.md).

    from kbref import oracle

    def test_my_kb4():
        oracle.assert_conforms(my_project, oracle.vector_files(convention="kb4"), unproject=my_unproject)
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import check, forward
from .errors import InputError

BACKWARD = ("backward_exact", "backward_taylor")


def vector_dir() -> Path:
    """The folder of the shipped conformance files: the package's ``conformance`` data in an
    installed kbref, ``fixtures/conformance`` in the source tree."""
    here = Path(__file__).resolve().parent
    for d in (here / "conformance", here.parent / "fixtures" / "conformance"):
        if d.is_dir() and any(d.glob("*.json")):
            return d
    raise InputError(f"the conformance files are not installed (no {here / 'conformance'}); reinstall kbref")


def vector_files(convention: str | None = None, model: str | None = None) -> list[Path]:
    """The shipped conformance files, sorted by name; ``convention`` "paper" or "kb4", ``model``
    "p6", "p9" or "p23" select among them."""
    if convention not in (None, "paper", "kb4"):
        raise InputError(f"convention: expected 'paper' or 'kb4', got {convention!r}")
    out = []
    for f in sorted(vector_dir().glob("*.json")):
        kb4 = f.stem.endswith("_kb4")
        stem_model = f.stem[:-4].rsplit("_", 1)[-1] if kb4 else f.stem.rsplit("_", 1)[-1]
        if convention is not None and kb4 != (convention == "kb4"):
            continue
        if model is not None and stem_model != model:
            continue
        out.append(f)
    if not out:
        raise InputError(f"no shipped conformance file has convention={convention!r}, model={model!r}")
    return out


def _resolve(vectors) -> list[Path]:
    """A file, a name of a shipped file (with or without .json), or a list of either."""
    items = [vectors] if isinstance(vectors, (str, Path)) else list(vectors)
    if not items:
        raise InputError("vectors: no conformance file given")
    out = []
    for v in items:
        p = Path(v)
        if not p.exists():
            shipped = vector_dir() / (p.name if p.suffix == ".json" else p.name + ".json")
            if not shipped.exists():
                raise InputError(f"{v}: no such conformance file (nor a shipped one of that name)")
            p = shipped
        out.append(p)
    return out


def _call(fn, params: dict, inputs: np.ndarray, name: str, path: Path, cols: int) -> np.ndarray:
    try:
        out = np.asarray(fn(dict(params), inputs.copy()), dtype=float)
    except Exception as e:  # noqa: BLE001 - the implementation's own failure is reported, as a verdict would be
        raise AssertionError(f"{path.name}: {name} raised {type(e).__name__}: {e}") from e
    if out.shape == (len(inputs), 3) and cols == 2:       # rays → (θ, φ) by forward.directions
        tp = np.full((len(out), 2), np.nan)                # NaN rows stay unsupported
        finite = np.all(np.isfinite(out), axis=1)
        zero = finite & np.all(out == 0, axis=1)
        tp[zero] = np.inf                                  # a zero "ray" has no direction: a failure, not the axis
        ok = finite & ~zero
        if ok.any():
            tp[ok] = np.column_stack(forward.directions(out[ok]))
        out = tp
    if out.shape != (len(inputs), cols):
        raise AssertionError(f"{path.name}: {name} returned shape {out.shape}, expected ({len(inputs)}, {cols})"
                             + (" or rays (N, 3)" if cols == 2 and name == "unproject" else ""))
    return out


@dataclass
class Verdict:
    """The graded outcome of an implementation on a set of conformance files."""
    reports: list            # check.Report, one per (file, what)

    @property
    def ok(self) -> bool:
        return all(r.status == 0 for r in self.reports)

    @property
    def failed(self) -> list:
        return [r for r in self.reports if r.status != 0]

    def summary(self) -> str:
        """One line per graded output: file, what, verdict, max error."""
        rows = []
        for r in self.reports:
            me = "—" if r.max_error_px is None else f"{r.max_error_px:.3e} px"
            rows.append(f"{Path(r.vectors).name:<28} {r.what:<16} {r.verdict.upper():<13} max error {me}  "
                        f"({r.tier_summary})")
        return "\n".join(rows)

    def text(self, only_failed: bool = False) -> str:
        """The full reports, as ``kbref check`` prints them."""
        return "\n\n".join(check.report_text(r) for r in (self.failed if only_failed else self.reports))


def check_implementation(project=None, vectors=None, unproject=None, backward: str = "backward_exact",
                         tolerance_px: float | None = None, require_all: bool = False,
                         domain: str = "full") -> Verdict:
    """Grade ``project`` (and ``unproject``) on ``vectors`` (default: every shipped file): the
    forward model against each file's ``pixels``, the backward one against its ``backward``
    ("backward_exact", or "backward_taylor" for Eq. 16's first-order inverse)."""
    if project is None and unproject is None:
        raise InputError("give project, unproject or both")
    if backward not in BACKWARD:
        raise InputError(f"backward: expected one of {', '.join(BACKWARD)}, got {backward!r}")
    reports = []
    for path in _resolve(vector_files() if vectors is None else vectors):
        d = check.load_vectors(path)
        params = {k: float(x) for k, x in d["params"].items()}
        for what, fn, name in (("pixels", project, "project"), (backward, unproject, "unproject")):
            if fn is None:
                continue
            inputs = np.asarray(d[check.INPUTS[what]], float)
            out = _call(fn, params, inputs, name, path, 2)
            unsupported = np.any(np.isnan(out), axis=1)
            rows = np.arange(len(out)) + 2          # the CSV line the row would have under a header line
            reports.append(check.grade(d, out, rows, unsupported, what, path, f"{name}()", tolerance_px, require_all,
                                       domain))
    return Verdict(reports)


def assert_conforms(project=None, vectors=None, unproject=None, backward: str = "backward_exact",
                    tolerance_px: float | None = None, require_all: bool = False,
                    domain: str = "full") -> Verdict:
    """``check_implementation``, failing the calling test (AssertionError) with the diagnosis of
    every failing output when any fails; the Verdict otherwise."""
    __tracebackhide__ = True                  # pytest: the failure is the report, not this frame
    v = check_implementation(project, vectors, unproject, backward, tolerance_px, require_all, domain)
    if not v.ok:
        raise AssertionError(f"{len(v.failed)} of {len(v.reports)} conformance outputs fail:\n"
                             f"{v.summary()}\n\n{v.text(only_failed=True)}")
    return v
