"""Safe output: atomic writes and refusal to overwrite a user's files without ``force``."""

from __future__ import annotations

import math
import os
import re
import tempfile
from pathlib import Path

from dbbcal.errors import InputError
from dbbcal.run_folder import current_umask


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
    import tomllib

    p = Path(path)
    src = str(p)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{src}: no such {what}; check the path.") from None
    except IsADirectoryError:
        raise InputError(f"{src}: is a folder, not a {what}.") from None
    except OSError as exc:
        raise InputError(f"{src}: cannot read the {what} ({exc.strerror}).") from None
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
    import difflib

    allowed = tuple(allowed)
    for key in table:
        if key not in allowed:
            close = difflib.get_close_matches(key, allowed, n=1, cutoff=0.5)
            hint = f" Did you mean {close[0]!r}?" if close else ""
            raise InputError(f"{where}: unknown key {key!r}.{hint} Valid keys: "
                             f"{', '.join(allowed)}.")


def json_safe(o):
    """JSON-safe copy: numpy to Python, non-finite floats to None."""
    import math

    import numpy as np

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
    import json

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
