"""Adapter: mrcal (Debian python3-mrcal 2.2).

The contract of compare/peers/base.py: ``name``, ``version()``, ``supports``, ``project``,
``unproject``, ``calibrate(obs, …)`` → ``PeerFit`` (and ``calibrate_board`` for planar grids). mrcal has no Kannala–Brandt model; δ8 is exactly
``LENSMODEL_OPENCV4`` (fx, fy, cx, cy, k1, k2, p1, p2). Calibrations use mrcal's
*point* observations with every target point fixed and one camera pose per view (the
structure-from-motion form of ``mrcal.optimize``), so any target — partial boards,
Heikkilä's two planes — is accepted. The RMS reported is recomputed here, per point, from
the returned parameters (mrcal's own figure counts its range penalty as a third residual).
"""
from __future__ import annotations

import numpy as np

from kbref import compute, conversions
from kbref.errors import InputError, KbrefError

from .base import PeerFit, PeerUnavailable


def _mrcal():
    try:
        import mrcal
    except ImportError as e:            # not Debian's python, or the package is missing
        raise PeerUnavailable(f"mrcal is not importable here ({e}); run `make setup`") from None
    return mrcal


class Mrcal:
    name = "mrcal"

    @staticmethod
    def version() -> str:
        import subprocess
        out = subprocess.run(["dpkg-query", "-W", "-f=${Version}", "python3-mrcal"], capture_output=True, text=True)
        return out.stdout.strip() or "unknown"

    @staticmethod
    def supports(lensmodel: str, X=None):
        if X is not None and "SPLINED" not in lensmodel and np.any(np.asarray(X)[..., 2] <= 0):
            return False, f"{lensmodel} is a pinhole-based model: no rays at or beyond 90°"
        return True, ""

    @staticmethod
    def project(lensmodel: str, intrinsics, X) -> np.ndarray:
        mrcal = _mrcal()
        return mrcal.project(np.ascontiguousarray(X, float), lensmodel, np.asarray(intrinsics, float))

    @staticmethod
    def unproject(lensmodel: str, intrinsics, uv) -> np.ndarray:
        mrcal = _mrcal()
        from kbref.io import signals_held
        with signals_held():                        # mrcal's iterative unprojection swaps SIGINT's handler
            return mrcal.unproject(np.ascontiguousarray(uv, float), lensmodel, np.asarray(intrinsics, float),
                                   normalize=True)

    @staticmethod
    def calibrate(obs, lensmodel: str, intrinsics0, poses0, regularization: bool = False,
                  outlier_rejection: bool = False, fix_intrinsics: bool = False) -> PeerFit:
        """Calibrate with ``mrcal.optimize`` from a seed (intrinsics0, poses0 = [(w, t)…]).
        ``fix_intrinsics=True`` fits only the poses (the held-out protocol).

        Returns a PeerFit (``peer_rms_px``: mrcal's own figure, for the record;
        ``extra["outliers"]``: indices of the points its outlier rejection dropped).
        """
        mrcal = _mrcal()
        # the target points of all views, deduplicated, in the target (reference) frame
        allX = np.concatenate([v.object_points for v in obs.views])
        uniq, inverse = np.unique(allX, axis=0, return_inverse=True)
        offsets = np.cumsum([0] + [len(v.object_points) for v in obs.views])
        obs_pt, idx = [], []
        for j, v in enumerate(obs.views):
            for k in range(len(v.image_points)):
                obs_pt.append([v.image_points[k, 0], v.image_points[k, 1], 1.0])
                idx.append([inverse[offsets[j] + k], 0, j])
        intr = np.array(intrinsics0, float)[None, :].copy()
        extr = np.array([np.concatenate([w, t]) for w, t in poses0], float)
        pts = uniq.copy()
        obs_pt = np.array(obs_pt, float)
        idx = np.array(idx, np.int32)
        d = np.linalg.norm([t for _, t in poses0], axis=1)
        from kbref.io import signals_held
        try:
            # held: mrcal's optimiser puts its own SIGINT handler in place while it runs, and a Ctrl-C
            # then ended the whole process by the default action (no cleanup: a staging folder of kbref
            # compare was left behind). Held, the signal arrives when mrcal returns, and kbref's own
            # handling cleans up; the cost: an optimisation is not cut short by Ctrl-C.
            with signals_held():
                stats = mrcal.optimize(intr, extr, None, pts, None, None, obs_pt, idx, lensmodel,
                                       imagersizes=np.array([obs.image_size], np.int32),
                                       Npoints_fixed=len(pts), point_min_range=1e-3 * d.min(),
                                       point_max_range=1e3 * d.max(),
                                       do_optimize_intrinsics_core=not fix_intrinsics,
                                       do_optimize_intrinsics_distortions=not fix_intrinsics,
                                       do_optimize_extrinsics=True, do_optimize_frames=False,
                                       do_apply_outlier_rejection=outlier_rejection,
                                       do_apply_regularization=regularization, verbose=False)
        except Exception as e:  # noqa: BLE001 - mrcal raises plain exceptions; reported as a row
            raise InputError(f"mrcal.optimize failed: {e}") from None
        poses = [(extr[j, :3].copy(), extr[j, 3:].copy()) for j in range(len(obs.views))]
        fitted = intr[0].copy()
        return PeerFit.measured("mrcal", lensmodel, fitted, poses, lambda Xc: mrcal.project(Xc, lensmodel, fitted),
                                obs.views, peer_rms_px=float(stats.get("rms_reproj_error__pixels", np.nan)),
                                # mrcal marks the points its outlier rejection drops with a weight <= 0
                                extra={"outliers": [int(i) for i in np.flatnonzero(obs_pt[:, 2] <= 0)]})


