"""The model registry: every camera model kbref calibrates, declared once.

Paper: Section 2.2 (the generic model p23 and its reductions p9, p6; Section 4.1 names p6 and
p9 as the models calibrated first) and Section 5.1 (Heikkilä's δ8, the baseline).

Each ``Model`` says what the model *is*: its parameter layout (names, symbols, units, the
order of the Jacobian's columns), which entries of that vector it uses, how its scale gauges
are fixed, its projection with Jacobians, the stages Step 4 runs for it, and the properties
callers would otherwise test names for (``generic``: a Kannala–Brandt model with a θ-range and
a backward model; ``can_project_behind_camera``). The command line, the calibration, the
conformance vectors, the tables and the generic tests read this registry: a model is added
here and nowhere else.

The gauges (NOT IN PAPER: the paper does not say how they are fixed; docs/errata.md E2):

- p6, p9, p23: k1 trades against (mu, mv) (``params`` module docstring, gauge 1). kbref holds
  k1 at its Step-1 value, so r(θ) is measured in units of the nominal focal length and mu, mv
  come out near the focal length in pixels.
- p23 also: in Δr = (l1θ + l2θ³ + l3θ⁵)(i1 cos φ + …) the pair (l, i) can be rescaled as
  (s·l, i/s), and the same for (m, j). kbref holds the term of l largest at θmax at 1 (the
  Fourier factor i carries the size), and the same for m; a zero polynomial becomes (1, 0, 0).
  The dominant term can change during Step 4, so the gauge is re-chosen between blocks of
  LM evaluations (``calibration``). Why not always l1 = m1 = 1: when the true θ-polynomial has
  (almost) no linear term — the p23 calibration of OpenCV's JY fisheye, l ≈ (1, −48, 17) in the
  l1 = 1 gauge — that gauge is near-singular and LM creeps along it (errata E2).
- δ8: none (its eight parameters are determined by generic data).

``tests/test_models.py`` proves the gauges by the rank of ∂m/∂p over generic data.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from . import delta8, forward, params as P
from .errors import InputError


def gauge_kb(v, theta_max: float, model: str):
    """Fix the scale gauges of a generic model: (v′, names of the parameters held fixed).

    v : (23,) → v′ : (23,), the same camera (every pixel unchanged), and a tuple of names.

    NOT IN PAPER (the gauge choice; see the module docstring). For p6 and p9 only k1 is held.
    For p23 each θ-polynomial of Eqs. (8)–(9) is rescaled so that its term largest at θmax,
    |c_a|·θmax^(2a−1), equals 1, the Fourier factor taking the scale, and that term is held.
    """
    v = np.array(v, float).copy()
    names = ["k1"]
    if model != "p23":
        return v, tuple(names)
    powers = theta_max ** np.array([1.0, 3.0, 5.0])
    for sym, poly, four in (("l", P.L, P.I), ("m", P.M, P.J)):
        size = np.abs(v[poly]) * powers
        if not np.any(size > 0):
            v[poly] = [1.0, 0.0, 0.0]
            names.append(f"{sym}1")
            continue
        a = int(np.argmax(size))
        s = v[poly][a]
        v[poly] = v[poly] / s
        v[four] = v[four] * s
        names.append(f"{sym}{a + 1}")
    return v, tuple(names)


def _gauge_none(v, theta_max: float, model: str):
    return np.array(v, float).copy(), ()


def _project_kb(Xc, v, jacobians: bool = False):
    """Eqs. (7), (10)–(12) (``forward.project``, the numpy reference; ``compute.model_project`` runs kb.c)."""
    return forward.project(Xc, v, jacobians=jacobians)


def _project_delta8(Xc, v, jacobians: bool = False):
    return delta8.project(Xc, v, jacobians=jacobians)


def _start_kb(focal_length_px: float, p6: P.Params) -> np.ndarray:
    return p6.vector.copy()


def _start_delta8(focal_length_px: float, p6: P.Params) -> np.ndarray:
    return delta8.initial_vector(focal_length_px, (p6.u0, p6.v0))


@dataclass(frozen=True)
class Model:
    """One camera model as every part of kbref sees it. NOT IN PAPER (interface)."""
    name: str
    paper: str                                   # where the paper defines it
    layout: tuple                                # ParamSpec rows of its parameter vector
    mask: np.ndarray                             # the entries of that vector the model uses
    stages: tuple[str, ...]                      # Step 4 runs these models in turn
    generic: bool                                # Kannala–Brandt: Params, θmax, backward model
    can_project_behind_camera: bool              # rays at θ ≥ 90° have pixels
    _project: Callable = None
    _gauge: Callable = None
    _start: Callable = None
    positive: tuple = ()                         # parameters that must be > 0 (the generic ones: Params checks mu, mv)

    @property
    def names(self) -> tuple[str, ...]:
        """Names of the full parameter vector (23 for the generic models, 8 for δ8)."""
        return tuple(s.name for s in self.layout)

    @property
    def n_params(self) -> int:
        """The model's own parameters (6, 9, 23 or 8)."""
        return int(self.mask.sum())

    def project(self, Xc, v, jacobians: bool = False):
        """Camera-frame points (..., 3) → pixels (..., 2); with ``jacobians`` also duv_dX
        (..., 2, 3) and duv_dp (..., 2, len(names)). Paper: see ``paper``."""
        return self._project(Xc, v, jacobians)

    def gauge(self, v, theta_max: float):
        """(v′, fixed names): the same camera with its scale gauges fixed (module docstring)."""
        return self._gauge(v, theta_max, self.name)

    def start(self, focal_length_px: float, p6: P.Params) -> np.ndarray:
        """Step 4's initial parameter vector from Step 1's p6 (Section 4.1) and the nominal
        focal length: p6 itself for the generic models (the terms beyond p6 at zero, as the
        paper initialises them); δ8's own start (``delta8.initial_vector``)."""
        return self._start(focal_length_px, p6)

    def free(self, fixed=()) -> np.ndarray:
        """Mask of the parameters Step 4 estimates: the model's own, less ``fixed``."""
        m = self.mask.copy()
        for n in fixed:
            m[self.names.index(n)] = False
        return m

    def vector(self, params, where: str = "params") -> np.ndarray:
        """The full parameter vector from a name → value mapping (a result's ``params``)."""
        if self.generic:
            return P.Params.from_dict(params, self.name, where).vector
        if not isinstance(params, dict):
            raise InputError(f"{where}: expected an object of parameter names")
        missing = [n for n in self.names if n not in params]
        if missing:
            raise InputError(f"{where}: model {self.name} needs {', '.join(self.names)}; missing {missing}")
        for n in self.names:
            x = params[n]
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not np.isfinite(x):
                raise InputError(f"{where}.{n}: expected a finite number, got {x!r}"[:200])
        for n in self.positive:
            if not params[n] > 0:
                raise InputError(f"{where}.{n}: a focal length must be > 0, got {params[n]!r}")
        return np.array([float(params[n]) for n in self.names])

    def to_dict(self, v) -> dict[str, float]:
        return {n: float(x) for n, x in zip(self.names, v)}


