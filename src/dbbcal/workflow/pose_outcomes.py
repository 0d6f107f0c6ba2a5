"""What a calibration means for its pose data and for each kind of reading.

:func:`pose_outcomes` gives, per pose set and station, the 3-D error of every measured
point before (the nominal model, the station fitted) and after the calibration, in
sample and, where the default fit cross-validated, held out (each pose predicted by the
fold that left it out, its station fitted on the training poses), and the station's
placement. :func:`kind_residuals` splits the residuals by the kind of reading (``dbb``,
``xy``, ``xyz``, ``axis``, ``pose``), each RMS on its own: readings of different
instruments are never pooled into one figure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dbbcal.identification.blocks import blocks_from_campaign
from dbbcal.identification.pose_block import station_matrix
from dbbcal.kinematics.transforms import matrix_to_rpy

__all__ = ["PoseOutcome", "kind_residuals", "point_offsets", "pose_outcomes",
           "tool_point_table"]


@dataclass(frozen=True)
class PoseOutcome:
    """One pose set measured from one station (mm, deg).

    ``error_before_mm``, ``error_after_mm`` (N,) the 3-D distance of each measured point
    from its prediction, in sample; ``error_held_out_mm`` (N,) under the fold that held
    its pose out, or None; ``instrument_from_base`` (4, 4) the station's placement (None
    in the base frame).
    """

    name: str
    pose_set: str
    station: str
    frame: str
    instrument: str
    noise_mm: float
    n_poses: int
    points: tuple[str, ...]
    error_before_mm: np.ndarray
    error_after_mm: np.ndarray
    error_held_out_mm: np.ndarray | None
    instrument_from_base: np.ndarray | None

    def to_json_dict(self) -> dict:
        def stats(e):
            if e is None:
                return None
            return {"mean": float(np.mean(e)), "max": float(np.max(e)),
                    "rms": float(np.sqrt(np.mean(e * e)))}

        out = {"name": self.name, "pose_set": self.pose_set, "station": self.station,
               "frame": self.frame, "instrument": self.instrument,
               "noise_mm": self.noise_mm, "poses": self.n_poses,
               "points_measured": len(self.error_after_mm), "tool_points": list(self.points),
               "error_3d_before_mm": stats(self.error_before_mm),
               "error_3d_after_mm": stats(self.error_after_mm),
               "error_3d_held_out_mm": stats(self.error_held_out_mm)}
        if self.instrument_from_base is not None:
            t = self.instrument_from_base
            out["station_placement"] = {
                "instrument_from_base": [[float(v) for v in row] for row in t],
                "xyz_mm": [float(v) for v in t[:3, 3]],
                "rpy_deg": [math.degrees(float(v)) for v in matrix_to_rpy(t)],
                "convention": "p_instrument = R p_base + t; R = Rz(yaw) Ry(pitch) Rx(roll)"}
        return out


def _blocks(campaign):
    return blocks_from_campaign(campaign.resolved())


def _row_slices(blocks):
    out, row = [], 0
    for b in blocks:
        out.append(slice(row, row + b.n_rows))
        row += b.n_rows
    return out


def _errors_3d(rows: np.ndarray, n: int) -> np.ndarray:
    """(n,) 3-D error of each sample from component-major (3n,) residual rows."""
    return np.linalg.norm(np.asarray(rows, float).reshape(3, n), axis=0)


def pose_outcomes(result, campaign, residual_before_mm: np.ndarray,
                  residual_after_mm: np.ndarray) -> list[PoseOutcome]:
    """The :class:`PoseOutcome` of every pose block of ``campaign`` (none without pose
    data); ``residual_*_mm`` (m,) are the outcomes' unweighted residuals in the order of
    :func:`~dbbcal.identification.observations.blocks_from_campaign`."""
    if not getattr(campaign, "poses", None):
        return []
    blocks = _blocks(campaign)
    held = {} if result.combination_fit is None or not result.applied else \
        dict(getattr(result.combination_fit, "held_out_poses", {}) or {})
    nuis = dict(zip(result.nuisance_names, result.nuisance_values, strict=True))
    out = []
    for b, rs in zip(blocks, _row_slices(blocks), strict=True):
        if b.kind != "pose":
            continue
        n = b.n_samples
        placement = None
        if b.placed:
            nu = np.array([nuis[f"{b.setup}:{c}"] for c in ("tx", "ty", "tz", "rx", "ry",
                                                             "rz")])
            placement = station_matrix(nu, b.r0)
        h = held.get(b.name)
        out.append(PoseOutcome(
            name=b.name, pose_set=b.pose_set, station=b.station, frame=b.frame,
            instrument=b.instrument, noise_mm=float(b.sigma_mm),
            n_poses=len(dict.fromkeys(b.pose_ids)),
            points=tuple(dict.fromkeys(b.point_names[i] for i in b.point_index)),
            error_before_mm=_errors_3d(residual_before_mm[rs], n),
            error_after_mm=_errors_3d(residual_after_mm[rs], n),
            error_held_out_mm=None if h is None else _errors_3d(h, n),
            instrument_from_base=placement))
    return out


def kind_residuals(result, campaign, residual_before_mm: np.ndarray,
                   residual_after_mm: np.ndarray) -> dict:
    """``{kind: {"readings", "before", "after"}}``: the RMS (mm) of each kind's readings
    before and after, in sample, each kind on its own; pose data also ``held_out`` (the
    RMS under the cross-validation folds) when there is one."""
    blocks = _blocks(campaign)
    parts: dict[str, list] = {}
    for b, rs in zip(blocks, _row_slices(blocks), strict=True):
        parts.setdefault(b.kind, []).append(rs)
    held = {} if result.combination_fit is None or not result.applied else \
        dict(getattr(result.combination_fit, "held_out_poses", {}) or {})
    out = {}
    for kind, slices in parts.items():
        rb = np.concatenate([residual_before_mm[s] for s in slices])
        ra = np.concatenate([residual_after_mm[s] for s in slices])
        entry = {"readings": int(rb.size), "before": float(np.sqrt(np.mean(rb * rb))),
                 "after": float(np.sqrt(np.mean(ra * ra)))}
        if kind == "pose" and held:
            e = np.concatenate([np.asarray(v, float) for v in held.values()])
            entry["held_out"] = float(np.sqrt(np.mean(e * e)))
        out[kind] = entry
    return out


def tool_point_table(result, campaign) -> dict:
    """``{point: {"nominal_mm", "identified_mm", "std_mm"}}`` of the campaign's tool
    points (tool frame; the identified value is what ``calibrated_robot.toml`` holds)."""
    if not getattr(campaign, "tool_points", None):
        return {}
    names = list(result.param_names)
    out = {}
    for p, nominal in campaign.tool_points.items():
        std = []
        for c in "xyz":
            k = names.index(f"{p}:{c}") if f"{p}:{c}" in names else None
            std.append(None if k is None or not np.isfinite(result.std[k])
                       else float(result.std[k]))
        ident = result.calibrated.tool_points.get(p, tuple(nominal))
        out[p] = {"nominal_mm": [float(v) for v in nominal],
                  "identified_mm": [float(v) for v in ident], "std_mm": std}
    return out


def point_offsets(extensions, model) -> np.ndarray:
    """The values of the tool-point extensions for ``model``'s fitted ``tool_points``
    (offsets from the campaign's nominal points; zero for a point the model lacks)."""
    out = []
    for e in extensions:
        for i, n in enumerate(e.point_names):
            p = model.tool_points.get(n)
            out.append(np.zeros(3) if p is None else np.asarray(p, float) - e.nominal[i])
    return np.concatenate(out) if out else np.zeros(0)
