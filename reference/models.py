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

A near-gauge of p23, fixed by construction in kbref's staged Step 4 (NOT IN PAPER; errata E7):
an aspect change mu → mu(1 + ε), mv → mv(1 − ε) moves x_d by ε(x_d, −y_d), radially ε r(θ) cos 2φ
and tangentially −ε r(θ) sin 2φ; the terms i3 (Δr ∝ l(θ) cos 2φ) and j4 (Δt ∝ m(θ) sin 2φ) make the
same pattern to first order in θ (δi3 = −ε k1/l1, δj4 = +ε k1/m1), and exactly when l(θ) ∝ m(θ) ∝
r(θ) (JY right's p23 fit: within 1.1 %, i3 = −j4 = 0.41 and mu/mv = 0.42 at the same RMS as mu/mv =
1). kbref's staged Step 4 adds a prior (``aspect_prior``): the aspect component ε of the (i3, j4)
pattern (``AspectComponent``) is a Gaussian N(0, 0.3 %²) against data of the measured noise, so the
fit cannot slide far along the valley, while a small aspect-like asymmetric distortion the data
do support stays (a hard constraint ε = 0 was tried and cost held-out accuracy: JY right 0.2976 px
against 0.2941 untied). ``tests/test_determinedness.py`` derives and checks both statements.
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


#: The prior on the aspect component of the asymmetric terms (``aspect_prior``): its standard
#: deviation, as a relative aspect change. NOT IN PAPER; chosen by held-out error on the shipped
#: fisheyes with held-out views (the comparison's split, p23 held-out RMS in px):
#:   σ_ε      JY right (mu/mv; p9 0.9980)   JY left    BabelCalib OV
#:   0.01     0.293947 (0.9872)             0.281243   0.457437
#:   0.003    0.294043 (0.9939)             0.281249   0.457437
#:   0.001    0.296102 (0.9973)             0.281235   0.457437
#:   none     0.295082 (0.47, the valley)   0.281243   0.457437
#: 0.3 % keeps JY right within 0.0001 px of the best held-out value while its aspect stays within
#: 1 % of p9's (and Eq. 16 within 7.1e-4 px of exact inside the control points' hull); the shipped
#: cameras' p9 pixel aspects are all within 0.5 % of 1.
ASPECT_SIGMA = 0.003


@dataclass(frozen=True)
class AspectComponent:
    """The aspect component ε of p23's (i3, j4) terms (module docstring): their pattern i3 l cos 2φ u_r
    + j4 m sin 2φ u_φ projected onto the aspect pattern r (cos 2φ u_r − sin 2φ u_φ), θ weighted
    uniformly on [0, θmax] and φ averaged:

      ε = (kᵀ G l · i3 − kᵀ G m · j4) / (kᵀ Gr k),   G = ½ ∫ b₅ b₃ᵀ dθ,  Gr = ∫ b₅ b₅ᵀ dθ,

    b₅ = (θ, θ³, …, θ⁹) (r's basis), b₃ = (θ, θ³, θ⁵) (l's and m's); ∫ θ^n dθ = θmax^(n+1)/(n+1).
    ε is the relative aspect change the terms make (at l = m = r and j4 = −i3, ε = i3 exactly);
    invariant under the gauges (s·l, i/s), (s·m, j/s) and (s·k, s·i, s·j, mu/s, mv/s). NOT IN PAPER."""
    G: np.ndarray
    Gr: np.ndarray

    def amplitude(self, v) -> float:
        v = np.asarray(v, float)
        k = v[P.K]
        num = (k @ self.G @ v[P.L]) * v[P.INDEX["i3"]] - (k @ self.G @ v[P.M]) * v[P.INDEX["j4"]]
        return float(num / (k @ self.Gr @ k))

    def gradient(self, v) -> np.ndarray:
        """∂ε/∂v (23,), analytic (quotient rule)."""
        v = np.asarray(v, float)
        k, i3, j4 = v[P.K], v[P.INDEX["i3"]], v[P.INDEX["j4"]]
        ci, cj, den = k @ self.G @ v[P.L], k @ self.G @ v[P.M], k @ self.Gr @ k
        num = ci * i3 - cj * j4
        g = np.zeros(P.N_PARAMS)
        dnum_dk = (self.G @ v[P.L]) * i3 - (self.G @ v[P.M]) * j4
        g[P.K] = dnum_dk / den - num * (2 * self.Gr @ k) / den ** 2
        g[P.L] = (self.G.T @ k) * i3 / den
        g[P.M] = -(self.G.T @ k) * j4 / den
        g[P.INDEX["i3"]] = ci / den
        g[P.INDEX["j4"]] = -cj / den
        return g


def aspect_component(theta_max: float) -> AspectComponent:
    """``AspectComponent`` up to θmax (closed-form integrals). NOT IN PAPER."""
    e5, e3 = np.array([1, 3, 5, 7, 9]), np.array([1, 3, 5])
    n, nr = e5[:, None] + e3[None, :], e5[:, None] + e5[None, :]
    return AspectComponent(0.5 * theta_max ** (n + 1) / (n + 1), theta_max ** (nr + 1) / (nr + 1))


@dataclass(frozen=True)
class Prior:
    """One prior residual row of Step 4's cost, weight·ε(v) (``solver``; NOT IN PAPER): the aspect
    component of p23's asymmetric terms with standard deviation ``ASPECT_SIGMA`` (a MAP estimate;
    ``weight`` = σ̂/σ_ε, σ̂ the data's noise per coordinate, so the row is (ε/σ_ε) in units of σ̂)."""
    component: AspectComponent
    weight: float
    theta_max: float

    def residual(self, v) -> float:
        return self.weight * self.component.amplitude(v)

    def gradient(self, v) -> np.ndarray:
        return self.weight * self.component.gradient(v)

    def to_json(self) -> dict:
        return {"name": "aspect", "parameters": ["i3", "j4"], "sigma": ASPECT_SIGMA, "weight": self.weight,
                "theta_max": self.theta_max,
                "why": f"a Gaussian prior (σ = {ASPECT_SIGMA:g}) on the aspect change the asymmetric terms make "
                       "(models.AspectComponent; NOT IN PAPER)"}

    @classmethod
    def from_json(cls, d: dict) -> "Prior":
        return cls(aspect_component(float(d["theta_max"])), float(d["weight"]), float(d["theta_max"]))


def aspect_prior(theta_max: float, noise_sigma_px: float) -> Prior:
    """The aspect prior of the staged p23 stage: ε ~ N(0, ASPECT_SIGMA²) against data of noise σ̂ per
    coordinate. NOT IN PAPER."""
    return Prior(aspect_component(theta_max), float(noise_sigma_px) / ASPECT_SIGMA, float(theta_max))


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
