"""``make bench-stream``: time and peak memory of ``kbref project`` / ``backproject`` / ``check``
on large CSVs, measured with ``/usr/bin/time -v`` (GNU time) in a child process.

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


def _timed(args) -> dict:
    r = subprocess.run(["/usr/bin/time", "-v", sys.executable, "-m", "kbref", *map(str, args)],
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
        for n in a.rows:
            pts = scratch / f"points_{n}.csv"
            _write_points(pts, n)
            uv = scratch / f"uv_{n}.csv"
            for op, inp, out in (("project", pts, uv), ("backproject", None, scratch / f"rays_{n}.csv")):
                src = inp if inp is not None else uv
                t = _timed([op, MODEL, src, "--out", out])
                rows.append({"operation": op, "rows": n, "input_mb": round(src.stat().st_size / 2 ** 20, 1),
                             "wall_s": round(t["wall_s"], 2), "us_per_row": round(1e6 * t["wall_s"] / n, 3),
                             "max_rss_mb": round(t["max_rss_mb"], 1)})
                print(f"  {op:<12} {n:>10} rows ({rows[-1]['input_mb']:7.1f} MB): {t['wall_s']:7.1f} s, "
                      f"{rows[-1]['us_per_row']:.2f} µs/row, peak memory {t['max_rss_mb']:.0f} MB", flush=True)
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
