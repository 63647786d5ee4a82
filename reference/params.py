"""The parameter layout of the generic camera model: one table, one float64 vector.

Paper: Section 2.2 (the full model p23, Eqs. 6–11) and Section 4.1 (the short-hand
p6 = (k1, k2, mu, mv, u0, v0)); p9 adds k3, k4, k5 (Section 2.2, last paragraph).

This table is the single source of the parameters' names, symbols, groups, units and
Jacobian column order. The reduced models p6 ⊂ p9 ⊂ p23 are boolean masks over the same
23-vector: a p6 camera is a p23 camera whose other 17 entries are zero.

Units: r(θ) and the asymmetric terms are lengths on the "sensor plane" in whatever unit
mu and mv divide (the paper: mm with mu, mv in pixels/mm). Only the products matter.

Gauges (Section 2.2 notes p9 has 9 parameters but 8 degrees of freedom):

1. (k1..k5, l1..l3, m1..m3) → s·(…) and (mu, mv) → (mu, mv)/s leaves every pixel unchanged.
2. Δr = (l1θ + l2θ³ + l3θ⁵)(i1 cos φ + …): (l, i) → (s·l, i/s) leaves Δr unchanged.
3. The same for Δt with (m, j).

How kbref fixes them is declared once, with the models, in ``kbref.models`` (``gauge_kb``):
k1 is held at its Step-1 value, and in p23 the dominant term of each θ-polynomial is held at 1
(re-chosen during Step 4; docs/errata.md E2). NOT IN PAPER: the paper does not say how the
gauges are fixed. ``tests/test_models.py`` proves the choice by the rank of ∂m/∂p.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from .errors import InputError


@dataclass(frozen=True)
class ParamSpec:
    name: str        # ASCII name used in files and code (paper's letter)
    symbol: str      # paper's symbol
    group: str       # radial | dr_poly | dr_fourier | dt_poly | dt_fourier | affine
    unit: str
    description: str


LAYOUT: tuple[ParamSpec, ...] = (
    ParamSpec("k1", "k_1", "radial", "len/rad", "r(θ) coefficient of θ (Eq. 6)"),
    ParamSpec("k2", "k_2", "radial", "len/rad³", "r(θ) coefficient of θ³ (Eq. 6)"),
    ParamSpec("k3", "k_3", "radial", "len/rad⁵", "r(θ) coefficient of θ⁵ (Eq. 6)"),
    ParamSpec("k4", "k_4", "radial", "len/rad⁷", "r(θ) coefficient of θ⁷ (Eq. 6)"),
    ParamSpec("k5", "k_5", "radial", "len/rad⁹", "r(θ) coefficient of θ⁹ (Eq. 6)"),
    ParamSpec("l1", "l_1", "dr_poly", "len/rad", "Δr θ-polynomial, θ (Eq. 8)"),
    ParamSpec("l2", "l_2", "dr_poly", "len/rad³", "Δr θ-polynomial, θ³ (Eq. 8)"),
    ParamSpec("l3", "l_3", "dr_poly", "len/rad⁵", "Δr θ-polynomial, θ⁵ (Eq. 8)"),
    ParamSpec("i1", "i_1", "dr_fourier", "1", "Δr Fourier factor, cos φ (Eq. 8)"),
    ParamSpec("i2", "i_2", "dr_fourier", "1", "Δr Fourier factor, sin φ (Eq. 8)"),
    ParamSpec("i3", "i_3", "dr_fourier", "1", "Δr Fourier factor, cos 2φ (Eq. 8)"),
    ParamSpec("i4", "i_4", "dr_fourier", "1", "Δr Fourier factor, sin 2φ (Eq. 8)"),
    ParamSpec("m1", "m_1", "dt_poly", "len/rad", "Δt θ-polynomial, θ (Eq. 9)"),
    ParamSpec("m2", "m_2", "dt_poly", "len/rad³", "Δt θ-polynomial, θ³ (Eq. 9)"),
    ParamSpec("m3", "m_3", "dt_poly", "len/rad⁵", "Δt θ-polynomial, θ⁵ (Eq. 9)"),
    ParamSpec("j1", "j_1", "dt_fourier", "1", "Δt Fourier factor, cos φ (Eq. 9)"),
    ParamSpec("j2", "j_2", "dt_fourier", "1", "Δt Fourier factor, sin φ (Eq. 9)"),
    ParamSpec("j3", "j_3", "dt_fourier", "1", "Δt Fourier factor, cos 2φ (Eq. 9)"),
    ParamSpec("j4", "j_4", "dt_fourier", "1", "Δt Fourier factor, sin 2φ (Eq. 9)"),
    ParamSpec("mu", "m_u", "affine", "px/len", "pixels per unit length, horizontal (Eq. 11)"),
    ParamSpec("mv", "m_v", "affine", "px/len", "pixels per unit length, vertical (Eq. 11)"),
    ParamSpec("u0", "u_0", "affine", "px", "principal point, column (Eq. 11)"),
    ParamSpec("v0", "v_0", "affine", "px", "principal point, row (Eq. 11)"),
)

NAMES: tuple[str, ...] = tuple(s.name for s in LAYOUT)
INDEX: dict[str, int] = {n: i for i, n in enumerate(NAMES)}
N_PARAMS = len(NAMES)

# Slices of the flat vector, one per group (Jacobian columns follow the same order).
K = slice(0, 5)
L = slice(5, 8)
I = slice(8, 12)
M = slice(12, 15)
J = slice(15, 19)
AFFINE = slice(19, 23)

_P6 = ("k1", "k2", "mu", "mv", "u0", "v0")
_P9 = _P6 + ("k3", "k4", "k5")


def _mask(names) -> np.ndarray:
    m = np.zeros(N_PARAMS, bool)
    m[[INDEX[n] for n in names]] = True
    m.setflags(write=False)
    return m


#: The reduced models as masks over the 23-vector (Section 2.2). The model registry
#: (``kbref.models``) is the one list of model names; these are its p6/p9/p23 layouts.
MASKS: dict[str, np.ndarray] = {
    "p6": _mask(_P6),
    "p9": _mask(_P9),
    "p23": _mask(NAMES),
}


class Params:
    """A read-only 23-vector of generic-model parameters with named views.

    ``p.vector`` is the flat float64 array (order of ``NAMES``) for the optimizer;
    ``p.k`` (5,), ``p.l`` (3,), ``p.i`` (4,), ``p.m`` (3,), ``p.j`` (4,), ``p.mu``,
    ``p.mv``, ``p.u0``, ``p.v0`` are views for readers.
    """

    __slots__ = ("vector",)

    def __init__(self, vector):
        v = np.array(vector, dtype=np.float64).reshape(-1)
        if v.shape != (N_PARAMS,):
            raise InputError(f"parameter vector has {v.size} entries, expected {N_PARAMS}")
        v.setflags(write=False)
        self.vector = v

    # -- construction -------------------------------------------------------------------
    @classmethod
    def from_dict(cls, d: Mapping[str, float], model: str = "p23", where: str = "params"):
        """Build from a name → value mapping (the ``"params"`` object of kbref files).

        Every parameter of ``model`` must be present; parameters outside the model may be
        omitted (taken as 0) but, if present, must be 0. Unknown names are an error.
        """
        if not isinstance(model, str) or model not in MASKS:
            raise InputError(f"{where}: unknown model {model!r}, expected one of {sorted(MASKS)}")
        if not isinstance(d, Mapping):
            raise InputError(f"{where}: expected an object of parameter names, got {type(d).__name__}")
        unknown = sorted(set(d) - set(NAMES))
        if unknown:
            raise InputError(f"{where}: unknown parameter(s) {unknown}; expected names {list(NAMES)}")
        mask = MASKS[model]
        v = np.zeros(N_PARAMS)
        for idx, name in enumerate(NAMES):
            if name not in d:
                if mask[idx]:
                    raise InputError(f"{where}: missing parameter {name!r} (model {model})")
                continue
            val = d[name]
            if isinstance(val, bool) or not isinstance(val, (int, float)):
                raise InputError(f"{where}.{name}: expected a number, got {val!r}")
            if not np.isfinite(val):
                raise InputError(f"{where}.{name}: expected a finite number, got {val!r}")
            if not mask[idx] and val != 0:
                raise InputError(f"{where}.{name}: model {model} has no parameter {name}, "
                                 f"but it is {val!r} (expected 0 or absent)")
            v[idx] = float(val)
        for name in ("mu", "mv"):
            if v[INDEX[name]] <= 0:
                raise InputError(f"{where}.{name}: expected > 0, got {v[INDEX[name]]!r}")
        return cls(v)

    @classmethod
    def from_named(cls, **values: float) -> "Params":
        """Params(k1=…, mu=…, …); absent names are 0."""
        full = {n: 0.0 for n in NAMES}
        unknown = sorted(set(values) - set(NAMES))
        if unknown:
            raise InputError(f"unknown parameter(s) {unknown}")
        full.update(values)
        return cls.from_dict(full, "p23")

    def to_dict(self) -> dict[str, float]:
        return {n: float(x) for n, x in zip(NAMES, self.vector)}

    def replace(self, **values: float) -> "Params":
        v = self.vector.copy()
        for n, x in values.items():
            v[INDEX[n]] = x
        return Params(v)

    def restricted(self, model: str) -> "Params":
        """This camera with the parameters outside ``model`` set to zero."""
        return Params(np.where(MASKS[model], self.vector, 0.0))

    def smallest_model(self) -> str:
        """The smallest of p6, p9, p23 whose mask covers every non-zero entry."""
        nz = self.vector != 0
        for name in ("p6", "p9", "p23"):
            if not np.any(nz & ~MASKS[name]):
                return name
        return "p23"  # unreachable

    # -- named views ----------------------------------------------------------------------
    k = property(lambda s: s.vector[K])
    l = property(lambda s: s.vector[L])
    i = property(lambda s: s.vector[I])
    m = property(lambda s: s.vector[M])
    j = property(lambda s: s.vector[J])
    mu = property(lambda s: s.vector[19])
    mv = property(lambda s: s.vector[20])
    u0 = property(lambda s: s.vector[21])
    v0 = property(lambda s: s.vector[22])

    @property
    def has_asymmetric(self) -> bool:
        return bool(np.any(self.vector[5:19] != 0))

    def __repr__(self) -> str:
        nz = ", ".join(f"{n}={x:.6g}" for n, x in zip(NAMES, self.vector) if x != 0)
        return f"Params({nz})"

    def __eq__(self, other) -> bool:
        return isinstance(other, Params) and np.array_equal(self.vector, other.vector)

    __hash__ = None


# ---------------------------------------------------------------------------------------
# The KB4 convention (OpenCV cv::fisheye, Kalibr "pinhole-equi", COLMAP/PoseLib OPENCV_FISHEYE)
# ---------------------------------------------------------------------------------------
#: KB4's names, in its order: r_d(θ) = θ(1 + k1θ² + k2θ⁴ + k3θ⁶ + k4θ⁸), u = fx·r_d cos φ + cx, …
KB4_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4")


def to_kb4(p: Params) -> dict[str, float]:
    """p6/p9 → the KB4 convention: fx = k1·mu, fy = k1·mv, cx = u0, cy = v0, and KB4's
    k1..k4 = the paper's k2..k5 divided by its k1. NOT IN PAPER (a naming convention of other
    libraries; the pixel origin is unchanged: (0, 0) is the centre of the top-left pixel).

    The paper's r(θ) = k1θ + k2θ³ + … (Eq. 6) times mu equals fx·θ(1 + (k2/k1)θ² + …), so both
    conventions give the same pixels. Raises InputError for asymmetric terms (KB4 has none)."""
    if p.has_asymmetric:
        raise InputError("the KB4 convention has no asymmetric terms (l, i, m, j): only p6/p9 convert")
    k = p.k
    if not k[0] > 0:
        raise InputError(f"k1 = {k[0]!r}: the KB4 convention needs k1 > 0 (fx = k1·mu)")
    out = {"fx": float(k[0] * p.mu), "fy": float(k[0] * p.mv), "cx": float(p.u0), "cy": float(p.v0)}
    out.update({f"k{n}": float(k[n] / k[0]) for n in range(1, 5)})
    return out


def from_kb4(d: Mapping[str, float], where: str = "params") -> Params:
    """The KB4 convention (``KB4_NAMES``) → p9 in the gauge k1 = 1 (so mu = fx, mv = fy).
    NOT IN PAPER. Every name must be present, finite, with fx, fy > 0; nothing else allowed."""
    if not isinstance(d, Mapping):
        raise InputError(f"{where}: expected an object with {', '.join(KB4_NAMES)}, got {type(d).__name__}")
    extra, missing = sorted(set(d) - set(KB4_NAMES)), [n for n in KB4_NAMES if n not in d]
    if extra or missing:
        raise InputError(f"{where}: KB4 parameters are {', '.join(KB4_NAMES)}"
                         + (f"; missing {missing}" if missing else "") + (f"; unknown {extra}" if extra else ""))
    for n in KB4_NAMES:
        val = d[n]
        if isinstance(val, bool) or not isinstance(val, (int, float)) or not np.isfinite(val):
            raise InputError(f"{where}.{n}: expected a finite number, got {val!r}")
    return Params.from_named(k1=1.0, k2=d["k1"], k3=d["k2"], k4=d["k3"], k5=d["k4"],
                             mu=d["fx"], mv=d["fy"], u0=d["cx"], v0=d["cy"])
