"""Calibration campaigns: the campaign TOML (docs/formats.md) and its data files.

File format
-----------
::

    robot = "epson-c4-a901"         # preset name, or a robot TOML path relative to this file
    name = "cell 3, May"            # optional free text
    ik_seed_deg = [0, -30, 60, 0, 60, 0]   # optional seed of the nominal IK (degrees)
    [ballbar]
    length = 150.0                  # calibrated nominal bar length, mm
    [[circle]]
    name = "P01"
    centre = [35.0, 571.0, 120.0]   # nominal centre-ball position, base frame, mm
    data = "P01.csv"                # circle CSV, relative to this file
    direction = "ccw"               # optional, "ccw" (default) or "cw"
    tool_rpy = [180.0, 0.0, 0.0]    # optional, tool orientation on the circle, deg (default)
    plane = "xy"                    # optional, "xy" (default), "yz" or "zx"
    setup = "S1"                    # optional: circles of one set-up share the centre ball
    bar_length = 300.0              # optional: this circle's bar (extension bars), mm
    normal = [1.0, 1.0, 0.0]        # optional instead of plane: any plane by its normal
    zero_direction = [0.0, 0.0, 1.0]  # optional with normal: where the bar angle is 0
    start_deg = -20.0               # optional: planned arc start (bar angle), deg
    span_deg = 220.0                # optional: planned arc length (0, 360], deg
    program = "S1-C1.csv"           # optional: the joint program the circle was run with
    [[line]]                        # optional: laser-interferometer lines
    name = "X"
    origin = [0.0, 600.0, 120.0]    # position of target 0 on the line, base frame, mm
    direction = [1.0, 0.0, 0.0]     # axis direction (normalised on reading)
    data = "X.csv"                  # interferometer CSV (target_mm, measured_mm, direction, run)
    tool_rpy = [180.0, 0.0, 0.0]    # optional, deg

Bar angle convention: at bar angle ``a`` the commanded tool-ball centre is
``centre + L (cos a u + sin a v)`` in the circle plane with axes ``u, v`` (``xy``: measured
from +x towards +y; a ``normal`` plane: ``u`` is ``zero_direction`` projected on the plane,
default the base x axis, and ``v = normal x u``); the paper starts at -y, ``a = -90 deg``.
``L`` is the circle's ``bar_length`` (default ``[ballbar] length``). A ``setup`` is one
placement of the centre pivot: its circles must give the same ``centre`` and share one
unknown centre in the observation model (default: every circle its own set-up, named
after it). ``start_deg``/``span_deg`` describe the arc that was planned (the data's
angles are what was measured). Full reference: docs/formats.md.

The joints of each sample are the CSV's ``q1..qN`` (degrees) when present, otherwise the
nominal inverse kinematics of the commanded point with the circle's tool orientation
(``joints_source`` says which). A line's
commanded points are ``origin + target_mm * direction`` and its joints always come from
the nominal inverse kinematics.

The observation kind of a circle follows from its CSV columns: ``deviation_mm`` -> ``dbb``,
``x_mm, y_mm`` -> ``xy``, plus ``z_mm`` -> ``xyz`` (a file with both deviations and positions
is read as ``dbb``, what a real bar gives).
"""

from __future__ import annotations

import difflib
import math
import os
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from dbbcal.errors import InputError, UnreachableError

__all__ = [
    "Campaign",
    "CircleTest",
    "LineTest",
    "check_setups",
    "circle_geometry_lines",
    "circle_joints",
    "line_joints",
    "parse_circle_table",
    "read_campaign",
    "write_campaign",
]

DEFAULT_TOOL_RPY_DEG = (180.0, 0.0, 0.0)
_TOP_KEYS = ("robot", "name", "ik_seed_deg", "ballbar", "circle", "line")
_BALLBAR_KEYS = ("length",)
_CIRCLE_KEYS = ("name", "centre", "data", "direction", "tool_rpy", "plane", "setup",
                "bar_length", "normal", "zero_direction", "start_deg", "span_deg", "program")
