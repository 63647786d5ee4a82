/* kb.c — the Kannala–Brandt generic camera model, compiled (kb.h says what and in which order).
 *
 * Each function is the C form of the numpy reference named beside it; the maths is written in
 * the paper's symbols there and checked against this code by tests/test_engine.py.
 */
#include <math.h>
#include <stddef.h>
#include <stdlib.h>

#include "kb.h"

static const double PI = 3.14159265358979323846;

/* max(a, b) without libm's call (fmax is one at -O2): b when a is NaN, as fmax. */
static double dmax(double a, double b) { return a > b ? a : b; }

enum { K1 = 0, L1 = 5, I1 = 8, M1 = 12, J1 = 15, MU = 19, MV = 20, U0 = 21, V0 = 22 };

/* r(θ) by Horner in θ² (Eq. 6; radial.r_of_theta), r/θ and dr/dθ. */
static double r_of_theta(const double *k, double t) {
    double t2 = t * t;
    return t * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * (k[3] + t2 * k[4]))));
}
static double r_over_theta(const double *k, double t) {
    double t2 = t * t;
    return k[0] + t2 * (k[1] + t2 * (k[2] + t2 * (k[3] + t2 * k[4])));
}
static double dr_dtheta(const double *k, double t) {
    double t2 = t * t;
    return k[0] + t2 * (3 * k[1] + t2 * (5 * k[2] + t2 * (7 * k[3] + t2 * 9 * k[4])));
}
static double d2r_dtheta2(const double *k, double t) {
    double t2 = t * t;
    return t * (6 * k[1] + t2 * (20 * k[2] + t2 * (42 * k[3] + t2 * 72 * k[4])));
}

/* The θ-polynomial c1θ + c2θ³ + c3θ⁵ of Eqs. (8)–(9), over θ, and its derivative. */
static double poly(const double *c, double t) { double t2 = t * t; return t * (c[0] + t2 * (c[1] + t2 * c[2])); }
static double poly_over_theta(const double *c, double t) { double t2 = t * t; return c[0] + t2 * (c[1] + t2 * c[2]); }
static double dpoly(const double *c, double t) { double t2 = t * t; return c[0] + t2 * (3 * c[1] + t2 * 5 * c[2]); }

/* a1 cos φ + a2 sin φ + a3 cos 2φ + a4 sin 2φ from c = cos φ, s = sin φ (asymmetric.fourier_cs),
 * and its derivative in φ. */
static double fourier(const double *a, double c, double s) { return a[0] * c + a[1] * s + a[2] * (c * c - s * s) + a[3] * (2 * c * s); }
static double dfourier(const double *a, double c, double s) { return -a[0] * s + a[1] * c - 2 * a[2] * (2 * c * s) + 2 * a[3] * (c * c - s * s); }

static int has_asymmetric(const double *p) {
    for (int i = L1; i < MU; i++)
        if (p[i] != 0) return 1;
    return 0;
}

/* atan2(y, x) for the many-point loops (NOT IN PAPER; speed only: libm's costs about as much as
 * the rest of a p9 back-projection). z = min(|x|, |y|)/max(|x|, |y|) ∈ [0, 1] goes to its nearest
 * node z_i = i/16, atan z = atan z_i + atan u with u = (z − z_i)/(1 + z z_i), |u| ≤ 1/31, and atan u
 * by its series to u¹¹ (the first term left out, u¹³/13, is below 1e-20); atan z_i from libm,
 * π/2 and π in two parts. At most 4.4e-16 rad (1 ulp of π) from libm's over 10⁶ random pairs
 * (measured); tests/test_engine.py holds the results to 1e-14 rad. Zeros, infinities and NaNs go
 * to libm. */
#define TABLE_MIN_POINTS 1024        /* fewer points: a table (this one, θ(r)'s) costs more than it saves */
typedef struct { double atan_node[17]; } atan_table;
static const double PIO2_HI = 1.5707963267948966, PIO2_LO = 6.123233995736766e-17;
static const double PI_HI = 3.141592653589793, PI_LO = 1.2246467991473532e-16;

static void atan_build(atan_table *A) {
    for (int i = 0; i <= 16; i++) A->atan_node[i] = atan(i / 16.0);
}

static double fast_atan2(const atan_table *A, double y, double x) {
    double ax = fabs(x), ay = fabs(y);
    if (!A || !(ax > 0 || ay > 0) || !(ax < INFINITY && ay < INFINITY)) return atan2(y, x);
    /* without branches on the quadrant (they are unpredictable over a field of rays): the two
     * reflections are a = s (π/2 − a) + (1 − s) a, exact for s ∈ {0, 1} */
    double s = ay > ax, q = signbit(x) != 0;
    double z = (ay > ax ? ax : ay) / (ay > ax ? ay : ax);
    int i = (int)(z * 16 + 0.5);
    double zi = i / 16.0, u = (z - zi) / (1 + z * zi), u2 = u * u;
    double a = A->atan_node[i] + (u + u * u2 * (-1.0 / 3 + u2 * (1.0 / 5 + u2 * (-1.0 / 7 + u2 * (1.0 / 9 - u2 * (1.0 / 11))))));
    a = (s * PIO2_HI + (1 - 2 * s) * a) + s * PIO2_LO;
    a = (q * PI_HI + (1 - 2 * q) * a) + q * PI_LO;
    return copysign(a, y);
}

