"""``kbref check``: compare another implementation's outputs with a conformance file.

NOT IN PAPER. The other implementation reads ``points`` (for ``pixels``) or
``query_pixels`` (for ``backward_*``) from the JSON file, in order, and writes one CSV row
per input: ``u,v`` for pixels, ``theta,phi`` (radians) for the backward model. Backward
outputs are compared as the angle between rays, so φ's range ((−π, π] or [0, 2π)) and its
arbitrary value on the optical axis do not matter. A row of the word ``unsupported`` in every
column marks an input the implementation cannot represent (e.g. OpenCV's fisheye model and
rays at or beyond 90°): such rows are counted and listed, not compared; ``--require-all``
makes them failures.

Exit status: 0 when every compared row is within the file's tolerance (and, with
``require_all``, none is unsupported), 1 otherwise, 2 for unreadable or malformed input.
"""
from __future__ import annotations

import numpy as np

from . import params as P
from .errors import InputError
from .io import iter_csv, load_json, number, number_rows, quote
from .vectors import FORMAT, ray_angle

_KEYS = ("format", "model", "params", "theta_max", "points", "pixels", "query_pixels",
         "backward_taylor", "backward_exact", "tolerance")


def load_vectors(path) -> dict:
    """A conformance file, validated field by field (every error names the field): the model and
    its parameters, θmax, the rows of points (X, Y, Z), pixels and query pixels (u, v), the
    backward outputs (θ, φ), with matching counts, and positive tolerances."""
    d = load_json(path, "conformance file")
    if not isinstance(d, dict):
        raise InputError(f"{path}: expected a JSON object ({FORMAT})")
    if d.get("format") != FORMAT:
        raise InputError(f"{path}: field 'format' is {quote(d.get('format'))}, expected {FORMAT!r}")
    for k in _KEYS:
        if k not in d:
            raise InputError(f"{path}: missing field {k!r}")
    P.Params.from_dict(d["params"], d["model"], where=f"{path}: params")
    number(d["theta_max"], f"{path}: theta_max")
    out = dict(d)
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


def errors_for(vectors: dict, output: np.ndarray, what: str) -> np.ndarray:
    """Per-row error: pixel distance (px) or ray angle (rad)."""
    expected = np.asarray(vectors[what], float)
    if what == "pixels":
        return np.hypot(*(output - expected).T)
    return ray_angle(expected, output)


def run_check(vectors_path, output_path, what: str = "pixels", require_all: bool = False) -> int:
    v = load_vectors(vectors_path)
    cols = ("u", "v") if what == "pixels" else ("theta", "phi")
    n_expected = len(v[what])
    src = "points" if what == "pixels" else "query_pixels"
    parts, n = [], 0
    for lines, vals in iter_csv(output_path, cols, unsupported="unsupported"):      # streamed: stops early
        if n + len(vals) > n_expected:
            raise InputError(f"{output_path}: line {lines[n_expected - n]}: more than {n_expected} rows "
                             f"(one per entry of '{src}' in {vectors_path})")
        n += len(vals)
        parts.append(vals)
    out = np.concatenate(parts) if parts else np.zeros((0, 2))
    if len(out) != n_expected:
        raise InputError(f"{output_path}: {len(out)} rows, expected {n_expected} "
                         f"(one per entry of '{src}' in {vectors_path})")
    skipped = np.flatnonzero(np.isnan(out[:, 0]))
    compared = np.flatnonzero(~np.isnan(out[:, 0]))
    err = np.full(len(out), np.nan)
    err[compared] = errors_for({what: np.asarray(v[what], float)[compared]}, out[compared], what)
    tol = v["tolerance"]["pixels" if what == "pixels" else "angles"]
    unit = "px" if what == "pixels" else "rad"
    bad = compared[~(err[compared] <= tol)]
    status = "PASS" if bad.size == 0 and compared.size and not (require_all and skipped.size) else "FAIL"
    print(f"case: {vectors_path} ({v['model']}, {what}, {n_expected} rows)")
    if compared.size:
        e = err[compared]
        print(f"max error: {e.max():.3e} {unit}   rms error: {np.sqrt(np.mean(e ** 2)):.3e} {unit}   "
              f"tolerance: {tol:g} {unit}   ({compared.size} rows compared)")
    if skipped.size:
        if what == "pixels":
            th = np.degrees(np.arctan2(np.hypot(*np.asarray(v["points"], float)[skipped, :2].T),
                                       np.asarray(v["points"], float)[skipped, 2]))
            why = f", θ from {th.min():.1f}° to {th.max():.1f}°"
        else:
            why = ""
        print(f"unsupported: {skipped.size} rows (rows {_ranges(skipped + 1)}{why})"
              + (" — counted as failures (--require-all)" if require_all else " — not compared"))
    if bad.size:
        worst = bad[np.argsort(err[bad])[::-1][:5]]
        for i in worst:
            print(f"  row {i + 1} (CSV line {i + 2}): error {err[i]:.3e} {unit}")
        print(f"{bad.size} of {n_expected} rows exceed the tolerance")
    print(status)
    return 0 if status == "PASS" else 1


def _ranges(idx) -> str:
    """1, 2, 3, 7 → '1-3, 7' (at most 8 ranges)."""
    out, start, prev = [], None, None
    for i in list(idx) + [None]:
        if start is None:
            start = prev = i
        elif i is not None and i == prev + 1:
            prev = i
        else:
            out.append(f"{start}" if start == prev else f"{start}-{prev}")
            start = prev = i
    return ", ".join(out[:8]) + (", …" if len(out) > 8 else "")
