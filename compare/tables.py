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

from kbref.errors import KbrefError

def _realdata(results, quick, log):
    """Section 5.2: the comparison on every real camera, then Table 3 from its calibrations."""
    from kbref.compare.paper import table3
    from kbref.compare.studies import comparison
    return table3.write(results, comparison.write(results, log, quick), log)


def _uncertainty(results, quick, log):
    """Uncertainty: the Monte Carlo validation, then the maps of the real cameras (which reuse the
    comparison's calibrations when ``realdata`` ran before)."""
    from kbref.compare.studies import uncertainty_maps, uncertainty_mc
    out = uncertainty_mc.write(results, log, quick)
    uncertainty_maps.write(results, log, quick)
    return out


#: The parts in paper order: (key, title, module under compare/ whose ``write(results, log[, quick])``
#: makes it, or a function (results, quick, log) → summary, and whether it takes ``quick``).
PARTS = (
    ("table1", "Section 3: Table 1, Figs. 1(a) and 2", "paper.table1", False),
    ("toolbox", "Parity with the authors' toolbox (golden files)", "paper.toolbox_parity", False),
    ("table2", "Section 5.1: Table 2 on Heikkilä's data (Cosmicar), Fig. 3", "paper.table2", True),
    ("realdata", "Section 5.2: Table 3, comparisons with OpenCV and mrcal, Figs. 4 and 5", _realdata, True),
    ("robustness", "Robustness: hard initialisations and outliers, kbref against the peers", "studies.robustness", True),
    ("atlas", "Behaviour atlas: projection and unprojection at the edges of the field", "studies.atlas", False),
    ("synthetic", "Section 5.3: synthetic circle images, the centroid bias, Fig. 6", "paper.fig6", True),
    ("uncertainty", "Uncertainty: projection and parameter σ against Monte Carlo, maps of the real cameras "
     "(NOT IN PAPER)", _uncertainty, True),
    ("collect", "Collecting data for a fisheye: views, tilt and reach against the error (NOT IN PAPER)",
     "studies.data_collection", False),
)


#: Parts run in a background process, beside the others, at a lower priority (``os.nice``): the
#: Section 5.3 sweep is independent of every other part and parallel in itself (a process per
#: core), so it takes whatever core the sequential parts leave free. NOT IN PAPER (scheduling).
BACKGROUND = ("synthetic",)
BACKGROUND_NICE = 10


def _background(part, results, quick, conn):
    """Run one part in this (forked) process; send (status, summary or message, seconds)."""
    key, title, maker, takes_quick = part
    os.nice(BACKGROUND_NICE)
    t0 = time.perf_counter()
    try:
        out = run_part(maker, takes_quick, results, quick, lambda s: print(f"  [{key}] {s.strip()}", flush=True))
        from kbref.compare.common.plotting import CHECKED
        conn.send(("ok", dict(out or {}, _figure_checks=dict(CHECKED)), time.perf_counter() - t0))
    except KbrefError as e:
        conn.send(("error", str(e), time.perf_counter() - t0))
    except BaseException:  # noqa: BLE001 - a bug: its traceback goes to the parent, which exits 1
        import traceback
        conn.send(("crash", traceback.format_exc(), time.perf_counter() - t0))
    finally:
        conn.close()


def run_part(maker, takes_quick, results, quick, log) -> dict:
    if callable(maker):
        return maker(results, quick, log)
    import importlib
    mod = importlib.import_module(f"kbref.compare.{maker}")
    return mod.write(results, log, quick) if takes_quick else mod.write(results, log)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m kbref.compare.tables")
    ap.add_argument("--quick", type=int, default=0, help="1: reduced sweeps")
    ap.add_argument("--results", default="results")
    ap.add_argument("--no-doc-figures", action="store_true",
                    help="leave docs/figures as they are (a full run copies its figures there)")
    ap.add_argument("--only", nargs="*", help="run only these parts: " + ", ".join(k for k, *_ in PARTS))
    a = ap.parse_args(argv)
    results = Path(a.results)
    results.mkdir(parents=True, exist_ok=True)
    timings, summaries = {}, {}
    from kbref.compare.common.plotting import CHECKED
    CHECKED.clear()                                # figure_checks.md lists this run's figures only
    t_all = time.perf_counter()
    t_wall0 = time.time()
    selected = [p for p in PARTS if not a.only or p[0] in a.only]
    background = {}
    if len(selected) > 1:
        import multiprocessing
        ctx = multiprocessing.get_context("fork")
        for n, part in enumerate(selected, 1):
            if part[0] in BACKGROUND:
                print(f"[{n}/{len(selected)}] {part[1]} ... (in the background: its lines start with "
                      f"[{part[0]}])", flush=True)
                here, there = ctx.Pipe(duplex=False)
                proc = ctx.Process(target=_background, args=(part, results, bool(a.quick), there))
                proc.start()
                there.close()
                background[part[0]] = (proc, here)
    for n, (key, title, maker, takes_quick) in enumerate(selected, 1):
        if key in background:
            continue
        print(f"[{n}/{len(selected)}] {title} ...", flush=True)
        t0 = time.perf_counter()
        try:
            summaries[key] = run_part(maker, takes_quick, results, bool(a.quick), lambda s: print(s, flush=True)) or {}
        except KbrefError as e:
            print(f"make tables: error in {key}: {e}", file=sys.stderr)
            for proc, _ in background.values():
                proc.terminate()
            return 2
        timings[key] = time.perf_counter() - t0
        print(f"      done in {timings[key]:.1f} s", flush=True)
    for key, (proc, conn) in background.items():
        try:
            status, out, seconds = conn.recv()
        except EOFError:
            status, out, seconds = "crash", f"the process of part {key} ended without a result", 0.0
        proc.join()
        if status != "ok":
            print(f"make tables: error in {key}: {out}", file=sys.stderr)
            return 2 if status == "error" else 1
        from kbref.compare.common.plotting import CHECKED
        CHECKED.update(out.pop("_figure_checks", {}))                 # the background part's figures too
        summaries[key], timings[key] = out, seconds
        print(f"  [{key}] done in {seconds:.1f} s (in the background)", flush=True)
    timings = {k: timings[k] for k, *_ in selected if k in timings}       # paper order in the report
    from kbref.compare.common import report
    report.write(results, timings, summaries, time.perf_counter() - t_all, bool(a.quick))
    if not a.quick and not a.no_doc_figures:
        copied = report.copy_doc_figures(results, Path(__file__).resolve().parents[1] / "docs" / "figures",
                                         since=t_wall0)
        if copied:
            print(f"copied {len(copied)} figures to docs/figures for the per-section pages")
    print(f"wrote {results / 'REPORT.md'} (total {time.perf_counter() - t_all:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
