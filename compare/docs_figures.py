"""``make docs``: the teaching figures of docs/ (docs/tutorial.md, docs/section2.md, docs/section4.md).

NOT IN PAPER as code; Fig. 1(b) is the paper's, redrawn. Each figure is computed with
``reference/`` (no model maths here), written to ``docs/figures/`` (committed). Figures:

- ``fig1b.png``: the paper's Fig. 1(b) — the ray to P at angle θ from the optical axis and
  azimuth φ, the unit sphere, and the image point p of a fish-eye lens (r = fθ) against p′ of a
  pinhole camera (r = f tan θ);
- ``pipeline.png``: P = A ∘ D ∘ F (Eqs. 6–11) and the four calibration steps (Section 4.1);
- ``asymmetric_gallery.png``: each Fourier term of Δr and Δt (Eqs. 8–9) applied alone to a grid
  of directions;
- ``centroid_bias.png``: Eq. 19's correction — the image of a circle's centre against the
  centroid of the circle's image, over a board tilted 45°, and one circle zoomed;
- ``tutorial_residuals.png``: the residuals of docs/tutorial.md's calibration;
- ``residual_patterns.png``: the residuals of a model too lean for a fisheye (δ8) against p9's,
  by distance from the principal point.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from kbref import compute
from kbref.compare.common.plotting import save_figure
from kbref import backward, centroid, forward, geometry, params as P

DOCS_FIGURES = Path(__file__).resolve().parents[1] / "docs" / "figures"
#: The fisheye of the figures: equidistance-like, f = 280 px, 640 × 480 (Section 5.3's nominal).
F_PX = 280.0
SIZE = (640, 480)


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def fig1b(path):
    """The paper's Fig. 1(b), redrawn in 3-D."""
    plt = _plt()
    fig = plt.figure(figsize=(6.4, 5.6))
    ax = fig.add_subplot(projection="3d")
    # the unit hemisphere in front of the camera (wireframe) and the image plane z = 1 (f = 1)
    a, b = np.meshgrid(np.linspace(0, np.pi / 2, 10), np.linspace(0, 2 * np.pi, 25))
    ax.plot_wireframe(*np.moveaxis(backward.ray(a, b), -1, 0), color="0.8", lw=0.5)
    s = 2.3
    ax.plot_surface(np.array([[-s, s], [-s, s]]), np.array([[-s, -s], [s, s]]), np.ones((2, 2)), color="C0", alpha=0.08)
    ax.text(-1.3, 1.9, 1.02, "image plane (z = f = 1)", fontsize=7, color="C0")
    ax.plot([0, 0], [0, 0], [0, 2.2], "k-", lw=1)
    ax.text(0, 0, 2.3, "optical axis Z", fontsize=8)
    ax.plot([0, 1.9], [0, 0], [1, 1], "k:", lw=0.8)
    ax.text(1.95, 0, 1, "x", fontsize=8)
    theta, phi = np.radians(62), np.radians(35)
    d = backward.ray(theta, phi)                                    # Eq. (7)'s direction (errata E1)
    P_ = 3.0 * d
    ax.plot(*np.stack([np.zeros(3), P_]).T, "C3-", lw=1.5)
    ax.scatter(*P_, color="C3")
    ax.text(*P_ + 0.05, "P", color="C3")
    ax.scatter(*d, color="C3", s=12)
    ax.text(*(d + [0.05, 0.05, -0.12]), "x̃ on the unit sphere", fontsize=7, color="C3")
    # θ: an arc from the axis to the ray
    t = np.linspace(0, theta, 20)
    arc = 0.45 * backward.ray(t, np.full_like(t, phi))
    ax.plot(*arc.T, "k-", lw=0.8)
    ax.text(*(0.5 * backward.ray(theta / 2, phi)), "θ", fontsize=11)
    # p (fish-eye, r = θ with f = 1) and p' (pinhole, r = tan θ) on the image plane, azimuth φ
    # each label beside its dot, clear of the ray to P: p's above and to the left, p′'s below and to the right
    for r, name, c, ha, dz in ((theta, "p (fish-eye: r = f·θ)", "C2", "right", 0.12),
                               (np.tan(theta), "p′ (pinhole: r = f·tan θ)", "C1", "left", -0.22)):
        q = np.array([r * np.cos(phi), r * np.sin(phi), 1.0])
        ax.scatter(*q, color=c)
        ax.plot([0, q[0]], [0, q[1]], [1, 1], color=c, lw=1)
        ax.text(*(q + [0.0, 0.0, dz]), name, color=c, fontsize=8, ha=ha)
    ax.plot([0, np.tan(theta) * np.cos(phi)], [0, np.tan(theta) * np.sin(phi)], [0, 1], "C1--", lw=0.8)
    t = np.linspace(0, phi, 20)
    ax.plot(0.5 * np.cos(t), 0.5 * np.sin(t), np.ones_like(t), "k-", lw=0.8)
    ax.text(0.6 * np.cos(phi / 2), 0.6 * np.sin(phi / 2), 1, "φ", fontsize=11)
    ax.text(0.05, 0, -0.1, "O (camera centre)", fontsize=8)
    ax.set_box_aspect((1, 1, 1), zoom=1.25)
    ax.set_xlim(-1.5, 2.3)
    ax.set_ylim(-1.5, 2.3)
    ax.set_zlim(-0.2, 2.8)
    ax.view_init(elev=24, azim=-70)
    ax.set_axis_off()
    ax.set_title("Fig. 1(b), redrawn: the image of P is p (fish-eye), p′ would be a pinhole camera's", fontsize=9)
    save_figure(fig, path)


