"""The paper's experiment on the virtual cell, end to end.

1. **Set-up and measure before**: on every sub-plane the centre ball is placed at the
   taught point (:func:`~dbbcal.simulate.instruments.place_centre_ball`) and the robot,
   commanded by the nominal model, sweeps a continuous circle CCW and CW at the feed
   rate; the DBB samples at 1 kHz.
2. **Identify**: the circles of the calibration planes, decimated to ``fit_samples``
   readings per circle, go through :func:`dbbcal.calibrate` (the one calibration path of
   the command line and the API: the DBB observation model with every set-up's centre
   ball as nuisance) as a :class:`~dbbcal.campaign.Campaign`, the same object a real
   campaign folder is read into.
3. **Compensate**: the commanded circle points (about the centre re-taught with the
   calibrated model: where it places the tool at the taught joints) are turned into corrected
   joint commands by :func:`dbbcal.compensation.joint_correction.compensate_poses` (the paper's
   Newton-Raphson step), which the virtual controller then runs.
4. **Measure after** on every plane, and **verify** with the interferometer along X and
   Y through the line origin, before (nominal commands) and after (compensated).
5. **Held out**: the planes not used for the fit, and circles off the calibration plane
   (``offplane_dz_mm``), before and after: checks the paper does not make.

A plane's roundness error is the paper's RE (max - min of the DBB readings) averaged over
its CCW and CW runs.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

import dbbcal
from dbbcal.campaign import Campaign, CircleTest
from dbbcal.campaign.paper_campaign import PAPER_CENTRES_MM
from dbbcal.errors import InputError
from dbbcal.metrology.ballbar import DbbInstrument
from dbbcal.metrology.circle_io import CircleData
from dbbcal.metrology.interferometer import PositioningData, paper_range_std
from dbbcal.simulate.effects import NonGeometric, default_effects
from dbbcal.simulate.geometric import draw_geometric_errors
from dbbcal.simulate.instruments import (
    CircleRun,
    joint_commands,
    line_targets,
    measure_circle,
    measure_line,
    place_centre_ball,
)
from dbbcal.simulate.motion import (
    CircleKnots,
    CircleMotion,
    circle_knots_batch,
    compensated_knots_batch,
)
from dbbcal.simulate.robot import VirtualRobot
from dbbcal.workflow.results import Calibration

__all__ = [
    "DEFAULT_ANGLE_ERROR_DEG",
    "DEFAULT_LENGTH_ERROR_MM",
    "ExperimentConfig",
    "ExperimentResult",
    "PlaneResult",
    "run_experiment",
]

DEFAULT_LENGTH_ERROR_MM = 0.2
"""Default standard deviation of the length errors of the virtual robot, mm."""
DEFAULT_ANGLE_ERROR_DEG = 0.03
"""Default standard deviation of the angle errors of the virtual robot, deg."""
DEMO_OFFPLANE = {"offplane_dz_mm": (-50.0, 50.0), "offplane_planes": (1, 4, 8, 12, 16, 24)}
"""The off-plane check of ``dbbcal demo``: circles 50 mm below and above the plane at the
centres P02, P05, P09, P13, P17, P25."""
DEFAULT_CALIBRATE_OPTIONS: dict = {}
"""Identification options of the experiment: none, the default pipeline of ``dbbcal
calibrate`` (rule ``auto``, cross-validated over set-ups). The noise rule,
``{"noise_mm": 0.02, "max_std_mm": 0.01}``, is accepted too."""


@dataclass
class ExperimentConfig:
    """Everything the virtual experiment needs (mm, deg, s); defaults reproduce the paper's
    set-up (Table 4 centres, z = 120 mm, bar 150 mm, tool vertical).

    Attributes
    ----------
    robot:
        Preset name or robot TOML path (the nominal model).
    centres_mm:
        (K, 3) centre-ball positions of the sub-planes; default Table 4.
    names:
        Plane names; default ``P01..``.
    bar_length_mm, feed_mm_s, tool_rpy_deg:
        Bar length (circle radius), feed rate on the data arc, tool orientation.
    errors:
        Explicit geometric errors ``{name: delta}`` (mm, rad); None draws them at
        ``length_error_mm`` / ``angle_error_deg`` (``distribution``) from the seed.
    effects:
        Non-geometric effects; None = :func:`~dbbcal.simulate.effects.default_effects`.
    setup_sigma_mm:
        Standard deviation of the centre-ball set-up error per axis, mm.
    instrument:
        The DBB; None = :class:`~dbbcal.metrology.ballbar.DbbInstrument` defaults (with
        its reading noise drawn from the seed).
    reading_noise:
        Add the instrument's random noise (False: deterministic readings).
    fit_samples:
        Readings per circle passed to the identification (the 1 kHz record decimated).
    log_joints:
        Joint angles the controller logs with the readings: ``"motor"`` (encoder
        feedback, after the servo lag) or ``"command"``.
    method, calibrate_options:
        The calibration's method (``"lm"`` or ``"paper"``) and the other fields of its
        :class:`~dbbcal.CalibrationConfig` (``{}``: ``dbbcal calibrate``'s defaults).
    calibrate_on:
        Indices of the planes used for the fit; None = all.
    interferometer:
        Run the X/Y interferometer verification.
    line_origin_mm, line_half_range_mm, line_targets, line_runs:
        Interferometer lines through ``line_origin_mm`` (default: the middle of the grid
        at the circle height), ``line_targets`` points over +-``line_half_range_mm``,
        ``line_runs`` bidirectional runs.
    offplane_dz_mm, offplane_planes:
        Heights (relative to each plane) and plane indices of the off-plane check.
    seed:
        Seeds everything random (errors, set-ups, noise, gear phases).
    """

    robot: str = "epson-c4-a901"
    centres_mm: np.ndarray | None = None
    names: Sequence[str] | None = None
    bar_length_mm: float = 150.0
    feed_mm_s: float = 100.0
    tool_rpy_deg: tuple[float, float, float] = (180.0, 0.0, 0.0)
    errors: Mapping[str, float] | None = None
    length_error_mm: float = DEFAULT_LENGTH_ERROR_MM
    angle_error_deg: float = DEFAULT_ANGLE_ERROR_DEG
    distribution: str = "normal"
    effects: NonGeometric | None = None
    setup_sigma_mm: float = 0.005
    instrument: DbbInstrument | None = None
    reading_noise: bool = True
    fit_samples: int = 360
    log_joints: str = "command"
    method: str = "lm"
    calibrate_options: dict = field(default_factory=lambda: dict(DEFAULT_CALIBRATE_OPTIONS))
    calibrate_on: Sequence[int] | None = None
    interferometer: bool = True
    line_origin_mm: tuple[float, float, float] | None = None
    line_half_range_mm: float = 150.0
    line_targets: int = 12
    line_runs: int = 5
    offplane_dz_mm: Sequence[float] = ()
    offplane_planes: Sequence[int] = ()
    seed: int = 0

    def resolved_centres(self) -> tuple[np.ndarray, list[str]]:
        c = PAPER_CENTRES_MM if self.centres_mm is None else self.centres_mm
        c = np.asarray(c, dtype=float).reshape(-1, 3)
        names = list(self.names) if self.names is not None else [
            f"P{k + 1:02d}" for k in range(c.shape[0])]
        if len(names) != c.shape[0]:
            raise InputError(f"{len(names)} plane names for {c.shape[0]} centres.")
        return c, names


@dataclass
class PlaneResult:
    """Before/after of one sub-plane (mm). ``re_*`` are the paper's RE, mean of CCW and CW;
    ``calibrated`` says whether the plane was used for the fit."""

    name: str
    centre_mm: np.ndarray
    re_before_mm: float
    re_after_mm: float
    re_before_dir_mm: dict[str, float]
    re_after_dir_mm: dict[str, float]
    calibrated: bool
    runs_before: dict[str, CircleRun] = field(repr=False, default_factory=dict)
    runs_after: dict[str, CircleRun] = field(repr=False, default_factory=dict)

    def to_json_dict(self) -> dict:
        return {"name": self.name, "centre_mm": [float(v) for v in self.centre_mm],
                "re_before_mm": float(self.re_before_mm), "re_after_mm": float(self.re_after_mm),
                "re_before_by_direction_mm": dict(self.re_before_dir_mm),
                "re_after_by_direction_mm": dict(self.re_after_dir_mm),
                "used_for_calibration": bool(self.calibrated)}


def _summary(planes: Sequence[PlaneResult]) -> dict:
    b = np.array([p.re_before_mm for p in planes])
    a = np.array([p.re_after_mm for p in planes])
    if b.size == 0:
        return {}
    ddof = 1 if b.size > 1 else 0
    sb, sa = float(b.std(ddof=ddof)), float(a.std(ddof=ddof))
    return {
        "re_mean_before_mm": float(b.mean()), "re_std_before_mm": sb,
        "re_mean_after_mm": float(a.mean()), "re_std_after_mm": sa,
        "change_pct": float(100.0 * (a.mean() / b.mean() - 1.0)),     # -x %: RE fell
        "re_std_change_pct": float(100.0 * (sa / sb - 1.0)) if sb > 0 else None,
        "improvement_pct": float(100.0 * (1.0 - a.mean() / b.mean())),  # deprecated
        "planes": int(b.size),
        "planes_improved": int(np.sum(a < b)),
    }


@dataclass
class ExperimentResult:
    """What :func:`run_experiment` measured; ``to_json_dict`` gives the keys of docs/formats.md."""

    config: ExperimentConfig
    errors: dict[str, float]
    planes: list[PlaneResult]
    calibration: Calibration
    lines_before: dict[str, PositioningData] = field(default_factory=dict)
    lines_after: dict[str, PositioningData] = field(default_factory=dict)
    offplane: list[PlaneResult] = field(default_factory=list)
    timings_s: dict[str, float] = field(default_factory=dict)
    line_origin_mm: np.ndarray | None = None

    @property
    def summary(self) -> dict:
        """Mean and std (ddof 1) of the per-plane RE before/after and the improvement."""
        return _summary(self.planes)

    def held_out_summary(self) -> dict:
        """The same over the planes not used for the fit ({} when all were used)."""
        return _summary([p for p in self.planes if not p.calibrated])

    def calibration_summary(self) -> dict:
        """The same over the planes used for the fit."""
        return _summary([p for p in self.planes if p.calibrated])

    def offplane_summary(self) -> dict:
        return _summary(self.offplane)

    def interferometer_summary(self) -> dict:
        """``{axis: {range_before_mm, std_before_mm, range_after_mm, std_after_mm}}``."""
        out = {}
        for ax, before in self.lines_before.items():
            rb, sb = paper_range_std(before)
            ra, sa = paper_range_std(self.lines_after[ax])
            out[ax] = {"range_before_mm": rb, "std_before_mm": sb, "range_after_mm": ra,
                       "std_after_mm": sa}
        return out

    def to_json_dict(self) -> dict:
        """The ``results.json`` of ``dbbcal demo`` (docs/formats.md) (plus extra keys)."""
        cal = self.calibration
        out = {
            "planes": [p.to_json_dict() for p in self.planes],
            "summary": self.summary,
            "interferometer": self.interferometer_summary(),
            "held_out": {"planes": self.held_out_summary(),
                         "off_plane": self.offplane_summary(),
                         "off_plane_circles": [p.to_json_dict() for p in self.offplane]},
            "calibration": {
                "method": cal.method,
                "identifiable": list(cal.identifiability.identifiable),
                "unidentifiable": list(cal.identifiability.unidentifiable),
                "rank": int(cal.identifiability.rank),
                "residual_rms_mm": {"before": float(cal.residual_rms_before_mm),
                                    "after": float(cal.residual_rms_after_mm)},
                "converged": bool(cal.converged),
                "options": dict(self.config.calibrate_options),
                **_trust_summary(cal),
            },
            "virtual_robot": {
                "geometric_errors": {k: float(v) for k, v in self.errors.items()},
                "effects_on": self.config.effects.enabled_names() if self.config.effects
                else [],
                "seed": int(self.config.seed),
                "feed_mm_s": float(self.config.feed_mm_s),
                "bar_length_mm": float(self.config.bar_length_mm),
                "setup_sigma_mm": float(self.config.setup_sigma_mm),
            },
            "timings_s": dict(self.timings_s),
        }
        if self.line_origin_mm is not None:
            out["interferometer_origin_mm"] = [float(v) for v in self.line_origin_mm]
        return out


def _trust_summary(cal) -> dict:
    """The rule used and, for ``auto``, what it decided (cross-validated)."""
    if getattr(cal, "combination_fit", None) is None:
        return {"rule": "columns"}
    d = cal.combination_fit.to_json_dict()
    return {"rule": "auto", **{k: d[k] for k in ("fitted_combinations", "applied", "reason")},
            "held_out_rms_mm": (d.get("cross_validation") or {}).get("held_out_rms_mm")}


def _decimate(data: CircleData, samples: int) -> CircleData:
    n = data.n_samples
    if samples <= 0 or samples >= n:
        return data
    idx = np.unique(np.round(np.linspace(0, n - 1, samples, endpoint=False)).astype(int))
    return CircleData(angle_deg=data.angle_deg[idx], deviation_mm=data.deviation_mm[idx],
                      time_s=data.time_s[idx], joints_deg=data.joints_deg[idx],
                      source=data.source, meta=data.meta)


def _directions() -> tuple[str, str]:
    return ("ccw", "cw")


def build_campaign(runs: Sequence[tuple[str, np.ndarray, dict[str, CircleRun]]], model,
                   bar_length_mm: float, robot_ref: str, samples: int, tool_rpy_deg):
    """A :class:`~dbbcal.campaign.Campaign` of circle runs: one CircleTest per
    plane and direction (``NAME-ccw``, ``NAME-cw``), ``samples`` readings each; both
    directions of a plane are one set-up ``NAME`` (one ball placement: one centre)."""
    circles = []
    for name, centre, by_dir in runs:
        for d, run in by_dir.items():
            data = _decimate(run.data, samples)
            circles.append(CircleTest(name=f"{name}-{d}", centre_mm=np.asarray(centre, float),
                                      data=data, direction=d,
                                      tool_rpy_deg=np.asarray(tool_rpy_deg, float),
                                      setup=name))
    return Campaign(robot=model, bar_length_mm=bar_length_mm, circles=circles,
                    robot_ref=robot_ref)


class _Progress:
    def __init__(self, callback: Callable[[str, int, int], None] | None, total: int):
        self.callback = callback
        self.total = total
        self.done = 0

    def step(self, label: str) -> None:
        self.done += 1
        if self.callback is not None:
            self.callback(label, self.done, self.total)


def run_experiment(config: ExperimentConfig | None = None,
                   progress: Callable[[str, int, int], None] | None = None) -> ExperimentResult:
    """Run the virtual experiment (see the module docstring).

    ``progress(label, done, total)`` is called after each step (planes, fit, lines).
    """
    cfg = replace(config) if config is not None else ExperimentConfig()
    t_start = time.perf_counter()
    nominal = dbbcal.load_robot(cfg.robot)
    centres, names = cfg.resolved_centres()
    k_planes = centres.shape[0]
    rng_err = np.random.default_rng([cfg.seed, 1])
    rng_setup = np.random.default_rng([cfg.seed, 2])
    rng_noise = np.random.default_rng([cfg.seed, 3]) if cfg.reading_noise else None
    if cfg.errors is not None:
        errors = {k: float(v) for k, v in cfg.errors.items()}
    else:
        errors = draw_geometric_errors(nominal, cfg.length_error_mm,
                                       np.radians(cfg.angle_error_deg), rng_err,
                                       distribution=cfg.distribution)
    if cfg.effects is None:
        cfg.effects = default_effects()
    robot = VirtualRobot(nominal, errors, cfg.effects, seed=cfg.seed)
    inst = cfg.instrument or DbbInstrument()
    L = float(cfg.bar_length_mm)
    calib_idx = list(range(k_planes)) if cfg.calibrate_on is None else [
        int(i) for i in cfg.calibrate_on]
    bad = [i for i in calib_idx if not 0 <= i < k_planes]
    if bad or not calib_idx:
        raise InputError(f"calibrate_on: plane indices must lie in 0..{k_planes - 1}; got "
                         f"{list(cfg.calibrate_on or [])}.")
    off_idx = [int(i) for i in cfg.offplane_planes]
    n_off = len(off_idx) * len(cfg.offplane_dz_mm)
    total = 2 * k_planes + 1 + (2 if cfg.interferometer else 0) + 2 * n_off
    prog = _Progress(progress, total)
    timings: dict[str, float] = {}

    def motion(c, d):
        return CircleMotion(tuple(float(v) for v in c), L, d, cfg.feed_mm_s,
                            tool_rpy_deg=tuple(cfg.tool_rpy_deg))

    # 1. set-up and measure before -------------------------------------------------------
    t0 = time.perf_counter()
    knots: list[CircleKnots] = []
    teach: list[np.ndarray] = []
    balls: list[np.ndarray] = []
    before: list[dict[str, CircleRun]] = []
    all_knots = circle_knots_batch(nominal, centres, L, cfg.tool_rpy_deg, names=names)
    for k in range(k_planes):
        c = centres[k]
        kn = all_knots[k]
        qt = kn.q_centre if kn.q_centre is not None else joint_commands(
            nominal, c[None], cfg.tool_rpy_deg, kn.q[0], what=f"centre of {names[k]}")[0]
        ball = place_centre_ball(robot, qt, cfg.setup_sigma_mm, rng_setup)
        runs = {d: measure_circle(robot, kn, motion(c, d), ball, inst, rng_noise,
                                  name=f"{names[k]}-{d}", log_joints=cfg.log_joints)
                for d in _directions()}
        knots.append(kn)
        teach.append(qt)
        balls.append(ball)
        before.append(runs)
        prog.step(f"before {names[k]}")
    timings["measure_before"] = time.perf_counter() - t0

    # 2. identify --------------------------------------------------------------------------
    t0 = time.perf_counter()
    campaign = build_campaign([(names[k], centres[k], before[k]) for k in calib_idx], nominal,
                              L, cfg.robot, cfg.fit_samples, cfg.tool_rpy_deg)
    config = dbbcal.CalibrationConfig(method=cfg.method).replace(**cfg.calibrate_options)
    cal = dbbcal.calibrate(campaign, config).result
    calibrated = cal.calibrated
    prog.step("identification")
    timings["identify"] = time.perf_counter() - t0

    # 3-4. compensate and measure after ------------------------------------------------------
    t0 = time.perf_counter()

    def believed_centre(k: int) -> np.ndarray:
        # re-taught with the calibrated model: the ball has not moved, the controller now
        # reads the taught joints through the calibrated model. (The identified centres
        # are not used: their component normal to the plane is barely observable.)
        return calibrated.fk_positions(teach[k][None])[0]

    planes: list[PlaneResult] = []
    believed = [believed_centre(k) for k in range(k_planes)]
    all_compensated = compensated_knots_batch(calibrated, knots, believed, L,
                                              cfg.tool_rpy_deg, names=names)
    for k in range(k_planes):
        cb, kc = believed[k], all_compensated[k]
        after = {d: measure_circle(robot, kc, motion(cb, d), balls[k], inst, rng_noise,
                                   name=f"{names[k]}-{d}", log_joints=cfg.log_joints)
                 for d in _directions()}
        rb = {d: r.re_mm for d, r in before[k].items()}
        ra = {d: r.re_mm for d, r in after.items()}
        planes.append(PlaneResult(names[k], centres[k].copy(), float(np.mean(list(rb.values()))),
                                  float(np.mean(list(ra.values()))), rb, ra, k in calib_idx,
                                  before[k], after))
        prog.step(f"after {names[k]}")
    timings["measure_after"] = time.perf_counter() - t0

    # 5. interferometer ------------------------------------------------------------------
    lines_before: dict[str, PositioningData] = {}
    lines_after: dict[str, PositioningData] = {}
    origin = None
    if cfg.interferometer:
        t0 = time.perf_counter()
        origin = np.asarray(cfg.line_origin_mm if cfg.line_origin_mm is not None else
                            [0.5 * (centres[:, 0].min() + centres[:, 0].max()),
                             0.5 * (centres[:, 1].min() + centres[:, 1].max()),
                             float(np.mean(centres[:, 2]))], dtype=float)
        offs = line_targets(cfg.line_half_range_mm, cfg.line_targets)
        seed_q = knots[int(np.argmin(np.linalg.norm(centres - origin, axis=1)))].q[0]
        for ax in ("x", "y"):
            lines_before[ax] = measure_line(robot, nominal, origin, ax, offs, runs=cfg.line_runs,
                                            tool_rpy_deg=cfg.tool_rpy_deg, q_seed=seed_q,
                                            name=f"{ax.upper()} line")
            lines_after[ax] = measure_line(robot, calibrated, origin, ax, offs,
                                           runs=cfg.line_runs, tool_rpy_deg=cfg.tool_rpy_deg,
                                           q_seed=seed_q, nominal=nominal,
                                           name=f"{ax.upper()} line")
            prog.step(f"interferometer {ax.upper()}")
        timings["interferometer"] = time.perf_counter() - t0

    # 6. off the calibration plane ---------------------------------------------------------
    t0 = time.perf_counter()
    offplane: list[PlaneResult] = []
    off_cases = [(k, centres[k] + np.array([0.0, 0.0, float(dz)]), f"{names[k]}{float(dz):+g}z")
                 for dz in cfg.offplane_dz_mm for k in off_idx]
    off_knots = circle_knots_batch(nominal, [c for _, c, _ in off_cases], L, cfg.tool_rpy_deg,
                                   q_seeds=[knots[k].q[0] for k, _, _ in off_cases],
                                   names=[nm for _, _, nm in off_cases])
    off_taught = [kn.q_centre if kn.q_centre is not None else joint_commands(
        nominal, c[None], cfg.tool_rpy_deg, kn.q[0], what=f"centre of {nm}")[0]
        for (_, c, nm), kn in zip(off_cases, off_knots, strict=True)]
    off_believed = [calibrated.fk_positions(qt[None])[0] for qt in off_taught]
    off_compensated = compensated_knots_batch(calibrated, off_knots, off_believed, L,
                                              cfg.tool_rpy_deg,
                                              names=[nm for _, _, nm in off_cases])
    for (_, c, nm), kn, qt, cb, kc in zip(off_cases, off_knots, off_taught, off_believed,
                                          off_compensated, strict=True):
        ball = place_centre_ball(robot, qt, cfg.setup_sigma_mm, rng_setup)
        rb = {d: measure_circle(robot, kn, motion(c, d), ball, inst, rng_noise, name=nm)
              for d in _directions()}
        prog.step(f"before {nm}")
        ra = {d: measure_circle(robot, kc, motion(cb, d), ball, inst, rng_noise, name=nm)
              for d in _directions()}
        prog.step(f"after {nm}")
        b = {d: r.re_mm for d, r in rb.items()}
        a = {d: r.re_mm for d, r in ra.items()}
        offplane.append(PlaneResult(nm, c, float(np.mean(list(b.values()))),
                                    float(np.mean(list(a.values()))), b, a, False, rb, ra))
    if offplane:
        timings["off_plane"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_start
    return ExperimentResult(cfg, errors, planes, cal, lines_before, lines_after, offplane,
                            timings, origin)