/* Φ of a camera-frame point (forward.directions): θ = atan2(ρ, Z) and (cos φ, sin φ) = (X, Y)/ρ,
 * φ = 0 on the axis; coordinates beyond 1e150 or below 1e-150 are scaled first (θ, φ do not
 * depend on the distance), so that ρ = √(X² + Y²) neither overflows nor underflows. */
static int direction_parts(const double *X, double *c, double *s, double *rho, double *Z) {
    double x = X[0], y = X[1], z = X[2];
    double big = dmax(fabs(x), dmax(fabs(y), fabs(z)));
    if (big > 1e150 || (big < 1e-150 && big > 0)) { x /= big; y /= big; z /= big; }
    *rho = sqrt(x * x + y * y);
    double inv_rho = 1 / *rho;
    if (*rho > 0) { *c = x * inv_rho; *s = y * inv_rho; } else { *c = 1.0; *s = 0.0; }
    *Z = z;
    return *rho == 0 && z == 0 ? KB_NO_DIRECTION : KB_OK;
}

static int directions(const double *X, double *theta, double *c, double *s, double *rho, double *Z,
                      const atan_table *AT) {
    int status = direction_parts(X, c, s, rho, Z);
    if (status == KB_OK) *theta = fast_atan2(AT, *rho, *Z);
    return status;
}

/* The shift S(Φ) = Δr u_r + Δt u_φ (Eq. 14) and its partials ∂S/∂θ, (∂S/∂φ)/θ (forward.shift_partials),
 * for nb ≤ BLOCK directions (θ, cos φ, sin φ) at once, stage by stage (the Fourier factors of
 * all, then the θ-polynomials of all, then S): short loops over independent points, which the
 * processor overlaps and the compiler vectorises. dS_dt NULL: S alone. */
#define BLOCK 64
static void shift_block(const double *p, long nb, const double *t, const double *c, const double *s, double (*S)[2],
                        double (*dS_dt)[2], double (*dS_dp_t)[2]) {
    double fi[BLOCK], fj[BLOCK], dfi[BLOCK], dfj[BLOCK], pl[BLOCK], pm[BLOCK];
    double dpl[BLOCK], dpm[BLOCK], plt[BLOCK], pmt[BLOCK];
    int deriv = dS_dt != NULL;
    for (long q = 0; q < nb; q++) {
        fi[q] = fourier(p + I1, c[q], s[q]);
        fj[q] = fourier(p + J1, c[q], s[q]);
    }
    for (long q = 0; q < nb; q++) {
        pl[q] = poly(p + L1, t[q]);
        pm[q] = poly(p + M1, t[q]);
    }
    for (long q = 0; q < nb; q++) {
        S[q][0] = pl[q] * fi[q] * c[q] - pm[q] * fj[q] * s[q];          /* u_r = (c, s), u_φ = (−s, c) */
        S[q][1] = pl[q] * fi[q] * s[q] + pm[q] * fj[q] * c[q];
    }
    if (!deriv) return;
    for (long q = 0; q < nb; q++) {
        dfi[q] = dfourier(p + I1, c[q], s[q]);
        dfj[q] = dfourier(p + J1, c[q], s[q]);
    }
    for (long q = 0; q < nb; q++) {
        dpl[q] = dpoly(p + L1, t[q]);
        dpm[q] = dpoly(p + M1, t[q]);
        plt[q] = poly_over_theta(p + L1, t[q]);
        pmt[q] = poly_over_theta(p + M1, t[q]);
    }
    for (long q = 0; q < nb; q++) {
        double ur[2] = {c[q], s[q]}, uphi[2] = {-s[q], c[q]};
        for (int a = 0; a < 2; a++) {
            dS_dt[q][a] = dpl[q] * fi[q] * ur[a] + dpm[q] * fj[q] * uphi[a];
            dS_dp_t[q][a] = plt[q] * (dfi[q] * ur[a] + fi[q] * uphi[a]) + pmt[q] * (dfj[q] * uphi[a] - fj[q] * ur[a]);
        }
    }
}

/* shift_block for one direction. */
static void shift(const double *p, double t, double c, double s, double S[2], double dS_dt[2], double dS_dp_t[2]) {
    shift_block(p, 1, &t, &c, &s, (double (*)[2])S, (double (*)[2])dS_dt, (double (*)[2])dS_dp_t);
}

/* kb_project without Jacobians for many points: the same arithmetic in blocks of BLOCK points,
 * one stage after the other (Φ for all, then r(θ) and S for all, then A), so that the processor
 * overlaps the points instead of waiting on each one's chain of divisions. */
static int project_blocks(const double *p, const double *X, long n, double *m, const atan_table *AT, long *bad) {
    const double *k = p + K1;
    int asym = has_asymmetric(p);
    double t[BLOCK], c[BLOCK], s[BLOCK], rho[BLOCK], Z[BLOCK];
    for (long q0 = 0; q0 < n; q0 += BLOCK) {
        long nb = n - q0 < BLOCK ? n - q0 : BLOCK;
        int status = KB_OK;
        for (long i = 0; i < nb; i++) status |= direction_parts(X + 3 * (q0 + i), c + i, s + i, rho + i, Z + i);
        if (status != KB_OK) {
            for (long i = 0; i < nb; i++)
                if (direction_parts(X + 3 * (q0 + i), c + i, s + i, rho + i, Z + i) != KB_OK) {
                    if (bad) *bad = q0 + i;
                    return KB_NO_DIRECTION;
                }
        }
        for (long i = 0; i < nb; i++) t[i] = fast_atan2(AT, rho[i], Z[i]);
        double S[BLOCK][2] = {{0, 0}};
        if (asym) shift_block(p, nb, t, c, s, S, NULL, NULL);
        for (long i = 0; i < nb; i++) {
            double r = r_of_theta(k, t[i]);
            m[2 * (q0 + i)] = p[MU] * (r * c[i] + S[i][0]) + p[U0];
            m[2 * (q0 + i) + 1] = p[MV] * (r * s[i] + S[i][1]) + p[V0];
        }
    }
    return KB_OK;
}