def pipeline(path):
    """P = A ∘ D ∘ F and the four calibration steps, as boxes."""
    plt = _plt()
    from matplotlib.patches import FancyBboxPatch
    fig, ax = plt.subplots(figsize=(11, 4.4))
    ax.set_xlim(0, 11)
    ax.set_ylim(0, 4.4)
    ax.axis("off")

    def box(x, y, w, h, text, color):
        ax.add_patch(FancyBboxPatch((x, y), w, h, boxstyle="round,pad=0.05", fc=color, ec="0.3"))
        ax.text(x + w / 2, y + h / 2, text, ha="center", va="center", fontsize=8)

    def arrow(x0, x1, y, label=""):
        ax.annotate("", (x1, y), (x0, y), arrowprops=dict(arrowstyle="->", lw=1))
        if label:
            ax.text((x0 + x1) / 2, y + 0.12, label, ha="center", fontsize=8, style="italic")
    y = 2.85
    box(0.1, y, 1.6, 1.0, "X = (X, Y, Z)\ncamera frame\n(Eq. 17: R_j X + t_j)", "0.95")
    arrow(1.75, 2.25, y + 0.5, "F")
    box(2.3, y, 2.0, 1.0, "Φ = (θ, φ): θ from the axis,\nφ the azimuth; F(Φ) = x =\nr(θ)(cos φ, sin φ) (Eq. 7),\nr(θ) = k1θ + k2θ³ + … (Eq. 6)", "#dde8f5")
    arrow(4.35, 4.85, y + 0.5, "D")
    box(4.9, y, 2.5, 1.0, "x_d = x + Δr(θ,φ) u_r + Δt(θ,φ) u_φ\nΔr = (l1θ + l2θ³ + l3θ⁵)(i1 cos φ + …)\nΔt = (m1θ + …)(j1 cos φ + …)\n(Eqs. 8–10; p23 only)", "#f5e6dd")
    arrow(7.45, 7.95, y + 0.5, "A")
    box(8.0, y, 1.55, 1.0, "u = mu·x_d + u0\nv = mv·y_d + v0\n(Eq. 11)", "#e2f0dc")
    arrow(9.6, 10.05, y + 0.5)
    box(10.1, y, 0.8, 1.0, "(u, v)\npixels", "0.95")
    ax.text(0.1, 4.15, "The model: P_c = A ∘ D ∘ F (Section 2.3). p6 = (k1, k2, mu, mv, u0, v0); p9 adds k3, k4, k5; "
            "p23 adds the 14 asymmetric terms (5 + 7 + 7 + 4 = 23 with the 4 of A).", fontsize=8.5)
    y = 0.35
    steps = [("Step 1\nk1, k2 from the nominal\nprojection (f, θmax);\nmu, mv, u0, v0 from the\nimage circle or the\nimage centre", "#fff6d5"),
             ("Step 2\nback-project every point\nto the unit sphere (p6);\nper view a plane → sphere\nhomography H_j, refined\nby Σ sin² α", "#fff6d5"),
             ("Step 3\nthe pose (R_j, t_j)\nof every view\nfrom H_j", "#fff6d5"),
             ("Step 4\nLevenberg–Marquardt on\nΣ ||m − m̂||² (Eq. 18),\nall parameters and poses;\ncircles: centroids (Eq. 19)", "#fff6d5")]
    x = 0.1
    for k, (text, c) in enumerate(steps):
        box(x, y, 2.2, 1.6, text, c)
        if k < 3:
            arrow(x + 2.25, x + 2.75, y + 0.8)
        x += 2.8
    ax.text(0.1, 2.2, "The calibration (Section 4.1), for M control points in N views:", fontsize=8.5)
    save_figure(fig, path)


