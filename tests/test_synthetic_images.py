"""Section 5.3 building blocks: the circle renderer and the centroid detector."""
import numpy as np

from kbref import compute
from kbref import centroid as C
from kbref import delta8, synthetic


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
    from kbref.geometry import rotation_matrix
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


def _fisheye_scene():
    from kbref import backward, forward, geometry, params as P, vectors
    p, tm = vectors.lens_params("fisheye180", "p23")
    p = P.Params(p.vector * np.where(np.isin(np.arange(23), [P.INDEX[n] for n in ("mu", "mv", "u0", "v0")]), 0.25, 1))

    def unproject(uv):
        th, ph = compute.backproject(uv, p, tm, exact=True)
        return backward.ray(th, ph)

    def valid(uv):          # inside the circular image of the field θ < θmax
        from kbref import radial
        return np.hypot(*forward.affine_inverse(uv, p).T) < 0.98 * radial.r_of_theta(tm, p.k)
    R = geometry.rotation_matrix(np.array([0.7, 0.2, 0.0]))
    t = np.array([0.1, -0.05, 0.35])
    return p, tm, unproject, valid, R, t


def test_bilinear_subsamples_match_exact_backprojection():
    # the renderer places sub-pixels by bilinear interpolation between exactly back-projected
    # pixel corners (with a straight-edge partial cover); the reference back-projects every
    # sub-pixel exactly (64² per edge pixel). Their area centroids must agree far below the
    # 0.04 px zero-noise measurement error of Section 5.3 (results/fig6.md)
    from scipy import ndimage
    p, tm, unproject, valid, R, t = _fisheye_scene()
    centres = np.array([[0.0, 0.0], [0.1, 0.04], [-0.08, 0.09]])
    size = (int(round(p.u0 * 2 + 1)), int(round(p.v0 * 2 + 1)))
    fa = synthetic.render_circles(unproject, R, t, centres, 0.03, size, supersample=16, valid=valid)
    fb = synthetic.render_circles(unproject, R, t, centres, 0.03, size, supersample=64, valid=valid,
                                  exact_subsamples=True)
    lab, n = ndimage.label(fb > 0, structure=np.ones((3, 3)))
    assert n == 3
    ca = np.array(ndimage.center_of_mass(fa, lab, range(1, n + 1)))
    cb = np.array(ndimage.center_of_mass(fb, lab, range(1, n + 1)))
    assert np.abs(ca - cb).max() < 3e-3
    assert abs(fa.sum() - fb.sum()) < 1e-3 * fb.sum()


def test_detector_drops_circles_cut_by_the_border():
    img = np.full((60, 80), 5.0)
    vv, uu = np.mgrid[0:60, 0:80]
    img[(uu - 40) ** 2 + (vv - 30) ** 2 < 64] = 180       # whole disc at (40, 30)
    img[(uu - 2) ** 2 + (vv - 30) ** 2 < 64] = 180        # disc cut by the left border
    det, _ = synthetic.detect_centroids(img, 92.5)
    assert len(det) == 2
    det, _ = synthetic.detect_centroids(img, 92.5, drop_border=True)
    assert len(det) == 1 and np.allclose(det[0], [40, 30])


def test_mark_points_are_four_distinct_extremes():
    # a 12 × 8 grid seen whole: the four corners; a diagonal strip: still four distinct circles
    assert sorted(synthetic.mark_points(np.arange(96), (12, 8))) == [0, 11, 84, 95]
    strip = [j * 12 + j for j in range(8)] + [j * 12 + j + 1 for j in range(8)]
    m = synthetic.mark_points(strip, (12, 8))
    assert len(set(m)) == 4 and set(m) <= set(strip)
