"""Predicted accuracy of a campaign by Monte Carlo on the virtual cell.

Each draw ``k`` is a pure function of ``(seed, k)``: a virtual robot (geometric errors at
the virtual cell's default levels, the non-geometric effects on or off), set-up errors and
reading noise from generators seeded by ``[seed, k, ...]``; the plan is measured
(:func:`~dbbcal.simulate.designed.measure_plan`, decimated to ``readings_per_deg``: the
light pipeline, no report), calibrated with the default identification of ``dbbcal
calibrate`` (:func:`dbbcal.calibrate` with its defaults: LM,
``rule="auto"``: the leading combinations whose standard error at the noise the data show
is below the tolerance, the truncation chosen by leave-one-set-up-out cross-validation,
the gauge fixed), and scored on held-out poses that were not measured:

* ``tilted``: random points of the validation volume, the tool tilted up to 30 deg from
  vertical in any direction;
* ``vertical``: poses on circles in vertical planes (yz and zx, 220 deg arcs, tool
  vertical) about points of the validation volume; for these also the **roundness**
  (below);
* optionally (``HeldOutPoses.yardstick``) the held-out yardstick of
  :mod:`~dbbcal.simulate.held_out`: 60 static poses of the volume, tool tilted up to
  25 deg, every model scored beside the draw robot's best geometric model
  (``yardstick`` in the draw and in :func:`summarise`).

``MCConfig.cell`` chooses the project's cell or the independent-effects variant
(:mod:`~dbbcal.simulate.variant_cell`); ``effects=False`` switches either's effects off.

**Fail-closed**, as ``dbbcal calibrate``: a draw whose calibration is not applied (the
cross-validation finds no truncation that lowers the held-out error, fewer than three
set-ups, nothing determined, the solver did not converge or made the residuals worse:
:func:`~dbbcal.workflow.verdict.refusal`) writes no model, so it is scored as the
nominal model; such draws are counted (``summarise``: ``not_applied``) and kept in the
figures.

The score of a model is the RMS over a class of ``|p_model(q) - p_true(q)|`` where
``p_true`` is where the virtual robot's tool ball is at rest at the joints ``q`` (its
true geometry and the static effects: transmission error, backlash, compliance): absolute,
and after the best rigid motion of the class's points (Kabsch); for the vertical circles
also the mean over the circles of the LSC roundness (peak-to-valley radial width about
the least-squares circle, :func:`~dbbcal.metrology.circle_lsc.lsc`, in the circle's plane)
of the tool path a controller compensating with the model would run. To first order
that path is ``c_i + p_true(q_i) - p_model(q_i)``: ``c_i`` the commanded circle point and
``q_i`` its nominal joints (the compensated joints ``q'_i``, with ``p_model(q'_i) = c_i``,
differ from ``q_i`` by the model's correction, a fraction of a millimetre, so the error
field ``p_true - p_model`` is evaluated that far off: second order; against the exact
compensation 0.03-0.04 um on sub-micrometre roundness, up to 1-2 % of it with the drive
effects on, docs/design.md). For the nominal model the path is
exactly ``p_true(q_i)``, the uncompensated robot. ``nominal`` (before) and
``calibrated`` (after) are scored alike; the *oracle* is the same robot calibrated from
the same plan without effects, noise or set-up error, with the same default
identification, scored against its true geometry.
Draws run on a local process pool or a Dask cluster; results come back in draw order and
every aggregate is computed in that order, so the numbers are bitwise the same whatever
the number of workers.
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from dataclasses import replace as dc_replace

import numpy as np

from dbbcal.campaign import Campaign, circle_joints
from dbbcal.campaign.paper_campaign import PAPER_CENTRES_MM
from dbbcal.compensation.calibrated_robot import CalibratedRobot
from dbbcal.design.candidates import design_seeds
from dbbcal.design.plan import validation_poses
from dbbcal.design.plan_folder import PlannedCircle
from dbbcal.design.setup_geometry import arc_angles_deg, planned_arc
from dbbcal.errors import ComputationError, DbbcalError, InputError
from dbbcal.identification.config import CalibrationConfig
from dbbcal.kinematics.circle_paths import circle_points, plane_frame, tool_poses
from dbbcal.kinematics.ik import solve_ik_detailed
from dbbcal.kinematics.robot_file import robot_from_dict, robot_to_dict
from dbbcal.kinematics.transforms import xyz_rpy_to_matrix
from dbbcal.metrology.ballbar import DbbInstrument
from dbbcal.metrology.circle_lsc import lsc, xy_to_profile
from dbbcal.simulate.designed import DesignedCellConfig, measure_plan, virtual_robot_for
from dbbcal.simulate.effects import default_effects
from dbbcal.simulate.held_out import (
    draw_scores,
    static_positions,
    summarise_domain,
    summarise_yardstick,
)
from dbbcal.simulate.variant_cell import variant_cell_config, variant_effects
from dbbcal.workflow.api import calibrate
from dbbcal.workflow.verdict import refusal

__all__ = ["HeldCircle", "HeldOutPoses", "MCConfig", "held_out_poses", "one_draw",
           "paper_plan", "plan_of_design", "run_monte_carlo", "summarise"]


@dataclass(frozen=True)
class MCConfig:
    """Monte Carlo settings (mm, deg)."""

    draws: int = 50
    seed: int = 0
    effects: bool | tuple[str, ...] = True
    """All of the cell's effects on, all off, or only the ones named."""
    readings_per_deg: float = 0.25
    oracle: bool = True
    calibrate_options: dict = field(default_factory=dict)
    tracker: bool = False
    tracker_position_mm: tuple[float, float, float] = (1500.0, 500.0, 500.0)
    tracker_noise_mm: float = 0.015
    tracker_noise_per_m: float = 0.006
    tracker_registration_mm: float = 1.0
    tracker_registration_deg: float = 0.2
    cell: str = "project"
    """``"project"`` (:mod:`~dbbcal.simulate.effects`) or ``"variant"`` (the
    independent-effects cell, :mod:`~dbbcal.simulate.variant_cell`)."""


