"""File formats: model JSON, point/pixel CSV, and the one writer of every output. NOT IN PAPER.

Every reader validates what it reads and raises ``InputError`` with a message that names the
file, the field (or line) and what was expected; quoted input is cut to ``QUOTE_MAX`` characters.
docs/formats.md documents the formats, docs/exit-status.md the command line's promises.

The writer (``open_output``, ``write_output``) is the only code that creates output files, for
results, CSVs, exports and figures alike:
- a regular file is written atomically — a temporary file in the same folder (a short name:
  ``.kbref-<pid>-<n>.tmp``), renamed over the target only when complete, with the mode, owner and
  group the target had (a new file: 0666 minus the umask, the user's); a failure or a signal
  (SIGINT and every one of ``TERMINATING_SIGNALS``: ``install_signal_handlers``) leaves the target
  untouched and removes the temporary file;
- an existing file is replaced only as ``cp`` would overwrite it: not when it is not writable for
  the user, nor (unless the user is root) when it belongs to another user (``_replaceable``);
- a symbolic link is followed: its target is replaced, the link stays;
- a special file (character device such as /dev/null, a FIFO, a socket) is written through,
  never replaced by a regular file;
- a folder, or a path whose folder is missing or not a folder, is an error, unless the caller
  owns the folder (``create_parents=True``: ``make tables`` creates results/);
- ``None`` or ``"-"`` is standard output.
"""
from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import re
import signal
import stat
import sys
from pathlib import Path

import numpy as np

from . import models, params as P
from . import radial
from .errors import InputError, KbrefError

#: Quoted input in an error message is cut to this many characters.
QUOTE_MAX = 40
#: Rows per chunk when a CSV is streamed (bounded memory for any file size).
CHUNK_ROWS = 100_000

_TEMPORARIES: set = set()
_COUNTER = itertools.count()


class Interrupted(BaseException):
    """A termination signal arrived (any of ``TERMINATING_SIGNALS``); ``signum`` says which. Like
    KeyboardInterrupt it unwinds through every ``open_output``, which removes its temporary file."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _raise_interrupted(signum, frame):
    raise Interrupted(signum)


#: Every signal whose default action ends the process and that can be caught, but for the faults
#: of the process itself (SIGSEGV, SIGBUS, SIGILL, SIGFPE, SIGABRT, SIGSYS, SIGTRAP) and SIGPIPE
#: (Python ignores it; a closed reader is a BrokenPipeError). SIGKILL cannot be caught: after it a
#: ``.kbref-*.tmp`` file may remain (never the output half-written).
TERMINATING_SIGNALS = tuple(getattr(signal, n) for n in (
    "SIGTERM", "SIGHUP", "SIGQUIT", "SIGALRM", "SIGUSR1", "SIGUSR2", "SIGVTALRM", "SIGPROF", "SIGXCPU",
    "SIGXFSZ", "SIGIO", "SIGPWR", "SIGSTKFLT") if hasattr(signal, n))


def install_signal_handlers() -> None:
    """Every ``TERMINATING_SIGNALS`` raises ``Interrupted`` (SIGINT raises KeyboardInterrupt already),
    so that temporary files are removed and the command line can exit with 128 + the signal number."""
    for sig in TERMINATING_SIGNALS:
        signal.signal(sig, _raise_interrupted)


@contextlib.contextmanager
def signals_held():
    """Hold SIGINT and every ``TERMINATING_SIGNALS`` for the block (delivered after it): a few renames
    that must happen all together or not at all. NOT IN PAPER."""
    held = {signal.SIGINT, *TERMINATING_SIGNALS}
    old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def quote(text, limit: int = QUOTE_MAX) -> str:
    """``repr`` of input for an error message, cut to ``limit`` characters."""
    text = str(text)
    return repr(text) if len(text) <= limit else repr(text[:limit]) + f"… ({len(text)} characters)"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _os_error(path, e: OSError, doing: str = "write") -> InputError:
    return InputError(f"{path}: cannot {doing}: {e.strerror or e}")


def silence_stdout() -> None:
    """Point file descriptor 1 at /dev/null, so that Python's flush at exit writes nothing more
    after standard output failed (full, or a reader that stopped reading). NOT IN PAPER."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass


