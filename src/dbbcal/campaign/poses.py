"""Pose measurements: the ``[[poses]]`` campaign kind and the campaign's ``[tool_points]``.

A pose set is the positions of named points on the tool (laser-tracker reflectors, CMM
probing spheres, optical targets) measured while the robot stood still at logged joints.
Several points may be measured at one pose; all of them are fitted with one kinematic
model, each point with its own offset in the tool frame. The format (docs/formats.md,
"Pose measurements")::

    [[poses]]
    name = "tracker"
    data = "tracker.csv"
    frame = "base"                # or "instrument": each station's placement is fitted
    instrument = "laser-tracker"  # or "cmm", "optical": sets the default noise
    noise_mm = 0.015              # optional: 1 sigma per axis, mm
    [tool_points]                 # nominal points in the robot file's tool frame, mm
    SMR1 = [0.0, 0.0, 100.0]

The CSV has the columns ``q1..qN`` (degrees, the robot file's joints), ``x_mm, y_mm,
z_mm`` and ``point`` (a name of ``[tool_points]``), and optionally ``pose`` (an id shared
by the rows measured at one pose), ``station`` (the instrument placement a row was
measured from; only with ``frame = "instrument"``), ``time_s`` and ``payload_kg``.

Rows of one pose must give the same joints and the same payload. Without a ``pose``
column, rows with the same joints are one pose. With ``frame = "instrument"`` and no
``station`` column every row is measured from one station named after the pose set.

Every refusal is an :class:`~dbbcal.errors.InputError` naming the file and the line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dbbcal.csv_core import CsvHead, iter_rows, read_head, suggest
from dbbcal.errors import InputError
from dbbcal.fileio import check_keys

__all__ = ["FRAMES", "INSTRUMENTS", "POSE_KEYS", "InstrumentNoise", "PoseSet",
           "parse_tool_points", "pose_set_from_table", "read_pose_csv", "read_pose_tables"]

FRAMES = ("base", "instrument")
"""``base``: positions in the robot base frame (no placement is fitted); ``instrument``:
in the instrument's frame, each station's placement (6 parameters) is fitted."""
POSE_KEYS = ("name", "data", "frame", "instrument", "noise_mm")
"""The keys of a ``[[poses]]`` table."""


@dataclass(frozen=True)
class InstrumentNoise:
    """The default noise of an instrument kind.

    ``sigma_mm`` is one standard deviation per axis (mm): half the vendor's maximum
    permissible error (MPE, quoted at coverage k = 2) at ``at`` (the conditions the
    figure holds for); ``basis`` says where the MPE comes from (docs/formats.md).
    """

    sigma_mm: float
    mpe: str
    at: str
    basis: str


INSTRUMENTS = {
    "laser-tracker": InstrumentNoise(
        0.02, "MPE 15 um + 6 um/m (k = 2)", "4 m from the tracker: 39 um, halved",
        "Leica Absolute Tracker AT960 specification (ASME B89.4.19)"),
    "cmm": InstrumentNoise(
        0.003, "E0 MPE 2.2 um + L/300 (k = 2)", "L = 1 m: 5.5 um, halved and rounded up",
        "a bridge CMM specified to ISO 10360-2"),
    "optical": InstrumentNoise(
        0.1, "0.1 mm RMS", "in the specified volume, taken as 1 sigma per axis",
        "camera-based trackers (NDI Optotrak Certus specification)"),
}
"""Default noise of each ``instrument`` kind: 1 sigma per axis, mm (not the vendor's k = 2
figure; see docs/formats.md). ``noise_mm`` in the campaign overrides it."""

_JOINT_TOL_DEG = 1e-9
"""Rows of one pose must repeat its joints to this tolerance (deg): the same logged value
written twice, not two nearby poses."""
_MAX_MM = 100_000.0
_MAX_DEG = 100_000.0
_MAX_S = 10_000_000.0
_MAX_KG = 100_000.0
_OPTIONAL = ("pose", "station", "time_s", "payload_kg")
_XYZ = ("x_mm", "y_mm", "z_mm")


@dataclass(eq=False)
class PoseSet:
    """One ``[[poses]]`` table and its CSV.

    Attributes
    ----------
    name, data_file, source:
        The set's name, its CSV as written in the campaign, and the CSV's path (messages).
    frame, instrument:
        One of :data:`FRAMES`, one of :data:`INSTRUMENTS`.
    noise_mm, noise_default:
        1 sigma per axis (mm) and whether it is the instrument kind's default.
    joints_deg:
        (N, n) joints of the rows, degrees.
    xyz_mm:
        (N, 3) measured positions, mm (base or instrument frame, as ``frame`` says).
    points, poses, stations:
        (N,) tuples of names: the tool point, the pose id, the station (``stations`` is
        None with ``frame = "base"``).
    time_s, payload_kg:
        (N,) optional columns, or None.
    lines:
        (N,) 1-based line of each row in the CSV.
    """

    name: str
    data_file: str
    source: str
    frame: str
    instrument: str
    noise_mm: float
    noise_default: bool
    joints_deg: np.ndarray
    xyz_mm: np.ndarray
    points: tuple[str, ...]
    poses: tuple[str, ...]
    stations: tuple[str, ...] | None
    time_s: np.ndarray | None
    payload_kg: np.ndarray | None
    lines: np.ndarray

    @property
    def n_samples(self) -> int:
        """Number of rows (measured points)."""
        return int(self.xyz_mm.shape[0])

    @property
    def joints_rad(self) -> np.ndarray:
        """(N, n) joints, rad."""
        return np.radians(self.joints_deg)

    def pose_names(self) -> list[str]:
        """The pose ids in order of first appearance."""
        return list(dict.fromkeys(self.poses))

    def pose_index(self) -> np.ndarray:
        """(N,) index of each row's pose in :meth:`pose_names`."""
        order = {p: i for i, p in enumerate(self.pose_names())}
        return np.array([order[p] for p in self.poses], dtype=int)

    def station_names(self) -> list[str]:
        """The station names in order of first appearance ([] with ``frame = "base"``)."""
        return [] if self.stations is None else list(dict.fromkeys(self.stations))

    def point_names(self) -> list[str]:
        """The tool points measured, in order of first appearance."""
        return list(dict.fromkeys(self.points))

    def __repr__(self) -> str:
        return (f"PoseSet({self.name!r}, {self.n_samples} rows, {len(self.pose_names())} "
                f"poses, points {self.point_names()}, frame={self.frame!r}, "
                f"{self.instrument}, noise {self.noise_mm:g} mm)")