@dataclass(frozen=True)
class HeldCircle:
    """One held-out circle: the ``rows`` of its class's joints, its commanded points
    ``points_mm`` (K, 3), ``centre_mm`` (3,) and plane ``frame`` (3, 3: rows u, v, n), mm."""

    cls: str
    rows: slice
    points_mm: np.ndarray
    centre_mm: np.ndarray
    frame: np.ndarray


class HeldOutPoses(dict):
    """``{class: q (M, n) rad}`` (a plain dict for every caller that iterates it) plus
    ``circles``: the :class:`HeldCircle` segmentation of the circle classes, and
    optionally ``yardstick``: a :class:`~dbbcal.simulate.held_out.Yardstick` whose
    held-out poses every draw also scores, beside its best geometric model."""

    def __init__(self, poses: dict, circles=(), yardstick=None) -> None:
        super().__init__(poses)
        self.circles: tuple[HeldCircle, ...] = tuple(circles)
        self.yardstick = yardstick


def plan_of_design(result) -> list:
    """The planned circles of a :class:`~dbbcal.design.plan.DesignResult`, as
    :func:`~dbbcal.design.plan_folder.read_plan` gives them from its folder."""
    out = []
    for k, (g, progs) in enumerate(zip(result.setups, result.programs, strict=True)):
        for j, (c, (ang, q)) in enumerate(zip(g, progs, strict=True)):
            geo = {"name": f"S{k + 1}-C{j + 1}", "centre_mm": c.centre_mm,
                   "direction": c.direction, "tool_rpy_deg": c.tool_rpy_deg,
                   "plane": c.plane, "frame": None, "setup": f"S{k + 1}",
                   "bar_length_mm": c.bar_length_mm, "start_deg": c.start_deg,
                   "span_deg": c.span_deg, "program_file": "", "data_file": ""}
            out.append(PlannedCircle(geo, ang, q))
    return out


