"""The ranked diagnostics on the virtual cell: a circle with only one effect names that
effect first, and a cell with all of them names each, per circle and per set-up, in the
order of their true sizes.

The cell: the EPSON C4-A901 preset without geometric errors, the paper's circle P01
(centre 35, 571, 120 mm, 150 mm bar, 100 mm/s), the controller logging its motor angles,
the 1 kHz record kept every 10th sample (943 readings), the bar's noise (0.35 um, seeded).
An effect's **true size** is the RMS of the radial deviation of a circle with only that
effect (only that joint's, for a joint-level effect), the centre offset removed (the
set-up, which the diagnosis fits as a nuisance).

Tolerances and why:

* an effect the cell was not given may explain, beyond all the others, up to
  :data:`ABSENT_UM` (1.5 um, four times the bar's noise): a stationary joint's play, for
  one, is a static offset the circle's static terms take (0.8 um of squareness with the
  default backlash), the effects' second-order parts are a static shape (1.2 um with all
  of them), and a term that shares a given effect's signature takes part of it;
* the fit leaves at most 0.6 um (0.8 with every effect), or 10 % of the deviation;
* sizes are ordered where the true sizes differ by at least :data:`ORDER_RATIO` (1.5x):
  joints whose angles move together (2, 3 and 5 on this horizontal circle with the tool
  vertical) share their signatures, and the diagnosis splits what they share to within
  about 30 % (measured: 2.0 and 1.6 um of cyclic error on joints 2 and 5, true 2.4 and
  1.7 um);
* a found size is within :data:`SIZE_TOL` (35 %) of the true size, for the same reason,
  or :data:`SIZE_FLOOR_UM` (1 um: what the fit with every effect leaves, 0.8-1.2 um).

Reversal spikes are not an effect of ``simulate/effects.py``: this module adds one in its
own form (friction: after each reversal the joint lags by a_j exp(-dt / 40 ms), in time,
not in bar travel as the diagnosis models it). Squareness is not an effect a serial robot
has either: it is given by shearing the tool-ball positions in the circle plane before the
bar reads them. The radius error is a bar 10 um longer than the commanded circle.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import dbbcal
from dbbcal.metrology.ballbar import DbbInstrument, dbb_readings
from dbbcal.simulate.effects import ARCMIN, default_effects
from dbbcal.simulate.instruments import measure_circle, place_centre_ball
from dbbcal.simulate.motion import CircleMotion, circle_knots
from dbbcal.simulate.robot import JointResponse, VirtualRobot
from dbbcal.workflow.circle_diagnostics import rank_runs, run_signals

CENTRE = np.array([35.0, 571.0, 120.0])
L = 150.0
DECIMATE = 10
ABSENT_UM = 1.5
ORDER_RATIO = 1.5
SIZE_TOL = 0.35
SIZE_FLOOR_UM = 1.0
SPIKE_AMPLITUDE_ARCMIN = (0.5, 0.3, 0.8, 0.0, 0.0, 0.0)
SPIKE_TAU_S = 0.08
SHEAR_RAD = 2e-4                     # 41 arcsec: 15 um of sin 2t on a 150 mm bar
BAR_ERROR_MM = 0.010


@pytest.fixture(scope="module")
def nominal():
    return dbbcal.load_robot("epson-c4-a901")


@pytest.fixture(scope="module")
def knots(nominal):
    return circle_knots(nominal, CENTRE, L)


class FrictionRobot(VirtualRobot):
    """A virtual robot whose joints stick after each reversal (module docstring)."""

    spikes_arcmin: tuple = (0.0,) * 6

    def respond(self, times_s, q_cmd, rows=None) -> JointResponse:
        full = super().respond(times_s, q_cmd)
        t = np.asarray(times_s, float)
        out = full.output.copy()
        for j, a in enumerate(self.spikes_arcmin):
            if a == 0:
                continue
            sgn = np.sign(np.diff(full.motor[:, j]))
            for i in range(1, sgn.size):   # carried over flat steps (quantisation)
                if sgn[i] == 0:
                    sgn[i] = sgn[i - 1]
            turns = np.flatnonzero((sgn[1:] != sgn[:-1]) & (sgn[:-1] != 0)) + 1
            for i in turns:
                after = np.arange(t.size) > i
                out[after, j] -= sgn[i] * a * ARCMIN * np.exp(-(t[after] - t[i]) / SPIKE_TAU_S)
        sel = slice(None) if rows is None else rows
        return JointResponse(full.motor[sel], out[sel], self.true.fk_positions(out[sel]))


def _effects(given: set, joint=None):
    """The cell's effects: the named ones of simulate/effects.py, on the joints ``joint``
    (0-based, an int or a tuple) only if given."""
    e = default_effects()
    names = [n for n in ("backlash", "servo_lag", "transmission") if n in given]
    e = e.only(*names, "quantisation")
    e = replace(e, transmission=replace(e.transmission, harmonics=("2N",),
                                        amplitudes_arcmin=(0.08,)))
    if joint is not None:
        keep = np.zeros(6, bool)
        keep[list(np.atleast_1d(joint))] = True
        e = replace(e, backlash=replace(e.backlash, width_arcmin=tuple(
            np.where(keep, e.backlash.width_arcmin, 0.0))),
            transmission=replace(e.transmission, amplitudes_arcmin=np.where(
                keep, 0.08, 0.0)[:, None]),
            servo_lag=replace(e.servo_lag, tau_s=tuple(
                np.where(keep, e.servo_lag.tau_s, 0.008))))
    return e


def _run(nominal, knots, given: set, direction: str, joint=None, seed=0):
    robot = FrictionRobot(nominal, {}, _effects(given, joint), seed=0)
    if "spikes" in given:
        spikes = np.array(SPIKE_AMPLITUDE_ARCMIN)
        if joint is not None:
            spikes = np.where(np.isin(np.arange(6), np.atleast_1d(joint)), spikes, 0.0)
        robot.spikes_arcmin = tuple(spikes)
    ball = place_centre_ball(robot, knots.q_centre, 0.0, None)
    radius = L + (BAR_ERROR_MM if "radius" in given else 0.0)
    motion = CircleMotion(tuple(CENTRE), radius, direction, 100.0)
    rng = np.random.default_rng([seed, direction == "cw"])
    run = measure_circle(robot, knots, motion, ball, DbbInstrument(), rng, decimate=DECIMATE,
                         log_joints="motor")
    data = run.data
    dev = data.deviation_mm
    if "squareness" in given:  # the positions sheared in the plane, then read by the bar
        p = data.xyz_mm - ball
        p[:, 0] += SHEAR_RAD * p[:, 1]
        dev = dbb_readings(p + ball, ball, radius, DbbInstrument(), rng)
    return run_signals(np.radians(data.angle_deg), radius + dev, radius, time_s=data.time_s,
                       joints_rad=np.radians(data.joints_deg), model=nominal, plane="xy",
                       name=f"{direction}")


def _size_um(sig) -> float:
    t, d = sig.angle_rad, sig.deviation_mm
    a = np.column_stack([np.ones_like(t), np.cos(t), np.sin(t)])
    x, *_ = np.linalg.lstsq(a, d, rcond=None)
    return float(np.sqrt(np.mean((d - a[:, 1:] @ x[1:]) ** 2))) * 1e3


KIND = {"lost_motion": "backlash", "cyclic": "transmission", "spikes": "spikes",
        "servo": "servo_lag", "radius": "radius", "squareness": "squareness"}
JOINT_EFFECTS = ("backlash", "transmission", "spikes")
MOVING = (0, 1, 2, 4)   # joints 4 and 6 do not move the ball on this circle


def _truth(nominal, knots, given: set, directions) -> dict[str, float]:
    """True size per item key (module docstring), for the runs of ``directions``."""
    out = {}
    for effect in given:
        if effect in JOINT_EFFECTS:
            prefix = {v: k for k, v in KIND.items()}[effect]
            for j in MOVING:
                sizes = [_size_um(_run(nominal, knots, {effect}, d, joint=j)) for d in directions]
                out[f"{prefix}:{j + 1}"] = float(np.sqrt(np.mean(np.square(sizes))))
        else:
            sizes = [_size_um(_run(nominal, knots, {effect}, d)) for d in directions]
            out[{"servo_lag": "servo"}.get(effect, effect)] = float(
                np.sqrt(np.mean(np.square(sizes))))
    return out


def _grouped(ranking, truth: dict[str, float], size) -> dict[str, float]:
    """The truth with the joints of each group item of ``ranking`` together (a group's
    true size measured with the effect on its joints only, ``size(prefix, joints)``)."""
    out = dict(truth)
    for it in ranking.found:
        if it.joints:
            prefix = it.key.split(":")[0]
            for j in it.joints:
                out.pop(f"{prefix}:{j}", None)
            out[it.key] = size(prefix, tuple(j - 1 for j in it.joints))
    return out


def _check(ranking, truth: dict[str, float], given: set, noise_um: float = 0.6) -> None:
    found = {it.key: it.rms_um for it in ranking.found}
    expected = {k: v for k, v in truth.items() if v > 2 * ABSENT_UM}
    missing = sorted(set(expected) - set(found))
    assert not missing, f"not named: {missing}; list {found}"
    for k, v in expected.items():
        assert abs(found[k] - v) <= SIZE_TOL * v + SIZE_FLOOR_UM, (k, found[k], v)
    for a in expected:
        for b in expected:
            if truth[a] >= ORDER_RATIO * truth[b]:
                assert found[a] > found[b], f"{a} ({found[a]:.2f}) should rank above {b}"
    others = {it.key: it.unique_rms_um for it in ranking.found
              if KIND.get(it.key.split(":")[0]) not in given}
    assert all(v < ABSENT_UM for v in others.values()), f"effects not given: {others}"
    assert ranking.residual_rms_um < max(noise_um, 0.1 * ranking.deviation_rms_um)


def _sizer(nominal, knots, directions):
    def size(prefix, joints):
        effect = KIND[prefix]
        sizes = [_size_um(_run(nominal, knots, {effect}, d, joint=joints)) for d in directions]
        return float(np.sqrt(np.mean(np.square(sizes))))

    return size


def _verify(nominal, knots, runs, given, directions, noise_um=0.6, truth=None):
    ranking = rank_runs(runs)
    truth = _truth(nominal, knots, given, directions) if truth is None else truth
    _check(ranking, _grouped(ranking, truth, _sizer(nominal, knots, directions)), given,
           noise_um)
    return ranking


@pytest.mark.parametrize("effect", ["backlash", "transmission", "spikes", "radius",
                                    "squareness"])
def test_each_effect_alone_is_named_first_per_circle_and_per_setup(nominal, knots, effect):
    ccw, cw = (_run(nominal, knots, {effect}, d) for d in ("ccw", "cw"))
    one = _verify(nominal, knots, [ccw], {effect}, ["ccw"])
    _verify(nominal, knots, [ccw, cw], {effect}, ["ccw", "cw"])
    assert KIND[one.found[0].key.split(":")[0]] == effect


def test_servo_mismatch_needs_both_directions(nominal, knots):
    ccw, cw = (_run(nominal, knots, {"servo_lag"}, d) for d in ("ccw", "cw"))
    one = rank_runs([ccw])
    assert ("servo mismatch", "needs the CCW and CW runs of the set-up: in one direction a "
            "joint's lag reads as a static error") in one.not_determined
    pair = rank_runs([ccw, cw])
    assert pair.found[0].key == "servo"
    # the lags relative to their mean, of the joints that move the ball (joint 6 turns
    # about the tool axis, joint 4 not at all): 8.0, 8.3, 7.7, 8.2 ms
    tau = np.array([8.0, 8.3, 7.7, 8.2])
    lags = [v[1] for v in pair.found[0].values]
    np.testing.assert_allclose(lags, tau - tau.mean(), atol=0.2)
    # the rest of the servo's effect is the radius a common lag takes (second order)
    assert pair.item("radius").rms_um == pytest.approx(1.9, abs=0.3)


ALL = {"backlash", "transmission", "spikes", "radius", "squareness"}


def test_all_effects_together_per_circle(nominal, knots):
    """Every effect but the servo lag (which one direction reads as squareness and static
    shape, see the test above) on one circle: each is named, in the order of its size."""
    for d in ("ccw", "cw"):
        _verify(nominal, knots, [_run(nominal, knots, ALL, d)], ALL, [d], noise_um=0.8)


def test_all_effects_together_per_setup(nominal, knots):
    given = ALL | {"servo_lag"}
    runs = [_run(nominal, knots, given, d) for d in ("ccw", "cw")]
    truth = _truth(nominal, knots, given, ["ccw", "cw"])
    # the common lag shortens the reading too (the bar error does as well: they add)
    servo = [_run(nominal, knots, {"servo_lag"}, d) for d in ("ccw", "cw")]
    truth["radius"] += abs(float(np.mean([s.deviation_mm.mean() for s in servo]))) * 1e3
    _verify(nominal, knots, runs, given, ["ccw", "cw"], noise_um=0.8, truth=truth)


@pytest.mark.parametrize(("per_turn", "stride"), [(60, 1), (360, 1), (720, 1), (1000, 2),
                                                   (9400, 26)])
def test_dense_circles_are_diagnosed_at_about_one_reading_per_degree(per_turn, stride):
    """Only circles denser than 2 readings per degree are thinned, to about one per degree
    (full-rate data at 1 kHz: about 26 per degree); a turn in either direction alike."""
    from dbbcal.workflow.setup_diagnostics import thinning_stride

    t = np.linspace(-np.pi / 2, 1.5 * np.pi, per_turn, endpoint=False)
    assert thinning_stride(t) == stride
    assert thinning_stride(t[::-1]) == stride
    assert thinning_stride(np.zeros(5)) == 1
