"""``make tables``: every table and figure of the paper, and the comparison tables.

Runs the parts in paper order, prints a line per step with its wall time, and ends by
writing results/REPORT.md. ``--quick 1`` runs reduced sweeps (for a quick look); the
default reproduces the paper in full.
"""
from __future__ import annotations

import os

# one BLAS thread per process: the Section 5.3 sweep runs one process per core, and the
# matrices here are small enough that threads only add contention (set before numpy loads)
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import sys
import time
from pathlib import Path

from reference.errors import KbrefError

PARTS = []          # (key, title, function(results, quick, log) -> dict)


def part(key, title):
    def deco(fn):
        PARTS.append((key, title, fn))
        return fn
    return deco


@part("table1", "Section 3: Table 1, Figs. 1(a) and 2")
def _table1(results, quick, log):
    from compare import table1
    return table1.write(results, log)


@part("toolbox", "Parity with the authors' toolbox (golden files)")
def _toolbox(results, quick, log):
    from compare import toolbox_table
    return toolbox_table.write(results, log)


@part("table2", "Section 5.1: Table 2 on Heikkilä's data (Cosmicar), Fig. 3")
def _table2(results, quick, log):
    from compare import table2
    return table2.write(results, log, quick)


@part("realdata", "Section 5.2: Table 3, comparisons with OpenCV and mrcal, Figs. 4 and 5")
def _realdata(results, quick, log):
    from compare import realdata
    return realdata.write(results, log, quick)


@part("robustness", "Robustness: hard initialisations and outliers, kbref against the peers")
def _robustness(results, quick, log):
    from compare import robustness
    return robustness.write(results, log, quick)


@part("atlas", "Behaviour atlas: projection and unprojection at the edges of the field")
def _atlas(results, quick, log):
    from compare import atlas
    return atlas.write(results, log)


@part("synthetic", "Section 5.3: synthetic circle images, the centroid bias, Fig. 6")
def _synthetic(results, quick, log):
    from compare import fig6
    return fig6.write(results, log, quick)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m compare.tables")
    ap.add_argument("--quick", type=int, default=0, help="1: reduced sweeps")
    ap.add_argument("--results", default="results")
    ap.add_argument("--only", nargs="*", help="run only these parts: " + ", ".join(k for k, _, _ in PARTS))
    a = ap.parse_args(argv)
    results = Path(a.results)
    results.mkdir(parents=True, exist_ok=True)
    timings, summaries = {}, {}
    t_all = time.perf_counter()
    t_wall0 = time.time()
    selected = [p for p in PARTS if not a.only or p[0] in a.only]
    for n, (key, title, fn) in enumerate(selected, 1):
        print(f"[{n}/{len(selected)}] {title} ...", flush=True)
        t0 = time.perf_counter()
        try:
            summaries[key] = fn(results, bool(a.quick), lambda s: print(s, flush=True)) or {}
        except KbrefError as e:
            print(f"make tables: error in {key}: {e}", file=sys.stderr)
            return 2
        timings[key] = time.perf_counter() - t0
        print(f"      done in {timings[key]:.1f} s", flush=True)
    from compare import report
    report.write(results, timings, summaries, time.perf_counter() - t_all, bool(a.quick))
    if not a.quick:
        copied = report.copy_doc_figures(results, Path(__file__).resolve().parents[1] / "docs" / "figures",
                                         since=t_wall0)
        if copied:
            print(f"copied {len(copied)} figures to docs/figures for the per-section pages")
    print(f"wrote {results / 'REPORT.md'} (total {time.perf_counter() - t_all:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
