"""The modelled control points m̂_j^i of Step 4: Eqs. (17)–(19), with their Jacobians.

Paper: Section 4.1 (Eq. 17, the pose; Eq. 18, the cost these predictions enter) and Section
4.2 (Eq. 19: for circular control points m̂ is the centroid of the projected circle).

  X_c = R_j X^i + t_j                                                     (17)
  m̂_j^i = P_c(X_c)          (points: Eqs. 7 or 10, then 11)
  m̂_j^i = centroid of P_c(circle i)                                      (19)

``Problem`` holds the data of Eq. (18) — per view the target points and the measured pixels,
and for circles the boundary samples of every circle (the Green form of Eq. 19,
``centroid.green_centroid``). ``predict`` evaluates every view at once.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import centroid as C
from . import geometry
from .errors import InputError
from .observations import Observations

#: K of the Green form of Eq. (19) in Step 4; tests/test_centroid.py measures its quadrature error.
BOUNDARY_SAMPLES = 64


@dataclass
class Problem:
    """Data of Eq. (18): per view, target points and measured pixels. NOT IN PAPER (interface)."""
    X: list                      # per view (N_j, 3)
    m: list                      # per view (N_j, 2)
    radius: float | None         # circle radius (centroid correction) or None (points)
    normals: list | None = None  # per view (N_j, 3) circle-plane normals, or None (planar views)
    K: int = BOUNDARY_SAMPLES
    w: list | None = None        # per view (N_j,) point weights (observations.WEIGHTS), or None: all 1
    _Xb: list = field(default_factory=list, repr=False)
    _Xall: np.ndarray = field(default=None, repr=False)      # all target points (or boundary samples)
    _view: np.ndarray = field(default=None, repr=False)      # their view index
    _split: np.ndarray = field(default=None, repr=False)     # where each view's circles/points end

    def __post_init__(self):
        from .initialization import plane_frame
        counts = [len(X) for X in self.X]
        self._split = np.cumsum(counts)[:-1]
        if self.radius is None:
            self._Xall = np.concatenate(self.X)
            self._view = np.repeat(np.arange(len(self.X)), counts)
            return
        for j, X in enumerate(self.X):
            n = self.normals[j] if self.normals else None
            if n is None:
                frame = plane_frame(X)
                if frame is None:
                    raise InputError(f"view {j}: circles on a non-planar target need object_normals "
                                     "(the plane of each circle) for the centroid correction")
                n = np.tile(frame[0][:, 2], (len(X), 1))
            self._Xb.append(C.boundary_points_3d(X, n, self.radius, self.K))
        self._Xall = np.concatenate([b.reshape(-1, 3) for b in self._Xb])
        self._view = np.repeat(np.arange(len(self.X)), [c * self.K for c in counts])

    @property
    def n_points(self) -> int:
        return sum(len(m) for m in self.m)

    @property
    def row_weights(self) -> np.ndarray | None:
        """(2N,) each residual row's weight (a point's weight on both its rows), or None without weights."""
        if self.w is None:
            return None
        return np.repeat(np.concatenate(self.w), 2)

    def weighted_ssr(self, pred) -> float:
        """Σ (w |m − m̂|)² over every point: the data part of Step 4's cost. NOT IN PAPER (weights)."""
        d2 = np.concatenate([np.sum((p - m) ** 2, axis=1) for p, m in zip(pred, self.m)])
        return float(np.sum(d2 if self.w is None else d2 * np.concatenate(self.w) ** 2))

    @property
    def row_offsets(self) -> np.ndarray:
        """Where each view's rows of the flattened residuals start, and their end (2 rows a point)."""
        return np.cumsum([0] + [2 * len(m) for m in self.m])


def problem_from(obs: Observations, centroid_correction: bool,
                 boundary_samples: int = BOUNDARY_SAMPLES) -> Problem:
    """The data of Eq. (18) from observations. NOT IN PAPER (interface)."""
    weighted = any(v.weights is not None for v in obs.views)
    w = [np.ones(len(v.image_points)) if v.weights is None else v.weights for v in obs.views] if weighted else None
    if w is not None:               # only ratios matter: the largest weight becomes 1 (no overflow of (w r)²)
        top = max(float(x.max()) for x in w)
        w = [x / top for x in w]
    return Problem([v.object_points for v in obs.views], [v.image_points for v in obs.views],
                   obs.circle_radius if centroid_correction else None,
                   [v.normals for v in obs.views], K=boundary_samples, w=w)


