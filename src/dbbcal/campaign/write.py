"""Writing a campaign: the TOML plus one CSV per circle and line (atomically)."""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import numpy as np

from dbbcal.campaign.campaign import Campaign
from dbbcal.campaign.poses_write import pose_tables_toml, write_pose_csv
from dbbcal.errors import InputError
from dbbcal.fileio import atomic_write_text, check_writable
from dbbcal.metrology.circle_io import CircleMeta, write_circle_csv
from dbbcal.metrology.interferometer import write_positioning_csv
from dbbcal.presets import list_presets

__all__ = ["circle_geometry_lines", "write_campaign"]


def _toml_value(v) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float | np.floating | np.integer):
        return repr(float(v))
    return "[" + ", ".join(_toml_value(x) for x in v) + "]"


def circle_geometry_lines(c, campaign_length_mm: float) -> list[str]:
    """TOML lines of a circle's geometry after name/centre/data (defaults left out)."""
    out = [f"direction = {_toml_value(c.direction)}",
           f"tool_rpy = {_toml_value(c.tool_rpy_deg)}"]
    if c.custom_plane:
        out += [f"normal = {_toml_value(c.frame[2])}",
                f"zero_direction = {_toml_value(c.frame[0])}"]
    elif c.plane != "xy":
        out.append(f"plane = {_toml_value(c.plane)}")
    if c.setup != c.name:
        out.append(f"setup = {_toml_value(c.setup)}")
    if c.bar_length_mm is not None and c.bar_length_mm != campaign_length_mm:
        out.append(f"bar_length = {_toml_value(c.bar_length_mm)}")
    if c.start_deg is not None:
        out += [f"start_deg = {_toml_value(c.start_deg)}",
                f"span_deg = {_toml_value(c.span_deg)}"]
    if c.program_file:
        out.append(f"program = {_toml_value(c.program_file)}")
    if getattr(c, "payload_kg", None) is not None:
        out.append(f"payload_kg = {_toml_value(c.payload_kg)}")
    if getattr(c, "repeat_of", ""):
        out.append(f"repeat_of = {_toml_value(c.repeat_of)}")
    if getattr(c, "start_time_s", None) is not None:
        out.append(f"start_time = {_toml_value(c.start_time_s)}")
    return out


def write_campaign(path: str | os.PathLike, campaign: Campaign, force: bool = False,
                   write_joints: bool = True) -> Path:
    """Write ``campaign`` as a campaign TOML plus one CSV per circle/line (atomically).

    The CSVs go next to the TOML under each test's ``data_file`` (default ``NAME.csv``);
    the robot is written by name when it is a preset (``robot_ref``), otherwise as
    ``robot.toml`` beside the campaign. With ``write_joints`` a circle's resolved joints
    are written as ``q1..qN`` (degrees). Every target file is checked first, so nothing is
    overwritten (nor half a campaign written) unless ``force``. Returns the TOML path.
    """
    p = Path(path)
    base = p.parent
    ref = campaign.robot_ref
    robot_file = None
    if not ref or (ref not in list_presets() and not (base / ref).exists()):
        ref = "robot.toml"
        robot_file = base / ref
    plan = [p] + ([robot_file] if robot_file else [])
    circle_files = [c.data_file or f"{c.name}.csv" for c in campaign.circles]
    line_files = [ln.data_file or f"{ln.name}.csv" for ln in campaign.lines]
    pose_files = [s.data_file or f"{s.name}.csv" for s in campaign.poses]
    plan += [base / f for f in circle_files + line_files + pose_files]
    if len({str(x) for x in plan}) != len(plan):
        raise InputError(f"{p}: two outputs would share a file name; give the tests distinct "
                         "names or data files.")
    for f in plan:
        check_writable(f, force)

    out = [f"robot = {_toml_value(ref)}"]
    if campaign.name:
        out.append(f"name = {_toml_value(campaign.name)}")
    if campaign.ik_seed_deg is not None:
        out.append(f"ik_seed_deg = {_toml_value(campaign.ik_seed_deg)}")
    if campaign.bar_length_mm is not None:
        out += ["", "[ballbar]", f"length = {_toml_value(campaign.bar_length_mm)}"]
    for c, f in zip(campaign.circles, circle_files, strict=True):
        out += ["", "[[circle]]", f"name = {_toml_value(c.name)}",
                f"centre = {_toml_value(c.centre_mm)}", f"data = {_toml_value(f)}"]
        out += circle_geometry_lines(c, campaign.bar_length_mm)
    for ln, f in zip(campaign.lines, line_files, strict=True):
        out += ["", "[[line]]", f"name = {_toml_value(ln.name)}",
                f"origin = {_toml_value(ln.origin_mm)}",
                f"direction = {_toml_value(ln.direction)}", f"data = {_toml_value(f)}",
                f"tool_rpy = {_toml_value(ln.tool_rpy_deg)}"]
    out += pose_tables_toml([replace(s, data_file=f) for s, f in
                             zip(campaign.poses, pose_files, strict=True)],
                            campaign.tool_points)

    if robot_file is not None:
        campaign.robot.to_toml(robot_file, force=True)
    for c, f in zip(campaign.circles, circle_files, strict=True):
        data = c.data
        if write_joints and data.joints_deg is None and c.joints_rad is not None:
            data = replace(data, joints_deg=np.degrees(c.joints_rad))
        meta = CircleMeta(name=c.name, centre_mm=c.centre_mm,
                          nominal_length_mm=c.length(campaign.bar_length_mm), plane=c.plane,
                          direction=c.direction)
        write_circle_csv(base / f, data, force=True, meta=meta)
    for ln, f in zip(campaign.lines, line_files, strict=True):
        write_positioning_csv(base / f, ln.data, force=True)
    for ps, f in zip(campaign.poses, pose_files, strict=True):
        write_pose_csv(base / f, ps, force=True)
    atomic_write_text(p, "\n".join(out) + "\n", force=True)
    return p
