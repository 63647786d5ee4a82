"""``make bench`` (the command line): time and peak memory of ``kbref project`` / ``backproject`` on
large CSVs (p9 and p23 models) beside a naive numpy + OpenCV script on the same file (``NAIVE``),
measured with ``/usr/bin/time -v`` (GNU time) in a child process, the best of three runs up to 10⁶
rows (one run of 10⁷).

NOT A TEST (timings are noisy on a 2-core machine). For each size (default 10⁶ and 10⁷ rows)
it writes a points CSV (and a pixels CSV) into a scratch folder, runs the command with
``--out`` into the same folder, and reports wall time, time per row and the maximum resident
set size; results/stream_bench.csv. The inputs are removed afterwards (10⁷ rows are ~280 MB).
"""
from __future__ import annotations

import argparse
import csv
import io
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from kbref.io import atomic_write_text

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "tests" / "bad_inputs" / "model_ok.json"


def _write_points(path: Path, n: int, seed: int = 0, block: int = 1_000_000) -> None:
    rng = np.random.default_rng(seed)
    with open(path, "w") as f:
        f.write("X,Y,Z\n")
        for a in range(0, n, block):
            m = min(block, n - a)
            X = np.column_stack([rng.uniform(-1, 1, m), rng.uniform(-1, 1, m), rng.uniform(0.3, 3, m)])
            np.savetxt(f, X, fmt="%.9g", delimiter=",")


#: The naive script of issue #28, the CLI's yardstick: numpy's text reader, OpenCV's fisheye projection
#: (the p9 lens of MODEL as KB4) and numpy's text writer, on the same file.
NAIVE = """
import sys, numpy as np, cv2
X = np.loadtxt(sys.argv[1], delimiter=",", skiprows=1)
K = np.array([[330.0, 0, 640.5], [0, 331.5, 480.25], [0, 0, 1]])
D = np.array([-0.02, 0.003, -0.0004, 2e-05])
uv, _ = cv2.fisheye.projectPoints(X.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
np.savetxt(sys.argv[2], uv.reshape(-1, 2), fmt="%.17g", delimiter=",", header="u,v", comments="")
"""


def _p23_model(path: Path) -> Path:
    """The fisheye180 lens of the conformance files as a p23 model file (its asymmetric terms on)."""
    import json
    from kbref import vectors
    p, tm = vectors.lens_params("fisheye180", "p23")
    path.write_text(json.dumps({"model": "p23", "params": p.to_dict(), "theta_max": float(tm)}))
    return path


def _timed(args, python_args=("-m", "kbref")) -> dict:
    r = subprocess.run(["/usr/bin/time", "-v", sys.executable, *python_args, *map(str, args)],
                       capture_output=True, text=True, cwd=ROOT)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, args[:1]))} failed: {r.stderr.strip().splitlines()[-1:]}")
    wall = re.search(r"Elapsed \(wall clock\) time.*: (?:(\d+):)?(\d+):([\d.]+)", r.stderr)
    h, m, s = wall.groups()
    seconds = (int(h) * 3600 if h else 0) + int(m) * 60 + float(s)
    rss_kb = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", r.stderr).group(1))
    return {"wall_s": seconds, "max_rss_mb": rss_kb / 1024}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m kbref.compare.studies.stream_bench")
    ap.add_argument("--rows", type=int, nargs="+", default=[1_000_000, 10_000_000])
    ap.add_argument("--out", default="results/stream_bench.csv")
    ap.add_argument("--scratch", default=None, help="folder for the large inputs (default: a temporary one)")
    a = ap.parse_args(argv)
    if not Path("/usr/bin/time").exists():
        print("stream_bench: /usr/bin/time (GNU time, Debian package 'time') is needed", file=sys.stderr)
        return 2
    scratch = Path(a.scratch or tempfile.mkdtemp(prefix="kbref-stream-"))
    rows = []
    try:
        p23 = _p23_model(scratch / "model_p23.json")
        for n in a.rows:
            pts = scratch / f"points_{n}.csv"
            _write_points(pts, n)
            uv9, uv23 = scratch / f"uv9_{n}.csv", scratch / f"uv23_{n}.csv"
            runs = [("project p9", ["project", MODEL, pts, "--out", uv9], pts),
                    ("project p23", ["project", p23, pts, "--out", uv23], pts),
                    ("backproject p9", ["backproject", MODEL, uv9, "--out", scratch / f"rays_{n}.csv"], uv9),
                    ("backproject p23", ["backproject", p23, uv23, "--out", scratch / f"rays_{n}.csv"], uv23),
                    ("naive numpy + cv2.fisheye.projectPoints", None, pts)]
            repeat = 3 if n <= 1_000_000 else 1             # best of three where a run takes about a second
            for op, args, src in runs:
                ts = [_timed([pts, scratch / f"naive_{n}.csv"], ("-c", NAIVE)) if args is None else _timed(args)
                      for _ in range(repeat)]
                t = min(ts, key=lambda x: x["wall_s"])
                rows.append({"operation": op, "rows": n, "input_mb": round(src.stat().st_size / 2 ** 20, 1),
                             "wall_s": round(t["wall_s"], 2), "us_per_row": round(1e6 * t["wall_s"] / n, 3),
                             "max_rss_mb": round(t["max_rss_mb"], 1)})
                print(f"  {op:<40} {n:>10} rows ({rows[-1]['input_mb']:7.1f} MB): {t['wall_s']:7.1f} s, "
                      f"{rows[-1]['us_per_row']:.2f} µs/row, peak memory {t['max_rss_mb']:.0f} MB", flush=True)
            wall = {r["operation"]: r["wall_s"] for r in rows if r["rows"] == n}
            print(f"  kbref project p23 / naive script speed: "
                  f"{wall['naive numpy + cv2.fisheye.projectPoints'] / wall['project p23']:.1f}×", flush=True)
            for f in scratch.glob(f"*_{n}.csv"):
                f.unlink()
    finally:
        if a.scratch is None:
            shutil.rmtree(scratch, ignore_errors=True)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(a.out, buf.getvalue())
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
