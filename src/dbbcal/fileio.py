"""Safe files: inputs read only from regular files with a size cap, outputs written
atomically, never over a user's file without ``force`` and never over an input.

* :func:`open_input` (and :func:`read_input_bytes`, :func:`read_toml`, :func:`read_json`
  on it) is how every input file is opened: a regular file (not a FIFO, a device or a
  symbolic-link loop) of at most a given number of bytes, checked before any parsing.
* :func:`check_outputs_apart` refuses an output path that resolves to an input of the
  same command (the same path, a symbolic link to it, a hard link of it) and an output
  folder that is an input's folder or holds an input.
* :func:`atomic_write_bytes` / :func:`atomic_write_text` write through a temporary file
  and a rename, with the mode the umask gives.
"""

from __future__ import annotations

import contextlib
import difflib
import errno
import io
import json
import math
import os
import re
import stat
import tempfile
import tomllib
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path

import numpy as np

from dbbcal.arguments import path_argument
from dbbcal.errors import InputError, MissingInputError

MAX_TOML_BYTES = 16 * 1024 * 1024
"""Largest TOML file read (robot, campaign, priors, plan), bytes: a campaign of 10,000
circles is about 3 MB."""

MAX_JSON_BYTES = 64 * 1024 * 1024
"""Largest JSON file read (a virtual campaign's truth.json, a run manifest), bytes."""


