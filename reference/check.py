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

Rows are graded by domain tier (``TIERS``): the optical axis, rays below 90° and rays at or
beyond 90°. The implementation's ``domain`` says which tiers its API can express: "full" (3-D
points and rays: every tier) or "front" (points on the plane Z = 1, as OpenCV, PoseLib and GTSAM
take and return them: no ray at or beyond 90°). Rows of a tier outside the domain are not graded,
whatever the output holds there, so a driver that feeds such rows and one that marks them
``unsupported`` get the same verdict. In a graded tier a wrong finite answer fails, and so does a
refusal of a row inside the file's field (θ < θmax): the model is defined there.

Grades: EXACT when every compared row is within ``EXACT_PX``; PASS within the tolerance
(``DEFAULT_TOLERANCE_PX`` unless given), with a "not exact" note; FAIL otherwise, or when a row
is non-finite. A row is ``unsupported`` when any of its cells is the word ``unsupported`` (and,
with ``nan_unsupported``, when any cell is NaN): it is counted and listed with its θ, and fails
in a graded tier; ``require_all`` grades every tier whatever the domain. When no row is compared
the verdict is NOT-COMPARED, never a bare FAIL.

Exit status: 0 for EXACT or PASS; 1 for FAIL or NOT-COMPARED; 2 for unreadable or malformed
input (the message names the file, line and column).
"""
from __future__ import annotations

import json
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from . import forward, radial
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
#: Domain tiers (key, label): the verdict is given per tier. "back" starts where the θ = 90° band
#: does (within 1e-9 rad of 90°), so the pixels of exact 90° rays, whose expected θ is 90° to
#: rounding, are "back" in every file.
TIERS = (("axis", "on the axis"), ("front", "below 90°"), ("back", "90° and beyond"))
#: The tiers each API domain can express.
DOMAINS = {"full": ("axis", "front", "back"), "front": ("axis", "front")}
DOMAIN_HELP = {"full": "3-D points and rays: every θ", "front": "points on the plane Z = 1 (x/z, y/z): θ < 90° only"}
#: A refusal within this angle (rad) of θmax is at the field's boundary and not a failure: a library
#: may take θmax as an open bound. The files' ladder ends at θmax·(1 − 1e-9), which must be answered.
THETA_MAX_BOUNDARY = 1e-9
#: Values no evaluation of the model produces, typical of output never written (uninitialised
#: memory): subnormal numbers (|x| < 2.2e-308, such as 1e-320) and, for pixels, |x| > 1e30.
SUBNORMAL = np.finfo(float).tiny
HUGE_PIXEL = 1e30
#: Ranges ‖X‖ of the files' ordinary points: 0.1 … 10 (``vectors.sample_points``); rows outside
#: [1e-3, 1e3] are the edge rows at 1e-6 and 1e6.
ORDINARY_RANGE = (1e-3, 1e3)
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
    domain: str = "full"
    refused: int = 0                 # unsupported rows inside the field of a graded tier (failures)
    not_graded: int = 0              # rows of tiers outside the domain
    tiers: list = field(default_factory=list)
    tier_summary: str = ""
    refused_theta_deg: list = field(default_factory=list)

    @property
    def status(self) -> int:
        return 0 if self.verdict in ("exact", "pass") else 1


def tier_of(theta):
    """The tier key of every θ (radians): "axis" (θ = 0), "front" (θ < 90° − 1e-9 rad), "back".
    NOT IN PAPER (the grading's domain tiers)."""
    theta = np.asarray(theta, float)
    return np.where(theta == 0, "axis", np.where(theta < _R90 - 1e-9, "front", "back"))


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
          tolerance_px: float | None = None, require_all: bool = False, domain: str = "full") -> Report:
    """Grade outputs already read (``read_outputs``) against a loaded conformance file."""
    if domain not in DOMAINS:
        raise InputError(f"--domain {domain!r}: expected one of {', '.join(DOMAINS)}")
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
    tier = tier_of(theta)
    graded = np.isin(tier, DOMAINS["full" if require_all else domain])
    theta_max = float(vectors["theta_max"])
    refused = graded & unsupported & ((theta < theta_max - THETA_MAX_BOUNDARY) | require_all)
    wrong = graded & compared & (~(err <= tol) | negative)
    failed = wrong | refused
    compared = compared & graded
    n_cmp = int(compared.sum())
    verdict = _verdict(n_cmp, failed.any(), err[compared])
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
    order = np.flatnonzero(wrong)                        # wrong answers, largest first, then refusals
    order = np.concatenate([order[np.argsort(-np.nan_to_num(err[order], nan=np.inf), kind="stable")],
                            np.flatnonzero(refused & ~wrong)])[:WORST_SHOWN]
    src = np.asarray(vectors[INPUTS[what]], float)
    worst = [{"index": int(i), "line": int(lines[i]), "refused": bool(refused[i] and not wrong[i]),
              "theta_deg": float(np.degrees(theta[i])),
              "phi_deg": float(np.degrees(phi[i])), "input": src[i].tolist(), "expected": expected[i].tolist(),
              "got": out[i].tolist(), "error_px": float(err[i]),
              "ray_angle_rad": None if what == "pixels" or not np.isfinite(angle[i]) else float(angle[i])}
             for i in order]
    e = err[compared]
    uth = np.degrees(theta[unsupported])
    tiers = _tiers(tier, graded, compared, unsupported, refused, wrong, err, n)
    return Report(
        vectors=str(vectors_path), output=str(output_path), what=what, model=vectors["model"],
        convention=vectors.get("convention", "paper"), rows=n, compared=n_cmp, unsupported=int(unsupported.sum()),
        nonfinite=int((compared & ~finite).sum()), tolerance_px=tol, exact_px=EXACT_PX, verdict=verdict,
        max_error_px=float(e.max()) if e.size else None,
        rms_error_px=float(np.sqrt(np.mean(e ** 2))) if e.size else None,
        max_ray_angle_rad=None if what == "pixels" or not np.isfinite(angle).any() else float(np.nanmax(angle)),
        failed=int(failed.sum()), unsupported_theta_deg=[float(uth.min()), float(uth.max())] if uth.size else None,
        bands=bands, worst=worst,
        hints=hints(p, theta, phi, px_exp, px_got, compared & finite, failed, compared, what, negative,
                    out=out, refused=refused, wrong=wrong, inputs=src, theta_max=theta_max, domain=domain,
                    tier=tier) if failed.any() else [],
        domain=domain, refused=int(refused.sum()), not_graded=int((~graded).sum()), tiers=tiers,
        tier_summary=_tier_summary(tiers, domain),
        refused_theta_deg=[float(x) for x in np.degrees(theta[refused])[:WORST_SHOWN]])


