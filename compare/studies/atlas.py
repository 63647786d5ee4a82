"""The behaviour atlas: what each tool's projection and unprojection do at the edges of the field.

NOT IN PAPER. For one fisheye lens (a p9 model) and each tool — kbref (p9 and its p23 form),
OpenCV's fisheye model (the Python wheel and the C++ library, through the exact p9 → KB4
conversion), mrcal's SPLINED_STEREOGRAPHIC (fitted to the lens, ``kbref.interchange.mrcal_fit``),
mrcal's pinhole-based OPENCV4 (checked against kbref's δ8) and its pure STEREOGRAPHIC core — a ray at θ = 0, 60, 89.9, 90, 120, 180, 190° (φ = 30°)
is projected, and the lens's pixel of that θ is unprojected. Each outcome is classified:

- ``value``: finite and right (projection within 1e-6 px of the lens's pixel, unprojection
  within 1e-9 rad of the ray; the fitted mrcal model within its fit error, 0.05 px / 1e-4 rad);
- ``wrong``: finite but wrong — e.g. a ray behind the camera folded back to the front —
  with the angle the returned value stands for;
- for rays beyond the lens's θmax (which it does not see): ``fold-back`` — the pixel of the
  antipodal ray −X, whose θ is 180° − θ and whose φ is turned by 180° (a ray behind the camera
  treated as the opposite ray in front: OpenCV's x = X/Z, y = Y/Z flips both signs when Z < 0;
  the "190°" ray of the table is θ = 170° at φ + 180°, its antipode θ = 10° at φ), ``extrapolated`` —
  some other pixel;
- ``nan``: NaN or infinity; ``error``: the tool refused (exception), with its message;
- ``n/a``: no pixel to unproject (beyond θmax).

The 90° ray is the point at range 1 with Z = 0 exactly, as in the conformance files; a projection
that is wrong there is also tried at range ``FAR_RANGE`` and the note gives both errors.

Further rows probe r(θ)'s turning point θ* (where dr/dθ = 0) of a lens whose polynomial
turns at θ* = √(1/0.6) rad = 73.97° (r = θ − 0.2θ³): projection just before θ* and 5° beyond it, and unprojection of a pixel just
outside r(θ*), which no ray reaches.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from kbref import compute
from kbref import backward, delta8, forward, params as P, radial, vectors
from kbref.io import atomic_write_text

THETAS_DEG = (0.0, 60.0, 89.9, 90.0, 120.0, 180.0, 190.0)
PHI = math.radians(30.0)
LENS = ("fisheye190", "p9")
TURNING = P.Params.from_named(k1=1.0, k2=-0.2, mu=320.0, mv=320.0, u0=639.5, v0=479.5)


def _ray(theta, rng: float = 1.0):
    """The ray at θ (φ = PHI) as a point at range ``rng``; at θ = 90° with Z = 0 exactly (as the
    conformance files' 90° rows: cos(π/2) in floating point is 6e-17, not 0, and a tool that divides
    by Z behaves differently on the two)."""
    z = 0.0 if theta == math.pi / 2 else math.cos(theta)
    return rng * np.array([[math.sin(theta) * math.cos(PHI), math.sin(theta) * math.sin(PHI), z]])


#: ``atlas_rows``: a projection of the exact 90° ray that is wrong at range 1 is also tried this far
#: out (a tool that adds an ε to Z is right only far away).
FAR_RANGE = 1e3


def _ray_of_xy(xy):
    """Unit ray of OpenCV's normalised point x = X/Z (what ``undistortPoints`` returns)."""
    v = np.array([*np.asarray(xy, float).reshape(-1), 1.0])
    return v / np.linalg.norm(v)


def _pixel(p, theta):
    return forward.project_directions(np.array([theta]), np.array([PHI]), p)


