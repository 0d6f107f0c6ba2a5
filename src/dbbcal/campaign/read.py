"""Reading a campaign TOML and its data files, with errors that name the file, the
test and the key (format: :mod:`dbbcal.campaign`, docs/formats.md)."""

from __future__ import annotations

import datetime as dt
import os
import warnings
from pathlib import Path

import numpy as np

from dbbcal.arguments import number_argument, path_argument
from dbbcal.campaign.campaign import (
    DEFAULT_TOOL_RPY_DEG,
    PLANES,
    Campaign,
    CircleTest,
    LineTest,
    checked_arc,
    positive_mm,
)
from dbbcal.campaign.poses import read_pose_tables
from dbbcal.csv_core import read_head
from dbbcal.errors import InputError
from dbbcal.fileio import check_keys, read_toml
from dbbcal.kinematics import load_robot
from dbbcal.kinematics.circle_paths import plane_frame
from dbbcal.metrology.circle_io import OpenArcWarning, read_circle_csv
from dbbcal.metrology.interferometer import read_positioning_csv
from dbbcal.presets import list_presets

__all__ = ["parse_circle_table", "read_campaign"]

_TOP_KEYS = ("robot", "name", "ik_seed_deg", "priors", "ballbar", "circle", "line", "poses",
             "tool_points", "payload_kg")
_BALLBAR_KEYS = ("length",)
_CIRCLE_KEYS = ("name", "centre", "data", "direction", "tool_rpy", "plane", "setup",
                "bar_length", "normal", "zero_direction", "start_deg", "span_deg", "program",
                "payload_kg", "repeat_of", "start_time")
_LINE_KEYS = ("name", "origin", "direction", "data", "tool_rpy")


_check_keys = check_keys


def _need(table: dict, key: str, where: str, example: str):
    if key not in table:
        raise InputError(f"{where}: missing key {key!r}; add e.g. {example}.")
    return table[key]


def _number_list(v, n: int, where: str) -> np.ndarray:
    if not isinstance(v, list) or len(v) != n or not all(
            isinstance(x, int | float) and not isinstance(x, bool) for x in v):
        raise InputError(f"{where}: must be a list of {n} numbers; got {v!r}.")
    a = np.array(v, dtype=float)
    if not np.all(np.isfinite(a)):
        raise InputError(f"{where}: must be finite numbers; got {v!r}.")
    return a


def _need_table(t, where: str, kind: str) -> None:
    if not isinstance(t, dict):
        raise InputError(f"{where}: must be a table ({kind} with name = ..., data = ...); "
                         f"got {t!r}.")


def _need_str(table: dict, key: str, where: str, example: str) -> str:
    v = _need(table, key, where, example)
    if not isinstance(v, str) or not v.strip():
        raise InputError(f"{where}: {key} must be a non-empty string; got {v!r}. Write e.g. "
                         f"{example}.")
    return v


def _data_path(base: Path, data_file: str, where: str, allow_outside: bool,
               seen: dict[Path, str]) -> Path:
    """The data file's path. Refused: a NUL byte; an absolute or ``../`` path, or one
    that leads out of the campaign folder through a link (unless ``allow_outside``); a
    link loop; a file already used by another circle or line."""
    if "\0" in data_file:
        raise InputError(f"{where}: data file {data_file!r} contains a NUL byte (\\0); write "
                         "the file name relative to the campaign file.")
    rel = Path(data_file)
    allow = "or allow it explicitly (--allow-outside-data)"
    if not allow_outside and rel.is_absolute():
        raise InputError(f"{where}: data file {data_file!r} is an absolute path; data paths "
                         f"are relative to the campaign file (its folder {base}): write it so, "
                         f"{allow}.")
    if not allow_outside and ".." in rel.parts:
        raise InputError(f"{where}: data file {data_file!r} is outside the campaign's folder "
                         f"{base} (a ../ path); move it there, {allow}.")
    csv = rel if rel.is_absolute() else base / rel
    try:
        real = csv.resolve()
    except (OSError, RuntimeError):  # RuntimeError: a link loop (Python < 3.13)
        raise InputError(f"{where}: data file {data_file!r} is a symbolic link that loops (it "
                         "leads back to itself); give the file itself.") from None
    if not allow_outside and not real.is_relative_to(base.resolve()):
        raise InputError(f"{where}: data file {data_file!r} is outside the campaign's folder "
                         f"{base} (a link out of it); move it there, {allow}.")
    if real in seen:
        raise InputError(f"{where}: data file {data_file!r} is already the data of "
                         f"{seen[real]}; every test needs its own measurement.")
    seen[real] = where.split(": ", 1)[-1]
    return csv