_LINE_KEYS = ("name", "origin", "direction", "data", "tool_rpy")
_PLANES = {"xy": (0, 1, 2), "yz": (1, 2, 0), "zx": (2, 0, 1)}


@dataclass
class CircleTest:
    """One circle test of a campaign.

    Attributes
    ----------
    name:
        Circle name (unique in the campaign).
    centre_mm:
        (3,) nominal centre-ball position, base frame, mm.
    data:
        The :class:`~dbbcal.metrology.circle_io.CircleData` of the test (angles in degrees,
        deviations or positions in mm, optional joints in degrees).
    direction:
        ``"ccw"`` or ``"cw"``.
    tool_rpy_deg:
        (3,) tool orientation held on the circle, ``[roll, pitch, yaw]`` deg.
    plane:
        Circle plane ``"xy"``, ``"yz"`` or ``"zx"``; for a plane given by ``frame`` that is
        not a coordinate plane, the coordinate plane nearest to it (for displays only).
    data_file:
        CSV path as written in the campaign (relative to the campaign file); default
        ``NAME.csv`` when written.
    joints_rad:
        (N, n) joint commands of the samples, rad, or None until resolved.
    joints_source:
        ``"csv"`` (logged joints) or ``"ik"`` (nominal inverse kinematics), "" if unresolved.
    setup:
        Set-up (pivot placement) name; circles of one set-up share their centre ball.
        Default: the circle's own name.
    bar_length_mm:
        This circle's bar length, mm (None: the campaign's ``[ballbar] length``).
    frame:
        (3, 3) plane axes, rows ``u`` (bar angle 0), ``v`` (90 deg), normal; default the
        axes of ``plane`` (:func:`dbbcal.kinematics.paths.plane_frame`).
    start_deg, span_deg:
        The planned arc (bar angle where it starts, deg; its length (0, 360] deg), or None.
    program_file:
        The joint program CSV the circle was run with (as written in the campaign), or "".
    """

    name: str
    centre_mm: np.ndarray
    data: object
    direction: str = "ccw"
    tool_rpy_deg: np.ndarray = field(default_factory=lambda: np.array(DEFAULT_TOOL_RPY_DEG))
    plane: str = "xy"
    data_file: str = ""
    joints_rad: np.ndarray | None = None
    joints_source: str = ""
    setup: str = ""
    bar_length_mm: float | None = None
    frame: np.ndarray | None = None
    start_deg: float | None = None
    span_deg: float | None = None
    program_file: str = ""

    def __post_init__(self) -> None:
        from dbbcal.kinematics.paths import nearest_plane, plane_frame, plane_name

        self.centre_mm = _vec3(self.centre_mm, f"circle {self.name!r}: centre")
        self.tool_rpy_deg = _vec3(self.tool_rpy_deg, f"circle {self.name!r}: tool_rpy")
        if self.direction not in ("ccw", "cw"):
            raise InputError(f"circle {self.name!r}: direction {self.direction!r} must be "
                             "'ccw' or 'cw'.")
        if self.frame is None:
            if self.plane not in _PLANES:
                raise InputError(f"circle {self.name!r}: plane {self.plane!r} must be one of "
                                 f"{sorted(_PLANES)}.")
            self.frame = plane_frame(self.plane)
        else:
            try:
                self.frame = plane_frame(np.asarray(self.frame, dtype=float))
            except ValueError as exc:
                raise InputError(f"circle {self.name!r}: {exc}.") from None
            self.plane = plane_name(self.frame) or nearest_plane(self.frame)
        self.setup = str(self.setup or self.name)
        if self.bar_length_mm is not None:
            self.bar_length_mm = _positive(self.bar_length_mm,
                                           f"circle {self.name!r}: bar_length")
        self.start_deg, self.span_deg = _arc(self.start_deg, self.span_deg,
                                             f"circle {self.name!r}")
        if self.joints_rad is None and self.data.joints_deg is not None:
            self.joints_rad = np.radians(self.data.joints_deg)
            self.joints_source = "csv"
        if self.joints_rad is not None:
            self.joints_rad = np.asarray(self.joints_rad, dtype=float)
            if self.joints_rad.ndim != 2 or self.joints_rad.shape[0] != self.n_samples:
                raise InputError(
                    f"circle {self.name!r}: {self.joints_rad.shape[0]} joint rows for "
                    f"{self.n_samples} samples; every sample needs its joints.")

    @property
    def kind(self) -> str:
        """Observation kind of the data: ``"dbb"``, ``"xy"`` or ``"xyz"``."""
        if self.data.deviation_mm is not None:
            return "dbb"
        return "xy" if self.data.xyz_mm.shape[1] == 2 else "xyz"

    @property
    def n_samples(self) -> int:
        return int(self.data.angle_deg.size)

    @property
    def custom_plane(self) -> bool:
        """True when the plane is not one of the coordinate planes."""
        from dbbcal.kinematics.paths import plane_name

        return plane_name(self.frame) is None

    def length(self, campaign_length_mm: float) -> float:
        """This circle's bar length, mm: its own, else the campaign's."""
        return float(campaign_length_mm if self.bar_length_mm is None else self.bar_length_mm)

    def commanded_points(self, bar_length_mm: float | None = None) -> np.ndarray:
        """(N, 3) commanded tool-ball centres ``centre + L (cos a u + sin a v)``, mm.

        ``L`` is the circle's own bar length when it has one, else ``bar_length_mm``.
        """
        if self.bar_length_mm is None and bar_length_mm is None:
            raise ValueError(f"circle {self.name!r}: no bar length (give the campaign's)")
        L = self.bar_length_mm if self.bar_length_mm is not None else bar_length_mm
        return _circle_points(self.centre_mm, L, np.radians(self.data.angle_deg), self.frame)