def _theta_of_pixel(p, uv):
    """θ that the lens (kbref p9, every root of r(θ) = r on [0, θ*]) assigns to a pixel, or NaN."""
    x = forward.affine_inverse(np.asarray(uv, float).reshape(-1, 2), p)[0]
    r = math.hypot(*x)
    try:
        ts = radial.stationary_theta(p.k)
        return float(radial.theta_of_r(np.array([r]), p.k, ts)[0])
    except Exception:
        return float("nan")


def _classify_projection(uv, truth, tol):
    uv = np.asarray(uv, float).reshape(-1)
    if not np.all(np.isfinite(uv)):
        return "nan", ""
    # absolute tolerance, relative for far-out pixels (a pinhole at 89.9° lands ~1e13 px out)
    if truth is not None and np.all(np.isfinite(truth)) and \
            np.abs(uv - truth.reshape(-1)).max() < max(tol, 1e-12 * np.abs(truth).max()):
        return "value", f"{uv[0]:.3f} {uv[1]:.3f}"
    return "wrong", f"{uv[0]:.3f} {uv[1]:.3f}"


def _classify_ray(ray, theta, tol):
    ray = np.asarray(ray, float).reshape(-1)
    if not np.all(np.isfinite(ray)):
        return "nan", ""
    th = math.atan2(math.hypot(ray[0], ray[1]), ray[2])
    ph = math.atan2(ray[1], ray[0])
    good = abs(th - theta) < tol and (theta < 1e-6 or abs(math.remainder(ph - PHI, 2 * math.pi)) < max(tol, 1e-9))
    return ("value" if good else "wrong"), f"θ = {math.degrees(th):.4f}°"


def _run(fn):
    try:
        return fn(), None
    except Exception as e:        # the atlas records every refusal as data
        msg = str(e).strip().splitlines()[-1] if str(e).strip() else type(e).__name__
        return None, f"{type(e).__name__}: {msg[:120]}"


def tools(p, tm, image_size):
    """(name, project(X) → uv, unproject(uv) → unit ray, projection tolerance, ray tolerance)."""
    from kbref.interchange import mrcal_fit
    from ..peers import opencv_fisheye as ocv
    from ..peers.mrcal_models import Mrcal
    p23 = P.Params(p.vector.copy())          # the same lens written as p23 (zero asymmetric terms)

    def kb_unproject(q, model_p):
        th, ph = compute.backproject(q, model_p, tm, exact=True)
        return backward.ray(th, ph)

    out = [
        ("kbref p9", lambda X: compute.project(X, p, theta_max=tm), lambda q: kb_unproject(q, p), 1e-6, 1e-9),
        ("kbref p23", lambda X: compute.project(X, p23, theta_max=tm), lambda q: kb_unproject(q, p23), 1e-6, 1e-9),
        ("OpenCV fisheye (Python 4.10)", lambda X: ocv.OpenCVFisheyePython.project_raw(p, X),
         lambda q: _ray_of_xy(ocv.OpenCVFisheyePython.unproject(p, q)), 1e-6, 1e-9),
    ]
    if ocv.available_cpp():
        out.append(("OpenCV fisheye (C++ 4.6)", lambda X: ocv.OpenCVFisheyeCpp.project_raw(p, X),
                    lambda q: _ray_of_xy(ocv.OpenCVFisheyeCpp.unproject(p, q)), 1e-6, 1e-9))
    lens, intr, emax, _ = mrcal_fit(p, tm, image_size)
    out.append((f"mrcal {lens.split('_order')[0].replace('LENSMODEL_', '')} (fitted, ≤ {emax:.3f} px)",
                lambda X: Mrcal.project(lens, intr, X), lambda q: Mrcal.unproject(lens, intr, q).reshape(-1),
                max(0.05, 2 * emax), 1e-4))
    f = p.mu * p.k[0]
    stereo = np.array([f / 2, f / 2, p.u0, p.v0])        # r = 2·(f/2)·tan(θ/2): ≈ fθ/2 near the axis
    # mrcal's pinhole-based OPENCV4 with kbref's δ8 as the independent truth (a different lens)
    d8 = np.array([f, f, p.u0, p.v0, -0.05, 0.002, 1e-4, -1e-4])
    out.append(("mrcal OPENCV4 (a different lens: δ8, pinhole-based)",
                lambda X: Mrcal.project("LENSMODEL_OPENCV4", d8, X),
                lambda q: Mrcal.unproject("LENSMODEL_OPENCV4", d8, q).reshape(-1), "delta8", d8))
    out.append(("mrcal STEREOGRAPHIC (a different lens: r = f tan(θ/2))",
                lambda X: Mrcal.project("LENSMODEL_STEREOGRAPHIC", stereo, X),
                lambda q: Mrcal.unproject("LENSMODEL_STEREOGRAPHIC", stereo, q).reshape(-1), None, None))
    return out


