"""The compiled engine: kb.c (C99: libm, and malloc for scratch) behind the numpy reference's own signatures.

NOT IN PAPER (an implementation detail). The build backend (setup.py) compiles kb.c with the
system's C compiler into ``_kb<platform suffix>`` beside this file — ``pip install`` into the
package, ``make setup`` into the source tree; ``available()`` says whether it is there.
``project`` and ``backproject`` take and return what ``kbref.forward.project`` and
``kbref.backward.backproject`` do, with the same checks and errors (the checks run here, in
Python, before the C loop); tests/test_engine.py holds the two engines to 1e-12 px and 1e-14 rad
on every conformance file and to 1e-12 (relative) on every Jacobian entry.

This binding chooses nothing: ``kbref.compute`` decides, in one place, whether a call runs here or
on the numpy reference. ``predict`` is Step 4's predictions with their Jacobian
blocks (``kbref.prediction.predict``: Eqs. 17–19, the centroid correction included) and
``normal`` the blocks of its normal equations (``kbref.solver.normal_equations``).
"""
from __future__ import annotations

import ctypes
import importlib.machinery
import os
from pathlib import Path

import numpy as np

from .. import forward, params as P, radial
from ..errors import DomainError, InputError

def _library_path() -> Path:
    """kb.c as the build backend compiles it (setup.py: ``_kb`` + the platform's extension suffix),
    next to this file: in the wheel, or in the source tree after ``make setup``."""
    here = Path(__file__).resolve().parent
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        if (here / f"_kb{suffix}").exists():
            return here / f"_kb{suffix}"
    return here / f"_kb{importlib.machinery.EXTENSION_SUFFIXES[0]}"


LIBRARY = _library_path()
SOURCES = tuple(Path(__file__).with_name(f) for f in ("kb.c", "kb.h", "csvio.c", "csvio.h"))
_lib = None
_D = ctypes.POINTER(ctypes.c_double)
_L = ctypes.POINTER(ctypes.c_long)


def not_built(what: str) -> InputError:
    return InputError(f"{what}: the compiled engine is not built ({LIBRARY.name} is missing; `make setup` or "
                      "`pip install` builds it)")


def _load():
    global _lib
    if _lib is None:
        if not LIBRARY.exists():
            raise not_built("engine")
        lib = ctypes.CDLL(str(LIBRARY))
        lib.kb_project.argtypes = [_D, _D, ctypes.c_long, _D, _D, _D, _L]
        lib.kb_project.restype = ctypes.c_int
        lib.kb_theta_of_r.argtypes = [_D, ctypes.c_double, _D, ctypes.c_long, _D]
        lib.kb_theta_of_r.restype = None
        lib.kb_backproject.argtypes = [_D, ctypes.c_double, _D, ctypes.c_long, ctypes.c_int, _D, _D, _L]
        lib.kb_backproject.restype = ctypes.c_int
        lib.kb_predict.argtypes = [_D, ctypes.c_long, _L, _D, _D, ctypes.c_long, _D, _D, _D, _D, _L]
        lib.kb_predict.restype = ctypes.c_int
        lib.kb_normal.argtypes = [_D, ctypes.c_long, _L, _D, _D, ctypes.c_long, _D, _D, ctypes.c_long, _L,
                                  _D, _D, _D, _D, _D, _D, _L]
        lib.kb_normal.restype = ctypes.c_int
        lib.kbcsv_init.restype = ctypes.c_int
        lib.kbcsv_parse.argtypes = [ctypes.c_void_p, ctypes.c_long, ctypes.c_int, ctypes.c_long, ctypes.c_long,
                                    ctypes.c_long, _D, _L, _L, _L, ctypes.POINTER(ctypes.c_int)]
        lib.kbcsv_parse.restype = ctypes.c_long
        lib.kbcsv_format.argtypes = [_D, ctypes.c_long, ctypes.c_long, ctypes.c_void_p]
        lib.kbcsv_format.restype = ctypes.c_long
        if lib.kbcsv_init() != 0:
            raise MemoryError("csvio.c: no C locale")
        _lib = lib
    return _lib


def available() -> bool:
    return LIBRARY.exists()


def _ptr(a, row: int = 0):
    """A pointer to row ``row`` of the C-contiguous array a (None for None)."""
    if a is None:
        return None
    return ctypes.cast(a.ctypes.data + row * (a.strides[0] if a.ndim else 0), _D)


#: Calls on at least this many points are split over ``threads()`` threads (ctypes releases the GIL
#: while kb.c runs; each thread runs the same single-threaded C on its share). NOT IN PAPER.
PARALLEL_MIN = 65_536
_pool = None


def _forget_pool():
    global _pool
    _pool = None                  # a forked child has none of its parent's threads: make its own


