"""Figure helpers: figures are written through kbref's one writer (kbref.io.open_output)."""
from __future__ import annotations

from pathlib import Path

from kbref.io import open_output


#: Every figure saved in this process and what ``legibility`` found on it: {path: [problems]}
#: (make tables writes it to results/figure_checks.md).
CHECKED: dict = {}


def legibility(fig) -> list[str]:
    """What a reader would trip over, checked on the laid-out figure (NOT IN PAPER; issue #32):
    an axes with data but no x or y label (image panels, with an aspect of 1 and no ticks labelled,
    excepted); a title or suptitle that leaves the canvas; a legend that leaves the canvas or covers
    the axes' tick labels. Returns one line per problem."""
    out = []
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    canvas = fig.bbox

    def outside(bb):
        return bb.x0 < canvas.x0 - 1 or bb.y0 < canvas.y0 - 1 or bb.x1 > canvas.x1 + 1 or bb.y1 > canvas.y1 + 1

    if fig._suptitle is not None and fig._suptitle.get_text() and outside(fig._suptitle.get_window_extent(r)):
        out.append(f"the title {fig._suptitle.get_text()[:40]!r} leaves the canvas")
    def labelled(ax, which):
        """The axis has a label, or shares its scale with an axes that has one (subplots(sharey=True))."""
        group = ax.get_shared_x_axes() if which == "x" else ax.get_shared_y_axes()
        return any((a.get_xlabel() if which == "x" else a.get_ylabel()) for a in group.get_siblings(ax))

    for k, ax in enumerate(fig.axes):
        if not ax.get_visible() or not ax.axison or ax.get_label() == "<colorbar>":
            continue
        name = (ax.get_title() or f"axes {k}").split("\n")[0]
        has_data = bool(ax.lines or ax.collections or ax.patches or ax.images)
        if has_data and not ax.images:
            if not labelled(ax, "x"):
                out.append(f"{name!r}: no x-axis label")
            if not labelled(ax, "y"):
                out.append(f"{name!r}: no y-axis label")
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


def vector_panel(ax, at, vec, scale: float, unit: str, title: str) -> None:
    """A quiver panel: vectors ``vec`` (N, 2) drawn ×``scale`` at points ``at`` (N, 2), the image's
    v axis downwards, equal aspect, with a key arrow whose length is stated in ``unit``."""
    import numpy as np
    size = float(np.percentile(np.hypot(*np.asarray(vec).T), 90)) if len(vec) else 0.0
    key = float(f"{size:.1g}") if size > 0 else 1.0
    q = ax.quiver(at[:, 0], at[:, 1], scale * vec[:, 0], scale * vec[:, 1], angles="xy", scale_units="xy",
                  scale=1, width=0.002)
    ax.quiverkey(q, 0.80, 1.02, scale * key, f"{key:g} {unit}", labelpos="E", coordinates="axes")
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=10, pad=18)


def distortion_figure(path: Path, obs, cal, uv, suptitle: str, size=(18, 5.4)) -> None:
    """Figs. 3 and 5: at pixels ``uv`` of a p23 calibration ``cal`` of ``obs``, (a) the paper's
    asymmetric distortion Δr u_r + Δt u_φ, (b) the residuals at the control points, (c) kbref's
    extra panel, the part its best p9 fit cannot absorb (errata E6, E7). Vectors ×150, pixels."""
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
    vector_panel(axes[0], uv, shift, 150, "px", f"(a) asymmetric distortion Δr u_r + Δt u_φ of p23\n"
                                                f"(max {np.hypot(*shift.T).max():.3f} px)")
    vector_panel(axes[1], m, r, 150, "px", f"(b) residuals (p23, RMS {cal.rms_px:.3f} px)")
    vector_panel(axes[2], uv, extra, 150, "px", f"(c) kbref's extra: p23 beyond its best p9 fit\n"
                                                f"(max {np.hypot(*extra.T).max():.3f} px; not in the paper)")
    for ax in axes:
        ax.set_xlim(0, W)
        ax.set_ylim(H, 0)
        ax.set_xlabel("u (px)")
        ax.set_ylabel("v (px)")
    fig.suptitle(suptitle)
    save_figure(fig, path)


def residual_figure(obs, cal, path, title: str, scale: float = 100.0) -> None:
    """The residual vectors (measured − modelled, px) of every point of ``obs`` (the views the
    calibration ``cal`` was fitted to, in its pose order) drawn ×``scale`` over the image, the
    data's θ range and the model's θmax in the title: ``kbref residuals`` and ``kbref compare``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from .experiments import residuals
    r, pred = residuals(obs, cal)
    m, rr = np.concatenate(pred), np.concatenate(r)
    fig, ax = plt.subplots(figsize=(8, 5.6))
    vector_panel(ax, m, rr, scale, "px", f"{title}\nresiduals ×{scale:g} (RMS {cal.rms_px:.3f} px); data reach θ = "
                 f"{np.degrees(cal.theta_data_max or 0):.1f}°, the model claims θmax = "
                 f"{np.degrees(cal.theta_max or np.pi):.1f}°")
    W, H = obs.image_size
    ax.set_xlim(0, W)
    ax.set_ylim(H, 0)
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    save_figure(fig, path)
