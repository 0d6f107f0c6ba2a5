"""Monte Carlo of a designed campaign: same numbers whatever the workers, CPU per draw."""

from __future__ import annotations

import pytest

import dbbcal
from dbbcal.calibration.design import design_campaign
from dbbcal.calibration.design_candidates import DEFAULT_TOOLS_DEG, DesignOptions
from dbbcal.simulate.design_mc import (
    MCConfig,
    held_out_poses,
    plan_of_design,
    run_monte_carlo,
    summarise,
)


@pytest.fixture(scope="module")
def setting():
    model = dbbcal.load_robot("epson-c4-a901")
    opts = DesignOptions(pivot_grid=(2, 2, 2), step_deg=10.0, max_circles=6, max_setups=2,
                         tools_deg=DEFAULT_TOOLS_DEG[:1] + DEFAULT_TOOLS_DEG[4:],
                         validation_points=20)
    res = design_campaign(model, opts, robot_ref="epson-c4-a901", program_step_deg=5.0)
    held = held_out_poses(model, opts.volume, seed=0, n_tilted=20, n_vertical_centres=1)
    return model, plan_of_design(res), held


def _numbers(draws):
    return [(d["draw"], d["rank"], d["scores"]) for d in draws]


def test_same_numbers_with_1_and_2_workers_and_a_local_cluster(setting):
    distributed = pytest.importorskip("dask.distributed")
    model, plan, held = setting
    cfg = MCConfig(draws=3, seed=5, oracle=False, readings_per_deg=0.1)
    one = run_monte_carlo(model, plan, held, cfg, workers=1)
    two = run_monte_carlo(model, plan, held, cfg, workers=2)
    assert _numbers(one) == _numbers(two)                 # bitwise: floats compared with ==
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        dask = run_monte_carlo(model, plan, held, cfg, client=client)
    assert _numbers(one) == _numbers(dask)
    # different draws differ, and a different seed gives different robots
    assert one[0]["scores"] != one[1]["scores"]
    other = run_monte_carlo(model, plan, held, MCConfig(draws=1, seed=6, oracle=False,
                                                        readings_per_deg=0.1), workers=1)
    assert other[0]["scores"] != one[0]["scores"]


def test_one_draw_costs_at_most_3_s_and_calibration_helps(setting):
    model, plan, held = setting
    draws = run_monte_carlo(model, plan, held, MCConfig(draws=1, seed=1), workers=1)
    s = summarise(draws)
    assert s["cpu_s_per_draw"]["max"] <= 3.0
    for cls in ("tilted", "vertical"):
        assert s["calibrated"][cls]["rigid_mean_mm"] < s["nominal"][cls]["rigid_mean_mm"]
        # the oracle (no effects, no noise) fits every combination: far better
        assert s["oracle"][cls]["rigid_mean_mm"] < 0.1 * s["nominal"][cls]["rigid_mean_mm"]


def test_laser_tracker_reference(setting):
    model, plan, held = setting
    d = run_monte_carlo(model, plan, held, MCConfig(draws=1, seed=2, oracle=False,
                                                    tracker=True), workers=1)[0]
    assert d["tracker_rank"] >= 1
    for cls in ("tilted", "vertical"):
        assert d["scores"]["tracker"][cls][1] < d["scores"]["nominal"][cls][1]
