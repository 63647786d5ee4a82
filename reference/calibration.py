"""Step 4 of Section 4.1 (and Section 4.2): minimise the reprojection error, Eq. (18).

Paper: Section 4.1, Step 4: with the initial internal and external parameters, "the camera
parameters are refined by minimizing the sum of squared distances between the measured and
modeled control point projections"

  Σ_j Σ_i d(m_j^i, m̂_j^i)²                                                           (18)

"using the Levenberg–Marquardt algorithm", with m̂_j^i = P_j(X^i) from Eqs. (17), (7) or (10),
and (11). For circular control points m̂_j^i is the centroid of the projected circle, Eq. (19)
(Section 4.2).

kbref's Step 4:
- Levenberg–Marquardt with the analytic Jacobian, assembled block by block (each view's pose
  touches only its own residuals), Marquardt's scaling diag(JᵀJ), and the Schur complement
  over the pose blocks; MINPACK (scipy ``least_squares(method="lm")``) as a cross-check
  (``optimise(solver=…)``).
- Staged as the paper describes: p6 first, then p9 (k3…k5 from 0), then p23 (asymmetric
  terms from 0), each stage starting from the previous one. The gauges of
  ``params.GAUGE_FIXED`` are held fixed (docs/errata.md E2).
- δ8 (Heikkilä's model, ``reference.delta8``) by the same machinery, its poses initialised by
  Steps 1–3 of the generic model.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from . import centroid as C
from . import delta8, forward, geometry, initialization, params as P
from .errors import DegenerateError, InputError, KbrefError
from .observations import Observations, View

MODELS = ("p6", "p9", "p23", "delta8")
STAGES = {"p6": ("p6",), "p9": ("p6", "p9"), "p23": ("p6", "p9", "p23"), "delta8": ("delta8",)}
BOUNDARY_SAMPLES = 64      # K of the Green form of Eq. (19); see tests/test_centroid.py


@dataclass
class ModelSpec:
    """The camera model as the optimiser sees it. NOT IN PAPER (interface)."""
    name: str
    names: tuple[str, ...]
    free: np.ndarray                       # bool mask over the parameter vector
    project_jac: object                    # (Xc, v, jacobians) -> m[, duv_dX, duv_dp]


def kb_spec(model: str, gauge: tuple[str, ...] = P.GAUGE_FIXED) -> ModelSpec:
    """p6/p9/p23 with the gauge parameters ``gauge`` held fixed (default params.GAUGE_FIXED;
    the p23 stage chooses its own with ``polynomial_gauge``). NOT IN PAPER (interface)."""
    free = P.MODELS[model].copy()
    for g in gauge:
        free[P.INDEX[g]] = False

    def pj(Xc, v, jacobians=False):
        return forward.project(Xc, P.Params(v), jacobians=jacobians)
    return ModelSpec(model, P.NAMES, free, pj)


def polynomial_gauge(v, theta_max: float):
    """Fix the scale gauges of Eqs. (8)–(9) on the dominant term of each θ-polynomial.

    v : (23,) → (v′, names): in Δr = (l1θ + l2θ³ + l3θ⁵)(i1 cos φ + …) the pair (l, i) can be
    rescaled as (s·l, i/s). kbref picks the term of l largest at θmax, |l_a|·θmax^(2a−1),
    rescales so that l_a = 1 (the Fourier factor i takes the scale), and holds l_a fixed; the
    same for (m, j). A zero polynomial becomes l = (1, 0, 0). Returns the rescaled vector (the
    same function: every pixel unchanged) and the fixed names, always with k1.

    NOT IN PAPER. Why not always l1 = m1 = 1 (errata E2): when the true θ-polynomial has
    (almost) no linear term — e.g. the p23 calibration of OpenCV's JY fisheye, l ≈ (1, −48, 17)
    in the l1 = 1 gauge — that gauge is near-singular, and LM creeps along it for hundreds of
    evaluations (l2 → −2500, i → 0) without changing the projection (the Section 5.3 sweep
    of compare/fig6.py found it; tests/test_calibration.py::test_polynomial_gauge).
    """
    v = np.array(v, float).copy()
    names = ["k1"]
    powers = theta_max ** np.array([1.0, 3.0, 5.0])
    for sym, pl, pf in (("l", P.L, P.I), ("m", P.M, P.J)):
        size = np.abs(v[pl]) * powers
        if not np.any(size > 0):
            v[pl] = [1.0, 0.0, 0.0]
            names.append(f"{sym}1")
            continue
        a = int(np.argmax(size))
        s = v[pl][a]
        v[pl] = v[pl] / s
        v[pf] = v[pf] * s
        names.append(f"{sym}{a + 1}")
    return v, tuple(names)


def delta8_spec() -> ModelSpec:
    """δ8 (all 8 parameters free). NOT IN PAPER (interface)."""
    return ModelSpec("delta8", delta8.NAMES, np.ones(8, bool),
                     lambda Xc, v, jacobians=False: delta8.project(Xc, v, jacobians=jacobians))


@dataclass
class Problem:
    """Data of Eq. (18): per view, target points and measured pixels."""
    X: list                      # per view (N_j, 3)
    m: list                      # per view (N_j, 2)
    radius: float | None         # circle radius (centroid correction) or None (points)
    normals: list | None = None  # per view (N_j, 3) circle-plane normals, or None (planar views)
    K: int = BOUNDARY_SAMPLES
    _Xb: list = field(default_factory=list, repr=False)
    _Xall: np.ndarray = field(default=None, repr=False)      # all target points (or boundary samples)
    _view: np.ndarray = field(default=None, repr=False)      # their view index
    _split: np.ndarray = field(default=None, repr=False)     # where each view's circles/points end

    def __post_init__(self):
        counts = [len(X) for X in self.X]
        self._split = np.cumsum(counts)[:-1]
        if self.radius is None:
            self._Xall = np.concatenate(self.X)
            self._view = np.repeat(np.arange(len(self.X)), counts)
            return
        for j, X in enumerate(self.X):
            n = self.normals[j] if self.normals else None
            if n is None:
                frame = initialization.plane_frame(X)
                if frame is None:
                    raise InputError(f"view {j}: circles on a non-planar target need object_normals "
                                     "(the plane of each circle) for the centroid correction")
                n = np.tile(frame[0][:, 2], (len(X), 1))
            self._Xb.append(C.boundary_points_3d(X, n, self.radius, self.K))
        self._Xall = np.concatenate([b.reshape(-1, 3) for b in self._Xb])
        self._view = np.repeat(np.arange(len(self.X)), [c * self.K for c in counts])


def predict(spec: ModelSpec, v, poses, prob: Problem, jacobians: bool = False):
    """m̂_j^i for every view: projected points (Eqs. 17, 10–11) or, with circles, projected
    circle centroids (Eq. 19, Green form). With ``jacobians``, also per view
    (dm/dv (N, 2, n_params), dm/dpose (N, 2, 6)).

    Paper: Eqs. (17), (18), (19). Deviations from the paper: the centroid uses the boundary
    (Green) form of Eq. (19) with K samples (``centroid.green_centroid``) — NOT IN PAPER.
    """
    # all views at once: each point (or boundary sample) carries its view's pose
    Rs = np.array([geometry.rotation_matrix(w) for w, _ in poses])
    ts = np.array([t for _, t in poses])
    idx = prob._view
    Xt = prob._Xall
    Xc = np.einsum("nij,nj->ni", Rs[idx], Xt) + ts[idx]
    D = C.spectral_derivative_matrix(prob.K) if prob.radius is not None else None
    N = len(prob._Xall) // (prob.K if prob.radius is not None else 1)
    if not jacobians:
        m = spec.project_jac(Xc, v)
        if prob.radius is not None:
            m = C.green_centroid(m.reshape(N, prob.K, 2), D)
        return np.split(m, prob._split)
    m, dX, dp = spec.project_jac(Xc, v, jacobians=True)
    # ∂(R X)/∂w per view (geometry.drotated_dw), evaluated for all points at once
    # R [X]× M = [R X]× (R M): per point the cross product of R X with the columns of R M
    RM = np.einsum("vij,vjk->vik", Rs, np.array([_drot_factor(w) for w, _ in poses]))[idx]
    Xr = Xc - ts[idx]
    dXc_dw = -np.cross(Xr[:, None, :], np.swapaxes(RM, 1, 2)).swapaxes(1, 2)
    dpose = np.concatenate([dX @ dXc_dw, dX], -1)
    if prob.radius is not None:
        c, dc = C.green_centroid(m.reshape(N, prob.K, 2), D, jacobian=True)
        # chain rule through the centroid: (N, 2, K·2) @ (N, K·2, ·) (a batched matmul; einsum is slower)
        dcf = dc.reshape(N, 2, 2 * prob.K)
        dp = dcf @ dp.reshape(N, 2 * prob.K, -1)
        dpose = dcf @ dpose.reshape(N, 2 * prob.K, 6)
        m = c
    return list(zip(np.split(m, prob._split), np.split(dp, prob._split), np.split(dpose, prob._split)))


def _drot_factor(w):
    """M(w) with ∂(R(w) X)/∂w = −R [X]× M(w) (geometry.drotated_dw). NOT IN PAPER."""
    w = np.asarray(w, float)
    a2 = float(w @ w)
    if a2 < 1e-20:
        return np.eye(3)
    R = geometry.rotation_matrix(w)
    return (np.outer(w, w) + (R.T - np.eye(3)) @ geometry.skew(w)) / a2


@dataclass
class StageResult:
    model: str
    v: np.ndarray
    poses: list
    rms_px: float
    nfev: int
    status: int
    message: str
    success: bool


def _rms(pred, prob):
    d2 = np.concatenate([np.sum((p - m) ** 2, axis=1) for p, m in zip(pred, prob.m)])
    return float(np.sqrt(np.mean(d2)))


def optimise(spec: ModelSpec, v0, poses0, prob: Problem, max_nfev: int | None = None,
             solver: str = "schur") -> StageResult:
    """One Levenberg–Marquardt run of Eq. (18) over spec.free and all poses.

    Paper: Section 4.1, Step 4 (Eq. 18, "using the Levenberg–Marquardt algorithm").

    Deviations from the paper: None in the cost. Two implementations of LM, which the tests
    run against each other (tests/test_calibration.py::test_solvers_agree):
    ``solver="schur"`` (default, NOT IN PAPER in its details) — Marquardt's damping of the
    normal equations with the scaling diag(JᵀJ), solved by the Schur complement of the
    block-sparse structure (each view's 6 pose unknowns touch only that view's residuals),
    Nielsen's update of the damping; ``solver="minpack"`` — scipy's ``least_squares(method="lm")``
    (MINPACK) with the same analytic Jacobian, dense. On the 34-view fisheye set MINPACK
    spends 25 s in its dense QR for p23; the Schur form needs well under a second of algebra.
    scipy's sparse ``trf``/``lsmr`` was measured too: 171 s without converging.
    """
    free = np.flatnonzero(spec.free)
    nv, nviews = len(free), len(poses0)
    n_res = 2 * sum(len(m) for m in prob.m)
    n_state = nv + 6 * nviews
    if n_res < n_state:
        raise DegenerateError(f"{n_res // 2} points give {n_res} equations, fewer than the "
                              f"{n_state} unknowns of model {spec.name} with {nviews} view(s)")
    offsets = np.cumsum([0] + [2 * len(m) for m in prob.m])
    v_base = np.array(v0, float)
    max_nfev = max_nfev or 100 * (n_state + 1)

    def unpack(x):
        v = v_base.copy()
        v[free] = x[:nv]
        poses = [(x[nv + 6 * j: nv + 6 * j + 3], x[nv + 6 * j + 3: nv + 6 * j + 6]) for j in range(nviews)]
        return v, poses

    def resid(x):
        v, poses = unpack(x)
        pred = predict(spec, v, poses, prob)
        r = np.concatenate([(p - m).ravel() for p, m in zip(pred, prob.m)])
        if not np.all(np.isfinite(r)):
            raise DegenerateError(f"model {spec.name}: the optimiser met non-finite residuals "
                                  "(a ray left the model's domain)")
        return r

    def blocks(x):
        """Per view: A_j (2N_j, nv) intrinsic columns, B_j (2N_j, 6) pose columns."""
        v, poses = unpack(x)
        out = []
        for _, dp, dpose in predict(spec, v, poses, prob, jacobians=True):
            A = dp[..., free].reshape(-1, nv) if nv else np.zeros((2 * len(dp), 0))
            out.append((A, dpose.reshape(-1, 6)))
        return out

    x0 = np.concatenate([v_base[free]] + [np.concatenate([w, t]) for w, t in poses0])
    if solver == "minpack":
        def jac(x):
            Jm = np.zeros((n_res, n_state))
            for j, (A, B) in enumerate(blocks(x)):
                rows = slice(offsets[j], offsets[j + 1])
                Jm[rows, :nv] = A
                Jm[rows, nv + 6 * j: nv + 6 * j + 6] = B
            return Jm
        sol = least_squares(resid, x0, jac=jac, method="lm", x_scale="jac", ftol=1e-15, xtol=1e-15,
                            gtol=1e-15, max_nfev=max_nfev)
        x, nfev, status, msg = sol.x, int(sol.nfev), int(sol.status), str(sol.message)
        success = status > 0
    elif solver == "schur":
        x, nfev, status, msg, success = _lm_schur(resid, blocks, x0, nv, nviews, offsets, max_nfev)
    else:
        raise ValueError(f"unknown solver {solver!r}")
    v, poses = unpack(x)
    pred = predict(spec, v, poses, prob)
    return StageResult(spec.name, v, poses, _rms(pred, prob), nfev, status, msg, success)


def _lm_schur(resid, blocks, x0, nv, nviews, offsets, max_nfev, ftol=1e-13, xtol=1e-15, gtol=1e-15):
    """Levenberg–Marquardt on the normal equations with a Schur complement over the pose
    blocks. NOT IN PAPER (an implementation of the paper's LM; see ``optimise``).

    Returns (x, nfev, status, message, success); status 1: relative cost change below ftol,
    2: step below xtol, 3: gradient below gtol, 0: evaluation limit.
    """
    from scipy.linalg import cho_factor, cho_solve
    x = x0.copy()
    r = resid(x)
    cost = 0.5 * r @ r
    nfev = 1
    lam, nu = None, 2.0
    Dmax = None
    while True:
        bl = blocks(x)
        U = np.zeros((nv, nv))
        ga = np.zeros(nv)
        V, W, gb = [], [], []
        for j, (A, B) in enumerate(bl):
            rj = r[offsets[j]:offsets[j + 1]]
            U += A.T @ A
            ga += A.T @ rj
            V.append(B.T @ B)
            W.append(A.T @ B)
            gb.append(B.T @ rj)
        g = np.concatenate([ga] + gb)
        dU = np.diag(U).copy()
        dV = [np.diag(Vj).copy() for Vj in V]
        D = np.concatenate([dU] + dV)
        # MINPACK's choice: the scaling is the running maximum of the column norms²
        Dmax = D if Dmax is None else np.maximum(Dmax, D)
        D = np.maximum(Dmax, 1e-12 * max(Dmax.max(), 1e-300))
        if np.max(np.abs(g) / np.sqrt(D)) <= gtol * max(np.sqrt(2 * cost), 1e-300):
            return x, nfev, 3, "gradient below gtol (converged)", True
        if lam is None:
            lam = 1e-3
        while True:
            Da, Db = D[:nv], D[nv:].reshape(nviews, 6)
            S = U + lam * np.diag(Da)
            rhs = -ga.copy()
            Vinv = []
            for j in range(nviews):
                Vj = V[j] + lam * np.diag(Db[j])
                Vi = np.linalg.inv(Vj)
                Vinv.append(Vi)
                S -= W[j] @ Vi @ W[j].T
                rhs += W[j] @ Vi @ gb[j]
            try:
                da = cho_solve(cho_factor(S), rhs) if nv else np.zeros(0)
            except (np.linalg.LinAlgError, ValueError):
                da = np.linalg.lstsq(S, rhs, rcond=None)[0]
            db = [Vinv[j] @ (-gb[j] - W[j].T @ da) for j in range(nviews)]
            step = np.concatenate([da] + db)
            xn = x + step
            try:
                rn = resid(xn)
            except KbrefError:
                rn = None
            nfev += 1
            if rn is not None:
                cost_n = 0.5 * rn @ rn
                pred_red = 0.5 * step @ (lam * D * step - g)
                rho = (cost - cost_n) / pred_red if pred_red > 0 else -1.0
            else:
                rho = -1.0
            if rho > 0:
                small_step = np.linalg.norm(step * np.sqrt(D)) <= xtol * (np.linalg.norm(x * np.sqrt(D)) + xtol)
                small_change = (cost - cost_n) <= ftol * cost
                x, r, cost = xn, rn, cost_n
                lam *= max(1 / 3, 1 - (2 * rho - 1) ** 3)
                nu = 2.0
                if small_change:
                    return x, nfev, 1, "relative cost change below ftol (converged)", True
                if small_step:
                    return x, nfev, 2, "step below xtol (converged)", True
                break
            lam *= nu
            nu *= 2
            if nfev >= max_nfev:
                return x, nfev, 0, "The maximum number of function evaluations is exceeded.", False
            if lam > 1e30:
                return x, nfev, 2, "no further decrease possible (converged at machine precision)", True
        if nfev >= max_nfev:
            return x, nfev, 0, "The maximum number of function evaluations is exceeded.", False


def _optimise_regauged(v0, poses, prob: Problem, theta_max: float, budget: int, chunk: int = 60) -> StageResult:
    """The p23 stage: LM in chunks of ``chunk`` evaluations, the gauge re-chosen
    (``polynomial_gauge``) between chunks, until converged with an unchanged gauge or out of
    ``budget`` evaluations. NOT IN PAPER: a fixed gauge whose term stops being the dominant one
    makes LM crawl (Heikkilä's Cosmicar: 1200 evaluations instead of 60)."""
    v, gauge = polynomial_gauge(v0, theta_max)
    budget = budget or 100 * (20 + 6 * len(poses) + 1)
    used = 0
    while True:
        r = optimise(kb_spec("p23", gauge), v, poses, prob, max_nfev=min(chunk, budget - used))
        used += r.nfev
        v, poses = r.v, r.poses
        v2, g2 = polynomial_gauge(v, theta_max)
        if (r.success and g2 == gauge) or used >= budget:
            r.nfev = used
            return r
        v, gauge = v2, g2


def initial_asymmetric(v, poses, prob: Problem) -> np.ndarray:
    """Initial l, i, m, j for the p23 stage from the p9 solution. NOT IN PAPER.

    The paper starts the asymmetric parameters at zero. Because Eqs. (8)–(9) are products,
    that start can lead LM into a poorer local minimum (it does on the toolbox's synthetic
    fisheye, tests/test_toolbox_calibration.py). kbref instead solves, with the p9
    intrinsics and the poses held fixed, the *linear* least-squares problem in the relaxed
    coefficients C_r, C_t (3×4 each: Δr = Σ_ab C_r[a,b] θ^(2a−1) B_b(φ), the same for Δt),
    using projected points (circle centres), then takes the best rank-1 factorisation
    C ≈ l iᵀ (SVD); ``polynomial_gauge`` then chooses which term of l (and of m) is held
    fixed. Falls back to zeros if the relaxed coefficients vanish.
    """
    from . import asymmetric as asym
    p = P.Params(v)
    rows, rhs = [], []
    for j, (w, t) in enumerate(poses):
        Xc = prob.X[j] @ geometry.rotation_matrix(w).T + t
        theta, phi = forward.directions(Xc)
        ur, uphi = forward.unit_vectors(phi)
        base = forward.project(Xc, p)
        tf = (asym.poly_basis(theta)[:, :, None] * asym.fourier_basis(phi)[:, None, :]).reshape(len(theta), 12)
        scale = np.array([p.mu, p.mv])
        A = np.concatenate([(scale * ur)[:, :, None] * tf[:, None, :],
                            (scale * uphi)[:, :, None] * tf[:, None, :]], -1)       # (N, 2, 24)
        rows.append(A.reshape(-1, 24))
        rhs.append((prob.m[j] - base).ravel())
    A, b = np.concatenate(rows), np.concatenate(rhs)
    norms = np.linalg.norm(A, axis=0)
    norms[norms == 0] = 1
    c, *_ = np.linalg.lstsq(A / norms, b, rcond=None)
    c /= norms
    out = np.array(v, float).copy()
    for C, (pl, pf) in ((c[:12].reshape(3, 4), (P.L, P.I)), (c[12:].reshape(3, 4), (P.M, P.J))):
        U, S, Vt = np.linalg.svd(C)
        lvec, fvec = U[:, 0] * S[0], Vt[0]
        if not np.any(np.abs(lvec) > 0):
            lvec, fvec = np.array([1.0, 0, 0]), np.zeros(4)
        out[pl] = lvec
        out[pf] = fvec
    return out


@dataclass
class Calibration:
    model: str
    params: dict
    theta_max: float | None
    rms_px: float
    n_views: int
    n_points: int
    poses: list
    centroid_correction: bool
    iterations: int
    termination: str
    converged: bool
    wall_s: float
    stages: list
    warnings: list = field(default_factory=list)
    outliers: list = field(default_factory=list)     # rejected points (reject_outliers), else empty

    @classmethod
    def from_json(cls, d: dict) -> "Calibration":
        """Read back a result written by ``to_json`` (``kbref calibrate --out``). NOT IN PAPER."""
        names = ("model", "params", "theta_max", "rms_px", "n_views", "n_points", "poses",
                 "centroid_correction", "iterations", "termination", "converged", "wall_s", "stages")
        missing = [n for n in names if n not in d]
        if missing:
            raise InputError(f"calibration result: missing field(s) {missing}")
        return cls(**{n: d[n] for n in names}, warnings=list(d.get("warnings", [])),
                   outliers=list(d.get("outliers", [])))

    def to_json(self) -> dict:
        return {"model": self.model, "params": self.params, "theta_max": self.theta_max,
                "rms_px": self.rms_px, "n_views": self.n_views, "n_points": self.n_points,
                "poses": self.poses, "centroid_correction": self.centroid_correction,
                "iterations": self.iterations, "termination": self.termination,
                "converged": self.converged, "wall_s": self.wall_s, "stages": self.stages,
                "warnings": self.warnings, "outliers": self.outliers}


def problem_from(obs: Observations, centroid_correction: bool, boundary_samples: int = BOUNDARY_SAMPLES) -> Problem:
    """NOT IN PAPER: the data of Eq. (18) from observations."""
    return Problem([v.object_points for v in obs.views], [v.image_points for v in obs.views],
                   obs.circle_radius if centroid_correction else None,
                   [v.normals for v in obs.views], K=boundary_samples)


def diagnose(obs: Observations, model: str, poses, p0: P.Params, theta_nominal: float) -> list[str]:
    """Degenerate or weak geometry, found before Step 4: raises DegenerateError where the data
    cannot determine the model, returns warnings where they determine it poorly. NOT IN PAPER,
    but it follows the paper's advice (Section 2.2: use a reduced model "to avoid
    over-fitting … if the control points do not cover the whole image area"; Section 5.2: p6
    from a single view).
    """
    from . import initialization
    warnings = []
    planar = [initialization.plane_frame(v.object_points) is not None for v in obs.views]
    if len(obs.views) == 1 and planar[0] and model in ("p9", "p23", "delta8"):
        raise DegenerateError(f"a single view of a planar target cannot determine model {model} "
                              "(the focal length trades against distance and distortion); use p6, as the "
                              "paper does for its one-view fisheye example (Section 5.2), or add views")
    # incidence angles reached by the data (initial poses)
    th = np.concatenate([forward.directions(v.object_points @ geometry.rotation_matrix(w).T + t)[0]
                         for v, (w, t) in zip(obs.views, poses)])
    if th.max() < 0.25 * theta_nominal and model in ("p9", "p23"):
        warnings.append(f"the control points reach only θ = {np.degrees(th.max()):.1f}° of the nominal "
                        f"{np.degrees(theta_nominal):.0f}°: model {model} will extrapolate beyond them; the paper "
                        "advises the reduced model p6 when the points do not cover the image")
    normals = []
    for v, (w, t), pl in zip(obs.views, poses, planar):
        if pl:
            Rp = initialization.plane_frame(v.object_points)[0]
            n = geometry.rotation_matrix(w) @ Rp[:, 2]
            normals.append(abs(n[2]))
    if len(normals) == len(obs.views) and len(normals) > 1 and min(normals) > np.cos(np.radians(5)):
        warnings.append("every view is fronto-parallel (target plane within 5° of the image plane): the focal "
                        "length is then poorly separated from the distance; tilt the target in some views")
    return warnings


def initial_parameters(obs: Observations):
    """Steps 1–3: (p6 Params, θmax, poses). Paper: Section 4.1, Steps 1–3.

    Deviations from the paper: see ``initialization.initial_pose`` (non-planar targets).
    """
    p0, tmax = initialization.initial_internal(obs)
    poses = [initialization.initial_pose(v, p0, tmax) for v in obs.views]
    return p0, tmax, poses


RAYLEIGH_MEDIAN = float(np.sqrt(2 * np.log(2)))   # median of |d| / σ for 2-D Gaussian residuals


def residual_norms(cal: "Calibration", obs: Observations) -> list:
    """Per view, |m − m̂| (px) of every point of ``obs`` under the calibration's camera and poses
    (views matched by id). NOT IN PAPER."""
    spec = delta8_spec() if cal.model == "delta8" else kb_spec(cal.model)
    names = delta8.NAMES if cal.model == "delta8" else P.NAMES
    v = np.array([cal.params[n] for n in names], float)
    by_id = {d["id"]: (np.array(d["rotation_vector"]), np.array(d["translation"])) for d in cal.poses}
    prob = problem_from(obs, cal.centroid_correction)
    pred = predict(spec, v, [by_id[vw.id] for vw in obs.views], prob)
    return [np.linalg.norm(pm - vw.image_points, axis=1) for pm, vw in zip(pred, obs.views)]


def calibrate_robust(obs: Observations, model: str, threshold: float = 5.0, rounds: int = 5, **kw) -> "Calibration":
    """``calibrate`` with outlier rejection: fit, estimate the noise σ̂ = median|d| / √(2 ln 2)
    (the median of a 2-D Gaussian residual's length), drop every point with |d| > threshold·σ̂,
    and fit again from Step 1 without them, until the rejected set stops changing. Every point
    is re-tested against each new fit, so a point rejected early can come back.

    NOT IN PAPER (the paper fits all points, as ``calibrate`` does by default). Off unless asked
    for (``kbref calibrate --reject-outliers K``).
    """
    if not (np.isfinite(threshold) and threshold > 0):
        raise InputError(f"reject_outliers: threshold must be a positive number of σ, got {threshold!r}")
    cal = calibrate(obs, model, **kw)
    rejected: set = set()
    sigma = float("nan")
    for _ in range(rounds):
        d = residual_norms(cal, obs)
        kept_d = np.concatenate([dv[[i for i in range(len(dv)) if (vw.id, i) not in rejected]]
                                 for dv, vw in zip(d, obs.views)])
        sigma = float(np.median(kept_d)) / RAYLEIGH_MEDIAN
        new = {(vw.id, i) for dv, vw in zip(d, obs.views) for i in np.flatnonzero(dv > threshold * sigma)}
        if new == rejected:
            break
        rejected = new
        views = []
        for vw in obs.views:
            keep = np.array([(vw.id, i) not in rejected for i in range(len(vw.image_points))])
            if keep.sum():
                views.append(View(vw.id, vw.object_points[keep], vw.image_points[keep],
                                  None if vw.normals is None else vw.normals[keep]))
        cal = calibrate(Observations(obs.name, obs.image_size, obs.target_type, obs.circle_radius,
                                     obs.nominal, views, obs.held_out), model, **kw)
    d = residual_norms(cal, obs.subset([p["id"] for p in cal.poses]))
    by_view = dict(zip([p["id"] for p in cal.poses], d))
    cal.outliers = [{"view": vid, "index": int(i), "residual_px": float(by_view[vid][i])}
                    for vid, i in sorted(rejected, key=lambda x: (str(x[0]), x[1])) if vid in by_view]
    if rejected:
        cal.warnings.append(f"outlier rejection: {len(rejected)} of {obs.n_points} points rejected "
                            f"(|d| > {threshold:g}·σ̂, σ̂ = {sigma:.4f} px); rms_px is over the rest")
    return cal


def calibrate(obs: Observations, model: str = "p9", centroid_correction: bool | None = None,
              progress=None, max_nfev: int | None = None, paper_zero_start: bool = False,
              p23_starts: tuple[str, ...] = ("relaxed", "zero"), centroid_stages: str = "all",
              boundary_samples: int = BOUNDARY_SAMPLES) -> Calibration:
    """The calibration of Section 4: Steps 1–4, staged p6 → p9 → p23, or δ8.

    ``centroid_correction`` defaults to True for circle targets (Section 4.2) and must be
    False for chessboards. Returns a ``Calibration``; ``converged`` is False (and
    ``termination`` says why) when the optimiser stopped on its evaluation limit.
    ``paper_zero_start=True`` starts the p23 stage's asymmetric terms at zero as the paper
    does (i = j = 0 with the gauge l1 = m1 = 1); the default runs ``initial_asymmetric``'s
    relaxed start first, then the zero start, and keeps the better (``p23_starts`` chooses:
    ``("relaxed",)`` skips the zero start). With circles, ``centroid_stages="last"`` fits every
    stage to the centre projections and then refines the result once with Eq. (19), as the
    authors' toolbox does (a point fit, then the centroid refinement); ``boundary_samples`` is
    K of the Green form (``centroid.green_centroid``).

    Paper: Section 4.1 Steps 1–4 (Eq. 18), Section 4.2 (Eq. 19), Section 5.1 (δ8).
    Deviations from the paper: see the module docstring, ``initialization`` and errata E2.
    """
    t0 = time.perf_counter()
    if model not in MODELS:
        raise InputError(f"unknown model {model!r}, expected one of {list(MODELS)}")
    if centroid_correction is None:
        centroid_correction = obs.target_type == "circles"
    if centroid_correction and obs.circle_radius is None:
        raise InputError("the centroid correction needs target.circle_radius")
    say = progress or (lambda s: None)
    spec_final = delta8_spec() if model == "delta8" else kb_spec(model)
    n_unknown = int(spec_final.free.sum()) + 6 * len(obs.views)
    if 2 * obs.n_points < n_unknown:
        smaller = {"p23": "p9 or p6", "p9": "p6"}.get(model)
        raise DegenerateError(f"{obs.n_points} points give {2 * obs.n_points} equations, fewer than the "
                              f"{n_unknown} unknowns of model {model} with {len(obs.views)} view(s)"
                              + (f"; add points or use the reduced model {smaller}" if smaller else ""))
    p0, tmax, poses = initial_parameters(obs)
    warnings = diagnose(obs, model, poses, p0, np.radians(obs.nominal.theta_max_deg))
    for w in warnings:
        say(f"    warning: {w}")
    if centroid_stages not in ("all", "last"):
        raise InputError(f"centroid_stages must be 'all' or 'last', got {centroid_stages!r}")
    if paper_zero_start:
        p23_starts = ("zero",)
    if not p23_starts or set(p23_starts) - {"relaxed", "zero"}:
        raise InputError(f"p23_starts must name 'relaxed' and/or 'zero', got {p23_starts!r}")
    prob = problem_from(obs, centroid_correction, boundary_samples)
    refine_last = centroid_correction and centroid_stages == "last"
    prob_fit = problem_from(obs, False) if refine_last else prob      # the data the stages fit
    stages = []
    total_nfev = 0
    if model == "delta8":
        f0 = obs.nominal.focal_length_px
        v = np.array([f0, f0, p0.u0, p0.v0, 0, 0, 0, 0], float)
        chain = [(delta8_spec(), v)]
    else:
        chain = [(kb_spec(s), None) for s in STAGES[model]]
        v = p0.vector.copy()
    result = None
    candidates = None          # p23: every start's result (each refined when refine_last)
    for spec, v_init in chain:
        if v_init is not None:
            v = v_init
        if spec.name == "p23":
            # gauge l1 = m1 = 1 and the paper's start (i = j = 0); unless only the paper's start
            # is asked for, also the linear relaxation (initial_asymmetric, NOT IN PAPER), and
            # keep the better converged result of the two
            v = v.copy()
            v[P.INDEX["l1"]] = 1.0
            v[P.INDEX["m1"]] = 1.0
            tried = []
            # the relaxed start first: it usually converges in tens of evaluations, where the
            # zero start (a saddle of the bilinear terms) can crawl for thousands; each later
            # start gets a few times the first one's evaluations
            makers = {"relaxed": ("relaxed start", lambda: initial_asymmetric(v, poses, prob_fit)),
                      "zero": ("zero start", lambda: v)}
            starts = [makers[s] for s in ("relaxed", "zero") if s in p23_starts]
            n_state = int(spec.free.sum()) + 6 * len(poses)
            for label, make in starts:
                first_budget = max_nfev or (40 * (n_state + 1) if len(starts) > 1 else None)
                budget = first_budget if not tried else min(max_nfev or 10 ** 9, max(300, 3 * tried[0].nfev))
                try:
                    r = _optimise_regauged(make(), poses, prob_fit, tmax, budget)
                except DegenerateError:
                    continue
                tried.append(r)
                say(f"    stage p23 ({label}): RMS {r.rms_px:.6f} px after {r.nfev} evaluations ({r.message})")
                stages.append({"model": f"p23 ({label})", "rms_px": r.rms_px, "nfev": r.nfev,
                               "status": r.status, "message": r.message})
                total_nfev += r.nfev
            if not tried:
                raise DegenerateError("model p23: every start met non-finite residuals")
            result = min(tried, key=lambda r: (not r.success, r.rms_px))
            candidates = tried        # refine_last refines each (a start stopped by its budget too)
            v, poses = result.v, result.poses
            if not result.success:
                break
            continue
        result = optimise(spec, v, poses, prob_fit, max_nfev=max_nfev)
        total_nfev += result.nfev
        stages.append({"model": spec.name, "rms_px": result.rms_px, "nfev": result.nfev,
                       "status": result.status, "message": result.message})
        say(f"    stage {spec.name}: RMS {result.rms_px:.6f} px after {result.nfev} evaluations ({result.message})")
        v, poses = result.v, result.poses
        if not result.success:
            break
    if refine_last and result.success:
        # the toolbox's order: every stage on the centre projections, then the Eq. (19) refinement;
        # for p23 each start's point fit is refined (their order can change) and the better kept
        refined = []
        for cand in (candidates if model == "p23" and candidates else [result]):
            vc = cand.v
            if model == "p23":
                vc, gauge = polynomial_gauge(vc, tmax)
                spec = kb_spec("p23", gauge)
            else:
                spec = delta8_spec() if model == "delta8" else kb_spec(model)
            r = optimise(spec, vc, cand.poses, prob, max_nfev=max_nfev)
            total_nfev += r.nfev
            stages.append({"model": f"{model} (centroid refinement)", "rms_px": r.rms_px, "nfev": r.nfev,
                           "status": r.status, "message": r.message})
            say(f"    stage {model} (centroid refinement, Eq. 19): RMS {r.rms_px:.6f} px after {r.nfev} "
                f"evaluations ({r.message})")
            refined.append(r)
        result = min(refined, key=lambda r: (not r.success, r.rms_px))
        v, poses = result.v, result.poses
    names = delta8.NAMES if model == "delta8" else P.NAMES
    params = {n: float(x) for n, x in zip(names, v)}
    # θmax of the result (NOT IN PAPER): the nominal field with a 20 % margin, never beyond where
    # the fitted r(θ) stops increasing; back-projection beyond it is refused
    theta_max = None
    if model != "delta8":
        from . import radial
        try:
            theta_max = float(min(np.radians(obs.nominal.theta_max_deg) * 1.2,
                                  radial.stationary_theta(P.Params(v).k)))
        except KbrefError:
            theta_max = None
    pose_list = [{"id": vw.id, "rotation_vector": w.tolist(), "translation": t.tolist()}
                 for vw, (w, t) in zip(obs.views, poses)]
    return Calibration(model, params, theta_max, result.rms_px, len(obs.views), obs.n_points, pose_list,
                       bool(centroid_correction), total_nfev,
                       "converged: " + result.message if result.success else "NOT CONVERGED: " + result.message,
                       result.success, time.perf_counter() - t0, stages, warnings)


def fit_to_directions(theta, phi, m_target, p_init: P.Params, model: str) -> P.Params:
    """The ``model`` (p6/p9/p23) camera closest, in pixels, to given pixels of given rays.

    theta, phi (N,), m_target (N, 2) → Params. NOT IN PAPER: used to show the part of a p23
    calibration that a radially symmetric model cannot absorb (Figs. 3 and 5: the aspect
    ratio mu/mv trades almost freely with the cos 2φ / sin 2φ terms of Eqs. 8–9, see
    docs/errata.md E7) and to convert models for export. Gauges fixed as in calibration.
    """
    spec = kb_spec(model)
    free = np.flatnonzero(spec.free)
    X = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1)
    v0 = p_init.restricted(model).vector.copy()
    if model == "p23":
        v0[P.INDEX["l1"]] = v0[P.INDEX["l1"]] or 1.0
        v0[P.INDEX["m1"]] = v0[P.INDEX["m1"]] or 1.0

    def unpack(x):
        v = v0.copy()
        v[free] = x
        return v

    def resid(x):
        return (forward.project(X, P.Params(unpack(x))) - m_target).ravel()

    def jac(x):
        _, _, dp = forward.project(X, P.Params(unpack(x)), jacobians=True)
        return dp[..., free].reshape(-1, len(free))
    sol = least_squares(resid, v0[free], jac=jac, method="lm", x_scale="jac", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return P.Params(unpack(sol.x))
