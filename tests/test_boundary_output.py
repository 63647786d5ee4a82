"""Outputs and streams at the boundary (issue: reliability): where a result goes, what the one
writer (kbref.io.open_output) promises, and signals. Each failure is one line on stderr
with exit status 2 (130 / 143 for SIGINT / SIGTERM), no traceback, no file left behind."""
import errno
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from kbref import io
from kbref.errors import InputError
from tests.conftest import ROOT

BAD = Path(__file__).parent / "bad_inputs"
MODEL = BAD / "model_ok.json"


def kbref(*args, **kw):
    return subprocess.run([sys.executable, "-m", "kbref", *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT, **kw)


@pytest.fixture
def points(tmp_path):
    p = tmp_path / "points.csv"
    p.write_text("X,Y,Z\n0.1,0.2,1\n0,0,1\n")
    return p


def one_line_error(r, status=2):
    assert r.returncode == status, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    return r.stderr


@pytest.mark.parametrize("target,says", [
    ("DIR", "is a folder"),
    ("/etc/hostname/out.csv", "Not a directory"),
    ("/proc/kbref-out.csv", "cannot write"),                       # a folder nobody can create files in, root included
    ("/dev/full", "No space left on device"),                       # a full disk
    ("MISSING/out.csv", "does not exist"),
])
def test_unusable_out_paths_are_one_line_errors(tmp_path, points, target, says):
    target = {"DIR": str(tmp_path), "MISSING/out.csv": str(tmp_path / "missing" / "out.csv")}.get(target, target)
    assert says in one_line_error(kbref("project", MODEL, points, "--out", target))
    assert not list(tmp_path.glob(".kbref-*"))


def test_empty_out_is_refused_not_stdout(points):
    assert "empty file name" in one_line_error(kbref("project", MODEL, points, "--out", ""))


def test_stdout_full_or_closed(points):
    with open("/dev/full", "w") as full:
        r = subprocess.run([sys.executable, "-m", "kbref", "project", str(MODEL), str(points)],
                           stdout=full, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    assert "No space left on device" in one_line_error(r)
    r = subprocess.run([sys.executable, "-m", "kbref", "project", str(MODEL), str(points)],
                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                       preexec_fn=lambda: os.close(1))
    assert "standard output is closed" in one_line_error(r)


def test_a_250_byte_file_name_works(tmp_path, points):
    out = tmp_path / ("a" * 250)                      # legal (≤ 255 bytes); the temporary name must stay short
    r = kbref("project", MODEL, points, "--out", out)
    assert r.returncode == 0, r.stderr
    assert out.read_text().startswith("u,v\n")


def test_special_files_are_written_through_not_replaced(tmp_path, points):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    reader = subprocess.Popen(["cat", str(fifo)], stdout=subprocess.PIPE, text=True)
    r = kbref("project", MODEL, points, "--out", fifo)
    got = reader.communicate(timeout=30)[0]
    assert r.returncode == 0, r.stderr
    assert got.startswith("u,v\n") and stat.S_ISFIFO(os.stat(fifo).st_mode)
    assert kbref("project", MODEL, points, "--out", "/dev/null").returncode == 0
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


def test_modes_are_kept_and_new_files_follow_the_umask(tmp_path):
    old = tmp_path / "old.csv"
    old.write_text("before\n")
    os.chmod(old, 0o644)
    io.write_output(old, "after\n")
    assert old.read_text() == "after\n" and stat.S_IMODE(os.stat(old).st_mode) == 0o644
    os.chmod(old, 0o640)
    io.write_output(old, "again\n")
    assert stat.S_IMODE(os.stat(old).st_mode) == 0o640
    mask = os.umask(0o027)
    try:
        new = tmp_path / "new.csv"
        io.write_output(new, "x\n")
        assert stat.S_IMODE(os.stat(new).st_mode) == 0o666 & ~0o027
    finally:
        os.umask(mask)


def test_symlinks_are_followed_not_replaced(tmp_path):
    real = tmp_path / "real.csv"
    real.write_text("old\n")
    link = tmp_path / "link.csv"
    link.symlink_to(real)
    io.write_output(link, "new\n")
    assert link.is_symlink() and real.read_text() == "new\n"


def test_a_failing_write_leaves_the_target_and_no_temporary(tmp_path, monkeypatch):
    target = tmp_path / "keep.csv"
    target.write_text("precious\n")

    class Full:
        def __init__(self, f):
            self.f = f

        def __enter__(self):
            return self

        def __exit__(self, *a):
            self.f.close()

        def write(self, data):
            raise OSError(errno.ENOSPC, "No space left on device")

        def flush(self):
            pass

        def fileno(self):
            return self.f.fileno()
    real_fdopen = os.fdopen
    monkeypatch.setattr(io.os, "fdopen", lambda fd, mode: Full(real_fdopen(fd, mode)))
    with pytest.raises(InputError, match="No space left on device"):
        io.write_output(target, "new contents\n")
    assert target.read_text() == "precious\n"
    assert not list(tmp_path.glob(".kbref-*"))


def _slow_run(tmp_path, sig):
    """Start ``kbref project`` on a large input, writing to --out; send ``sig`` once it writes."""
    big = tmp_path / "big.csv"
    rng = np.random.default_rng(0)
    X = rng.uniform(-0.5, 0.5, (1_500_000, 3)) + [0, 0, 2.0]
    big.write_text("X,Y,Z\n" + "\n".join(f"{a:.6f},{b:.6f},{c:.6f}" for a, b, c in X) + "\n")
    out = tmp_path / "out.csv"
    out.write_text("an existing result\n")
    # the child starts with the signal's default disposition, whatever the suite inherited (nohup, a
    # background job: SIGINT ignored, and a program started so keeps ignoring it, as it should)
    # the numpy engine's reader: slow enough that the signal lands mid-write
    proc = subprocess.Popen([sys.executable, "-m", "kbref", "--engine", "numpy", "project", str(MODEL), str(big), "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                            preexec_fn=lambda: signal.signal(sig, signal.SIG_DFL))
    deadline = time.time() + 60
    while time.time() < deadline and not list(tmp_path.glob(".kbref-*.tmp")):
        time.sleep(0.02)
    assert list(tmp_path.glob(".kbref-*.tmp")), "the run never started writing"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    return proc.returncode, err, out


@pytest.mark.slow
@pytest.mark.parametrize("sig,status,says", [(signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 143, "signal 15")]
                         + [(s, 128 + s, f"signal {int(s)}") for s in (signal.SIGHUP, signal.SIGQUIT, signal.SIGALRM,
                                                                       signal.SIGUSR1, signal.SIGUSR2)])
def test_signals_remove_the_temporary_and_keep_the_target(tmp_path, sig, status, says):
    # issue #31: SIGUSR1, SIGALRM and SIGQUIT left a 52 MB .kbref-*.tmp; every terminating signal now cleans up
    code, err, out = _slow_run(tmp_path, sig)
    assert code == status and says in err and "Traceback" not in err, (code, err)
    assert len(err.strip().splitlines()) == 1
    assert out.read_text() == "an existing result\n"
    assert not list(tmp_path.glob(".kbref-*"))


def _as_nobody():
    os.setgid(65534)
    os.setgroups([])
    os.setuid(65534)


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to run a command as another user and to own files of two")
def test_a_file_the_user_could_not_overwrite_is_refused_and_owners_are_kept():
    # issue #31: an unprivileged user replaced a 0444 file and another user's 0644 file; root made
    # another user's file root's. Now: as cp would (refused, refused; owner and group kept)
    import shutil
    import tempfile
    tmp_path = Path(tempfile.mkdtemp(dir="/tmp", prefix="kbref-owner-"))       # pytest's folders are 0700
    try:
        _owners(tmp_path)
    finally:
        shutil.rmtree(tmp_path, ignore_errors=True)


def _owners(tmp_path):
    model = tmp_path / "m.json"
    model.write_text(MODEL.read_text())
    pts = tmp_path / "p.csv"
    pts.write_text("X,Y,Z\n0.1,0.2,1\n")
    tmp_path.chmod(0o777)
    for f in (model, pts):
        f.chmod(0o644)
    mine_ro, theirs = tmp_path / "ro.csv", tmp_path / "theirs.csv"
    for f in (mine_ro, theirs):
        f.write_text("keep\n")
    os.chown(mine_ro, 65534, 65534)
    mine_ro.chmod(0o444)
    theirs.chmod(0o644)                                             # root's, 0644
    for target, says in ((mine_ro, "not writable for you"), (theirs, "not writable for you")):
        r = subprocess.run([sys.executable, "-m", "kbref", "project", str(model), str(pts), "--out", str(target)],
                           capture_output=True, text=True, cwd=ROOT, preexec_fn=_as_nobody,
                           env=dict(os.environ, HOME=str(tmp_path)))
        assert r.returncode == 2 and says in r.stderr and r.stderr.count("\n") == 1, r.stderr
        assert target.read_text() == "keep\n"
    theirs.chmod(0o666)                                             # writable, but another user's
    r = subprocess.run([sys.executable, "-m", "kbref", "project", str(model), str(pts), "--out", str(theirs)],
                       capture_output=True, text=True, cwd=ROOT, preexec_fn=_as_nobody, env=dict(os.environ, HOME=str(tmp_path)))
    assert r.returncode == 2 and "belongs to another user" in r.stderr, r.stderr
    # root replacing nobody's file keeps nobody as its owner, and its mode
    other = tmp_path / "other.csv"
    other.write_text("old\n")
    os.chown(other, 65534, 65534)
    other.chmod(0o640)
    r = kbref("project", model, pts, "--out", other)
    assert r.returncode == 0, r.stderr
    st = other.stat()
    assert (st.st_uid, st.st_gid, st.st_mode & 0o777) == (65534, 65534, 0o640) and other.read_text().startswith("u,v")


def test_mrcal_export_does_not_consume_a_file_named_out_tmp(tmp_path):
    model = tmp_path / "m.json"
    model.write_text('{"model": "p6", "params": {"k1": 1.0, "k2": -0.02, "mu": 300, "mv": 300, "u0": 640, "v0": 400},'
                     ' "theta_max": 1.5}')
    (tmp_path / "cam.cameramodel.tmp").write_text("somebody's file\n")
    r = kbref("export", model, "--to", "mrcal", tmp_path / "cam.cameramodel", "--image-size", "1280", "800")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "cam.cameramodel.tmp").read_text() == "somebody's file\n"
    assert (tmp_path / "cam.cameramodel").read_text().lstrip().startswith("#")


def _snapshot(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.slow
def test_compare_killed_while_it_writes_leaves_the_old_folder_or_the_new_one(tmp_path):
    # issue #31: SIGINT during kbref compare's write phase left the folder half new, half old. Killed
    # at several moments, the folder is now exactly the old one, or the whole new one; a file of the
    # user's in it is never touched; no staging folder remains
    import json
    from kbref import observations
    obs = observations.load(ROOT / "fixtures" / "observations" / "opencv-jy-left.json")
    small = tmp_path / "small.json"
    small.write_text(json.dumps(obs.subset([v.id for v in obs.views[:8]]).to_json()))
    out = tmp_path / "out"
    r = kbref("compare", small, "--out", out, "--label", "first")
    assert r.returncode == 0, r.stderr
    (out / "notes.txt").write_text("the user's own\n")
    old = _snapshot(out)
    names = {n.split("/")[0] for n in old}
    assert {"comparison.csv", "comparison.md", "per_view.csv", "calibrations", "figures"} <= names
    outcomes = []
    for k, delay in enumerate((0.5, 1.5, 3.0, 4.5, 6.0, 8.0)):
        sig = (signal.SIGTERM, signal.SIGINT, signal.SIGUSR1)[k % 3]
        proc = subprocess.Popen([sys.executable, "-m", "kbref", "compare", str(small), "--out", str(out), "--label", f"run{k}"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT,
                                preexec_fn=lambda: signal.signal(sig, signal.SIG_DFL))
        time.sleep(delay)
        proc.send_signal(sig)
        proc.communicate(timeout=120)
        died_at_once = proc.returncode < 0             # the default action: a library's handler was in place
        now = _snapshot(out)
        if now == old:
            outcomes.append("old")
        else:
            assert {n.split("/")[0] for n in now} == names, f"killed after {delay} s: entries {sorted(now)}"
            assert f"run{k}".encode() in now["comparison.md"] and now["notes.txt"] == old["notes.txt"]
            assert sorted(n for n in now if n.startswith("calibrations/")) == sorted(n for n in old if n.startswith("calibrations/"))
            outcomes.append("new")
            old = now
        if died_at_once:                               # its staging folder stays until the next run
            assert all(p.is_dir() for p in tmp_path.glob(".out.kbref-*"))
        else:
            assert not list(tmp_path.glob(".out.kbref-*")), "a staging folder remains"
    assert "old" in outcomes, outcomes                     # at least one kill landed before the commit
    r = kbref("compare", small, "--out", out, "--label", "last")  # a later run removes any litter
    assert r.returncode == 0 and not list(tmp_path.glob(".out.kbref-*")), r.stderr


def test_an_output_folder_entry_of_the_wrong_kind_is_refused_before_any_work(tmp_path):
    # issue #31: with DIR/figures an existing file, kbref compare exited after replacing comparison.csv
    out = tmp_path / "out"
    out.mkdir()
    (out / "comparison.csv").write_text("old\n")
    (out / "figures").write_text("a file where kbref writes a folder\n")
    r = kbref("compare", ROOT / "fixtures" / "observations" / "opencv-jy-left.json", "--out", out)
    assert r.returncode == 2 and "figures: exists and is not a folder" in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert (out / "comparison.csv").read_text() == "old\n" and sorted(p.name for p in out.iterdir()) == ["comparison.csv", "figures"]
    assert not list(tmp_path.glob(".out.kbref-*"))