def _verdict(n_compared: int, any_failed: bool, err) -> str:
    if n_compared == 0:
        return "not-compared"
    if any_failed:
        return "fail"
    return "exact" if np.all(err <= EXACT_PX) else "pass"


def _tiers(tier, graded, compared, unsupported, refused, wrong, err, n) -> list[dict]:
    """One entry per tier present: its rows, whether it is graded, its verdict and, for a FAIL, its
    kind — "wrong answer" (a silent wrong output: a bug) or "refusal" (rows inside the field
    refused: a domain narrower than the model's)."""
    out = []
    for key, label in TIERS:
        t = tier == key
        if not t.any():
            continue
        g = bool(graded[t].all())
        c = compared & t
        e = err[c]
        if not g:
            verdict, kind = "not-graded", ""
        else:
            failing = bool((wrong | refused)[t].any())
            verdict = "fail" if failing else _verdict(int(c.sum()), False, e)
            kind = "wrong answer" if wrong[t].any() else ("refusal" if refused[t].any() else "")
        out.append({"tier": key, "label": label, "rows": int(t.sum()), "graded": g, "compared": int(c.sum()),
                    "unsupported": int((unsupported & t).sum()), "refused": int((refused & t).sum()),
                    "wrong": int((wrong & t).sum()), "verdict": verdict, "kind": kind,
                    "max_error_px": float(e.max()) if e.size else None})
    return out


def _tier_summary(tiers, domain) -> str:
    """"EXACT on the axis; EXACT below 90°; 90° and beyond not representable (--domain front: …)"."""
    parts = []
    for t in tiers:
        if t["verdict"] == "not-graded":
            parts.append(f"{t['label']} not representable (--domain {domain}: {DOMAIN_HELP[domain]}; "
                         f"{t['rows']} rows not graded)")
        elif t["verdict"] == "not-compared":
            parts.append(f"{t['label']}: nothing compared ({t['unsupported']} rows unsupported)")
        else:
            kind = f", {t['kind']}" if t["kind"] else ""
            parts.append(f"{t['verdict'].upper()} {t['label']}{kind}")
    return "; ".join(parts)