os.register_at_fork(after_in_child=_forget_pool)


_threads: int | None = None


def set_threads(n: int | None) -> None:
    """How many threads large calls use from now on (None: KBREF_THREADS or the cores again)."""
    global _threads
    if n is not None and (not isinstance(n, int) or n < 1):
        raise InputError(f"threads: expected a whole number ≥ 1, got {n!r}")
    _threads = n


def threads() -> int:
    """How many threads a large call uses: ``set_threads``'s, else KBREF_THREADS (≥ 1, read, never
    written), else the machine's cores, at most 8."""
    if _threads is not None:
        return _threads
    env = os.environ.get("KBREF_THREADS", "")
    if env:
        if not env.isdigit() or int(env) < 1:
            raise InputError(f"KBREF_THREADS={env!r}: expected a whole number ≥ 1")
        return int(env)
    return max(1, min(8, os.cpu_count() or 1))


def _thread_pool(k: int):
    """The engine's pool of ``k`` threads (made again when k changes, and in a forked child)."""
    global _pool
    from concurrent.futures import ThreadPoolExecutor
    if _pool is None or _pool._max_workers != k:
        _pool = ThreadPoolExecutor(max_workers=k, thread_name_prefix="kbref-engine")
    return _pool


def _split(n: int, call) -> tuple[int, int]:
    """Run call(start, count) → (status, bad) over [0, n), in threads() parts when n ≥ PARALLEL_MIN;
    → the first failing part's (status, bad), bad counted from 0, or (0, -1)."""
    k = threads() if n >= PARALLEL_MIN else 1
    if k == 1:
        return call(0, n)
    edges = np.linspace(0, n, k + 1).astype(int)
    results = list(_thread_pool(k).map(lambda a: call(int(edges[a]), int(edges[a + 1] - edges[a])), range(k)))
    for a, (status, bad) in enumerate(results):
        if status:
            return status, int(edges[a]) + bad
    return 0, -1


#: A call over many views is cut into this many groups of whole views (balanced by points), always
#: the same groups whatever ``threads()`` says, so that the sums of ``normal`` (U, ga) add the same
#: partial sums in the same order on every machine: the same bits with 1 thread or 8.
VIEW_GROUPS = 8


def _split_views(first, call):
    """Run call(a, b, first_ab) → (status, bad) for groups of views [a, b) (``VIEW_GROUPS`` of them
    when the views hold ≥ PARALLEL_MIN points, else one), first_ab their own start offsets from 0,
    on ``threads()`` threads; → the first failing group's (status, bad counted over all points), or
    (0, -1), and the groups [(a, b)]."""
    nviews, n = len(first) - 1, int(first[-1])
    if n < PARALLEL_MIN or nviews < 2:
        groups = [(0, nviews)]
    else:
        cut = np.searchsorted(first, np.linspace(0, n, VIEW_GROUPS + 1)[1:-1])
        edges = np.unique(np.concatenate([[0], np.clip(cut, 1, nviews - 1), [nviews]]))
        groups = list(zip(edges[:-1].tolist(), edges[1:].tolist()))

    def run(g):
        a, b = g
        return call(a, b, np.ascontiguousarray(first[a:b + 1] - first[a], dtype=np.int_))
    k = min(threads(), len(groups))
    if k == 1:
        results = [run(g) for g in groups]
    else:
        results = list(_thread_pool(k).map(run, groups))
    for (a, _), (status, bad) in zip(groups, results):
        if status:
            return (status, int(first[a]) + bad), groups
    return (0, -1), groups


def _vec(p) -> np.ndarray:
    """The 23-vector of p (Params, or anything ``forward.as_params`` accepts, with its checks)."""
    return np.ascontiguousarray(forward.as_params(p).vector, dtype=np.float64)


def project(X, p, theta_max: float | None = None, jacobians: bool = False):
    """``kbref.forward.project`` computed by kb.c: X (..., 3) → m (..., 2) [, duv_dX, duv_dp]."""
    lib = _load()
    X = np.asarray(X, dtype=float)
    if X.shape[-1:] != (3,):
        raise InputError(f"points must have shape (..., 3), got {X.shape}")
    shape = X.shape[:-1]
    Xc = np.ascontiguousarray(X.reshape(-1, 3))
    v = _vec(p)
    n = len(Xc)
    m = np.empty((n, 2))
    dX = np.empty((n, 2, 3)) if jacobians else None
    dp = np.empty((n, 2, P.N_PARAMS)) if jacobians else None

    def call(a, c):
        bad = ctypes.c_long(-1)
        return lib.kb_project(_ptr(v), _ptr(Xc, a), c, _ptr(m, a), _ptr(dX, a), _ptr(dp, a), ctypes.byref(bad)), bad.value
    status, _ = _split(n, call)
    if status == 1:
        raise DomainError("a point at the camera centre (0, 0, 0) has no direction")
    if theta_max is not None:
        forward.check_in_model(forward.directions(Xc)[0], v[P.K], theta_max)     # the reference's own check
    m = m.reshape(shape + (2,))
    if not jacobians:
        return m
    return m, dX.reshape(shape + (2, 3)), dp.reshape(shape + (2, P.N_PARAMS))


