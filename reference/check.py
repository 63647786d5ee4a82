"""``kbref check``: grade another implementation's outputs against a conformance file.

NOT IN PAPER — the oracle kbref offers other implementations (docs/conformance.md).

The other implementation reads ``points`` (for ``pixels``) or ``query_pixels`` (for
``backward_*``) from the JSON file, in order, and writes one CSV row per input: ``u,v`` for
pixels, ``theta,phi`` (radians) for a backward model. Every output is judged in pixels:

- forward rows by the distance between the pixel written and the expected pixel;
- backward rows by re-projecting both rays, the one written and the expected one, with the
  reference model of the file (Eqs. 6–12) and measuring the distance between the two pixels;
  the angle between the rays is reported too. φ's range ((−π, π] or [0, 2π)) and its
  arbitrary value on the optical axis therefore do not matter.

Grades: EXACT when every compared row is within ``EXACT_PX``; PASS within the tolerance
(``DEFAULT_TOLERANCE_PX`` unless given), with a "not exact" note; FAIL otherwise, or when a row
is non-finite. A row is ``unsupported`` when any of its cells is the word ``unsupported`` (and,
with ``nan_unsupported``, when any cell is NaN): such rows are counted, listed by θ and not
compared; ``require_all`` makes them failures. When no row is compared the verdict is
NOT-COMPARED, never a bare FAIL.

Exit status: 0 for EXACT or PASS; 1 for FAIL or NOT-COMPARED; 2 for unreadable or malformed
input (the message names the file, line and column).
"""
from __future__ import annotations

import json
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from . import forward
from .errors import InputError
from .io import iter_csv, load_json, number, number_rows, quote
from .vectors import FORMAT, case_params, ray_angle

#: EXACT: what two correct float64 implementations of the same formula agree to (the
#: conformance files' own tolerance; Octave and OpenCV's C++ reach 1e-12 px on them).
EXACT_PX = 1e-9
#: PASS: 1e-3 px. Real calibrations here end at 0.061–0.5 px RMS (docs/conformance.md#grades), so
#: an implementation within 1e-3 px changes such an error by less than 0.02 % (in quadrature); a
#: correct float32 implementation (2.9e-4 px at worst on these files, tests/test_mutations.py) or a
#: loosely converged inverse passes, and a principal point off by 0.5 px fails by 500×.
DEFAULT_TOLERANCE_PX = 1e-3
WHATS = ("pixels", "backward_taylor", "backward_exact")
COLUMNS = {"pixels": ("u", "v"), "backward_taylor": ("theta", "phi"), "backward_exact": ("theta", "phi")}
INPUTS = {"pixels": "points", "backward_taylor": "query_pixels", "backward_exact": "query_pixels"}
#: Failing rows listed, largest first.
WORST_SHOWN = 10
#: θ bands of the breakdown: (label, lower bound, upper bound) in radians, lower ≤ θ < upper;
#: the axis and 90° are bands of their own (90°: within 1e-9 rad).
_R90 = np.pi / 2
BANDS = (
    ("on the axis (θ = 0)", 0.0, 0.0),
    ("0 < θ < 1e-6 rad", 0.0, 1e-6),
    ("1e-6 rad ≤ θ < 10°", 1e-6, np.radians(10)),
    ("10° ≤ θ < 45°", np.radians(10), np.radians(45)),
    ("45° ≤ θ < 80°", np.radians(45), np.radians(80)),
    ("80° ≤ θ < 90°", np.radians(80), _R90 - 1e-9),
    ("θ = 90° (Z = 0)", _R90 - 1e-9, _R90 + 1e-9),
    ("beyond 90° (Z < 0)", _R90 + 1e-9, np.inf),
)
_KEYS = ("format", "model", "params", "theta_max", "points", "pixels", "query_pixels",
         "backward_taylor", "backward_exact", "tolerance")