def paper_plan(model, step_deg: float = 2.0) -> list:
    """The paper's campaign as a plan: the 30 Table 4 circles (z = 120 mm, 150 mm bar,
    tool vertical, CCW, one set-up each), joints by the nominal IK on the paper's branch."""
    ang = np.arange(0.0, 360.0, step_deg)
    out = []
    for k, c in enumerate(PAPER_CENTRES_MM):
        q = circle_joints(model, c, 150.0, np.radians(ang), np.radians([180.0, 0.0, 0.0]),
                          seed_rad=design_seeds(model)[0])
        name = f"P{k + 1:02d}"
        geo = {"name": name, "centre_mm": np.asarray(c, float), "direction": "ccw",
               "tool_rpy_deg": np.array([180.0, 0.0, 0.0]), "plane": "xy", "frame": None,
               "setup": name, "bar_length_mm": 150.0, "start_deg": 0.0, "span_deg": 360.0,
               "program_file": "", "data_file": ""}
        out.append(PlannedCircle(geo, ang, q))
    return out


def held_out_poses(model, volume, seed: int = 0, n_tilted: int = 100,
                   n_vertical_centres: int = 4) -> HeldOutPoses:
    """``{"tilted": q (M, n), "vertical": q (M', n)}`` rad (module docstring), with the
    vertical circles (commanded points, centres, plane frames, rows) as ``.circles``."""
    q_t, _ = validation_poses(model, volume, n_tilted, 30.0, seed + 101)
    rng = np.random.default_rng([int(seed), 0x5E])
    lo, hi = np.asarray(volume.lo), np.asarray(volume.hi)
    mid = 0.5 * (lo + hi)
    q_v, circles, row = [], [], 0
    for c in mid + (rng.uniform(-0.3, 0.3, (n_vertical_centres, 3)) * (hi - lo)):
        for plane in ("yz", "zx"):
            f = plane_frame(plane)
            start, span = planned_arc(f, 220.0)
            pts = circle_points(c, 150.0, np.radians(arc_angles_deg(start, span, "ccw",
                                                                    20.0)), f)
            poses = tool_poses(pts, np.radians([180.0, 0.0, 0.0]))
            for s in design_seeds(model):
                r = solve_ik_detailed(model, poses, s[None], restarts=0, diagnose=False)
                if r.converged.all():
                    q_v.append(r.q)
                    circles.append(HeldCircle("vertical", slice(row, row + len(pts)), pts,
                                              np.asarray(c, float), f))
                    row += len(pts)
                    break
    return HeldOutPoses({"tilted": q_t,
                         "vertical": np.vstack(q_v) if q_v else np.zeros((0, 6))}, circles)


def _roundness(p_model: np.ndarray, p_true: np.ndarray, circles) -> float:
    """Mean over ``circles`` (:class:`HeldCircle`) of the LSC roundness, mm, of the
    compensated path ``commanded + p_true - p_model`` (first order, module docstring) in
    each circle's plane; ``p_model``, ``p_true`` (M, 3) the rows of the class."""
    out = []
    for c in circles:
        path = c.points_mm + p_true[c.rows] - p_model[c.rows]
        uv = (path - c.centre_mm) @ c.frame[:2].T
        out.append(lsc(*xy_to_profile(uv)).roundness_mm)
    return float(np.mean(out))


def _scores(p_model: np.ndarray, p_true: np.ndarray) -> tuple[float, float]:
    """(absolute RMS, RMS after the best rigid motion) of the position errors, mm."""
    err = p_model - p_true
    absolute = float(np.sqrt(np.mean(np.sum(err * err, axis=1))))
    a = p_model - p_model.mean(axis=0)
    b = p_true - p_true.mean(axis=0)
    u, _, vt = np.linalg.svd(a.T @ b)
    d = np.sign(np.linalg.det(u @ vt))
    rot = u @ np.diag([1.0, 1.0, d]) @ vt                     # a @ rot ~ b (Kabsch)
    e = a @ rot - b
    return absolute, float(np.sqrt(np.mean(np.sum(e * e, axis=1))))


def _applied_model(nominal, cal):
    """``(model, why not)``: the calibrated model if ``dbbcal calibrate`` would write it,
    else the nominal and the reason (fail-closed; :func:`~dbbcal.workflow.verdict.
    refusal`, without ``--strict``)."""
    _, why = refusal(cal)
    if why:
        return nominal, why
    fams = tuple(f for f in getattr(cal, "families", ()) if f.spec.in_model)
    if fams:
        return CalibratedRobot(cal.calibrated, fams), ""
    return cal.calibrated, ""