def hints(p, theta, phi, px_exp, px_got, usable, failed, compared, what, negative, out=None, refused=None,
          wrong=None, inputs=None, theta_max=None, domain="full", tier=None) -> list[str]:
    """Where a failure points, from the pattern of the differences (heuristics, each stated as a
    guess). First the causes that explain a failure outright — output never written
    (uninitialised memory), an inverse past r(θ)'s turning point, a domain check on the distorted
    radius, a threshold on the point's range — then the patterns: the optical axis, a shift of
    every row, per-axis scales, θ bands."""
    n = len(theta)
    refused = np.zeros(n, bool) if refused is None else refused
    wrong = failed & ~refused if wrong is None else wrong
    specific = _specific_hints(p, theta, out, px_exp, failed, refused, wrong, compared, what, inputs,
                               theta_max, domain, tier)
    if specific and specific[0].startswith("uninitialised"):
        return specific                     # the patterns of unwritten memory mean nothing
    return (specific + _pattern_hints(p, theta, px_exp, px_got, usable, wrong, compared, what, negative,
                                      bool(specific)) + _plane_hint(theta, out, failed, refused, what, domain, tier))


def _plane_hint(theta, out, bad, refused, what, domain, tier) -> list[str]:
    """A plane-based API graded on the full domain: only the tier "90° and beyond" fails, and its
    answers (if any) are rays in front of the camera, or pixels of a fold-back."""
    if domain != "full" or tier is None or out is None:
        return []
    back_bad = bad & (tier == "back")
    if not back_bad.any() or (bad & (tier != "back")).any():
        return []
    if what != "pixels":
        got = out[back_bad & ~refused, 0]
        if not np.all(got[np.isfinite(got)] < _R90):
            return []
    return ["plane-based API? only rows at or beyond 90° fail" + (", each refused" if np.all(refused[back_bad]) else "")
            + ": if your API takes or returns points on the plane Z = 1 (x/z, y/z), such rays are not "
            "representable — grade with --domain front; if it claims them, these are its failures"]