def load_vectors(path) -> dict:
    """A conformance file, validated field by field (every error names the field): the model and
    its parameters (paper or KB4 convention), θmax, the rows of points (X, Y, Z), pixels and
    query pixels (u, v), the backward outputs (θ, φ), with matching counts, and positive
    tolerances. Adds ``_params`` (the p23 vector)."""
    d = load_json(path, "conformance file")
    if not isinstance(d, dict):
        raise InputError(f"{path}: expected a JSON object ({FORMAT})")
    if d.get("format") != FORMAT:
        raise InputError(f"{path}: field 'format' is {quote(d.get('format'))}, expected {FORMAT!r}")
    for k in _KEYS:
        if k not in d:
            raise InputError(f"{path}: missing field {k!r}")
    if d.get("convention", "paper") not in ("paper", "kb4"):
        raise InputError(f"{path}: field 'convention' is {quote(d.get('convention'))}, expected 'paper' or 'kb4'")
    out = dict(d)
    out["_params"] = case_params(d, where=f"{path}: params")
    number(d["theta_max"], f"{path}: theta_max")
    for key, cols in (("points", ("X", "Y", "Z")), ("pixels", ("u", "v")), ("query_pixels", ("u", "v")),
                      ("backward_taylor", ("theta", "phi")), ("backward_exact", ("theta", "phi"))):
        out[key] = number_rows(d[key], cols, f"{path}: {key}")
    for a, b in (("points", "pixels"), ("query_pixels", "backward_taylor"), ("query_pixels", "backward_exact")):
        if len(out[a]) != len(out[b]):
            raise InputError(f"{path}: {len(out[a])} {a} but {len(out[b])} {b} (expected one per {a[:-1]})")
    tol = d["tolerance"]
    if not isinstance(tol, dict) or set(tol) < {"pixels", "angles"}:
        raise InputError(f"{path}: tolerance must be an object with 'pixels' and 'angles', got {quote(tol)}")
    for k in ("pixels", "angles"):
        if not number(tol[k], f"{path}: tolerance.{k}") > 0:
            raise InputError(f"{path}: tolerance.{k} must be > 0, got {tol[k]!r}")
    return out


def read_outputs(vectors: dict, output_path, what: str, nan_unsupported: bool = False):
    """The other implementation's CSV: (values (N, 2), CSV line of each row (N,), unsupported
    mask (N,)). One row per input, in order; backward θ must not exceed π and φ must lie in
    [−π, 2π] (radians: a file in degrees is refused with that hint). A negative θ is not a unit
    mistake but a wrong answer (a diverged inverse): such rows are graded, and fail."""
    cols = COLUMNS[what]
    n_expected = len(vectors[what])
    src = INPUTS[what]
    vals, lines, unsup = [], [], []
    n = 0
    from . import compute
    rows = iter_csv(output_path, cols, unsupported="unsupported", nonfinite=True, fast=compute.csv_rows())
    for ln, v, u in rows:                                                                     # streamed
        if n + len(v) > n_expected:
            raise InputError(f"{output_path}: line {ln[n_expected - n]}: more than {n_expected} rows "
                             f"(one per entry of '{src}' in the conformance file)")
        n += len(v)
        vals.append(v), lines.append(ln), unsup.append(u)
    out = np.concatenate(vals) if vals else np.zeros((0, 2))
    line = np.concatenate(lines) if lines else np.zeros(0, np.int64)
    mask = np.concatenate(unsup) if unsup else np.zeros(0, bool)
    if len(out) != n_expected:
        raise InputError(f"{output_path}: {len(out)} rows, expected {n_expected} "
                         f"(one per entry of '{src}' in the conformance file)")
    if nan_unsupported:
        mask = mask | np.any(np.isnan(out), axis=1)
    if what != "pixels":
        th, ph = out[:, 0], out[:, 1]
        for name, x, lo, hi, rng in (("theta", th, -np.inf, np.pi, "[0, π]"), ("phi", ph, -np.pi, 2 * np.pi, "[−π, 2π]")):
            bad = np.flatnonzero(np.isfinite(x) & ((x < lo - 1e-12) | (x > hi + 1e-12)))
            if bad.size:
                i = bad[0]
                raise InputError(f"{output_path}: line {line[i]}, column {name}: {x[i]!r} is outside {rng} "
                                 f"({bad.size} rows): backward outputs are in radians — degrees?")
    return out, line, mask