/* forward.project: m = A(D(F(Φ))) (Eqs. 7, 10–12) and the Jacobians by the chain X → Φ → x_d → m. */
int kb_project(const double *p, const double *X, long n, double *m, double *dm_dX, double *dm_dp, long *bad) {
    const double *k = p + K1;
    int asym = has_asymmetric(p);
    atan_table atable, *AT = NULL;
    if (n >= TABLE_MIN_POINTS) {
        atan_build(&atable);
        AT = &atable;
        if (!dm_dX && !dm_dp) return project_blocks(p, X, n, m, AT, bad);
    }
    for (long q = 0; q < n; q++) {
        double t, c, s, rho, Z;
        if (directions(X + 3 * q, &t, &c, &s, &rho, &Z, AT) != KB_OK) {
            if (bad) *bad = q;
            return KB_NO_DIRECTION;
        }
        double r = r_of_theta(k, t);
        double S[2] = {0, 0}, dS_dt[2] = {0, 0}, dS_dp_t[2] = {0, 0};
        int jac = dm_dX || dm_dp;
        if (asym) shift(p, t, c, s, S, jac ? dS_dt : NULL, dS_dp_t);
        double xd[2] = {r * c + S[0], r * s + S[1]};
        m[2 * q] = p[MU] * xd[0] + p[U0];
        m[2 * q + 1] = p[MV] * xd[1] + p[V0];
        if (!jac) continue;
        double ur[2] = {c, s}, uphi[2] = {-s, c}, scale[2] = {p[MU], p[MV]};
        double dr = dr_dtheta(k, t), rt = r_over_theta(k, t);
        double dxd_dt[2], dxd_dp_t[2];
        for (int a = 0; a < 2; a++) {
            dxd_dt[a] = dr * ur[a] + dS_dt[a];
            dxd_dp_t[a] = rt * uphi[a] + dS_dp_t[a];
        }
        if (dm_dX) {
            double n2 = rho * rho + Z * Z;
            double dt_dX[3] = {Z * c / n2, Z * s / n2, -rho / n2};
            double t_over_rho = rho > 0 ? t / rho : (Z > 0 ? 1.0 / Z : NAN);
            double dir_phi[3] = {-s, c, 0.0};
            for (int a = 0; a < 2; a++)
                for (int b = 0; b < 3; b++)
                    dm_dX[6 * q + 3 * a + b] = scale[a] * (dxd_dt[a] * dt_dX[b] + dxd_dp_t[a] * t_over_rho * dir_phi[b]);
        }
        if (dm_dp) {
            double *J = dm_dp + 2 * KB_N_PARAMS * q;
            for (int i = 0; i < 2 * KB_N_PARAMS; i++) J[i] = 0.0;
            double t2 = t * t, tp[5] = {t, t * t2, t * t2 * t2, t * t2 * t2 * t2, t * t2 * t2 * t2 * t2};
            double fb[4] = {c, s, c * c - s * s, 2 * c * s};
            double fi = fourier(p + I1, c, s), fj = fourier(p + J1, c, s);
            double pl = poly(p + L1, t), pm = poly(p + M1, t);
            for (int a = 0; a < 2; a++) {
                double *row = J + KB_N_PARAMS * a;
                for (int i = 0; i < 5; i++) row[K1 + i] = scale[a] * ur[a] * tp[i];
                for (int i = 0; i < 3; i++) {
                    row[L1 + i] = scale[a] * ur[a] * tp[i] * fi;
                    row[M1 + i] = scale[a] * uphi[a] * tp[i] * fj;
                }
                for (int i = 0; i < 4; i++) {
                    row[I1 + i] = scale[a] * ur[a] * fb[i] * pl;
                    row[J1 + i] = scale[a] * uphi[a] * fb[i] * pm;
                }
            }
            J[MU] = xd[0];
            J[KB_N_PARAMS + MV] = xd[1];
            J[U0] = 1.0;
            J[KB_N_PARAMS + V0] = 1.0;
        }
    }
    return KB_OK;
}

/* radial.theta_of_r: the root of r(θ) = r in the bracket [0, θmax], from the start t (r/k1 as the
 * reference starts; a nearby θ when one is known). The reference takes Newton steps; here Halley's
 * (cubic convergence: three or four steps instead of five or six), with the same bracket and the
 * same bisection when a step would leave it, and the same stopping rule. Both end at the root to
 * a few ulps (tests/test_engine.py: 1e-14 rad). */
static double theta_of_r_from(const double *k, double theta_max, double rmax, double r, double t) {
    if (r < 0) r = 0;
    if (r > rmax) r = rmax;
    double lo = 0, hi = theta_max;
    if (!(t >= 0)) t = 0;
    if (t > theta_max) t = theta_max;
    for (int it = 0; it < 100; it++) {
        double f = r_of_theta(k, t) - r, d = dr_dtheta(k, t), d2 = d2r_dtheta2(k, t);
        if (f < 0) lo = t;
        if (f > 0) hi = t;
        double tn = t - 2 * f * d / (2 * d * d - f * d2);
        if (!(tn >= lo && tn <= hi) || !(d > 0)) tn = 0.5 * (lo + hi);
        if (f == 0) tn = t;
        double step = fabs(tn - t);
        t = tn;
        if (step <= 1e-15 * dmax(1.0, t)) break;
    }
    return t;
}