class _Stdout:
    """Standard output as a file for ``open_output`` (text or bytes), with write errors made
    InputError (a closed or full standard output is bad usage, not a crash) and stdout then
    silenced (``silence_stdout``)."""

    def __init__(self, binary: bool):
        self.binary = binary

    @staticmethod
    @contextlib.contextmanager
    def _guarded():
        """A broken pipe passes through (the command line ends quietly); any other write error
        becomes InputError. Either way stdout is silenced first."""
        try:
            yield
        except BrokenPipeError:
            silence_stdout()
            raise
        except OSError as e:
            silence_stdout()
            raise _os_error("standard output", e) from None

    def write(self, data):
        if sys.stdout is None:
            raise InputError("standard output is closed: give --out FILE")
        with self._guarded():
            if self.binary:
                sys.stdout.flush()
                sys.stdout.buffer.write(data)
            else:
                sys.stdout.write(data)

    def flush(self):
        if sys.stdout is None:
            return
        with self._guarded():
            sys.stdout.flush()


def flush_stdout() -> None:
    """Flush standard output now, so that a full or closed one is an InputError here rather than
    a message from Python at exit. NOT IN PAPER."""
    if sys.stdout is not None:
        _Stdout(False).flush()


@contextlib.contextmanager
def open_output(path, binary: bool = False, create_parents: bool = False):
    """A file to write an output into, with the rules of the module docstring; yields a file
    object (text, or bytes with ``binary``). NOT IN PAPER."""
    if path is None or str(path) == "-":
        out = _Stdout(binary)
        yield out
        out.flush()
        return
    if str(path) == "":
        raise InputError("output file name is empty")
    path = Path(path)
    try:
        st = os.stat(path)                  # follows links: the file the name stands for
    except FileNotFoundError:
        st = None
    except OSError as e:
        raise _os_error(path, e, "use as output") from None
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise InputError(f"{path}: is a folder; give a file name to write")
    if st is not None and not stat.S_ISREG(st.st_mode):       # /dev/null, a FIFO, /dev/stdout on a pipe: write through
        try:                                # by the name itself (/dev/stdout's real path is a "pipe:[…]" label)
            with open(path, "wb" if binary else "w") as f:
                yield f
        except OSError as e:
            raise _os_error(path, e) from None
        return
    target = Path(os.path.realpath(path)) if path.is_symlink() else path     # a regular file: replaced where it is
    parent = target.parent
    if not parent.exists():
        if not create_parents:
            raise InputError(f"{path}: the folder {parent} does not exist")
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise _os_error(parent, e, "create the folder") from None
    elif not parent.is_dir():
        raise InputError(f"{path}: {parent} is not a folder")
    if st is not None:
        _replaceable(path, target, st)
    mode = stat.S_IMODE(st.st_mode) if st is not None else 0o666 & ~_umask()
    tmp = parent / f".kbref-{os.getpid()}-{next(_COUNTER)}.tmp"
    # registered before it exists, and created inside the try: a signal that lands between the
    # creation and the registration (Python runs handlers between bytecodes) left the file behind
    _TEMPORARIES.add(tmp)
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "wb" if binary else "w") as f:
            yield f
            f.flush()
            if st is not None and (st.st_uid, st.st_gid) != (os.geteuid(), os.getegid()):
                try:                                   # the replaced file's owner and group, as cp keeps them
                    os.fchown(f.fileno(), st.st_uid, st.st_gid)
                except PermissionError:
                    raise InputError(f"{path}: its group ({st.st_gid}) is not one of yours: kbref would replace "
                                     "it with a file of your group; remove it first, or write elsewhere") from None
            os.fchmod(f.fileno(), mode)
        os.replace(tmp, target)
    except OSError as e:
        _discard(tmp)
        raise _os_error(path, e) from None
    except BaseException:
        _discard(tmp)
        raise
    finally:
        _TEMPORARIES.discard(tmp)


