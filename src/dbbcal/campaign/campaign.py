"""The campaign in memory: :class:`Campaign`, its :class:`CircleTest` and :class:`LineTest`.

Every field is checked when a test is made (an :class:`~dbbcal.errors.InputError` names
the circle or line and the field); :meth:`Campaign.resolved` fills in the nominal-IK
joints of tests without logged joints (:mod:`dbbcal.campaign.joints`). The
file format is in :mod:`dbbcal.campaign` and docs/formats.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from dbbcal.campaign.joints import circle_joints, circle_points, line_joints
from dbbcal.errors import InputError
from dbbcal.fileio import MAX_LENGTH_MM
from dbbcal.kinematics.circle_paths import nearest_plane, plane_frame, plane_name
from dbbcal.kinematics.model import RobotModel
from dbbcal.metrology.circle_data import CircleData
from dbbcal.metrology.interferometer import PositioningData
from dbbcal.reprs import MAX_REPR

__all__ = ["DEFAULT_TOOL_RPY_DEG", "PLANES", "Campaign", "CircleTest", "LineTest", "check_setups",
           "checked_arc", "positive_mm"]

DEFAULT_TOOL_RPY_DEG = (180.0, 0.0, 0.0)
"""Tool orientation of a test that gives none: roll, pitch, yaw, deg (pointing down)."""
PLANES = {"xy": (0, 1, 2), "yz": (1, 2, 0), "zx": (2, 0, 1)}
"""The coordinate planes: indices of the plane's u, v axes and of its normal."""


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
        axes of ``plane`` (:func:`dbbcal.kinematics.circle_paths.plane_frame`).
    start_deg, span_deg:
        The planned arc (bar angle where it starts, deg; its length (0, 360] deg), or None.
    program_file:
        The joint program CSV the circle was run with (as written in the campaign), or "".
    payload_kg:
        The payload the robot carried on this circle, kg (None: not stated); the
        compliance family uses it (docs/formats.md).
    repeat_of:
        The name of an earlier circle this one repeats (same set-up and path), or "":
        repeats at the start and end of a campaign show thermal drift.
    start_time_s:
        When the circle started, s (any origin common to the campaign), or None.
    """

    def __repr__(self) -> str:
        c = ", ".join(f"{v:g}" for v in np.asarray(self.centre_mm, float))
        return (f"CircleTest({self.name!r}, {self.direction}, centre [{c}] mm, plane "
                f"{self.plane}, {len(self.data.angle_deg)} readings"
                + (f", set-up {self.setup!r}" if self.setup else "")
                + (", joints" if self.joints_rad is not None else "") + ")")[:MAX_REPR]

    name: str
    centre_mm: np.ndarray
    data: CircleData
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
    payload_kg: float | None = None
    repeat_of: str = ""
    start_time_s: float | None = None

    def __post_init__(self) -> None:

        self.centre_mm = _vec3(self.centre_mm, f"circle {self.name!r}: centre")
        self.tool_rpy_deg = _vec3(self.tool_rpy_deg, f"circle {self.name!r}: tool_rpy")
        if self.direction not in ("ccw", "cw"):
            raise InputError(f"circle {self.name!r}: direction {self.direction!r} must be "
                             "'ccw' or 'cw'.")
        if self.frame is None:
            if self.plane not in PLANES:
                raise InputError(f"circle {self.name!r}: plane {self.plane!r} must be one of "
                                 f"{sorted(PLANES)}.")
            self.frame = plane_frame(self.plane)
        else:
            try:
                self.frame = plane_frame(np.asarray(self.frame, dtype=float))
            except ValueError as exc:
                raise InputError(f"circle {self.name!r}: {exc}.") from None
            self.plane = plane_name(self.frame) or nearest_plane(self.frame)
        self.setup = str(self.setup or self.name)
        if self.bar_length_mm is not None:
            self.bar_length_mm = positive_mm(self.bar_length_mm,
                                           f"circle {self.name!r}: bar_length")
        self.start_deg, self.span_deg = checked_arc(self.start_deg, self.span_deg,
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
        return circle_points(self.centre_mm, L, np.radians(self.data.angle_deg), self.frame)


@dataclass
class LineTest:
    """One laser-interferometer line: commanded points ``origin + target * direction``.

    ``data`` is a :class:`~dbbcal.metrology.interferometer.PositioningData`
    (``target_mm``, ``measured_mm`` along the axis); ``direction`` is a unit (3,) vector;
    ``joints_rad`` (M, n) the nominal-IK joint commands (rad), None until resolved.
    """

    def __repr__(self) -> str:
        o = ", ".join(f"{v:g}" for v in np.asarray(self.origin_mm, float))
        d = ", ".join(f"{v:g}" for v in np.asarray(self.direction, float))
        return (f"LineTest({self.name!r}, origin [{o}] mm, direction [{d}], "
                f"{len(self.data.target_mm)} readings)")[:MAX_REPR]

    name: str
    origin_mm: np.ndarray
    direction: np.ndarray
    data: PositioningData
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
    """A calibration campaign: nominal robot, bar length, circle tests, optional lines and
    pose sets.

    ``robot_ref`` is the robot as the campaign file names it (preset name or path; "" for
    an in-memory model), ``source`` the campaign file (for messages), ``ik_seed_deg``
    the optional IK seed, ``priors_file`` the campaign's own priors file (its ``priors``
    key, resolved against the campaign's folder; None without one): it applies to this
    campaign's calibration instead of a priors file of the options. ``poses`` are the
    :class:`~dbbcal.campaign.poses.PoseSet` of the ``[[poses]]`` tables and ``tool_points``
    the ``[tool_points]`` ({name: (3,) mm, tool frame}). ``bar_length_mm`` may be None only
    for a campaign without circles (no ``[ballbar]``).
    """

    def __repr__(self) -> str:
        setups = len({c.setup or c.name for c in self.circles})
        bar = "" if self.bar_length_mm is None else f", bar {self.bar_length_mm:g} mm"
        poses = f", {len(self.poses)} pose sets" if self.poses else ""
        return (f"Campaign({self.name or self.source!r}, {self.robot!r}, "
                f"{len(self.circles)} circles in {setups} set-ups, {len(self.lines)} lines"
                f"{poses}{bar}, {self.n_readings} readings)"[:MAX_REPR])

    robot: RobotModel
    bar_length_mm: float | None
    circles: list[CircleTest]
    lines: list[LineTest] = field(default_factory=list)
    robot_ref: str = ""
    source: str = "<memory>"
    name: str = ""
    ik_seed_deg: np.ndarray | None = None
    poses: list = field(default_factory=list)
    tool_points: dict = field(default_factory=dict)
    priors_file: str | None = None

    def __post_init__(self) -> None:
        self.circles = list(self.circles)
        self.lines = list(self.lines)
        self.poses = list(self.poses)
        if self.bar_length_mm is None and self.circles:
            raise InputError(f"{self.source}: circles need the bar length: add [ballbar] "
                             "length = 150.0 (mm).")
        if self.bar_length_mm is not None:
            L = float(self.bar_length_mm)
            if not (math.isfinite(L) and L > 0):
                raise InputError(f"{self.source}: [ballbar] length must be a positive number "
                                 f"of mm; got {self.bar_length_mm!r}.")
            self.bar_length_mm = L
        names = ([c.name for c in self.circles] + [ln.name for ln in self.lines]
                 + [s.name for s in self.poses])
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise InputError(f"{self.source}: set-up names must be unique; repeated: {dup}.")
        if not self.circles and not self.lines and not self.poses:
            raise InputError(f"{self.source}: no [[circle]], [[line]] or [[poses]] tables; a "
                             "campaign needs at least one test.")
        if self.poses and not self.tool_points:
            raise InputError(f"{self.source}: pose sets need [tool_points] (the measured "
                             "points in the tool frame, mm).")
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
        return (n + sum(ln.n_samples for ln in self.lines)
                + 3 * sum(s.n_samples for s in self.poses))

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


def positive_mm(v, what: str) -> float:
    """``v`` as a float when it is a positive finite number of mm, at most
    :data:`~dbbcal.fileio.MAX_LENGTH_MM`, else InputError naming ``what``."""
    if isinstance(v, bool) or not isinstance(v, int | float | np.floating | np.integer):
        raise InputError(f"{what} must be a positive number of mm; got {v!r}.")
    x = float(v)
    if not (math.isfinite(x) and x > 0):
        raise InputError(f"{what} must be a positive number of mm; got {v!r}.")
    if x > MAX_LENGTH_MM:
        raise InputError(f"{what}: {x:g} mm is beyond the plausible range (0, "
                         f"{MAX_LENGTH_MM:g}] mm; check the units (mm).")
    return x


def checked_arc(start, span, what: str) -> tuple[float | None, float | None]:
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
