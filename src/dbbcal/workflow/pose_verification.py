"""ISO 9283 pose files as verification items: the pose accuracy AP and repeatability RP
of every pose after compensation, beside the same file measured before.

An ISO 9283 pose CSV (:mod:`dbbcal.metrology.iso9283`) among ``dbbcal verify``'s AFTER
or ``--before`` files is recognised by its ``x_cmd_mm`` column. The files are paired in
the order given (one program measured before and after); the poses of a pair by name.
Per pose: AP and RP after and before (mm), their signed changes (%), the cycles. The
verdict judges the poses' AP and RP as classes (:func:`~dbbcal.workflow.judged.
measured_classes`): a pose whose AP got worse is a warning.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from dbbcal.errors import InputError
from dbbcal.metrology.iso9283 import Iso9283Data, iso9283, read_iso9283_csv
from dbbcal.workflow.verdict import change_pct

__all__ = ["PoseInput", "pose_figures", "read_pose_input"]


@dataclass
class PoseInput:
    """One ISO 9283 pose file: ``name`` (the file's stem), ``data`` its
    :class:`~dbbcal.metrology.iso9283.Iso9283Data`, ``source`` the path."""

    name: str
    data: Iso9283Data
    source: str

    def __repr__(self) -> str:
        return f"PoseInput({self.name!r}, {self.data!r})"


def read_pose_input(path: str | os.PathLike) -> PoseInput:
    """Read an ISO 9283 pose CSV as a verification item (InputError naming the file, line
    and column on bad input)."""
    p = Path(path)
    return PoseInput(p.stem, read_iso9283_csv(p), str(p))


def _pairs(after: list[PoseInput], before: list[PoseInput]) -> list:
    if not before:
        return [(a, None) for a in after]
    if len(before) != len(after):
        raise InputError(f"{len(after)} ISO 9283 pose file(s) after but {len(before)} "
                         "before: give one 'before' file per 'after' file, in the same order")
    return list(zip(after, before, strict=True))


def pose_figures(after: list[PoseInput], before: list[PoseInput]) -> dict:
    """``{name: {"source", "poses": [{"pose", "cycles", "AP_after_mm", "RP_after_mm",
    and with a before file "AP_before_mm", "RP_before_mm", "AP_change_pct",
    "RP_change_pct"}], "distances": [...after's AD, RD...], "before_source"}}`` of the
    pose files (mm; the ISO 9283 definitions of :mod:`dbbcal.metrology.iso9283`).

    Raises
    ------
    InputError
        Another number of files before than after, or a pose after that the file before
        does not have.
    """
    out = {}
    for a, b in _pairs(list(after), list(before)):
        fa = iso9283(a.data)
        entry = {"source": a.source, "poses": [], "distances": fa["distances"]}
        fb = None
        if b is not None:
            fb = {p["pose"]: p for p in iso9283(b.data)["poses"]}
            entry["before_source"] = b.source
        for p in fa["poses"]:
            row = {"pose": p["pose"], "cycles": p["cycles"], "AP_after_mm": p["AP_mm"],
                   "RP_after_mm": p["RP_mm"]}
            if fb is not None:
                if p["pose"] not in fb:
                    raise InputError(f"{a.source}: pose {p['pose']!r} is not in the 'before' "
                                     f"file {b.source}; measure the same program before and "
                                     "after")
                q = fb[p["pose"]]
                row.update(AP_before_mm=q["AP_mm"], RP_before_mm=q["RP_mm"],
                           AP_change_pct=change_pct(q["AP_mm"], p["AP_mm"]),
                           RP_change_pct=change_pct(q["RP_mm"], p["RP_mm"]))
            entry["poses"].append(row)
        name = a.name if a.name not in out else f"{a.name} ({a.source})"
        out[name] = entry
    return out
