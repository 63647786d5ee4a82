"""Figure helpers: figures are written through kbref's one writer (kbref.io.open_output)."""
from __future__ import annotations

from pathlib import Path

from kbref.io import open_output


#: Every figure saved in this process and what ``legibility`` found on it: {path: [problems]}
#: (make tables writes it to results/figure_checks.md).
CHECKED: dict = {}


def _extent(t, ax, renderer):
    """A text's box on the canvas; a 3-D text (mpl_toolkits' Text3D) is measured as a 2-D copy at
    the place its axes' projection draws it (its own position stays the 3-D one between draws)."""
    from matplotlib.text import Text
    from mpl_toolkits.mplot3d import art3d, proj3d
    if isinstance(t, art3d.Text3D) and ax is not None:
        x, y, _ = proj3d.proj_transform(*t.get_position_3d(), ax.get_proj())
        twin = Text(x, y, t.get_text(), fontproperties=t.get_fontproperties(), ha=t.get_horizontalalignment(),
                    va=t.get_verticalalignment(), rotation=t.get_rotation(), transform=ax.transData)
        twin.set_figure(ax.figure)
        return twin.get_window_extent(renderer)
    return t.get_window_extent(renderer)


def _quiver_problems(ax) -> list[str]:
    """Arrows (a quiver in data units) drawn from inside the axes whose tips leave them, and arrows longer than the
    spacing of their bases (the 90th percentile against the median distance to the nearest base):
    a tangle no reader can follow."""
    import numpy as np
    from matplotlib.quiver import Quiver
    from scipy.spatial import cKDTree
    out = []
    for q in ax.collections:
        if not isinstance(q, Quiver) or q.scale_units != "xy" or q.N == 0:
            continue
        base = np.column_stack([q.X, q.Y])
        vec = np.column_stack([q.U, q.V]) / (q.scale or 1.0)
        tips = base + vec
        (x0, x1), (y0, y1) = sorted(ax.get_xlim()), sorted(ax.get_ylim())
        inside = lambda z: (z[:, 0] >= x0) & (z[:, 0] <= x1) & (z[:, 1] >= y0) & (z[:, 1] <= y1)   # noqa: E731
        off = int(np.sum(inside(base) & ~inside(tips)))                # drawn from inside, ending outside
        if off:
            out.append(f"{off} arrow(s) leave the axes")
        length = np.hypot(*vec.T)
        if q.N >= 2 and np.any(length > 0):
            spacing = float(np.median(cKDTree(base).query(base, k=2)[0][:, 1]))
            if np.percentile(length, 90) > spacing:
                out.append(f"arrows longer than their spacing ({np.percentile(length, 90):.3g} against {spacing:.3g}): a tangle")
    return out


def legibility(fig) -> list[str]:
    """What a reader would trip over, checked on the laid-out figure (NOT IN PAPER; issue #32):
    an axes with data but no x or y label (an image panel too, unless its axes are off); a title,
    suptitle or text that leaves the canvas; a legend that leaves the canvas or covers the axes'
    tick labels; arrows that leave their axes or are longer than their spacing. Returns one line per
    problem."""
    out = []
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    canvas = fig.bbox

    def outside(bb):
        return bb.x0 < canvas.x0 - 1 or bb.y0 < canvas.y0 - 1 or bb.x1 > canvas.x1 + 1 or bb.y1 > canvas.y1 + 1

    if fig._suptitle is not None and fig._suptitle.get_text() and outside(fig._suptitle.get_window_extent(r)):
        out.append(f"the title {fig._suptitle.get_text()[:40]!r} leaves the canvas")
    labels = [(ax, t) for ax in fig.axes if ax.axison for t in (ax.xaxis.label, ax.yaxis.label)]
    for ax_, t in [(ax, t) for ax in fig.axes for t in ax.texts] + [(None, t) for t in fig.texts] + labels:
        if t.get_visible() and t.get_text().strip() and outside(_extent(t, ax_, r)):
            out.append(f"the text {t.get_text()[:40]!r} leaves the canvas")
    def labelled(ax, which):
        """The axis has a label, or shares its scale with an axes that has one (subplots(sharey=True))."""
        group = ax.get_shared_x_axes() if which == "x" else ax.get_shared_y_axes()
        return any((a.get_xlabel() if which == "x" else a.get_ylabel()) for a in group.get_siblings(ax))

    for k, ax in enumerate(fig.axes):
        if not ax.get_visible() or not ax.axison or ax.get_label() == "<colorbar>":
            continue
        name = (ax.get_title() or f"axes {k}").split("\n")[0]
        has_data = bool(ax.lines or ax.collections or ax.patches or ax.images)
        if has_data:
            if not labelled(ax, "x"):
                out.append(f"{name!r}: no x-axis label")
            if not labelled(ax, "y"):
                out.append(f"{name!r}: no y-axis label")
        out += [f"{name!r}: {problem}" for problem in _quiver_problems(ax)]
        t = ax.title
        if t.get_text() and outside(t.get_window_extent(r)):
            out.append(f"{name!r}: its title leaves the canvas")
        leg = ax.get_legend()
        if leg is not None:
            lb = leg.get_window_extent(r)
            if outside(lb):
                out.append(f"{name!r}: its legend leaves the canvas")
            for lab in ax.get_xticklabels() + ax.get_yticklabels():
                if lab.get_text() and lab.get_visible() and lb.overlaps(lab.get_window_extent(r)):
                    out.append(f"{name!r}: its legend covers the tick label {lab.get_text()!r}")
                    break
    return out


