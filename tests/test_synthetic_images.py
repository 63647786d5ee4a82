"""Section 5.3 building blocks: the circle renderer and the centroid detector."""
import numpy as np

from reference import centroid as C
from reference import delta8, synthetic


def _pinhole(f=400.0, cx=159.5, cy=119.5):
    v = np.array([f, f, cx, cy, 0, 0, 0, 0])

    def unproject(uv):
        r = np.column_stack([(uv[:, 0] - cx) / f, (uv[:, 1] - cy) / f, np.ones(len(uv))])
        return r / np.linalg.norm(r, axis=1, keepdims=True)
    return v, unproject


def test_fronto_parallel_circle_under_a_pinhole_is_an_exact_disc():
    # analytic case: the image of a fronto-parallel circle (radius R at depth Z) under a pinhole
    # is a disc of radius f·R/Z centred at the projected centre; area π(fR/Z)², centroid exact
    v, unproject = _pinhole()
    R, t = np.eye(3), np.array([0.0, 0.0, 2.0])
    centres = np.array([[0.1, 0.05]])
    frac = synthetic.render_circles(unproject, R, t, centres, 0.06, (320, 240), supersample=16)
    r_px = 400.0 * 0.06 / 2.0
    assert abs(frac.sum() - np.pi * r_px ** 2) < 1e-3 * np.pi * r_px ** 2
    vv, uu = np.mgrid[0:240, 0:320]
    c = np.array([(frac * uu).sum(), (frac * vv).sum()]) / frac.sum()
    centre = delta8.project(np.array([[0.1, 0.05, 2.0]]), v)[0]
    assert np.abs(c - centre).max() < 2e-3


def test_detector_recovers_eq19_centroids_of_tilted_circles():
    # no blur, no noise: the area-weighted centroid of the rendered pixels must match the
    # centroid of the projected circle (Eq. 19) — which differs from the projected centre
    v, unproject = _pinhole()
    from reference.geometry import rotation_matrix
    R = rotation_matrix(np.array([0.6, -0.3, 0.1]))
    t = np.array([0.0, 0.0, 1.5])
    centres = np.array([[x, y] for x in (-0.15, 0.0, 0.15) for y in (-0.1, 0.1)])
    frac = synthetic.render_circles(unproject, R, t, centres, 0.03, (320, 240), supersample=16)
    img = 5 + 175 * frac                                   # gray levels of Section 5.3, unquantised
    det, _ = synthetic.detect_centroids(img, threshold=5.0 + 1e-9, background=5.0)
    truth = C.centroid_boundary(lambda X: delta8.project(X, v), R, t, centres, 0.03, K=256)
    centre = delta8.project(np.column_stack([centres, np.zeros(len(centres))]) @ R.T + t, v)
    d = np.linalg.norm(det[:, None] - truth[None], axis=2).min(axis=1)
    assert len(det) == len(centres) and d.max() < 5e-3
    assert np.linalg.norm(truth - centre, axis=1).max() > 0.05        # the bias is real