def current_umask() -> int:
    """The process umask (read by setting and restoring it)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _why(exc: OSError) -> str:
    return exc.strerror or exc.__class__.__name__


# -- inputs ------------------------------------------------------------------------------

_KINDS = ((stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


def _kind(mode: int) -> str:
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


class _CappedReader(io.RawIOBase):
    """The bytes of an open file descriptor, and ``error`` once more than ``limit`` of
    them were read (a file that grows while it is read is not read without end)."""

    def __init__(self, fd: int, limit: int, error: InputError):
        self.fd, self.limit, self.error, self.total = fd, limit, error, 0

    def readable(self) -> bool:
        return True

    def readinto(self, buffer) -> int:
        view = memoryview(buffer).cast("B")[:max(1, self.limit + 1 - self.total)]
        if hasattr(os, "readv"):  # POSIX: straight into the buffer
            n = os.readv(self.fd, [view])
        else:  # pragma: no cover
            data = os.read(self.fd, len(view))
            n = len(data)
            view[:n] = data
        self.total += n
        if self.total > self.limit:
            raise self.error
        return n

    def fileno(self) -> int:
        return self.fd

    def close(self) -> None:
        if not self.closed:
            os.close(self.fd)
        super().close()


def _open_regular(p: Path, what: str, limit_bytes: int, too_large: str) -> _CappedReader:
    src = str(p)
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(p, flags)  # non-blocking: opening a FIFO does not wait for a writer
    except FileNotFoundError:
        kind = what if what.endswith("file") else f"file (the {what})"
        raise MissingInputError(f"{src}: no such {kind}; check the path.") from None
    except IsADirectoryError:
        raise InputError(f"{src}: is a folder, not a {what}.") from None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise InputError(f"{src}: is a symbolic link that loops (it leads back to "
                             f"itself); give the {what} itself.") from None
        raise InputError(f"{src}: cannot read the {what} ({_why(exc)}).") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise InputError(f"{src}: is a folder, not a {what}.")
        if not stat.S_ISREG(st.st_mode):
            raise InputError(f"{src}: is {_kind(st.st_mode)}, not a regular file; a {what} "
                             "must be a file on disk (save the data into a file first).")
        big = InputError(f"{src}: larger than {limit_bytes:,} bytes, the most dbbcal reads "
                         f"of a {what}{'; ' + too_large if too_large else '.'}")
        if st.st_size > limit_bytes:
            raise big
        os.set_blocking(fd, True)
    except BaseException:
        os.close(fd)
        raise
    return _CappedReader(fd, limit_bytes, big)


@contextlib.contextmanager
def open_input(path, what: str, limit_bytes: int, *, too_large: str = "",
               text: bool = True) -> Iterator[io.TextIOBase | io.BufferedIOBase]:
    """Open the input file ``path`` (a ``what``: ``"circle CSV"``) for reading, only if it
    is a regular file of at most ``limit_bytes`` bytes (checked on the open file before
    anything is read, and again while reading). ``text``: UTF-8 with universal newlines
    (a byte-order mark dropped), else bytes. ``too_large`` is the advice of the message
    for a file over the limit.

    Raises
    ------
    MissingInputError
        No such file.
    InputTypeError
        ``path`` is not a str or os.PathLike.
    InputError
        A NUL byte in the path, a folder, a symbolic-link loop, a FIFO / device / socket,
        an unreadable file (the system's reason), more than ``limit_bytes`` bytes.
    """
    p = path_argument(path, what)
    raw = _open_regular(p, what, limit_bytes, too_large)
    stream = io.BufferedReader(raw, buffer_size=1 << 20)
    if text:
        stream = io.TextIOWrapper(stream, encoding="utf-8-sig")
        stream._CHUNK_SIZE = 1 << 20  # read 1 MiB at a time, not 8 KiB: 30 % of a big read
    try:
        yield stream
    except OSError as exc:
        raise InputError(f"{p}: cannot read the {what} ({_why(exc)}).") from None
    finally:
        stream.close()


def descriptor_path(stream) -> str | None:
    """A path that opens the very file ``stream`` (from :func:`open_input`) reads, checked
    as it is (Linux: ``/proc/self/fd/N``), for a reader that is faster given a path
    (numpy's loadtxt: 20 % on a million rows); None where there is none."""
    link = f"/proc/self/fd/{stream.fileno()}"
    return link if os.path.exists(link) else None


def read_input_bytes(path, what: str, limit_bytes: int, *, too_large: str = "") -> bytes:
    """The bytes of the input file ``path``, read by :func:`open_input` (same checks)."""
    with open_input(path, what, limit_bytes, too_large=too_large, text=False) as fh:
        return fh.read()


def read_json(path, what: str = "JSON file", limit_bytes: int = MAX_JSON_BYTES):
    """Parse a UTF-8 JSON file read by :func:`read_input_bytes`; InputError (with the
    line and column) for text that is not JSON."""
    src = str(path_argument(path, what))
    raw = read_input_bytes(path, what, limit_bytes)
    try:
        return json.loads(raw.decode("utf-8-sig"))
    except UnicodeDecodeError as exc:
        raise InputError(f"{src}: byte {exc.start} is not UTF-8; a {what} is UTF-8 text."
                         ) from None
    except json.JSONDecodeError as exc:
        raise InputError(f"{src}: not valid JSON ({exc.msg} at line {exc.lineno}, column "
                         f"{exc.colno}); is it the {what}?") from None
    except RecursionError:
        raise InputError(f"{src}: nested too deeply to read; is it the {what}?") from None


# -- outputs apart from inputs -----------------------------------------------------------


def _paths(value) -> list[Path]:
    if value is None:
        return []
    if isinstance(value, str | os.PathLike):
        return [Path(value)]
    return [Path(v) for v in value if v is not None]


def _same_file(a: Path, b: Path, both_outputs: bool = False) -> str | None:
    """How the output ``a`` is the file ``b`` ("the same file as", "a symbolic link to",
    "another name (a hard link) of"), or None. Two outputs that do not exist yet are the
    same when their paths resolve alike."""
    try:
        sa, sb = os.stat(a), os.stat(b)
    except (OSError, ValueError):
        if both_outputs:
            with contextlib.suppress(OSError, ValueError, RuntimeError):
                if os.path.realpath(a) == os.path.realpath(b):
                    return "the same file as"
        return None
    if (sa.st_dev, sa.st_ino) != (sb.st_dev, sb.st_ino):
        return None
    if os.path.realpath(a) != os.path.realpath(b):
        return "another name (a hard link) of"
    if os.path.islink(a) and not os.path.islink(b):
        return "a symbolic link to"
    return "the same file as"


def check_outputs_apart(outputs: Mapping[str, object], inputs: Mapping[str, object],
                        folders: Iterable[str] = ()) -> None:
    """Refuse outputs that would replace or hold an input of the same command.

    ``outputs`` and ``inputs`` map a label (the option, ``"--out"``) to a path, several
    paths or None. An output file is refused when it is an existing input (the same path,
    a symbolic link to it or another name of it: a hard link) or another output; an
    output folder (its label in ``folders``) when it is an input's folder or an input
    folder, or holds an input. An output folder beside the inputs, or inside their
    folder, is fine. Inputs that do not exist are left to their readers.

    Raises
    ------
    InputError
        Naming the output option and path, the input, and what to do.
    """
    folders = set(folders)
    ins = [(label, p) for label, v in inputs.items() for p in _paths(v)]
    outs = [(label, p) for label, v in outputs.items() for p in _paths(v)]
    for k, (olabel, out) in enumerate(outs):
        if olabel in folders:
            _check_folder_apart(olabel, out, ins)
            continue
        for ilabel, inp in ins:
            how = _same_file(out, inp)
            if how is not None:
                raise InputError(f"{olabel} {out}: is {how} the input {ilabel} {inp}; the "
                                 "command would replace it. Write the output to another file.")
        for ilabel, other in outs[:k]:
            if ilabel not in folders and _same_file(out, other, both_outputs=True):
                raise InputError(f"{olabel} {out}: is also {ilabel}; give each output its "
                                 "own file.")


def _check_folder_apart(label: str, out: Path, ins: list[tuple[str, Path]]) -> None:
    try:
        top = Path(os.path.realpath(out))
    except (OSError, ValueError, RuntimeError):
        return  # an unusable --out is refused by the writer with its reason
    for ilabel, inp in ins:
        try:
            if not inp.exists():
                continue
            real = Path(os.path.realpath(inp))
        except (OSError, ValueError, RuntimeError):
            continue
        own = real if real.is_dir() else real.parent
        if top == own:
            raise InputError(f"{label} {out}: is the folder of {ilabel} {inp}; the run would "
                             "be mixed with its inputs. Choose a new --out folder (beside "
                             "the inputs is fine).")
        if top in real.parents:
            raise InputError(f"{label} {out}: holds {ilabel} {inp}; the run would be mixed "
                             "with its inputs. Choose a new --out folder (beside the inputs "
                             "is fine).")


# -- outputs -----------------------------------------------------------------------------

def check_writable(path: str | os.PathLike, force: bool = False, probe: bool = True) -> Path:
    """Return ``path`` as a Path, refusing an existing file unless ``force`` and (with
    ``probe``) a path where no file can be created, before any computation.

    Raises
    ------
    InputError
        If the file exists and ``force`` is false (the message says to pass --force
        or choose another name).
    """
    p = Path(path)
    if p.is_dir():
        raise InputError(f"{p}: is a folder; give a file name.")
    if p.exists() and not force:
        raise InputError(
            f"{p}: already exists; refusing to overwrite it. "
            "Choose another output name or pass --force."
        )
    if probe:
        _probe_folder(p)
    return p


def _probe_folder(p: Path) -> None:
    """InputError (path and reason) unless a file can be created beside ``p``: tried
    for real in the nearest existing folder above it (a permission check alone is wrong
    for root, read-only file systems and /proc)."""
    parent = p.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise InputError(f"{p}: cannot be written ({parent} is not a folder); "
                         "choose another output path.")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".dbbcal-probe.", dir=parent)
    except OSError as exc:
        raise InputError(f"{p}: cannot be written ({parent}: "
                         f"{exc.strerror or exc.__class__.__name__}); "
                         "choose another output path.") from None
    os.close(fd)
    os.unlink(tmp)


def atomic_write_bytes(path: str | os.PathLike, data: bytes, force: bool = True) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file in the same folder, then rename).

    A reader never sees a half-written file and an interrupted write leaves the old
    file (if any) untouched. ``force=False`` refuses to replace an existing file.
    """
    p = check_writable(path, force, probe=False)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        # mkstemp makes the file 0600: give it the mode a plain open() would (the umask's)
        if hasattr(os, "fchmod"):  # POSIX
            os.fchmod(fd, 0o666 & ~current_umask())
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return p


def atomic_write_text(path: str | os.PathLike, text: str, force: bool = True) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically; see :func:`atomic_write_bytes`."""
    return atomic_write_bytes(path, text.encode("utf-8"), force=force)