@dataclass
class Report:
    """The graded outcome of one output file (``--json`` prints it as an object)."""
    vectors: str
    output: str
    what: str
    model: str
    convention: str
    rows: int
    compared: int
    unsupported: int
    nonfinite: int
    tolerance_px: float
    exact_px: float
    verdict: str                     # exact, pass, fail, not-compared
    max_error_px: float | None
    rms_error_px: float | None
    max_ray_angle_rad: float | None
    failed: int
    unsupported_theta_deg: list | None
    bands: list = field(default_factory=list)
    worst: list = field(default_factory=list)
    hints: list = field(default_factory=list)

    @property
    def status(self) -> int:
        return 0 if self.verdict in ("exact", "pass") else 1


def _band_of(theta):
    idx = np.full(theta.shape, len(BANDS) - 1)
    for b, (_, lo, hi) in reversed(list(enumerate(BANDS))):
        inside = (theta == 0) if b == 0 else ((theta >= lo) & (theta < hi) & (theta > 0))
        idx[inside] = b
    return idx


def _inputs_theta_phi(vectors: dict, what: str):
    """θ, φ of every row: of the point (forward) or of the expected ray (backward)."""
    if what == "pixels":
        return forward.directions(np.asarray(vectors["points"], float))
    e = np.asarray(vectors[what], float)
    return e[:, 0], e[:, 1]


def grade(vectors: dict, out, lines, unsupported, what: str, vectors_path="", output_path="",
          tolerance_px: float | None = None, require_all: bool = False) -> Report:
    """Grade outputs already read (``read_outputs``) against a loaded conformance file."""
    tol = DEFAULT_TOLERANCE_PX if tolerance_px is None else float(tolerance_px)
    p = vectors["_params"]
    expected = np.asarray(vectors[what], float)
    theta, phi = _inputs_theta_phi(vectors, what)
    n = len(expected)
    compared = ~unsupported
    finite = np.all(np.isfinite(out), axis=1)
    err = np.full(n, np.nan)
    angle = np.full(n, np.nan)
    px_exp = expected if what == "pixels" else None
    px_got = None
    with np.errstate(all="ignore"):
        if what == "pixels":
            px_got = out
        else:
            px_exp = forward.project_directions(expected[:, 0], expected[:, 1], p)
            px_got = np.full_like(px_exp, np.nan)
            ok = compared & finite
            px_got[ok] = forward.project_directions(out[ok, 0], out[ok, 1], p)
            angle[ok] = ray_angle(expected[ok], out[ok])
        ok = compared & finite
        err[ok] = np.hypot(*(px_got[ok] - px_exp[ok]).T)
    err[compared & ~finite] = np.inf
    negative = compared & finite & (out[:, 0] < -1e-12) if what != "pixels" else np.zeros(n, bool)
    failed = compared & (~(err <= tol) | negative)
    n_cmp = int(compared.sum())
    if n_cmp == 0:
        verdict = "not-compared"
    elif failed.any() or (require_all and unsupported.any()):
        verdict = "fail"
    elif np.all(err[compared] <= EXACT_PX):
        verdict = "exact"
    else:
        verdict = "pass"
    band = _band_of(theta)
    bands = []
    for b, (label, _, _) in enumerate(BANDS):
        inb = band == b
        if not inb.any():
            continue
        e = err[inb & compared]
        bands.append({"band": label, "rows": int(inb.sum()), "unsupported": int((inb & unsupported).sum()),
                      "compared": int((inb & compared).sum()), "failed": int((inb & failed).sum()),
                      "max_error_px": float(np.max(e)) if e.size else None})
    order = np.flatnonzero(failed)
    order = order[np.argsort(-np.nan_to_num(err[order], nan=np.inf), kind="stable")][:WORST_SHOWN]
    src = np.asarray(vectors[INPUTS[what]], float)
    worst = [{"index": int(i), "line": int(lines[i]), "theta_deg": float(np.degrees(theta[i])),
              "phi_deg": float(np.degrees(phi[i])), "input": src[i].tolist(), "expected": expected[i].tolist(),
              "got": out[i].tolist(), "error_px": float(err[i]),
              "ray_angle_rad": None if what == "pixels" or not np.isfinite(angle[i]) else float(angle[i])}
             for i in order]
    e = err[compared]
    uth = np.degrees(theta[unsupported])
    return Report(
        vectors=str(vectors_path), output=str(output_path), what=what, model=vectors["model"],
        convention=vectors.get("convention", "paper"), rows=n, compared=n_cmp, unsupported=int(unsupported.sum()),
        nonfinite=int((compared & ~finite).sum()), tolerance_px=tol, exact_px=EXACT_PX, verdict=verdict,
        max_error_px=float(e.max()) if e.size else None,
        rms_error_px=float(np.sqrt(np.mean(e ** 2))) if e.size else None,
        max_ray_angle_rad=None if what == "pixels" or not np.isfinite(angle).any() else float(np.nanmax(angle)),
        failed=int(failed.sum()), unsupported_theta_deg=[float(uth.min()), float(uth.max())] if uth.size else None,
        bands=bands, worst=worst,
        hints=hints(p, theta, phi, px_exp, px_got, compared & finite, failed, compared, what, negative)
        if failed.any() else [])


