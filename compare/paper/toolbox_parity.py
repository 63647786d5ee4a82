"""The parity table against the authors' toolbox (golden files run under Octave): for each
golden output, the largest difference to kbref and the README's tolerance, and where the
toolbox departs from the paper, what kbref does. Writes results/toolbox_parity.md."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from kbref import compute
from kbref import backward, centroid as C, fits, forward, radial, vectors
from kbref.io import atomic_write_text

from kbref import conversions as cv
from ..peers.octave_toolbox import GOLDEN

NAMES = ["conv9", "conv23", "fish6", "fish9", "fish23"]


def _g(name):
    return np.loadtxt(GOLDEN / name, comments="#", ndmin=2)


def write(results: Path, log=print) -> dict:
    rows = []
    for n in NAMES:
        p = cv.params_from_toolbox(_g(f"param_{n}.txt")[0])
        g = _g(f"forwardproj_{n}.txt")
        e = np.abs(forward.project_directions(g[:, 0], g[:, 1], p) - cv.pixels_from_toolbox(g[:, 2:4])).max()
        rows.append((f"forwardproj_{n}", f"{e:.1e} px", "1e-9 px"))
        g = _g(f"backproject_{n}.txt")
        ok = g[:, -1] == 0
        tm = np.radians(110) if n.startswith("fish") else radial.stationary_theta(p.k)
        th, ph = compute.backproject(cv.pixels_from_toolbox(g[ok][:, 1:3]), p, tm)
        e = vectors.ray_angle(np.stack([th, ph], -1), g[ok][:, 3:5]).max()
        note = f" ({int((~ok).sum())} toolbox artefact row(s) left out: kbref gives θ = 0 at the principal point, as the paper)" if (~ok).any() else ""
        rows.append((f"backproject_{n}", f"{e:.1e} rad{note}", "1e-10 rad"))
        gc = _g(f"centroid_{n}.txt")
        poses = _g("centroid_poses_" + ("fish" if n.startswith("fish") else "conv") + ".txt")
        ec = 0.0
        for pose in poses:
            r = gc[gc[:, 0] == pose[0]]
            pj = lambda Xc: compute.project(Xc, p, jacobians=True)[:2]  # noqa: E731
            c8 = C.centroid_area(pj, pose[4:13].reshape(3, 3), pose[13:16], r[:, 1:3], 60.0, 8)
            ec = max(ec, np.abs(c8 - cv.pixels_from_toolbox(r[:, 5:7])).max())
        rows.append((f"centroid_{n} (same 25×25 Simpson 3/8 rule)", f"{ec:.1e} px", "1e-9 px"))
    md = ["# Parity with the authors' toolbox (golden outputs run under GNU Octave 7.3)", "",
          "| golden file | largest difference to kbref | README tolerance |", "|---|---|---|"]
    md += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    md += ["", "Where the toolbox and the paper differ, kbref follows the paper (docs/errata.md E4): at the principal "
           "point the toolbox returns θ = √(−k1/k2) for p6 with k2 < 0 and NaN for p23; kbref returns θ = 0. "
           "Calibrations are compared through projected pixels (tests/test_toolbox_calibration.py): the 9-parameter "
           "point fit reaches the toolbox's RMS to 1e-6 px, and kbref's 23-parameter circle fit a lower RMS than "
           "the toolbox's stage 2."]
    atomic_write_text(results / "toolbox_parity.md", "\n".join(md) + "\n")
    log(f"  toolbox parity: {len(rows)} golden files compared")
    return {}
