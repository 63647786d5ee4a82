"""Property tests (hypothesis) over random valid models and directions: round trips, Jacobians
against central differences, and the Taylor backward model against the exact one.

derandomize=True: the same examples on every run (main stays green); raise max_examples or
drop derandomize locally to explore further."""
import numpy as np
from hypothesis import HealthCheck, given, settings, strategies as st

from kbref import compute
from kbref import backward, forward, params as P, radial

FINITE = dict(allow_nan=False, allow_infinity=False)


@st.composite
def models(draw):
    """A random p6/p9/p23 camera whose r(θ) is monotonic up to a θmax of 30°–100°."""
    model = draw(st.sampled_from(["p6", "p9", "p23"]))
    tmax = np.radians(draw(st.floats(30, 100, **FINITE)))
    k1 = draw(st.floats(0.5, 2.0, **FINITE))
    k = [k1, draw(st.floats(-0.05, 0.05, **FINITE)) * k1]
    if model != "p6":
        k += [draw(st.floats(-0.01, 0.01, **FINITE)) * k1, draw(st.floats(-1e-3, 1e-3, **FINITE)) * k1,
              draw(st.floats(-1e-4, 1e-4, **FINITE)) * k1]
    vals = dict(zip(["k1", "k2", "k3", "k4", "k5"], k))
    if model == "p23":
        for name in ("l1", "m1"):
            vals[name] = draw(st.floats(-5e-3, 5e-3, **FINITE)) * k1
        for name in ("l2", "l3", "m2", "m3"):
            vals[name] = draw(st.floats(-1e-3, 1e-3, **FINITE)) * k1
        for name in ("i1", "i2", "i3", "i4", "j1", "j2", "j3", "j4"):
            vals[name] = draw(st.floats(-1, 1, **FINITE))
        # whole families at zero too (issue #33: a bug that only shows when one family is absent, e.g.
        # the engine skipping the asymmetric terms when l and i vanish, passed a strategy that drew all)
        for family in draw(st.sets(st.sampled_from(["radial", "tangential", "decentring", "second harmonic"]))):
            names = {"radial": ("l1", "l2", "l3", "i1", "i2", "i3", "i4"),
                     "tangential": ("m1", "m2", "m3", "j1", "j2", "j3", "j4"),
                     "decentring": ("i1", "i2", "j1", "j2"), "second harmonic": ("i3", "i4", "j3", "j4")}[family]
            vals.update({n: 0.0 for n in names})
    vals.update(mu=draw(st.floats(200, 600, **FINITE)), mv=draw(st.floats(200, 600, **FINITE)),
                u0=draw(st.floats(300, 700, **FINITE)), v0=draw(st.floats(200, 500, **FINITE)))
    p = P.Params.from_named(**vals)
    tmax = min(tmax, radial.stationary_theta(p.k) * 0.99)
    return p, tmax


directions = st.tuples(st.floats(0.0, 0.98, **FINITE), st.floats(-np.pi, np.pi, **FINITE))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(models(), st.lists(directions, min_size=1, max_size=20))
def test_exact_round_trip(model, dirs):
    p, tm = model
    th = np.array([d[0] for d in dirs]) * tm
    ph = np.array([d[1] for d in dirs])
    m = forward.project_directions(th, ph, p)
    te, pe = compute.backproject(m, p, tm, exact=True)
    assert np.abs(forward.project_directions(te, pe, p) - m).max() <= 1e-9


@settings(max_examples=200, deadline=None, derandomize=True)
@given(models(), st.lists(directions, min_size=1, max_size=10))
def test_jacobians_against_central_differences(project, model, dirs):
    p, tm = model
    th = np.array([d[0] for d in dirs]) * tm * 0.99 + 1e-3
    ph = np.array([d[1] for d in dirs])
    X = backward.ray(th, ph) * 2.0
    _, dX, dp = project(X, p, jacobians=True)
    h = 1e-6
    for c in range(3):
        e = np.zeros(3)
        e[c] = h
        fd = (project(X + e, p) - project(X - e, p)) / (2 * h)
        assert np.abs(fd - dX[..., c]).max() <= 1e-5 * max(1.0, np.abs(dX).max())
    assert np.abs(np.einsum("nij,nj->ni", dX, X)).max() <= 1e-8 * np.abs(dX).max()
    for c in np.flatnonzero(P.MASKS["p23"]):
        hh = 1e-3 * max(1.0, abs(p.vector[c]))          # m is affine in each single parameter
        v1, v2 = p.vector.copy(), p.vector.copy()
        v1[c] += hh
        v2[c] -= hh
        fd = (project(X, P.Params(v1)) - project(X, P.Params(v2))) / (2 * hh)
        assert np.abs(fd - dp[..., c]).max() <= 1e-7 * max(1.0, np.abs(fd).max())


@settings(max_examples=200, deadline=None, derandomize=True)
@given(models(), st.lists(directions, min_size=1, max_size=20))
def test_taylor_backward_error_is_second_order(model, dirs):
    # the first-order inverse of Eq. (16) errs by a small fraction of the asymmetric shift;
    # the paper's real lenses: 1e-5 … 3e-3 px (Section 5); these random ones: < 2 % of the shift
    p, tm = model
    th = np.array([d[0] for d in dirs]) * tm * 0.97
    ph = np.array([d[1] for d in dirs])
    m = forward.project_directions(th, ph, p)
    tt, pt = compute.backproject(m, p, tm)
    err = np.hypot(*(forward.project_directions(tt, pt, p) - m).T)
    shift = np.hypot(*(m - forward.project_directions(th, ph, p.restricted("p9"))).T)
    assert np.all(err <= 0.02 * shift.max() + 1e-9)