def hints(p, theta, phi, px_exp, px_got, usable, failed, compared, what, negative) -> list[str]:
    """Where a failure points, from the pattern of the differences (heuristics, each stated as a
    guess): a shift of every row, per-axis scales, the optical axis, θ bands."""
    out = []
    d = px_got - px_exp
    axis = compared & (theta == 0)
    if (axis & failed).any():
        i = np.flatnonzero(axis & failed)[0]
        out.append(f"the optical axis itself is off by ({d[i, 0]:+.4g}, {d[i, 1]:+.4g}) px: the principal point "
                   "(u0, v0 / cx, cy) or the pixel origin (kbref: (0, 0) is the centre of the top-left pixel; "
                   "MATLAB files are 1-based, COLMAP's origin is the image corner: ±0.5 px)")
    if usable.sum() >= 4:
        x = px_exp[usable, 0] - p.u0
        y = px_exp[usable, 1] - p.v0
        du, dv = d[usable, 0], d[usable, 1]
        A = np.column_stack([x, np.ones_like(x)])
        B = np.column_stack([y, np.ones_like(y)])
        cu, *_ = np.linalg.lstsq(A, du, rcond=None)
        cv, *_ = np.linalg.lstsq(B, dv, rcond=None)
        resid = np.hypot(du - A @ cu, dv - B @ cv)
        norm = np.hypot(du, dv)
        if norm.max() > 0 and resid.max() <= 0.02 * norm.max():
            su, sv = 1 + cu[0] * 1.0, 1 + cv[0] * 1.0
            if abs(cu[0]) < 1e-9 and abs(cv[0]) < 1e-9:
                out.append(f"every row is shifted by the same ({cu[1]:+.4g}, {cv[1]:+.4g}) px: principal point or "
                           "pixel-origin convention")
            else:
                out.append(f"the differences are an affine map of the image: u scaled by {su:.6g} about u0 "
                           f"(shift {cu[1]:+.4g} px), v by {sv:.6g} (shift {cv[1]:+.4g} px): focal lengths "
                           "(mu, mv / fx, fy; swapped? k1 not applied?)")
    bad = theta[failed]
    if negative.any():
        out.append(f"{int(negative.sum())} rows have θ < 0: an iterative inverse that diverged (bracket it in "
                   "[0, θmax]) or a sign convention")
    if bad.size and np.all(bad >= _R90 - 1e-9):
        out.append("only rays at or beyond 90° fail: θ from atan(r/Z) (which folds Z < 0 back in front) or "
                   "θ clamped at 90°")
    elif bad.size and np.all(bad < np.radians(1)):
        out.append("only rays within 1° of the axis fail: a small-angle branch or θ from acos")
    elif bad.size and usable.any() and _grows_with_theta(theta, np.hypot(*d.T), usable, compared & (theta == 0)):
        hi = np.degrees(theta[failed][np.nanargmax(np.nan_to_num(np.hypot(*d[failed].T), nan=np.inf))])
        out.append(f"rows near the axis pass and the error grows with θ (largest at θ = {hi:.1f}°): the "
                   "radial polynomial r(θ) — coefficient order, powers (θ³, θ⁵, …), or the division by k1 "
                   "of the KB4 convention")
    if what != "pixels" and not out:
        out.append("the rays differ: compare your forward model first (--what pixels); then the inverse of r(θ)")
    return out