def theta_of_r(r, k, theta_max: float):
    """``kbref.radial.theta_of_r`` (with its checks) computed by kb.c: r (...) → θ (...)."""
    lib = _load()
    k = np.ascontiguousarray(k, dtype=np.float64)
    radial.check_monotonic(k, theta_max)
    r = np.asarray(radial._check_radius(r, k, theta_max), dtype=float)
    rc = np.ascontiguousarray(r.reshape(-1))
    out = np.empty_like(rc)
    lib.kb_theta_of_r(_ptr(k), float(theta_max), _ptr(rc), len(rc), _ptr(out))
    return out.reshape(r.shape)


def backproject(m, p, theta_max: float, exact: bool = False):
    """``kbref.backward.backproject`` computed by kb.c: m (..., 2) → theta, phi (...)."""
    lib = _load()
    m = np.asarray(m, dtype=float)
    if m.shape[-1:] != (2,):
        raise InputError(f"pixels must have shape (..., 2), got {m.shape}")
    v = _vec(p)
    radial.check_monotonic(v[P.K], theta_max)
    mc = np.ascontiguousarray(m.reshape(-1, 2))
    n = len(mc)
    th, ph = np.empty(n), np.empty(n)

    def call(a, c):
        bad = ctypes.c_long(-1)
        return lib.kb_backproject(_ptr(v), float(theta_max), _ptr(mc, a), c, int(bool(exact)), _ptr(th, a),
                                  _ptr(ph, a), ctypes.byref(bad)), bad.value
    status, bad = _split(n, call)
    if status in (2, 3):
        # a refusal: the reference says why, in its own words (it raises on the same pixels)
        from .. import backward
        backward.backproject(m, p, theta_max, exact)
        raise DomainError(f"pixel {mc[bad].tolist()} is outside r's range (θmax = {np.degrees(theta_max):.6g}°)"
                          if status == 2 else "exact backward model did not converge: the distorted mapping may not "
                          "be invertible at these pixels (asymmetric terms too large?)")
    return th.reshape(m.shape[:-1]), ph.reshape(m.shape[:-1])


def _poses(poses) -> np.ndarray:
    """Poses as one contiguous (views, 6) array of (w, t): from [(w, t)] or such an array itself."""
    if isinstance(poses, np.ndarray):
        return np.ascontiguousarray(poses, dtype=np.float64).reshape(-1, 6)
    return np.ascontiguousarray(np.array([np.concatenate([w, t]) for w, t in poses], float).reshape(-1, 6))


def _status(status: int) -> None:
    if status == 1:
        raise DomainError("a target point at the camera centre (0, 0, 0) has no direction")
    if status == 4:
        raise MemoryError("kb.c: out of memory")


def predict(v, poses, Xt, first, K: int = 1, D=None, jacobians: bool = False):
    """``kbref.prediction.predict``'s arithmetic computed by kb.c, for all views at once.

    v (23,); poses [(w, t)] per view, or a (views, 6) array of them; Xt (N·K, 3) the target points (K = 1) or each circle's K
    boundary samples in turn (K ≥ 2, with D (K, K) the spectral derivative matrix); first
    (n_views + 1,) where each view's observations start. → m (N, 2) [, dm_dp (N, 2, 23),
    dm_dpose (N, 2, 6)]."""
    lib = _load()
    v = _vec(v)
    P_ = _poses(poses)
    Xt = np.ascontiguousarray(Xt, dtype=np.float64)
    first = np.ascontiguousarray(first, dtype=np.int_)
    n = int(first[-1])
    m = np.empty((n, 2))
    dp = np.empty((n, 2, P.N_PARAMS)) if jacobians else None
    dpose = np.empty((n, 2, 6)) if jacobians else None
    Dc = np.ascontiguousarray(D, dtype=np.float64) if K > 1 else None

    def call(a, b, fab):
        bad = ctypes.c_long(-1)
        o = int(first[a])
        return lib.kb_predict(_ptr(v), b - a, fab.ctypes.data_as(_L), _ptr(P_, a), _ptr(Xt, o * K), int(K), _ptr(Dc),
                              _ptr(m, o), _ptr(dp, o), _ptr(dpose, o), ctypes.byref(bad)), bad.value
    (status, _), _ = _split_views(first, call)
    _status(status)
    return (m, dp, dpose) if jacobians else m