def _specific_hints(p, theta, out, px_exp, failed, refused, wrong, compared, what, inputs, theta_max,
                    domain, tier) -> list[str]:
    hs = []
    if out is None:
        return hs
    n = len(theta)
    # output never written: subnormal values, huge pixels (any cell), a whole row exactly zero
    with np.errstate(invalid="ignore"):
        a = np.abs(out)
        odd = np.any((a > 0) & (a < SUBNORMAL), axis=1)
        if what == "pixels":
            odd |= np.any(a > HUGE_PIXEL, axis=1) | (np.all(out == 0, axis=1) & np.any(px_exp != 0, axis=1))
        odd |= np.isnan(out).any(axis=1) & ~np.isnan(out).all(axis=1)       # NaN in one cell, a number in the other
    odd &= wrong
    # ... or one value for every input (a constant such as −0.5 survives a pixel-origin shift of garbage)
    w = np.flatnonzero(wrong & np.all(np.isfinite(out), axis=1))
    spread_exp = np.ptp(px_exp[w], axis=0).max() if w.size else 0.0
    spread_got = np.ptp(out[w], axis=0).max() if w.size else 0.0
    at_pp = what == "pixels" and w.size and np.all(np.abs(out[w] - [p.u0, p.v0]) <= 1e-6)   # an on-axis branch
    constant = w.size >= 3 and spread_got <= 1e-9 and spread_exp > 1.0 and not at_pp
    # pixels that all fall in a small span while the expected ones span the image
    collapsed = (what == "pixels" and w.size >= 16 and spread_exp > 100.0 and spread_got < 0.05 * spread_exp
                 and not at_pp)
    if odd.sum() >= 2 or (odd.any() and odd.sum() == wrong.sum()) or constant or collapsed:
        i = np.flatnonzero(odd)[0] if odd.any() else w[0]
        if odd.any():
            what_seen = (f"{int(odd.sum())} failing rows hold values no evaluation of the model gives (subnormal "
                         "numbers, |pixel| > 1e30, a row of zeros, NaN beside a number)")
        elif constant:
            what_seen = f"all {w.size} failing rows hold the same value whatever their input"
        else:
            what_seen = (f"all {w.size} failing pixels lie within {spread_got:.3g} px of each other while the "
                         f"expected ones span {spread_exp:.4g} px")
        hs.append(f"uninitialised memory? {what_seen} (row {i}: {_fmt(out[i])}): the library probably left its "
                  "output unwritten — an unknown model name accepted, or a failed call read as success; the "
                  "differences' pattern means nothing until that is fixed")
        return hs
    bad = failed
    if not bad.any():
        return hs
    k1 = float(p.k[0])
    # an inverse that walked past r(θ)'s turning point
    if what != "pixels" and k1 > 0:
        ts = radial.stationary_theta(p.k)
        past = wrong & np.isfinite(out[:, 0]) & (out[:, 0] > ts * (1 + 1e-9))
        if ts < np.pi and past.any():
            hs.append(f"turning point: {int(past.sum())} rows return θ beyond r(θ)'s turning point (r stops "
                      f"increasing at θ = {np.degrees(ts):.6g}°, past θmax = {np.degrees(theta_max):.6g}°; got "
                      f"up to {np.degrees(out[past, 0].max()):.6g}°): an inverse that searched past it — bracket "
                      "the search in [0, θmax], or stop where dr/dθ = 0")
    # a domain check (or a clamp) on the distorted radius θd = r(θ)/k1 against π/2
    if k1 > 0:
        td = radial.r_of_theta(theta, p.k) / k1
        over = (td > _R90) & (theta < _R90 - 1e-9) & (compared | refused)
        if over.any() and np.all(over[bad & (theta < _R90 - 1e-9)]) and (bad & over).sum() >= 0.5 * over.sum():
            onset = float(np.degrees(theta[over].min()))
            how = "are refused" if np.all(refused[bad & over]) else "fail"
            hs.append(f"distorted radius: the rows that {how} below 90° are those whose distorted radius "
                      f"θd = r(θ)/k1 (KB4: θ(1 + k1θ² + …)) exceeds π/2 ({int((bad & over).sum())} of "
                      f"{int(over.sum())} such rows; from θ = {onset:.6g}° on in this file): a domain check or "
                      "a clamp that compares θd, not θ, with π/2")
    # refusals decided by Z, not by θ: every refused point in front of the camera is nearer the plane
    # Z = 0 than every answered one
    if what == "pixels" and inputs is not None:
        ref_front = refused & (theta < _R90 - 1e-9)
        answered = compared & ~refused & np.all(np.isfinite(out), axis=1)
        if ref_front.any() and answered.any():
            z_ref, z_ok = inputs[ref_front, 2].max(), inputs[answered, 2][inputs[answered, 2] > 0].min(initial=np.inf)
            if 0 < z_ref < z_ok:
                hs.append(f"threshold on Z: the {int(ref_front.sum())} points refused below 90° all have Z ≤ {z_ref:.3g} "
                          f"and every point answered has Z ≥ {z_ok:.3g}, whatever its θ (θ from "
                          f"{np.degrees(theta[ref_front].min()):.10g}°): a cheirality test with an absolute margin on Z "
                          "instead of θ < 90° (or Z > 0)")
    # a threshold on the point's coordinates, not on θ
    if what == "pixels" and inputs is not None:
        rng = np.linalg.norm(inputs, axis=1)
        edge = (rng < ORDINARY_RANGE[0]) | (rng > ORDINARY_RANGE[1])
        if edge.any() and np.all(edge[bad]):
            at_pp = bad & np.all(np.abs(out - [p.u0, p.v0]) <= 1e-9, axis=1)
            ranges = ", ".join(f"{x:g}" for x in np.unique(rng[bad].round(12)))[:60]
            hs.append(f"range threshold: only points at ranges outside {ORDINARY_RANGE[0]:g} … {ORDINARY_RANGE[1]:g} "
                      f"fail ({int(bad.sum())} rows, ‖X‖ = {ranges}), while the same directions at ranges "
                      "0.1 … 10 pass" + (f"; {int(at_pp.sum())} of them come back as the principal point"
                                         if at_pp.any() else "")
                      + ": a threshold on the point's coordinates (√(X² + Y²) < ε, say) instead of on θ, "
                      "or a product that under- or overflows")
    return hs


