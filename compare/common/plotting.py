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