def _replaceable(path, target: Path, st) -> None:
    """Refuse to replace a regular file the user could not overwrite with ``cp``: one without write
    permission for them, or another user's (the new file would be theirs). Root may, and keeps the
    file's owner and group (``open_output``). NOT IN PAPER."""
    if not os.access(target, os.W_OK):
        raise InputError(f"{path}: cannot write: permission denied (the file is not writable for you)")
    if os.geteuid() != 0 and st.st_uid != os.geteuid():
        raise InputError(f"{path}: belongs to another user (uid {st.st_uid}): kbref would replace it with a file "
                         "of yours; remove it first, or write elsewhere")


def check_output(path) -> None:
    """Refuse, before any work, an output that ``open_output`` would refuse (an empty name, a
    folder, a missing or non-folder parent). NOT IN PAPER."""
    if path is None or str(path) == "-":
        return
    if str(path) == "":
        raise InputError("output file name is empty")
    path = Path(path)
    target = Path(os.path.realpath(path)) if path.is_symlink() else path
    if target.is_dir():
        raise InputError(f"{path}: is a folder; give a file name to write")
    if target.exists() and not target.is_file():
        return                                             # a special file: written through
    if target.is_file():
        _replaceable(path, target, os.stat(target))
    if not target.parent.exists():
        raise InputError(f"{path}: the folder {target.parent} does not exist")
    if not target.parent.is_dir():
        raise InputError(f"{path}: {target.parent} is not a folder")
    if not os.access(target.parent, os.W_OK | os.X_OK):
        raise InputError(f"{path}: cannot write in the folder {target.parent} (permission denied)")


def check_folder(out, entries: dict) -> None:
    """Refuse, before any work, an output folder ``staged_folder`` could not fill: ``out`` itself not
    a folder or its parent missing, or one of ``entries`` ({name: "file" or "folder"}) there already
    as the other kind, or a file the user could not overwrite (``_replaceable``). NOT IN PAPER."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a folder; --out names a folder to write into")
    if not out.parent.is_dir():
        raise InputError(f"{out}: the folder {out.parent} does not exist")
    if not os.access(out.parent, os.W_OK | os.X_OK):
        raise InputError(f"{out}: cannot write in the folder {out.parent} (permission denied)")
    for name, kind in entries.items():
        t = out / name
        if t.exists() or t.is_symlink():
            if (kind == "folder") != t.is_dir():
                raise InputError(f"{t}: exists and is not a {kind}; kbref writes its {name} there (move it away)")
            if kind == "file":
                _replaceable(t, t, os.stat(t))


@contextlib.contextmanager
def staged_folder(out):
    """A folder of outputs written whole or not at all (NOT IN PAPER): yields a new staging folder
    beside ``out`` to write into; when the block ends normally, the staged entries replace ``out``'s
    entries of the same names all together, with signals held (``signals_held``: a signal waits
    until the renames are done), and ``out``'s other entries are left alone. On any error or
    signal the staging folder is removed and ``out`` stays as it was. A folder entry is replaced
    whole (its old files do not mix with the new ones). A process that dies at once (SIGKILL, or a
    signal whose default action a C library left in place: mrcal's iterative solvers swap SIGINT's
    handler) leaves its staging folder; the next run into the same folder removes it."""
    import shutil
    out = Path(out)
    for old_stage in out.parent.glob(f".{out.name}.kbref-*-*"):     # left by a run that died at once
        pid = old_stage.name.rsplit("-", 2)[-2]
        if pid.isdigit() and not _alive(int(pid)) and old_stage.is_dir():
            shutil.rmtree(old_stage, ignore_errors=True)
    staging = out.parent / f".{out.name}.kbref-{os.getpid()}-{next(_COUNTER)}"
    made = False
    try:
        with signals_held():                          # made and known to be made, or not made
            try:
                staging.mkdir()
            except OSError as e:
                raise _os_error(out, e, "create a staging folder for") from None
            made = True
        yield staging
        with signals_held():
            if not out.exists():
                os.rename(staging, out)
                staging = None
            else:
                old = staging / ".replaced"
                old.mkdir()
                for e in sorted(staging.iterdir()):
                    if e == old:
                        continue
                    t = out / e.name
                    if e.is_dir():
                        if t.exists():
                            os.rename(t, old / e.name)
                        os.rename(e, t)
                    else:
                        os.replace(e, t)
    except OSError as e:
        raise _os_error(out, e) from None
    finally:
        if made and staging is not None:
            with signals_held():                      # a signal now must not cut the removal short
                shutil.rmtree(staging, ignore_errors=True)


def _alive(pid: int) -> bool:
    """Whether process ``pid`` exists (a staging folder of a dead one is litter). NOT IN PAPER."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _discard(tmp: Path) -> None:
    try:
        os.unlink(tmp)
    except FileNotFoundError:
        pass


