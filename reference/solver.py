"""The Levenberg–Marquardt minimisation of Eq. (18) over the intrinsics and every view's pose.

Paper: Section 4.1, Step 4 ("minimizing the sum of squared distances between the measured and
modeled control point projections … using the Levenberg–Marquardt algorithm"):

  Σ_j Σ_i d(m_j^i, m̂_j^i)²                                                         (18)

The state vector (``StateLayout``) is the model's free intrinsics followed by one block of six
pose unknowns (w, t) per view; each pose touches only its own view's residuals, so the normal
matrix is block-sparse and the pose blocks are eliminated by the Schur complement.

Two implementations of LM, which the tests run against each other
(tests/test_calibration.py::test_solvers_agree): ``solver="schur"`` (default; kbref's own, NOT
IN PAPER in its details) and ``solver="minpack"`` (scipy ``least_squares(method="lm")``, dense).
On the 34-view fisheye set MINPACK spends 25 s in its dense QR for p23; the Schur form needs
well under a second of algebra. scipy's sparse ``trf``/``lsmr`` was measured too: 171 s
without converging.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from .errors import DegenerateError, KbrefError
from .models import Model
from .prediction import Problem, engine_inputs, rms, stacked_blocks
from .compute import predict

#: Stopping rules of the Schur LM (``lm_schur``): relative cost change, step and gradient.
FTOL, XTOL, GTOL = 1e-13, 1e-15, 1e-15
#: MINPACK's: everything to 1e-15 (it stops on its own criteria before machine precision).
MINPACK_TOL = 1e-15
#: Default evaluation limit per run: 100·(unknowns + 1), MINPACK's default for lmder.
EVALUATIONS_PER_UNKNOWN = 100
#: Marquardt's damping starts at this multiple of diag(JᵀJ) and gives up beyond LAMBDA_MAX.
LAMBDA_START, LAMBDA_MAX = 1e-3, 1e30


@dataclass(frozen=True)
class FitSpec:
    """What one LM run estimates: a registered model, the mask of its free parameters, and an
    optional prior row added to Eq. (18)'s residuals (``models.Prior``; NOT IN PAPER)."""
    model: Model
    free: np.ndarray
    prior: object = None

    @property
    def name(self) -> str:
        return self.model.name


def fit_spec(model: Model, fixed=(), prior=None) -> FitSpec:
    """The model's own parameters less ``fixed`` (its gauges, usually) are free; ``prior`` as in
    ``FitSpec``. NOT IN PAPER."""
    return FitSpec(model, model.free(fixed), prior)


@dataclass(frozen=True)
class StateLayout:
    """x = (the free intrinsics, then per view w (3), t (3)). NOT IN PAPER (the state vector)."""
    free: np.ndarray            # indices of the free entries of the model's parameter vector
    n_views: int
    POSE = 6

    @property
    def n_intrinsics(self) -> int:
        return len(self.free)

    @property
    def size(self) -> int:
        return self.n_intrinsics + self.POSE * self.n_views

    def pose(self, j: int) -> slice:
        a = self.n_intrinsics + self.POSE * j
        return slice(a, a + self.POSE)

    def pack(self, v, poses) -> np.ndarray:
        return np.concatenate([np.asarray(v, float)[self.free]] + [np.concatenate([w, t]) for w, t in poses])

    def intrinsics(self, x, v_base) -> np.ndarray:
        """v = v_base except for the free entries, which x holds first."""
        v = v_base.copy()
        v[self.free] = x[:self.n_intrinsics]
        return v

    def unpack(self, x, v_base):
        """(v, poses) with v = v_base except for the free entries."""
        v = self.intrinsics(x, v_base)
        poses = []
        for j in range(self.n_views):
            s = self.pose(j)
            poses.append((x[s.start:s.start + 3], x[s.start + 3:s.stop]))
        return v, poses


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
    prior: object = None            # the FitSpec's prior (models.Prior), if any
    weighted_ssr: float | None = None   # Σ (w |m − m̂|)² with point weights (Problem.w); None without


