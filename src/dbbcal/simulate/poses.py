"""Virtual pose campaigns: a laser tracker (or CMM, or optical tracker) on the virtual cell.

:func:`measure_pose_set` stops the virtual robot at random poses (uniform within a share
of every joint's range, visited in order, so the backlash of each stop follows the
approach from the previous one), measures every tool point at every pose through the
instrument (its default noise, 1 sigma per axis) and, with ``frame = "instrument"``, in
the frame of a tracker station placed some metres from the robot. The controller logs the
motor angles (after the encoder's quantisation). :func:`write_virtual_pose_campaign`
writes it as a campaign folder (``campaign.toml`` with ``[[poses]]`` and
``[tool_points]``, the pose CSV) with the truth beside it (``true_robot.toml``,
``truth.json``: the true tool points and station placements), so a simulated tracker
campaign goes down the same path (``dbbcal calibrate``) as a real one.

The robot is built as :func:`~dbbcal.simulate.campaign.write_virtual_campaign` builds it
(geometric errors from the same seed stream, the same effects), so a pose set and the
circles of one seed measure the same robot.
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

import dbbcal
from dbbcal.campaign.poses import FRAMES, INSTRUMENTS, PoseSet
from dbbcal.campaign.poses_write import pose_tables_toml, write_pose_csv
from dbbcal.errors import InputError
from dbbcal.fileio import atomic_write_text, json_text, prepare_output_dir
from dbbcal.presets import list_presets
from dbbcal.simulate.effects import NonGeometric, default_effects
from dbbcal.simulate.experiment import DEFAULT_ANGLE_ERROR_DEG, DEFAULT_LENGTH_ERROR_MM
from dbbcal.simulate.geometric import draw_geometric_errors
from dbbcal.simulate.robot import VirtualRobot

__all__ = ["DEFAULT_TOOL_POINTS_MM", "PoseCellConfig", "add_virtual_pose_set",
           "measure_pose_set", "virtual_robot", "write_virtual_pose_campaign"]

DEFAULT_TOOL_POINTS_MM = {"SMR1": (0.0, 0.0, 0.0), "SMR2": (60.0, 0.0, -30.0),
                          "SMR3": (0.0, 60.0, -30.0)}
"""Three reflectors on a nest at the tool point (tool frame of the robot file, mm)."""


@dataclass(frozen=True)
class PoseCellConfig:
    """A virtual pose campaign (mm, deg).

    Attributes
    ----------
    robot:
        Preset name or robot TOML path (the nominal model).
    seed:
        Seeds the robot's errors (as :class:`~dbbcal.simulate.experiment.ExperimentConfig`
        does), the poses, the stations, the true tool points and the noise.
    n_poses:
        Poses measured (every tool point at every pose).
    joint_share:
        The share of each joint's range the poses are drawn from, about its middle.
    frame, instrument, noise_mm:
        The ``[[poses]]`` keys: frame of the positions, instrument kind, 1 sigma per axis
        (None: the kind's default, :data:`~dbbcal.campaign.poses.INSTRUMENTS`).
    stations:
        Number of instrument placements (``frame = "instrument"`` only); the poses are
        shared out among them in turn.
    station_distance_mm:
        Distance of a station from the robot base (horizontal), mm.
    tool_points:
        Nominal points ``{name: (x, y, z)}`` in the robot file's tool frame, mm.
    point_error_mm:
        True point = nominal + N(0, point_error_mm^2) per axis (a nest is never where the
        drawing says).
    errors, length_error_mm, angle_error_deg:
        Geometric errors of the robot (explicit, or drawn at these levels).
    effects:
        Non-geometric effects (None: :func:`~dbbcal.simulate.effects.default_effects`).
    seconds_per_pose, payload_kg:
        The ``time_s`` column (each point read 1 s after the previous) and an optional
        ``payload_kg`` column (None: not written).
    """

    robot: str = "epson-c4-a901"
    seed: int = 0
    n_poses: int = 40
    joint_share: float = 0.6
    frame: str = "instrument"
    instrument: str = "laser-tracker"
    noise_mm: float | None = None
    stations: int = 1
    station_distance_mm: float = 2500.0
    tool_points: dict = field(default_factory=lambda: dict(DEFAULT_TOOL_POINTS_MM))
    point_error_mm: float = 0.2
    errors: dict | None = None
    length_error_mm: float = DEFAULT_LENGTH_ERROR_MM
    angle_error_deg: float = DEFAULT_ANGLE_ERROR_DEG
    effects: NonGeometric | None = None
    seconds_per_pose: float = 10.0
    payload_kg: float | None = None

    def __post_init__(self) -> None:
        if self.frame not in FRAMES:
            raise InputError(f"frame {self.frame!r}: use one of {', '.join(FRAMES)}.")
        if self.instrument not in INSTRUMENTS:
            raise InputError(f"instrument {self.instrument!r}: use one of "
                             f"{', '.join(INSTRUMENTS)}.")
        if self.n_poses < 1 or self.stations < 1:
            raise InputError("a virtual pose campaign needs at least one pose and station.")
        if self.stations > 1 and self.frame != "instrument":
            raise InputError("several stations need frame = 'instrument'.")
        if not 0 < self.joint_share <= 1:
            raise InputError(f"joint_share {self.joint_share:g}: give a share in (0, 1].")
        if self.noise_mm is not None and not self.noise_mm > 0:
            raise InputError(f"noise_mm {self.noise_mm!r}: give a positive number of mm.")

    @property
    def sigma_mm(self) -> float:
        """The instrument noise, 1 sigma per axis, mm."""
        return INSTRUMENTS[self.instrument].sigma_mm if self.noise_mm is None else \
            float(self.noise_mm)


def virtual_robot(cfg: PoseCellConfig):
    """The nominal model and the :class:`~dbbcal.simulate.robot.VirtualRobot` of ``cfg``
    (errors drawn from the seed stream ``[seed, 1]``, as the circle campaigns draw them)."""
    nominal = dbbcal.load_robot(cfg.robot)
    errors = dict(cfg.errors) if cfg.errors is not None else draw_geometric_errors(
        nominal, cfg.length_error_mm, np.radians(cfg.angle_error_deg),
        np.random.default_rng([cfg.seed, 1]))
    return nominal, VirtualRobot(nominal, errors, cfg.effects or default_effects(),
                                 seed=cfg.seed)


def _random_poses(nominal, n: int, share: float, rng) -> np.ndarray:
    """(n, joints) poses uniform in ``share`` of each joint's range (rad); a joint without
    limits ranges over +-180 deg."""
    lim = np.where(np.isfinite(nominal.limits), nominal.limits, np.radians([-180.0, 180.0]))
    mid, half = lim.mean(axis=1), 0.5 * np.diff(lim, axis=1)[:, 0] * share
    return mid + rng.uniform(-1.0, 1.0, size=(n, nominal.n_joints)) * half


def _station(rng, distance_mm: float) -> np.ndarray:
    """(4, 4) instrument <- base: a tracker ``distance_mm`` from the base at a random
    bearing and height, turned about its vertical and levelled to within a degree."""
    bearing = rng.uniform(0.0, 2.0 * np.pi)
    origin = np.array([distance_mm * np.cos(bearing), distance_mm * np.sin(bearing),
                       rng.uniform(-300.0, 300.0)])
    r = Rotation.from_euler("ZYX", [rng.uniform(-np.pi, np.pi), *np.radians(
        rng.uniform(-1.0, 1.0, size=2))])
    base_in_inst = np.eye(4)
    base_in_inst[:3, :3] = r.as_matrix().T
    base_in_inst[:3, 3] = -r.as_matrix().T @ origin
    return base_in_inst


def measure_pose_set(nominal, robot, cfg: PoseCellConfig, name: str = "tracker"
                     ) -> tuple[PoseSet, dict]:
    """Measure ``cfg``'s poses on the virtual ``robot``; returns the pose set and its truth
    (true tool points, station placements)."""
    rng = np.random.default_rng([cfg.seed, 0x505])
    q_cmd = _random_poses(nominal, cfg.n_poses, cfg.joint_share, rng)
    resp = robot.static_response(q_cmd, np.arange(cfg.n_poses))
    frames = robot.true.fk(resp.output)                       # (P, 4, 4), true tool frames
    names = list(cfg.tool_points)
    nom_pts = np.array([cfg.tool_points[n] for n in names], dtype=float)
    true_pts = nom_pts + rng.normal(0.0, cfg.point_error_mm, size=nom_pts.shape)
    stations = [f"T{k + 1}" for k in range(cfg.stations)]
    placement = {s: _station(rng, cfg.station_distance_mm) if cfg.frame == "instrument"
                 else np.eye(4) for s in stations}
    rows = {"q": [], "xyz": [], "point": [], "pose": [], "station": []}
    for i in range(cfg.n_poses):
        st = stations[i % len(stations)]
        t = placement[st] @ frames[i]
        for n, p in zip(names, true_pts, strict=True):
            rows["q"].append(np.degrees(resp.motor[i]))
            rows["xyz"].append(t[:3, :3] @ p + t[:3, 3])
            rows["point"].append(n)
            rows["pose"].append(f"P{i + 1:03d}")
            rows["station"].append(st)
    xyz = np.array(rows["xyz"]) + rng.normal(0.0, cfg.sigma_mm, size=(len(rows["xyz"]), 3))
    n_rows = xyz.shape[0]
    s = PoseSet(name=name, data_file=f"{name}.csv", source="", frame=cfg.frame,
                instrument=cfg.instrument, noise_mm=cfg.sigma_mm,
                noise_default=cfg.noise_mm is None, joints_deg=np.array(rows["q"]),
                xyz_mm=xyz, points=tuple(rows["point"]), poses=tuple(rows["pose"]),
                stations=tuple(rows["station"]) if cfg.frame == "instrument" else None,
                time_s=np.arange(n_rows) * 1.0 + np.repeat(
                    np.arange(cfg.n_poses) * cfg.seconds_per_pose, len(names)),
                payload_kg=None if cfg.payload_kg is None else np.full(n_rows,
                                                                       cfg.payload_kg),
                lines=np.arange(2, n_rows + 2))
    truth = {"tool_points_true_mm": {n: p.tolist() for n, p in zip(names, true_pts,
                                                                   strict=True)},
             "stations": {k: {"instrument_from_base": v.tolist()}
                          for k, v in placement.items()} if cfg.frame == "instrument" else {},
             "noise_mm": cfg.sigma_mm}
    return s, truth


def write_virtual_pose_campaign(out_dir: str | os.PathLike, cfg: PoseCellConfig | None = None,
                                *, force: bool = False) -> Path:
    """Measure a pose set on the virtual cell and write a campaign folder; returns its
    ``campaign.toml`` (beside it the pose CSV, ``true_robot.toml`` and ``truth.json``)."""
    cfg = cfg or PoseCellConfig()
    out = prepare_output_dir(out_dir, force)
    nominal, robot = virtual_robot(cfg)
    s, truth = measure_pose_set(nominal, robot, cfg)
    ref = cfg.robot
    if ref not in list_presets():
        ref = "robot.toml"
        nominal.to_toml(out / ref, force=True)
    write_pose_csv(out / s.data_file, s, force=True)
    toml = [f'robot = "{ref}"', f'name = "virtual cell, {cfg.instrument}, seed {cfg.seed}"']
    toml += pose_tables_toml([s], cfg.tool_points)
    atomic_write_text(out / "campaign.toml", "\n".join(toml) + "\n", force=True)
    robot.true.to_toml(out / "true_robot.toml", force=True)
    doc = {"note": "The truth of this virtual campaign, for checking a calibration; a real "
                   "campaign has no such file.",
           "seed": int(cfg.seed), "kind": "poses",
           "geometric_errors": {k: float(v) for k, v in robot.errors.items()},
           "effects_on": robot.effects.enabled_names(), **truth,
           # what `simulate measure --robot-from` rebuilds the virtual robot from
           "centre_ball_true_mm": {},
           "cell": {"effects": dataclasses.asdict(robot.effects)},
           "config": {"n_poses": cfg.n_poses, "joint_share": cfg.joint_share,
                      "frame": cfg.frame, "instrument": cfg.instrument,
                      "stations": cfg.stations, "point_error_mm": cfg.point_error_mm}}
    atomic_write_text(out / "truth.json", json_text(doc, indent=2) + "\n", force=True)
    return out / "campaign.toml"



def add_virtual_pose_set(folder: str | os.PathLike, cfg: PoseCellConfig) -> Path:
    """Add a pose set measured on the virtual robot of a circle campaign folder (written by
    :func:`~dbbcal.simulate.campaign.write_virtual_campaign` with the same seed, robot and
    effects: the same robot) to its ``campaign.toml``: a mixed campaign. The pose truth
    goes into ``truth.json`` under ``poses``. Returns the campaign TOML."""
    out = Path(folder)
    toml = out / "campaign.toml"
    nominal, robot = virtual_robot(cfg)
    s, truth = measure_pose_set(nominal, robot, cfg)
    write_pose_csv(out / s.data_file, s, force=False)
    text = toml.read_text(encoding="utf-8").rstrip("\n")
    atomic_write_text(toml, text + "\n" + "\n".join(pose_tables_toml([s], cfg.tool_points))
                      + "\n", force=True)
    doc = json.loads((out / "truth.json").read_text(encoding="utf-8"))
    doc["poses"] = {"seed": int(cfg.seed), **truth,
                    "config": {"n_poses": cfg.n_poses, "frame": cfg.frame,
                               "instrument": cfg.instrument, "stations": cfg.stations}}
    atomic_write_text(out / "truth.json", json_text(doc, indent=2) + "\n", force=True)
    return toml