def write_output(path, data, create_parents: bool = False) -> None:
    """Write ``data`` (str or bytes) to ``path`` by ``open_output``'s rules. NOT IN PAPER."""
    with open_output(path, binary=isinstance(data, bytes), create_parents=create_parents) as f:
        f.write(data)


def atomic_write_text(path, text: str) -> None:
    """``write_output`` for files a part of kbref owns (results/, fixtures/): folders created."""
    write_output(path, text, create_parents=True)


def atomic_write_json(path, obj) -> None:
    atomic_write_text(path, json.dumps(obj, indent=1, allow_nan=False) + "\n")


def number(x, where) -> float:
    """A finite JSON number (not a boolean), or InputError naming ``where``. NOT IN PAPER."""
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise InputError(f"{where}: expected a finite number, got {quote(x)}")
    return float(x)


def number_rows(x, cols, where):
    """A JSON list of rows of ``len(cols)`` finite numbers → (N, len(cols)) array, or InputError
    naming the row and column. NOT IN PAPER."""
    if not isinstance(x, list):
        raise InputError(f"{where}: expected a list of [{', '.join(cols)}] rows, got {type(x).__name__}")
    for i, row in enumerate(x):
        if not isinstance(row, list) or len(row) != len(cols):
            raise InputError(f"{where}[{i}]: expected {len(cols)} numbers [{', '.join(cols)}], got {quote(row)}")
        for c, val in enumerate(row):
            if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val):
                raise InputError(f"{where}[{i}]: {cols[c]} = {quote(val)} is not a finite number")
    return np.array(x, dtype=float).reshape(-1, len(cols))


#: The largest image side (pixels) a file may state: far beyond any sensor made.
MAX_IMAGE_SIDE = 100_000


def image_size(size, where) -> tuple[int, int]:
    """[W, H]: two whole numbers of pixels in 1 … ``MAX_IMAGE_SIDE``, or InputError naming
    ``where``. The one check of an image size, for observations, models and camera files. NOT IN PAPER."""
    if (not isinstance(size, (list, tuple)) or len(size) != 2
            or not all(isinstance(s, int) and not isinstance(s, bool) and 1 <= s <= MAX_IMAGE_SIDE for s in size)):
        raise InputError(f"{where}: image size must be [W, H], two whole numbers of pixels in 1 … {MAX_IMAGE_SIDE}; "
                         f"got {quote(size)}")
    return int(size[0]), int(size[1])


def _reject_constant(token):
    raise ValueError(f"non-standard JSON constant {token}")


def _parse_int(text: str):
    if len(text.lstrip("-")) > 300:
        raise ValueError(f"integer of {len(text)} digits (beyond any floating-point number)")
    return int(text)


#: Largest file a JSON reader accepts (the biggest shipped fixture is 2 MB).
JSON_MAX_BYTES = 256 * 1024 * 1024


def regular_file(path, what: str = "file", max_bytes: int | None = None) -> Path:
    """``path`` if it is a regular file (of at most ``max_bytes``), else InputError naming it ("no such
    file", "is a folder", "not a regular file": a FIFO, a device such as /dev/zero, a socket — inputs
    that could block or never end). NOT IN PAPER."""
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except OSError as e:
        raise _os_error(path, e, f"read {what}") from None
    if stat.S_ISDIR(st.st_mode):
        raise InputError(f"{path}: is a folder, expected a {what}")
    if not stat.S_ISREG(st.st_mode):
        raise InputError(f"{path}: not a regular file, expected a {what}")
    if max_bytes is not None and st.st_size > max_bytes:
        raise InputError(f"{path}: {st.st_size} bytes, larger than a {what} can be ({max_bytes} bytes)")
    return path