def parse_tool_points(table, source: str) -> dict[str, np.ndarray]:
    """The ``[tool_points]`` table: name -> (3,) point in the robot file's tool frame, mm.

    InputError naming ``source`` and the point for a value that is not 3 finite numbers.
    """
    where = f"{source}: [tool_points]"
    if not isinstance(table, dict):
        raise InputError(f"{where}: must be a table of named points, e.g. [tool_points] "
                         "SMR1 = [0.0, 0.0, 100.0] (mm, tool frame).")
    out = {}
    for name, v in table.items():
        if not isinstance(v, list) or len(v) != 3 or not all(
                isinstance(x, int | float) and not isinstance(x, bool) for x in v) \
                or not all(math.isfinite(float(x)) for x in v):
            raise InputError(f"{where}: {name} must be 3 finite numbers (x, y, z in the tool "
                             f"frame, mm); got {v!r}.")
        if any(abs(float(x)) > _MAX_MM for x in v):
            raise InputError(f"{where}: {name} = {v!r} is beyond +-{_MAX_MM:g} mm; check the "
                             "units (mm).")
        out[str(name)] = np.array(v, dtype=float)
    if not out:
        raise InputError(f"{where}: is empty; name at least one point, e.g. SMR1 = "
                         "[0.0, 0.0, 100.0].")
    return out


def read_pose_tables(doc: dict, source: str, base: Path, n_joints: int, data_path
                     ) -> tuple[dict[str, np.ndarray], list[PoseSet]]:
    """The ``[tool_points]`` and the ``[[poses]]`` sets of a parsed campaign TOML ``doc``.

    ``source`` is the campaign file, ``base`` its folder, ``n_joints`` the robot's joints
    and ``data_path(csv_name, where)`` the campaign reader's resolution of a data file.
    Returns ``({}, [])`` for a campaign without poses; InputError for a pose set without
    ``[tool_points]``, two sets of one name, or any fault of a table or its CSV.
    """
    raw = doc.get("poses", [])
    if not isinstance(raw, list):
        raise InputError(f"{source}: 'poses' must be an array of tables ([[poses]]).")
    points = {} if "tool_points" not in doc else parse_tool_points(doc["tool_points"], source)
    sets: list[PoseSet] = []
    for k, t in enumerate(raw, start=1):
        s = pose_set_from_table(t, k, source, base, n_joints, points, data_path)
        if any(s.name == other.name for other in sets):
            raise InputError(f"{source}: two [[poses]] tables are named {s.name!r}; give each "
                             "pose set its own name.")
        sets.append(s)
    return points, sets


