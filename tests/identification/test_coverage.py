"""Issue 9: the reported random standard errors of the default fit cover the effective
combinations over repeated measurements of a virtual cell with every effect on: in
90-98 % of the trials when the campaign runs every circle twice (the noise is measured
from the repeats), and conservatively (an upper bound, 100 %) from one pass.

Slow: two measured cells, 200 trials of the repeated campaign and 50 of the one-pass
campaign. 50 suffice there: its reported sigma is an upper bound, more than ten times the
scatter, so its coverage is 100 % (the test fails from 6 misses in 50), and 50 trials
give the scatter to about 10 %, far from the factor of 10 the test asks for; a sigma
that is not an upper bound (the bug guarded: 2 sigma covering 95 % or less) fails both
checks at 50 trials as at 200."""

from __future__ import annotations

import functools
from dataclasses import replace

import numpy as np
import pytest

TRIALS = int(__import__("os").environ.get("DBBCAL_COVERAGE_TRIALS", 200))
"""Trials of the repeated campaign (its coverage must lie in 90-98 %)."""
ONE_PASS_TRIALS = int(__import__("os").environ.get("DBBCAL_COVERAGE_TRIALS", 50))
"""Trials of the one-pass campaign (its coverage must be at least 90 %)."""
pytestmark = pytest.mark.xdist_group("identification-coverage")
"""Keeps this module on one xdist worker: its two cells (``_cells``) are built once."""
NOISE_MM = 0.35e-3          # the virtual DBB's reading noise (DbbInstrument default)


def _light_cell(seed: int = 4, repeats: int = 1, samples: int = 36):
    """10 of the Table-4 planes, CCW and CW (one set-up each), ``samples`` (36) readings
    per circle, every non-geometric effect on, no reading noise: the noise-free limit of
    the cell. ``repeats=2`` measures every circle a second time (``NAME-ccw-r2``, ...), the
    same program on the same set-up."""
    import dbbcal
    from dbbcal.campaign.paper_campaign import PAPER_CENTRES_MM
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
    ball_of = {}
    rpy = (180.0, 0.0, 0.0)
    for k, c in enumerate(PAPER_CENTRES_MM[::3]):
        name = f"P{3 * k + 1:02d}"
        kn = circle_knots(nominal, c, 150.0, rpy, name=name)
        qt = joint_commands(nominal, c[None], rpy, kn.q[0])[0]
        ball = place_centre_ball(robot, qt, 0.005, rng_setup)
        ball_of[name] = ball
        runs.append((name, c, {d: measure_circle(robot, kn, CircleMotion(tuple(c), 150.0, d,
                                                                        100.0, tool_rpy_deg=rpy),
                                                 ball, DbbInstrument(), None,
                                                 name=f"{name}-{d}", log_joints="command")
                               for d in ("ccw", "cw")}))
    camp = build_campaign(runs, nominal, 150.0, "epson-c4-a901", samples, rpy)
    if repeats == 2:                        # the same programs run again, set-up untouched
        again = build_campaign([(n, c, {d: measure_circle(
            robot, circle_knots(nominal, c, 150.0, rpy, name=n),
            CircleMotion(tuple(c), 150.0, d, 100.0, tool_rpy_deg=rpy), ball_of[n],
            DbbInstrument(), None, name=f"{n}-{d}-r2", log_joints="command")
            for d in ("ccw", "cw")}) for n, c, _ in runs], nominal, 150.0, "epson-c4-a901",
            samples, rpy)
        camp = replace(camp, circles=camp.circles + [replace(x, name=x.name + "-r2")
                                                     for x in again.circles])
    return nominal, errors, camp


def _noisy(camp, rng):
    return replace(camp, circles=[replace(c, data=replace(
        c.data, deviation_mm=c.data.deviation_mm + rng.normal(0.0, NOISE_MM,
                                                              c.data.deviation_mm.shape)))
        for c in camp.circles])


