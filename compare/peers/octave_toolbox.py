"""Adapter: GNU Octave — kbref's second implementation (compare/octave/*.m) and, for users who
have it, the authors' own MATLAB toolbox (``make parity TOOLBOX=/path``).

The contract of compare/peers/base.py: ``name``, ``version()``, ``supports``, ``project``.
The Octave code uses the toolbox's parameter layout and pixel origin (1, 1); conversions
come from reference/conversions.py.
"""
from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from kbref.conversions import params_to_toolbox, pixels_from_toolbox, pixels_to_toolbox
from .base import PeerUnavailable

HERE = Path(__file__).resolve().parent
OCTAVE_DIR = HERE / "octave"
ROOT = HERE.parents[1]


def run_octave(code: str, paths=(OCTAVE_DIR,), timeout: int = 600) -> str:
    exe = shutil.which("octave-cli")
    if not exe:
        raise PeerUnavailable("octave-cli is not installed (run `make setup`)")
    add = "".join(f"addpath('{p}');" for p in paths)
    r = subprocess.run([exe, "--no-gui", "--norc", "--no-history", "--quiet", "--eval", add + code],
                       capture_output=True, text=True, timeout=timeout)
    if r.returncode != 0:
        raise PeerUnavailable(f"octave-cli failed ({r.returncode}): {r.stderr.strip()[-500:]}")
    return r.stdout


class OctaveKB:
    """kbref's own Octave implementation of the forward and backward model."""
    name = "octave-kbref"

    @staticmethod
    def version() -> str:
        return run_octave("disp(version())").strip()

    @staticmethod
    def supports(p, X=None):
        return True, ""

    @staticmethod
    def project(p, X) -> np.ndarray:
        with tempfile.TemporaryDirectory() as d:
            np.savetxt(Path(d) / "X.csv", np.asarray(X, float), delimiter=",", fmt="%.17g")
            pt = params_to_toolbox(p)
            vec = "[" + " ".join(f"{v:.17g}" for v in pt) + "]"
            run_octave(f"X = dlmread('{d}/X.csv'); m = kb_project_points(X, {vec}); "
                       f"dlmwrite('{d}/m.csv', m, 'precision', '%.17g');")
            return pixels_from_toolbox(np.loadtxt(Path(d) / "m.csv", delimiter=",", ndmin=2))

    @staticmethod
    def run_all(out_dir: Path) -> None:
        """Every conformance file and the golden inputs, in one Octave process."""
        run_octave(f"kb_run_all('{ROOT / 'fixtures' / 'conformance'}', "
                   f"'{ROOT / 'fixtures' / 'golden' / 'kannala_toolbox'}', '{out_dir}');")


GOLDEN = ROOT / "fixtures" / "golden" / "kannala_toolbox"
GOLDEN_CASES = {
    # case: (image size, projection name of sys.projtype, circle radius (None: points))
    "synthconv": ((1280, 1024), "perspective", None),
    "synthfish": ((1280, 960), "equidistance", 60.0),
}


def _golden(name):
    return np.loadtxt(GOLDEN / name, comments="#", ndmin=2)


def golden_observations(case: str):
    """The toolbox's calibration inputs (calib_<case>_data.txt, _sys.txt) as kbref
    Observations (pixels moved to kbref's origin; the nominal lens from sys)."""
    from kbref.observations import Nominal, Observations, View
    size, proj, radius = GOLDEN_CASES[case]
    data = _golden(f"calib_{case}_data.txt")
    focal, view, mu, mv, u0, v0 = _golden(f"calib_{case}_sys.txt")[0][:6]
    views = []
    for j in np.unique(data[:, 0]).astype(int):
        rows = data[data[:, 0] == j]
        X = np.column_stack([rows[:, 1:3], np.zeros(len(rows))])
        views.append(View(str(j), X, pixels_from_toolbox(rows[:, 3:5])))
    nominal = Nominal(proj, float(focal * mu), float(view / 2))
    return Observations(f"toolbox-{case}", size, "circles" if radius else "chessboard", radius, nominal, views)


def golden_result_lines(name):
    """The numeric lines of a calib_*_result_*.txt / _stage2_*.txt file (rows differ in length)."""
    lines = [ln for ln in (GOLDEN / name).read_text().splitlines() if ln.strip() and not ln.startswith("#")]
    return [np.array(ln.split(), float) for ln in lines]


def toolbox_parity(toolbox: Path) -> int:
    """Run the authors' toolbox functions (forward projection, backward model) on the
    conformance vectors and report the differences to kbref's expected values."""
    import json
    from kbref.vectors import case_params, ray_angle
    fwd = next((n for n in ("forwardproj", "forwardproj_dh") if (toolbox / f"{n}.m").exists()), None)
    back = next((n for n in ("backproject", "backproject_dh") if (toolbox / f"{n}.m").exists()), None)
    if not fwd or not back:
        print(f"make parity: {toolbox} has no forwardproj(.m|_dh.m) and backproject(.m|_dh.m)", file=sys.stderr)
        return 2
    status = 0
    for f in sorted((ROOT / "fixtures" / "conformance").glob("*.json")):
        case = json.loads(f.read_text())
        p = case_params(case)
        pt = params_to_toolbox(p)
        vec = "[" + " ".join(f"{v:.17g}" for v in pt) + "]"
        from kbref import forward
        th, ph = forward.directions(np.array(case["points"]))
        with tempfile.TemporaryDirectory() as d:
            np.savetxt(Path(d) / "d.csv", np.column_stack([th, ph]), delimiter=",", fmt="%.17g")
            np.savetxt(Path(d) / "q.csv", pixels_to_toolbox(case["query_pixels"]), delimiter=",", fmt="%.17g")
            run_octave(f"D = dlmread('{d}/d.csv'); m = {fwd}(D, {vec}); dlmwrite('{d}/m.csv', m, 'precision', '%.17g');"
                       f"Q = dlmread('{d}/q.csv'); [t, f] = {back}(Q, {vec}, {case['theta_max']!r});"
                       f"dlmwrite('{d}/b.csv', [t(:) f(:)], 'precision', '%.17g');", paths=(toolbox,))
            m = pixels_from_toolbox(np.loadtxt(Path(d) / "m.csv", delimiter=",", ndmin=2))
            b = np.loadtxt(Path(d) / "b.csv", delimiter=",", ndmin=2)
        ep = np.nanmax(np.hypot(*(m - np.array(case["pixels"])).T))
        eb = np.nanmax(ray_angle(b, np.array(case["backward_taylor"])))
        ok = ep <= case["tolerance"]["pixels"] and eb <= 1e-10
        status |= not ok
        print(f"{f.name}: forward max {ep:.3g} px, backward (Eq. 16) max {eb:.3g} rad {'ok' if ok else 'DIFFERS'}")
    return status


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m kbref.compare.peers.octave_toolbox")
    ap.add_argument("--toolbox", required=True, help="folder with the authors' toolbox .m files")
    a = ap.parse_args(argv)
    tb = Path(a.toolbox)
    if not tb.is_dir():
        print(f"make parity: {tb} is not a folder", file=sys.stderr)
        return 2
    return toolbox_parity(tb)


if __name__ == "__main__":
    sys.exit(main())
