"""The ``kbref`` command line. NOT IN PAPER (kbref's own interface).

  kbref project MODEL.json POINTS.csv             → u,v
  kbref backproject MODEL.json PIXELS.csv [--exact] → theta,phi,x,y,z
  kbref check VECTORS.json THEIR_OUTPUT.csv [--what pixels|backward_taylor|backward_exact]
  kbref calibrate OBS.json --model p6|p9|p23|delta8 [--no-centroid-correction] --out RESULT.json

Exit status: 0 success; 1 ``check`` found outputs beyond tolerance; 2 bad input or
degenerate data; 3 a calibration that did not converge (its result says NOT CONVERGED).

Any bad input exits with status 2 and one line on stderr naming the file, field or line and
what was expected; no traceback. Output goes to stdout (or ``--out FILE``, written atomically).
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from . import models
from .errors import KbrefError


def _emit(text: str, out: str | None) -> None:
    if out:
        from .io import atomic_write_text
        atomic_write_text(out, text)
    else:
        sys.stdout.write(text)


def cmd_project(a) -> int:
    from . import forward
    from .io import format_csv, load_model, read_csv
    p, tm, _, _ = load_model(a.model)
    X = read_csv(a.points, ("X", "Y", "Z"))
    if len(X) == 0:
        raise KbrefError(f"{a.points}: no points (expected at least one row after the header)")
    zero = np.flatnonzero(np.all(X == 0, axis=1))
    if zero.size:
        raise KbrefError(f"{a.points}: line {zero[0] + 2}: the point (0,0,0) is the camera centre and has no direction")
    theta, _ = forward.directions(X)
    bad = np.flatnonzero(theta > tm * (1 + 1e-15))
    if bad.size:
        # the first offending row with its own θ; the count and the worst one after it
        worst = bad[np.argmax(theta[bad])]
        more = (f" ({bad.size} rows beyond θmax; the largest, θ = {np.degrees(theta[worst]):.6g}°, at line {worst + 2})"
                if bad.size > 1 else "")
        raise KbrefError(f"{a.points}: line {bad[0] + 2}: the point lies at θ = {np.degrees(theta[bad[0]]):.6g}°, "
                         f"beyond the model's θmax = {np.degrees(tm):.6g}°{more}")
    try:
        uv = forward.project(X, p, theta_max=tm)
    except KbrefError as e:
        raise KbrefError(f"{a.points}: {e}") from None
    _emit(format_csv(("u", "v"), uv), a.out)
    return 0


def cmd_backproject(a) -> int:
    from . import backward, forward
    from .io import format_csv, load_model, read_csv
    p, tm, _, size = load_model(a.model)
    uv = read_csv(a.pixels, ("u", "v"))
    if len(uv) == 0:
        raise KbrefError(f"{a.pixels}: no pixels (expected at least one row after the header)")
    if size is not None:
        out = np.flatnonzero(forward.outside_image(uv, size))
        if out.size:
            i = out[0]
            raise KbrefError(f"{a.pixels}: line {i + 2}: pixel ({uv[i, 0]:g}, {uv[i, 1]:g}) is outside "
                             f"the {size[0]}x{size[1]} image of {a.model}")
    try:
        theta, phi = backward.backproject(uv, p, tm, exact=a.exact)
    except KbrefError as e:
        # pixels outside the image of the field of view: name the first one (Eq. 16's inverse
        # is used to find it: the exact one may be what failed)
        far = np.flatnonzero(~backward.pixels_in_field(uv, p, tm, exact=False))
        where = f"line {far[0] + 2}: pixel ({uv[far[0], 0]:g}, {uv[far[0], 1]:g}) is outside the field of view " \
                f"(θmax = {np.degrees(tm):g}°): " if far.size else ""
        raise KbrefError(f"{a.pixels}: {where}{e}") from None
    rays = backward.ray(theta, phi)
    _emit(format_csv(("theta", "phi", "x", "y", "z"), np.column_stack([theta, phi, rays])), a.out)
    return 0


def cmd_calibrate(a) -> int:
    import json
    from . import calibration, observations
    from .io import atomic_write_json
    obs = observations.load(a.observations)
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
        raise KbrefError(f"{a.observations}: {e}") from None
    for w in cal.warnings:
        print(f"kbref calibrate: warning: {w}", file=sys.stderr)
    out = cal.to_json()
    out["observations"] = str(a.observations)
    if a.out:
        atomic_write_json(a.out, out)
    else:
        print(json.dumps(out, indent=1))
    status = "converged" if cal.converged else "NOT CONVERGED"
    print(f"kbref calibrate: {a.model} on {a.observations}: RMS {cal.rms_px:.6f} px over {cal.n_points} points "
          f"in {cal.n_views} view(s), {status} ({cal.termination}), {cal.wall_s:.2f} s", file=sys.stderr)
    return 0 if cal.converged else 3


def cmd_check(a) -> int:
    from .check import run_check
    return run_check(a.vectors, a.output, a.what, a.require_all)


class OneLineParser(argparse.ArgumentParser):
    """argparse with one-line errors (exit status 2), like every other kbref error."""

    def error(self, message):
        print(f"{self.prog}: error: {message} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(2)


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog="kbref", description="Kannala–Brandt generic camera model (TPAMI 2006), reference implementation.")
    sub = ap.add_subparsers(dest="cmd", required=True)

    sp = sub.add_parser("project", help="project camera-frame points (CSV X,Y,Z) to pixels (u,v)")
    sp.add_argument("model", help="MODEL.json with 'model' and 'params' (docs/formats.md)")
    sp.add_argument("points", help="CSV with header X,Y,Z")
    sp.add_argument("--out", help="write here (atomically) instead of stdout")
    sp.set_defaults(func=cmd_project)

    sp = sub.add_parser("backproject", help="back-project pixels (CSV u,v) to rays (theta,phi,x,y,z)")
    sp.add_argument("model")
    sp.add_argument("pixels", help="CSV with header u,v")
    sp.add_argument("--exact", action="store_true",
                    help="exact inverse of the asymmetric distortion (default: the paper's Eq. 16)")
    sp.add_argument("--out")
    sp.set_defaults(func=cmd_backproject)

    sp = sub.add_parser("calibrate", help="calibrate a camera from kbref-observations-1 JSON (Section 4)")
    sp.add_argument("observations", help="OBS.json (docs/formats.md)")
    sp.add_argument("--model", required=True, choices=models.names())
    sp.add_argument("--no-centroid-correction", action="store_true",
                    help="fit projected circle centres instead of centroids (Section 4.2 off)")
    sp.add_argument("--out", help="RESULT.json (written atomically); default stdout")
    sp.add_argument("--max-nfev", type=int, default=None, help="evaluation limit per stage")
    sp.add_argument("--verbose", action="store_true", help="one line per stage on stderr")
    sp.add_argument("--step4", choices=("staged", "paper"), default="staged",
                    help="staged: kbref's p6 -> p9 -> p23 with two p23 starts (NOT IN PAPER, default); "
                         "paper: one LM run of the model from Steps 1-3, as Section 4.1 prints it")
    sp.add_argument("--reject-outliers", type=float, metavar="K", default=None,
                    help="drop points beyond K robust sigmas and refit (NOT IN PAPER; off by default)")
    sp.set_defaults(func=cmd_calibrate)

    sp = sub.add_parser("check", help="check another implementation's outputs against a conformance file")
    sp.add_argument("vectors", help="a kbref-conformance-1 JSON file")
    sp.add_argument("output", help="your outputs as CSV: u,v for pixels; theta,phi for backward")
    sp.add_argument("--what", choices=("pixels", "backward_taylor", "backward_exact"), default="pixels")
    sp.add_argument("--require-all", action="store_true",
                    help="rows marked 'unsupported' fail the check (default: listed, not compared)")
    sp.set_defaults(func=cmd_check)

    return ap


def main(argv=None) -> int:
    ap = build_parser()
    a = ap.parse_args(argv)
    try:
        return a.func(a)
    except KbrefError as e:
        msg = " ".join(str(e).split())
        print(f"kbref {a.cmd}: error: {msg}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
