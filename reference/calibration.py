"""The calibration of Section 4: Steps 1–3 (``initialization``), then Step 4 staged by kbref.

Paper: Section 4.1. Steps 1–3 give initial internal and external parameters; Step 4 refines
them "by minimizing the sum of squared distances between the measured and modeled control
point projections" (Eq. 18, ``solver``) "using the Levenberg–Marquardt algorithm", with m̂
from Eqs. (17), (7) or (10), (11), or for circles the centroid of Eq. (19) (``prediction``).
δ8 (Heikkilä's model, Section 5.1) is calibrated by the same machinery, its poses from Steps
1–3 of the generic model.

Step 4 comes in two forms (``step4=``):
- ``"paper"`` — as printed: one LM run of the chosen model from Steps 1–3, "the additional
  camera parameters [beyond p6] initialized to zero" (the authors' toolbox log
  ``calib_synthfish_log_asis.txt`` shows one run with 53 unknowns). For p23 the zero start is
  i = j = 0 with the θ-polynomials at (1, 0, 0) in kbref's gauge (errata E2).
- ``"staged"`` (default; NOT IN PAPER) — the stages the registry declares for the model
  (``models.REGISTRY``: p6 → p9 → p23), each from the previous one's result, and for p23 two
  starts of the asymmetric terms (a relaxed one, ``initial_asymmetric``, and the zero one),
  keeping the better. Every table except the Step 4 columns of Tables 2 and 3 uses it: on
  p23 it reaches lower minima than the single run (results/table2.md).

Deviations from the paper in both forms (NOT IN PAPER, each named where it is done):
- Gauges: fixed as ``models`` says; for p23 re-chosen between blocks of ``Budgets.gauge_block``
  evaluations (errata E2).
- The result's θmax (``result_theta_max``).
- Budgets (``Budgets``): how many evaluations each run may take.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from . import compute
from . import forward, geometry, initialization, models, params as P, radial
from .errors import DegenerateError, InputError, KbrefError
from .observations import Observations, View
from .prediction import BOUNDARY_SAMPLES, Problem, problem_from
from .compute import predict
from .result import (COND_REFUSE, COND_WARN, RAYLEIGH_MEDIAN, Calibration, check_camera, check_in_front, coverage_warnings, determined,
                     undetermined, undetermined_warning,
                     diagnose, pose_list, theta_range)
from .solver import EVALUATIONS_PER_UNKNOWN, StageResult, fit_spec, optimise

P23_STARTS = ("relaxed", "zero")
STEP4 = ("staged", "paper")


@dataclass(frozen=True)
class Budgets:
    """Evaluation budgets of Step 4 (an evaluation = one residual vector). NOT IN PAPER.

    - ``first_start_per_unknown``: with two p23 starts, the first may take 40·(unknowns + 1)
      evaluations (a start that converges needs tens; the relaxed one usually does);
    - ``later_start_min``, ``later_start_factor``: each later start gets max(300, 3 × the
      first's evaluations) — the zero start, a saddle of the bilinear terms, can crawl for
      thousands;
    - ``gauge_block``: the p23 gauge is re-chosen every 60 evaluations (Cosmicar: a gauge fixed
      once crawled for 1200 evaluations, re-chosen it converges in 143).
    A run without a limit of its own gets ``solver.EVALUATIONS_PER_UNKNOWN``·(unknowns + 1).
    """
    first_start_per_unknown: int = 40
    later_start_min: int = 300
    later_start_factor: int = 3
    gauge_block: int = 60


BUDGETS = Budgets()
#: The result's θmax is the nominal one times this margin, at most r(θ)'s turning point.
THETA_MAX_MARGIN = 1.2


def initial_parameters(obs: Observations):
    """Steps 1–3: (p6 Params, θmax, poses). Paper: Section 4.1, Steps 1–3.

    Deviations from the paper: see ``initialization.initial_pose`` (non-planar targets).
    """
    p0, tmax = initialization.initial_internal(obs)
    poses = initialization.initial_poses(obs.views, p0, tmax)
    return p0, tmax, poses


def result_theta_max(model: models.Model, v, theta_nominal: float) -> float | None:
    """θmax of a calibrated generic camera: the nominal θmax × ``THETA_MAX_MARGIN``, never beyond
    the θ where the fitted r(θ) stops increasing; None for δ8 (a pinhole model has no θmax).

    NOT IN PAPER (the paper takes θmax from the lens's specification). Back-projection beyond
    it is refused (``kbref backproject``).
    """
    if not model.generic:
        return None
    try:
        return float(min(theta_nominal * THETA_MAX_MARGIN, radial.stationary_theta(P.Params(v).k)))
    except KbrefError:
        return None


#: The starts tried when the observations give no nominal lens (``ensure_nominal``): equidistance
#: focal lengths as multiples of f₁₈₀, the focal length of a 180° equidistance lens whose image
#: circle fits the image's short side (f₁₈₀ = min(W, H)/π): from half of it (a 180°+ circle inside
#: the image) to 8× (a conventional lens of about 45° across).
NOMINAL_FOCAL_MULTIPLES = (0.5, 0.75, 1.0, 1.5, 2.25, 3.4, 5.0, 8.0)


def ensure_nominal(obs: Observations, progress=None) -> tuple[Observations, dict | None]:
    """Observations with a nominal lens: ``obs`` itself when it has one; otherwise the same
    views with the best of several starts (NOT IN PAPER: the paper's Step 1 needs the
    manufacturer's focal length and θmax). Each start is an equidistance lens with one of
    ``NOMINAL_FOCAL_MULTIPLES`` × f₁₈₀, calibrated as p6 (Steps 1–4); the converged one with the
    lowest RMS is kept, its θmax set to the data's θ range under that fit (rounded up to a
    degree, so the coverage warnings compare the data with themselves, not with a guess).
    Returns (observations, a note {"focal_length_px", "theta_max_deg", "starts": [[f, rms]]}
    or None). Raises DegenerateError when no start converges."""
    if obs.nominal is not None:
        return obs, None
    from .observations import Nominal
    say = progress or (lambda s: None)
    f180 = min(obs.image_size) / np.pi
    tried, best = [], None
    for c in NOMINAL_FOCAL_MULTIPLES:
        o = Observations(obs.name, obs.image_size, obs.target_type, obs.circle_radius,
                         Nominal("equidistance", c * f180, 90.0), obs.views, obs.held_out)
        try:
            cal = calibrate(o, "p6")
        except KbrefError as e:
            say(f"    nominal start f = {c * f180:.1f} px: {e}")
            tried.append([round(c * f180, 3), None])
            continue
        tried.append([round(c * f180, 3), round(cal.rms_px, 6) if cal.converged else None])
        say(f"    nominal start f = {c * f180:.1f} px: p6 RMS {cal.rms_px:.4g} px"
            + ("" if cal.converged else " (not converged)"))
        if cal.converged and np.isfinite(cal.rms_px) and (best is None or cal.rms_px < best[1].rms_px):
            best = (c * f180, cal)
    if best is None:
        raise DegenerateError(f"no nominal lens given and none of {len(tried)} equidistance starts "
                              f"(f = {tried[0][0]:.0f} … {tried[-1][0]:.0f} px) converged: give the lens's "
                              "nominal projection, focal length and θmax")
    f, cal = best
    tmax_deg = float(min(180.0, np.ceil(np.degrees(cal.theta_data_max))))
    nom = Nominal("equidistance", float(cal.params["k1"] * cal.params["mu"]), tmax_deg)
    note = {"focal_length_px": nom.focal_length_px, "theta_max_deg": tmax_deg, "starts": tried}
    return Observations(obs.name, obs.image_size, obs.target_type, obs.circle_radius, nom, obs.views,
                        obs.held_out), note


def calibrate(obs: Observations, model: str = "p9", centroid_correction: bool | None = None,
              progress=None, max_nfev: int | None = None, paper_zero_start: bool = False,
              p23_starts: tuple[str, ...] = P23_STARTS, centroid_stages: str = "all",
              boundary_samples: int = BOUNDARY_SAMPLES, step4: str = "staged") -> Calibration:
    """Steps 1–4 of Section 4.1 for a registered model (p6, p9, p23; δ8).

    ``step4="staged"`` runs the registry's stages (NOT IN PAPER), ``step4="paper"`` the single
    LM run the paper prints (module docstring); for p6 and δ8, whose stage list is the model
    itself, the two are the same run.

    ``centroid_correction`` defaults to True for circle targets (Section 4.2) and must be
    False for chessboards. Returns a ``Calibration``; ``converged`` is False (and
    ``termination`` says why) when the optimiser stopped on its evaluation limit.
    ``paper_zero_start=True`` starts the p23 stage's asymmetric terms at zero as the paper
    does; the default runs ``initial_asymmetric``'s relaxed start first, then the zero start,
    and keeps the better (``p23_starts`` chooses). With circles, ``centroid_stages="last"``
    fits every stage to the centre projections and then refines the result once with Eq. (19),
    as the authors' toolbox does; ``boundary_samples`` is K of the Green form.

    Paper: Section 4.1 Steps 1–4 (Eq. 18), Section 4.2 (Eq. 19), Section 5.1 (δ8).
    Deviations from the paper: see the module docstring, ``initialization`` and errata E2.
    """
    t0 = time.perf_counter()
    spec = models.get(model)
    obs, estimated = ensure_nominal(obs, progress)
    if centroid_correction is None:
        centroid_correction = obs.target_type == "circles"
    if centroid_correction and obs.circle_radius is None:
        raise InputError("the centroid correction needs target.circle_radius")
    say = progress or (lambda s: None)
    n_unknown = int(fit_spec(spec, spec.gauge(np.zeros(len(spec.names)), 1.0)[1]).free.sum()) + 6 * len(obs.views)
    if 2 * obs.n_points < n_unknown:
        smaller = {"p23": "p9 or p6", "p9": "p6"}.get(model)
        raise DegenerateError(f"{obs.n_points} points give {2 * obs.n_points} equations, fewer than the "
                              f"{n_unknown} unknowns of model {model} with {len(obs.views)} view(s)"
                              + (f"; add points or use the reduced model {smaller}" if smaller else ""))
    p0, tmax, poses = initial_parameters(obs)
    theta_nominal = np.radians(obs.nominal.theta_max_deg)
    check_in_front(obs, model, poses, "Steps 1–3 (the initial poses)")
    warnings = diagnose(obs, model, poses, theta_nominal, spec.start(obs.nominal.focal_length_px, p0), tmax)
    if estimated:
        warnings.insert(0, f"no nominal lens given: estimated as equidistance f = {estimated['focal_length_px']:.1f} "
                           f"px, θmax {estimated['theta_max_deg']:.0f}° (the data's range), the best p6 fit of "
                           f"{len(estimated['starts'])} focal starts (result field nominal_estimated)")
    for w in warnings:
        say(f"    warning: {w}")
    if centroid_stages not in ("all", "last"):
        raise InputError(f"centroid_stages must be 'all' or 'last', got {centroid_stages!r}")
    if step4 not in STEP4:
        raise InputError(f"step4 must be one of {', '.join(STEP4)}, got {step4!r}")
    if paper_zero_start or step4 == "paper":
        p23_starts = ("zero",)
    if not p23_starts or set(p23_starts) - set(P23_STARTS):
        raise InputError(f"p23_starts must name 'relaxed' and/or 'zero', got {p23_starts!r}")
    prob = problem_from(obs, centroid_correction, boundary_samples)
    refine_last = centroid_correction and centroid_stages == "last"
    prob_fit = problem_from(obs, False) if refine_last else prob      # the data the stages fit
    stages, total_nfev = [], 0
    v = spec.start(obs.nominal.focal_length_px, p0)
    result, candidates = None, None        # p23: every start's result (each refined when refine_last)
    stage_vectors = []                     # each stage's parameters, for undetermined()'s stage move
    stage_fit = None                       # the last non-p23 stage's FitSpec (its unknowns give the prior's σ̂)

    def record(label, r):
        nonlocal total_nfev
        total_nfev += r.nfev
        stages.append({"model": label, "rms_px": r.rms_px, "nfev": r.nfev, "status": r.status, "message": r.message})

    for stage in (spec.stages if step4 == "staged" else (model,)):
        stage_model = models.get(stage)
        if stage == "p23":
            prior = None
            if step4 == "staged" and stage_fit is not None:   # the aspect prior, first against the previous stage's σ̂
                sigma = fit_noise_sigma(unit_weight_rms(result, prob_fit.n_points), prob_fit.n_points,
                                        int(stage_fit.free.sum()) + 6 * len(poses))
                prior = models.aspect_prior(tmax, sigma)
            tried = _p23_stage(v, poses, prob_fit, tmax, p23_starts, max_nfev, say, record, prior)
            result = min(tried, key=lambda r: (not r.success, objective(r, prob_fit)))
            candidates = tried            # refine_last refines each (a start stopped by its budget too)
            if prior is not None:
                result, reweighted = reweight_prior(result, prob_fit, tmax, sigma, say, record)
                candidates = [result] if reweighted else candidates
        else:
            v_g, fixed = stage_model.gauge(v, tmax)
            stage_fit = fit_spec(stage_model, fixed)
            result = optimise(stage_fit, v_g, poses, prob_fit, max_nfev=max_nfev)
            record(stage, result)
            say(f"    stage {stage}: RMS {result.rms_px:.6f} px after {result.nfev} evaluations ({result.message})")
        v, poses = result.v, result.poses
        stage_vectors.append(np.array(v, float))
        if not result.success:
            break
    if refine_last and result.success:
        # the toolbox's order: every stage on the centre projections, then the Eq. (19) refinement;
        # for p23 each start's point fit is refined (their order can change) and the better kept
        refined = []
        for cand in (candidates or [result]):
            vc, fixed = spec.gauge(cand.v, tmax)
            r = optimise(fit_spec(spec, fixed, cand.prior), vc, cand.poses, prob, max_nfev=max_nfev)
            record(f"{model} (centroid refinement)", r)
            say(f"    stage {model} (centroid refinement, Eq. 19): RMS {r.rms_px:.6f} px after {r.nfev} "
                f"evaluations ({r.message})")
            refined.append(r)
        result = min(refined, key=lambda r: (not r.success, unit_weight_rms(r, prob_fit.n_points)))
        v, poses = result.v, result.poses
    # a fit that "converged" onto degenerate geometry (image points on a line: mv → 0) shows it here
    check_camera(obs, model, v)
    condition = []
    more = determined(obs, model, v, poses, tmax, "solution", condition)
    say(f"    condition number of the column-scaled Jacobian at the solution: {condition[0]:.3g} "
        f"(warned above {COND_WARN:g}, refused above {COND_REFUSE:g})")
    more = [w for w in more if not any(x.startswith(f"model {model} is poorly determined") for x in warnings)]
    theta_result = result_theta_max(spec, v, theta_nominal)
    pred = predict(spec, v, poses, prob)
    more += coverage_warnings(obs, model, theta_result, theta_range(obs.views, poses), theta_nominal,
                              [np.linalg.norm(pm - mm, axis=1) * (1.0 if w is None else w)      # on unit weight's scale
                               for pm, mm, w in zip(pred, prob.m, prob.w or [None] * len(prob.m))])
    if spec.generic:
        from .result import IMAGE_COVERAGE_CELLS, IMAGE_COVERAGE_WARN, image_coverage
        frac, k, total = image_coverage(obs, P.Params(v), theta_result or np.pi)
        if frac < IMAGE_COVERAGE_WARN:
            more.append(f"the control points cover {k} of the {total} cells of an {IMAGE_COVERAGE_CELLS} × "
                        f"{IMAGE_COVERAGE_CELLS} grid of the image that the lens sees ({100 * frac:.0f} %): the model "
                        "is fitted only there, and extrapolates over the rest (mrcal's advice: cover the whole image, "
                        "close up and tilted, with the board)")
    for w in more:
        warnings.append(w)
        say(f"    warning: {w}")
    from .uncertainty import parameter_uncertainty
    prior = getattr(result, "prior", None)
    priors = [] if prior is None else [prior.to_json()]
    unc = parameter_uncertainty(obs, model, v, poses, tmax, bool(centroid_correction), prior=prior)
    found = undetermined(spec, v, unc["param_std"], unc["param_correlation"],
                         stage_vectors[-2] if len(stage_vectors) >= 2 else None)
    backward_error = None
    if model == "p23":
        backward_error = backward_errors(P.Params(v), theta_result, obs)
        say(f"    Eq. (16) backward-model error: max {backward_error['hull']['max_px']:.2e} px inside the control "
            f"points' hull, {backward_error['field']['max_px']:.2e} px over the field (every "
            f"{backward_error['step_px']}th pixel)")
    for w in undetermined_warning(model, found):
        warnings.append(w)
        say(f"    warning: {w}")
    return Calibration(model, spec.to_dict(v), theta_result, result.rms_px,
                       len(obs.views), obs.n_points, pose_list([vw.id for vw in obs.views], poses),
                       bool(centroid_correction), total_nfev,
                       "converged: " + result.message if result.success else "NOT CONVERGED: " + result.message,
                       result.success, time.perf_counter() - t0, stages, warnings, step4=step4,
                       theta_data_max=theta_range(obs.views, poses), noise_sigma_px=unc["noise_sigma_px"],
                       param_std=unc["param_std"], param_correlation=unc["param_correlation"],
                       nominal_estimated=estimated, undetermined=found, backward_error_px=backward_error,
                       priors=priors, condition_number=condition[0],
                       previous_stage=None if len(stage_vectors) < 2 else
                       {"model": spec.stages[-2], "params": models.get(spec.stages[-2]).to_dict(stage_vectors[-2])})


#: ``backward_errors`` tests every BACKWARD_STEP-th pixel in u and v (a 1280 × 800 image: 64,000 pixels).
BACKWARD_STEP = 4


def backward_errors(p: P.Params, theta_max: float, obs: Observations) -> dict:
    """Eq. (16)'s backward-model error of a p23 camera (``backward.backward_model_error``): its max
    and RMS inside the convex hull of the control points' pixels and over the whole field up to
    θmax, on every ``BACKWARD_STEP``-th pixel. NOT IN PAPER (the paper reports one maximum over
    every pixel; the hull separates where the data constrain the asymmetric terms)."""
    from . import backward
    e = backward.backward_model_error(p, theta_max, obs.image_size, step=BACKWARD_STEP,
                                      hull_points=np.concatenate([vw.image_points for vw in obs.views]))
    keep = ("max_px", "rms_px", "n_pixels", "argmax")
    return {"field": {k: e[k] for k in keep}, "hull": {k: e["hull"][k] for k in keep}, "step_px": BACKWARD_STEP}


def fit_noise_sigma(rms_px: float, n_points: int, n_unknown: int) -> float:
    """σ̂ per image coordinate of a fit with this RMS per point (RMS² is Σ r² over 2N coordinates, per
    point): ``uncertainty.noise_sigma``, or the RMS itself without degrees of freedom. NOT IN PAPER."""
    from .uncertainty import noise_sigma
    s = noise_sigma(2 * n_points * rms_px ** 2, 2 * n_points, n_unknown)
    return s if np.isfinite(s) else float(rms_px)


def unit_weight_rms(r: StageResult, n_points: int) -> float:
    """The fit's RMS per point on the scale of unit weight: √(Σ (w |r|)² / N) with point weights, the
    plain RMS without. NOT IN PAPER (weights)."""
    return r.rms_px if r.weighted_ssr is None else float(np.sqrt(r.weighted_ssr / n_points))


def objective(r: StageResult, prob: Problem) -> float:
    """What Step 4 minimised: Σ r² (Eq. 18; Σ (w r)² with point weights) plus the prior's row squared,
    if any. NOT IN PAPER."""
    data = 2 * prob.n_points * r.rms_px ** 2 if r.weighted_ssr is None else 2 * r.weighted_ssr
    return data + (0.0 if r.prior is None else r.prior.residual(r.v) ** 2)


#: ``reweight_prior``: at most this many refits, until the prior's weight moves by under PRIOR_REWEIGHT_TOL.
PRIOR_PASSES, PRIOR_REWEIGHT_TOL = 6, 0.1


def reweight_prior(result: StageResult, prob: Problem, tmax: float, sigma: float, say, record):
    """The aspect prior's weight is σ̂/σ_ε with σ̂ the noise of the p23 fit itself (a MAP estimate
    against the data's noise, not against p9's model error): refit from the result with the weight
    from its own σ̂ until that moves by less than PRIOR_REWEIGHT_TOL. Returns (result, refitted?).
    NOT IN PAPER."""
    p23 = models.get("p23")
    n_unknown = int(p23.free(p23.gauge(result.v, tmax)[1]).sum()) + 6 * len(result.poses)
    refitted = False
    for _ in range(PRIOR_PASSES):
        new = fit_noise_sigma(unit_weight_rms(result, prob.n_points), prob.n_points, n_unknown)
        if abs(new - sigma) <= PRIOR_REWEIGHT_TOL * sigma:
            break
        sigma = new
        r = optimise_regauged(result.v, result.poses, prob, tmax, None, prior=models.aspect_prior(tmax, sigma))
        record("p23 (prior reweighted)", r)
        say(f"    stage p23 (prior reweighted, σ̂ = {sigma:.3g} px): RMS {r.rms_px:.6f} px after {r.nfev} evaluations "
            f"({r.message})")
        result, refitted = r, True
    return result, refitted


def _p23_stage(v, poses, prob: Problem, tmax: float, starts, max_nfev, say, record, prior=None) -> list:
    """The p23 stage from the p9 result: each start in turn (the relaxed start first: it usually
    converges in tens of evaluations), within the budgets of ``Budgets``. NOT IN PAPER (the
    paper has one start, i = j = 0). Returns the runs that did not meet non-finite residuals."""
    makers = {"relaxed": ("relaxed start", lambda: initial_asymmetric(v, poses, prob)),
              "zero": ("zero start", lambda: v)}
    chosen = [makers[s] for s in P23_STARTS if s in starts]
    n_state = int(fit_spec(models.get("p23"), models.get("p23").gauge(v, tmax)[1]).free.sum()) + 6 * len(poses)
    tried = []
    for label, make in chosen:
        if not tried:
            budget = max_nfev or (BUDGETS.first_start_per_unknown * (n_state + 1) if len(chosen) > 1 else None)
        else:
            later = max(BUDGETS.later_start_min, BUDGETS.later_start_factor * tried[0].nfev)
            budget = min(max_nfev, later) if max_nfev else later
        try:
            r = optimise_regauged(make(), poses, prob, tmax, budget, prior=prior)
        except DegenerateError:
            continue
        tried.append(r)
        say(f"    stage p23 ({label}): RMS {r.rms_px:.6f} px after {r.nfev} evaluations ({r.message})")
        record(f"p23 ({label})", r)
    if not tried:
        raise DegenerateError("model p23: every start met non-finite residuals")
    return tried


def optimise_regauged(v0, poses, prob: Problem, theta_max: float, budget: int | None,
                      block: int = BUDGETS.gauge_block, prior=None) -> StageResult:
    """The p23 stage: LM in blocks of ``block`` evaluations, the gauge re-chosen
    (``models.gauge_kb``) between blocks, until converged with an unchanged gauge or out of
    ``budget`` evaluations. NOT IN PAPER: a fixed gauge whose term stops being the dominant one
    makes LM crawl (Heikkilä's Cosmicar: 1200 evaluations instead of 143). ``prior``
    (``models.aspect_prior``; the staged Step 4, not ``--step4 paper``) adds the aspect prior's row
    to every block (the gauges leave it unchanged)."""
    p23 = models.get("p23")
    v, gauge = p23.gauge(v0, theta_max)
    n_state = int(p23.free(gauge).sum()) + 6 * len(poses)
    budget = budget or EVALUATIONS_PER_UNKNOWN * (n_state + 1)
    used = 0
    while True:
        r = optimise(fit_spec(p23, gauge, prior), v, poses, prob, max_nfev=min(block, budget - used))
        used += r.nfev
        v, poses = r.v, r.poses
        v2, g2 = p23.gauge(v, theta_max)
        if (r.success and g2 == gauge) or used >= budget:
            r.nfev = used
            return r
        v, gauge = v2, g2


def initial_asymmetric(v, poses, prob: Problem) -> np.ndarray:
    """Initial l, i, m, j for the p23 stage from the p9 solution. NOT IN PAPER.

    The paper starts the asymmetric parameters at zero. Because Eqs. (8)–(9) are products,
    that start can lead LM into a poorer local minimum (it does on the toolbox's synthetic
    fisheye, tests/test_toolbox_calibration.py). kbref instead solves, with the p9
    intrinsics and the poses held fixed, the *linear* least-squares problem in the relaxed
    coefficients C_r, C_t (3×4 each: Δr = Σ_ab C_r[a,b] θ^(2a−1) B_b(φ), the same for Δt),
    using projected points (circle centres), then takes the best rank-1 factorisation
    C ≈ l iᵀ (SVD); ``models.gauge_kb`` then chooses which term of l (and of m) is held
    fixed. Falls back to zeros if the relaxed coefficients vanish.
    """
    from . import asymmetric as asym
    p = P.Params(v)
    rows, rhs = [], []
    for j, (w, t) in enumerate(poses):
        Xc = prob.X[j] @ geometry.rotation_matrix(w).T + t
        theta, phi = forward.directions(Xc)
        ur, uphi = forward.unit_vectors(phi)
        base = compute.project(Xc, p)
        tf = (asym.poly_basis(theta)[:, :, None] * asym.fourier_basis(phi)[:, None, :]).reshape(len(theta), 12)
        scale = np.array([p.mu, p.mv])
        A = np.concatenate([(scale * ur)[:, :, None] * tf[:, None, :],
                            (scale * uphi)[:, :, None] * tf[:, None, :]], -1)       # (N, 2, 24)
        rows.append(A.reshape(-1, 24))
        rhs.append((prob.m[j] - base).ravel())
    A, b = np.concatenate(rows), np.concatenate(rhs)
    norms = np.linalg.norm(A, axis=0)
    norms[norms == 0] = 1
    c, *_ = np.linalg.lstsq(A / norms, b, rcond=None)
    c /= norms
    out = np.array(v, float).copy()
    for C, (poly, four) in ((c[:12].reshape(3, 4), (P.L, P.I)), (c[12:].reshape(3, 4), (P.M, P.J))):
        U, S, Vt = np.linalg.svd(C)
        lvec, fvec = U[:, 0] * S[0], Vt[0]
        if not np.any(np.abs(lvec) > 0):
            lvec, fvec = np.array([1.0, 0, 0]), np.zeros(4)
        out[poly] = lvec
        out[four] = fvec
    return out




def residual_norms(cal: Calibration, obs: Observations) -> list:
    """Per view, |m − m̂| (px) of every point of ``obs`` under the calibration's camera and poses
    (views matched by id). NOT IN PAPER."""
    by_id = cal.poses_by_id()
    prob = problem_from(obs, cal.centroid_correction)
    pred = predict(cal.spec, cal.vector, [by_id[vw.id] for vw in obs.views], prob)
    return [np.linalg.norm(pm - vw.image_points, axis=1) for pm, vw in zip(pred, obs.views)]


def calibrate_robust(obs: Observations, model: str, threshold: float = 5.0, rounds: int = 5, **kw) -> Calibration:
    """``calibrate`` with outlier rejection: fit, estimate the noise σ̂ = median|d| / √(2 ln 2)
    (the median of a 2-D Gaussian residual's length), drop every point with |d| > threshold·σ̂,
    and fit again from Step 1 without them, until the rejected set stops changing. Every point
    is re-tested against each new fit, so a point rejected early can come back.

    NOT IN PAPER (the paper fits all points, as ``calibrate`` does by default). Off unless asked
    for (``kbref calibrate --reject-outliers K``).
    """
    if not (np.isfinite(threshold) and threshold > 0):
        raise InputError(f"reject_outliers: threshold must be a positive number of σ, got {threshold!r}")
    cal = calibrate(obs, model, **kw)
    rejected: set = set()
    sigma = float("nan")
    for _ in range(rounds):
        # each point's residual norm times its weight (1 without weights): a point weighted 1/2 is
        # expected to be twice as far off, and is judged on that scale
        d = [dv * (1.0 if vw.weights is None else vw.weights) for dv, vw in zip(residual_norms(cal, obs), obs.views)]
        kept_d = np.concatenate([dv[[i for i in range(len(dv)) if (vw.id, i) not in rejected]]
                                 for dv, vw in zip(d, obs.views)])
        sigma = float(np.median(kept_d)) / RAYLEIGH_MEDIAN
        new = {(vw.id, i) for dv, vw in zip(d, obs.views) for i in np.flatnonzero(dv > threshold * sigma)}
        if new == rejected:
            break
        rejected = new
        views = []
        for vw in obs.views:
            keep = np.array([(vw.id, i) not in rejected for i in range(len(vw.image_points))])
            if keep.sum():
                views.append(View(vw.id, vw.object_points[keep], vw.image_points[keep],
                                  None if vw.normals is None else vw.normals[keep],
                                  None if vw.weights is None else vw.weights[keep]))
        cal = calibrate(Observations(obs.name, obs.image_size, obs.target_type, obs.circle_radius,
                                     obs.nominal, views, obs.held_out), model, **kw)
    d = residual_norms(cal, obs.subset([p["id"] for p in cal.poses]))
    by_view = dict(zip([p["id"] for p in cal.poses], d))
    cal.outliers = [{"view": vid, "index": int(i), "residual_px": float(by_view[vid][i])}
                    for vid, i in sorted(rejected, key=lambda x: (str(x[0]), x[1])) if vid in by_view]
    if rejected:
        cal.warnings.append(f"outlier rejection: {len(rejected)} of {obs.n_points} points rejected "
                            f"(|d| > {threshold:g}·σ̂, σ̂ = {sigma:.4f} px); rms_px is over the rest")
    return cal


def fit_to_directions(theta, phi, m_target, p_init: P.Params, model: str, theta_max: float = np.pi) -> P.Params:
    """The ``model`` (p6/p9/p23) camera closest, in pixels, to given pixels of given rays.

    theta, phi (N,), m_target (N, 2) → Params. NOT IN PAPER: used to show the part of a p23
    calibration that a radially symmetric model cannot absorb (Figs. 3 and 5: the aspect
    ratio mu/mv trades almost freely with the cos 2φ / sin 2φ terms of Eqs. 8–9, see
    docs/errata.md E7). Gauges fixed as the registry says (``theta_max`` chooses p23's).
    """
    spec = models.get(model)
    v0, fixed = spec.gauge(p_init.restricted(model).vector, theta_max)
    free = np.flatnonzero(spec.free(fixed))
    X = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1)

    def unpack(x):
        v = v0.copy()
        v[free] = x
        return v

    def resid(x):
        return (compute.project(X, P.Params(unpack(x))) - m_target).ravel()

    def jac(x):
        _, _, dp = compute.project(X, P.Params(unpack(x)), jacobians=True)
        return dp[..., free].reshape(-1, len(free))
    sol = least_squares(resid, v0[free], jac=jac, method="lm", x_scale="jac", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return P.Params(unpack(sol.x))