def predict(model, v, poses, prob: Problem, jacobians: bool = False):
    """m̂_j^i for every view: projected points or projected-circle centroids.

    model : a ``models.Model`` (its ``project``), v its parameter vector, poses [(w, t)] per view
    → per view m̂ (N_j, 2); with ``jacobians``, per view (m̂, dm/dv (N_j, 2, len(v)),
    dm/dpose (N_j, 2, 6)), the pose columns in the order (w, t).

    Paper: Eqs. (17), (18), (19). Deviations from the paper: the centroid uses the boundary
    (Green) form of Eq. (19) with K samples (``centroid.green_centroid``) — NOT IN PAPER.
    This is the numpy reference; ``compute.predict`` runs it or, for the Kannala–Brandt models,
    the compiled engine (``engine.predict``).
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
        m = model.project(Xc, v)
        if prob.radius is not None:
            m = C.green_centroid(m.reshape(N, prob.K, 2), D)
        return np.split(m, prob._split)
    m, dX, dp = model.project(Xc, v, jacobians=True)
    # ∂(R X)/∂w per view (geometry.drotated_dw), evaluated for all points at once:
    # R [X]× M = [R X]× (R M), per point the cross product of R X with the columns of R M
    RM = np.einsum("vij,vjk->vik", Rs, np.array([drotation_factor(w) for w, _ in poses]))[idx]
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


def engine_inputs(prob: Problem):
    """(Xt, first, K, D): the Problem as the compiled engine takes it (``engine.predict``, ``engine.normal``):
    every target point or boundary sample, where each view's observations start, K (1 for points)
    and the spectral derivative matrix (circles). NOT IN PAPER (interface)."""
    circles = prob.radius is not None
    first = np.concatenate([[0], prob._split, [prob.n_points]]).astype(int)
    return (prob._Xall, first, prob.K if circles else 1,
            C.spectral_derivative_matrix(prob.K) if circles else None)


def drotation_factor(w):
    """M(w) with ∂(R(w) X)/∂w = −R [X]× M(w) (``geometry.drotated_dw``): w (3,) → (3, 3).

    NOT IN PAPER (the rotation parameterisation is kbref's).
    """
    w = np.asarray(w, float)
    a2 = float(w @ w)
    if a2 < 1e-20:
        return np.eye(3)
    R = geometry.rotation_matrix(w)
    return (np.outer(w, w) + (R.T - np.eye(3)) @ geometry.skew(w)) / a2


def jacobian_blocks(model, v, poses, prob: Problem, free, predict_fn=None):
    """Per view (m̂_j, A_j, B_j): the predictions (N_j, 2), the Jacobian's columns of the free
    parameters ``free`` (indices) as A_j (2N_j, len(free)), and of the view's pose (w, t) as
    B_j (2N_j, 6), rows in the order of the flattened residuals. The block structure of Eq. (18)
    that the solver, the diagnosis and the uncertainty share; ``predict_fn`` computes m̂ (default
    ``predict``, this module's reference; the callers pass ``compute.predict``). With point weights
    (``Problem.w``) the rows of A_j and B_j are multiplied by them, as the residuals are: the blocks
    are those of the weighted problem Step 4 solves. NOT IN PAPER (interface)."""
    out = []
    for j, (m, dp, dpose) in enumerate((predict_fn or predict)(model, v, poses, prob, jacobians=True)):
        A = dp[..., free].reshape(-1, len(free)) if len(free) else np.zeros((2 * len(dp), 0))
        B = dpose.reshape(-1, 6)
        if prob.w is not None:
            rw = np.repeat(prob.w[j], 2)[:, None]
            A, B = A * rw, B * rw
        out.append((m, A, B))
    return out


def stacked_blocks(model, v, poses, prob: Problem, free, predict_fn=None):
    """``jacobian_blocks`` with every view's rows stacked: (r (2N,) = m − m̂ flattened (times the
    row weights, if any), A (2N, len(free)), B (2N, 6), each row's own view's pose columns).
    NOT IN PAPER (interface)."""
    bl = jacobian_blocks(model, v, poses, prob, free, predict_fn)
    r = np.concatenate([(meas - pred).ravel() for (pred, _, _), meas in zip(bl, prob.m)])
    if prob.w is not None:
        r = r * prob.row_weights
    return r, np.concatenate([a for _, a, _ in bl]), np.concatenate([b for _, _, b in bl])


def view_rms(pred, prob: Problem) -> list[float]:
    """√(mean over each view's points of |m − m̂|²): one RMS per view. NOT IN PAPER."""
    return [float(np.sqrt(np.mean(np.sum((p - m) ** 2, axis=1)))) for p, m in zip(pred, prob.m)]


def rms(pred, prob: Problem) -> float:
    """√(mean over points of |m − m̂|²), the figure every table reports. NOT IN PAPER."""
    d2 = np.concatenate([np.sum((p - m) ** 2, axis=1) for p, m in zip(pred, prob.m)])
    return float(np.sqrt(np.mean(d2)))