def _coverage(camp0, k, trials):
    """Coverage of the effective combinations (the noise-free fit of ``camp0`` with k
    combinations) by 2 reported random sigma over ``trials`` draws of the reading noise;
    also the empirical scatter of the estimates and the mean reported sigma (mm)."""
    from dbbcal.identification.identify import calibrate_campaign

    eff = calibrate_campaign(camp0, n_combinations=k, gauge=False)
    z_eff = eff.combination_fit.z
    hits = np.zeros(k)
    zs, sig = [], []
    for t in range(trials):
        res = calibrate_campaign(_noisy(camp0, np.random.default_rng(1000 + t)),
                                 n_combinations=k, gauge=False)
        hits += np.abs(res.combination_fit.z - z_eff) <= 2.0 * res.combination_fit.std_random[:k]
        zs.append(res.combination_fit.z)
        sig.append(res.combination_fit.std_random[:k])
    return (eff, hits / trials, np.std(zs, axis=0, ddof=1), np.mean(sig, axis=0),
            res.combination_fit.random_error)


@functools.cache
def _cells():
    """The one-pass and the repeated cell, the number k of combinations the noise rule
    keeps on the one-pass cell, and what the geometric truth makes of them."""
    from dbbcal.identification.identify import calibrate_campaign

    nominal, errors, camp1 = _light_cell()
    _, _, camp2 = _light_cell(repeats=2)
    first = calibrate_campaign(_noisy(camp1, np.random.default_rng(0)))
    k = max(first.combination_fit.k_noise, 1)
    return nominal, errors, camp1, camp2, k


def _um(a):
    return np.round(1e3 * np.asarray(a), 3).tolist()


def _z_true(eff, nominal, errors, k):
    """The projection of the true errors on the effective combinations' directions: the
    bias of the effective combinations against it is what no covariance covers."""
    basis = eff.combination_fit.basis
    dx = nominal.perturbed(errors).params[:24] - nominal.params[:24]
    return basis.v[:, :k].T @ (dx / basis.scale)


@pytest.mark.slow
def test_effective_combinations_within_two_sigma_with_repeated_circles():
    nominal, errors, _, camp2, k = _cells()
    eff, rates, spread, sig, info = _coverage(camp2, k, TRIALS)
    assert info["source"] == "repeats"
    print(f"\nrepeated circles: coverage per combination {np.round(rates, 3).tolist()}; "
          f"scatter of the estimates {_um(spread)} um; mean reported random std {_um(sig)} "
          f"um; measured noise {1e3 * info['repeats']['sigma_mm']:.4g} um (true "
          f"{1e3 * NOISE_MM:g}); effective - geometric truth "
          f"{_um(eff.combination_fit.z - _z_true(eff, nominal, errors, k))} um; "
          f"std_cluster {_um(np.sqrt(np.diag(eff.combination_fit.covariance)))} um")
    assert np.all((rates >= 0.90) & (rates <= 0.98)), rates
    # the repeats' noise is the reading noise (0.35 um): 7200 successive differences
    # give it to about 1 %
    assert info["repeats"]["sigma_mm"] == pytest.approx(NOISE_MM, rel=0.05)


@pytest.mark.slow
def test_effective_combinations_within_two_sigma_from_one_pass():
    nominal, errors, camp1, _, k = _cells()
    eff1, rates1, spread1, sig1, info1 = _coverage(camp1, k, ONE_PASS_TRIALS)
    assert info1["source"] == "successive-differences"
    print(f"\none pass: coverage {np.round(rates1, 3).tolist()}; scatter {_um(spread1)} um; "
          f"reported (upper bound) {_um(sig1)} um; effective - geometric truth "
          f"{_um(eff1.combination_fit.z - _z_true(eff1, nominal, errors, k))} um")
    # one pass: an upper bound (the pose-repeatable roughness counted as noise), never
    # over-confident
    assert np.all(rates1 >= 0.90), rates1
    assert np.all(sig1 > 10 * spread1)