def _campaign_robot(ref: str, base: Path, src: str):
    """The campaign's robot: the preset ``ref`` or the robot TOML it names (relative to the
    campaign's folder ``base``)."""
    if ref in list_presets():
        return load_robot(ref)
    else:
        rp = Path(ref) if Path(ref).is_absolute() else base / ref
        if not rp.exists():
            raise InputError(
                f"{src}: robot {ref!r} is neither a preset ({', '.join(list_presets())}) nor "
                f"a file (looked for {rp}); give a preset name or a path relative to the "
                "campaign file.")
        return load_robot(rp)


def _read_circles(doc: dict, src: str, base: Path, length, range_mm: float | None, robot,
                  allow_outside_data: bool, seen_data: dict) -> list[CircleTest]:
    """The ``[[circle]]`` tables of ``doc`` with their data files, checked against the
    CSVs' metadata and the robot's joints; ``seen_data`` collects the data files read."""
    # lazy: dbbcal.metrology pulls in scipy.optimize, and `dbbcal --help` imports this

    circles = []
    raw_circles = doc.get("circle", [])
    if not isinstance(raw_circles, list):
        raise InputError(f"{src}: 'circle' must be an array of tables ([[circle]]).")
    for k, t in enumerate(raw_circles, start=1):
        geo = parse_circle_table(t, k, src, float(length), data_required=True)
        where = f"{src}: circle {geo['name']!r}"
        L = geo["bar_length_mm"] if geo["bar_length_mm"] is not None else float(length)
        data_file = geo.pop("data_file")
        csv = _data_path(base, data_file, where, allow_outside_data, seen_data)
        if not csv.exists():
            raise InputError(f"{where}: data file {str(csv)!r} does not exist; a circle needs "
                             "its measured data (path relative to the campaign file).")
        try:
            with warnings.catch_warnings():
                if geo["span_deg"] is not None and geo["span_deg"] < 360.0:
                    # a planned partial arc: that it does not close is no news
                    warnings.simplefilter("ignore", OpenArcWarning)
                data = read_circle_csv(csv, range_mm=range_mm)
        except InputError as exc:
            raise InputError(f"{where}: {exc}") from None
        meta = data.meta
        centre = geo["centre_mm"]
        if meta is not None:
            if meta.nominal_length_mm is not None and abs(meta.nominal_length_mm - L) > 1e-9:
                raise InputError(
                    f"{where}: {csv} says nominal_length_mm {meta.nominal_length_mm!r} but "
                    + (f"[ballbar] length is {L!r}" if geo["bar_length_mm"] is None else
                       f"the circle's bar_length is {L!r}")
                    + "; the readings are deviations from "
                    "one nominal length: make the two agree.")
            written = _meta_fields(csv)
            if "centre_mm" in written and np.abs(meta.centre_mm - centre).max() > 1e-9:
                raise InputError(
                    f"{where}: {csv} says centre_mm {meta.centre_mm.tolist()} but the campaign "
                    f"says centre {centre.tolist()}; make the two agree.")
            for key, value in (("direction", geo["direction"]), ("plane", geo["plane"])):
                if key == "plane" and geo["frame"] is not None:
                    continue  # a normal-vector plane: the CSV's coordinate plane is not used
                if key in written and getattr(meta, key) != value:
                    raise InputError(
                        f"{where}: {csv} says '# {key}: {getattr(meta, key)}' but the campaign "
                        f"says {key} = {value!r}; make the two agree (is it the right file?).")
        if data.joints_deg is not None and data.joints_deg.shape[1] != robot.n_joints:
            raise InputError(
                f"{where}: {csv} has {data.joints_deg.shape[1]} joint columns (q1..q"
                f"{data.joints_deg.shape[1]}) but the robot has {robot.n_joints} joints; give "
                f"q1..q{robot.n_joints} or no joint columns.")
        if geo["payload_kg"] is None and "payload_kg" in doc:
            geo["payload_kg"] = _payload(doc["payload_kg"], f"{src}: payload_kg")
        circles.append(CircleTest(data=data, data_file=str(data_file), **geo))
    names = {c.name for c in circles}
    for c in circles:
        if c.repeat_of and c.repeat_of not in names:
            raise InputError(f"{src}: circle {c.name!r}: repeat_of {c.repeat_of!r} names no "
                             f"circle of the campaign; circles: {', '.join(sorted(names))}.")
    return circles