def save_figure(fig, path: Path, dpi: int = 110) -> None:
    """Lay out and save a figure as PNG through the one writer (atomic, folders created), then
    close it; what ``legibility`` finds is kept in ``CHECKED``."""
    import matplotlib.pyplot as plt
    try:
        fig.tight_layout()
        CHECKED[str(path)] = legibility(fig)
        with open_output(Path(path), binary=True, create_parents=True) as f:
            fig.savefig(f, dpi=dpi, format="png")
    finally:
        plt.close(fig)


#: ``vector_panel``: the arrows drawn are at most this share of the spacing between their bases
#: (the 90th percentile of the lengths), so neighbours do not cross.
ARROW_FILL = 0.8


def fitting_scale(at, vec, limits, fill: float = ARROW_FILL) -> float:
    """The scale of a quiver plot of ``vec`` (N, 2) at ``at`` (N, 2) inside ``limits`` (W, H): the
    largest 1, 2 or 5 × 10^k under which the 90th percentile of the arrows is at most ``fill`` of
    the median distance between neighbouring bases and no arrow drawn from inside [0, W] × [0, H]
    ends outside it (bases outside are not drawn inside anyway); 1 when there is nothing to scale.
    NOT IN PAPER (the paper draws its Figs. 3 and 5 ×150; kbref says its scale per panel)."""
    import math
    import numpy as np
    from scipy.spatial import cKDTree
    at, vec = np.asarray(at, float), np.asarray(vec, float)
    length = np.hypot(*vec.T)
    if len(at) < 2 or not np.any(length > 0):
        return 1.0
    spacing = float(np.median(cKDTree(at).query(at, k=2)[0][:, 1]))
    best = fill * spacing / float(np.percentile(length[length > 0], 90))
    W, H = limits
    inside = (at[:, 0] >= 0) & (at[:, 0] <= W) & (at[:, 1] >= 0) & (at[:, 1] <= H)
    for d, hi in ((0, W), (1, H)):                                  # every tip of a base inside stays inside
        c, x = vec[inside, d], at[inside, d]
        room = np.full(c.shape, np.inf)
        room[c > 0] = (hi - x[c > 0]) / c[c > 0]
        room[c < 0] = x[c < 0] / -c[c < 0]
        best = min(best, float(np.min(room, initial=np.inf)))
    if not best > 0:
        return 1.0
    e = math.floor(math.log10(best))
    return max(m * 10.0 ** e for m in (1, 2, 5) if m * 10.0 ** e <= best)


def vector_panel(ax, at, vec, unit: str, title: str, limits, scale: float | None = None) -> float:
    """A quiver panel over an image of size ``limits`` (W, H): vectors ``vec`` (N, 2) drawn ×scale
    at points ``at`` (N, 2) — by default ``fitting_scale``'s, stated in the title — the v axis
    downwards, equal aspect, axes labelled, a key arrow whose length is stated in ``unit``.
    Returns the scale."""
    import numpy as np
    vec = np.asarray(vec, float)
    scale = fitting_scale(at, vec, limits) if scale is None else scale
    size = float(np.percentile(np.hypot(*vec.T), 90)) if len(vec) else 0.0
    key = float(f"{size:.1g}") if size > 0 else 1.0
    q = ax.quiver(at[:, 0], at[:, 1], scale * vec[:, 0], scale * vec[:, 1], angles="xy", scale_units="xy",
                  scale=1, width=0.002)
    ax.quiverkey(q, 0.80, 1.02, scale * key, f"{key:g} {unit}", labelpos="E", coordinates="axes")
    ax.set_aspect("equal")
    head, _, rest = title.partition("\n")
    ax.set_title(f"{head}, ×{scale:g}" + (f"\n{rest}" if rest else ""), fontsize=10, pad=18)
    W, H = limits
    ax.set_xlim(0, W)
    ax.set_ylim(H, 0)
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    return scale


