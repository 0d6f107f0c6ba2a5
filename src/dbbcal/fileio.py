"""Safe output: atomic writes and refusal to overwrite a user's files without ``force``."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from dbbcal.errors import InputError


def check_writable(path: str | os.PathLike, force: bool = False) -> Path:
    """Return ``path`` as a Path, refusing an existing file unless ``force``.

    Raises
    ------
    InputError
        If the file exists and ``force`` is false (the message says to pass --force
        or choose another name).
    """
    p = Path(path)
    if p.exists() and not force:
        raise InputError(
            f"{p}: already exists; refusing to overwrite it. "
            "Choose another output name or pass --force."
        )
    return p


def atomic_write_bytes(path: str | os.PathLike, data: bytes, force: bool = True) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file in the same folder, then rename).

    A reader never sees a half-written file and an interrupted write leaves the old
    file (if any) untouched. ``force=False`` refuses to replace an existing file.
    """
    p = check_writable(path, force)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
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


def read_data_lines(path: str | os.PathLike) -> tuple[str, list[tuple[int, str]]]:
    """The non-blank, non-comment (``#``) lines of a UTF-8 text file with their 1-based
    line numbers, and the file's name for messages.

    Raises
    ------
    InputError
        If the file does not exist or is not UTF-8 text (the message names the file).
    """
    p = Path(path)
    src = str(p)
    try:
        lines = p.read_text(encoding="utf-8-sig").splitlines()
    except FileNotFoundError:
        raise InputError(f"{src}: no such file; check the path.") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{src}: cannot be read as UTF-8 text ({exc}).") from None
    return src, [(k + 1, s.strip()) for k, s in enumerate(lines)
                 if s.strip() and not s.lstrip().startswith("#")]