def atlas_rows():
    p, tm = vectors.lens_params(*LENS)
    W, H = int(round(2 * p.u0 + 1)), int(round(2 * p.v0 + 1))
    rows = []
    ts_lens = radial.stationary_theta(p.k)
    for name, proj, unproj, tol_px, tol_rad in tools(p, tm, (W, H)):
        pinhole = tol_px == "delta8"
        d8 = tol_rad if pinhole else None
        if pinhole:
            tol_px, tol_rad = 1e-6, 1e-9
        stereo = tol_px is None
        for deg in THETAS_DEG:
            th = math.radians(deg)
            truth = None
            if pinhole:
                # δ8 (kbref.delta8) is defined for Z > 0 only: beyond 90° a pinhole has no pixel
                truth = delta8.project(_ray(th), d8) if deg < 90 else None
            elif stereo:
                fs = p.mu * p.k[0] / 2
                r = 2 * fs * math.tan(th / 2) if deg < 180 else float("inf")
                truth = np.array([p.u0 + r * math.cos(PHI), p.v0 + r * math.sin(PHI)]) if math.isfinite(r) else None
            elif th <= tm + 1e-12:
                truth = _pixel(p, th)
            uv, err = _run(lambda: proj(_ray(th)))
            if err:
                outcome, detail = "error", err
            else:
                outcome, detail = _classify_projection(uv, truth, tol_px if not stereo else 1e-6)
                if outcome == "wrong" and pinhole:
                    if truth is None and deg > 90:
                        mirror = delta8.project(-_ray(th), d8)
                        outcome = "fold-back" if np.abs(np.asarray(uv).reshape(-1) - mirror.reshape(-1)).max() < 1e-6 \
                            else "extrapolated"
                    elif truth is None:
                        outcome = "extrapolated"
                elif outcome == "wrong" and not stereo:
                    back = _theta_of_pixel(p, uv)
                    detail += f" (the lens's pixel of θ = {math.degrees(back):.2f}°)"
                    antipode = compute.project(-_ray(th), p)
                    if truth is None and deg > 90 and np.abs(np.asarray(uv).reshape(-1) - antipode.reshape(-1)).max() < 1e-6:
                        outcome = "fold-back"          # Z < 0 treated as the antipodal ray −X in front
                    elif truth is None:
                        outcome = "extrapolated"       # a pixel for a ray the lens does not see
            note = "" if truth is not None else ("a pinhole model has no pixel at θ ≥ 90°" if pinhole
                                                 else f"beyond the lens's θmax = {math.degrees(tm):.0f}°")
            if deg == 90.0 and truth is not None and outcome == "wrong":
                far, _ = _run(lambda: proj(_ray(th, FAR_RANGE)))
                off = float(np.abs(np.asarray(uv).reshape(-1) - truth.reshape(-1)).max())
                off_far = float(np.abs(np.asarray(far).reshape(-1) - truth.reshape(-1)).max()) if far is not None else float("nan")
                note = (f"Z = 0 exactly: {off:.3g} px off at range 1, {off_far:.3g} px at range {FAR_RANGE:g} "
                        "(it depends on the point's range)")
            rows.append((name, "project", deg, outcome, detail, note))
            # unprojection of the lens's own pixel of θ (only where the lens has one)
            if stereo or pinhole:
                q = truth
            else:
                q = _pixel(p, th) if th <= min(tm, ts_lens) else None
            if q is None:
                rows.append((name, "unproject", deg, "n/a", "", "no pixel: beyond θmax"))
                continue
            if q is None:
                rows.append((name, "unproject", deg, "n/a", "", "no pixel: a pinhole model images only Z > 0"))
                continue
            ray, err = _run(lambda: unproj(q))
            if err:
                outcome, detail = "error", err
            else:
                outcome, detail = _classify_ray(ray, th, tol_rad if not stereo else 1e-9)
            rows.append((name, "unproject", deg, outcome, detail, ""))
    rows += turning_rows()
    return rows