def _calibrate(nominal, plan, cell, options):
    """Measure ``plan`` on the virtual robot of ``cell`` and calibrate it (default
    identification plus ``options``): ``(robot, result or None, why not applied,
    (circles, motor angles))``. A calibration that raises a
    :class:`~dbbcal.errors.ComputationError` (nothing determined) is not applied."""
    robot, _, rng_s, rng_n = virtual_robot_for(nominal, cell)
    motor: dict = {}
    circles, _ = measure_plan(robot, plan, cell, rng_s, rng_n, motor_joints=motor)
    camp = Campaign(robot=nominal, bar_length_mm=float(plan[0].geometry["bar_length_mm"]),
                    circles=circles)
    try:
        cal = calibrate(camp, CalibrationConfig().replace(**options)).result
    except ComputationError as exc:
        return robot, None, f"calibration failed: {exc}"[:300], (circles, motor)
    return robot, cal, "", (circles, motor)


def _tracker_calibration(nominal, circles, motor, cfg: MCConfig, seed: int, options: dict):
    """Calibrate from a laser tracker instead of the bar (module docstring of
    :func:`one_draw`): the true tool-ball positions of the same samples, seen in the
    tracker's frame, with noise ``tracker_noise_mm + tracker_noise_per_m * distance``
    (1 sigma per axis, distance from the tracker in m), and the six registration
    parameters (tracker frame to robot base, off by up to ``tracker_registration_mm`` /
    ``_deg`` per axis from the nominal registration) fitted as the base parameters. Each
    reading is paired with the encoder (motor) angles logged at the same instant
    (``motor``, ``{circle name: (K, n) rad}``), as a time-synchronised tracker measurement
    needs: with the commanded angles the servo lag, a few tenths of a millimetre along
    the path at 100 mm/s, would be first order in xyz data (it is second order in the
    bar's distance)."""
    rng = np.random.default_rng([seed, 0x7C])
    t = rng.uniform(-1.0, 1.0, 3) * cfg.tracker_registration_mm
    rpy = np.radians(rng.uniform(-1.0, 1.0, 3) * cfg.tracker_registration_deg)
    reg = xyz_rpy_to_matrix(t, rpy)                         # tracker frame in the base
    tracker = np.asarray(cfg.tracker_position_mm, float)
    out = []
    for c in circles:
        p = c.data.xyz_mm
        dist_m = np.linalg.norm(p - tracker, axis=1) / 1000.0
        sd = cfg.tracker_noise_mm + cfg.tracker_noise_per_m * dist_m
        seen = (p - reg[:3, 3]) @ reg[:3, :3] + rng.normal(size=p.shape) * sd[:, None]
        q = motor[c.name]
        out.append(dc_replace(c, joints_rad=q, data=dc_replace(
            c.data, deviation_mm=None, xyz_mm=seen, joints_deg=np.degrees(q))))
    camp = Campaign(robot=nominal, bar_length_mm=150.0, circles=out)
    cols = nominal.param_names[:nominal.n_kinematic] + [
        f"base_{k}" for k in ("x", "y", "z", "rx", "ry", "rz")]
    # the same (default) identification as the bar's calibration
    config = CalibrationConfig(columns=tuple(cols)).replace(**options)
    return calibrate(camp, config).result, reg


def _fitted(cal) -> int:
    """Combinations fitted by the default rule (0 when not applied)."""
    if cal is None or not cal.applied:
        return 0
    return int(cal.combination_fit.k) if cal.combination_fit is not None else int(cal.fitted.sum())


