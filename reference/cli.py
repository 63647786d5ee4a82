"""The ``kbref`` command line, its core commands. NOT IN PAPER (kbref's own interface).

  kbref project MODEL.json POINTS.csv              → u,v
  kbref backproject MODEL.json PIXELS.csv [--exact] → theta,phi,x,y,z
  kbref check VECTORS.json THEIR_OUTPUT.csv [--what pixels|backward_taylor|backward_exact] [--json]
  kbref check --batch VECTORS_DIR OUTPUTS_DIR
  kbref calibrate OBS.json --model p6|p9|p23|delta8 [--step4 staged|paper] --out RESULT.json

Also ``export``/``import`` (the peers' camera files, ``interchange``), ``observations`` (corner data,
``importers``), ``compare`` and ``residuals`` (which run kbref.compare's study and plotting code), and
``info`` (version, engine, peers found). ``kbref`` and ``python -m kbref`` are ``main`` here.

Exit status (docs/exit-status.md): 0 success; 1 ``check`` found outputs beyond tolerance (or compared none); 2 bad
input, bad usage, degenerate data or an output that cannot be written; 3 a calibration that did
not converge (its result says NOT CONVERGED); 70 an internal error (a bug: please report it);
130 interrupted (SIGINT), 128 + N for signal N (SIGTERM: 143). Every failure is one line on
stderr naming the file, field, line or view; no traceback; no output file unless exit 0 (or 3,
whose result is written and says NOT CONVERGED); an existing file is left as it was.
Outputs go to stdout or ``--out FILE`` (io.open_output: atomic, mode kept, special files written
through). ``project`` and ``backproject`` stream: any number of rows in bounded memory; on
stdout the rows before a failing one have been written already.
"""
from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

from . import compute
from . import models
from .errors import InputError, KbrefError

EXIT_OK, EXIT_CHECK_FAILED, EXIT_INPUT, EXIT_NOT_CONVERGED, EXIT_INTERNAL = 0, 1, 2, 3, 70


def _finite_rows(values, lines, path, what: str):
    bad = np.flatnonzero(~np.all(np.isfinite(values), axis=1))
    if bad.size:
        raise KbrefError(f"{path}: line {lines[bad[0]]}: the {what} is not a finite number "
                         "(the model's parameters are too large for double precision here)")


def cmd_project(a) -> int:
    from . import forward
    from .io import format_csv, iter_csv, load_model, open_output
    p, tm, _, _ = load_model(a.model)
    n = 0
    with open_output(a.out) as out:
        fast = compute.csv_rows()
        chunks = iter_csv(a.points, ("X", "Y", "Z"), fast=fast)
        for lines, X in chunks:
            n += len(X)
            zero = np.flatnonzero(~np.any(X != 0, axis=1))
            if zero.size:
                raise KbrefError(f"{a.points}: line {lines[zero[0]]}: the point (0,0,0) is the camera centre "
                                 "and has no direction")
            bad, theta = forward.beyond_theta_max(X, tm)
            if bad.size:
                _beyond_theta_max(a.points, tm, lines, bad, theta, chunks)
            uv = compute.project(X, p)                     # θ ≤ θmax checked above, r monotonic by load_model
            _finite_rows(uv, lines, a.points, "pixel")
            out.write(format_csv(("u", "v"), uv, header=n == len(X), fast=fast))
        if n == 0:
            raise KbrefError(f"{a.points}: no points (expected at least one row after the header)")
    return EXIT_OK


def _beyond_theta_max(path, tm, lines, bad, theta, rest):
    """The error for points beyond θmax (rows ``bad`` of the chunk, at θ ``theta``): the first
    offending row with its own θ, then the count and the worst over the whole file (the rest of it
    read for θ only)."""
    from . import forward
    first_line, first_theta = lines[bad[0]], theta[0]
    count, worst_theta, worst_line = bad.size, theta.max(), lines[bad[np.argmax(theta)]]
    for more_lines, X in rest:
        b, th = forward.beyond_theta_max(X, tm)
        count += b.size
        if b.size and th.max() > worst_theta:
            worst_theta, worst_line = th.max(), more_lines[b[np.argmax(th)]]
    more = (f" ({count} rows beyond θmax; the largest, θ = {np.degrees(worst_theta):.6g}°, at line {worst_line})"
            if count > 1 else "")
    raise KbrefError(f"{path}: line {first_line}: the point lies at θ = {np.degrees(first_theta):.6g}°, "
                     f"beyond the model's θmax = {np.degrees(tm):.6g}°{more}")


def cmd_backproject(a) -> int:
    from . import backward, forward
    from .io import format_csv, iter_csv, load_model, open_output
    p, tm, _, size = load_model(a.model)
    n = 0
    with open_output(a.out) as out:
        fast = compute.csv_rows()
        for lines, uv in iter_csv(a.pixels, ("u", "v"), fast=fast):
            n += len(uv)
            if size is not None:
                outside = np.flatnonzero(forward.outside_image(uv, size))
                if outside.size:
                    i = outside[0]
                    raise KbrefError(f"{a.pixels}: line {lines[i]}: pixel ({uv[i, 0]:g}, {uv[i, 1]:g}) is outside "
                                     f"the {size[0]}x{size[1]} image of {a.model}")
            far = np.flatnonzero(~backward.pixels_in_field(uv, p, tm, exact=False))
            if far.size:
                i = far[0]
                raise KbrefError(f"{a.pixels}: line {lines[i]}: pixel ({uv[i, 0]:g}, {uv[i, 1]:g}) is outside the "
                                 f"field of view (θmax = {np.degrees(tm):g}°)"
                                 + (f"; {far.size} such rows in lines {lines[far[0]]}–{lines[far[-1]]}" if far.size > 1 else ""))
            try:
                theta, phi = compute.backproject(uv, p, tm, exact=a.exact)
            except KbrefError as e:
                raise KbrefError(f"{a.pixels}: lines {lines[0]}–{lines[-1]}: {e}") from None
            rays = backward.ray(theta, phi)
            res = np.column_stack([theta, phi, rays])
            _finite_rows(res, lines, a.pixels, "ray")
            out.write(format_csv(("theta", "phi", "x", "y", "z"), res, header=n == len(uv), fast=fast))
        if n == 0:
            raise KbrefError(f"{a.pixels}: no pixels (expected at least one row after the header)")
    return EXIT_OK