@dataclass
class LineTest:
    """One laser-interferometer line: commanded points ``origin + target * direction``.

    ``data`` is a :class:`~dbbcal.metrology.interferometer.PositioningData`
    (``target_mm``, ``measured_mm`` along the axis); ``direction`` is a unit (3,) vector;
    ``joints_rad`` (M, n) the nominal-IK joint commands (rad), None until resolved.
    """

    name: str
    origin_mm: np.ndarray
    direction: np.ndarray
    data: object
    tool_rpy_deg: np.ndarray = field(default_factory=lambda: np.array(DEFAULT_TOOL_RPY_DEG))
    data_file: str = ""
    joints_rad: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.origin_mm = _vec3(self.origin_mm, f"line {self.name!r}: origin")
        d = _vec3(self.direction, f"line {self.name!r}: direction")
        nrm = float(np.linalg.norm(d))
        if not nrm > 0:
            raise InputError(f"line {self.name!r}: direction must be a non-zero vector.")
        self.direction = d / nrm
        self.tool_rpy_deg = _vec3(self.tool_rpy_deg, f"line {self.name!r}: tool_rpy")

    @property
    def kind(self) -> str:
        return "axis"

    @property
    def n_samples(self) -> int:
        return int(self.data.target_mm.size)

    def commanded_points(self) -> np.ndarray:
        """(M, 3) commanded tool-ball centres, mm."""
        return self.origin_mm + self.data.target_mm[:, None] * self.direction


