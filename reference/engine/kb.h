/* kb.h — the Kannala–Brandt generic camera model (Kannala & Brandt, "A Generic Camera Model and
 * Calibration Method for Conventional, Wide-Angle, and Fish-Eye Lenses", TPAMI 2006), compiled.
 *
 * kbref's second implementation of reference/forward.py and reference/backward.py, in C99 with
 * nothing beyond <math.h>: checked against the numpy reference and the conformance files by
 * tests/test_engine.py. The paper's symbols throughout.
 *
 * Parameters p[23], in this order (reference/params.py):
 *   k1 k2 k3 k4 k5   r(θ) = k1 θ + k2 θ³ + k3 θ⁵ + k4 θ⁷ + k5 θ⁹                  (Eq. 6)
 *   l1 l2 l3         Δr = (l1 θ + l2 θ³ + l3 θ⁵)(i1 cos φ + i2 sin φ + i3 cos 2φ + i4 sin 2φ)  (Eq. 8)
 *   i1 i2 i3 i4
 *   m1 m2 m3         Δt = (m1 θ + m2 θ³ + m3 θ⁵)(j1 cos φ + j2 sin φ + j3 cos 2φ + j4 sin 2φ)  (Eq. 9)
 *   j1 j2 j3 j4
 *   mu mv u0 v0      u = mu x_d + u0,  v = mv y_d + v0                              (Eq. 11)
 * p6 and p9 are the same vector with the other entries zero.
 *
 * Conventions: θ = atan2(√(X² + Y²), Z) ∈ [0, π], φ = atan2(Y, X) (0 on the axis); u_r = (cos φ,
 * sin φ), u_φ = (−sin φ, cos φ); x_d = (r + Δr) u_r + Δt u_φ (Eq. 10); pixel (0, 0) is the centre
 * of the top-left pixel. Arrays are row-major: X[n][3], m[n][2], dm_dX[n][2][3], dm_dp[n][2][23].
 */
#ifndef KBREF_KB_H
#define KBREF_KB_H

#define KB_N_PARAMS 23

/* Status codes. */
#define KB_OK 0
#define KB_NO_DIRECTION 1     /* a point at the camera centre (0, 0, 0) */
#define KB_OUTSIDE_FIELD 2    /* a pixel whose ideal radius exceeds r(θmax) */
#define KB_NO_CONVERGENCE 3   /* the exact inverse of D did not converge */
#define KB_NO_MEMORY 4        /* malloc failed */

/* m = A(D(F(Φ(X)))) for n points; dm_dX, dm_dp may be NULL. Returns KB_OK or the status of the
 * first failing point, whose index goes to *bad (if bad is not NULL). */
int kb_project(const double *p, const double *X, long n, double *m, double *dm_dX, double *dm_dp, long *bad);

/* θ(r): the root of r(θ) = r in [0, θmax] (bracketed Halley steps, bisection when a step leaves
 * the bracket), for n radii; r is clipped to [0, r(θmax)]. From 1024 radii on, each starts from a
 * table of θ(r) and usually ends after one Newton step (kb.c says when that step is final). */
void kb_theta_of_r(const double *k, double theta_max, const double *r, long n, double *theta);

/* Φ = (θ, φ) of n pixels: A⁻¹, then D⁻¹ by the paper's first-order inverse (Eq. 16, exact = 0)
 * or by Newton to machine precision (exact = 1), then F⁻¹. Single-threaded; reentrant (no state
 * outside the call), so a caller may split a large array over threads, as kbref's binding does. */
int kb_backproject(const double *p, double theta_max, const double *m, long n, int exact,
                   double *theta, double *phi, long *bad);

/* Step 4's predictions m̂_j^i (Eqs. 17–19) for n_views views: view j's observations are
 * first[j] … first[j+1] − 1, its pose poses[6j … 6j+5] = (w, t) with X_c = R(w) X + t (Eq. 17,
 * R by Rodrigues). K ≤ 1: an observation is the target point Xt[q] (3); K ≥ 2: a circle, given by
 * its K boundary samples Xt[q][0 … K−1] (3 each, at α_k = 2πk/K), and m̂ is the area centroid of
 * their projections (Eq. 19 in its Green form, D the K × K spectral derivative matrix).
 * Writes m[q] (2) and, when dm_dp is not NULL, dm_dp[q] (2 × 23) and dm_dpose[q] (2 × 6, columns
 * w1 w2 w3 t1 t2 t3). Returns KB_OK or the status of the first failing observation (*bad). */
int kb_predict(const double *p, long n_views, const long *first, const double *poses, const double *Xt,
               long K, const double *D, double *m, double *dm_dp, double *dm_dpose, long *bad);

/* Step 4's normal equations (solver.lm_schur) at the same predictions: with e_q = m̂_q − m_meas[q]
 * (written to r, n × 2), A_q = ∂m̂_q/∂p restricted to the n_free parameters free_idx, and B_q =
 * ∂m̂_q/∂(w_j, t_j) of its own view j: U = Σ AᵀA (n_free²), ga = Σ Aᵀe, and per view V_j = Σ BᵀB
 * (6 × 6), W_j = Σ AᵀB (n_free × 6), gb_j = Σ Bᵀe (6), all row-major. Returns as kb_predict. */
int kb_normal(const double *p, long n_views, const long *first, const double *poses, const double *Xt, long K,
              const double *D, const double *m_meas, long n_free, const long *free_idx, double *r, double *U,
              double *ga, double *V, double *W, double *gb, long *bad);

#endif