def prepare_output_dir(path: str | os.PathLike, force: bool = False) -> Path:
    """Create an output folder, refusing a non-empty existing one unless ``force``.

    With ``force`` an existing folder is reused: files dbbcal writes are replaced
    atomically one by one, other files in it are left alone.
    """
    p = Path(path)
    if p.exists():
        if not p.is_dir():
            raise InputError(f"{p}: exists and is not a folder; choose another --out.")
        if any(p.iterdir()) and not force:
            raise InputError(
                f"{p}: folder exists and is not empty; refusing to write into it. "
                "Choose a new --out folder or pass --force."
            )
    p.mkdir(parents=True, exist_ok=True)
    return p


def read_toml(path: str | os.PathLike, what: str = "TOML file") -> dict:
    """Parse a UTF-8 TOML file (a leading byte-order mark is accepted).

    Raises
    ------
    InputError
        Missing or unreadable file, text that is not UTF-8 (with the byte offset), invalid
        TOML (tomllib's line and column), nesting too deep to parse. ``what`` names the
        file's role in messages (``"robot file"``, ``"campaign file"``).
    """
    p = path_argument(path, what)
    src = str(p)
    raw = read_input_bytes(p, what, MAX_TOML_BYTES)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise InputError(f"{src}: line {line}: byte {raw[exc.start]:#04x} is not UTF-8; save "
                         f"the {what} as UTF-8 text.") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{src}: not valid TOML ({exc}); fix the syntax at that line.") from None
    except RecursionError:
        raise InputError(f"{src}: arrays or tables nested too deeply to read; a {what} "
                         "needs at most a few levels.") from None