def read_text(path, what: str = "file", max_bytes: int | None = None) -> str:
    """A regular text file's contents (``regular_file``), or InputError naming the file ("cannot
    read", "not UTF-8 text"). NOT IN PAPER."""
    path = regular_file(path, what, max_bytes)
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: cannot read {what}: not UTF-8 text (byte {e.start})") from None
    except OSError as e:
        raise _os_error(path, e, f"read {what}") from None


def load_json(path, what: str = "JSON file"):
    """Read a JSON file. Refused, with the file named: NaN/Infinity literals (they are not
    JSON), integers beyond any floating-point number, nesting deeper than Python can follow."""
    path = Path(path)
    text = read_text(path, what, JSON_MAX_BYTES)
    try:
        return json.loads(text, parse_constant=_reject_constant, parse_int=_parse_int)
    except RecursionError:
        raise InputError(f"{path}: not valid {what}: nested too deeply") from None
    except ValueError as e:
        raise InputError(f"{path}: not valid JSON ({str(e)[:200]})") from None


def load_model(path):
    """Read a MODEL.json: ``{"model": "p6|p9|p23", "params": {…}, "theta_max": rad?,
    "image_size": [W, H]?}``.

    Returns (Params, theta_max, model_name, image_size or None). θmax defaults to the largest
    θ ≤ π at which r(θ) still increases (``radial.stationary_theta``); if given it must keep
    r monotonic (NonMonotonicError otherwise).
    """
    d = load_json(path, "model")
    if not isinstance(d, dict):
        raise InputError(f"{path}: expected a JSON object with 'model' and 'params'")
    for key in ("model", "params"):
        if key not in d:
            raise InputError(f"{path}: missing field {key!r}")
    model = d["model"]
    if not isinstance(model, str) or model not in models.names(generic=True):
        raise InputError(f"{path}: field 'model' is {model!r}, expected one of "
                         f"{', '.join(models.names(generic=True))}")
    try:
        p = P.Params.from_dict(d["params"], model, where=f"{path}: params")
        tm = d.get("theta_max")
        if tm is None:
            tm = radial.stationary_theta(p.k)
        elif isinstance(tm, bool) or not isinstance(tm, (int, float)) or not math.isfinite(tm):
            raise InputError(f"{path}: field 'theta_max' must be a finite number (radians), got {tm!r}")
        radial.check_monotonic(p.k, float(tm), where=f"{path}")
    except KbrefError as e:
        msg = str(e)
        raise type(e)(msg if msg.startswith(str(path)) else f"{path}: {msg}") from None
    size = d.get("image_size")
    if size is not None:
        size = list(image_size(size, f"{path}: field 'image_size'"))
    return p, float(tm), model, size


#: The one number grammar of kbref's CSV files: plain ASCII decimal or scientific notation
#: (no digit separators, no other digits, no NaN/Infinity words), spaces or tabs around it.
NUMBER = r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?"
_NUMBER = re.compile(NUMBER)
_BLANK = re.compile(rb"[ \t]*")


def _row_pattern(n: int):
    cell = rf"[ \t]*({NUMBER})[ \t]*"
    return re.compile(",".join([cell] * n))


#: The CSV reader takes its input in blocks of this many bytes (its memory does not grow with the file).
READ_BLOCK = 1 << 22


