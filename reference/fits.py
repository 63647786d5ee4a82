"""Section 3: fitting the polynomial r(θ) and Mičušík's M1/M2 to the classical projections.

Paper: Section 3 and Table 1. "The projections were approximated between 0 and θmax …
discretized using the step of 0.1° and the models M1 and M2 were fitted by using the
Levenberg–Marquardt method." The error of a fit is "the maximum vertical distance between
the desired curve and the approximation".

The same P3 fit is Step 1 of the calibration (Section 4.1): ``fit_odd_polynomial`` serves both.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from . import projections as pr
from . import radial

#: Section 3: f = 200 px; θmax per projection (degrees) in the order of Eqs. (1)–(5).
TABLE1_F = 200.0
#: Step 1's fit of k1θ + k2θ³ to a perspective nominal lens stops at this θ (tan 90° is infinite):
#: ``nominal_k1k2``, errata E8. NOT IN PAPER.
PERSPECTIVE_FIT_MAX_DEG = 89.0
TABLE1_THETA_MAX_DEG = {"perspective": 60.0, "stereographic": 110.0, "equidistance": 110.0,
                        "equisolid": 110.0, "orthogonal": 90.0}
#: Table 1 as printed (px, as strings: the printed digits carry the paper's rounding),
#: rows (1)–(5), columns M1, M2, P3, P9.
TABLE1_PAPER = {
    "perspective": {"M1": "69", "M2": "13", "P3": "12", "P9": "0.1"},
    "stereographic": {"M1": "90", "M2": "13", "P3": "13", "P9": "0.0"},
    "equidistance": {"M1": "0.0", "M2": "0.0", "P3": "0.0", "P9": "0.0"},
    "equisolid": {"M1": "0.0", "M2": "1.8", "P3": "0.33", "P9": "0.0"},
    "orthogonal": {"M1": "0.0", "M2": "9.7", "P3": "1.80", "P9": "0.0"},
}


def printed_decimals(s: str) -> int:
    """Number of decimals a printed table value carries ("1.80" → 2, "69" → 0; a power of ten
    counts: "2.1e-5", the paper's 2.1 · 10⁻⁵, → 6).

    NOT IN PAPER (reading the table's rounding)."""
    mant, _, exp = s.lower().partition("e")
    d = len(mant.split(".")[1]) if "." in mant else 0
    return d - int(exp) if exp else d


def agrees_with_printed(value: float, printed: str) -> bool:
    """True if ``value`` rounds (half up) to the printed table entry.

    NOT IN PAPER (reading the table's rounding)."""
    d = printed_decimals(printed)
    return abs(value - float(printed)) <= 0.5 * 10 ** (-d) + 1e-12


@dataclass
class Fit:
    model: str
    params: np.ndarray
    max_error: float                  # max |r_fit − r| over the grid (the paper's Table 1 figure)
    rms_error: float
    starts: list = field(default_factory=list)   # (start, cost, params) of every start tried
    note: str = ""


def theta_grid(theta_max: float, step_deg: float = 0.1) -> np.ndarray:
    """θ = 0, 0.1°, …, θmax (radians), the paper's discretisation.

    Paper: Section 3 ("discretized using the step of 0.1°"). Deviations from the paper: None.
    """
    n = int(round(np.degrees(theta_max) / step_deg))
    return np.radians(np.arange(n + 1) * step_deg)


def fit_odd_polynomial(theta, r, n_terms: int) -> np.ndarray:
    """Least-squares k of r ≈ Σ_{n=1..n_terms} k_n θ^(2n−1): P3 (n_terms = 2) or P9 (5).

    theta, r : (N,) → k : (n_terms,).

    Paper: Section 3 (P3, P9: "the polynomial model (6) with the first two / five terms") and
    Step 1 of Section 4.1 ("fitting the model r = k1θ + k2θ³ to the desired projection").

    Deviations from the paper: None; solved as a linear least-squares problem with columns
    scaled to unit norm (numpy lstsq), which is what LM would converge to in one step.
    """
    theta = np.asarray(theta, float)
    A = theta[:, None] ** (2 * np.arange(n_terms) + 1)
    s = np.linalg.norm(A, axis=0)
    s[s == 0] = 1
    k, *_ = np.linalg.lstsq(A / s, np.asarray(r, float), rcond=None)
    return k / s


def _lm(resid, starts):
    out = []
    for x0 in starts:
        try:
            sol = least_squares(resid, x0, method="lm", x_scale="jac", xtol=1e-15, ftol=1e-15,
                                gtol=1e-15, max_nfev=20000)
            out.append((np.array(x0, float), float(2 * sol.cost), sol.x))
        except ValueError:                       # NaN residuals at the start
            continue
    return out


def fit_m1(theta, r, f: float) -> Fit:
    """Mičušík's M1, r = (a/b) sin(bθ), by Levenberg–Marquardt from several starts.

    Paper: Section 3, model (M1), fitted "by using the Levenberg–Marquardt method".

    Deviations from the paper: NOT IN PAPER — the start points: a = f and
    b ∈ {0.01, 0.25, 0.5, 0.75, 1, 1.5, 2}/rad (b = 1 is the orthogonal projection exactly,
    b = 0.5 the equisolid). The start with the smallest sum of squares is reported; all
    starts are kept in ``Fit.starts`` for the docs.
    """
    def resid(x):
        return pr.micusik_m1(theta, x[0], x[1]) - r
    starts = [(f, b) for b in (0.01, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0)]
    return _best("M1", resid, _lm(resid, starts), lambda x: pr.micusik_m1(theta, *x) - r)


def fit_m2(theta, r, f: float) -> Fit:
    """Mičušík's M2, r = (a − √(a² − 4bθ²))/(2bθ), by Levenberg–Marquardt from several starts.

    Paper: Section 3, model (M2).

    Deviations from the paper: NOT IN PAPER — (a) starts a = 1/f and
    b = c·a²/(4θmax²) with c ∈ {−4, −2, −1, −0.5, 0, 0.5, 0.9, 0.99}; (b) during the
    iteration, a negative discriminant a² − 4bθ² is clipped to 0 (the continuous extension
    r = 2θ/a) so that LM can step; the reported fit must have a non-negative discriminant on
    the whole grid, else it is discarded.
    """
    tmax = float(np.max(theta))

    def model(x):
        a, b = x
        disc = np.maximum(a * a - 4 * b * theta * theta, 0.0)
        return 2 * theta / (a + np.sqrt(disc))

    def resid(x):
        return model(x) - r
    a0 = 1.0 / f
    starts = [(a0, c * a0 * a0 / (4 * tmax * tmax)) for c in (-4, -2, -1, -0.5, 0, 0.5, 0.9, 0.99)]
    sols = [(x0, c, x) for x0, c, x in _lm(resid, starts) if x[0] ** 2 - 4 * x[1] * tmax ** 2 >= 0]
    return _best("M2", resid, sols, lambda x: pr.micusik_m2(theta, *x) - r)


def _best(name, resid, sols, exact_resid):
    if not sols:
        raise RuntimeError(f"{name}: no start converged to a valid fit")
    x0, cost, x = min(sols, key=lambda s: s[1])
    e = exact_resid(x)
    return Fit(name, x, float(np.max(np.abs(e))), float(np.sqrt(np.mean(e ** 2))),
               starts=sols, note=f"best of {len(sols)} LM starts; start {np.array2string(np.asarray(x0), precision=4)}")


def fit_polynomial(theta, r, n_terms: int) -> Fit:
    """P3 or P9 as a ``Fit``. Paper: Section 3 (P3, P9). Deviations from the paper: None."""
    k = fit_odd_polynomial(theta, r, n_terms)
    kk = np.zeros(5)
    kk[:n_terms] = k
    e = radial.r_of_theta(theta, kk) - r
    return Fit("P3" if n_terms == 2 else "P9", k, float(np.max(np.abs(e))), float(np.sqrt(np.mean(e ** 2))))


def table1_fits(f: float = TABLE1_F, step_deg: float = 0.1):
    """All 20 fits of Table 1: {projection: {model: Fit}}.

    Paper: Section 3, Table 1 (f = 200 px; θmax = 60°, 110°, 110°, 110°, 90°; step 0.1°).
    Deviations from the paper: the M1/M2 start points (see ``fit_m1``, ``fit_m2``).
    """
    out = {}
    for name in pr.PROJECTIONS:
        theta = theta_grid(np.radians(TABLE1_THETA_MAX_DEG[name]), step_deg)
        r = pr.projection_r(name, theta, f)
        out[name] = {"M1": fit_m1(theta, r, f), "M2": fit_m2(theta, r, f),
                     "P3": fit_polynomial(theta, r, 2), "P9": fit_polynomial(theta, r, 5)}
    return out


def initial_k(projection: str, f: float, theta_max: float, step_deg: float = 0.1) -> np.ndarray:
    """Step 1 of Section 4.1: k1, k2 from the nominal projection, focal length and θmax.

    Returns k (5,) with k3 = k4 = k5 = 0.

    Paper: Section 4.1, Step 1 ("fitting the model r = k1θ + k2θ³ to the desired projection,
    (1)-(5), with the manufacturer's values for the nominal focal length f and the angle of
    view θmax"). Deviations from the paper: the fit uses the 0.1° grid of Section 3; for the
    perspective projection θmax is capped at 89° (tan θ is infinite at 90°) — NOT IN PAPER.
    """
    tmax = min(theta_max, np.radians(PERSPECTIVE_FIT_MAX_DEG)) if projection == "perspective" else theta_max
    tmax = min(tmax, pr.THETA_LIMIT[projection])
    theta = theta_grid(tmax, step_deg)
    k = np.zeros(5)
    k[:2] = fit_odd_polynomial(theta, pr.projection_r(projection, theta, f), 2)
    return k