@dataclass
class Campaign:
    """A calibration campaign: nominal robot, bar length, circle tests, optional lines.

    ``robot_ref`` is the robot as the campaign file names it (preset name or path; "" for
    an in-memory model), ``source`` the campaign file (for messages), ``ik_seed_deg``
    the optional IK seed.
    """

    robot: object
    bar_length_mm: float
    circles: list[CircleTest]
    lines: list[LineTest] = field(default_factory=list)
    robot_ref: str = ""
    source: str = "<memory>"
    name: str = ""
    ik_seed_deg: np.ndarray | None = None

    def __post_init__(self) -> None:
        L = float(self.bar_length_mm)
        if not (math.isfinite(L) and L > 0):
            raise InputError(f"{self.source}: [ballbar] length must be a positive number of "
                             f"mm; got {self.bar_length_mm!r}.")
        self.bar_length_mm = L
        self.circles = list(self.circles)
        self.lines = list(self.lines)
        names = [c.name for c in self.circles] + [ln.name for ln in self.lines]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise InputError(f"{self.source}: set-up names must be unique; repeated: {dup}.")
        if not self.circles and not self.lines:
            raise InputError(f"{self.source}: no [[circle]] (or [[line]]) tables; a campaign "
                             "needs at least one test.")
        check_setups(self.circles, self.source)

    def setups(self) -> dict[str, list[CircleTest]]:
        """``{set-up name: its circles}`` in the order the set-ups first appear."""
        out: dict[str, list[CircleTest]] = {}
        for c in self.circles:
            out.setdefault(c.setup, []).append(c)
        return out

    @property
    def n_readings(self) -> int:
        """Number of scalar readings (a position sample counts 2 or 3)."""
        n = 0
        for c in self.circles:
            n += c.n_samples * {"dbb": 1, "xy": 2, "xyz": 3}[c.kind]
        return n + sum(ln.n_samples for ln in self.lines)

    def resolved(self) -> Campaign:
        """A copy whose every circle and line has joints (nominal IK where missing).

        Raises :class:`InputError` naming the circle/line whose points are out of reach.
        """
        seed = None if self.ik_seed_deg is None else np.radians(self.ik_seed_deg)
        circles = []
        for c in self.circles:
            if c.joints_rad is None:
                q = circle_joints(self.robot, c.centre_mm, c.length(self.bar_length_mm),
                                  np.radians(c.data.angle_deg), np.radians(c.tool_rpy_deg),
                                  plane=c.frame, seed_rad=seed, name=c.name,
                                  source=self.source)
                c = replace(c, joints_rad=q, joints_source="ik")
            elif c.joints_rad.shape[1] != self.robot.n_joints:
                raise InputError(
                    f"{self.source}: circle {c.name!r} ({c.data.source}): {c.joints_rad.shape[1]} "
                    f"joint columns for a {self.robot.n_joints}-joint robot; give q1..q"
                    f"{self.robot.n_joints} or no joint columns at all.")
            circles.append(c)
        lines = []
        for ln in self.lines:
            if ln.joints_rad is None:
                q = line_joints(self.robot, ln, seed_rad=seed, source=self.source)
                ln = replace(ln, joints_rad=q)
            lines.append(ln)
        return replace(self, circles=circles, lines=lines)


# ----------------------------------------------------------------------------- helpers


def check_setups(circles, source: str = "<memory>") -> None:
    """Circles of one set-up must share the centre; a set-up name must not be the name of
    a circle of another set-up. Raises InputError naming the circles."""
    first: dict[str, object] = {}
    names = {c.name: c.setup for c in circles}
    for c in circles:
        f = first.setdefault(c.setup, c)
        if np.abs(f.centre_mm - c.centre_mm).max() > 1e-9:
            raise InputError(
                f"{source}: circles {f.name!r} and {c.name!r} share set-up {c.setup!r} (one "
                f"centre-ball placement) but give different nominal centres "
                f"{f.centre_mm.tolist()} and "
                f"{c.centre_mm.tolist()}; give them the same centre or different set-ups.")
        if c.setup in names and names[c.setup] != c.setup:
            raise InputError(
                f"{source}: set-up name {c.setup!r} of circle {c.name!r} is the name of a "
                f"circle in set-up {names[c.setup]!r}; choose another set-up name.")


def _positive(v, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float | np.floating | np.integer):
        raise InputError(f"{what} must be a positive number of mm; got {v!r}.")
    x = float(v)
    if not (math.isfinite(x) and x > 0):
        raise InputError(f"{what} must be a positive number of mm; got {v!r}.")
    return x