def _grows_with_theta(theta, err, usable, axis) -> bool:
    """Exact on the axis and for θ < 1e-6 rad (when the file has such rows), and the error's rank
    correlation with θ over the compared rows at least 0.5."""
    tiny = usable & (theta < 1e-6)
    if tiny.any() and np.max(err[tiny]) > EXACT_PX:
        return False
    t, e = theta[usable], err[usable]
    if t.size < 3:
        return False
    rt, re = np.argsort(np.argsort(t)), np.argsort(np.argsort(e))
    return float(np.corrcoef(rt, re)[0, 1]) >= 0.5


def report_text(r: Report) -> str:
    unit = "px"
    lines = [f"case: {r.vectors} ({r.model}, {r.convention} convention, {r.what}, {r.rows} rows)"]
    if r.compared:
        s = (f"max error: {r.max_error_px:.3e} {unit}   rms error: {r.rms_error_px:.3e} {unit}   "
             f"({r.compared} rows compared)")
        if r.max_ray_angle_rad is not None:
            s += f"   max ray angle: {r.max_ray_angle_rad:.3e} rad"
        lines.append(s)
    lines.append(f"tolerance: exact ≤ {r.exact_px:g} px, pass ≤ {r.tolerance_px:g} px"
                 + ("" if r.what == "pixels" else " (rays re-projected with the reference model)"))
    if r.unsupported:
        lo, hi = r.unsupported_theta_deg
        lines.append(f"unsupported: {r.unsupported} rows (θ from {lo:.4g}° to {hi:.4g}°)"
                     + (" — counted as failures (--require-all)" if r.verdict == "fail" and not r.failed
                        else " — not compared"))
    if r.nonfinite:
        lines.append(f"non-finite: {r.nonfinite} compared rows are NaN or infinite (failures; "
                     "--nan-unsupported reads NaN as unsupported)")
    if r.failed or r.verdict != "exact":
        lines.append("by θ band:                 rows  unsupported  failed  max error (px)")
        for b in r.bands:
            me = "—" if b["max_error_px"] is None else f"{b['max_error_px']:.3e}"
            lines.append(f"  {b['band']:<22} {b['rows']:>6} {b['unsupported']:>12} {b['failed']:>7}  {me}")
    if r.worst:
        lines.append(f"failing rows, largest first ({len(r.worst)} of {r.failed}; row = 0-based index into "
                     f"'{INPUTS[r.what]}'):")
        for w in r.worst:
            ang = "" if w["ray_angle_rad"] is None else f", ray angle {w['ray_angle_rad']:.3e} rad"
            lines.append(f"  row {w['index']} (CSV line {w['line']}): θ {w['theta_deg']:.6g}° φ {w['phi_deg']:.6g}°  "
                         f"input {_fmt(w['input'])}  expected {_fmt(w['expected'])}  got {_fmt(w['got'])}  "
                         f"error {w['error_px']:.3e} px{ang}")
    for h in r.hints:
        lines.append(f"hint: {h}")
    if r.verdict == "exact":
        lines.append("EXACT")
    elif r.verdict == "pass":
        lines.append(f"PASS (not exact: max error {r.max_error_px:.3e} px > {r.exact_px:g} px)")
    elif r.verdict == "not-compared":
        lines.append(f"NOT-COMPARED: no row was compared ({r.unsupported} of {r.rows} unsupported)")
    else:
        why = f"{r.failed} of {r.rows} rows beyond {r.tolerance_px:g} px" if r.failed else \
            f"{r.unsupported} rows unsupported (--require-all)"
        lines.append(f"FAIL ({why})")
    return "\n".join(lines)


def _fmt(v) -> str:
    return "(" + ", ".join(f"{x:.10g}" for x in v) + ")"


def check_file(vectors_path, output_path, what="pixels", tolerance_px=None, require_all=False,
               nan_unsupported=False, vectors=None) -> Report:
    if what not in WHATS:
        raise InputError(f"--what {what!r}: expected one of {', '.join(WHATS)}")
    v = vectors if vectors is not None else load_vectors(vectors_path)
    out, lines, unsup = read_outputs(v, output_path, what, nan_unsupported)
    return grade(v, out, lines, unsup, what, vectors_path, output_path, tolerance_px, require_all)


