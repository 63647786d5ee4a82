"""Which engine computes: the one place kbref chooses between its compiled engine and the numpy reference.

NOT IN PAPER (an implementation detail). ``forward.project``, ``backward.backproject`` and
``prediction.predict`` are the numpy reference, the equations as the paper writes them; they choose
nothing. ``project``, ``backproject`` and ``predict`` here take the same arguments and run either
that reference or kb.c (``kbref.engine``, held to it by tests/test_engine.py), and every part of kbref
that wants the fast path (calibration, the command line, the experiments) calls them.

The engine used, in order of precedence:
1. the call's ``engine=`` argument ("c" or "numpy");
2. the setting ``use(name)`` (the command line's ``--engine``; ``using(name)`` for a block);
3. the environment variable ``KBREF_ENGINE`` ("c" or "numpy"), read here and never written;
4. "c" when the engine is built (``engine.available()``), else "numpy".
Asking for "c" where it is not built is an InputError, as is any other name.
"""
from __future__ import annotations

import contextlib
import os

import numpy as np

from . import backward, engine as E, forward, prediction
from .errors import InputError

ENGINES = ("c", "numpy")
_setting: str | None = None


def _checked(name: str, what: str) -> str:
    if name not in ENGINES:
        raise InputError(f"{what}: expected one of {', '.join(ENGINES)}, got {name!r}")
    if name == "c" and not E.available():
        raise E.not_built(f"{what} 'c'")
    return name


def use(name: str | None) -> None:
    """Set the engine of every later call that names none (None: back to the environment's default)."""
    global _setting
    _setting = None if name is None else _checked(name, "engine")


@contextlib.contextmanager
def using(name: str | None):
    """``use(name)`` for the block, then the previous setting again."""
    global _setting
    before = _setting
    use(name)
    try:
        yield
    finally:
        _setting = before


def selected(engine: str | None = None) -> str:
    """The engine a call with ``engine=`` computes on (the precedence in the module docstring)."""
    if engine is not None:
        return _checked(engine, "engine")
    if _setting is not None:
        return _setting
    env = os.environ.get("KBREF_ENGINE", "")
    if env:
        return _checked(env, "KBREF_ENGINE")
    return "c" if E.available() else "numpy"


def project(X, p, theta_max: float | None = None, jacobians: bool = False, engine: str | None = None):
    """``forward.project`` (Eqs. 7, 10–12) on the selected engine: X (..., 3) → m (..., 2) [, duv_dX, duv_dp]."""
    if selected(engine) == "c":
        return E.project(X, p, theta_max, jacobians)
    return forward.project(X, p, theta_max, jacobians)


def backproject(m, p, theta_max: float, exact: bool = False, method: str = "newton", engine: str | None = None):
    """``backward.backproject`` (Eqs. 13–16; ``exact``: the exact inverse) on the selected engine:
    m (..., 2) → θ, φ (...). kb.c implements θ(r) by Newton's method only: ``method="bisection"``
    always runs the reference."""
    if method == "newton" and selected(engine) == "c":
        return E.backproject(m, p, theta_max, exact)
    return backward.backproject(m, p, theta_max, exact, method)


def predict(model, v, poses, prob, jacobians: bool = False, engine: str | None = None):
    """``prediction.predict`` (Eqs. 17–19) on the selected engine; kb.c has the Kannala–Brandt models
    (``model.generic``), δ8 always runs the reference."""
    if model.generic and selected(engine) == "c":
        out = E.predict(v, poses, *prediction.engine_inputs(prob), jacobians=jacobians)
        if not jacobians:
            return np.split(out, prob._split)
        return list(zip(*(np.split(a, prob._split) for a in out)))
    return prediction.predict(model, v, poses, prob, jacobians)


def model_project(model, Xc, v, jacobians: bool = False, engine: str | None = None):
    """A registry model's projection (``models.Model.project``) on the selected engine: kb.c for the
    Kannala–Brandt models, the model's own code for δ8."""
    if model.generic:
        return project(Xc, v, jacobians=jacobians, engine=engine)
    return model.project(Xc, v, jacobians=jacobians)


def compiled(model, engine: str | None = None) -> bool:
    """Whether Step 4's optimiser runs on kb.c for this model (``solver.optimise``)."""
    return bool(model.generic) and selected(engine) == "c"


def csv_rows(engine: str | None = None):
    """The compiled reader and writer of kbref's CSV rows (``engine.csv_parse``, ``engine.csv_format``)
    on the "c" engine, or None: ``kbref.io`` then reads and writes every row in Python. Both give the
    same values, lines, messages and characters (tests/test_csv_fast.py)."""
    return (E.csv_parse, E.csv_format) if selected(engine) == "c" else None