def _pattern_hints(p, theta, px_exp, px_got, usable, failed, compared, what, negative, explained) -> list[str]:
    """The patterns of the differences among the rows answered wrongly."""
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
    if what != "pixels" and not out and not explained and failed.any():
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
        span = f"θ = {lo!r}°" if lo == hi else f"θ from {lo!r}° to {hi!r}°"
        lines.append(f"unsupported: {r.unsupported} rows ({span})"
                     + (f" — {r.refused} inside the field of a graded tier: failures (refusals)" if r.refused
                        else " — not compared"))
    if r.not_graded:
        lines.append(f"not graded: {r.not_graded} rows at or beyond 90° (--domain {r.domain}: {DOMAIN_HELP[r.domain]})")
    if r.nonfinite:
        lines.append(f"non-finite: {r.nonfinite} compared rows are NaN or infinite (failures; "
                     "--nan-unsupported reads NaN as unsupported)")
    if r.failed or r.verdict != "exact" or r.unsupported:
        lines.append("by θ band:                 rows  unsupported  failed  max error (px)")
        for b in r.bands:
            me = "—" if b["max_error_px"] is None else f"{b['max_error_px']:.3e}"
            lines.append(f"  {b['band']:<22} {b['rows']:>6} {b['unsupported']:>12} {b['failed']:>7}  {me}")
    if r.worst:
        lines.append(f"failing rows, largest first ({len(r.worst)} of {r.failed}; row = 0-based index into "
                     f"'{INPUTS[r.what]}'):")
        for w in r.worst:
            if w.get("refused"):
                lines.append(f"  row {w['index']} (CSV line {w['line']}): θ {w['theta_deg']!r}° φ {w['phi_deg']:.6g}°  "
                             f"input {_fmt(w['input'])}  expected {_fmt(w['expected'])}  refused (unsupported), "
                             "inside the field")
                continue
            ang = "" if w["ray_angle_rad"] is None else f", ray angle {w['ray_angle_rad']:.3e} rad"
            lines.append(f"  row {w['index']} (CSV line {w['line']}): θ {w['theta_deg']:.6g}° φ {w['phi_deg']:.6g}°  "
                         f"input {_fmt(w['input'])}  expected {_fmt(w['expected'])}  got {_fmt(w['got'])}  "
                         f"error {w['error_px']:.3e} px{ang}")
    for h in r.hints:
        lines.append(f"hint: {h}")
    if r.tier_summary:
        lines.append(f"by tier: {r.tier_summary}")
    if r.verdict == "exact":
        lines.append("EXACT")
    elif r.verdict == "pass":
        lines.append(f"PASS (not exact: max error {r.max_error_px:.3e} px > {r.exact_px:g} px)")
    elif r.verdict == "not-compared":
        lines.append(f"NOT-COMPARED: no row was compared ({r.unsupported} of {r.rows} unsupported)")
    else:
        wrong = r.failed - r.refused
        why = [f"{wrong} of {r.rows} rows beyond {r.tolerance_px:g} px"] if wrong else []
        why += [f"{r.refused} rows inside the field refused"] if r.refused else []
        lines.append(f"FAIL ({'; '.join(why)})")
    return "\n".join(lines)


def _fmt(v) -> str:
    return "(" + ", ".join(f"{x:.10g}" for x in v) + ")"


def check_file(vectors_path, output_path, what="pixels", tolerance_px=None, require_all=False,
               nan_unsupported=False, vectors=None, domain: str = "full") -> Report:
    if what not in WHATS:
        raise InputError(f"--what {what!r}: expected one of {', '.join(WHATS)}")
    if domain not in DOMAINS:
        raise InputError(f"--domain {domain!r}: expected one of {', '.join(DOMAINS)}")
    v = vectors if vectors is not None else load_vectors(vectors_path)
    out, lines, unsup = read_outputs(v, output_path, what, nan_unsupported)
    return grade(v, out, lines, unsup, what, vectors_path, output_path, tolerance_px, require_all, domain)


def run_check(vectors_path, output_path, what: str = "pixels", require_all: bool = False,
              tolerance_px: float | None = None, as_json: bool = False, nan_unsupported: bool = False,
              domain: str = "full") -> int:
    """``kbref check VECTORS OUTPUT``: print the report (text or JSON); the exit status."""
    r = check_file(vectors_path, output_path, what, tolerance_px, require_all, nan_unsupported, domain=domain)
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
              nan_unsupported=False, domain: str = "full") -> int:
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
            reports.append(check_file(vpath, opath, what, tolerance_px, require_all, nan_unsupported, cache[vpath],
                                      domain))
        except InputError as e:
            errors.append(str(e))
            print(f"kbref check: {e}", file=sys.stderr)
    if as_json:
        print(json.dumps({"results": [asdict(r) for r in reports], "errors": errors,
                          "without_output": missing}, indent=1))
    else:
        print(f"{'output':<44} {'verdict':<13} {'max error (px)':>14} {'unsupported':>11}  by tier")
        for r in reports:
            me = "—" if r.max_error_px is None else f"{r.max_error_px:.3e}"
            print(f"{Path(r.output).name:<44} {r.verdict:<13} {me:>14} {r.unsupported:>11}  {r.tier_summary}")
        counts = {v: sum(r.verdict == v for r in reports) for v in ("exact", "pass", "fail", "not-compared")}
        print(f"{len(reports)} outputs: " + ", ".join(f"{n} {v}" for v, n in counts.items() if n)
              + (f"; {len(errors)} malformed" if errors else "")
              + (f"; {len(missing)} conformance files without output" if missing else ""))
    if errors:
        return 2
    return 0 if all(r.status == 0 for r in reports) else 1