def _arc(start, span, what: str) -> tuple[float | None, float | None]:
    """Checked (start_deg, span_deg); both None or both numbers, 0 < span <= 360."""
    out = []
    for key, v in (("start_deg", start), ("span_deg", span)):
        if v is None:
            out.append(None)
            continue
        if isinstance(v, bool) or not isinstance(v, int | float | np.floating | np.integer) \
                or not math.isfinite(float(v)):
            raise InputError(f"{what}: {key} must be a finite number of degrees; got {v!r}.")
        out.append(float(v))
    if (out[0] is None) != (out[1] is None):
        raise InputError(f"{what}: give start_deg and span_deg together (the planned arc), "
                         "or neither.")
    if out[1] is not None and not 0.0 < out[1] <= 360.0:
        raise InputError(f"{what}: span_deg {out[1]:g} must lie in (0, 360] degrees.")
    return out[0], out[1]


def _vec3(v, what: str) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be 3 numbers; got {v!r}.") from None
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise InputError(f"{what} must be 3 finite numbers; got {v!r}.")
    return a


def _circle_points(centre, radius, angle_rad, plane):
    from dbbcal.kinematics.paths import circle_points

    return circle_points(centre, radius, angle_rad, plane=plane)


def _default_seeds(model) -> list[np.ndarray]:
    """Deterministic IK seeds: zeros, then elbow-up/down wrist-bent patterns."""
    n = model.n_joints
    seeds = [np.zeros(n)]
    for pat in ([0, -30, 60, 0, 60, 0], [0, 30, -60, 0, -60, 0], [0, -45, 90, 0, 45, 0],
                [0, -90, 90, 0, -90, 0], [0, 45, 45, 0, 90, 0]):
        s = np.zeros(n)
        k = min(n, len(pat))
        s[:k] = np.radians(pat[:k])
        seeds.append(s)
    return seeds


def _ik_points(model, poses: np.ndarray, seed_rad, what: str, source: str) -> np.ndarray:
    """Nominal IK of (N, 4, 4) poses along a continuous path: (N, n) rad.

    The first pose is solved from the seed (or a list of deterministic seeds), the rest
    in one batch seeded by that solution; if the batch jumps between branches (a joint
    step above 30 deg between neighbours) the path is re-solved point by point.
    """
    from dbbcal.kinematics.ik import solve_ik_detailed

    seeds = [np.asarray(seed_rad, float)] if seed_rad is not None else _default_seeds(model)
    first = None
    for s in seeds:
        r = solve_ik_detailed(model, poses[:1], s[None, :])
        if r.converged[0]:
            first = r.q[0]
            break
    if first is None:
        raise InputError(
            f"{source}: {what}: the first commanded point {np.round(poses[0, :3, 3], 3).tolist()} "
            f"mm cannot be reached with the tool orientation given ({r.reasons[0]}); move the "
            "centre into the robot's reach, change tool_rpy or give ik_seed_deg.")
    r = solve_ik_detailed(model, poses, np.broadcast_to(first, (len(poses), model.n_joints)))
    q = r.q
    jump = np.abs(np.diff(q, axis=0)).max() if len(q) > 1 else 0.0
    if not r.converged.all() or jump > np.radians(30.0):
        try:
            q = model.ik(poses, first, path=True)
        except UnreachableError as exc:
            shown = ", ".join(
                f"sample {i} at {np.round(poses[i, :3, 3], 3).tolist()} mm ({why})"
                for i, why in zip(exc.indices[:5], exc.reasons[:5], strict=False))
            raise InputError(
                f"{source}: {what}: {len(exc.indices)} commanded point(s) out of reach: "
                f"{shown}. Move the centre into the robot's reach or shorten the bar.") from None
    return q


def circle_joints(model, centre_mm, bar_length_mm: float, angle_rad, tool_rpy_rad,
                  plane="xy", seed_rad=None, name: str = "circle",
                  source: str = "<memory>") -> np.ndarray:
    """Nominal joint commands (N, n) rad for the commanded points of a circle.

    Points ``centre + L (cos a u + sin a v)`` in ``plane`` (a name or a (3, 3) frame) at
    bar angles ``angle_rad`` (N,), tool orientation ``tool_rpy_rad`` (3,). Raises
    InputError naming the circle if a point is out of reach.
    """
    from dbbcal.kinematics.paths import tool_poses

    pts = _circle_points(centre_mm, bar_length_mm, np.asarray(angle_rad, float), plane)
    poses = tool_poses(pts, np.asarray(tool_rpy_rad, float))
    return _ik_points(model, poses, seed_rad, f"circle {name!r}", source)


