"""The scene of Section 5.3, shared by its reproduction (compare/paper/fig6.py) and the uncertainty
study (compare/studies/uncertainty_mc.py): the true camera, the target and the 12 views.

Paper: Section 5.3 ("a synthetic fish-eye camera", a planar grid of circles, 12 views); the views
and the truth (kbref's p23 of JY left scaled to 640 × 480) are NOT IN PAPER, as stated in fig6.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from kbref import geometry, params as P, radial, synthetic

from .experiments import ROOT

TRUTH_FILE = ROOT / "fixtures" / "synthetic" / "section53_truth.json"
IMAGE_SIZE = (640, 480)
GRID = (12, 8)
SPACING = 0.25
RADIUS = 0.06
THETA_LIMIT = np.radians(90.0)           # circles must lie wholly inside this field to be rendered as visible


def load_truth(path: Path = TRUTH_FILE):
    """(Params, θ-range of the back-projection) of the Section 5.3 truth."""
    from kbref.io import load_json
    d = load_json(path)
    p = P.Params.from_dict(d["params"])
    return p, float(radial.stationary_theta(p.k))


def target():
    """Circle centres (M, 3) on the plane Z = 0, row-major over GRID."""
    return synthetic.grid_target(*GRID, SPACING)


def poses(distance: float = 1.1):
    """The 12 views: (w, t) with the plane's centre in direction (θc, φc) at ``distance`` and the
    plane turned by τ about an in-plane axis at angle α from facing the camera. NOT IN PAPER."""
    spec = [(0, 0, 0, 0), (0, 0, 35, 90),
            (40, 0, 25, 90), (40, 90, 25, 0), (40, 180, 25, 90), (40, 270, 25, 0),
            (65, 45, 30, 135), (65, 135, 30, 45), (65, 225, 30, 135), (65, 315, 30, 45),
            (70, 0, 30, 90), (70, 180, 30, 90)]
    out = []
    for thc, phc, tau, axis in np.radians(spec):
        c = distance * np.array([np.sin(thc) * np.cos(phc), np.sin(thc) * np.sin(phc), np.cos(thc)])
        z = c / np.linalg.norm(c)                   # the plane's +Z points away from the camera
        x = np.cross([0.0, 1.0, 0.0], z)
        x /= np.linalg.norm(x)
        R0 = np.column_stack([x, np.cross(z, x), z])
        R = R0 @ geometry.rotation_matrix(tau * np.array([np.cos(axis), np.sin(axis), 0.0]))
        out.append((geometry.rotation_vector(R), c))
    return out
