"""Designed campaign folders: writing a plan and reading it back.

A design folder holds ``campaign.toml`` (a campaign *plan*: the campaign format of
docs/formats.md without ``data``), ``programs/NAME.csv`` (one joint program per circle:
``angle_deg, q1..qN`` in degrees), ``design.json`` (what ``dbbcal design --json`` prints)
and ``report.md``; ``robot.toml`` too when the robot is not a preset. The folder is
written in a temporary sibling and renamed into place, so it is there whole or not at
all; an existing non-empty folder is refused unless ``force``.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dbbcal.campaign.read import _TOP_KEYS, _check_keys, parse_circle_table
from dbbcal.csv_core import read_head, read_numeric
from dbbcal.errors import InputError
from dbbcal.kinematics import load_robot
from dbbcal.presets import list_presets

__all__ = ["PlannedCircle", "check_output_dir", "design_json", "read_plan", "write_design"]


def _fmt(v: float) -> str:
    return repr(float(v))


def _circle_names(result) -> list[list[str]]:
    return [[f"S{k + 1}-C{j + 1}" for j in range(len(g))] for k, g in enumerate(result.setups)]


def design_json(result) -> dict:
    """The ``--json`` document of a design (keys of issue 10 plus details)."""
    o = result.options
    names = _circle_names(result)
    setups = []
    for k, (g, nm) in enumerate(zip(result.setups, names, strict=True)):
        setups.append({
            "name": f"S{k + 1}",
            "centre_mm": [float(v) for v in g[0].centre_mm],
            "circles": [{
                "name": n, "plane": c.plane,
                "tool_rpy_deg": [float(v) for v in c.tool_rpy_deg],
                "bar_length_mm": float(c.bar_length_mm),
                "start_deg": float(c.start_deg), "span_deg": float(c.span_deg),
                "direction": c.direction,
                "program": f"programs/{n}.csv",
                "min_clearance_mm": float(c.min_clearance_mm),
                "stroke_used_mm": float(c.stroke_used_mm),
            } for c, n in zip(g, nm, strict=True)],
        })
    return {
        "rank": int(result.rank),
        "rank_at_noise": int(result.rank_at_noise),
        "max_rank": int(result.max_rank),
        "considered": result.considered,
        "identifiable": list(result.identifiable),
        "unidentifiable": list(result.unidentifiable),
        "pivot_placements": len(result.setups),
        "circles": int(result.n_circles),
        "cost": float(result.cost()),
        "candidates": int(result.n_candidates),
        "rejected": {k: int(v) for k, v in sorted(o.rejected.items())},
        "paper_campaign_rank": result.paper_rank,
        "both_directions": bool(o.both_directions),
        "validation": dict(result.validation),
        "setups": setups,
        "predicted": dict(result.predicted),
        "rank_rule": "numerical rank of the column-scaled Jacobian (angles times "
                     f"R = {result.reach_mm:g} mm), per-set-up centres projected out, bar "
                     "length known, relative tolerance 1e-8; rank_at_noise: combinations with "
                     f"noise/s_i <= {o.max_std_mm:g} mm at noise {o.noise_mm:g} mm",
        "options": {
            "bar_lengths_mm": [float(v) for v in o.bar_lengths_mm],
            "max_setups": int(o.max_setups), "min_setups": int(o.min_setups),
            "max_circles": int(o.max_circles),
            "pivot_cost": float(o.pivot_cost), "circle_cost": float(o.circle_cost),
            "volume_mm": o.volume.to_list(), "floor_z_mm": float(o.floor_z_mm),
            "tool_xyz_mm": [float(v) for v in result.robot.tool[:3]],
            "noise_mm": float(o.noise_mm), "max_std_mm": float(o.max_std_mm),
            "step_deg": float(o.step_deg), "seed": int(o.seed),
        },
        "timings_s": {k: float(v) for k, v in result.timings_s.items()},
    }


def _plan_toml(result, robot_ref: str) -> str:
    names = _circle_names(result)
    L0 = float(result.setups[0][0].bar_length_mm)
    out = [f'robot = "{robot_ref}"',
           f'name = "designed campaign: {len(result.setups)} set-ups, {result.n_circles} '
           f'circles, structural rank {result.rank} of max {result.max_rank}"', "",
           "[ballbar]", f"length = {_fmt(L0)}"]
    for k, (g, nm) in enumerate(zip(result.setups, names, strict=True)):
        for c, n in zip(g, nm, strict=True):
            out += ["", "[[circle]]", f'name = "{n}"', f'setup = "S{k + 1}"',
                    "centre = [" + ", ".join(_fmt(v) for v in c.centre_mm) + "]",
                    f'plane = "{c.plane}"',
                    "tool_rpy = [" + ", ".join(_fmt(v) for v in c.tool_rpy_deg) + "]",
                    f"bar_length = {_fmt(c.bar_length_mm)}",
                    f"start_deg = {_fmt(c.start_deg)}", f"span_deg = {_fmt(c.span_deg)}",
                    f'direction = "{c.direction}"', f'program = "programs/{n}.csv"']
    return "\n".join(out) + "\n"


def _program_csv(n_joints: int, ang: np.ndarray, q: np.ndarray) -> str:
    head = "angle_deg," + ",".join(f"q{j + 1}" for j in range(n_joints))
    rows = [",".join([_fmt(a)] + [_fmt(v) for v in np.degrees(qq)])
            for a, qq in zip(ang, q, strict=True)]
    return head + "\n" + "\n".join(rows) + "\n"


def _validation_line(v: dict) -> str:
    if not v:
        return "- folds: not checked"
    lost = v["folds_losing_rank"]
    return (f"- cross-validation folds ({v['kind']}, {v['folds']}): "
            + ("every fold determines all " if not lost else
               f"{len(lost)} fold(s) lose some of the ") + f"{v['rank']} combinations"
            + (f"; {v['circles_added']} circle(s) added for it" if v.get("circles_added")
               else "") + f" (misfit correlation assumed {v['correlation_deg']:g} deg)")


def _report_md(doc: dict) -> str:
    p = doc["predicted"]
    lines = [
        "# Designed ball-bar campaign", "",
        f"- structural rank {doc['rank']} of max_rank {doc['max_rank']} (considered: "
        f"{len(doc['considered'])} parameters); {doc['rank_at_noise']} pass the noise rule",
        f"- paper's campaign on this robot: structural rank {doc['paper_campaign_rank']}",
        f"- {doc['pivot_placements']} pivot placements, {doc['circles']} circles, cost "
        f"{doc['cost']:g} (pivot {doc['options']['pivot_cost']:g}, circle "
        f"{doc['options']['circle_cost']:g})",
        f"- candidates: {doc['candidates']} runnable; rejected: "
        + (", ".join(f"{k} {v}" for k, v in doc["rejected"].items()) or "none"),
        f"- unidentifiable (structural): {', '.join(doc['unidentifiable']) or '-'}",
        f"- each circle run both ways: {'yes' if doc['both_directions'] else 'no'}",
        _validation_line(doc.get("validation") or {}), "",
        "## Predicted held-out error (first order, geometric errors only)", "",
        "| | absolute, mm | after rigid fit, mm |", "|---|---|---|",
        f"| before | {p['before_abs_mm']:.4f} | {p['before_rigid_mm']:.4f} |",
        f"| after | {p['after_abs_mm']:.4f} | {p['after_rigid_mm']:.4f} |", "",
        f"{p['validation_poses']} validation poses; {p['method']}.", ""]
    mc = p.get("monte_carlo")
    if mc:
        lines += [f"## Monte Carlo on the virtual cell ({mc['draws']} draws, {mc['effects']})",
                  "", "RMS held-out position error, mean over the draws, mm (absolute / "
                  "after rigid fit); the vertical circles' mean LSC roundness of the "
                  "compensated path (first order), mm:", "",
                  "| campaign | model | tilted tool | vertical planes | roundness |",
                  "|---|---|---|---|---|"]
        for camp in ("designed", "paper"):
            if camp not in mc:
                continue
            for model in ("nominal", "calibrated", "oracle"):
                if model not in mc[camp]:
                    continue
                row = mc[camp][model]
                cells = " | ".join(f"{row[c]['abs_mean_mm']:.4f} / {row[c]['rigid_mean_mm']:.4f}"
                                   for c in ("tilted", "vertical") if c in row)
                rd = row.get("vertical", {}).get("roundness_mean_mm")
                lines.append(f"| {camp} | {model} | {cells} | "
                             + (f"{rd:.4f} |" if rd is not None else "- |"))
        def _fit(s: dict) -> str:
            return (f"structural rank {s.get('rank')}, combinations fitted {{value: draws}} "
                    f"{s.get('fitted')} (the smallest candidate within one standard error "
                    f"of the lowest cross-validated error; folds {{kind: draws}} "
                    f"{s.get('folds')}), not applied (scored as nominal) "
                    f"{s.get('not_applied')}")

        lines += ["", "Calibrated with the default identification of `dbbcal calibrate` "
                  "(cross-validated; a draw whose calibration is not applied counts as the "
                  f"nominal model). Designed: {_fit(mc['designed'])}"
                  + (f"; paper: {_fit(mc['paper'])}" if "paper" in mc else "")
                  + f"; CPU per draw {mc['designed']['cpu_s_per_draw']['mean']:.2f} s (mean).",
                  ""]
    lines += ["## Set-ups", ""]
    for s in doc["setups"]:
        lines.append(f"### {s['name']}: pivot at {s['centre_mm']} mm")
        lines.append("")
        lines.append("| circle | plane | tool rpy, deg | bar, mm | arc, deg | program |")
        lines.append("|---|---|---|---|---|---|")
        for c in s["circles"]:
            lines.append(f"| {c['name']} | {c['plane']} | {c['tool_rpy_deg']} | "
                         f"{c['bar_length_mm']:g} | {c['start_deg']:g} + {c['span_deg']:g} | "
                         f"{c['program']} |")
        lines.append("")
    lines.append(f"Rank rule: {doc['rank_rule']}.")
    return "\n".join(lines) + "\n"


def check_output_dir(out_dir: str | os.PathLike, force: bool = False) -> Path:
    """The output folder as a Path; InputError if it is a file, or a non-empty folder
    without ``force`` (checked before any work, and again when writing)."""
    out = Path(out_dir)
    if out.exists():
        if not out.is_dir():
            raise InputError(f"{out}: exists and is not a folder; choose another --out.")
        if any(out.iterdir()) and not force:
            raise InputError(f"{out}: folder exists and is not empty; refusing to write into "
                             "it. Choose a new --out folder or pass --force.")
    return out


def write_design(result, out_dir: str | os.PathLike, force: bool = False) -> Path:
    """Write the design folder (module docstring); returns its path."""
    out = check_output_dir(out_dir, force)
    ref = result.robot_ref if result.robot_ref in list_presets() else "robot.toml"
    doc = design_json(result)
    files = {"campaign.toml": _plan_toml(result, ref),
             "design.json": json.dumps(doc, indent=2) + "\n",
             "report.md": _report_md(doc)}
    for nm, progs in zip(_circle_names(result), result.programs, strict=True):
        for n, (ang, q) in zip(nm, progs, strict=True):
            files[f"programs/{n}.csv"] = _program_csv(result.robot.n_joints, ang, q)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        for rel, text in files.items():
            (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
            (tmp / rel).write_text(text, encoding="utf-8")
        if ref == "robot.toml":
            result.robot.to_toml(tmp / "robot.toml", force=True)
        if not out.exists():
            os.replace(tmp, out)
        elif not any(out.iterdir()):
            out.rmdir()
            os.replace(tmp, out)
        else:                                     # force: replace our files one by one
            for f in sorted(tmp.rglob("*")):
                if f.is_file():
                    dest = out / f.relative_to(tmp)
                    dest.parent.mkdir(parents=True, exist_ok=True)
                    os.replace(f, dest)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return out


@dataclass
class PlannedCircle:
    """A circle of a plan: its geometry (``CircleTest`` keyword names) and its program
    (bar angles (K,) deg, joints (K, n) rad)."""

    geometry: dict
    angles_deg: np.ndarray
    q: np.ndarray

    @property
    def name(self) -> str:
        return self.geometry["name"]


def _read_planned_program(path: Path, n_joints: int) -> np.ndarray:
    """A planned circle's program CSV (header ``angle_deg,q1..qN``, degrees; the common
    CSV rules of :mod:`dbbcal.csv_core`) as an (N, 1 + n_joints) array; InputError
    naming the file and line for a wrong header, a bad number or fewer than 3 poses."""
    want = ["angle_deg"] + [f"q{j + 1}" for j in range(n_joints)]
    head = read_head(path, "planned program", ",".join(want))
    if list(head.header) != want:
        raise InputError(f"{head.where()}: the header must be {','.join(want)} (the robot "
                         f"has {n_joints} joints); got {','.join(head.header)}.")
    a, _ = read_numeric(head, units={"angle_deg": "deg", **{w: "deg" for w in want[1:]}})
    if a.shape[0] < 3:
        raise InputError(f"{head.source}: a program needs at least 3 poses; got "
                         f"{a.shape[0]}.")
    return a


def read_plan(path: str | os.PathLike):
    """Read a design folder's ``campaign.toml`` (or the folder): ``(robot, robot_ref,
    bar_length_mm, [PlannedCircle])``. Every circle needs its ``program``; the program's
    joint count must match the robot. Raises InputError naming the file, circle, row."""
    p = Path(path)
    if p.is_dir():
        p = p / "campaign.toml"
    src = str(p)
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{src}: no such file; give a design folder (dbbcal design --out) "
                         "or its campaign.toml.") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError, OSError) as exc:
        raise InputError(f"{src}: not a readable TOML file ({exc}).") from None
    _check_keys(doc, _TOP_KEYS, src)
    ref = doc.get("robot")
    if not isinstance(ref, str) or not ref:
        raise InputError(f"{src}: 'robot' must be a preset name or a robot TOML path.")
    robot = load_robot(ref if ref in list_presets() else
                       (Path(ref) if Path(ref).is_absolute() else p.parent / ref))
    bb = doc.get("ballbar", {})
    length = bb.get("length") if isinstance(bb, dict) else None
    if isinstance(length, bool) or not isinstance(length, int | float) or not length > 0:
        raise InputError(f"{src}: [ballbar] length must be a positive number (mm).")
    raw = doc.get("circle", [])
    if not isinstance(raw, list) or not raw:
        raise InputError(f"{src}: a plan needs [[circle]] tables.")
    out = []
    for k, t in enumerate(raw, start=1):
        geo = parse_circle_table(t, k, src, float(length), data_required=False)
        where = f"{src}: circle {geo['name']!r}"
        if not geo["program_file"]:
            raise InputError(f"{where}: no program; a planned circle needs its joint "
                             'program (program = "programs/NAME.csv").')
        a = _read_planned_program(p.parent / geo["program_file"], robot.n_joints)
        out.append(PlannedCircle(geo, a[:, 0], np.radians(a[:, 1:])))
    return robot, ref, float(length), out
