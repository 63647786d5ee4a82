"""File formats: model JSON, point/pixel CSV, atomic writes. NOT IN PAPER (kbref's own).

Every reader validates what it reads and raises ``InputError`` with a message that names the
file, the field (or line) and what was expected. docs/formats.md documents the formats.
"""
from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from . import models, params as P
from . import radial
from .errors import InputError, KbrefError


def atomic_write_text(path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder, then rename:
    a reader never sees a half-written file, and a failure leaves nothing behind."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def atomic_write_json(path, obj) -> None:
    atomic_write_text(path, json.dumps(obj, indent=1, allow_nan=False) + "\n")


def _reject_constant(token):
    raise ValueError(f"non-standard JSON constant {token}")


def read_text(path, what: str = "file") -> str:
    """A text file's contents, or InputError naming the file ("no such file", "cannot read")."""
    path = Path(path)
    try:
        return path.read_text()
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot read {what}: {e}") from None


def load_json(path, what: str = "JSON file"):
    """Read a JSON file; NaN/Infinity literals are rejected (they are not JSON)."""
    path = Path(path)
    text = read_text(path, what)
    try:
        return json.loads(text, parse_constant=_reject_constant)
    except ValueError as e:
        raise InputError(f"{path}: not valid JSON ({e})") from None


def load_model(path):
    """Read a MODEL.json: ``{"model": "p6|p9|p23", "params": {…}, "theta_max": rad?,
    "image_size": [W, H]?}``.

    Returns (Params, theta_max, model_name, image_size or None). θmax defaults to the largest
    θ ≤ π at which r(θ) still increases (``radial.stationary_theta``); if given it must keep
    r monotonic (NonMonotonicError otherwise).
    """
    d = load_json(path, "model")
    if not isinstance(d, dict):
        raise InputError(f"{path}: expected a JSON object with 'model' and 'params'")
    for key in ("model", "params"):
        if key not in d:
            raise InputError(f"{path}: missing field {key!r}")
    model = d["model"]
    if not isinstance(model, str) or model not in models.names(generic=True):
        raise InputError(f"{path}: field 'model' is {model!r}, expected one of "
                         f"{', '.join(models.names(generic=True))}")
    try:
        p = P.Params.from_dict(d["params"], model, where=f"{path}: params")
        tm = d.get("theta_max")
        if tm is None:
            tm = radial.stationary_theta(p.k)
        elif isinstance(tm, bool) or not isinstance(tm, (int, float)) or not math.isfinite(tm):
            raise InputError(f"{path}: field 'theta_max' must be a finite number (radians), got {tm!r}")
        radial.check_monotonic(p.k, float(tm), where=f"{path}")
    except KbrefError as e:
        msg = str(e)
        raise type(e)(msg if msg.startswith(str(path)) else f"{path}: {msg}") from None
    size = d.get("image_size")
    if size is not None:
        if (not isinstance(size, list) or len(size) != 2
                or not all(isinstance(s, int) and not isinstance(s, bool) and s > 0 for s in size)):
            raise InputError(f"{path}: field 'image_size' must be [W, H], two positive integers; got {size!r}")
    return p, float(tm), model, size


def read_csv(path, columns: tuple[str, ...], unsupported: str | None = None):
    """Read a CSV with a header line naming exactly ``columns``; returns an (N, len) array.

    Blank lines are ignored. Every value must be a finite number — except, when
    ``unsupported`` is given, rows whose every cell is that word: they come back as NaN rows
    (``kbref check``: inputs the other implementation cannot represent).
    """
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot read: {e}") from None
    rows = [(n, ln) for n, ln in enumerate(lines, 1) if ln.strip()]
    if not rows:
        raise InputError(f"{path}: empty file, expected a header line {','.join(columns)}")
    header = [c.strip() for c in rows[0][1].split(",")]
    if header != list(columns):
        raise InputError(f"{path}: line {rows[0][0]}: header is {','.join(header)!r}, "
                         f"expected {','.join(columns)!r}")
    out = np.empty((len(rows) - 1, len(columns)))
    for r, (n, ln) in enumerate(rows[1:]):
        cells = ln.split(",")
        if len(cells) != len(columns):
            raise InputError(f"{path}: line {n}: {len(cells)} columns, expected {len(columns)} "
                             f"({','.join(columns)})")
        if unsupported is not None and all(cell.strip() == unsupported for cell in cells):
            out[r] = np.nan
            continue
        for c, cell in enumerate(cells):
            try:
                val = float(cell)
            except ValueError:
                raise InputError(f"{path}: line {n}, column {columns[c]}: {cell.strip()!r} is not a number") from None
            if not math.isfinite(val):
                raise InputError(f"{path}: line {n}, column {columns[c]}: {cell.strip()} is not finite")
            out[r, c] = val
    return out


def format_csv(columns, data) -> str:
    """CSV text with a header; numbers with 17 significant digits (exact doubles)."""
    lines = [",".join(columns)]
    lines += [",".join(f"{v:.17g}" for v in row) for row in np.asarray(data)]
    return "\n".join(lines) + "\n"