def line_joints(model, line: LineTest, seed_rad=None, source: str = "<memory>") -> np.ndarray:
    """Nominal joint commands (M, n) rad for the commanded points of an interferometer line."""
    from dbbcal.kinematics.paths import tool_poses

    poses = tool_poses(line.commanded_points(), np.radians(line.tool_rpy_deg))
    return _ik_points(model, poses, seed_rad, f"line {line.name!r}", source)


def _check_keys(table: dict, allowed: tuple[str, ...], where: str) -> None:
    for key in table:
        if key not in allowed:
            close = difflib.get_close_matches(key, allowed, n=1, cutoff=0.5)
            hint = f" Did you mean {close[0]!r}?" if close else ""
            raise InputError(f"{where}: unknown key {key!r}.{hint} Valid keys: "
                             f"{', '.join(allowed)}.")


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
    """The data file's path; refused when outside the campaign folder (unless
    ``allow_outside``) or already used by another circle or line."""
    csv = Path(data_file) if Path(data_file).is_absolute() else base / data_file
    real = csv.resolve()
    if not allow_outside and not real.is_relative_to(base.resolve()):
        raise InputError(f"{where}: data file {data_file!r} is outside the campaign's folder "
                         f"{base}; move it there, or allow it explicitly "
                         "(--allow-outside-data).")
    if real in seen:
        raise InputError(f"{where}: data file {data_file!r} is already the data of "
                         f"{seen[real]}; every test needs its own measurement.")
    seen[real] = where.split(": ", 1)[-1]
    return csv


# ----------------------------------------------------------------------------- reading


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
    from dbbcal.fileio import read_toml
    from dbbcal.kinematics import load_robot
    from dbbcal.metrology.circle_io import OpenArcWarning, read_circle_csv
    from dbbcal.metrology.interferometer import read_positioning_csv
    from dbbcal.presets import list_presets

    p = Path(path)
    src = str(p)
    doc = read_toml(p, "campaign file")
    _check_keys(doc, _TOP_KEYS, src)
    base = p.parent

    ref = _need(doc, "robot", src, 'robot = "epson-c4-a901"')
    if not isinstance(ref, str) or not ref:
        raise InputError(f"{src}: 'robot' must be a preset name or a robot TOML path.")
    if ref in list_presets():
        robot = load_robot(ref)
    else:
        rp = Path(ref) if Path(ref).is_absolute() else base / ref
        if not rp.exists():
            raise InputError(
                f"{src}: robot {ref!r} is neither a preset ({', '.join(list_presets())}) nor "
                f"a file (looked for {rp}); give a preset name or a path relative to the "
                "campaign file.")
        robot = load_robot(rp)

    bb = _need(doc, "ballbar", src, "[ballbar] length = 150.0")
    if not isinstance(bb, dict):
        raise InputError(f"{src}: 'ballbar' must be a table: [ballbar] length = 150.0")
    _check_keys(bb, _BALLBAR_KEYS, f"{src}: [ballbar]")
    length = _need(bb, "length", f"{src}: [ballbar]", "length = 150.0")
    if not isinstance(length, int | float) or isinstance(length, bool) or not length > 0:
        raise InputError(f"{src}: [ballbar] length must be a positive number (mm); "
                         f"got {length!r}.")
    seed = doc.get("ik_seed_deg")
    if seed is not None:
        seed = _number_list(seed, robot.n_joints, f"{src}: ik_seed_deg")

    circles = []
    raw_circles = doc.get("circle", [])
    if not isinstance(raw_circles, list):
        raise InputError(f"{src}: 'circle' must be an array of tables ([[circle]]).")
    seen_data: dict[Path, str] = {}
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
        circles.append(CircleTest(data=data, data_file=str(data_file), **geo))

    lines = []
    raw_lines = doc.get("line", [])
    if not isinstance(raw_lines, list):
        raise InputError(f"{src}: 'line' must be an array of tables ([[line]]).")
    for k, t in enumerate(raw_lines, start=1):
        where = f"{src}: [[line]] #{k}"
        _need_table(t, where, "[[line]]")
        _check_keys(t, _LINE_KEYS, where)
        name = _need_str(t, "name", where, 'name = "X"')
        where = f"{src}: line {name!r}"
        origin = _number_list(_need(t, "origin", where, "origin = [0.0, 600.0, 120.0]"), 3,
                              f"{where}: origin")
        direction = _number_list(_need(t, "direction", where, "direction = [1.0, 0.0, 0.0]"),
                                 3, f"{where}: direction")
        if not np.linalg.norm(direction) > 0:
            raise InputError(f"{where}: direction must be a non-zero vector.")
        rpy = _number_list(t.get("tool_rpy", list(DEFAULT_TOOL_RPY_DEG)), 3,
                           f"{where}: tool_rpy")
        data_file = _need_str(t, "data", where, f'data = "{name}.csv"')
        csv = _data_path(base, data_file, where, allow_outside_data, seen_data)
        if not csv.exists():
            raise InputError(f"{where}: data file {str(csv)!r} does not exist (path relative "
                             "to the campaign file).")
        try:
            data = read_positioning_csv(csv)
        except InputError as exc:
            raise InputError(f"{where}: {exc}") from None
        lines.append(LineTest(name=str(name), origin_mm=origin, direction=direction, data=data,
                              tool_rpy_deg=rpy, data_file=str(data_file)))

    camp = Campaign(robot=robot, bar_length_mm=float(length), circles=circles, lines=lines,
                    robot_ref=ref, source=src, name=str(doc.get("name", "")),
                    ik_seed_deg=seed)
    return camp.resolved() if resolve else camp


