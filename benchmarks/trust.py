"""Is the default calibration trustworthy? Issue 9's benchmark on the virtual cell.

For every seed and both joint logs (``command``: what the controller commanded;
``motor``: the encoder feedback after the servo lag, what a real controller logs) the
virtual cell measures the paper's 30 Table-4 planes (CCW and CW, one set-up per plane),
``dbbcal.calibrate`` runs with its defaults, and the calibrated model compensates
held-out programs that are then replayed on the true robot (with every non-geometric
effect on). Per held-out class it prints, nominal vs calibrated (mean over the seeds and
worst seed):

* ``in-plane``: circles at 6 centres between the Table-4 centres, z = 120 (inside the
  validity domain: the campaign's height, plane and tool orientation);
* ``z+110`` / ``z-110``: circles 110 mm above / below the plane (outside: other heights);
* ``vertical``: circles in the yz and zx planes (outside: other planes);
* ``tilted tool``: in-plane circles with the tool tilted 20 deg (outside: other tool
  orientation);
* ``random 3-D``: 40 random targets, tool down, x -250..250, y 450..750, z 0..300 mm:
  absolute position error and after a best rigid fit.

Circle classes give the LSC roundness (max - min radial deviation about the
least-squares circle in the plane) and the RMS position error of the replayed points.
Replays are static (the robot at rest at each point: gravity compliance, transmission
error, backlash, quantisation; no servo lag), so the figures are position accuracy, not
contouring.

Beside each figure the oracle: the same robot with no effects and no reading noise,
measured on the same campaign and fitted with the same number of combinations, replayed
on the geometric robot: the best this campaign can do.

Then the held-out yardstick (``dbbcal.simulate.held_out``, issues 20 and 22): 60 static
poses of the random 3-D box with the tool tilted up to 25 deg, scored after a rigid fit
(and absolute), nominal and calibrated, beside the best geometric model (every
identifiable geometric parameter fitted to the noise-free static positions of 150 other
poses of the box, the robot's effects on).

With the parameter families tried (the default; issue 22) the geometry-only calibration
of the same campaign (``families=()``: the calibration before the families) is scored
beside every figure as the baseline (``--no-families`` runs the geometry alone).

``--cell variant`` runs the same on the independent-effects cell variant
(``dbbcal.simulate.variant_cell``: other forms of servo, lost motion, transmission
error and stiffness, thermal growth, a bar-length error).

Usage: ``python benchmarks/trust.py [--seeds 8] [--samples 60] [--cell project|variant]
[--json out.json]``. Costs about a minute of CPU per seed and log at 60 samples per
circle.
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

RPY_DOWN = (180.0, 0.0, 0.0)
RPY_TILT = (180.0, 20.0, 0.0)
IN_PLANE = [(0.0, 541.0), (70.0, 601.0), (-70.0, 661.0), (140.0, 541.0), (-140.0, 601.0),
            (210.0, 661.0)]
BOX_MM = ((-250.0, 450.0, 0.0), (250.0, 750.0, 300.0))
"""The random 3-D class's box, also the yardstick's volume."""


def _cell(seed: int, log: str, samples: int, effects: bool, cell: str = "project"):
    """The virtual cell of ``write_virtual_campaign``, in memory (``cell="variant"``: the
    independent-effects variant's drives and bar)."""
    import dbbcal
    from dbbcal.metrology.ballbar import DbbInstrument
    from dbbcal.simulate.campaign import check_reachable
    from dbbcal.simulate.effects import default_effects
    from dbbcal.simulate.experiment import ExperimentConfig, build_campaign
    from dbbcal.simulate.geometric import draw_geometric_errors
    from dbbcal.simulate.instruments import joint_commands, measure_circle, place_centre_ball
    from dbbcal.simulate.motion import CircleMotion
    from dbbcal.simulate.robot import VirtualRobot

    cfg = ExperimentConfig(seed=seed, log_joints=log)
    nominal = dbbcal.load_robot(cfg.robot)
    centres, names = cfg.resolved_centres()
    L = float(cfg.bar_length_mm)
    knots = check_reachable(nominal, centres, names, L, cfg.tool_rpy_deg)
    errors = draw_geometric_errors(nominal, cfg.length_error_mm,
                                   np.radians(cfg.angle_error_deg),
                                   np.random.default_rng([seed, 1]),
                                   distribution=cfg.distribution)
    eff = default_effects() if effects else default_effects().off()
    bar_error = 0.0
    if cell == "variant" and effects:
        from dbbcal.simulate.variant_cell import variant_effects

        eff = variant_effects()
        bar_error = eff.bar_length.value_mm
    robot = VirtualRobot(nominal, errors, eff, seed=seed)
    rng_setup = np.random.default_rng([seed, 2])
    rng_noise = np.random.default_rng([seed, 3]) if effects else None
    inst = DbbInstrument()
    runs = []
    for k, (c, nm) in enumerate(zip(centres, names, strict=True)):
        qt = joint_commands(nominal, c[None], cfg.tool_rpy_deg, knots[k].q[0])[0]
        robot.start_setup()
        ball = place_centre_ball(robot, qt, cfg.setup_sigma_mm, rng_setup)
        by_dir = {d: measure_circle(robot, knots[k],
                                    CircleMotion(tuple(c), L, d, cfg.feed_mm_s,
                                                 tool_rpy_deg=tuple(cfg.tool_rpy_deg)),
                                    ball, inst, rng_noise, name=f"{nm}-{d}", log_joints=log,
                                    bar_length_error_mm=bar_error)
                  for d in ("ccw", "cw")}
        runs.append((nm, c, by_dir))
    camp = build_campaign(runs, nominal, L, cfg.robot, samples, cfg.tool_rpy_deg)
    return nominal, robot, camp, knots


def _classes(nominal, rng):
    """Held-out targets: {class: (list of (N, 3) point sets, tool rpy deg, plane)}."""
    from dbbcal.kinematics.circle_paths import circle_points

    ang = np.radians(np.arange(0.0, 360.0, 10.0))
    L = 150.0
    out = {}
    out["in-plane"] = ([circle_points(np.array([x, y, 120.0]), L, ang) for x, y in IN_PLANE],
                       RPY_DOWN)
    out["z+110"] = ([circle_points(np.array([x, y, 230.0]), L, ang)
                     for x, y in IN_PLANE[:4]], RPY_DOWN)
    out["z-110"] = ([circle_points(np.array([x, y, 10.0]), L, ang)
                     for x, y in IN_PLANE[:4]], RPY_DOWN)
    out["vertical"] = ([circle_points(np.array([0.0, 600.0, 200.0]), 100.0, ang, plane="yz"),
                        circle_points(np.array([0.0, 600.0, 200.0]), 100.0, ang, plane="zx"),
                        circle_points(np.array([150.0, 560.0, 200.0]), 100.0, ang,
                                      plane="yz")], RPY_DOWN)
    out["tilted tool"] = ([circle_points(np.array([x, y, 120.0]), 100.0, ang)
                           for x, y in IN_PLANE[:4]], RPY_TILT)
    (x0, y0, z0), (x1, y1, z1) = BOX_MM
    pts = np.column_stack([rng.uniform(x0, x1, 40), rng.uniform(y0, y1, 40),
                           rng.uniform(z0, z1, 40)])
    out["random 3-D"] = ([pts], RPY_DOWN)
    return out


def _replay(robot, nominal, model, pts, rpy, plane_pts: bool):
    """Compensated (or nominal, ``model is None``) commands of ``pts`` replayed at rest on
    ``robot``: (errors (N, 3) mm, roundness mm or None)."""
    from dbbcal.compensation.joint_correction import compensate_poses
    from dbbcal.kinematics.circle_paths import tool_poses
    from dbbcal.simulate.instruments import joint_commands

    poses = tool_poses(pts, np.radians(rpy))
    q_nom = joint_commands(nominal, pts, rpy)
    q = q_nom
    if model is not None and getattr(model, "families", ()):
        from dbbcal.compensation.family_correction import compensate_poses_with_families

        # the points are reached at rest, each approached as the cell approaches them
        res = compensate_poses_with_families(model, nominal.fk(q_nom), q_nom,
                                             context=robot.static_approach(q_nom.shape[0]))
        q = res.q
    elif model is not None:
        res = compensate_poses(model, nominal.fk(q_nom), q_nom)
        q = res.q
    p = robot.static_position(q)
    del poses
    err = p - pts
    rnd = None
    if plane_pts:
        # LSC circle in the best plane of the points
        c = pts.mean(axis=0)
        _, _, vt = np.linalg.svd(pts - c)
        e1, e2 = vt[0], vt[1]
        u, v = (p - c) @ e1, (p - c) @ e2
        a = np.column_stack([2 * u, 2 * v, np.ones_like(u)])
        sol = np.linalg.lstsq(a, u * u + v * v, rcond=None)[0]
        r = np.hypot(u - sol[0], v - sol[1])
        rnd = float(r.max() - r.min())
    return err, rnd


def _evaluate(robot, nominal, model, classes):
    from dbbcal.identification.gauge import best_rigid

    out = {}
    for name, (sets, rpy) in classes.items():
        errs, rnds = [], []
        for pts in sets:
            e, r = _replay(robot, nominal, model, pts, rpy, name != "random 3-D")
            errs.append(e)
            if r is not None:
                rnds.append(r)
        e = np.vstack(errs)
        d = {"rms_mm": float(np.sqrt(np.mean(np.sum(e * e, axis=1))))}
        if rnds:
            d["roundness_mm"] = float(np.mean(rnds))
        if name == "random 3-D":
            pts = sets[0]
            p = pts + e
            r_, t_ = best_rigid(p.T, pts.T)
            f = (r_ @ p.T).T + t_ - pts
            d["after_rigid_mm"] = float(np.sqrt(np.mean(np.sum(f * f, axis=1))))
        out[name] = d
    return out


def _yardstick(robot, nominal, model, seed: int, geometric=False) -> dict:
    """The held-out yardstick's scores (module docstring), um: ``{model: [abs, rigid]}``
    for the nominal, the calibrated and the best geometric model (and, unless
    ``geometric`` is False, the geometry-only calibration ``geometric``, None when it was
    not applied), and the best model's rank."""
    from dbbcal.design.setup_geometry import Volume
    from dbbcal.simulate.held_out import score_models, yardstick_poses

    ys = yardstick_poses(nominal, Volume(*BOX_MM), seed)
    models = {"nominal": nominal, "calibrated": model or nominal}
    if geometric is not False:
        models["geometry_only"] = geometric or nominal
    r = score_models(models, robot, ys)
    return {"scores_um": {k: [1e3 * v for v in s] for k, s in r["scores"].items()},
            "best_rank": r["best_geometric"].rank}


def _rule_held(cv: dict) -> bool | None:
    """The default ended at or above the smallest candidate within one standard error of
    the best CV error (None when there is no CV curve)."""
    curve = cv.get("curve")
    if not curve:
        return None
    return bool(curve[cv["chosen"]]["within_one_se_of_best"])


def _domain_absolute(robot, nominal, model, res) -> dict | None:
    """Absolute RMS error (um) over the sampling of the validity domain the calibration
    records (the gauge's poses), nominal and calibrated, against the true robot at rest."""
    ds = getattr(res.combination_fit, "domain_sampling", None)
    if ds is None or ds.q.shape[0] == 0:
        return None
    p = robot.static_position(ds.q)
    out = {"poses": int(ds.q.shape[0])}
    for name, m in (("nominal", nominal), ("calibrated", model or nominal)):
        e = m.fk_positions(ds.q) - p
        out[name] = 1e3 * float(np.sqrt(np.mean(np.sum(e * e, axis=1))))
    return out


def run_case(seed: int, log: str, samples: int, cell: str = "project",
             families: tuple[str, ...] | None = None,
             lost_motion_flank: str = "superposed") -> dict:
    import dbbcal
    from dbbcal.compensation.calibrated_robot import CalibratedRobot

    t0 = time.process_time()
    nominal, robot, camp, _ = _cell(seed, log, samples, effects=True, cell=cell)
    cfg = dbbcal.CalibrationConfig(lost_motion_flank=lost_motion_flank)
    if families is not None:
        cfg = cfg.replace(families=families)
    res = dbbcal.calibrate(camp, cfg).result
    _, r_geo, camp_geo, _ = _cell(seed, log, samples, effects=False)
    k = res.combination_fit.k if res.applied else 0
    oracle = (dbbcal.calibrate(camp_geo, dbbcal.CalibrationConfig(
        n_combinations=k, families=())).result if k else None)
    classes = _classes(nominal, np.random.default_rng([seed, 99]))
    model = res.calibrated if res.applied else None
    fams = tuple(f for f in res.families if f.spec.in_model)
    if model is not None and fams:
        model = CalibratedRobot(model, fams)
    row = {"seed": seed, "log": log, "applied": bool(res.applied), "k": int(k),
           "families": [f.name for f in res.families],
           "reason": res.combination_fit.reason,
           "nominal": _evaluate(robot, nominal, None, classes),
           "calibrated": _evaluate(robot, nominal, model, classes),
           "oracle_nominal": _evaluate(r_geo, nominal, None, classes),
           "oracle": _evaluate(r_geo, nominal, None if oracle is None else oracle.calibrated,
                               classes)}
    dp = res.calibrated.params - nominal.params
    is_len = nominal.is_length
    row["largest_change_mm"] = float(np.abs(dp[is_len]).max())
    row["largest_change_deg"] = float(np.degrees(np.abs(dp[~is_len]).max()))
    row["rule_held"] = _rule_held(res.combination_fit.cv)
    cv = res.combination_fit.cv.get("held_out_rms_mm")
    row["cv_held_out_um"] = None if cv is None else [1e3 * cv["before"], 1e3 * cv["after"]]
    geo = False
    if families != ():           # the baseline: the same campaign, the geometry only
        g = dbbcal.calibrate(camp, dbbcal.CalibrationConfig(families=())).result
        geo = g.calibrated if g.applied else None
        row["geometric"] = _evaluate(robot, nominal, geo, classes)
    row["yardstick"] = _yardstick(robot, nominal, model, seed, geo)
    row["domain_abs_um"] = _domain_absolute(robot, nominal, model, res)
    row["cpu_s"] = time.process_time() - t0
    return row


def _table(rows, log):
    rs = [r for r in rows if r["log"] == log]
    if not rs:
        return
    print(f"\n== joints logged: {log} ({len(rs)} seeds; applied in "
          f"{sum(r['applied'] for r in rs)}; combinations fitted "
          f"{sorted({r['k'] for r in rs})}) ==")
    base = all("geometric" in r for r in rs)
    print(f"{'class':<14}{'figure':<16}{'nominal':>10}{'calibrated':>12}{'change':>9}"
          f"{'worst seed':>12}   {'oracle: nominal -> cal':>24}"
          + (f"{'geometry only':>15}{'families vs it':>16}" if base else ""))
    for cls in rs[0]["nominal"]:
        for fig in rs[0]["nominal"][cls]:
            nom = np.array([r["nominal"][cls][fig] for r in rs]) * 1e3
            cal = np.array([r["calibrated"][cls][fig] for r in rs]) * 1e3
            on = np.mean([r["oracle_nominal"][cls][fig] for r in rs]) * 1e3
            oc = np.mean([r["oracle"][cls][fig] for r in rs]) * 1e3
            ch = (cal - nom) / nom * 100
            line = (f"{cls:<14}{fig.replace('_mm', ' um'):<16}{nom.mean():>10.1f}"
                    f"{cal.mean():>12.1f}{ch.mean():>+8.0f}%{ch.max():>+11.0f}%"
                    f"   {on:>10.1f} -> {oc:>8.1f}")
            if base:
                geo = np.array([r["geometric"][cls][fig] for r in rs]) * 1e3
                line += f"{geo.mean():>15.1f}{(cal.mean() / geo.mean() - 1) * 100:>+15.1f}%"
            print(line)
    cv = [r["cv_held_out_um"] for r in rs if r["cv_held_out_um"]]
    if cv:
        print(f"cross-validated held-out set-ups (um RMS): nominal "
              f"{np.mean([c[0] for c in cv]):.2f} -> {np.mean([c[1] for c in cv]):.2f}")
    ys = [r["yardstick"]["scores_um"] for r in rs]
    print("held-out yardstick (60 static poses of the box, tool tilted up to 25 deg), um, "
          "absolute / after rigid fit, per seed:")
    for r, y in zip(rs, ys, strict=True):
        print(f"  seed {r['seed']}: nominal {y['nominal'][0]:.1f} / {y['nominal'][1]:.1f}, "
              f"calibrated {y['calibrated'][0]:.1f} / {y['calibrated'][1]:.1f}, "
              + (f"geometry only {y['geometry_only'][0]:.1f} / {y['geometry_only'][1]:.1f}, "
                 if "geometry_only" in y else "")
              + f"best "
              f"geometric {y['best_geometric'][0]:.1f} / {y['best_geometric'][1]:.1f} "
              f"(rank {r['yardstick']['best_rank']}): "
              f"{y['calibrated'][1] / y['best_geometric'][1]:.2f}x the best after rigid fit")
    mean = {k: np.mean([y[k][1] for y in ys]) for k in ys[0]}
    print(f"  mean after rigid fit: nominal {mean['nominal']:.1f}, calibrated "
          f"{mean['calibrated']:.1f}, "
          + (f"geometry only {mean['geometry_only']:.1f}, " if "geometry_only" in mean else "")
          + f"best geometric {mean['best_geometric']:.1f}; absolute "
          f"error grew against nominal in "
          f"{sum(y['calibrated'][0] > y['nominal'][0] for y in ys)} of {len(ys)} seeds")
    dom = [r["domain_abs_um"] for r in rs if r.get("domain_abs_um")]
    if dom:
        grew = [r["seed"] for r in rs if r.get("domain_abs_um")
                and r["domain_abs_um"]["calibrated"] > r["domain_abs_um"]["nominal"]]
        print(f"absolute RMS over the validity domain's sampling ({dom[0]['poses']} poses), "
              f"um: nominal {np.mean([d['nominal'] for d in dom]):.1f} -> calibrated "
              f"{np.mean([d['calibrated'] for d in dom]):.1f}; grew in seeds "
              f"{grew or 'none'}")
    rule = [r["rule_held"] for r in rs if r.get("rule_held") is not None]
    if rule:
        print(f"the chosen candidate within one standard error of the best CV error: "
              f"{sum(rule)} of {len(rule)} cases")
    print(f"largest parameter change over the seeds: "
          f"{max(r['largest_change_mm'] for r in rs):.3f} mm, "
          f"{max(r['largest_change_deg'] for r in rs):.4f} deg; "
          f"CPU {np.mean([r['cpu_s'] for r in rs]):.0f} s per case")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--samples", type=int, default=60)
    ap.add_argument("--logs", default="command,motor")
    ap.add_argument("--cell", choices=("project", "variant"), default="project",
                    help="the project's virtual cell or the independent-effects variant")
    ap.add_argument("--json", default=None)
    ap.add_argument("--no-families", action="store_true",
                    help="calibrate the geometry only (no parameter families, issue 22)")
    ap.add_argument("--families", default=None,
                    help="the families tried, comma-separated (default: every family)")
    ap.add_argument("--lost-motion-flank", choices=("superposed", "net"),
                    default="superposed",
                    help="the lost motion's law of a gravity-loaded joint's flank")
    a = ap.parse_args()
    fams = () if a.no_families else (None if a.families is None else
                                     tuple(f for f in a.families.split(",") if f))
    rows = []
    for log in a.logs.split(","):
        for seed in range(1, a.seeds + 1):
            rows.append(run_case(seed, log, a.samples, a.cell, fams, a.lost_motion_flank))
            print(f"seed {seed} {log}: k {rows[-1]['k']}, applied {rows[-1]['applied']}, "
                  f"families {rows[-1]['families'] or 'none'}, "
                  f"{rows[-1]['cpu_s']:.0f} s CPU", flush=True)
    for log in a.logs.split(","):
        _table(rows, log)
    if a.json:
        with open(a.json, "w", encoding="utf-8") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