class _Lines:
    """A file's lines, split on \\n (a trailing \\r removed) and nothing else, read in blocks of
    ``READ_BLOCK`` bytes; a leading UTF-8 byte-order mark is dropped. ``next()`` → (line number, ASCII
    text) or None at the end; ``buf``/``pos``/``line``/``eof`` let the compiled row reader take whole
    rows from the same buffer (``iter_csv``). NOT IN PAPER."""

    def __init__(self, path):
        try:
            st = os.stat(path)
        except FileNotFoundError:
            raise InputError(f"{path}: no such file") from None
        except OSError as e:
            raise _os_error(path, e, "read") from None
        if stat.S_ISDIR(st.st_mode):
            raise InputError(f"{path}: is a folder, expected a CSV file")
        try:
            self.f = open(path, "rb", buffering=0)
        except OSError as e:
            raise _os_error(path, e, "read") from None
        self.path, self.buf, self.pos, self.line, self.eof = path, b"", 0, 1, False

    def close(self):
        self.f.close()

    def more(self) -> bool:
        """Append the next block to what is left of the buffer; False at the end of the file."""
        if self.eof:
            return False
        try:
            block = self.f.read(READ_BLOCK)
        except OSError as e:
            raise _os_error(self.path, e, "read") from None
        if not block:
            self.eof = True
            return False
        self.buf = self.buf[self.pos:] + block
        self.pos = 0
        return True

    def next(self):
        while True:
            nl = self.buf.find(b"\n", self.pos)
            if nl >= 0 or not self.more():
                break
        if nl < 0:
            if self.pos >= len(self.buf):
                return None
            nl = len(self.buf)
        raw = self.buf[self.pos:nl + 1]
        self.pos = nl + 1
        n = self.line
        self.line += 1
        if n == 1 and raw.startswith(b"\xef\xbb\xbf"):
            raw = raw[3:]
        raw = raw[:-2] if raw.endswith(b"\r\n") else raw[:-1] if raw.endswith(b"\n") else raw
        try:
            return n, raw.decode("ascii")
        except UnicodeDecodeError as e:
            raise InputError(f"{self.path}: line {n}: byte {raw[e.start]:#04x} at column {e.start + 1} is not "
                             "ASCII (kbref's CSV files hold plain ASCII numbers)") from None


#: Non-finite words ``iter_csv`` reads when asked (``nonfinite=True``): what C's printf and
#: numpy write for NaN and infinities.
_NONFINITE = re.compile(r"[+-]?(?:nan|inf|infinity)", re.IGNORECASE)


def _csv_row(path, n: int, text: str, columns, row, unsupported, nonfinite):
    """One line of a CSV body → None (blank), or (values, unsupported?) under ``iter_csv``'s grammar,
    else the InputError naming the line and column."""
    m = row.fullmatch(text)
    if m is not None:
        vals = [float(x) for x in m.groups()]
        if not nonfinite:
            for c, val in zip(columns, vals):
                if not math.isfinite(val):
                    raise InputError(f"{path}: line {n}, column {c}: {quote(m.group(columns.index(c) + 1))} "
                                     "is not finite")
        return vals, False
    if not text.strip(" \t"):
        return None
    cells = [c.strip(" \t") for c in text.split(",")]
    if len(cells) != len(columns):
        raise InputError(f"{path}: line {n}: {len(cells)} columns, expected {len(columns)} ({','.join(columns)})")
    if unsupported is not None and unsupported in cells:
        return [math.nan] * len(columns), True
    vals = []
    for c, cell in zip(columns, cells):
        if _NUMBER.fullmatch(cell) or (nonfinite and _NONFINITE.fullmatch(cell)):
            vals.append(float(cell))
        else:
            raise InputError(f"{path}: line {n}, column {c}: {quote(cell)} is not a number "
                             "(plain decimal or scientific notation, e.g. 0.25 or -1.5e-3"
                             + (", or nan/inf" if nonfinite else "") + ")")
    return vals, False


