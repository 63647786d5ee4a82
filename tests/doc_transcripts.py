"""Run a documentation page's console transcripts: one source for the page and its test.

A transcript is a fenced block opened with ```console. Each line starting with ``$ `` is a
command; the lines after it, up to the next command, are what it prints. The test runs every
command (``kbref`` is this checkout's ``python -m kbref.cli``, ``python`` this interpreter)
in a scratch folder where ``fixtures/`` and ``docs/`` point at the repository, and requires
every printed line of the page to be a line of the command's output, in order, except lines
that are only an ellipsis (``…`` or ``...``), which stand for lines left out. A command that the
page shows failing is marked with a trailing ``# exit N``.
"""
from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_BLOCK = re.compile(r"```console\n(.*?)```", re.S)
_EXIT = re.compile(r"\s+#\s*exit\s+(\d+)\s*$")


def transcripts(page: Path):
    """[(command, expected exit status, [printed lines])] of every console block of the page."""
    out = []
    for block in _BLOCK.findall(page.read_text()):
        for line in block.splitlines():
            if line.startswith("$ "):
                cmd = line[2:]
                m = _EXIT.search(cmd)
                out.append([cmd[: m.start()] if m else cmd, int(m.group(1)) if m else 0, []])
            elif out:
                out[-1][2].append(line)
    return [tuple(t) for t in out]


def scratch(tmp_path: Path) -> Path:
    for name in ("fixtures", "docs"):
        if not (tmp_path / name).exists():
            (tmp_path / name).symlink_to(ROOT / name)
    return tmp_path


def run(cmd: str, cwd: Path) -> subprocess.CompletedProcess:
    words = shlex.split(cmd)
    if words[0] == "kbref":
        words = [sys.executable, "-m", "kbref", *words[1:]]
    elif words[0] == "python":
        words = [sys.executable, *words[1:]]
    env = dict(os.environ, PYTHONPATH=str(ROOT), COLUMNS="200")
    return subprocess.run(words, capture_output=True, text=True, cwd=cwd, env=env)


def check_page(page: Path, tmp_path: Path, minimum: int = 1):
    """Run every transcript of ``page``; assert statuses and printed lines. Returns the runs."""
    cwd = scratch(tmp_path)
    runs = transcripts(page)
    assert len(runs) >= minimum, f"{page}: {len(runs)} console commands, expected at least {minimum}"
    results = []
    for cmd, status, expected in runs:
        r = run(cmd, cwd)
        assert r.returncode == status, f"{page.name}: `{cmd}` exited {r.returncode}, the page says {status}\n{r.stderr}"
        got = [ln.rstrip() for ln in (r.stdout + r.stderr).splitlines()]
        pos = 0
        for want in expected:
            if want.strip() in ("…", "...", ""):
                continue
            try:
                pos = got.index(want.rstrip(), pos) + 1
            except ValueError:
                raise AssertionError(f"{page.name}: `{cmd}` did not print, in this order:\n{want}\n"
                                     f"--- it printed:\n" + "\n".join(got)) from None
        results.append((cmd, r))
    return results
