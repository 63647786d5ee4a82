"""The reduced camera system: the triangular factor of Eq. (18)'s Jacobian with every view's pose
eliminated, for the conditioning and the covariance in time and memory linear in the views.

NOT IN PAPER (the paper solves Eq. (18) by Levenberg–Marquardt and states no uncertainty). Eq. (18)'s
Jacobian J has one column block of intrinsics (the free ones, ``models``' gauges fixed) and one
block of six pose columns (w, t) per view; view j's rows touch only the intrinsics (A_j) and
its own pose (B_j). With D the column norms of J (the columns span sizes from 1e-3 to 1e3: mu
against k5), order the columns poses first, then intrinsics. A QR factorisation of each view's
rows [B_j  A_j] D_j⁻¹ gives

    [ Rb_j  Rba_j ]         Rb_j (6, 6) upper triangular, Rba_j (6, n_a),
    [  0    E_j   ]         E_j (≤ n_a, n_a) rows that touch the intrinsics only,

and a QR factorisation of all E_j stacked (with the prior's row, when the fit has one) gives
Rs (n_a, n_a). The block upper-triangular matrix

        [ Rb_1            Rba_1 ]
    R = [       ⋱         ⋮     ]      has  RᵀR = D⁻¹ JᵀJ D⁻¹  (an orthogonal change of J's rows),
        [          Rb_V   Rba_V ]
        [                 Rs    ]

RsᵀRs is the Schur complement of the poses (the reduced camera system Step 4's solver uses), and
every question asked of JᵀJ — its extreme singular values, its inverse applied to a gradient —
is answered by back-substitution through R in O(V) operations and memory, never by a dense
matrix over every pose. Working with R rather than JᵀJ keeps the precision of J (a condition
number κ, not κ²).
"""
from __future__ import annotations

import numpy as np

#: Singular values of Rs (the column-scaled Schur factor) below this fraction of its largest are a
#: gauge or a numerical null direction: left out of its inverse, as numpy's pinv cuts singular
#: values. √(1e-15): the cut of eigenvalues of JᵀJ at 1e-15 of the largest, on J's scale.
PINV_RCOND = np.sqrt(1e-15)