#: Each asymmetric term alone: (label, Δr or Δt, which Fourier coefficient), with what it does.
GALLERY = (
    ("Δr, i1 cos φ", "l", "i1", "moves everything towards +x: like decentring"),
    ("Δr, i2 sin φ", "l", "i2", "moves everything towards +y: like decentring"),
    ("Δr, i3 cos 2φ", "l", "i3", "stretches x, squeezes y: an ellipse"),
    ("Δr, i4 sin 2φ", "l", "i4", "an ellipse along the diagonals"),
    ("Δt, j1 cos φ", "m", "j1", "towards +y, across the radius: decentring"),
    ("Δt, j2 sin φ", "m", "j2", "towards −x, across the radius: decentring"),
    ("Δt, j3 cos 2φ", "m", "j3", "an ellipse along the diagonals (a shear)"),
    ("Δt, j4 sin 2φ", "m", "j4", "an ellipse along the axes, made tangentially"),
)


def asymmetric_gallery(path):
    """Each Fourier term of Eqs. 8–9 alone (polynomial 0.02·θ³, i.e. l2 or m2 = 0.02 with the
    factor 1), at the directions of an even grid of pixels (θ ≤ 80°): arrows from the symmetric p9
    pixel to the p23 one, one scale for every panel."""
    plt = _plt()
    base = dict(k1=1.0, mu=F_PX, mv=F_PX, u0=SIZE[0] / 2 - 0.5, v0=SIZE[1] / 2 - 0.5)
    p0 = P.Params.from_named(**base)
    # an even grid of pixels of the symmetric camera, as directions (its exact inverse), θ ≤ 80°
    uu, vv = np.meshgrid(np.linspace(80, SIZE[0] - 80, 11), np.linspace(70, SIZE[1] - 70, 8))
    th, ph = backward.backproject(np.stack([uu.ravel(), vv.ravel()], -1), p0, np.pi, exact=True)
    th, ph = th[th <= np.radians(80)], ph[th <= np.radians(80)]
    m0 = forward.project_directions(th, ph, p0)
    from kbref.compare.common.plotting import fitting_scale
    shifts = [forward.project_directions(th, ph, P.Params.from_named(**base, **{f"{poly}2": 0.02, coef: 1.0})) - m0
              for _, poly, coef, _ in GALLERY]
    scale = min(fitting_scale(m0, d, SIZE) for d in shifts)        # one scale: the panels compare
    fig, axes = plt.subplots(2, 4, figsize=(13, 6.6))
    for ax, (title, poly, coef, what), d in zip(axes.ravel(), GALLERY, shifts):
        ax.quiver(m0[:, 0], m0[:, 1], scale * d[:, 0], scale * d[:, 1], angles="xy", scale_units="xy", scale=1, width=0.004)
        ax.plot(*m0.T, ".", ms=2, color="0.6")
        ax.set_xlim(0, SIZE[0])
        ax.set_ylim(SIZE[1], 0)
        ax.set_aspect("equal")
        ax.set_title(f"{title}\n{what}", fontsize=8.5)
        ax.set_xlabel("u (px)", fontsize=8)
        ax.set_ylabel("v (px)", fontsize=8)
        ax.tick_params(labelsize=7)
    fig.suptitle(f"The asymmetric terms of p23, each alone (its polynomial 0.02·θ³, factor 1; arrows ×{scale:g}, "
                 f"max {max(np.hypot(*d.T).max() for d in shifts):.1f} px):\nΔr moves points along the radius, Δt across it; none twists "
                 "(a constant Δt would be a rotation about the axis, which the pose absorbs)", fontsize=9.5)
    save_figure(fig, path)