def one_draw(task) -> dict:
    """One Monte Carlo draw; ``task = (robot document, plan, held, config, k)`` (the
    nominal robot as its TOML dictionary, which pickles for the workers). Returns the
    scores ``{model: {class: (abs, rigid)}}``, the structural rank, the combinations
    fitted, whether each calibration was applied (and why not) and the CPU seconds; a class
    with circles in ``held.circles`` scores ``(abs, rigid, mean LSC roundness)``."""
    robot_doc, plan, held, cfg, k = task
    t0 = time.process_time()
    nominal = robot_from_dict(robot_doc, "Monte Carlo task")
    seed = int(np.random.SeedSequence([cfg.seed, k]).generate_state(1)[0])
    cell = _cell_of(cfg, seed)
    opts = dict(cfg.calibrate_options)
    # the tracker and the oracle are geometric yardsticks: no parameter families
    geo_opts = dict(opts, families=())
    try:
        robot, cal, why, circles = _calibrate(nominal, plan, cell, opts)
    except DbbcalError as exc:
        # e.g. a reading out of the bar's range on this robot: the draw is reported
        return {"draw": int(k), "failed": f"{type(exc).__name__}: {exc}"[:300],
                "cpu_s": time.process_time() - t0}
    if cal is not None:
        model, why = _applied_model(nominal, cal)
    else:
        model = nominal
    cv = getattr(getattr(cal, "combination_fit", None), "cv", None) or {}
    out = {"draw": int(k), "rank": int(cal.identifiability.rank) if cal is not None else 0,
           "folds": (cv.get("folds") or {}).get("kind", "none"),
           "fitted": _fitted(cal) if not why else 0, "applied": {"calibrated": not why},
           "why_not": {"calibrated": why} if why else {}, "scores": {}}
    models = {"nominal": nominal, "calibrated": model}
    if cfg.tracker:
        try:
            cal_t, _ = _tracker_calibration(nominal, *circles, cfg, seed, geo_opts)
            m_t, why_t = _applied_model(nominal, cal_t)
        except ComputationError as exc:
            cal_t, m_t, why_t = None, nominal, f"calibration failed: {exc}"[:300]
        if not why_t:
            # the base parameters carry the registration: score the robot without it
            p = m_t.params.copy()
            p[nominal.n_kinematic:nominal.n_kinematic + 6] = nominal.base
            m_t = m_t.with_params(p)
        else:
            out["why_not"]["tracker"] = why_t
        models["tracker"] = m_t
        out["applied"]["tracker"] = not why_t
        out["tracker_rank"] = int(cal_t.identifiability.rank) if cal_t is not None else 0
        out["tracker_fitted"] = _fitted(cal_t) if not why_t else 0
    if cfg.oracle:
        clean = replace(cell, effects=default_effects().off(), reading_noise=False,
                        setup_sigma_mm=0.0, instrument=DbbInstrument(resolution_mm=0.0),
                        bar_length_error_mm=0.0)
        _, cal_o, why_o, _ = _calibrate(nominal, plan, clean, geo_opts)
        if cal_o is not None:
            m_o, why_o = _applied_model(nominal, cal_o)
        else:
            m_o = nominal
        models["oracle"] = m_o
        out["applied"]["oracle"] = not why_o
        if why_o:
            out["why_not"]["oracle"] = why_o
        out["oracle_fitted"] = _fitted(cal_o) if not why_o else 0
    if getattr(held, "yardstick", None) is not None:
        out["yardstick"] = draw_scores(models, robot, held.yardstick)
    ds = getattr(getattr(cal, "combination_fit", None), "domain_sampling", None)
    if ds is not None and ds.q.shape[0]:
        p_d = robot.static_position(ds.q)
        out["domain_abs_mm"] = {n: _scores(static_positions(models[n], robot, ds.q), p_d)[0]
                                for n in ("nominal", "calibrated")}
    for cls, q in held.items():
        p_true = robot.static_position(q)
        p_geo = robot.true.fk_positions(q)
        rings = [c for c in getattr(held, "circles", ()) if c.cls == cls]
        for name, m in models.items():
            # the oracle's robot has no effects: its truth is the true geometry
            ref = p_geo if name == "oracle" else p_true
            p_m = static_positions(m, robot, q)
            sc = _scores(p_m, ref)
            if rings:
                sc = (*sc, _roundness(p_m, ref, rings))
            out["scores"].setdefault(name, {})[cls] = sc
    out["cpu_s"] = time.process_time() - t0
    return out


def _cell_of(cfg: MCConfig, seed: int):
    """The draw's cell: the project's effects or the variant's, on or off."""
    def chosen(every):
        if isinstance(cfg.effects, tuple):
            return every.only(*cfg.effects)
        return every if cfg.effects else every.off()

    if cfg.cell == "variant":
        return variant_cell_config(seed, chosen(variant_effects()),
                                   readings_per_deg=cfg.readings_per_deg)
    if cfg.cell != "project":
        raise InputError(f"MCConfig.cell must be 'project' or 'variant'; got {cfg.cell!r}.")
    return DesignedCellConfig(seed=seed, effects=chosen(default_effects()),
                              readings_per_deg=cfg.readings_per_deg)