def _held_out_from_arguments(obs, a) -> bool:
    """Set ``obs.held_out`` from ``--held-out-every K`` (``observations.every_kth``) or ``--held-out-views
    ID,…`` (each a view of the file), which replace the file's ``held_out_views``; False when neither
    was given. The one reading of the held-out options, for calibrate and compare."""
    from . import observations
    from .io import quote
    if getattr(a, "held_out_every", None) is not None:
        obs.held_out = observations.every_kth([v.id for v in obs.views], a.held_out_every)
        return True
    if getattr(a, "held_out_views", None) is not None:
        ids = [w.strip() for w in a.held_out_views.split(",") if w.strip()]
        unknown = [i for i in ids if i not in {v.id for v in obs.views}]
        if unknown:
            raise KbrefError(f"--held-out-views: {quote(unknown[0])} is not a view of {a.observations} "
                             f"(its views: {', '.join(v.id for v in obs.views[:4])}, …)")
        obs.held_out = ids
        return True
    return False


def cmd_calibrate(a) -> int:
    import json
    from . import calibration, observations
    from .io import check_output, write_output
    from .evaluation import evaluate, heldout_against_previous
    from .io import quote
    check_output(a.out)                         # before minutes of work, not after
    everything = observations.load(a.observations)
    _held_out_from_arguments(everything, a)     # --held-out-every K (compare's default rule), --held-out-views
    # the views listed in held_out_views are kept out of the fit and only evaluated (formats.md)
    obs = everything.subset([v.id for v in everything.views if v.id not in set(everything.held_out)])
    if not obs.views:
        raise KbrefError(f"{a.observations}: held_out_views lists every view: nothing is left to calibrate on")
    cc = None if not a.no_centroid_correction else False
    if obs.target_type == "chessboard" and cc is None:
        cc = False
    log = (lambda s: print(s, file=sys.stderr)) if a.verbose else None
    try:
        if a.reject_outliers is not None:
            cal = calibration.calibrate_robust(obs, a.model, a.reject_outliers, centroid_correction=cc,
                                               progress=log, max_nfev=a.max_nfev, step4=a.step4)
        else:
            cal = calibration.calibrate(obs, a.model, centroid_correction=cc, progress=log, max_nfev=a.max_nfev,
                                        step4=a.step4)
    except KbrefError as e:
        raise type(e)(f"{a.observations}: {e}") from None
    if not np.all(np.isfinite(list(cal.params.values()))) or not np.isfinite(cal.rms_px):
        raise KbrefError(f"{a.observations}: model {a.model}: the fit ended with non-finite parameters")
    try:
        ev = evaluate(cal, everything)
    except KbrefError as e:
        raise type(e)(f"{a.observations}: held-out views: {e}") from None
    cal.held_out_views, cal.heldout_rms_px, cal.per_view = list(everything.held_out), ev["heldout_rms_px"], ev["per_view"]
    try:
        cal.warnings += heldout_against_previous(cal, everything)
    except KbrefError as e:
        raise type(e)(f"{a.observations}: held-out views under the previous stage: {e}") from None
    out = cal.to_json()
    out["observations"] = str(a.observations)
    write_output(a.out, json.dumps(out, indent=1, allow_nan=False) + "\n")
    for w in cal.warnings:                      # after the write: a failure is one line
        print(f"kbref calibrate: warning: {' '.join(w.split())}", file=sys.stderr)
    status = "converged" if cal.converged else "NOT CONVERGED"
    held = (f"; held-out RMS {cal.heldout_rms_px:.6f} px over {len(cal.held_out_views)} view(s) "
            f"({_some_ids(cal.held_out_views)})"
            if cal.heldout_rms_px is not None else "")
    from .result import COND_REFUSE, COND_WARN
    more = (f"; condition number {cal.condition_number:.3g} (warned above {COND_WARN:g}, refused above {COND_REFUSE:g})"
            if cal.condition_number is not None else "")
    more += (f"; the data reach θ = {np.degrees(cal.theta_data_max):.1f}° of θmax = {np.degrees(cal.theta_max):.1f}° "
             "(the model extrapolates beyond)" if cal.theta_data_max is not None and cal.theta_max is not None else "")
    print(f"kbref calibrate: {a.model} on {a.observations}: RMS {cal.rms_px:.6f} px over {cal.n_points} points "
          f"in {cal.n_views} view(s){held}, {status} ({cal.termination}), {cal.wall_s:.2f} s{more}", file=sys.stderr)
    if cal.backward_error_px:
        b = cal.backward_error_px
        print(f"kbref calibrate: Eq. (16) backward-model error: max {b['hull']['max_px']:.2e} px inside the control "
              f"points' hull, {b['field']['max_px']:.2e} px over the field (every {b['step_px']}th pixel and the "
              "border; --exact on backproject has none)", file=sys.stderr)
    return EXIT_OK if cal.converged else EXIT_NOT_CONVERGED


def _some_ids(ids, shown: int = 4) -> str:
    """View ids for a summary line: the first few, then how many more."""
    ids = list(ids)
    return ", ".join(ids[:shown]) + (f" and {len(ids) - shown} more" if len(ids) > shown else "")


def cmd_evaluate(a) -> int:
    """Per-view RMS of any observations under any calibration result (the views it was fitted to
    with its own poses, every other view with its intrinsics fixed and its pose fitted)."""
    import json
    from . import observations
    from .evaluation import evaluate
    from .io import check_output, load_json, write_output
    from .result import Calibration
    check_output(a.out)
    try:
        cal = Calibration.from_json(load_json(a.result, "calibration result"))
        cal.vector                                     # the model and its parameters are valid
    except KbrefError as e:
        raise type(e)(f"{a.result}: {str(e).replace('calibration result: ', '')}") from None
    obs = observations.load(a.observations)
    try:
        ev = evaluate(cal, obs)
    except KbrefError as e:
        raise type(e)(f"{a.observations}: {e}") from None
    write_output(a.out, json.dumps({"result": str(a.result), "observations": str(a.observations), **ev},
                                   indent=1, allow_nan=False) + "\n")
    parts = [f"RMS {ev['rms_px']:.6f} px on the fitted views" if ev["rms_px"] is not None else "",
             f"RMS {ev['heldout_rms_px']:.6f} px on {sum(r['held_out'] for r in ev['per_view'])} other view(s) "
             "(intrinsics fixed, poses fitted)" if ev["heldout_rms_px"] is not None else ""]
    print(f"kbref evaluate: {a.result} on {a.observations}: " + "; ".join(p for p in parts if p), file=sys.stderr)
    return EXIT_OK