def centroid_bias(path, tilt_deg: float = 45.0):
    """Eq. 19: for circles (radius 0.06, spacing 0.25, as Section 5.3) on a board tilted
    ``tilt_deg`` at 0.8 from the camera, the centroid of each circle's image minus the image of
    its centre, over the image (×200) and for the worst circle, zoomed. Returns (RMS, max) px."""
    plt = _plt()
    p = P.Params.from_named(k1=1.0, mu=F_PX, mv=F_PX, u0=SIZE[0] / 2 - 0.5, v0=SIZE[1] / 2 - 0.5)
    R = geometry.rotation_matrix([np.radians(tilt_deg), 0.0, 0.0])
    t = np.array([0.0, 0.0, 0.8])
    g = np.arange(-6, 7) * 0.25
    X0 = np.array([[x, y] for y in g for x in g])
    Xc = np.column_stack([X0, np.zeros(len(X0))]) @ R.T + t
    th, _ = forward.directions(Xc)
    radius = 0.06
    Xb = centroid.boundary_points(X0, radius, 64) @ R.T + t
    keep = np.all(forward.directions(Xb)[0] < np.radians(85), axis=1)
    X0, Xc = X0[keep], Xc[keep]
    project = lambda X: compute.project(X, p)                       # noqa: E731
    centres = project(Xc)
    cents = centroid.centroid_boundary(project, R, t, X0, radius, 64)
    inside = (centres[:, 0] > 0) & (centres[:, 1] > 0) & (centres[:, 0] < SIZE[0]) & (centres[:, 1] < SIZE[1])
    bias = (cents - centres)[inside]
    centres, X0 = centres[inside], X0[inside]
    rms, mx = float(np.sqrt(np.mean(np.sum(bias ** 2, 1)))), float(np.hypot(*bias.T).max())
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 4.8), gridspec_kw={"width_ratios": [1.5, 1]})
    from kbref.compare.common.plotting import vector_panel
    vector_panel(a1, centres, bias, "px", f"centroid − image of the centre\nRMS {rms:.2f} px, max {mx:.2f} px", SIZE)
    for k in range(len(X0)):
        b = project(centroid.boundary_points(X0[k:k + 1], radius, 64)[0] @ R.T + t)
        a1.plot(*np.vstack([b, b[:1]]).T, "-", color="0.75", lw=0.6)
    k = int(np.argmax(np.hypot(*bias.T)))
    b = project(centroid.boundary_points(X0[k:k + 1], radius, 256)[0] @ R.T + t)
    a2.fill(*b.T, color="#dde8f5", ec="C0")
    a2.plot(*centres[k], "x", color="C3", ms=10, mew=2, label="image of the circle's centre")
    a2.plot(*(centres[k] + bias[k]), "o", mfc="none", color="k", ms=9, mew=1.5, label="centroid of the circle's image")
    a2.set_aspect("equal")
    a2.set_ylim(b[:, 1].max() + 2, b[:, 1].min() - 2)
    a2.set_title(f"the worst circle, zoomed: {np.hypot(*bias[k]):.2f} px apart", fontsize=10)
    a2.legend(fontsize=8, loc="lower right")
    a2.set_xlabel("u (px)")
    a2.set_ylabel("v (px)")
    fig.suptitle(f"Why Eq. (19): circles of radius 0.06 m, 0.25 m apart, on a board tilted {tilt_deg:g}° at 0.8 m "
                 f"(equidistance fisheye, f = {F_PX:g} px)", fontsize=10)
    save_figure(fig, path)
    return rms, mx


