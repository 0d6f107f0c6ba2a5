"""Input files of the benchmarks on public data: a folder the user gives, or the files
downloaded from the authors' GitHub repository at a fixed commit."""

from __future__ import annotations

import sys
import tempfile
import urllib.request
from pathlib import Path


def github_files(data_dir: Path | None, repo: str, commit: str, paths, *, prefix: str,
                 holds: str, timeout_s: float = 60.0) -> dict[str, Path]:
    """File name -> path of each of ``paths`` (repository-relative) of ``repo`` at
    ``commit``: in ``data_dir``, or downloaded into a new temporary folder (named with
    ``prefix``) when it is None. Exits with what to do when a download fails or a file is
    missing (``holds``: what --data must hold)."""
    names = [Path(p).name for p in paths]
    if data_dir is None:
        data_dir = Path(tempfile.mkdtemp(prefix=prefix))
        for p, name in zip(paths, names, strict=True):
            url = f"https://raw.githubusercontent.com/{repo}/{commit}/{p}"
            try:
                with urllib.request.urlopen(url, timeout=timeout_s) as r:
                    (data_dir / name).write_bytes(r.read())
            except OSError as exc:
                sys.exit(f"could not download {url} ({exc}). Download {', '.join(paths)} "
                         f"from https://github.com/{repo} (commit {commit[:7]}) into a "
                         "folder and run again with --data FOLDER.")
    out = {}
    for name in names:
        f = Path(data_dir) / name
        if not f.exists():
            sys.exit(f"{f}: missing; --data must hold {holds}.")
        out[name] = f
    return out