def parse_circle_table(t, k: int, src: str, default_length_mm: float,
                       data_required: bool = True) -> dict:
    """Checked geometry of one ``[[circle]]`` table (number ``k``, 1-based) of ``src``.

    Returns the keyword arguments of :class:`CircleTest` other than ``data``
    (``name, centre_mm, direction, tool_rpy_deg, plane, frame, setup, bar_length_mm,
    start_deg, span_deg, program_file``) plus ``data_file`` ("" when absent and not
    ``data_required``). Raises InputError naming the file, the circle and the key.
    """
    from dbbcal.kinematics.paths import plane_frame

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
    if not isinstance(plane, str) or plane not in _PLANES:
        raise InputError(f"{where}: plane {plane!r} must be one of {sorted(_PLANES)} (or "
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
        bar = _positive(bar, f"{where}: bar_length")
    start, span = _arc(t.get("start_deg"), t.get("span_deg"), where)
    program = t.get("program", "")
    if not isinstance(program, str):
        raise InputError(f"{where}: program must be a file name (string); got {program!r}.")
    return {"name": name, "centre_mm": centre, "direction": direction, "tool_rpy_deg": rpy,
            "plane": plane, "frame": frame, "setup": setup, "bar_length_mm": bar,
            "start_deg": start, "span_deg": span, "program_file": program,
            "data_file": data_file}


def _meta_fields(csv: Path) -> set[str]:
    """Metadata keys actually written in a circle CSV's ``#`` lines."""
    keys = set()
    with open(csv, encoding="utf-8-sig") as fh:
        for line in fh:
            s = line.strip()
            if not s:
                continue
            if not s.startswith("#"):
                break
            body = s[1:].strip()
            if ":" in body:
                keys.add(body.split(":", 1)[0].strip())
    return keys


# ----------------------------------------------------------------------------- writing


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
    from dbbcal.fileio import atomic_write_text, check_writable
    from dbbcal.metrology.circle_io import CircleMeta, write_circle_csv
    from dbbcal.metrology.interferometer import write_positioning_csv
    from dbbcal.presets import list_presets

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
    plan += [base / f for f in circle_files + line_files]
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
    atomic_write_text(p, "\n".join(out) + "\n", force=True)
    return p