def normal(v, poses, Xt, first, m_meas, free, K: int = 1, D=None):
    """Step 4's normal-equation blocks (``kbref.solver.normal_equations``) computed by kb.c from
    the same predictions as ``predict``: → r (N, 2) = m̂ − m_meas, U (nf, nf), ga (nf,), V (views,
    6, 6), W (views, nf, 6), gb (views, 6), over the free parameter indices ``free``."""
    lib = _load()
    v = _vec(v)
    P_ = _poses(poses)
    Xt = np.ascontiguousarray(Xt, dtype=np.float64)
    first = np.ascontiguousarray(first, dtype=np.int_)
    free = np.ascontiguousarray(free, dtype=np.int_)
    mm = np.ascontiguousarray(m_meas, dtype=np.float64)
    n, nf, nv = int(first[-1]), len(free), len(P_)
    r = np.empty((n, 2))
    V, W, gb = np.empty((nv, 6, 6)), np.empty((nv, nf, 6)), np.empty((nv, 6))
    Dc = np.ascontiguousarray(D, dtype=np.float64) if K > 1 else None
    parts = {}

    def call(a, b, fab):
        bad = ctypes.c_long(-1)
        o = int(first[a])
        Ua, gaa = np.empty((nf, nf)), np.empty(nf)
        parts[a] = (Ua, gaa)
        return lib.kb_normal(_ptr(v), b - a, fab.ctypes.data_as(_L), _ptr(P_, a), _ptr(Xt, o * K), int(K), _ptr(Dc),
                             _ptr(mm, o), nf, free.ctypes.data_as(_L), _ptr(r, o), _ptr(Ua), _ptr(gaa), _ptr(V, a),
                             _ptr(W, a), _ptr(gb, a), ctypes.byref(bad)), bad.value
    (status, _), groups = _split_views(first, call)
    _status(status)
    U, ga = parts[groups[0][0]]
    for a, _ in groups[1:]:                       # the groups' partial sums, always in the same order
        U, ga = U + parts[a][0], ga + parts[a][1]
    return r, U, ga, V, W, gb


#: ``csv_parse``'s reasons for stopping (csvio.h).
CSV_END, CSV_NEED_MORE, CSV_FULL, CSV_SLOW_LINE = 0, 1, 2, 3


def csv_parse(buf: np.ndarray, start: int, final: bool, line: int, vals: np.ndarray, lines: np.ndarray, row: int):
    """kbref.io's CSV rows read by csvio.c from the bytes buf[start:] (a uint8 array) whose first
    line is number ``line``, into vals[row:] (rows, ncols) and lines[row:] (np.int_), as many as fit
    → (rows read, bytes used, the next line's number, why it stopped: CSV_*). NOT IN PAPER."""
    lib = _load()
    used, nxt, stop = ctypes.c_long(0), ctypes.c_long(0), ctypes.c_int(0)
    ncols = vals.shape[1]
    k = lib.kbcsv_parse(buf.ctypes.data + start, len(buf) - start, int(final), ncols, line, len(vals) - row,
                        _ptr(vals, row), ctypes.cast(lines.ctypes.data + row * lines.strides[0], _L),
                        ctypes.byref(used), ctypes.byref(nxt), ctypes.byref(stop))
    return int(k), int(used.value), int(nxt.value), int(stop.value)


def csv_format(vals: np.ndarray) -> str:
    """Rows of vals (rows, ncols) as CSV lines, each number as f"{x:.17g}" writes it, by csvio.c;
    ≥ PARALLEL_MIN rows are cut into ``threads()`` parts formatted side by side (the text does not
    depend on the cut). NOT IN PAPER."""
    lib = _load()
    vals = np.ascontiguousarray(vals, dtype=np.float64)
    rows, ncols = vals.shape
    out = np.empty(rows * (ncols * 26 + 1) + 1, np.uint8)
    k = threads() if rows >= PARALLEL_MIN else 1
    edges = np.linspace(0, rows, k + 1).astype(int)
    starts = edges[:-1] * (ncols * 26 + 1)                      # each part's own stretch of the buffer

    def part(a):
        return lib.kbcsv_format(_ptr(vals, int(edges[a])), int(edges[a + 1] - edges[a]), ncols,
                                out.ctypes.data + int(starts[a]))
    if k == 1:
        lengths = [part(0)]
    else:
        lengths = list(_thread_pool(k).map(part, range(k)))
    return "".join(out[s:s + n].tobytes().decode("ascii") for s, n in zip(starts, lengths))