def pose_set_from_table(t, k: int, source: str, base: Path, n_joints: int,
                        tool_points: dict[str, np.ndarray] | None, data_path) -> PoseSet:
    """The :class:`PoseSet` of the ``k``-th (1-based) ``[[poses]]`` table ``t`` of the
    campaign ``source`` (folder ``base``), its CSV read and checked.

    ``data_path(csv_name, where)`` resolves (and vets) the CSV's path: the campaign
    reader's rule for data files.
    """
    where = f"{source}: [[poses]] #{k}"
    if not isinstance(t, dict):
        raise InputError(f"{where}: must be a table ([[poses]] with name = ..., data = ...).")
    check_keys(t, POSE_KEYS, where)
    name = _string(t, "name", where, 'name = "tracker"')
    where = f"{source}: poses {name!r}"
    data_file = _string(t, "data", where, f'data = "{name}.csv"')
    frame = _choice(t, "frame", FRAMES, where)
    instrument = _choice(t, "instrument", tuple(INSTRUMENTS), where)
    noise = t.get("noise_mm")
    if noise is None:
        noise_mm, default = INSTRUMENTS[instrument].sigma_mm, True
    else:
        if isinstance(noise, bool) or not isinstance(noise, int | float) \
                or not math.isfinite(float(noise)) or not noise > 0:
            raise InputError(f"{where}: noise_mm must be a positive number of mm (1 sigma "
                             f"per axis); got {noise!r}.")
        noise_mm, default = float(noise), False
    if not tool_points:
        raise InputError(f"{where}: the campaign has no [tool_points]; name the measured "
                         "points, e.g. [tool_points] SMR1 = [0.0, 0.0, 100.0] (mm, tool "
                         "frame).")
    csv = data_path(data_file, where)
    if not Path(csv).exists():
        raise InputError(f"{where}: data file {str(csv)!r} does not exist (path relative to "
                         "the campaign file).")
    cols = read_pose_csv(csv, n_joints=n_joints, tool_points=tool_points, frame=frame,
                         set_name=name, campaign=source)
    return PoseSet(name=name, data_file=data_file, source=str(csv), frame=frame,
                   instrument=instrument, noise_mm=noise_mm, noise_default=default, **cols)


def read_pose_csv(path, *, n_joints: int, tool_points, frame: str = "base",
                  set_name: str = "poses", campaign: str = "") -> dict:
    """Read and check a pose CSV (format in the module docstring).

    Parameters
    ----------
    path:
        The CSV.
    n_joints:
        Joints of the robot: the file must have ``q1..q{n_joints}``.
    tool_points:
        The names a ``point`` may take (the campaign's ``[tool_points]``).
    frame:
        The set's frame: a ``station`` column needs ``"instrument"``.
    set_name, campaign:
        The pose set's name (the station of a file without ``station``) and the campaign
        file (for messages).

    Returns
    -------
    dict
        The :class:`PoseSet` fields ``joints_deg, xyz_mm, points, poses, stations,
        time_s, payload_kg, lines``.
    """
    head = read_head(path, "pose CSV", "q1,...,q6,x_mm,y_mm,z_mm,point")
    col = _check_header(head, n_joints, frame, campaign)
    rows = _read_rows(head, col, n_joints, set(tool_points))
    lines = np.array(rows["lines"], dtype=int)
    if lines.size == 0:
        raise InputError(f"{head.source}: no data rows; a pose CSV needs at least one "
                         "measured point.")
    joints = np.array(rows["q"], dtype=float).reshape(-1, n_joints)
    poses = _pose_ids(head, rows.get("pose"), joints, lines)
    payload = None if "payload_kg" not in col else np.array(rows["payload_kg"])
    _check_poses(head, poses, joints, payload, lines)
    stations = None
    if frame == "instrument":
        stations = tuple(rows["station"]) if "station" in col else (set_name,) * lines.size
    return {"joints_deg": joints, "xyz_mm": np.array(rows["xyz"], dtype=float).reshape(-1, 3),
            "points": tuple(rows["point"]), "poses": poses, "stations": stations,
            "time_s": None if "time_s" not in col else np.array(rows["time_s"]),
            "payload_kg": payload, "lines": lines}


def _check_header(head: CsvHead, n_joints: int, frame: str, campaign: str) -> dict[str, int]:
    q = head.joint_columns()
    known = [f"q{i}" for i in range(1, n_joints + 1)] + list(_XYZ) + ["point", *_OPTIONAL]
    for j, h in enumerate(head.header):
        if h.startswith("q") and h[1:].isdigit():
            continue
        if h not in known:
            raise head.unknown(j, ", ".join(["q1..qN", *_XYZ, "point", *_OPTIONAL]), known)
    if len(q) != n_joints:
        raise InputError(f"{head.where()}: {len(q)} joint columns (q1..q{len(q)}) for a "
                         f"{n_joints}-joint robot; give q1..q{n_joints} (degrees, the robot "
                         "file's joints).")
    for name in (*_XYZ, "point"):
        if name not in head.header:
            raise head.missing(name, " A pose CSV has q1..qN, x_mm, y_mm, z_mm and point.",
                               known=known)
    if "station" in head.header and frame != "instrument":
        where = f" of {campaign}" if campaign else ""
        raise InputError(
            f"{head.where(column='station')}: a station column needs frame = \"instrument\" "
            f"in the [[poses]] table{where} (with frame = \"base\" the positions are in "
            "the robot base frame and there is no station to place); set frame = "
            "\"instrument\" or remove the column.")
    return {h: j for j, h in enumerate(head.header)}