def _kb(name: str, stages: tuple[str, ...], paper: str) -> Model:
    return Model(name, paper, P.LAYOUT, P.MASKS[name], stages, True, True, _project_kb, gauge_kb, _start_kb)


#: Paper order (Table 2's columns): δ8, p6, p9, p23.
REGISTRY: dict[str, Model] = {
    "delta8": Model("delta8", "Section 5.1 (Heikkilä's model [3])", delta8.LAYOUT, np.ones(delta8.N_PARAMS, bool),
                    ("delta8",), False, False, _project_delta8, _gauge_none, _start_delta8, ("fx", "fy")),
    "p6": _kb("p6", ("p6",), "Section 4.1 (k1, k2, mu, mv, u0, v0)"),
    "p9": _kb("p9", ("p6", "p9"), "Section 2.2 (p6 with k3, k4, k5)"),
    "p23": _kb("p23", ("p6", "p9", "p23"), "Section 2.2, Eqs. (6)–(11)"),
}


def names(generic: bool | None = None) -> tuple[str, ...]:
    """Model names in registry order; ``generic=True`` only the Kannala–Brandt ones. NOT IN PAPER."""
    return tuple(n for n, m in REGISTRY.items() if generic is None or m.generic == generic)


def get(name, where: str = "model") -> Model:
    """The registered model ``name``, or InputError naming the choices. NOT IN PAPER."""
    if not isinstance(name, str) or name not in REGISTRY:
        raise InputError(f"{where}: unknown model {name!r}, expected one of {', '.join(REGISTRY)}")
    return REGISTRY[name]