def _read_lines(doc: dict, src: str, base: Path, allow_outside_data: bool,
                seen_data: dict) -> list[LineTest]:
    """The ``[[line]]`` tables of ``doc`` (interferometer lines) with their data files."""
    # lazy: dbbcal.metrology pulls in scipy.optimize, and `dbbcal --help` imports this

    lines = []
    raw_lines = doc.get("line", [])
    if not isinstance(raw_lines, list):
        raise InputError(f"{src}: 'line' must be an array of tables ([[line]]).")
    for k, t in enumerate(raw_lines, start=1):
        where = f"{src}: [[line]] #{k}"
        _need_table(t, where, "[[line]]")
        _check_keys(t, _LINE_KEYS, where)
        line_name = _need_str(t, "name", where, 'name = "X"')
        where = f"{src}: line {line_name!r}"
        origin = _number_list(_need(t, "origin", where, "origin = [0.0, 600.0, 120.0]"), 3,
                              f"{where}: origin")
        direction = _number_list(_need(t, "direction", where, "direction = [1.0, 0.0, 0.0]"),
                                 3, f"{where}: direction")
        if not np.linalg.norm(direction) > 0:
            raise InputError(f"{where}: direction must be a non-zero vector.")
        rpy = _number_list(t.get("tool_rpy", list(DEFAULT_TOOL_RPY_DEG)), 3,
                           f"{where}: tool_rpy")
        data_file = _need_str(t, "data", where, f'data = "{line_name}.csv"')
        csv = _data_path(base, data_file, where, allow_outside_data, seen_data)
        if not csv.exists():
            raise InputError(f"{where}: data file {str(csv)!r} does not exist (path relative "
                             "to the campaign file).")
        try:
            data = read_positioning_csv(csv)
        except InputError as exc:
            raise InputError(f"{where}: {exc}") from None
        lines.append(LineTest(name=str(line_name), origin_mm=origin, direction=direction, data=data,
                              tool_rpy_deg=rpy, data_file=str(data_file)))
    return lines


def _priors_path(doc: dict, src: str, base: Path, allow_outside_data: bool,
                 seen_data: dict) -> Path | None:
    """The campaign's own priors file (its ``priors`` key), checked to exist; None without."""
    if "priors" not in doc:
        return None
    priors_file = _need_str(doc, "priors", src, 'priors = "priors.toml"')
    where = f"{src}: priors"
    priors = _data_path(base, priors_file, where, allow_outside_data, seen_data)
    if not priors.is_file():
        raise InputError(f"{where}: file {str(priors)!r} does not exist; give the path of "
                         "a priors TOML relative to the campaign file (docs/formats.md "
                         "\"Priors\").")
    return priors


