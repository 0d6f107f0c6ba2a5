"""Monte Carlo of a designed campaign: the default identification (fail-closed), same
numbers whatever the workers, CPU per draw."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import dbbcal
from dbbcal.design.candidates import DEFAULT_TOOLS_DEG, DesignOptions
from dbbcal.design.plan import design_campaign
from dbbcal.simulate.design_monte_carlo import (
    MCConfig,
    _roundness,
    held_out_poses,
    plan_of_design,
    run_monte_carlo,
    summarise,
)

pytestmark = pytest.mark.xdist_group("simulate-design_mc")
"""Keeps this module on one xdist worker: its ``setting`` fixture is built once."""


@pytest.fixture(scope="module")
def setting():
    model = dbbcal.load_robot("epson-c4-a901")
    # 3 pivots: the fewest with which calibrate's leave-one-set-up-out can apply a change
    opts = DesignOptions(pivot_grid=(2, 2, 2), step_deg=10.0, max_circles=6, max_setups=3,
                         tools_deg=DEFAULT_TOOLS_DEG[:1] + DEFAULT_TOOLS_DEG[4:],
                         validation_points=20)
    res = design_campaign(model, opts, robot_ref="epson-c4-a901", program_step_deg=5.0)
    held = held_out_poses(model, opts.volume, seed=0, n_tilted=20, n_vertical_centres=1)
    return model, plan_of_design(res), held


def _numbers(draws):
    return [(d["draw"], d["rank"], d["fitted"], d["applied"], d["scores"]) for d in draws]


def test_same_numbers_with_1_and_2_workers_and_a_local_cluster(setting):
    """Every draw depends on its index and the seed only, whatever process runs it: the
    same numbers, bit for bit, in this process, on 2 local workers and on a Dask cluster
    (by client and by address), and different numbers for another draw or seed.

    Each draw is the whole draw (simulation, the default identification with its
    cross-validated selection, fail-closed verdict and scores), with one calibration
    option: ``families=()``, the geometry only, as ``--families none``. What this test
    guards is the draw's plumbing: a draw that reads anything but its task (a shared
    generator, state an earlier draw left in the same worker, options lost on the way to
    a worker) differs already without the families' trials, which would add about half
    of each draw's CPU to every run here. The option travels with the configuration to
    the workers, so its transport is checked too."""
    distributed = pytest.importorskip("dask.distributed")
    model, plan, held = setting
    # 2 draws: with 2 workers each runs one (the split is exercised), and the two draws'
    # scores must differ (draws are told apart); a third draw adds no new case
    cfg = MCConfig(draws=2, seed=5, oracle=False, readings_per_deg=0.1,
                   calibrate_options={"families": ()})
    one = run_monte_carlo(model, plan, held, cfg, workers=1)
    two = run_monte_carlo(model, plan, held, cfg, workers=2)
    assert _numbers(one) == _numbers(two)                 # bitwise: floats compared with ==
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            dask = run_monte_carlo(model, plan, held, cfg, client=client)
        # what --scheduler ADDRESS does: a client of its own on the address (one draw:
        # the split over the cluster's workers is the client's, checked above; each draw
        # depends on its index only, so it is draw 0 of the others)
        by_address = run_monte_carlo(model, plan, held, replace(cfg, draws=1),
                                     scheduler=cluster.scheduler_address)
    assert _numbers(one) == _numbers(dask)
    assert _numbers(by_address) == _numbers(one)[:1]
    # different draws differ, and a different seed gives different robots
    assert one[0]["scores"] != one[1]["scores"]
    other = run_monte_carlo(model, plan, held, replace(cfg, draws=1, seed=6), workers=1)
    assert other[0]["scores"] != one[0]["scores"]


def test_one_draw_reports_its_cpu_and_calibration_helps(setting):
    """One draw with the oracle (the default), geometric errors only: its CPU is measured
    and reported, and the calibration and the oracle beat the nominal model.

    The CPU figure is the same measurement of the whole draw (simulate, identify, score,
    with the oracle's second calibration) whatever effects the cell has on, so the draw
    that checks the scores also checks it; the draws with every effect on are those of
    the other tests of this module (and of tests/design/test_plan.py, oracle included)."""
    model, plan, held = setting
    assert len({c.geometry["setup"] for c in plan}) == 3
    # geometric errors only: the default rule fits combinations (no more than the
    # structural rank), the cross-validation applies them, and the held-out error drops
    draws = run_monte_carlo(model, plan, held, MCConfig(draws=1, seed=1, effects=False),
                            workers=1)
    s = summarise(draws)
    # the CPU of the draw is measured and reported; its budget is the benchmark's
    # (benchmarks/design.py), not a test's
    assert 0.0 < s["cpu_s_per_draw"]["max"] < float("inf")
    assert s["not_applied"] == {"calibrated": 0, "oracle": 0}
    assert 0 < draws[0]["fitted"] <= draws[0]["rank"]
    for cls in ("tilted", "vertical"):
        # this small plan (6 circles) keeps 8 of its combinations (seed 1): a held-out
        # error of a fifth to a quarter of the nominal's
        assert s["calibrated"][cls]["rigid_mean_mm"] < 0.5 * s["nominal"][cls]["rigid_mean_mm"]
        # the oracle (no effects, no noise) fits every combination: far better
        assert s["oracle"][cls]["rigid_mean_mm"] < 0.1 * s["nominal"][cls]["rigid_mean_mm"]


def test_laser_tracker_reference(setting):
    model, plan, held = setting
    d = run_monte_carlo(model, plan, held, MCConfig(draws=1, seed=2, oracle=False,
                                                    tracker=True), workers=1)[0]
    assert d["tracker_rank"] >= 1
    for cls in ("tilted", "vertical"):
        assert d["scores"]["tracker"][cls][1] < d["scores"]["nominal"][cls][1]


def test_not_applied_draws_count_as_nominal(setting):
    """Fail-closed: one circle run both ways with 8 readings each cannot be cut into the 8
    folds calibrate's rule needs, so nothing is applied: the draw is scored as the
    nominal model, and counted."""
    model, plan, held = setting
    one = plan[:2]                                   # S1-C1 and its reverse run
    assert one[0].geometry["setup"] == one[1].geometry["setup"]
    draws = run_monte_carlo(model, one, held, MCConfig(draws=1, seed=1, oracle=False,
                                                       readings_per_deg=0.01), workers=1)
    d = draws[0]
    assert d["applied"] == {"calibrated": False} and d["fitted"] == 0
    assert "the rule needs 8" in d["why_not"]["calibrated"]
    assert d["scores"]["calibrated"] == d["scores"]["nominal"]
    s = summarise(draws)
    assert s["not_applied"] == {"calibrated": 1} and s["fitted"] == {0: 1}
    assert s["calibrated"] == s["nominal"]


def test_roundness_of_the_compensated_vertical_circles(setting):
    """Model == truth: the compensated path is the commanded circle, roundness ~0; an
    injected radial ellipse on one circle gives its LSC roundness, computed here by the
    linearised (limacon) least-squares circle, independently of dbbcal's fit."""
    model, _, held = setting
    q = held["vertical"]
    assert len(held.circles) == 2 and held.circles[-1].rows.stop == len(q)
    p_nom = model.fk_positions(q)
    for c in held.circles:
        # the segmentation: the rows are the nominal joints of the commanded points
        assert np.abs(p_nom[c.rows] - c.points_mm).max() < 1e-6
    rng = np.random.default_rng(3)
    p_true = p_nom + rng.normal(scale=0.2, size=p_nom.shape)
    assert _roundness(p_true, p_true, held.circles) < 1e-9     # fit round-off, 150 mm
    # ellipse of 4 um amplitude along the radius of circle 0, plus a rigid offset of
    # 30 um (in and out of the plane; neither changes the roundness); circle 1 exact
    c = held.circles[0]
    d = c.points_mm - c.centre_mm
    theta = np.arctan2(d @ c.frame[1], d @ c.frame[0])
    radial = d / np.linalg.norm(d, axis=1)[:, None]
    err = np.zeros_like(p_nom)
    err[c.rows] = 0.004 * np.cos(2 * theta)[:, None] * radial + [0.03, -0.02, 0.03]
    r = 150.0 + 0.004 * np.cos(2 * theta)
    design = np.column_stack([np.ones_like(theta), np.cos(theta), np.sin(theta)])
    res = r - design @ np.linalg.lstsq(design, r, rcond=None)[0]
    expected = (res.max() - res.min()) / 2                  # mean over the two circles
    got = _roundness(p_nom, p_nom + err, held.circles)
    # the limacon drops terms of (4 um)^2 / 150 mm and (30 um)^2 / 150 mm ~ 1e-8 mm
    # a 220 deg arc sees 3.6 of the ellipse's 8 um peak-to-valley (lsc takes some up)
    assert abs(got - expected) < 1e-7 and expected > 0.0015


def test_first_order_roundness_is_close_to_exact_compensation(setting):
    """The score's first-order path (commanded + p_true(q) - p_model(q)) against the
    exact one: the model's IK of the commanded poses q', the robot at p_true(q')."""
    from dbbcal.compensation.family_correction import compensate_poses_with_families
    from dbbcal.kinematics.circle_paths import tool_poses
    from dbbcal.kinematics.ik import solve_ik_detailed
    from dbbcal.simulate.design_monte_carlo import _applied_model, _calibrate
    from dbbcal.simulate.designed import DesignedCellConfig
    from dbbcal.simulate.effects import default_effects
    from dbbcal.simulate.held_out import static_positions

    model, plan, held = setting
    robot, cal, _, _ = _calibrate(model, plan, DesignedCellConfig(
        seed=1, effects=default_effects(), readings_per_deg=0.1), {})
    q = held["vertical"]
    pts = np.vstack([c.points_mm for c in held.circles])
    poses = tool_poses(pts, np.radians([180.0, 0.0, 0.0]))
    applied = _applied_model(model, cal)[0]
    assert getattr(applied, "families", ())          # this draw accepts families
    for m in (applied, model):
        if getattr(m, "families", ()):
            # the exact compensation with the families, each pose approached as the cell
            # approaches its static poses
            ctx = robot.static_approach(q.shape[0])
            r = compensate_poses_with_families(m, poses, q, context=ctx)
            assert r.ok.all()
            exact_model = m.fk_positions(r.q, ctx)
        else:
            r = solve_ik_detailed(m, poses, q, restarts=0)
            assert r.converged.all()
            exact_model = m.fk_positions(r.q)
        first = _roundness(static_positions(m, robot, q), robot.static_position(q),
                           held.circles)
        exact = _roundness(exact_model, robot.static_position(r.q), held.circles)
        # second order: the error field evaluated a correction (< 1 mm) off; with the
        # transmission error, periodic in the motor angle, 1.3 % here (0.8 of 59 um)
        assert abs(first - exact) < 0.03 * first + 1e-4


def test_variant_cell_draw_with_the_held_out_yardstick(setting):
    """``cell="variant"`` runs the draw on the independent-effects cell, and a yardstick
    on the held-out poses scores every model beside the robot's best geometric model."""
    from dbbcal.simulate.design_monte_carlo import HeldOutPoses
    from dbbcal.simulate.held_out import yardstick_poses

    model, plan, held = setting
    from dbbcal.design.setup_geometry import default_volume

    ys = yardstick_poses(model, default_volume(model, 0.0), seed=0, n_held=20, n_fit=60)
    with_ys = HeldOutPoses(dict(held), held.circles, ys)
    cfg = MCConfig(draws=1, seed=1, oracle=False, tracker=True, cell="variant",
                   readings_per_deg=0.1)
    draws = run_monte_carlo(model, plan, with_ys, cfg, workers=1)
    y = draws[0]["yardstick"]
    assert set(y["scores"]) == {"nominal", "calibrated", "tracker", "best_geometric"}
    assert y["best_rank"] == 25                  # EPSON, ball on the flange axis: 25 of 36
    best = y["scores"]["best_geometric"][1]
    # the variant's effects are not geometric: the best model leaves micrometres, and it
    # is the best of all after a rigid fit
    assert 0.005 < best < min(y["scores"][m][1] for m in ("nominal", "calibrated",
                                                          "tracker"))
    s = summarise(draws)
    assert s["yardstick"]["per_draw"][0]["best_geometric"] == list(y["scores"]
                                                                   ["best_geometric"])
    # the project's cell gives other robots' readings: the cells differ (the nominal
    # model's score depends on the cell's robot, not on its calibration: the geometry
    # alone is identified there, half a draw's CPU)
    proj = run_monte_carlo(model, plan, with_ys, MCConfig(
        draws=1, seed=1, oracle=False, readings_per_deg=0.1,
        calibrate_options={"families": ()}), workers=1)
    assert proj[0]["yardstick"]["scores"]["nominal"] != y["scores"]["nominal"]
    with pytest.raises(dbbcal.errors.InputError, match="cell"):
        run_monte_carlo(model, plan, held, MCConfig(draws=1, cell="other"), workers=1)
