"""Compare two results/ folders: every number to a relative tolerance, all other text exactly.

``python -m kbref.compare.common.results_diff OLD NEW [--rtol 1e-6]`` reads every .csv, .md and .json
file of OLD (REPORT.md aside: dates and versions), finds its twin in NEW, and compares them
line by line: numbers (decimal or scientific) must agree to ``rtol`` relative (or 1e-12
absolute), the text between them must be equal. Wall times are left out: CSV columns named
``wall_s``/``seconds``, Markdown table columns headed "wall time", JSON keys ``wall_s``, and the
"(… s)" timings in log-like lines. Prints one line per difference and a summary; exit 1 if any.

NOT IN PAPER: a tool for checking that a change of code leaves the tables' numbers as they were.
"""
from __future__ import annotations

import argparse
import csv
import io
import json
import math
import re
import sys
from pathlib import Path

NUMBER = re.compile(r"[-+−]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")
TIME_COLUMNS = {"wall_s", "seconds", "points_per_second"}


def _num(s: str) -> float:
    return float(s.replace("−", "-"))


def _close(a: float, b: float, rtol: float) -> bool:
    if math.isnan(a) and math.isnan(b):
        return True
    return abs(a - b) <= max(rtol * max(abs(a), abs(b)), 1e-12)


def compare_text(a: str, b: str, rtol: float) -> str | None:
    """None when the two strings agree (numbers to rtol, text exactly), else a description."""
    ta, tb = NUMBER.split(a), NUMBER.split(b)
    na, nb = NUMBER.findall(a), NUMBER.findall(b)
    if ta != tb or len(na) != len(nb):
        return f"text differs: {a[:140]!r} | {b[:140]!r}"
    bad = [(x, y) for x, y in zip(na, nb) if not _close(_num(x), _num(y), rtol)]
    if bad:
        return "numbers differ: " + ", ".join(f"{x} vs {y}" for x, y in bad[:4])
    return None


def _csv_rows(text: str):
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        return rows
    keep = [i for i, h in enumerate(rows[0]) if h not in TIME_COLUMNS]
    return [[r[i] for i in keep if i < len(r)] for r in rows]


def _md_lines(text: str):
    out, drop = [], None
    for line in text.splitlines():
        if line.startswith("|"):
            cells = line.split("|")
            if any("wall time" in c for c in cells):
                drop = [i for i, c in enumerate(cells) if "wall time" in c]
            elif not line.startswith("|---") and drop is None:
                pass
            if drop:
                cells = [c for i, c in enumerate(cells) if i not in drop]
            out.append("|".join(cells))
        else:
            drop = None
            out.append(re.sub(r"\(\d+(\.\d+)? s\)", "(… s)", line))
    return out


def _json_strip(x):
    if isinstance(x, dict):
        return {k: _json_strip(v) for k, v in x.items() if k != "wall_s"}
    if isinstance(x, list):
        return [_json_strip(v) for v in x]
    return x


def compare_files(a: Path, b: Path, rtol: float) -> list[str]:
    ta, tb = a.read_text(), b.read_text()
    if a.suffix == ".csv":
        la = [",".join(r) for r in _csv_rows(ta)]
        lb = [",".join(r) for r in _csv_rows(tb)]
    elif a.suffix == ".md":
        la, lb = _md_lines(ta), _md_lines(tb)
    else:
        la = json.dumps(_json_strip(json.loads(ta)), indent=0, sort_keys=True).splitlines()
        lb = json.dumps(_json_strip(json.loads(tb)), indent=0, sort_keys=True).splitlines()
    if len(la) != len(lb):
        return [f"{a.name}: {len(la)} lines, {len(lb)} in the new one"]
    out = []
    for k, (x, y) in enumerate(zip(la, lb), 1):
        d = compare_text(x, y, rtol)
        if d:
            out.append(f"{a.name}:{k}: {d}")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m kbref.compare.common.results_diff")
    ap.add_argument("old")
    ap.add_argument("new")
    ap.add_argument("--rtol", type=float, default=1e-6)
    a = ap.parse_args(argv)
    old, new = Path(a.old), Path(a.new)
    files = sorted(p for p in old.rglob("*") if p.suffix in (".csv", ".md", ".json") and p.name != "REPORT.md")
    problems, compared = [], 0
    for f in files:
        twin = new / f.relative_to(old)
        if not twin.exists():
            problems.append(f"{f.relative_to(old)}: missing in {new}")
            continue
        compared += 1
        problems += [f"{f.relative_to(old).parent}/{p}" if f.parent != old else p for p in compare_files(f, twin, a.rtol)]
    for p in problems:
        print(p)
    print(f"{compared} files compared (rtol {a.rtol:g}); {len(problems)} difference(s)")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