def read_campaign(path: str | os.PathLike, *, resolve: bool = True,
                  range_mm: float | None = None,
                  allow_outside_data: bool = False) -> Campaign:
    """Read a campaign TOML and its data files (format in the module docstring).

    Parameters
    ----------
    path:
        The campaign TOML.
    resolve:
        Compute the nominal-IK joints of circles without joint columns (and of lines).
    range_mm:
        DBB measuring range passed to the circle reader (None: no range check here).
    allow_outside_data:
        Accept data files outside the campaign's folder (absolute paths, ``..``); refused
        by default so that a campaign cannot make dbbcal read (and quote) arbitrary files.

    Raises
    ------
    InputError
        Unknown keys (with the closest valid one), missing keys or files, a circle with no
        data, joint columns that do not match the robot, a CSV whose metadata contradicts
        the campaign (centre, bar length), a centre out of reach (naming the circle).
    """
    p = path_argument(path, "read_campaign: path")
    if range_mm is not None:
        number_argument(range_mm, "read_campaign: range_mm", lo=0, lo_open=True, unit="mm")
    src = str(p)
    doc = read_toml(p, "campaign file")
    _check_keys(doc, _TOP_KEYS, src)
    base = p.parent

    ref = _need(doc, "robot", src, 'robot = "epson-c4-a901"')
    if not isinstance(ref, str) or not ref or "\0" in ref:
        raise InputError(f"{src}: 'robot' must be a preset name or a robot TOML path; got "
                         f"{ref!r}.")
    campaign_name = doc.get("name", "")     # not ``name``: the loops below name tests
    if not isinstance(campaign_name, str):
        raise InputError(f"{src}: name must be a string (in quotes: name = "
                         f"\"{campaign_name}\"); got {type(campaign_name).__name__} "
                         f"{campaign_name!r}.")
    robot = _campaign_robot(ref, base, src)

    length = None
    if "ballbar" in doc or doc.get("circle") or not doc.get("poses"):
        # a campaign of pose sets (and lines) alone needs no bar
        bb = _need(doc, "ballbar", src, "[ballbar] length = 150.0")
        if not isinstance(bb, dict):
            raise InputError(f"{src}: 'ballbar' must be a table: [ballbar] length = 150.0")
        _check_keys(bb, _BALLBAR_KEYS, f"{src}: [ballbar]")
        length = positive_mm(_need(bb, "length", f"{src}: [ballbar]", "length = 150.0"),
                             f"{src}: [ballbar] length")
    seed = doc.get("ik_seed_deg")
    if seed is not None:
        seed = _number_list(seed, robot.n_joints, f"{src}: ik_seed_deg")

    seen_data: dict[Path, str] = {}
    circles = _read_circles(doc, src, base, length, range_mm, robot, allow_outside_data,
                            seen_data)

    lines = _read_lines(doc, src, base, allow_outside_data, seen_data)

    priors = _priors_path(doc, src, base, allow_outside_data, seen_data)
    tool_points, pose_sets = read_pose_tables(
        doc, src, base, robot.n_joints,
        lambda f, where: _data_path(base, f, where, allow_outside_data, seen_data))
    if tool_points and not pose_sets:
        raise InputError(f"{src}: [tool_points] without [[poses]]: no pose set measures "
                         "these points; add the [[poses]] tables or remove [tool_points].")
    camp = Campaign(robot=robot, bar_length_mm=None if length is None else float(length),
                    circles=circles, lines=lines, robot_ref=ref, source=src,
                    name=campaign_name, ik_seed_deg=seed, poses=pose_sets,
                    tool_points=tool_points,
                    priors_file=None if priors is None else str(priors))
    return camp.resolved() if resolve else camp