def distortion_figure(path: Path, obs, cal, uv, suptitle: str, size=(18, 5.4)) -> None:
    """Figs. 3 and 5: at pixels ``uv`` of a p23 calibration ``cal`` of ``obs``, (a) the paper's
    asymmetric distortion Δr u_r + Δt u_φ, (b) the residuals at the control points, as the mean of
    each image cell (``binned_means``; the paper draws every point's), (c) kbref's
    extra panel, the part its best p9 fit cannot absorb (errata E6, E7). Pixels; each panel's
    vectors scaled to fit its points (``fitting_scale``; the paper: ×150)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from .experiments import asymmetric_shift_px, beyond_p9, residuals
    p = cal.camera
    W, H = obs.image_size
    shift = asymmetric_shift_px(p, uv, cal.theta_max)
    extra = beyond_p9(p, uv, cal.theta_max)
    res, pred = residuals(obs, cal)
    m, r = np.concatenate(pred), np.concatenate(res)
    fig, axes = plt.subplots(1, 3, figsize=size)
    vector_panel(axes[0], uv, shift, "px", f"(a) asymmetric distortion Δr u_r + Δt u_φ of p23\n"
                                           f"(max {np.hypot(*shift.T).max():.3f} px)", (W, H))
    at, mean, _ = binned_means(m, r, (W, H))
    vector_panel(axes[1], at, mean, "px", f"(b) residuals (p23, RMS {cal.rms_px:.3f} px)\nmean per {RESIDUAL_CELL_PX}-px cell",
                 (W, H))
    vector_panel(axes[2], uv, extra, "px", f"(c) kbref's extra: p23 beyond its best p9 fit\n"
                                           f"(max {np.hypot(*extra.T).max():.3f} px; not in the paper)", (W, H))
    fig.suptitle(suptitle + " (vectors scaled per panel to fit; the paper: ×150)")
    save_figure(fig, path)


#: ``residual_figure``: the image is cut into cells of about this many pixels a side for the mean
#: residual (enough points per cell that a systematic pattern shows through the noise).
RESIDUAL_CELL_PX = 64
#: ... and a cell's mean is drawn only when it holds at least this many points.
RESIDUAL_CELL_MIN_POINTS = 3


def binned_means(m, r, size, cell: float = RESIDUAL_CELL_PX, min_points: int = RESIDUAL_CELL_MIN_POINTS):
    """Mean residual per image cell: (cell centres (K, 2), means (K, 2), counts (K,)) over the
    cells holding at least ``min_points`` of the points ``m`` (N, 2) with residuals ``r`` (N, 2)."""
    import numpy as np
    W, H = size
    nx, ny = max(1, round(W / cell)), max(1, round(H / cell))
    ix = np.clip((m[:, 0] / W * nx).astype(int), 0, nx - 1)
    iy = np.clip((m[:, 1] / H * ny).astype(int), 0, ny - 1)
    k = iy * nx + ix
    n = np.bincount(k, minlength=nx * ny)
    sums = np.stack([np.bincount(k, r[:, d], minlength=nx * ny) for d in (0, 1)], -1)
    ok = n >= min_points
    cx, cy = np.meshgrid((np.arange(nx) + 0.5) * W / nx, (np.arange(ny) + 0.5) * H / ny)
    centres = np.stack([cx.ravel(), cy.ravel()], -1)
    return centres[ok], sums[ok] / n[ok, None], n[ok]


def residual_figure(obs, cal, path, title: str, scale: float | None = None) -> None:
    """The residuals (measured − modelled, px) of every point of ``obs`` (the views the calibration
    ``cal`` was fitted to, in its pose order), in two panels: (a) the mean residual of each image
    cell (``binned_means``), drawn ×``scale`` (default ``fitting_scale``'s: neighbours apart, tips
    inside), where a too-lean model shows as a pattern; (b) every point's |residual| as a colour,
    where single bad points and views show. The data's θ range and the model's θmax in the title:
    ``kbref residuals`` and ``kbref compare``. NOT IN PAPER (its Figs. 3(b), 5(b) draw every point's
    vector, a tangle at a readable scale once views overlap)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from .experiments import residuals
    r, pred = residuals(obs, cal)
    m, rr = np.concatenate(pred), np.concatenate(r)
    W, H = obs.image_size
    aspect = min(max(H / W, 0.25), 2.0)        # image-shaped panels, within bounds (an image may be 1 × 100000 px)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(13, 5.2 * aspect + 2.0))
    at, mean, _ = binned_means(m, rr, (W, H))
    why = "(a pattern here is model error)" if len(at) else f"(no cell holds {RESIDUAL_CELL_MIN_POINTS} points: too few to average, see (b))"
    vector_panel(a1, at, mean, "px", f"(a) mean residual per {RESIDUAL_CELL_PX}-px cell\n{why}", (W, H), scale)
    mag = np.hypot(*rr.T)
    sc = a2.scatter(m[:, 0], m[:, 1], c=mag, s=4, cmap="viridis", vmin=0, vmax=float(np.percentile(mag, 99)))
    a2.set_xlim(0, W)
    a2.set_ylim(H, 0)
    a2.set_aspect("equal")
    a2.set_xlabel("u (px)")
    a2.set_ylabel("v (px)")
    a2.set_title(f"(b) |residual| of every point\n(colours up to the 99th percentile, {np.percentile(mag, 99):.2g} px)",
                 fontsize=10, pad=18)
    fig.colorbar(sc, ax=a2, label="|residual| (px)", shrink=0.8, extend="max")    # the top 1 %: the arrow's colour
    fig.suptitle(f"{title}: RMS {cal.rms_px:.3f} px over {len(m)} points; the data reach θ = "
                 f"{np.degrees(cal.theta_data_max or 0):.1f}°, the model claims θmax = {np.degrees(cal.theta_max or np.pi):.1f}°",
                 fontsize=10)
    save_figure(fig, path)
