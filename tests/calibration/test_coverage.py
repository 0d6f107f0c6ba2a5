"""Issue 9: the reported standard errors of the default fit cover the effective
combinations over repeated measurements of a virtual cell with every effect on (they are
conservative: see the assertion)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

TRIALS = 200
NOISE_MM = 0.35e-3          # the virtual DBB's reading noise (DbbInstrument default)


def _light_cell(seed: int = 4):
    """10 of the Table-4 planes, CCW and CW (one set-up each), 36 readings per circle,
    every non-geometric effect on, no reading noise: the noise-free limit of the cell."""
    import dbbcal
    from dbbcal.calibration.paper import PAPER_CENTRES_MM
    from dbbcal.metrology.ballbar import DbbInstrument
    from dbbcal.simulate.effects import default_effects
    from dbbcal.simulate.experiment import build_campaign
    from dbbcal.simulate.geometric import draw_geometric_errors
    from dbbcal.simulate.instruments import joint_commands, measure_circle, place_centre_ball
    from dbbcal.simulate.motion import CircleMotion, circle_knots
    from dbbcal.simulate.robot import VirtualRobot

    nominal = dbbcal.load_robot("epson-c4-a901")
    errors = draw_geometric_errors(nominal, 0.2, np.radians(0.03),
                                   np.random.default_rng([seed, 1]))
    robot = VirtualRobot(nominal, errors, default_effects(), seed=seed)
    rng_setup = np.random.default_rng([seed, 2])
    runs = []
    rpy = (180.0, 0.0, 0.0)
    for k, c in enumerate(PAPER_CENTRES_MM[::3]):
        name = f"P{3 * k + 1:02d}"
        kn = circle_knots(nominal, c, 150.0, rpy, name=name)
        qt = joint_commands(nominal, c[None], rpy, kn.q[0])[0]
        ball = place_centre_ball(robot, qt, 0.005, rng_setup)
        runs.append((name, c, {d: measure_circle(robot, kn, CircleMotion(tuple(c), 150.0, d,
                                                                        100.0, tool_rpy_deg=rpy),
                                                 ball, DbbInstrument(), None,
                                                 name=f"{name}-{d}", log_joints="command")
                               for d in ("ccw", "cw")}))
    return nominal, errors, build_campaign(runs, nominal, 150.0, "epson-c4-a901", 36, rpy)


def _noisy(camp, rng):
    return replace(camp, circles=[replace(c, data=replace(
        c.data, deviation_mm=c.data.deviation_mm + rng.normal(0.0, NOISE_MM,
                                                              c.data.deviation_mm.shape)))
        for c in camp.circles])


@pytest.mark.slow
def test_effective_combinations_within_two_sigma():
    from dbbcal.calibration.identify import calibrate_campaign

    nominal, errors, camp0 = _light_cell()
    first = calibrate_campaign(_noisy(camp0, np.random.default_rng(0)))
    k = max(first.trust.k_noise, 1)
    eff = calibrate_campaign(camp0, n_combinations=k, gauge=False)   # the effective values
    z_eff = eff.trust.z
    hits = np.zeros(k)
    for t in range(TRIALS):
        res = calibrate_campaign(_noisy(camp0, np.random.default_rng(1000 + t)),
                                 n_combinations=k, gauge=False)
        hits += np.abs(res.trust.z - z_eff) <= 2.0 * res.trust.std_random[:k]
    rates = hits / TRIALS
    # the bias of the effective combinations against the geometric truth (projection of
    # the true errors on the same directions): what no covariance covers
    basis = eff.trust.basis
    dx = nominal.perturbed(errors).params[:24] - nominal.params[:24]
    z_true = basis.v[:, :k].T @ (dx / basis.scale)
    print(f"coverage per combination {np.round(rates, 3).tolist()}; effective - geometric "
          f"truth {np.round(1e3 * (z_eff - z_true), 2).tolist()} um; random std "
          f"{np.round(1e3 * eff.trust.std_random[:k], 3).tolist()} um")
    # never over-confident. Over-covered (measured: 100 % for all three): in one pass the
    # deterministic roughness of the residual (15-30 um between neighbouring readings on
    # this cell, from gear ripple and quantisation) cannot be told from the 0.35 um
    # reading noise, so the data-driven random part is about 50 times the true scatter;
    # repeated circles would measure the floor (docs/method.md)
    assert np.all(rates >= 0.90), rates
