"""Figure helpers: figures are written through kbref's one writer (kbref.io.open_output)."""
from __future__ import annotations

from pathlib import Path

from kbref.io import open_output


def save_figure(fig, path: Path, dpi: int = 110) -> None:
    """Lay out and save a figure as PNG through the one writer (atomic, folders created), then
    close it."""
    import matplotlib.pyplot as plt
    try:
        fig.tight_layout()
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
    axes[0].set_ylabel("v (px)")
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