def turning_rows():
    """A lens whose r(θ) = θ − 0.2θ³ turns at θ* = 73.97° (as OpenCV fits often do just past their
    data): just before θ*, 5° beyond it, and the pixel 2 % outside r(θ*), which no ray reaches."""
    from ..peers import opencv_fisheye as ocv
    p = TURNING
    ts = float(radial.stationary_theta(p.k))
    tm_before = ts - math.radians(1)

    tools_ = [("kbref p9", lambda X, tm: compute.project(X, p, theta_max=tm),
               lambda q, tm: backward.ray(*compute.backproject(q, p, tm, exact=True)).reshape(-1))]
    tools_.append(("OpenCV fisheye (Python 4.10)", lambda X, tm: ocv.OpenCVFisheyePython.project_raw(p, X),
                   lambda q, tm: _ray_of_xy(ocv.OpenCVFisheyePython.unproject(p, q))))
    if ocv.available_cpp():
        tools_.append(("OpenCV fisheye (C++ 4.6)", lambda X, tm: ocv.OpenCVFisheyeCpp.project_raw(p, X),
                       lambda q, tm: _ray_of_xy(ocv.OpenCVFisheyeCpp.unproject(p, q))))
    r_star = radial.r_of_theta(ts, p.k)
    q_out = np.array([[p.u0 + 1.02 * r_star * p.mu * math.cos(PHI), p.v0 + 1.02 * r_star * p.mv * math.sin(PHI)]])
    rows = []
    for name, proj, unproj in tools_:
        name = f"{name} · turning lens"
        for label, th in (("θ* − 1°", tm_before), ("θ* + 5°", ts + math.radians(5))):
            deg = round(math.degrees(th), 2)
            uv, err = _run(lambda: proj(_ray(th), th + 1e-9))
            if err:
                rows.append((name, "project", deg, "error", err, label))
            elif th < ts:
                outcome, detail = _classify_projection(uv, _pixel(p, th), 1e-6)
                rows.append((name, "project", deg, outcome, detail, label))
            else:
                back = _theta_of_pixel(p, uv)
                rows.append((name, "project", deg, "wrong", f"{uv[0, 0]:.3f} {uv[0, 1]:.3f} (r(θ) folded back: the "
                             f"pixel of θ = {math.degrees(back):.2f}°)", label + ": dr/dθ < 0"))
        ray, err = _run(lambda: unproj(q_out, ts))
        deg = round(math.degrees(ts), 2)
        if err:
            rows.append((name, "unproject", deg, "error", err, "pixel 2 % beyond r(θ*): no ray reaches it"))
        else:
            outcome, detail = _classify_ray(ray, float("nan"), 0)
            rows.append((name, "unproject", deg, "wrong" if outcome != "nan" else "nan", detail,
                         "pixel 2 % beyond r(θ*): no ray reaches it"))
    return rows


COLUMNS = ("tool", "operation", "theta_deg", "outcome", "detail", "note")