#: The tutorial's calibration (docs/tutorial.md, section 2): OpenCV's JY left, p9, every sixth view held out.
TUTORIAL_HELD_OUT = ("image_3", "image_9", "image_15", "image_21", "image_27", "image_33")


def tutorial_residuals(path):
    """The residuals of the tutorial's p9 calibration (``kbref residuals``'s figure)."""
    from kbref.compare.common.experiments import load_fixture
    from kbref.evaluation import fitted_views
    from kbref.compare.common.plotting import residual_figure
    from kbref import calibration
    obs = load_fixture("opencv-jy-left")
    train = obs.subset([v.id for v in obs.views if v.id not in TUTORIAL_HELD_OUT])
    cal = calibration.calibrate(train, "p9")
    residual_figure(fitted_views(cal, train), cal, path, "OpenCV JY left, p9 (docs/tutorial.md)")


def residual_patterns(path):
    """What a too-lean model's residuals look like, against the distance from the principal point:
    δ8 (a pinhole with radial and tangential terms, which cannot follow a fisheye) and p9, fitted to
    the tutorial's views of JY left; (a) the RMS |residual| per ring of radius, (b) the mean radial
    component (outwards > 0), where a model too short for the lens leaves a signed wave and a right
    one only noise around 0."""
    plt = _plt()
    from kbref.compare.common.experiments import load_fixture, residuals
    from kbref.evaluation import fitted_views
    from kbref import calibration
    obs = load_fixture("opencv-jy-left")
    train = obs.subset([v.id for v in obs.views if v.id not in TUTORIAL_HELD_OUT])
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for model, colour in (("delta8", "C3"), ("p9", "C0")):
        cal = calibration.calibrate(train, model)
        r, m = residuals(fitted_views(cal, train), cal)
        r, m = np.concatenate(r), np.concatenate(m)
        c = forward.project_directions(np.zeros(1), np.zeros(1), cal.camera)[0] if model != "delta8" else \
            np.array([cal.params["cx"], cal.params["cy"]])
        d = np.hypot(*(m - c).T)
        radial = np.sum(r * (m - c) / d[:, None], axis=1)
        edges = np.linspace(0, d.max() + 1e-9, 13)
        k = np.digitize(d, edges) - 1
        mid = 0.5 * (edges[1:] + edges[:-1])
        ok = np.bincount(k, minlength=12)[:12] >= 5
        rms = np.array([np.sqrt(np.mean(np.hypot(*r[k == i].T) ** 2)) if ok[i] else np.nan for i in range(12)])
        mean = np.array([np.mean(radial[k == i]) if ok[i] else np.nan for i in range(12)])
        label = f"{model} (RMS {cal.rms_px:.3f} px)"
        a1.plot(mid, rms, "o-", color=colour, label=label)
        a2.plot(mid, mean, "o-", color=colour, label=label)
    a2.axhline(0, color="0.5", lw=0.8)
    a1.set_title("(a) RMS |residual| per ring", fontsize=10)
    a2.set_title("(b) mean radial component (outwards > 0)", fontsize=10)
    for ax in (a1, a2):
        ax.set_xlabel("distance from the principal point (px)")
        ax.set_ylabel("px")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    fig.suptitle("Residuals of a model too lean for the lens (δ8) and of one that fits (p9): OpenCV JY left, "
                 f"the tutorial's {len(train.views)} views", fontsize=10)
    save_figure(fig, path)


FIGURES = {"fig1b.png": fig1b, "pipeline.png": pipeline, "asymmetric_gallery.png": asymmetric_gallery,
           "centroid_bias.png": centroid_bias, "tutorial_residuals.png": tutorial_residuals,
           "residual_patterns.png": residual_patterns}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m kbref.compare.docs_figures", description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=DOCS_FIGURES, help="folder (default docs/figures)")
    a = ap.parse_args(argv)
    for name, fn in FIGURES.items():
        out = fn(a.out / name)
        print(f"wrote {a.out / name}" + (f" (RMS {out[0]:.3f} px, max {out[1]:.3f} px)" if out else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