def iter_csv(path, columns: tuple[str, ...], unsupported: str | None = None, chunk_rows: int = CHUNK_ROWS,
             nonfinite: bool = False, fast=None):
    """Stream a CSV whose header line names exactly ``columns``: yields (line numbers (n,),
    values (n, len(columns))) for up to ``chunk_rows`` rows at a time. NOT IN PAPER.

    Blank lines are ignored. Every value must be a finite number in the grammar ``NUMBER``;
    ``nonfinite`` also admits nan/inf words (and values that overflow), read as NaN/±inf.
    With ``unsupported`` given, a row in which any cell is that word is an unsupported row: its
    values come back as NaN, and each chunk is (lines, values, unsupported mask (n,)) (``kbref
    check``: inputs the other implementation cannot represent). Errors name the line and
    column and quote at most ``QUOTE_MAX`` characters of the cell.

    ``fast``: the compiled rows (``compute.csv_rows()``, chosen by the caller): csvio.c then reads
    the rows that are plainly right and hands every other line to the Python reader here, which
    reads or refuses it — the same values, chunks and messages either way. The input is read in
    blocks of ``READ_BLOCK`` bytes (bounded memory).
    """
    path = Path(path)
    src = _Lines(path)
    try:
        yield from _iter_rows(src, path, columns, unsupported, chunk_rows, nonfinite, fast)
    finally:
        src.close()


def _iter_rows(src, path, columns, unsupported, chunk_rows, nonfinite, fast):
    header_line = None
    while (rec := src.next()) is not None:
        if rec[1].strip(" \t"):
            header_line = rec
            break
    if header_line is None:
        raise InputError(f"{path}: empty file, expected a header line {','.join(columns)}")
    n, text = header_line
    header = [c.strip(" \t") for c in text.split(",")]
    if header != list(columns):
        raise InputError(f"{path}: line {n}: header is {quote(','.join(header))}, expected {','.join(columns)!r}")
    row = _row_pattern(len(columns))
    width = len(columns)

    def fresh():
        return np.empty((chunk_rows, width)), np.empty(chunk_rows, np.int_), np.zeros(chunk_rows, bool)

    vals, where, unsup = fresh()
    k = 0

    def chunk():
        out = (where[:k].astype(np.int64), vals[:k])
        return out + (unsup[:k],) if unsupported is not None else out

    while True:
        if fast is not None:
            view = np.frombuffer(src.buf, np.uint8)
            got, used, src.line, stop = fast[0](view, src.pos, src.eof, src.line, vals, where, k)
            src.pos += used
            k += got
            if stop == 2:                               # a full chunk
                yield chunk()
                vals, where, unsup = fresh()
                k = 0
                continue
            if stop == 1:                               # a partial line: the next block
                if src.more():
                    continue
                # the end of the file: the last line (without \n) is read below
            elif stop == 0:
                break
        rec = src.next()
        if rec is None:
            break
        got = _csv_row(path, rec[0], rec[1], columns, row, unsupported, nonfinite)
        if got is None:
            continue
        vals[k], where[k], unsup[k] = got[0], rec[0], got[1]
        k += 1
        if k >= chunk_rows:
            yield chunk()
            vals, where, unsup = fresh()
            k = 0
    if k:
        yield chunk()


def read_csv(path, columns: tuple[str, ...], unsupported: str | None = None, with_lines: bool = False, fast=None):
    """The whole CSV at once (``iter_csv``): (N, len(columns)) values, and with ``with_lines`` also
    the line number of each row. NOT IN PAPER."""
    parts = list(iter_csv(path, columns, unsupported, fast=fast))
    lines = np.concatenate([p[0] for p in parts]) if parts else np.zeros(0, np.int64)
    vals = np.concatenate([p[1] for p in parts]) if parts else np.zeros((0, len(columns)))
    return (vals, lines) if with_lines else vals


def format_csv(columns, data, header: bool = True, fast=None) -> str:
    """CSV text (with a header line unless ``header=False``); numbers with 17 significant
    digits (exact doubles), as f"{x:.17g}" writes them — by csvio.c with ``fast`` (the caller's
    ``compute.csv_rows()``), the same characters. NOT IN PAPER."""
    data = np.asarray(data)
    if fast is not None and data.ndim == 2 and data.dtype == np.float64 and len(data):
        return (",".join(columns) + "\n" if header else "") + fast[1](data)
    lines = [",".join(columns)] if header else []
    lines += [",".join(f"{v:.17g}" for v in row) for row in np.asarray(data)]
    return "\n".join(lines) + "\n" if lines else ""