/* θ(r) for many radii with one r(θ) (NOT IN PAPER; speed only). A table holds θ at TABLE_N + 1
 * equally spaced radii on [0, r(θmax)] and dθ/dr = 1/r'(θ) there; cubic Hermite interpolation
 * between them starts each radius within 1.2e-11 to 7.2e-10 rad of its root (the six round-1 lenses of the
 * conformance files, measured), and one Newton step from there leaves an error of at most C δ², δ the
 * step and C ≥ |r''| / 2r' on the table (Newton's error bound, with a factor 2 for the gaps
 * between the nodes). When C δ² is below THETA_ACCEPT the step's result is the root to the
 * last bit the reference's stopping rule gives (tests/test_engine.py: 1e-14 rad); otherwise —
 * and wherever r'(θ) → 0 makes C infinite (θmax at r's turning point) — theta_of_r_from iterates
 * on from there, as without a table. */
#define TABLE_N 128
#define THETA_ACCEPT 1e-17
typedef struct { double inv_h, C, cubic[TABLE_N][4]; } theta_table;   /* per interval: c0 + c1 s + c2 s² + c3 s³ */

static void table_build(const double *k, double theta_max, double rmax, theta_table *T) {
    double h = rmax / TABLE_N, t = 0, d1_min = INFINITY, d2_max = 0, theta[TABLE_N + 1], slope[TABLE_N + 1];
    T->inv_h = 1 / h;
    for (int i = 0; i <= TABLE_N; i++) {
        t = theta_of_r_from(k, theta_max, rmax, i * h, t);
        double d = dr_dtheta(k, t), d2 = d2r_dtheta2(k, t);
        theta[i] = t;
        slope[i] = d > 0 ? h / d : NAN;             /* dθ/dr in units of the node spacing */
        d1_min = fmin(d1_min, d);
        d2_max = fmax(d2_max, fabs(d2));
    }
    for (int i = 0; i < TABLE_N; i++) {              /* the Hermite cubic of each interval, in s ∈ [0, 1] */
        double *c = T->cubic[i], dt = theta[i + 1] - theta[i];
        c[0] = theta[i];
        c[1] = slope[i];
        c[2] = 3 * dt - 2 * slope[i] - slope[i + 1];
        c[3] = -2 * dt + slope[i] + slope[i + 1];
    }
    T->C = d1_min > 0 ? 2 * d2_max / (2 * d1_min) : INFINITY;
}

/* The table's θ at a radius rc in [0, r(θmax)] (NaN where r' → 0 made a slope infinite). */
static double table_eval(const theta_table *T, double rc) {
    double x = rc * T->inv_h;
    int i = (int)x;
    i = i < 0 ? 0 : (i > TABLE_N - 1 ? TABLE_N - 1 : i);
    double s = x - i;
    const double *c = T->cubic[i];
    return c[0] + s * (c[1] + s * (c[2] + s * c[3]));
}

static double table_start(const theta_table *T, const double *k, double r) {
    if (!T) return r / k[0];
    double t = table_eval(T, r < 0 ? 0 : r);
    return isfinite(t) ? t : r / k[0];
}

/* θ(r) for a block of nb ≤ BLOCK radii with a table, stage by stage: the table's start and one Newton
 * step for all, without branches, so that the processor overlaps the points; then the points whose
 * step was not provably final iterate on one by one. */
static void theta_block(const theta_table *T, const double *k, double theta_max, double rmax, const double *r,
                        long nb, double *theta) {
    double rc[BLOCK], t[BLOCK], step[BLOCK], tn[BLOCK];
    long retry[BLOCK], nr = 0;
    for (long i = 0; i < nb; i++) {                                /* the table's start (a gather) */
        rc[i] = r[i] > 0 ? (r[i] < rmax ? r[i] : rmax) : 0;
        t[i] = table_eval(T, rc[i]);
    }
    /* one Newton step (a local copy of k and an unconditional division: the compiler vectorises it) */
    const double kk[5] = {k[0], k[1], k[2], k[3], k[4]};
    for (long i = 0; i < nb; i++) {
        double ti = t[i], f = r_of_theta(kk, ti) - rc[i], d = dr_dtheta(kk, ti);
        double st = f / d;
        step[i] = d > 0 ? st : NAN;
        tn[i] = ti - step[i];
    }
    for (long i = 0; i < nb; i++) theta[i] = tn[i];
    for (long i = 0; i < nb; i++) {                                /* was that step final? */
        retry[nr] = i;
        nr += !(theta[i] >= 0 && theta[i] <= theta_max && T->C * step[i] * step[i] <= THETA_ACCEPT);
    }
    for (long a = 0; a < nr; a++) {
        long i = retry[a];
        theta[i] = theta_of_r_from(k, theta_max, rmax, r[i], table_start(T, k, r[i]));
    }
}

/* θ(r) of one radius: theta_block for one, or theta_of_r_from from r/k1 without a table. */
static double theta_of_r_with(const theta_table *T, const double *k, double theta_max, double rmax, double r) {
    if (!T) return theta_of_r_from(k, theta_max, rmax, r, r / k[0]);
    double t;
    theta_block(T, k, theta_max, rmax, &r, 1, &t);
    return t;
}

