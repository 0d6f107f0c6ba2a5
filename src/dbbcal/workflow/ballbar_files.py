"""A ball-bar time series and a controller joint log (files) -> one circle test, with
the record of what was done (what ``dbbcal import ballbar`` writes): the synchronisation
and cut are :func:`dbbcal.metrology.ballbar_import.import_ballbar`'s; this reads the
files, names them with their SHA-256 and judges the feed-move fits.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from dbbcal import __version__
from dbbcal.kinematics import load_robot
from dbbcal.metrology.ballbar_import import import_ballbar
from dbbcal.metrology.circle_data import CircleData
from dbbcal.metrology.timeseries_io import read_ballbar_series, read_joint_log

__all__ = ["RESIDUAL_WARN_MM", "import_ballbar_files"]

RESIDUAL_WARN_MM = 0.005
"""A feed-move fit residual above this (bar noise is ~0.4 um) means the two traces do
not have the same shape: typically a log of commanded, not actual, positions."""


def _file_info(path: str | os.PathLike) -> dict:
    return {"path": str(path), "sha256": hashlib.sha256(Path(path).read_bytes()).hexdigest()}


def import_ballbar_files(ballbar_path: str | os.PathLike, log_path: str | os.PathLike,
                         robot: str, output: str | os.PathLike, *, arc_deg: float = 360.0,
                         samples: int = 0) -> tuple[CircleData, dict]:
    """Synchronise the ball-bar series at ``ballbar_path`` with the joint log at
    ``log_path`` for ``robot`` (a preset or robot TOML) and cut the circle test.

    Returns the :class:`~dbbcal.metrology.circle_io.CircleData` and the JSON-able record
    (dbbcal version, both files with their SHA-256, ``output``, the clock fit, the cut,
    and ``warnings``: feed moves whose fit residual exceeds :data:`RESIDUAL_WARN_MM`).
    """
    model = load_robot(robot)
    series = read_ballbar_series(ballbar_path)
    t_log, q_log, log_src = read_joint_log(log_path, model.n_joints)
    data, record = import_ballbar(
        series.time_s, series.deviation_mm, series.meta, t_log, q_log, model,
        arc_deg=arc_deg, samples=samples, source=series.source, log_source=log_src,
        direction=series.meta.direction if "direction" in series.given else None)
    record = {"dbbcal_version": __version__, "ballbar_file": _file_info(ballbar_path),
              "joint_log_file": _file_info(log_path), "robot": robot,
              "output": str(output), **record}
    warnings = []
    for key in ("feed_in", "feed_out"):
        rms = record["clock"][key]["residual_rms_mm"]
        if rms > RESIDUAL_WARN_MM:
            warnings.append(f"{series.source}: the {key.replace('_', '-')} move of the joint "
                            f"log does not match the ball bar's (residual {1e3 * rms:.1f} um "
                            "RMS, the bar's noise is ~0.4 um): if the log holds commanded "
                            "positions, the offset includes part of the servo delay; log "
                            "the actual positions if the controller can.")
    record["warnings"] = warnings
    return data, record