def _read_rows(head: CsvHead, col: dict[str, int], n_joints: int, names: set[str]) -> dict:
    qcols = [col[f"q{i}"] for i in range(1, n_joints + 1)]
    out: dict[str, list] = {"lines": [], "q": [], "xyz": [], "point": []}
    for key in _OPTIONAL:
        if key in col:
            out[key] = []
    for k, cells in iter_rows(head):
        out["lines"].append(k)
        out["q"] += [head.number(cells[j], k, head.header[j], "deg", _MAX_DEG) for j in qcols]
        out["xyz"] += [head.number(cells[col[c]], k, c, "mm", _MAX_MM) for c in _XYZ]
        point = cells[col["point"]]
        if point not in names:
            raise InputError(f"{head.where(k, 'point')}: point {point!r} is not in the "
                             f"campaign's [tool_points] ({', '.join(sorted(names))})."
                             f"{suggest(point, sorted(names))} Add it there or fix the name.")
        out["point"].append(point)
        for key in ("pose", "station"):
            if key in col:
                v = cells[col[key]]
                if not v:
                    raise InputError(f"{head.where(k, key)}: empty {key} name; every row "
                                     f"names its {key}.")
                out[key].append(v)
        if "time_s" in col:
            out["time_s"].append(head.number(cells[col["time_s"]], k, "time_s", "s", _MAX_S))
        if "payload_kg" in col:
            m = head.number(cells[col["payload_kg"]], k, "payload_kg", "kg", _MAX_KG)
            if m < 0:
                raise InputError(f"{head.where(k, 'payload_kg')}: payload {m:g} kg is "
                                 "negative; give the mass carried, kg.")
            out["payload_kg"].append(m)
    return out


def _pose_ids(head: CsvHead, given, joints: np.ndarray, lines: np.ndarray) -> tuple[str, ...]:
    """The pose id of every row: the ``pose`` column, else rows with the same joints share
    the id ``"line L"`` of their first line."""
    if given is not None:
        return tuple(given)
    first: dict[bytes, str] = {}
    out = []
    for q, k in zip(joints, lines, strict=True):
        out.append(first.setdefault(np.ascontiguousarray(q).tobytes(), f"line {k}"))
    return tuple(out)


def _check_poses(head: CsvHead, poses, joints, payload, lines) -> None:
    """Rows of one pose give the same joints (and payload): else the line of the first
    row that does not, and the line of the pose's first row."""
    first: dict[str, int] = {}
    for r, p in enumerate(poses):
        f = first.setdefault(p, r)
        if f == r:
            continue
        dq = np.abs(joints[r] - joints[f])
        if dq.max() > _JOINT_TOL_DEG * max(1.0, float(np.abs(joints[f]).max())):
            j = int(np.argmax(dq))
            raise InputError(
                f"{head.where(int(lines[r]), 'pose')}: pose {p!r} has q{j + 1} = "
                f"{joints[r, j]:g} deg here but {joints[f, j]:g} deg on line {lines[f]}; the "
                "rows of one pose are measured with the robot standing still and give the "
                "same joints. Give the rows different pose ids or fix the joints.")
        if payload is not None and payload[r] != payload[f]:
            raise InputError(
                f"{head.where(int(lines[r]), 'payload_kg')}: pose {p!r} carries "
                f"{payload[r]:g} kg here but {payload[f]:g} kg on line {lines[f]}; one pose "
                "has one payload.")


def _string(t: dict, key: str, where: str, example: str) -> str:
    if key not in t:
        raise InputError(f"{where}: missing key {key!r}; add e.g. {example}.")
    v = t[key]
    if not isinstance(v, str) or not v.strip():
        raise InputError(f"{where}: {key} must be a non-empty string; got {v!r}. Write e.g. "
                         f"{example}.")
    return v


def _choice(t: dict, key: str, allowed: tuple[str, ...], where: str) -> str:
    if key not in t:
        raise InputError(f"{where}: missing key {key!r}; give {key} = "
                         f"{' or '.join(repr(a) for a in allowed)}.")
    v = t[key]
    if v not in allowed:
        raise InputError(f"{where}: {key} = {v!r} is not one of "
                         f"{', '.join(repr(a) for a in allowed)}."
                         f"{suggest(str(v), allowed) if isinstance(v, str) else ''}")
    return str(v)