class ReducedFactor:
    """R of the module docstring for the blocks [(A_j (2N_j, n_a), B_j (2N_j, 6))] of Eq. (18)'s
    Jacobian. ``prior_row`` (n_a,): one more row on the intrinsics (``models.Prior``'s gradient,
    already weighted). ``ridge`` ε ≥ 0: the factor of [J D⁻¹; ε I] instead (singular values
    √(s² + ε²)), so that an exactly rank-deficient J still has a finite, defined weakest
    direction. Column order of every vector in and out: intrinsics, then view by view
    (w1, w2, w3, t1, t2, t3), as ``uncertainty.covariance`` has always listed them."""

    def __init__(self, blocks, prior_row=None, ridge: float = 0.0):
        na, V = blocks[0][0].shape[1], len(blocks)
        self.n_a, self.n_views = na, V
        col2 = sum(np.sum(A ** 2, axis=0) for A, _ in blocks)
        if prior_row is not None:
            col2 = col2 + np.asarray(prior_row, float) ** 2
        self.d_a = np.sqrt(col2)
        self.d_b = np.array([np.linalg.norm(B, axis=0) for _, B in blocks]).reshape(V, 6)
        sa = 1.0 / np.maximum(self.d_a, 1e-300)
        self.Rb, self.Rba = np.zeros((V, 6, 6)), np.zeros((V, 6, na))
        rest = []
        reg = ridge * np.hstack([np.eye(6), np.zeros((6, na))])
        for j, (A, B) in enumerate(blocks):
            M = np.hstack([B / np.maximum(self.d_b[j], 1e-300), A * sa])
            if ridge:
                M = np.vstack([M, reg])
            Rj = np.linalg.qr(M, mode="r")
            k = min(len(Rj), 6)
            self.Rb[j, :k], self.Rba[j, :k] = Rj[:k, :6], Rj[:k, 6:]
            rest.append(Rj[6:, 6:])
        if prior_row is not None:
            rest.append((np.asarray(prior_row, float) * sa)[None, :])
        if ridge:
            rest.append(ridge * np.eye(na))
        E = np.vstack(rest) if rest else np.zeros((0, na))
        Rs = np.linalg.qr(E, mode="r") if len(E) else np.zeros((0, na))
        self.Rs = np.zeros((na, na))
        self.Rs[:len(Rs)] = Rs[:na]
        self.n = na + 6 * V

    # -- the columns' order: intrinsics first (the callers'), poses first inside R ------------
    def _split(self, x):
        """x (..., n) in the callers' order → (x_a (..., n_a), x_b (..., V, 6))."""
        return x[..., :self.n_a], x[..., self.n_a:].reshape(x.shape[:-1] + (self.n_views, 6))

    def _join(self, xa, xb):
        return np.concatenate([xa, xb.reshape(xb.shape[:-2] + (-1,))], -1)

    def matvec(self, x):
        """R x (scaled columns), x (n,) → (n,) in R's row order (poses, then the Schur rows)."""
        xa, xb = self._split(x)
        yb = np.einsum("jkl,jl->jk", self.Rb, xb) + self.Rba @ xa
        return self._join(self.Rs @ xa, yb)

    def rmatvec(self, y):
        """Rᵀ y, the transpose of ``matvec``."""
        ya, yb = self._split(y)
        xb = np.einsum("jlk,jl->jk", self.Rb, yb)
        xa = self.Rs.T @ ya + np.einsum("jla,jl->a", self.Rba, yb)
        return self._join(xa, xb)

    def _inverses(self):
        if not hasattr(self, "_Rb_inv"):
            self._Rb_inv = np.linalg.inv(self.Rb)              # LinAlgError when a view's pose is undetermined
            self._Rs_inv = np.linalg.inv(self.Rs)
        return self._Rb_inv, self._Rs_inv

    def solve(self, y):
        """R⁻¹ y by back-substitution: the Schur rows first, then each view's."""
        Rb_inv, Rs_inv = self._inverses()
        ya, yb = self._split(y)
        xa = Rs_inv @ ya
        xb = np.einsum("jkl,jl->jk", Rb_inv, yb - self.Rba @ xa)
        return self._join(xa, xb)

    def rsolve(self, x):
        """R⁻ᵀ x, the transpose of ``solve``."""
        Rb_inv, Rs_inv = self._inverses()
        xa, xb = self._split(x)
        yb = np.einsum("jlk,jl->jk", Rb_inv, xb)
        ya = Rs_inv.T @ (xa - np.einsum("jla,jl->a", self.Rba, yb))
        return self._join(ya, yb)

    def extreme_singular_values(self):
        """(s_max, s_min, v_min): the largest and smallest singular values of J D⁻¹ (or of
        [J D⁻¹; ε I] with a ridge) and the unit right singular vector of s_min (n,), in the
        callers' column order. By Lanczos (ARPACK's eigsh) on RᵀR and on R⁻¹R⁻ᵀ, each product
        O(V), from a fixed start vector (the same answer on every run)."""
        from scipy.sparse.linalg import LinearOperator, eigsh
        n = self.n
        v0 = np.ones(n) / np.sqrt(n)
        big = LinearOperator((n, n), matvec=lambda x: self.rmatvec(self.matvec(x.ravel())), dtype=float)
        inv = LinearOperator((n, n), matvec=lambda x: self.solve(self.rsolve(x.ravel())), dtype=float)
        kw = dict(k=1, which="LA", v0=v0, tol=1e-13, ncv=min(n - 1, 24), maxiter=100 * n)
        lam_max = float(eigsh(big, return_eigenvectors=False, **kw)[0])
        mu, vec = eigsh(inv, **kw)
        return np.sqrt(lam_max), 1.0 / np.sqrt(float(mu[0])), vec[:, 0]

    def intrinsics_inverse(self):
        """The intrinsics' block of (JᵀJ)⁻¹ (n_a, n_a) on J's own scale: D_a⁻¹ Rs⁺ Rs⁺ᵀ D_a⁻¹, the
        inverse of the Schur complement, singular values of Rs below ``PINV_RCOND`` of its largest
        left out (a pseudo-inverse, positive semi-definite: correlations in [−1, 1] up to rounding)."""
        Z = self._rs_pinv() / np.maximum(self.d_a, 1e-300)[:, None]
        return Z @ Z.T

    def _rs_pinv(self):
        U, s, Wt = np.linalg.svd(self.Rs)
        keep = s > PINV_RCOND * max(float(s.max()) if s.size else 0.0, 1e-300)
        return (Wt[keep].T / s[keep]) @ U[:, keep].T

    def quadratic(self, G):
        """G (JᵀJ)⁻¹ Gᵀ for G (m, k, n) gradients on J's own columns (callers' order) → (m, k, k),
        in O(m·k·V): Y = R⁻ᵀ D⁻¹ Gᵀ by back-substitution, then YᵀY. Rs⁻ᵀ is Rs's pseudo-inverse
        (``intrinsics_inverse``); a view whose pose the data leave undetermined (a singular Rb_j)
        raises LinAlgError."""
        Rb_inv, Rs_pinv_t = np.linalg.inv(self.Rb), self._rs_pinv().T
        scale = np.concatenate([self.d_a, self.d_b.ravel()])
        G = np.asarray(G, float)
        out = np.empty(G.shape[:2] + (G.shape[1],))
        step = max(1, QUADRATIC_CHUNK // max(1, G.shape[1] * self.n))   # bounded memory over many points
        for a in range(0, len(G), step):
            ga, gb = self._split(G[a:a + step] / scale)               # (m, k, n_a), (m, k, V, 6)
            yb = np.einsum("jlc,mkjl->mkjc", Rb_inv, gb)               # Rb_j⁻ᵀ g_j
            ya = np.einsum("ca,mka->mkc", Rs_pinv_t, ga - np.einsum("jla,mkjl->mka", self.Rba, yb))
            out[a:a + step] = np.einsum("mkc,mlc->mkl", ya, ya) + np.einsum("mkjc,mljc->mkl", yb, yb)
        return out


#: ``ReducedFactor.quadratic`` works through its gradients in slices of about this many numbers.
QUADRATIC_CHUNK = 2_000_000
