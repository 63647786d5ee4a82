"""Figure helpers: a fixed style and atomic PNG writes."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path


def save_figure(fig, path: Path, dpi: int = 110) -> None:
    """Save through a temporary file, then rename (no half-written PNG)."""
    import matplotlib.pyplot as plt
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".png", dir=path.parent)
    os.close(fd)
    try:
        fig.tight_layout()
        fig.savefig(tmp, dpi=dpi)
        os.replace(tmp, path)
    finally:
        plt.close(fig)
        if os.path.exists(tmp):
            os.unlink(tmp)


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