def calibrate_board(obs, grid, spacing: float, lensmodel: str, intrinsics0, poses0,
                    regularization: bool = True, outlier_rejection: bool = False) -> PeerFit:
    """Calibrate from a planar grid target with mrcal's *board* observations (its natural form
    for chessboards, and the one its outlier rejection works on: mrcal marks outliers by a
    weight < 0 in ``observations_board``). ``obs`` views hold points of the ``grid`` = (nx, ny)
    target centred at the origin (``kbref.synthetic.grid_target``); missing points get
    weight −1. ``poses0`` = [(w, t)] target → camera. Returns a PeerFit (poses target → camera)
    whose ``extra`` holds ``frames`` (rt board → camera, board corner (0, 0) at the origin),
    ``camera_points`` (each view's points in the camera frame) and ``rejected`` [(view id,
    point index)] — the points mrcal's outlier rejection dropped."""
    mrcal = _mrcal()
    nx, ny = grid
    offset = np.array([(nx - 1) / 2 * spacing, (ny - 1) / 2 * spacing, 0.0])
    board = np.zeros((len(obs.views), ny, nx, 3))
    board[..., 2] = -1.0
    where = []
    for f, v in enumerate(obs.views):
        ij = np.rint((v.object_points[:, :2] + offset[:2]) / spacing).astype(int)
        if np.any(ij < 0) or np.any(ij[:, 0] >= nx) or np.any(ij[:, 1] >= ny):
            raise InputError(f"view {v.id!r}: points outside the {nx}x{ny} grid")
        board[f, ij[:, 1], ij[:, 0], :2] = v.image_points
        board[f, ij[:, 1], ij[:, 0], 2] = 1.0
        where.append(ij)
    frames = []
    for w, t in poses0:
        R = mrcal.R_from_r(np.asarray(w, float))
        frames.append(np.concatenate([w, np.asarray(t, float) - R @ offset]))
    frames = np.array(frames)
    intr = np.array(intrinsics0, float)[None, :].copy()
    idx = np.array([[f, 0, -1] for f in range(len(obs.views))], np.int32)
    # the optimization inputs as mrcal keeps them (mrcal.cameramodel(optimization_inputs=…) and
    # mrcal.projection_uncertainty read them back)
    inputs = dict(intrinsics=intr, extrinsics_rt_fromref=np.zeros((0, 6)), frames_rt_toref=frames, points=None,
                  observations_board=board, indices_frame_camintrinsics_camextrinsics=idx,
                  observations_point=None, indices_point_camintrinsics_camextrinsics=None, lensmodel=lensmodel,
                  imagersizes=np.array([obs.image_size], np.int32), calibration_object_spacing=spacing,
                  calobject_warp=None,
                  do_optimize_intrinsics_core=True, do_optimize_intrinsics_distortions=True,
                  # no extrinsics exist (one camera at the reference): True changes nothing in the solve,
                  # and mrcal.projection_uncertainty refuses False
                  do_optimize_extrinsics=True, do_optimize_frames=True, do_optimize_calobject_warp=False,
                  do_apply_outlier_rejection=outlier_rejection, do_apply_regularization=regularization)
    from kbref.io import signals_held
    try:
        with signals_held():                        # as in Mrcal.calibrate: mrcal's own SIGINT handler
            mrcal.optimize(**inputs, verbose=False)
    except Exception as e:  # noqa: BLE001 - mrcal raises plain exceptions; reported as a row
        raise InputError(f"mrcal.optimize (board) failed: {e}") from None
    rejected = [(v.id, k) for f, (v, ij) in enumerate(zip(obs.views, where))
                for k, (i, j) in enumerate(ij) if board[f, j, i, 2] < 0]
    # the camera-frame points of every view, in the order of the view's points
    Xc = [mrcal.transform_point_rt(frames[f], v.object_points + offset) for f, v in enumerate(obs.views)]
    fitted = intr[0].copy()
    poses = [(fr[:3].copy(), fr[3:] + mrcal.R_from_r(fr[:3]) @ offset) for fr in frames]
    return PeerFit.measured("mrcal", lensmodel, fitted, poses, lambda X: mrcal.project(X, lensmodel, fitted),
                            obs.views, extra={"frames": frames, "camera_points": Xc, "rejected": rejected,
                                              "optimization_inputs": inputs})


