"""``kbref check``: compare another implementation's outputs with a conformance file.

NOT IN PAPER. The other implementation reads ``points`` (for ``pixels``) or
``query_pixels`` (for ``backward_*``) from the JSON file, in order, and writes one CSV row
per input: ``u,v`` for pixels, ``theta,phi`` (radians) for the backward model. Backward
outputs are compared as the angle between rays, so φ's range ((−π, π] or [0, 2π)) and its
arbitrary value on the optical axis do not matter.

Exit status: 0 when every row is within the file's tolerance, 1 when some are not,
2 for unreadable or malformed input.
"""
from __future__ import annotations

import numpy as np

from .errors import InputError
from .io import load_json, read_csv
from .vectors import FORMAT, ray_angle

_KEYS = ("format", "model", "params", "theta_max", "points", "pixels", "query_pixels",
         "backward_taylor", "backward_exact", "tolerance")


def load_vectors(path) -> dict:
    d = load_json(path, "conformance file")
    if not isinstance(d, dict):
        raise InputError(f"{path}: expected a JSON object ({FORMAT})")
    if d.get("format") != FORMAT:
        raise InputError(f"{path}: field 'format' is {d.get('format')!r}, expected {FORMAT!r}")
    for k in _KEYS:
        if k not in d:
            raise InputError(f"{path}: missing field {k!r}")
    return d


def errors_for(vectors: dict, output: np.ndarray, what: str) -> np.ndarray:
    """Per-row error: pixel distance (px) or ray angle (rad)."""
    expected = np.asarray(vectors[what], float)
    if what == "pixels":
        return np.hypot(*(output - expected).T)
    return ray_angle(expected, output)


def run_check(vectors_path, output_path, what: str = "pixels") -> int:
    v = load_vectors(vectors_path)
    cols = ("u", "v") if what == "pixels" else ("theta", "phi")
    out = read_csv(output_path, cols)
    n_expected = len(v[what])
    if len(out) != n_expected:
        src = "points" if what == "pixels" else "query_pixels"
        raise InputError(f"{output_path}: {len(out)} rows, expected {n_expected} "
                         f"(one per entry of '{src}' in {vectors_path})")
    err = errors_for(v, out, what)
    tol = v["tolerance"]["pixels" if what == "pixels" else "angles"]
    unit = "px" if what == "pixels" else "rad"
    bad = np.flatnonzero(~(err <= tol))
    status = "PASS" if bad.size == 0 else "FAIL"
    print(f"case: {vectors_path} ({v['model']}, {what}, {n_expected} rows)")
    print(f"max error: {err.max():.3e} {unit}   rms error: {np.sqrt(np.mean(err ** 2)):.3e} {unit}   "
          f"tolerance: {tol:g} {unit}")
    if bad.size:
        worst = bad[np.argsort(err[bad])[::-1][:5]]
        for i in worst:
            print(f"  row {i + 1} (CSV line {i + 2}): error {err[i]:.3e} {unit}")
        print(f"{bad.size} of {n_expected} rows exceed the tolerance")
    print(status)
    return 0 if status == "PASS" else 1