def optimise(spec: FitSpec, v0, poses0, prob: Problem, max_nfev: int | None = None,
             solver: str = "schur") -> StageResult:
    """One Levenberg–Marquardt run of Eq. (18) over ``spec.free`` and all poses.

    Paper: Section 4.1, Step 4, Eq. (18) ("using the Levenberg–Marquardt algorithm").

    Deviations from the paper: with point weights (``Problem.w``, observations ``weights``, NOT IN
    PAPER) each point's residual is multiplied by its weight, Σ (w_i |m_i − m̂_i|)²; without them
    none in the cost. See the module docstring for the two solvers.
    Raises DegenerateError when there are fewer equations than unknowns.
    """
    layout = StateLayout(np.flatnonzero(spec.free), len(poses0))
    prior = spec.prior
    nv, nviews = layout.n_intrinsics, layout.n_views
    n_res = 2 * prob.n_points
    if n_res < layout.size:
        raise DegenerateError(f"{n_res // 2} points give {n_res} equations, fewer than the "
                              f"{layout.size} unknowns of model {spec.name} with {nviews} view(s)")
    offsets = prob.row_offsets
    v_base = np.array(v0, float)
    max_nfev = max_nfev or EVALUATIONS_PER_UNKNOWN * (layout.size + 1)

    from . import compute, engine as E
    compiled = compute.compiled(spec.model)
    rw = prob.row_weights                  # point weights on both rows (observations.WEIGHTS), or None
    if compiled:
        inputs = engine_inputs(prob)
        m_all = np.concatenate(prob.m)

    def finite(r):
        if not np.all(np.isfinite(r)):
            raise DegenerateError(f"model {spec.name}: the optimiser met non-finite residuals "
                                  "(a ray left the model's domain)")
        return r

    def data_resid(x):
        if compiled:                      # the poses straight from the state vector: (w, t) per view
            r = (E.predict(layout.intrinsics(x, v_base), x[nv:], *inputs) - m_all).ravel()
        else:
            v, poses = layout.unpack(x, v_base)
            pred = predict(spec.model, v, poses, prob)
            r = np.concatenate([(p - m).ravel() for p, m in zip(pred, prob.m)])
        return finite(r if rw is None else r * rw)

    def resid(x):
        r = data_resid(x)
        if prior is None:
            return r
        return np.append(r, prior.residual(layout.intrinsics(x, v_base)))

    def blocks(x):
        """Every view's rows stacked: A (2N, nv) intrinsic columns, B (2N, 6) its own pose's columns."""
        v, poses = layout.unpack(x, v_base)
        return stacked_blocks(spec.model, v, poses, prob, layout.free, compute.predict)[1:]

    def normal(x, r):
        """The blocks of the normal equations at x (r: the residuals there, the prior's row last)."""
        if compiled and rw is None:       # the engine's normal equations are unweighted
            Xt, first, K, D = inputs
            U, ga, V, W, gb = E.normal(layout.intrinsics(x, v_base), x[nv:], Xt, first, m_all, layout.free, K, D)[1:]
        else:
            U, ga, V, W, gb = normal_equations(*blocks(x), r[:n_res], offsets)
        if prior is None:
            return U, ga, V, W, gb
        g = prior.gradient(layout.intrinsics(x, v_base))[layout.free]     # the prior row's intrinsic columns
        return U + np.outer(g, g), ga + g * r[n_res], V, W, gb

    x0 = layout.pack(v_base, poses0)
    if solver == "minpack":
        def jac(x):
            Jm = np.zeros((n_res + (prior is not None), layout.size))
            A, B = blocks(x)
            Jm[:n_res, :nv] = A
            if prior is not None:
                Jm[n_res, :nv] = prior.gradient(layout.intrinsics(x, v_base))[layout.free]
            for j in range(nviews):
                rows = slice(offsets[j], offsets[j + 1])
                Jm[rows, layout.pose(j)] = B[rows]
            return Jm
        sol = least_squares(resid, x0, jac=jac, method="lm", x_scale="jac", ftol=MINPACK_TOL,
                            xtol=MINPACK_TOL, gtol=MINPACK_TOL, max_nfev=max_nfev)
        x, nfev, status, msg = sol.x, int(sol.nfev), int(sol.status), str(sol.message)
        success = status > 0
    elif solver == "schur":
        x, nfev, status, msg, success = lm_schur(resid, normal, x0, layout, max_nfev)
    else:
        raise ValueError(f"unknown solver {solver!r}")
    v, poses = layout.unpack(x, v_base)
    pred = predict(spec.model, v, poses, prob)
    return StageResult(spec.name, v, poses, rms(pred, prob), nfev, status, msg, success, spec.prior,
                       None if rw is None else prob.weighted_ssr(pred))