void kb_theta_of_r(const double *k, double theta_max, const double *r, long n, double *theta) {
    double rmax = r_of_theta(k, theta_max);
    theta_table table, *T = NULL;
    if (n >= TABLE_MIN_POINTS) {
        table_build(k, theta_max, rmax, &table);
        T = &table;
    }
    if (!T) {
        for (long q = 0; q < n; q++) theta[q] = theta_of_r_with(NULL, k, theta_max, rmax, r[q]);
        return;
    }
    for (long q0 = 0; q0 < n; q0 += BLOCK) theta_block(T, k, theta_max, rmax, r + q0, n - q0 < BLOCK ? n - q0 : BLOCK, theta + q0);
}

/* Newton steps for G(x) = x + S(F⁻¹(x)) − x_d (backward._newton_step) for nb ≤ BLOCK points at
 * once, stage by stage as shift_block: x ← x − A⁻¹ G with A = I + (∂S/∂Φ)(∂F/∂Φ)⁻¹ of Eq. (15), in
 * the quotient form finite on the axis, at each x (radius r, θ = θ(r) given); the size of each
 * step goes to step (if not NULL). */
static void newton_block(const double *p, long nb, double (*x)[2], const double (*xd)[2], const double *r,
                         const double *t, double *step) {
    double c[BLOCK], s[BLOCK], S[BLOCK][2], dS_dt[BLOCK][2], dS_dp_t[BLOCK][2], inv_d1[BLOCK], inv_rt[BLOCK];
    for (long q = 0; q < nb; q++) {
        double inv_r = 1 / r[q];
        c[q] = r[q] > 0 ? x[q][0] * inv_r : 1.0;
        s[q] = r[q] > 0 ? x[q][1] * inv_r : 0.0;
    }
    shift_block(p, nb, t, c, s, S, dS_dt, dS_dp_t);
    for (long q = 0; q < nb; q++) {
        inv_d1[q] = 1 / dr_dtheta(p + K1, t[q]);
        inv_rt[q] = 1 / r_over_theta(p + K1, t[q]);         /* θ/r(θ): finite on the axis, unlike θ/|x| */
    }
    for (long q = 0; q < nb; q++) {
        double G[2] = {x[q][0] + S[q][0] - xd[q][0], x[q][1] + S[q][1] - xd[q][1]};
        double ur[2] = {c[q], s[q]}, uphi[2] = {-s[q], c[q]}, A[2][2];
        for (int a = 0; a < 2; a++)
            for (int b = 0; b < 2; b++)
                A[a][b] = (a == b) + dS_dt[q][a] * inv_d1[q] * ur[b] + dS_dp_t[q][a] * inv_rt[q] * uphi[b];
        double inv_det = 1 / (A[0][0] * A[1][1] - A[0][1] * A[1][0]);
        double st[2] = {(A[1][1] * G[0] - A[0][1] * G[1]) * inv_det, (A[0][0] * G[1] - A[1][0] * G[0]) * inv_det};
        x[q][0] -= st[0];
        x[q][1] -= st[1];
        if (step) step[q] = sqrt(st[0] * st[0] + st[1] * st[1]);
    }
}

/* The step at x, θ = θ(|x|) found first (from the table, or warm from *t). */
static double newton_step(const double *p, double theta_max, double rmax, double x[2], const double xd[2], double *t,
                          const theta_table *T) {
    double r = sqrt(x[0] * x[0] + x[1] * x[1]);
    *t = T ? theta_of_r_with(T, p + K1, theta_max, rmax, r) : theta_of_r_from(p + K1, theta_max, rmax, r, *t);
    double step;
    newton_block(p, 1, (double (*)[2])x, (const double (*)[2])xd, &r, t, &step);
    return step;
}

/* kb_backproject for many pixels and the paper's inverse (Eq. 16, or none for p6/p9): the same
 * arithmetic as the loop below it, in blocks of BLOCK pixels, one stage after the other. */
static int backproject_blocks(const double *p, double theta_max, double rmax, const theta_table *T,
                              const atan_table *AT, const double *m, long n, double *theta, double *phi, long *bad) {
    const double *k = p + K1;
    int asym = has_asymmetric(p);
    double inv_mu = 1 / p[MU], inv_mv = 1 / p[MV], limit = rmax * (1 + 1e-12) + 1e-300;
    double xd[BLOCK][2], x[BLOCK][2], r[BLOCK], t[BLOCK];
    for (long q0 = 0; q0 < n; q0 += BLOCK) {
        long nb = n - q0 < BLOCK ? n - q0 : BLOCK;
        for (long i = 0; i < nb; i++) {                                        /* A⁻¹ */
            x[i][0] = xd[i][0] = (m[2 * (q0 + i)] - p[U0]) * inv_mu;
            x[i][1] = xd[i][1] = (m[2 * (q0 + i) + 1] - p[V0]) * inv_mv;
            r[i] = sqrt(xd[i][0] * xd[i][0] + xd[i][1] * xd[i][1]);
        }
        if (asym) {                                                            /* D⁻¹ by Eq. (16) */
            theta_block(T, k, theta_max, rmax, r, nb, t);
            newton_block(p, nb, x, (const double (*)[2])xd, r, t, NULL);
            for (long i = 0; i < nb; i++) r[i] = sqrt(x[i][0] * x[i][0] + x[i][1] * x[i][1]);
        }
        for (long i = 0; i < nb; i++)
            if (!(r[i] <= limit)) {
                if (bad) *bad = q0 + i;
                return KB_OUTSIDE_FIELD;
            }
        theta_block(T, k, theta_max, rmax, r, nb, theta + q0);               /* F⁻¹ */
        for (long i = 0; i < nb; i++) phi[q0 + i] = fast_atan2(AT, x[i][1], x[i][0]);
    }
    return KB_OK;
}