def cmd_uncertainty(a) -> int:
    """The projection uncertainty of a calibration (kbref.uncertainty.projection_uncertainty)
    for camera-frame directions (POINTS.csv) or an N × N grid of pixels inside the field."""
    from . import backward, observations
    from .io import check_output, format_csv, load_json, read_csv, write_output
    from .result import Calibration
    from .evaluation import fitted_views
    from .uncertainty import projection_uncertainty
    check_output(a.out)
    if (a.points is None) == (a.grid is None):
        raise KbrefError("give either POINTS.csv (X,Y,Z in the camera frame) or --grid N")
    try:
        cal = Calibration.from_json(load_json(a.result, "calibration result"))
        cal.vector
    except KbrefError as e:
        raise type(e)(f"{a.result}: {str(e).replace('calibration result: ', '')}") from None
    if not cal.spec.generic:
        raise KbrefError(f"{a.result}: model {cal.model}: the uncertainty is computed for the Kannala–Brandt models")
    obs = observations.load(a.observations)
    fitted = fitted_views(cal, obs, a.observations)
    if a.points is not None:
        from . import forward
        X, lines = read_csv(a.points, ("X", "Y", "Z"), fast=compute.csv_rows(), with_lines=True)
        if len(X) == 0 or np.any(np.all(X == 0, axis=1)):
            raise KbrefError(f"{a.points}: expected rows of non-zero camera-frame points")
        bad, theta = forward.beyond_theta_max(X, cal.theta_max if cal.theta_max is not None else np.pi)
        if bad.size:                                # σ is of the model's projection: within its field only
            raise KbrefError(f"{a.points}: line {lines[bad[0]]}: the point lies at θ = {np.degrees(theta[0]):.6g}°, "
                             f"beyond the result's θmax = {np.degrees(cal.theta_max or np.pi):.6g}°"
                             + (f" ({bad.size} such rows)" if bad.size > 1 else ""))
        std = projection_uncertainty(cal, fitted, X, a.frame, at_infinity=False)       # points at their range
        uv = compute.project(X, cal.camera)
        text = format_csv(("X", "Y", "Z", "u", "v", "std_px"), np.column_stack([X, uv, std]))
    else:
        uv, X = backward.grid_rays(obs.image_size, cal.camera, cal.theta_max, a.grid, backproject_fn=compute.backproject)
        std = projection_uncertainty(cal, fitted, X, a.frame, at_infinity=True)        # the pixels' directions
        text = format_csv(("u", "v", "std_px"), np.column_stack([uv, std]))
    write_output(a.out, text)
    print(f"kbref uncertainty: {len(std)} {'points' if a.points is not None else 'directions (at infinity)'}, "
          f"σ of the projection {std.min():.3g} … {std.max():.3g} px "
          f"(noise σ̂ {cal.noise_sigma_px if cal.noise_sigma_px is not None else float('nan'):.3g} px per coordinate"
          + "".join(f"; with the result's {pr['name']} prior, σ {pr['sigma']:g}: the posterior of the MAP fit, not the "
                    "data alone" for pr in cal.priors) + "; noise only, not model error)", file=sys.stderr)
    return EXIT_OK


def cmd_check(a) -> int:
    from .check import EXACT_PX, run_batch, run_check
    tol = EXACT_PX if a.exact else a.tolerance_px
    if a.batch:
        return run_batch(a.vectors, a.output, a.require_all, tol, a.json, a.nan_unsupported, a.domain)
    return run_check(a.vectors, a.output, a.what, a.require_all, tol, a.json, a.nan_unsupported, a.domain)


CHECK_HELP = """\
Your implementation reads the conformance file's 'points' (for --what pixels) or its
'query_pixels' (for backward_taylor, backward_exact), in order, and writes one CSV row per input:

  pixels:            header u,v          (pixels; (0, 0) is the centre of the top-left pixel)
  backward_*:        header theta,phi    (radians; θ in [0, π], φ in (−π, π] or [0, 2π))

A row whose cells include the word 'unsupported' is a refusal; --nan-unsupported reads NaN cells
the same way (otherwise NaN or inf fails). Files with "convention": "kb4" give the parameters as
fx, fy, cx, cy, k1..k4.

Rows are graded by tier: on the axis, below 90°, 90° and beyond. --domain front (an API on the
plane Z = 1, x/z and y/z) leaves the tier "90° and beyond" ungraded, whatever your output holds
there; in a graded tier a refusal of a row inside the file's field fails, like a wrong answer.

Grades, every row judged in pixels (backward rays re-projected with the reference model):
  EXACT  every compared row within 1e-9 px
  PASS   within the tolerance (default 1e-3 px, docs/conformance.md says why), "not exact"
  FAIL   a row beyond it, non-finite, or refused inside the field (the failing rows are listed,
         largest first, with a breakdown by θ band, hints and the verdict of each tier)
  NOT-COMPARED  every graded row unsupported

--batch VECTORS_DIR OUTPUTS_DIR grades every OUTPUTS_DIR/STEM.WHAT.csv (or STEM_WHAT.csv)
against VECTORS_DIR/STEM.json. --json prints the report as JSON.

Exit status: 0 EXACT or PASS (all of them, in a batch); 1 FAIL or NOT-COMPARED; 2 malformed
input or usage (one line on stderr naming the file, line and column).
"""