def projection_uncertainty(fit: PeerFit, uv, sigma_px: float):
    """mrcal's own projection uncertainty (``mrcal.projection_uncertainty``, at infinity, its
    points fixed relative to the calibration frames) of a ``calibrate_board`` fit, at the pixels
    uv (N, 2) unprojected by the fitted model, with the observation noise given (σ per
    coordinate): σ_uv = √(trace of mrcal's 2 × 2 covariance) (N,), NaN where mrcal cannot
    unproject."""
    mrcal = _mrcal()
    model = mrcal.cameramodel(optimization_inputs=fit.extra["optimization_inputs"], icam_intrinsics=0)
    p = mrcal.unproject(np.ascontiguousarray(uv, float), *model.intrinsics(), normalize=True)
    cov = mrcal.projection_uncertainty(p, model=model, atinfinity=True, what="covariance",
                                       observed_pixel_uncertainty=float(sigma_px))
    return np.sqrt(cov[..., 0, 0] + cov[..., 1, 1])


def splined_seed(obs, seed9):
    """A LENSMODEL_SPLINED_STEREOGRAPHIC seed: the stereographic core matched to kbref's p9
    focal length (r ≈ 2f tan(θ/2) ≈ fθ near the axis), zero spline, field of view from p9."""
    import mrcal
    p = seed9.camera
    W, H = obs.image_size
    tm = seed9.theta_max or np.pi / 2
    edge = np.array([[0.0, p.v0], [W - 1.0, p.v0]])
    try:
        th, _ = compute.backproject(edge, p, tm)
        fov = float(np.degrees(th.sum())) + 10
    except KbrefError:
        fov = float(np.degrees(2 * tm))
    fov = min(fov, 179.0) if tm < np.pi / 2 else min(fov, 200.0)
    lens = f"LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=16_Ny=10_fov_x_deg={int(round(fov))}"
    intr = np.zeros(mrcal.lensmodel_num_params(lens))
    intr[:4] = conversions.mrcal_core(p)
    return lens, intr