def write(results: Path, log=print) -> dict:
    rows = atlas_rows()
    text = "tool,operation,theta_deg,outcome,detail,note\n" + "".join(
        ",".join(_csv(x) for x in r) + "\n" for r in rows)
    atomic_write_text(Path(results) / "atlas.csv", text)
    plot(rows, Path(results) / "figures" / "atlas.png")
    n_bad = sum(r[3] in ("wrong", "nan", "fold-back", "extrapolated") for r in rows)
    log(f"    atlas: {len(rows)} outcomes, {n_bad} silent (wrong value or NaN), "
        f"{sum(r[3] == 'error' for r in rows)} refusals")
    atomic_write_text(Path(results) / "atlas.md", markdown(rows))
    return {"rows": len(rows), "silent": n_bad}


def _csv(x):
    s = f"{x:g}" if isinstance(x, float) else str(x)
    return '"' + s.replace('"', '""') + '"' if ("," in s or '"' in s) else s


def markdown(rows) -> str:
    tools_ = list(dict.fromkeys(r[0] for r in rows if "turning" not in r[0]))
    out = ["| tool | operation | " + " | ".join(f"{t:g}°" for t in THETAS_DEG) + " |",
           "|---|---|" + "---|" * len(THETAS_DEG)]
    for t in tools_:
        for op in ("project", "unproject"):
            cells = {r[2]: r[3] for r in rows if r[0] == t and r[1] == op}
            out.append(f"| {t} | {op} | " + " | ".join(cells.get(d, "") for d in THETAS_DEG) + " |")
    out += ["", "Turning point of r(θ) (lens r = θ − 0.2θ³, θ* = "
            f"{math.degrees(radial.stationary_theta(TURNING.k)):.2f}°):", "",
            "| tool | operation | θ | outcome | detail | note |", "|---|---|---|---|---|---|"]
    for r in rows:
        if "turning" in r[0]:
            out.append(f"| {r[0].split(' · ')[0]} | {r[1]} | {r[2]:g}° | {r[3]} | {r[4]} | {r[5]} |")
    return "\n".join(out) + "\n"


def plot(rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap
    from ..common.plotting import save_figure
    kinds = ["value", "n/a", "error", "extrapolated", "nan", "fold-back", "wrong"]
    colours = ["#4caf50", "#e0e0e0", "#2196f3", "#fff176", "#ff9800", "#ef9a9a", "#e53935"]
    labels = [f"{r[0]} · {r[1]}" for r in rows if "turning" not in r[0]]
    labels = list(dict.fromkeys(labels))
    M = np.full((len(labels), len(THETAS_DEG)), 1)
    for r in rows:
        key = f"{r[0]} · {r[1]}"
        if key in labels and r[2] in THETAS_DEG:
            M[labels.index(key), THETAS_DEG.index(r[2])] = kinds.index(r[3])
    fig, ax = plt.subplots(figsize=(9, 0.42 * len(labels) + 1.6))
    ax.imshow(M, cmap=ListedColormap(colours), vmin=-0.5, vmax=len(kinds) - 0.5, aspect="auto")
    ax.set_xticks(range(len(THETAS_DEG)), [f"{t:g}°" for t in THETAS_DEG])
    ax.set_yticks(range(len(labels)), labels, fontsize=8)
    for i in range(len(labels)):
        for j in range(len(THETAS_DEG)):
            ax.text(j, i, kinds[M[i, j]], ha="center", va="center", fontsize=7)
    ax.set_title(f"Behaviour atlas: {LENS[0]} {LENS[1]} lens (θmax 95°), φ = 30°")
    import textwrap
    key = ("value: right · wrong: finite but wrong (silent) · fold-back: the pixel of the antipodal ray −X "
           "(θ → 180° − θ, φ → φ + 180°) · extrapolated: some other pixel for a ray the lens does not see · "
           "nan · error: refused with a message · n/a: no pixel to unproject")
    ax.set_xlabel("\n".join(textwrap.wrap("θ, the ray's angle to the optical axis (the 90° ray: Z = 0 exactly, range 1; "
                                            "results/atlas.md). " + key, 80)), fontsize=8)
    ax.set_ylabel("tool · operation")
    save_figure(fig, path)