/* backward.backproject: F⁻¹ ∘ D⁻¹ ∘ A⁻¹ (Eq. 13), D⁻¹ by Eq. (16) or to machine precision. */
int kb_backproject(const double *p, double theta_max, const double *m, long n, int exact,
                   double *theta, double *phi, long *bad) {
    const double *k = p + K1;
    double rmax = r_of_theta(k, theta_max);
    int asym = has_asymmetric(p);
    theta_table table, *T = NULL;
    atan_table atable, *AT = NULL;
    if (n >= TABLE_MIN_POINTS) {
        table_build(k, theta_max, rmax, &table);
        atan_build(&atable);
        T = &table;
        AT = &atable;
    }
    if (T && !(asym && exact)) return backproject_blocks(p, theta_max, rmax, T, AT, m, n, theta, phi, bad);
    double inv_mu = 1 / p[MU], inv_mv = 1 / p[MV];
    for (long q = 0; q < n; q++) {
        double xd[2] = {(m[2 * q] - p[U0]) * inv_mu, (m[2 * q + 1] - p[V0]) * inv_mv};
        double x[2] = {xd[0], xd[1]};
        double t = sqrt(xd[0] * xd[0] + xd[1] * xd[1]) / k[0];      /* θ's start, warm from step to step */
        if (asym) {
            if (!exact) {
                newton_step(p, theta_max, rmax, x, xd, &t, T);
            } else {
                double scale = dmax(sqrt(xd[0] * xd[0] + xd[1] * xd[1]), 1e-300);
                int done = 0;
                /* the first step from the table's start, the later ones warm from the step before */
                for (int it = 0; it < 50; it++) {
                    if (newton_step(p, theta_max, rmax, x, xd, &t, it == 0 ? T : NULL) <= 1e-15 * dmax(scale, 1.0)) {
                        newton_step(p, theta_max, rmax, x, xd, &t, NULL);    /* one more removes the last rounding */
                        done = 1;
                        break;
                    }
                }
                if (!done) {
                    if (bad) *bad = q;
                    return KB_NO_CONVERGENCE;
                }
            }
        }
        double r = sqrt(x[0] * x[0] + x[1] * x[1]);
        if (!isfinite(r) || r > rmax * (1 + 1e-12) + 1e-300) {
            if (bad) *bad = q;
            return KB_OUTSIDE_FIELD;
        }
        theta[q] = asym && exact ? theta_of_r_from(k, theta_max, rmax, r, t) : theta_of_r_with(T, k, theta_max, rmax, r);
        phi[q] = fast_atan2(AT, x[1], x[0]);
    }
    return KB_OK;
}

/* ---------------------------------------------------------------------------------------------
 * Step 4's predictions m̂_j^i and their Jacobian blocks (prediction.predict): Eq. (17), then
 * Eqs. (7), (10)–(12), and for circles the centroid of Eq. (19) in its Green form.
 * ------------------------------------------------------------------------------------------- */

/* R = exp([w]×) by Rodrigues (geometry.rotation_matrix) and M(w) with ∂(R X)/∂w = −R [X]× M(w)
 * (prediction.drotation_factor): M = (w wᵀ + (Rᵀ − I)[w]×)/|w|², the identity at w = 0. */
static void rotation(const double w[3], double R[3][3], double M[3][3]) {
    double a2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2], a = sqrt(a2);
    double K[3][3] = {{0, -w[2], w[1]}, {w[2], 0, -w[0]}, {-w[1], w[0], 0}}, KK[3][3];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            KK[i][j] = K[i][0] * K[0][j] + K[i][1] * K[1][j] + K[i][2] * K[2][j];
    double c1 = a < 1e-12 ? 1.0 : sin(a) / a, c2 = a < 1e-12 ? 0.5 : (1 - cos(a)) / a2;
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            R[i][j] = (i == j) + c1 * K[i][j] + c2 * KK[i][j];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            if (a2 < 1e-20) { M[i][j] = (i == j); continue; }
            double s = 0;
            for (int l = 0; l < 3; l++) s += (R[l][i] - (i == l)) * K[l][j];
            M[i][j] = (w[i] * w[j] + s) / a2;
        }
}

/* One point of one view: X_c = R X + t (Eq. 17), m = P_c(X_c), ∂m/∂p (2 × 23) and ∂m/∂(w, t)
 * (2 × 6) by ∂X_c/∂w = −[R X]× (R M) and ∂X_c/∂t = I. */