def parse_circle_table(t, k: int, src: str, default_length_mm: float,
                       data_required: bool = True) -> dict:
    """Checked geometry of one ``[[circle]]`` table (number ``k``, 1-based) of ``src``.

    Returns the keyword arguments of :class:`CircleTest` other than ``data``
    (``name, centre_mm, direction, tool_rpy_deg, plane, frame, setup, bar_length_mm,
    start_deg, span_deg, program_file``) plus ``data_file`` ("" when absent and not
    ``data_required``). Raises InputError naming the file, the circle and the key.
    """
    where = f"{src}: [[circle]] #{k}"
    if not isinstance(t, dict):
        raise InputError(f"{where}: must be a table ([[circle]] with keys).")
    _check_keys(t, _CIRCLE_KEYS, where)
    name = _need(t, "name", where, 'name = "P01"')
    if not isinstance(name, str) or not name:
        raise InputError(f"{where}: name must be a non-empty string; got {name!r}.")
    where = f"{src}: circle {name!r}"
    centre = _number_list(_need(t, "centre", where, "centre = [35.0, 571.0, 120.0]"), 3,
                          f"{where}: centre")
    if data_required:
        data_file = _need(t, "data", where, f'data = "{name}.csv"')
    else:
        data_file = t.get("data", "")
    if not isinstance(data_file, str):
        raise InputError(f"{where}: data must be a file name (string); got {data_file!r}.")
    if data_required and not data_file.strip():
        raise InputError(f"{where}: data must be a file name (string); got {data_file!r}.")
    direction = t.get("direction", "ccw")
    if not isinstance(direction, str) or direction not in ("ccw", "cw"):
        raise InputError(f"{where}: direction {direction!r} must be 'ccw' or 'cw'.")
    plane = t.get("plane", "xy")
    if not isinstance(plane, str) or plane not in PLANES:
        raise InputError(f"{where}: plane {plane!r} must be one of {sorted(PLANES)} (or "
                         "give normal = [nx, ny, nz] for any other plane).")
    frame = None
    if "normal" in t:
        if "plane" in t:
            raise InputError(f"{where}: give either plane or normal, not both.")
        normal = _number_list(t["normal"], 3, f"{where}: normal")
        zero = t.get("zero_direction")
        if zero is not None:
            zero = _number_list(zero, 3, f"{where}: zero_direction")
        try:
            frame = plane_frame(normal=normal, zero_direction=zero)
        except ValueError as exc:
            raise InputError(f"{where}: {exc}.") from None
    elif "zero_direction" in t:
        raise InputError(f"{where}: zero_direction needs normal (a coordinate plane has its "
                         "own zero direction).")
    rpy = _number_list(t.get("tool_rpy", list(DEFAULT_TOOL_RPY_DEG)), 3, f"{where}: tool_rpy")
    setup = t.get("setup", "")
    if not isinstance(setup, str) or ("setup" in t and not setup):
        raise InputError(f"{where}: setup {setup!r} must be a non-empty name (a string: "
                         "the pivot placement).")
    bar = t.get("bar_length")
    if bar is not None:
        bar = positive_mm(bar, f"{where}: bar_length")
    start, span = checked_arc(t.get("start_deg"), t.get("span_deg"), where)
    program = t.get("program", "")
    if not isinstance(program, str):
        raise InputError(f"{where}: program must be a file name (string); got {program!r}.")
    payload = t.get("payload_kg")
    if payload is not None:
        payload = _payload(payload, f"{where}: payload_kg")
    repeat_of = t.get("repeat_of", "")
    if not isinstance(repeat_of, str) or ("repeat_of" in t and not repeat_of):
        raise InputError(f"{where}: repeat_of {repeat_of!r} must name the circle this one "
                         'repeats (e.g. repeat_of = "P01").')
    if repeat_of == name:
        raise InputError(f"{where}: repeat_of names the circle itself; name the earlier "
                         "circle it repeats.")
    start_time = t.get("start_time")
    if start_time is not None:
        start_time = start_time_s(start_time, f"{where}: start_time")
    return {"name": name, "centre_mm": centre, "direction": direction, "tool_rpy_deg": rpy,
            "plane": plane, "frame": frame, "setup": setup, "bar_length_mm": bar,
            "start_deg": start, "span_deg": span, "program_file": program,
            "data_file": data_file, "payload_kg": payload, "repeat_of": repeat_of,
            "start_time_s": start_time}


def _payload(v, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not (
            np.isfinite(v) and v >= 0):
        raise InputError(f"{where} must be a non-negative number (kg); got {v!r}.")
    return float(v)


def start_time_s(v, where: str) -> float:
    """A circle's ``start_time`` in seconds: a number (s, from any origin the campaign
    keeps) or a TOML date-time (seconds since 1970-01-01 UTC; a local date-time is read
    as UTC: only differences are used)."""
    if isinstance(v, dt.datetime):
        if v.tzinfo is None:
            v = v.replace(tzinfo=dt.UTC)
        return float(v.timestamp())
    if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v):
        raise InputError(f"{where} must be a number of seconds or a date-time "
                         f"(e.g. 2026-12-23T09:30:00); got {v!r}.")
    return float(v)


def _meta_fields(csv: Path) -> set[str]:
    """Metadata keys actually written in a circle CSV's ``#`` lines."""
    return {key for _, key, _ in read_head(csv, "circle CSV", "angle_deg,deviation_mm")
            .metadata()}