def _init_worker() -> None:
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"


def run_monte_carlo(nominal, plan, held, cfg: MCConfig, *, workers: int | None = None,
                    scheduler: str | None = None, client=None) -> list[dict]:
    """All draws, in draw order: ``workers`` local processes (default: the CPU count;
    1 runs in this process), or the Dask cluster at ``scheduler`` (an address) or a
    ``client`` (``dask.distributed.Client``)."""
    doc = robot_to_dict(nominal)
    tasks = [(doc, plan, held, cfg, k) for k in range(int(cfg.draws))]
    if client is not None or scheduler is not None:
        try:
            from dask.distributed import Client
        except ImportError:  # pragma: no cover - the optional extra

            raise InputError("--scheduler needs dask.distributed: pip install "
                             "'dbbcal[dask]'.") from None
        own = client is None
        client = client or Client(scheduler)
        try:
            futures = client.map(one_draw, tasks, pure=False)
            return client.gather(futures)
        finally:
            if own:
                client.close()
    n = workers or os.cpu_count() or 1
    if n <= 1:
        return [one_draw(t) for t in tasks]
    with ProcessPoolExecutor(max_workers=n, initializer=_init_worker) as pool:
        return list(pool.map(one_draw, tasks))


def summarise(draws: list[dict]) -> dict:
    """Mean and 90th percentile over the draws of every score (``abs_``, ``rigid_`` and,
    for the circle classes, ``roundness_mean_mm`` / ``_p90_mm``), in draw order, mm; the
    structural ranks seen, the combinations fitted (``fitted``: {value: draws}), the
    draws whose calibration was not applied and were scored as the nominal model
    (``not_applied``: {model: count}, with up to five reasons), the CPU seconds per draw
    (mean, max) and the draws that failed (with the reason; they are left out of the
    figures, and counted)."""
    failed = [d for d in draws if "failed" in d]
    cpu = np.array([d["cpu_s"] for d in draws])
    draws = [d for d in draws if "failed" not in d]
    out: dict = {"draws": len(draws), "failed": len(failed),
                 "failures": [f"draw {d['draw']}: {d['failed']}" for d in failed[:5]]}
    if not draws:
        out["cpu_s_per_draw"] = {"mean": float(cpu.mean()), "max": float(cpu.max())}
        return out
    models = draws[0]["scores"]
    for name, classes in models.items():
        for cls in classes:
            a = np.array([d["scores"][name][cls] for d in draws])      # (D, 2 or 3)
            row = out.setdefault(name, {})[cls] = {}
            for j, key in enumerate(("abs", "rigid", "roundness")[:a.shape[1]]):
                row[f"{key}_mean_mm"] = float(np.mean(a[:, j]))
                row[f"{key}_p90_mm"] = float(np.percentile(a[:, j], 90))
    out["rank"] = sorted({int(d["rank"]) for d in draws})
    kinds = [d.get("folds", "none") for d in draws]
    out["folds"] = {k: kinds.count(k) for k in sorted(set(kinds))}
    for key in ("fitted", "tracker_fitted", "oracle_fitted"):
        if key in draws[0]:
            vals = [int(d[key]) for d in draws]
            out[key] = {v: vals.count(v) for v in sorted(set(vals))}
    if "tracker_rank" in draws[0]:
        out["tracker_rank"] = sorted({int(d["tracker_rank"]) for d in draws})
    out["not_applied"] = {m: sum(not d["applied"][m] for d in draws)
                          for m in draws[0]["applied"]}
    out["not_applied_reasons"] = [f"draw {d['draw']} {m}: {w}" for d in draws
                                  for m, w in d["why_not"].items()][:5]
    if "yardstick" in draws[0]:
        out["yardstick"] = summarise_yardstick(draws)
    if any("domain_abs_mm" in d for d in draws):
        out["domain_abs"] = summarise_domain(draws)
    out["cpu_s_per_draw"] = {"mean": float(cpu.mean()), "max": float(cpu.max())}
    return out