class OneLineParser(argparse.ArgumentParser):
    """argparse with one-line errors (exit status 2), like every other kbref error."""

    def error(self, message):
        print(f"{self.prog}: error: {message} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(EXIT_INPUT)


def positive_int(text: str) -> int:
    """An argument that must be a whole number ≥ 1 (``--max-nfev 0`` is not "no limit")."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"{n} is not a positive number of evaluations")
    return n


def positive_float(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (np.isfinite(x) and x > 0):
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive finite number")
    return x


def output_path(text: str) -> str:
    if text == "":
        raise argparse.ArgumentTypeError("an empty file name (use - or leave --out out for standard output)")
    return text


def build_parser(more_commands=()) -> argparse.ArgumentParser:
    """The parser of the core commands; each of ``more_commands`` (a function of the subparsers
    object) adds its own (``kbref.cli``: export, import)."""
    ap = OneLineParser(prog="kbref", description="Kannala–Brandt generic camera model (TPAMI 2006), reference "
                                                 "implementation. Exit status: docs/exit-status.md.")
    from . import __version__
    ap.add_argument("--version", action="version", version=f"kbref {__version__}")
    ap.add_argument("--engine", choices=("c", "numpy"), default=None,
                    help="c: the compiled engine (the default when `make setup` has built it); numpy: the "
                         "reference code (same results to 1e-12 px)")
    sub = ap.add_subparsers(dest="cmd", required=True, parser_class=OneLineParser)

    sp = sub.add_parser("project", help="project camera-frame points (CSV X,Y,Z) to pixels (u,v)")
    sp.add_argument("model", help="MODEL.json with 'model' and 'params' (docs/formats.md)")
    sp.add_argument("points", help="CSV with header X,Y,Z")
    sp.add_argument("--out", type=output_path, help="write here (atomically) instead of stdout")
    sp.set_defaults(func=cmd_project)

    sp = sub.add_parser("backproject", help="back-project pixels (CSV u,v) to rays (theta,phi,x,y,z)")
    sp.add_argument("model")
    sp.add_argument("pixels", help="CSV with header u,v")
    sp.add_argument("--exact", action="store_true",
                    help="exact inverse of the asymmetric distortion (default: the paper's Eq. 16)")
    sp.add_argument("--out", type=output_path)
    sp.set_defaults(func=cmd_backproject)

    sp = sub.add_parser("calibrate", help="calibrate a camera from kbref-observations-1 JSON (Section 4)")
    sp.add_argument("observations", help="OBS.json (docs/formats.md)")
    sp.add_argument("--model", required=True, choices=models.names())
    sp.add_argument("--no-centroid-correction", action="store_true",
                    help="fit projected circle centres instead of centroids (Section 4.2 off)")
    sp.add_argument("--out", type=output_path, help="RESULT.json (written atomically); default stdout")
    sp.add_argument("--max-nfev", type=positive_int, default=None, help="evaluation limit per stage (≥ 1)")
    sp.add_argument("--verbose", action="store_true", help="one line per stage on stderr")
    sp.add_argument("--step4", choices=("staged", "paper"), default="staged",
                    help="staged: kbref's p6 -> p9 -> p23 with two p23 starts (NOT IN PAPER, default); "
                         "paper: one LM run of the model from Steps 1-3, as Section 4.1 prints it")
    g = sp.add_mutually_exclusive_group()
    g.add_argument("--held-out-views", metavar="ID,ID,…", default=None,
                   help="views to leave out of the fit and evaluate afterwards (replaces the file's held_out_views)")
    g.add_argument("--held-out-every", metavar="K", type=positive_int, default=None,
                   help="leave out every K-th view, the ids in natural order (kbref compare's default rule, K = 5)")
    sp.add_argument("--reject-outliers", type=positive_float, metavar="K", default=None,
                    help="drop points beyond K robust sigmas and refit (NOT IN PAPER; off by default)")
    sp.set_defaults(func=cmd_calibrate)

    sp = sub.add_parser("evaluate", help="per-view RMS of observations under a calibration result; views it "
                                         "was not fitted to get their pose fitted with the intrinsics fixed")
    sp.add_argument("result", help="RESULT.json of kbref calibrate")
    sp.add_argument("observations", help="OBS.json (kbref-observations-1)")
    sp.add_argument("--out", type=output_path, help="write the report (JSON) here; default stdout")
    sp.set_defaults(func=cmd_evaluate)

    sp = sub.add_parser("uncertainty", help="how far a calibration's pixel may be from the true camera's, from the "
                                            "noise only (not model error: kbref diff, crossvalidate), per "
                                            "camera-frame point or over a grid of pixels")
    sp.add_argument("result", help="RESULT.json of kbref calibrate (p6, p9, p23)")
    sp.add_argument("observations", help="the OBS.json it was calibrated on")
    sp.add_argument("points", nargs="?", help="CSV X,Y,Z of camera-frame points, σ at their range (a near point "
                                                "and its direction at infinity differ: the poses' uncertainty moves "
                                                "near points; or use --grid N)")
    sp.add_argument("--grid", type=positive_int, help="an N x N grid of pixels inside the field of view (their "
                                                      "directions, at infinity)")
    sp.add_argument("--frame", choices=("boards", "camera"), default="boards",
                    help="boards: the point fixed relative to the calibration targets (default, mrcal's choice); "
                         "camera: fixed in the camera frame (docs/formats.md)")
    sp.add_argument("--out", type=output_path, help="CSV to write; default stdout")
    sp.set_defaults(func=cmd_uncertainty)

    sp = sub.add_parser("check", help="grade another implementation's outputs against a conformance file",
                        description="Grade another implementation's outputs (EXACT, PASS, FAIL) against a "
                                    "kbref-conformance-1 file.",
                        epilog=CHECK_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    sp.add_argument("vectors", help="a kbref-conformance-1 JSON file (with --batch: a folder of them)")
    sp.add_argument("output", help="your outputs as CSV: u,v for pixels; theta,phi for backward "
                                   "(with --batch: a folder of STEM.WHAT.csv)")
    sp.add_argument("--what", choices=("pixels", "backward_taylor", "backward_exact"), default="pixels")
    sp.add_argument("--tolerance-px", type=positive_float, metavar="X", default=None,
                    help="PASS tolerance in pixels (default 1e-3)")
    sp.add_argument("--exact", action="store_true", help="only EXACT passes (tolerance 1e-9 px)")
    sp.add_argument("--domain", choices=("full", "front"), default="full",
                    help="what your API can express: full (3-D points and rays, the default) or front (points "
                         "on the plane Z = 1, x/z and y/z: rays at or beyond 90° are then not graded, whatever "
                         "your output holds there)")
    sp.add_argument("--require-all", action="store_true",
                    help="every row must be answered, whatever --domain says (default: a refusal fails inside "
                         "the field of a graded tier, and rows outside --domain are not graded)")
    sp.add_argument("--nan-unsupported", action="store_true", help="read NaN outputs as unsupported rows")
    sp.add_argument("--json", action="store_true", help="print the report as JSON")
    sp.add_argument("--batch", action="store_true", help="VECTORS and OUTPUT are folders (see below)")
    sp.set_defaults(func=cmd_check)
    for add in more_commands:
        add(sub)
    return ap


def run(ap: argparse.ArgumentParser, argv=None) -> int:
    """Parse and run one command with kbref's error rules (module docstring)."""
    from .io import Interrupted, flush_stdout, install_signal_handlers, silence_stdout
    install_signal_handlers()
    try:
        a = ap.parse_args(argv)
    except KeyboardInterrupt:
        return 130
    cmd = f"{ap.prog} {a.cmd}"
    if a.engine is not None:
        from . import compute
        compute.use(a.engine)                           # every computation of this command

    def fail(msg: str, status: int) -> int:
        try:
            print(f"{cmd}: {' '.join(str(msg).split())}", file=sys.stderr)
        except (OSError, ValueError):
            pass
        return status
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")          # results are checked for finiteness instead
            status = a.func(a)
        flush_stdout()                                  # a full stdout is an error here, not at exit
        return status
    except KbrefError as e:
        return fail(f"error: {e}", EXIT_INPUT)
    except BrokenPipeError:
        silence_stdout()                                # the reader stopped reading: nothing is wrong
        return EXIT_OK
    except KeyboardInterrupt:
        return fail("interrupted", 130)
    except Interrupted as e:
        return fail(f"terminated by signal {e.signum}", 128 + e.signum)
    except ModuleNotFoundError as e:             # an optional peer (mrcal, …) this command needs
        return fail(f"error: this command needs the Python module {e.name!r}, which is not installed "
                    "(kbref info lists what is found)", EXIT_INPUT)
    except MemoryError:
        return fail("error: out of memory", EXIT_INPUT)
    except RecursionError:
        return fail("error: input nested too deeply", EXIT_INPUT)
    except OSError as e:
        return fail(f"error: {getattr(e, 'filename', None) or ''} {e.strerror or e}", EXIT_INPUT)
    except Exception as e:  # noqa: BLE001 - the last line of defence: one line, never a traceback
        return fail(f"internal error (a bug in kbref; please report it with the command): "
                    f"{type(e).__name__}: {str(e)[:200]}", EXIT_INTERNAL)


# The commands on the peers' files and on the user's own camera (export, import, compare, observations,
# residuals): compare and residuals run kbref.compare's study and plotting code.
def image_size_part(text: str) -> int:
    """One of W, H: a whole number of pixels, 1 … ``kbref.io.MAX_IMAGE_SIDE``."""
    from .io import MAX_IMAGE_SIDE
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number of pixels") from None
    if not 1 <= n <= MAX_IMAGE_SIDE:
        raise argparse.ArgumentTypeError(f"{n} is not an image side in pixels (1 … {MAX_IMAGE_SIDE})")
    return n


def cmd_export(a) -> int:
    from .interchange import export
    print(export(a.calibration, a.to, a.out, a.image_size), file=sys.stderr)
    return EXIT_OK


def cmd_import(a) -> int:
    from .interchange import import_model
    print(import_model(a.file, a.fmt, a.out), file=sys.stderr)
    return EXIT_OK


def cmd_compare(a) -> int:
    """Every kbref model and every peer on the user's observations (compare/studies/comparison.py,
    the code make tables runs on the real fixtures)."""
    from pathlib import Path
    from . import observations
    from .compare.studies.comparison import write_user_camera
    from .io import check_folder, staged_folder
    out = Path(a.out)
    check_folder(out, {"comparison.csv": "file", "comparison.md": "file", "per_view.csv": "file",
                       "calibrations": "folder", "figures": "folder"})
    from .calibration import ensure_nominal
    obs = observations.load(a.observations)
    if not _held_out_from_arguments(obs, a) and not obs.held_out:   # the default: calibrate --held-out-every 5
        from .compare.common.experiments import DEFAULT_HELD_OUT_EVERY, DEFAULT_MIN_VIEWS
        if len(obs.views) >= DEFAULT_MIN_VIEWS:
            obs.held_out = observations.every_kth([v.id for v in obs.views], DEFAULT_HELD_OUT_EVERY)
    obs, _ = ensure_nominal(obs)                # the peers' seeds need a focal length too
    wide = {"yes": True, "no": False}.get(a.wide, obs.nominal.theta_max_deg > 60)
    log = (lambda s: print(s, file=sys.stderr)) if a.verbose else (lambda s: None)
    with staged_folder(out) as stage:               # the folder appears whole, or stays as it was
        rows = write_user_camera(obs, stage, a.label or obs.name, wide, log)
    ok = sum(r["status"] == "ok" for r in rows)
    print(f"kbref compare: {len(rows)} models on {a.observations} ({ok} ok, {len(rows) - ok} with a status; held out: "
          f"{len(obs.held_out)} view(s){' (' + _some_ids(obs.held_out) + ')' if obs.held_out else ''}); "
          f"wrote {out}/comparison.csv, comparison.md, per_view.csv, calibrations/, figures/", file=sys.stderr)
    return EXIT_OK


def cmd_residuals(a) -> int:
    """A calibration's residuals on its own views: per-view RMS on stdout, the vector plot in
    --out (compare/common/plotting.residual_figure)."""
    from . import observations
    from .io import check_output, load_json
    from .result import Calibration
    from .evaluation import fitted_views
    from .compare.common.plotting import residual_figure
    check_output(a.out)
    try:
        cal = Calibration.from_json(load_json(a.result, "calibration result"))
        cal.vector
    except KbrefError as e:
        raise type(e)(f"{a.result}: {str(e).replace('calibration result: ', '')}") from None
    obs = fitted_views(cal, observations.load(a.observations), a.observations)
    residual_figure(obs, cal, a.out, f"{a.result}: {cal.model}", a.scale)
    print("view,n_points,rms_px")
    for v in cal.per_view or []:
        if not v.get("held_out"):
            print(f"{v['id']},{v['n_points']},{v['rms_px']:.4f}")
    print(f"kbref residuals: {len(obs.views)} views, RMS {cal.rms_px:.4f} px; data reach θ = "
          f"{np.degrees(cal.theta_data_max or 0):.1f}° of θmax = {np.degrees(cal.theta_max or np.pi):.1f}°; "
          f"wrote {a.out}", file=sys.stderr)
    return EXIT_OK


def add_residuals(sub) -> None:
    r = sub.add_parser("residuals", help="a calibration's residuals: per-view RMS and a vector plot (PNG)")
    r.add_argument("result", help="RESULT.json of kbref calibrate")
    r.add_argument("observations", help="the OBS.json it was fitted to (its views matched by id)")
    r.add_argument("--out", required=True, type=output_path, help="the plot, PNG")
    r.add_argument("--scale", type=positive_float, default=None,
                   help="vectors drawn ×SCALE (default: the largest 1, 2 or 5 × 10^k that keeps neighbouring arrows "
                        "apart and every tip inside the image; the title says which)")
    r.set_defaults(func=cmd_residuals)


def add_compare(sub) -> None:
    c = sub.add_parser("compare", help="every kbref model and every peer (OpenCV, mrcal) on your observations")
    c.add_argument("observations", help="OBS.json (kbref-observations-1); held_out_views are evaluated, not fitted")
    c.add_argument("--out", required=True, type=output_path, help="a folder for comparison.csv, .md, per_view.csv, …")
    c.add_argument("--label", help="the camera's name in the tables (default: the observations' name)")
    c.add_argument("--wide", choices=("auto", "yes", "no"), default="auto",
                   help="also OpenCV's fisheye model and mrcal's splined model (auto: nominal θmax above 60°)")
    c.add_argument("--verbose", action="store_true", help="one line per model on stderr")
    g = c.add_mutually_exclusive_group()
    g.add_argument("--held-out-views", metavar="ID,ID,…", help="the views to hold out (replaces the file's held_out_views)")
    g.add_argument("--held-out-every", metavar="K", type=positive_int,
                   help="hold out every K-th view, ids in natural order (default, without held_out_views in the "
                        "file: K = 5 for 6 views or more, as kbref calibrate --held-out-every 5)")
    c.set_defaults(func=cmd_compare)


def _board(text: str):
    try:
        nx, ny = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not NXxNY inner corners (e.g. 10x10)") from None
    if nx < 2 or ny < 2:
        raise argparse.ArgumentTypeError(f"{text!r}: a board needs at least 2x2 inner corners")
    return nx, ny


def cmd_observations(a) -> int:
    """Corner data → kbref-observations-1 (``importers``)."""
    import json
    from .io import check_output, write_output
    from . import importers as imp
    check_output(a.out)
    nominal = imp.parse_nominal(a.nominal)
    if a.format in ("mrgingham", "images") and (a.board is None or a.spacing is None):
        raise InputError(f"{a.format}: give --board NXxNY and --spacing S")
    if (a.charuco or a.detector != "auto" or a.circle_grid or a.asymmetric) and a.format != "images":
        raise InputError(f"--charuco, --circle-grid and --detector are for the images format, not {a.format}")
    if a.circle_grid and a.charuco:
        raise InputError("give --circle-grid or --charuco, not both")
    if a.circle_grid and a.circle_radius is None:
        raise InputError("--circle-grid: give --circle-radius R (the circles' radius, in the unit of --spacing: the "
                         "centroid correction of Section 4.2 needs it)")
    if a.asymmetric and not a.circle_grid:
        raise InputError("--asymmetric is for --circle-grid")
    if a.format in ("mrgingham", "babelcalib", "opencv", "opencv-xml") and not a.image_size:
        raise InputError(f"{a.format}: give --image-size W H (the format does not hold it)")
    if a.format == "mrgingham":
        if len(a.inputs) != 1:
            raise InputError("mrgingham: give one corners.vnl")
        d = imp.from_mrgingham(a.inputs[0], a.board, a.spacing, a.image_size, nominal, a.name)
    elif a.format == "babelcalib":
        if len(a.inputs) != 1:
            raise InputError("babelcalib: give the dataset's folder (with its .dsc and corners/)")
        d = imp.from_babelcalib(a.inputs[0], a.image_size, nominal, a.name or "babelcalib")
    elif a.format in ("opencv", "opencv-xml"):  # opencv-xml: the old name, the same reader (cv2.FileStorage)
        if len(a.inputs) != 2:
            raise InputError(f"{a.format}: give OBJECT_POINTS IMAGE_POINTS (two FileStorage files: XML, YAML or JSON)")
        keys = [k.strip() for k in a.keys.split(",") if k.strip()] if a.keys else None
        d = imp.from_opencv(a.inputs[0], a.inputs[1], a.image_size, nominal, a.name or "opencv", keys)
    elif a.format == "bouguet":
        if len(a.inputs) != 1:
            raise InputError("bouguet: give one calib_data.mat")
        d = imp.from_bouguet(a.inputs[0], nominal, a.name)
    notes = []                                  # per-image notes: printed on success (a failure is one line)
    if a.format == "images":
        charuco = None
        if a.charuco:
            if a.marker_size is None:
                raise InputError("--charuco: give --marker-size M (the ArUco markers' side, in the unit of --spacing)")
            charuco = imp.charuco_board(a.board, a.spacing, a.marker_size, a.dictionary)
        detectors = imp.DETECTORS if a.detector == "auto" else (a.detector,)
        circles = {"radius": a.circle_radius, "asymmetric": a.asymmetric} if a.circle_grid else None
        d = imp.from_images(a.inputs, a.board, a.spacing, nominal, a.name or "images", log=notes.append,
                            detectors=detectors, charuco=charuco, circles=circles)
    write_output(a.out, json.dumps(d) + "\n")
    for note in notes:
        print(f"kbref observations: warning: {note}", file=sys.stderr)
    print(f"kbref observations: {len(d['views'])} view(s), {sum(len(v['image_points']) for v in d['views'])} points "
          f"→ {a.out}", file=sys.stderr)
    return EXIT_OK


def add_observations(sub) -> None:
    o = sub.add_parser("observations", help="corner data → OBS.json: mrgingham's corners.vnl, chessboard images, a "
                                            "BabelCalib dataset, OpenCV FileStorage point lists, Bouguet's MATLAB "
                                            "calib_data.mat")
    o.add_argument("format", choices=("mrgingham", "images", "babelcalib", "opencv", "opencv-xml", "bouguet"))
    o.add_argument("inputs", nargs="+", help="corners.vnl (mrgingham); the image files (images); the dataset folder "
                                             "(babelcalib); OBJECT_POINTS IMAGE_POINTS, OpenCV FileStorage XML, YAML or JSON (opencv; opencv-xml is "
                                             "its old name); "
                                             "calib_data.mat of Bouguet's MATLAB toolbox (bouguet)")
    o.add_argument("--board", type=_board, help="inner corners NXxNY (mrgingham, images; mrgingham: its --gridn N, NxN); "
                                                "with --charuco: the board's squares NXxNY")
    o.add_argument("--detector", choices=("auto", "sb", "sb-exhaustive", "classic"), default="auto",
                   help="images: the chessboard detector (auto: findChessboardCornersSB, then with its exhaustive "
                        "flags, then the classic findChessboardCorners with adaptive threshold)")
    o.add_argument("--charuco", action="store_true", help="images: a ChArUco board (cv2.aruco) instead of a chessboard")
    o.add_argument("--circle-grid", action="store_true",
                   help="images: a grid of NXxNY circles (--board) instead of a chessboard, found by cv2.findCirclesGrid; "
                        "--spacing is the centres' distance, --circle-radius their radius (target type 'circles')")
    o.add_argument("--asymmetric", action="store_true", help="--circle-grid: OpenCV's asymmetric grid layout")
    o.add_argument("--circle-radius", type=positive_float, help="--circle-grid: the circles' radius (unit of --spacing)")
    o.add_argument("--marker-size", type=positive_float, help="--charuco: the markers' side (unit of --spacing)")
    o.add_argument("--dictionary", default="DICT_4X4_50", help="--charuco: the ArUco dictionary (default DICT_4X4_50)")
    o.add_argument("--spacing", type=positive_float, help="square size, in the unit of the result (mrgingham, images)")
    o.add_argument("--nominal", default=None,
                   help="PROJECTION:F_PX:THETA_MAX_DEG, e.g. equidistance:350:80; without it kbref calibrate "
                        "estimates the lens (several focal starts; images of a circular fisheye: its image circle)")
    o.add_argument("--image-size", nargs=2, type=image_size_part, metavar=("W", "H"),
                   help="the images' size (mrgingham, babelcalib, opencv: their files do not hold it)")
    o.add_argument("--keys", metavar="KEY,KEY,…", help="opencv: the entries, one per view, holding the points in both "
                                                       "files (default: every entry the two files share)")
    o.add_argument("--name", help="the observations' name (default: from the input)")
    o.add_argument("--out", required=True, type=output_path, help="OBS.json to write")
    o.set_defaults(func=cmd_observations)


def add_interchange(sub) -> None:
    from .interchange import FORMATS
    e = sub.add_parser("export", help="write a kbref calibration or model in a peer's camera format")
    e.add_argument("calibration", help="RESULT.json of kbref calibrate, or a MODEL.json")
    e.add_argument("--to", required=True, choices=FORMATS)
    e.add_argument("--image-size", nargs=2, type=image_size_part, metavar=("W", "H"))
    e.add_argument("out", type=output_path, help="the camera file to write (atomically)")
    e.set_defaults(func=cmd_export)
    i = sub.add_parser("import", help="read a peer's fisheye camera file into a kbref p9 MODEL.json")
    i.add_argument("file")
    i.add_argument("--from", dest="fmt", required=True, choices=("opencv", "kalibr"))
    i.add_argument("out", type=output_path, help="MODEL.json to write (atomically)")
    i.set_defaults(func=cmd_import)


def cmd_info(a) -> int:
    """What this kbref is: its version, the engine it computes on, the optional peers it found."""
    import importlib
    import shutil
    from . import __version__, compute, engine
    print(f"kbref {__version__} ({Path(__file__).resolve().parent})")
    print(f"engine: {compute.selected()} (compiled engine {'built: ' + engine.LIBRARY.name if engine.available() else 'not built'}; "
          f"threads for large calls: {engine.threads()})")
    for mod in ("numpy", "scipy", "matplotlib", "cv2", "mrcal"):
        try:
            m = importlib.import_module(mod)
            print(f"{mod}: {getattr(m, '__version__', 'found')}")
        except ImportError:
            print(f"{mod}: not found" + (" (kbref compare and export --to mrcal need it)" if mod == "mrcal" else ""))
    octave = shutil.which("octave-cli") or shutil.which("octave")
    print(f"octave: {octave or 'not found (the toolbox parity of make tables needs it)'}")
    from .oracle import vector_dir
    try:
        print(f"conformance vectors: {len(list(vector_dir().glob('*.json')))} files in {vector_dir()}")
    except KbrefError as e:
        print(f"conformance vectors: {e}")
    return EXIT_OK


def cmd_vectors(a) -> int:
    """The shipped conformance files: list them, or copy them into a folder (kbref check's input)."""
    import shutil
    from .oracle import vector_files
    if a.action == "export" and not a.out:
        raise InputError("export: give the folder to copy the files into")
    if a.action == "list" and a.out:
        raise InputError(f"list takes no folder (got {a.out!r}); export copies the files into one")
    files = vector_files(a.convention, a.model)
    if a.action == "list":
        from .check import load_vectors
        print("file,model,convention,points,query_pixels")
        for f in files:
            d = load_vectors(f)
            print(f"{f.name},{d['model']},{d.get('convention', 'paper')},{len(d['points'])},{len(d['query_pixels'])}")
        return EXIT_OK
    out = Path(a.out)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a folder")
    clash = [f.name for f in files if (out / f.name).exists()]
    if clash:
        raise InputError(f"{out}: {clash[0]} exists already ({len(clash)} of the files); choose an empty folder")
    staging = out.with_name(f".{out.name}.kbref-tmp")
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    for f in files:
        shutil.copyfile(f, staging / f.name)
    out.mkdir(exist_ok=True)
    for f in files:
        (staging / f.name).replace(out / f.name)
    staging.rmdir()
    print(f"kbref vectors: {len(files)} conformance files → {out}", file=sys.stderr)
    return EXIT_OK


def add_info(sub) -> None:
    i = sub.add_parser("info", help="version, active engine, optional peers found")
    i.set_defaults(func=cmd_info)
    v = sub.add_parser("vectors", help="the shipped conformance files: list, or export into a folder")
    v.add_argument("action", choices=("list", "export"))
    v.add_argument("out", nargs="?", help="export: the folder to copy them into")
    v.add_argument("--convention", choices=("paper", "kb4"), help="only the files of this convention")
    v.add_argument("--model", choices=("p6", "p9", "p23"), help="only the files of this model")
    v.set_defaults(func=cmd_vectors)


def _diff_outputs(res, out, a_label, b_label) -> None:
    """DIR/diff.csv and DIR/diff.png of ``diff.difference``'s result (each written atomically)."""
    from .diff import plot_difference
    from .io import format_csv, write_output
    q = res["q"].reshape(-1, 2)
    sig = res["sigma_px"].ravel() if res["sigma_px"] is not None else np.full(len(q), np.nan)
    cols = np.column_stack([q, res["theta_deg"].ravel(), res["diff_px"].ravel(), sig, res["in_region"].ravel()])
    text = format_csv(("u", "v", "theta_deg", "diff_px", "sigma_px", "in_region"), cols.astype(float))
    out.mkdir(exist_ok=True)
    write_output(out / "diff.csv", text)
    plot_difference(res, out / "diff.png", f"{b_label} against {a_label}")


def _diff_out_folder(text, entries):
    from .io import check_folder
    out = Path(text)
    check_folder(out, entries)
    return out


def cmd_diff(a) -> int:
    """The projection difference of two calibrations (kbref.diff), with its predicted σ and a verdict."""
    from . import cameras, diff
    out = _diff_out_folder(a.out, {"diff.csv": "file", "diff.png": "file"}) if a.out else None
    obs = list(a.observations or []) + [None, None]
    A = cameras.read_camera(a.a, obs[0])
    B = cameras.read_camera(a.b, obs[1])
    res = diff.difference(A, B, region=a.region, focus_deg=a.focus, columns=a.gridn, focus_radius_px=a.focus_radius)
    if out is not None:
        from .io import staged_folder
        with staged_folder(out) as stage:
            _diff_outputs(res, stage, A.label, B.label)
    print(f"kbref diff: {diff.summary(res, f'{A.label} ({A.kind})', f'{B.label} ({B.kind})')}"
          + (f"; wrote {out}/diff.csv, diff.png" if out is not None else ""), file=sys.stderr)
    return EXIT_OK


def cmd_crossvalidate(a) -> int:
    """Calibrate on disjoint view sets, difference them (kbref.diff.crossvalidate)."""
    from . import diff, observations
    out = _diff_out_folder(a.out, {"diff.csv": "file", "diff.png": "file"}) if a.out else None
    obs = observations.load(a.observations)
    results = diff.crossvalidate(obs, a.model, a.split, centroid=None if not a.no_centroid_correction else False)
    if out is not None:
        from .io import staged_folder
        with staged_folder(out) as stage:
            for k, r in enumerate(results):
                _diff_outputs(r["diff"], stage / (f"split{k}" if len(results) > 1 else "."), r["labels"][0], r["labels"][1])
    for k, r in enumerate(results):
        print(f"kbref crossvalidate: {a.model}, split {r['split']}: {diff.summary(r['diff'], r['labels'][0], r['labels'][1])}",
              file=sys.stderr)
    print(diff.crossvalidate_verdict(a.model, results), file=sys.stderr)
    return EXIT_OK


def add_diff(sub) -> None:
    d = sub.add_parser("diff", help="are two calibrations the same camera? their projection difference over the "
                                    "image (after the rotation their frames imply), its predicted σ and a verdict")
    d.add_argument("a", metavar="A", help="a camera file: kbref result or model JSON, OpenCV FileStorage, mrcal "
                                         ".cameramodel, Kalibr camchain, COLMAP cameras.txt")
    d.add_argument("b", metavar="B", help="another, of any of those formats")
    d.add_argument("--observations", action="append", metavar="OBS.json",
                   help="the observations a kbref result was fitted to, when its own 'observations' field does not "
                        "name them (give it once for A, twice for A then B)")
    g = d.add_mutually_exclusive_group()
    g.add_argument("--region", choices=("data", "image"), default="data",
                   help="where the rotation is fitted and the summary taken: data (default; the field A's, else B's, "
                        "calibration data reach) or image (every pixel both cameras cover)")
    g.add_argument("--focus", type=positive_float, metavar="THETA_DEG", help="within this incidence angle of A's axis")
    g.add_argument("--focus-radius", type=positive_float, metavar="PX",
                   help="within this many pixels of the image centre (mrcal's focus_radius)")
    d.add_argument("--gridn", type=positive_int, default=60, help="grid columns (mrcal's default 60)")
    d.add_argument("--out", help="a folder for diff.csv (u, v, theta_deg, diff_px, sigma_px, in_region) and diff.png")
    d.set_defaults(func=cmd_diff)
    c = sub.add_parser("crossvalidate", help="calibrate on disjoint view sets and difference them: model error "
                                             "against sampling error")
    c.add_argument("observations", help="OBS.json (kbref-observations-1)")
    c.add_argument("--model", required=True, choices=("p6", "p9", "p23"))
    c.add_argument("--split", default="odd-even", help="halves (first and second half of the views), odd-even "
                                                       "(default) or K (K seeded random halvings)")
    c.add_argument("--no-centroid-correction", action="store_true")
    c.add_argument("--out", help="a folder for diff.csv and diff.png (split<k>/ for K > 1)")
    c.set_defaults(func=cmd_crossvalidate)


PRODUCT_COMMANDS = (add_interchange, add_compare, add_observations, add_residuals, add_info, add_diff)


def main(argv=None) -> int:
    return run(build_parser(PRODUCT_COMMANDS), argv)


if __name__ == "__main__":
    sys.exit(main())