static int predict_point(const double *p, double R[3][3], double RM[3][3], const double t[3], const double *X,
                         double m[2], double *dm_dp, double dm_dpose[12]) {
    double Xr[3], Xc[3], dX[6];
    for (int a = 0; a < 3; a++) {
        Xr[a] = R[a][0] * X[0] + R[a][1] * X[1] + R[a][2] * X[2];
        Xc[a] = Xr[a] + t[a];
    }
    int st = kb_project(p, Xc, 1, m, dm_dpose ? dX : NULL, dm_dp, NULL);
    if (st != KB_OK || !dm_dpose) return st;
    for (int c = 0; c < 3; c++) {
        /* column c of ∂X_c/∂w: −(R X) × (R M)_c */
        double g[3] = {RM[0][c], RM[1][c], RM[2][c]};
        double col[3] = {-(Xr[1] * g[2] - Xr[2] * g[1]), -(Xr[2] * g[0] - Xr[0] * g[2]), -(Xr[0] * g[1] - Xr[1] * g[0])};
        for (int a = 0; a < 2; a++)
            dm_dpose[6 * a + c] = dX[3 * a] * col[0] + dX[3 * a + 1] * col[1] + dX[3 * a + 2] * col[2];
    }
    for (int a = 0; a < 2; a++)
        for (int b = 0; b < 3; b++) dm_dpose[6 * a + 3 + b] = dX[3 * a + b];
    return KB_OK;
}

/* The area centroid of one projected circle from its K boundary samples mb (K × 2), by Green's
 * theorem with the spectral derivative D (K × K) — centroid.green_centroid, the form of Eq. (19)
 * that Step 4 uses: A = Δα Σ u (D v), ū = Δα Σ u² (D v) / 2A, v̄ = −Δα Σ v² (D u) / 2A, Δα = 2π/K.
 * With dbp (K × 2 × 23) and dbx (K × 2 × 6), the samples' Jacobians, also the centroid's
 * (chain rule through ∂(ū, v̄)/∂(u_k, v_k)). */
static void green_centroid(long K, const double *D, double *mb, const double *dbp, const double *dbx,
                          double *work, double c[2], double *dc_dp, double *dc_dpose) {
    double da = 2 * PI / K, A = 0, Nu = 0, Nv = 0, m0[2] = {0, 0};
    double *Du = work, *Dv = Du + K, *Du2 = Du + 2 * K, *Dv2 = Du + 3 * K;
    /* about the samples' mean m0, as the reference (the cancellation it removes is written there) */
    for (long k = 0; k < K; k++) { m0[0] += mb[2 * k]; m0[1] += mb[2 * k + 1]; }
    m0[0] /= K; m0[1] /= K;
    for (long k = 0; k < K; k++) { mb[2 * k] -= m0[0]; mb[2 * k + 1] -= m0[1]; }
    for (long k = 0; k < K; k++) {
        double su = 0, sv = 0, su2 = 0, sv2 = 0;
        for (long l = 0; l < K; l++) {
            double d = D[K * k + l], u = mb[2 * l], v = mb[2 * l + 1];
            su += d * u; sv += d * v; su2 += d * u * u; sv2 += d * v * v;
        }
        Du[k] = su; Dv[k] = sv; Du2[k] = su2; Dv2[k] = sv2;
    }
    for (long k = 0; k < K; k++) {
        double u = mb[2 * k], v = mb[2 * k + 1];
        A += da * u * Dv[k];
        Nu += da * u * u * Dv[k];
        Nv -= da * v * v * Du[k];
    }
    c[0] = Nu / (2 * A);
    c[1] = Nv / (2 * A);
    if (dc_dp) {
        for (int i = 0; i < 2 * KB_N_PARAMS; i++) dc_dp[i] = 0;
        for (int i = 0; i < 12; i++) dc_dpose[i] = 0;
        for (long k = 0; k < K; k++) {
            double u = mb[2 * k], v = mb[2 * k + 1];
            double dA[2] = {da * Dv[k], -da * Du[k]};
            double dN[2][2] = {{2 * da * u * Dv[k], -da * Du2[k]}, {da * Dv2[k], -2 * da * v * Du[k]}};
            for (int a = 0; a < 2; a++)
                for (int b = 0; b < 2; b++) {
                    double g = (dN[a][b] - 2 * c[a] * dA[b]) / (2 * A);        /* ∂c_a/∂(u, v)_b of sample k */
                    const double *sp = dbp + 2 * KB_N_PARAMS * k + KB_N_PARAMS * b, *sx = dbx + 12 * k + 6 * b;
                    for (int i = 0; i < KB_N_PARAMS; i++) dc_dp[KB_N_PARAMS * a + i] += g * sp[i];
                    for (int i = 0; i < 6; i++) dc_dpose[6 * a + i] += g * sx[i];
                }
        }
    }
    c[0] += m0[0];
    c[1] += m0[1];
}

/* Scratch for one circle's K boundary samples: their pixels (2K) and green_centroid's work (4K),
 * their Jacobians (2K × 23, 2K × 6). */
typedef struct { long K; double *mb, *dbp, *dbx; } scratch;

static int scratch_alloc(scratch *S, long K, int jac) {
    S->K = K;
    S->mb = S->dbp = S->dbx = NULL;
    if (K <= 1) return KB_OK;
    S->mb = malloc(sizeof(double) * 6 * K);
    if (jac) {
        S->dbp = malloc(sizeof(double) * 2 * KB_N_PARAMS * K);
        S->dbx = malloc(sizeof(double) * 12 * K);
    }
    return S->mb && (!jac || (S->dbp && S->dbx)) ? KB_OK : KB_NO_MEMORY;
}

static void scratch_free(scratch *S) { free(S->mb); free(S->dbp); free(S->dbx); }

/* R(w) and R M(w) of one view's pose. */
static void view_rotation(const double *w, double R[3][3], double RM[3][3]) {
    double M[3][3];
    rotation(w, R, M);
    for (int a = 0; a < 3; a++)
        for (int c = 0; c < 3; c++) RM[a][c] = R[a][0] * M[0][c] + R[a][1] * M[1][c] + R[a][2] * M[2][c];
}