def run_check(vectors_path, output_path, what: str = "pixels", require_all: bool = False,
              tolerance_px: float | None = None, as_json: bool = False, nan_unsupported: bool = False) -> int:
    """``kbref check VECTORS OUTPUT``: print the report (text or JSON); the exit status."""
    r = check_file(vectors_path, output_path, what, tolerance_px, require_all, nan_unsupported)
    print(json.dumps(asdict(r), indent=1) if as_json else report_text(r))
    return r.status


def batch_pairs(vectors_dir, outputs_dir):
    """(vectors file, output file, what) for every output in ``outputs_dir`` named
    ``STEM.WHAT.csv`` or ``STEM_WHAT.csv`` (WHAT: pixels, backward_taylor, backward_exact), and
    the conformance stems that have no output. An output whose stem has no conformance file is
    an error; one that is not a regular file (a FIFO, a device) is skipped, with a line on stderr."""
    vdir, odir = Path(vectors_dir), Path(outputs_dir)
    for d, what in ((vdir, "conformance folder"), (odir, "outputs folder")):
        if not d.is_dir():
            raise InputError(f"{d}: not a folder ({what} of --batch)")
    stems = {f.stem: f for f in sorted(vdir.glob("*.json"))}
    if not stems:
        raise InputError(f"{vdir}: no conformance files (*.json)")
    pairs, seen = [], set()
    for f in sorted(odir.glob("*.csv")):
        if not f.is_file():                # a FIFO without a writer would block, a device never end: skipped
            print(f"kbref check: {f}: not a regular file, skipped", file=sys.stderr)
            continue
        name = f.name[:-4]
        match = next(((name[: -len(w) - 1], w) for w in WHATS
                      if name.endswith(w) and len(name) > len(w) + 1 and name[-len(w) - 1] in "._"), None)
        if match is None:
            raise InputError(f"{f}: name must be STEM.WHAT.csv with WHAT one of {', '.join(WHATS)}")
        stem, what = match
        if stem not in stems:
            raise InputError(f"{f}: no conformance file {stem}.json in {vdir}")
        pairs.append((stems[stem], f, what))
        seen.add(stem)
    return pairs, sorted(set(stems) - seen)


def run_batch(vectors_dir, outputs_dir, require_all=False, tolerance_px=None, as_json=False,
              nan_unsupported=False) -> int:
    """``kbref check --batch VECTORS_DIR OUTPUTS_DIR``: grade every output; one line each (or
    JSON). A malformed output is reported (stderr, one line) and the others still graded; the
    exit status is 2 if any was malformed, else 1 if any failed, else 0."""
    pairs, missing = batch_pairs(vectors_dir, outputs_dir)
    if not pairs:
        raise InputError(f"{outputs_dir}: no outputs (STEM.WHAT.csv) to check")
    reports, errors, cache = [], [], {}
    for vpath, opath, what in pairs:
        try:
            if vpath not in cache:
                cache[vpath] = load_vectors(vpath)
            reports.append(check_file(vpath, opath, what, tolerance_px, require_all, nan_unsupported, cache[vpath]))
        except InputError as e:
            errors.append(str(e))
            print(f"kbref check: {e}", file=sys.stderr)
    if as_json:
        print(json.dumps({"results": [asdict(r) for r in reports], "errors": errors,
                          "without_output": missing}, indent=1))
    else:
        print(f"{'output':<44} {'verdict':<13} {'max error (px)':>14} {'unsupported':>11}")
        for r in reports:
            me = "—" if r.max_error_px is None else f"{r.max_error_px:.3e}"
            print(f"{Path(r.output).name:<44} {r.verdict:<13} {me:>14} {r.unsupported:>11}")
        counts = {v: sum(r.verdict == v for r in reports) for v in ("exact", "pass", "fail", "not-compared")}
        print(f"{len(reports)} outputs: " + ", ".join(f"{n} {v}" for v, n in counts.items() if n)
              + (f"; {len(errors)} malformed" if errors else "")
              + (f"; {len(missing)} conformance files without output" if missing else ""))
    if errors:
        return 2
    return 0 if all(r.status == 0 for r in reports) else 1