def normal_equations(A, B, r, offsets):
    """The blocks of JᵀJ and Jᵀr for Eq. (18)'s block-sparse Jacobian: A (2N, nv) the intrinsic
    columns, B (2N, 6) the columns of each row's own view's pose, r (2N,) the residuals, ``offsets``
    where each view's rows start (and the end) → U = AᵀA, ga = Aᵀr, and per view V_j = B_jᵀB_j,
    W_j = A_jᵀB_j, gb_j = B_jᵀr_j (sums over the view's rows, ``np.add.reduceat``).
    NOT IN PAPER (the normal equations of the paper's LM)."""
    starts = np.asarray(offsets[:-1])
    V = np.add.reduceat(B[:, :, None] * B[:, None, :], starts)          # (views, 6, 6)
    W = np.add.reduceat(A[:, :, None] * B[:, None, :], starts)          # (views, nv, 6)
    gb = np.add.reduceat(B * r[:, None], starts)                        # (views, 6)
    return A.T @ A, A.T @ r, V, W, gb


def lm_schur(resid, normal, x0, layout: StateLayout, max_nfev, ftol=FTOL, xtol=XTOL, gtol=GTOL):
    """Levenberg–Marquardt on the normal equations with a Schur complement over the pose blocks.

    resid(x) → r; normal(x, r) → (U, ga, V, W, gb), the blocks of JᵀJ and Jᵀr
    (``normal_equations``). Returns (x, nfev, status, message, success); status 1: relative cost
    change below ftol, 2: step below xtol, 3: gradient below gtol, 0: evaluation limit.

    NOT IN PAPER (an implementation of the paper's LM): Marquardt's scaling D = diag(JᵀJ) kept
    as its running maximum (MINPACK's choice), Nielsen's update of the damping λ.
    """
    from scipy.linalg import cho_factor, cho_solve
    nv, nviews = layout.n_intrinsics, layout.n_views
    x = x0.copy()
    r = resid(x)
    cost = 0.5 * r @ r
    nfev = 1
    lam, nu = None, 2.0
    Dmax = None
    eye6 = np.eye(layout.POSE)
    while True:
        U, ga, V, W, gb = normal(x, r)
        g = np.concatenate([ga, gb.ravel()])
        D = np.concatenate([np.diag(U), np.diagonal(V, axis1=1, axis2=2).ravel()])
        # MINPACK's choice: the scaling is the running maximum of the column norms²
        Dmax = D if Dmax is None else np.maximum(Dmax, D)
        D = np.maximum(Dmax, 1e-12 * max(Dmax.max(), 1e-300))
        if np.max(np.abs(g) / np.sqrt(D)) <= gtol * max(np.sqrt(2 * cost), 1e-300):
            return x, nfev, 3, "gradient below gtol (converged)", True
        if lam is None:
            lam = LAMBDA_START
        while True:
            Da, Db = D[:nv], D[nv:].reshape(nviews, layout.POSE)
            Vinv = np.linalg.inv(V + lam * Db[:, :, None] * eye6)
            WVi = W @ Vinv                                                  # (views, nv, 6)
            S = U + lam * np.diag(Da) - np.einsum("jab,jcb->ac", WVi, W)
            rhs = -ga + np.einsum("jab,jb->a", WVi, gb)
            try:
                da = cho_solve(cho_factor(S), rhs) if nv else np.zeros(0)
            except (np.linalg.LinAlgError, ValueError):
                da = np.linalg.lstsq(S, rhs, rcond=None)[0]
            db = np.einsum("jab,jb->ja", Vinv, -gb - np.einsum("jab,a->jb", W, da))
            step = np.concatenate([da, db.ravel()])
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
            if lam > LAMBDA_MAX:
                return x, nfev, 2, "no further decrease possible (converged at machine precision)", True
        if nfev >= max_nfev:
            return x, nfev, 0, "The maximum number of function evaluations is exceeded.", False