/* m̂ of observation q (a point, or the centroid of circle q's K samples) [and its Jacobians]. */
static int predict_one(const double *p, double R[3][3], double RM[3][3], const double *t, const double *Xt, long q,
                       const double *D, scratch *S, double m[2], double *Jp, double *Jx) {
    long K = S->K;
    if (K <= 1) return predict_point(p, R, RM, t, Xt + 3 * q, m, Jp, Jx);
    int jac = Jp != NULL;
    for (long k = 0; k < K; k++) {
        int st = predict_point(p, R, RM, t, Xt + 3 * (q * K + k), S->mb + 2 * k,
                               jac ? S->dbp + 2 * KB_N_PARAMS * k : NULL, jac ? S->dbx + 12 * k : NULL);
        if (st != KB_OK) return st;
    }
    green_centroid(K, D, S->mb, S->dbp, S->dbx, S->mb + 2 * K, m, Jp, Jx);
    return KB_OK;
}

int kb_predict(const double *p, long n_views, const long *first, const double *poses, const double *Xt,
               long K, const double *D, double *m, double *dm_dp, double *dm_dpose, long *bad) {
    int jac = dm_dp != NULL;
    scratch S;
    int status = scratch_alloc(&S, K, jac);
    for (long j = 0; j < n_views && status == KB_OK; j++) {
        double R[3][3], RM[3][3];
        view_rotation(poses + 6 * j, R, RM);
        for (long q = first[j]; q < first[j + 1]; q++) {
            status = predict_one(p, R, RM, poses + 6 * j + 3, Xt, q, D, &S, m + 2 * q,
                                 jac ? dm_dp + 2 * KB_N_PARAMS * q : NULL, jac ? dm_dpose + 12 * q : NULL);
            if (status != KB_OK) {
                if (bad) *bad = q;
                break;
            }
        }
    }
    scratch_free(&S);
    return status;
}

/* u[g] += c0 a0[g] + c1 a1[g], g < n: one row of a symmetric rank-2 update (its own function, so
 * that the compiler sees the arrays apart and uses vector instructions). */
static void rank2_update(double *restrict u, const double *restrict a0, const double *restrict a1, double c0,
                         double c1, long n) {
    for (long g = 0; g < n; g++) u[g] += c0 * a0[g] + c1 * a1[g];
}

int kb_normal(const double *p, long n_views, const long *first, const double *poses, const double *Xt, long K,
              const double *D, const double *m_meas, long n_free, const long *free_idx, double *r, double *U,
              double *ga, double *V, double *W, double *gb, long *bad) {
    long nf = n_free;
    for (long i = 0; i < nf * nf; i++) U[i] = 0;
    for (long i = 0; i < nf; i++) ga[i] = 0;
    for (long i = 0; i < 36 * n_views; i++) V[i] = 0;
    for (long i = 0; i < 6 * nf * n_views; i++) W[i] = 0;
    for (long i = 0; i < 6 * n_views; i++) gb[i] = 0;
    scratch S;
    int status = scratch_alloc(&S, K, 1);
    double *a = malloc(sizeof(double) * 2 * (nf > 0 ? nf : 1));
    if (!a) status = KB_NO_MEMORY;
    for (long j = 0; j < n_views && status == KB_OK; j++) {
        double R[3][3], RM[3][3], *Vj = V + 36 * j, *Wj = W + 6 * nf * j, *gbj = gb + 6 * j;
        view_rotation(poses + 6 * j, R, RM);
        for (long q = first[j]; q < first[j + 1]; q++) {
            double Jp[2 * KB_N_PARAMS], Jx[12], *e = r + 2 * q;
            status = predict_one(p, R, RM, poses + 6 * j + 3, Xt, q, D, &S, e, Jp, Jx);
            if (status != KB_OK) {
                if (bad) *bad = q;
                break;
            }
            e[0] -= m_meas[2 * q];
            e[1] -= m_meas[2 * q + 1];
            /* both rows of the observation at once: U += a0 a0ᵀ + a1 a1ᵀ over the upper triangle, … */
            double *a0 = a, *a1 = a + nf;
            const double *x0 = Jx, *x1 = Jx + 6;
            for (long f = 0; f < nf; f++) {
                a0[f] = Jp[free_idx[f]];
                a1[f] = Jp[KB_N_PARAMS + free_idx[f]];
            }
            for (long f = 0; f < nf; f++)
                rank2_update(U + nf * f + f, a0 + f, a1 + f, a0[f], a1[f], nf - f);
            for (long f = 0; f < nf; f++) {
                double *Wf = Wj + 6 * f, u0 = a0[f], u1 = a1[f];
                for (int b = 0; b < 6; b++) Wf[b] += u0 * x0[b] + u1 * x1[b];
                ga[f] += u0 * e[0] + u1 * e[1];
            }
            for (int b = 0; b < 6; b++) {
                for (int c = b; c < 6; c++) Vj[6 * b + c] += x0[b] * x0[c] + x1[b] * x1[c];
                gbj[b] += x0[b] * e[0] + x1[b] * e[1];
            }
        }
        for (int b = 0; b < 6; b++)
            for (int c = 0; c < b; c++) Vj[6 * b + c] = Vj[6 * c + b];
    }
    for (long f = 0; f < nf; f++)
        for (long g = 0; g < f; g++) U[nf * f + g] = U[nf * g + f];
    free(a);
    scratch_free(&S);
    return status;
}