def check_keys(table: dict, allowed, where: str) -> None:
    """Refuse a key of a TOML ``table`` that is not in ``allowed``: an
    :class:`~dbbcal.errors.InputError` naming ``where``, the key, the closest valid key
    (a likely misspelling) and every valid key."""
    allowed = tuple(allowed)
    for key in table:
        if key not in allowed:
            close = difflib.get_close_matches(key, allowed, n=1, cutoff=0.5)
            hint = f" Did you mean {close[0]!r}?" if close else ""
            raise InputError(f"{where}: unknown key {key!r}.{hint} Valid keys: "
                             f"{', '.join(allowed)}.")


def json_safe(o):
    """JSON-safe copy: numpy to Python, non-finite floats to None."""
    if isinstance(o, dict):
        return {str(k): json_safe(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [json_safe(v) for v in o]
    if isinstance(o, np.ndarray):
        return json_safe(o.tolist())
    if isinstance(o, bool | np.bool_):
        return bool(o)
    if isinstance(o, int | np.integer):
        return int(o)
    if isinstance(o, float | np.floating):
        return float(o) if math.isfinite(o) else None
    return o


def json_text(obj, indent: int | None = 2) -> str:
    """``obj`` as strict JSON (RFC 8259): NaN and infinities, which ``json.dumps`` writes as
    the non-JSON ``NaN``/``-Infinity``, become null; numpy scalars and arrays become numbers
    and lists. Every JSON dbbcal prints or writes goes through here."""
    return json.dumps(json_safe(obj), indent=indent, allow_nan=False)


# a number as data files write it: ASCII digits, optional sign, point and exponent.
# float() also takes "1_000", "١٢" and " nan "; those are refused (None) here.
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?", re.ASCII)

MAX_LENGTH_MM = 1e5
"""Largest plausible length or position, mm (100 m: far beyond any robot cell); larger
values in robot files and data files are refused as unit or column mistakes."""


MAX_JOINT_DEG = 1e5
"""Largest plausible joint angle or angle offset, degrees (a larger value is a unit mistake
or a corrupted file)."""

MAX_PAYLOAD_KG = 1e4
"""Largest plausible payload, kg (the heaviest industrial robots carry about 2,300 kg)."""


def parse_number(text: str) -> float | None:
    """``text`` (stripped) as a finite float if it is a plain decimal number, else None."""
    s = text.strip()
    if not _NUMBER.fullmatch(s):
        return None
    v = float(s)
    return v if math.isfinite(v) else None


def number_hint(text: str) -> str:
    """A hint for a cell that :func:`parse_number` refused ('' if none applies)."""
    if "_" in text:
        return " (digit separators '_' are not allowed)"
    if ";" in text:
        return " (the separator is ',', not ';')"
    return ""
