"""Writing pose sets: the CSV of a :class:`~dbbcal.campaign.poses.PoseSet` and the TOML
lines of its ``[[poses]]`` table and of ``[tool_points]`` (format in
:mod:`dbbcal.campaign.poses`)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from dbbcal.campaign.poses import PoseSet
from dbbcal.fileio import atomic_write_text, check_writable

__all__ = ["pose_csv_text", "pose_tables_toml", "write_pose_csv"]


def _toml_str(v: str) -> str:
    return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'


def pose_csv_text(s: PoseSet) -> str:
    """The CSV text of ``s``: ``q1..qN`` (deg), ``x_mm, y_mm, z_mm``, ``point``, ``pose``
    and, when ``s`` has them, ``station``, ``time_s``, ``payload_kg``. Numbers are written
    with every digit (``repr``), so the file reads back to the same values."""
    n = s.joints_deg.shape[1]
    head = [f"q{i}" for i in range(1, n + 1)] + ["x_mm", "y_mm", "z_mm", "point", "pose"]
    extra = []
    if s.stations is not None:
        head.append("station")
        extra.append(s.stations)
    for name, col in (("time_s", s.time_s), ("payload_kg", s.payload_kg)):
        if col is not None:
            head.append(name)
            extra.append([repr(float(v)) for v in col])
    rows = [",".join(head)]
    for r in range(s.n_samples):
        cells = [repr(float(v) + 0.0) for v in s.joints_deg[r]]   # + 0.0: no "-0.0"
        cells += [repr(float(v) + 0.0) for v in s.xyz_mm[r]]
        cells += [s.points[r], s.poses[r]] + [str(col[r]) for col in extra]
        rows.append(",".join(cells))
    return "\n".join(rows) + "\n"


def write_pose_csv(path: str | os.PathLike, s: PoseSet, force: bool = False) -> Path:
    """Write ``s`` as a pose CSV (atomically; an existing file only with ``force``)."""
    p = check_writable(path, force)
    atomic_write_text(p, pose_csv_text(s), force=True)
    return p


def pose_tables_toml(sets, tool_points: dict) -> list[str]:
    """TOML lines of the ``[[poses]]`` tables of ``sets`` (``data`` = each set's
    ``data_file``, default ``NAME.csv``; ``noise_mm`` written unless it is the default) and
    of ``[tool_points]`` (mm). ``[tool_points]`` comes last: a TOML table header takes the
    keys that follow it."""
    out: list[str] = []
    for s in sets:
        out += ["", "[[poses]]", f"name = {_toml_str(s.name)}",
                f"data = {_toml_str(s.data_file or s.name + '.csv')}",
                f"frame = {_toml_str(s.frame)}", f"instrument = {_toml_str(s.instrument)}"]
        if not s.noise_default:
            out.append(f"noise_mm = {float(s.noise_mm)!r}")
    if tool_points:
        out += ["", "[tool_points]"]
        for name, v in tool_points.items():
            xyz = ", ".join(repr(float(x)) for x in np.asarray(v, dtype=float))
            out.append(f"{_toml_key(name)} = [{xyz}]")
    return out


def _toml_key(name: str) -> str:
    bare = name and all(c.isalnum() or c in "-_" for c in name) and name.isascii()
    return name if bare else _toml_str(name)
