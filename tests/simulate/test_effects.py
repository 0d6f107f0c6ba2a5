"""Each non-geometric effect does what docs/virtual-cell.md says, and nothing when off."""

import numpy as np
import pytest

import dbbcal
from dbbcal.simulate.effects import (
    ARCMIN,
    Backlash,
    Compliance,
    EncoderQuantisation,
    ServoLag,
    TransmissionError,
    default_effects,
    gravity_torques,
    play_operator,
)
from dbbcal.simulate.motion import seed_joints
from dbbcal.simulate.robot import VirtualRobot


@pytest.fixture(scope="module")
def epson():
    return dbbcal.load_robot("epson-c4-a901")


def test_play_operator_trails_by_half_width_after_a_reversal():
    x = np.r_[np.linspace(0, 1, 101), np.linspace(1, 0, 101)[1:]]
    y = play_operator(x, 0.2, initial_direction=1)
    # moving up, fully engaged: y = x - 0.1
    np.testing.assert_allclose(y[:101], x[:101] - 0.1, atol=1e-15)
    # after the reversal the output stays put for 0.2 of input motion ...
    down = y[101:]
    still = x[101:] > 1 - 0.2
    np.testing.assert_allclose(down[still], 0.9, atol=1e-15)
    # ... then trails by 0.1 on the other side
    np.testing.assert_allclose(down[~still], x[101:][~still] + 0.1, atol=1e-15)


def test_play_operator_flat_input_and_zero_width():
    x = np.array([0.0, 0.0, 0.5, 0.5, 0.2])
    np.testing.assert_array_equal(play_operator(x, 0.0), x)
    y = play_operator(x, 0.2, initial_direction=-1)
    np.testing.assert_allclose(y, [0.1, 0.1, 0.4, 0.4, 0.3])


def test_servo_lag_is_the_exact_first_order_response_to_a_ramp():
    tau, w = 0.008, 0.7
    t = np.arange(0, 0.2, 0.001)
    q = np.zeros((t.size, 6))
    q[:, 0] = w * t
    y = ServoLag((tau,) * 6).apply(t, q)
    exact = w * (t - tau * (1 - np.exp(-t / tau)))     # tau y' = u - y, y(0) = u(0) = 0
    np.testing.assert_allclose(y[:, 0], exact, atol=1e-14)
    # steady state: the motor trails by tau * w (grows with speed, sign with direction)
    assert abs((q[-1, 0] - y[-1, 0]) - tau * w) < 1e-9
    np.testing.assert_array_equal(y[:, 1:], 0.0)
    off = ServoLag((tau,) * 6, enabled=False).apply(t, q)
    np.testing.assert_array_equal(off, q)



def test_servo_lag_matches_the_step_by_step_exact_solution_and_lfilter():
    """Every joint its own tau, a wandering command: against the exact solution step by
    step (for u linear over [0, h]: y(h) = u(h) - tau s + (y(0) - u(0) + tau s) e^(-h/tau),
    s the slope) and against scipy.signal.lfilter with the same coefficients."""
    from scipy.signal import lfilter

    rng = np.random.default_rng(3)
    h, n = 0.001, 2000
    t = np.arange(n) * h
    q = np.cumsum(rng.normal(scale=2e-3, size=(n, 6)), axis=0) + rng.uniform(-2, 2, 6)
    taus = (0.004, 0.008, 0.0, 0.012, 0.02, 0.001)
    y = ServoLag(taus).apply(t, q)
    for j, tau in enumerate(taus):
        if tau == 0:
            np.testing.assert_array_equal(y[:, j], q[:, j])
            continue
        a = np.exp(-h / tau)
        ref = np.empty(n)
        ref[0] = q[0, j]  # at rest on the first command
        for k in range(1, n):
            s = (q[k, j] - q[k - 1, j]) / h
            ref[k] = q[k, j] - tau * s + (ref[k - 1] - q[k - 1, j] + tau * s) * a
        # 1e-13 rad: the two are different roundings of one exact formula
        np.testing.assert_allclose(y[:, j], ref, rtol=0, atol=1e-13)
        c = tau * (1 - a) / h
        b = np.array([1 - c, c - a])
        lf, _ = lfilter(b, [1.0, -a], q[:, j], zi=[(b[1] + a) * q[0, j]])
        np.testing.assert_allclose(y[:, j], lf, rtol=0, atol=1e-14)

def test_quantisation_step_and_bound():
    enc = EncoderQuantisation(bits=17, gear_ratio=(100.0,) * 6)
    step = enc.step_rad(6)
    np.testing.assert_allclose(step, 2 * np.pi / (2**17 * 100))
    q = np.random.default_rng(0).uniform(-3, 3, (500, 6))
    qq = enc.apply(q)
    assert np.all(np.abs(qq - q) <= step / 2 + 1e-15)
    np.testing.assert_allclose(np.round(qq / step), qq / step, atol=1e-6)


def test_transmission_error_formula():
    te = TransmissionError(harmonics=(1, "2N"), amplitudes_arcmin=(0.5, 0.1),
                           gear_ratio=(50.0,) * 6, phases_rad=((0.3, 1.1),) * 6)
    orders, amp, ph = te.tables(6, None)
    np.testing.assert_array_equal(orders[0], [1.0, 100.0])
    q = np.linspace(-1, 1, 7)[:, None] * np.ones(6)
    e = TransmissionError.evaluate(q, orders, amp, ph)
    want = 0.5 * ARCMIN * np.sin(q + 0.3) + 0.1 * ARCMIN * np.sin(100 * q + 1.1)
    np.testing.assert_allclose(e, want, atol=1e-18)


@pytest.mark.parametrize("name", ["epson-c4-a901", "mixed"])
def test_gravity_torque_is_minus_the_gradient_of_potential_energy(name):
    """Against the potential energy of the mass points from the 4x4 frames (the torque
    itself is evaluated without them); a prismatic joint gets the force along its axis."""
    from dbbcal.kinematics.fk import fk_frames, segments_for

    if name == "mixed":
        from kin_helpers import custom_models

        model = custom_models()[0]         # 5 joints of every convention, one prismatic
        comp = Compliance(stiffness_nm_per_rad=(1e4,) * 5, link_mass_kg=(5.0, 4.0, 3.0, 2.0, 1.0),
                          link_com_fraction=(0.5, 0.3, 0.7, 0.4, 0.6), payload_kg=1.5)
        q0 = np.zeros(5)
    else:
        model, comp = dbbcal.load_robot(name), Compliance()
        q0 = seed_joints(model)
    n = model.n_joints
    rng = np.random.default_rng(4)
    q = q0 + rng.normal(0, 0.3, (5, n))
    tau = gravity_torques(model, q, comp)
    assert tau.shape == (5, n)
    mass = np.broadcast_to(comp.link_mass_kg, (n,))
    frac = np.broadcast_to(comp.link_com_fraction, (n,))

    def potential(qq):
        frames, tool = fk_frames(model, qq)
        segs = segments_for(model)
        u = np.zeros(qq.shape[0])
        for j in range(n):
            f = frames[j + 1]
            p = f[:, :, :3] @ (frac[j] * segs[j + 1][:3, 3]) + f[:, :, 3]
            u += mass[j] * comp.gravity_m_s2 * p[:, 2] * 1e-3
        return u + comp.payload_kg * comp.gravity_m_s2 * tool[:, 2, 3] * 1e-3

    h = 1e-6
    for j in range(n):
        dq = np.zeros(n)
        dq[j] = h
        num = -(potential(q + dq) - potential(q - dq)) / (2 * h)
        # central difference error ~ h^2 * U''' ~ 1e-12 N m; rounding ~ 1e-16 * U / h
        np.testing.assert_allclose(tau[:, j], num, atol=1e-7)
    assert np.abs(tau[:, 1]).max() > 5.0      # the shoulder carries the arm: tens of N m


def _circle_cmd(epson):
    from dbbcal.simulate.motion import CircleMotion, circle_knots, commanded_circle

    kn = circle_knots(epson, (35.0, 571.0, 120.0), 150.0)
    t, _, q, on = commanded_circle(CircleMotion((35.0, 571.0, 120.0), feed_mm_s=200.0), kn)
    return t, q, on


@pytest.mark.parametrize("name", default_effects().NAMES)
def test_each_effect_alone_changes_the_path_and_nothing_when_off(epson, name):
    t, q, _ = _circle_cmd(epson)
    exact = epson.fk_positions(q)
    off = VirtualRobot(epson, {}, default_effects().off(), seed=1).tool_positions(t, q)
    np.testing.assert_allclose(off, exact, atol=1e-12)
    on = VirtualRobot(epson, {}, default_effects().only(name), seed=1).tool_positions(t, q)
    err = np.linalg.norm(on - exact, axis=1).max()
    if name == "repeatability":        # static stops only: continuous motion unaffected
        assert err < 1e-12
    elif name == "quantisation":       # half an encoder step at <= 1 m: below 0.5 um
        assert 1e-9 < err < 5e-4
    else:                              # the others are tens of um or more
        assert err > 0.01, (name, err)


def test_servo_lag_error_grows_with_feed_and_flips_with_direction(epson):
    from dbbcal.simulate.motion import CircleMotion, circle_knots, commanded_circle

    c = (35.0, 571.0, 120.0)
    kn = circle_knots(epson, c, 150.0)
    robot = VirtualRobot(epson, {}, default_effects().only("servo_lag"), seed=0)
    lag = {}
    for feed in (50.0, 200.0):
        for d in ("ccw", "cw"):
            t, a, q, on = commanded_circle(CircleMotion(c, feed_mm_s=feed, direction=d), kn)
            p = robot.tool_positions(t, q)[on]
            e = p - epson.fk_positions(q[on])
            tangent = np.c_[-np.sin(a[on]), np.cos(a[on])] * (1 if d == "ccw" else -1)
            lag[feed, d] = float(np.mean(np.sum(e[:, :2] * tangent, axis=1)))
    # the tool trails along the path (negative along-track error), about v * tau
    for d in ("ccw", "cw"):
        assert lag[50.0, d] < 0 and lag[200.0, d] < 0
        assert 3.0 < lag[200.0, d] / lag[50.0, d] < 5.0     # ~ proportional to the feed
        assert abs(lag[200.0, d] + 200.0 * 0.008) < 0.5 * 200.0 * 0.008


def test_backlash_static_approach_direction(epson):
    eff = default_effects().only("backlash")
    q0 = seed_joints(epson)
    path = np.array([q0 - 0.01, q0, q0 + 0.01, q0])   # approach from below, then from above
    r = VirtualRobot(epson, {}, eff, seed=0).static_response(path, [1, 3])
    w = np.array(Backlash().width_arcmin) * ARCMIN
    np.testing.assert_allclose(r.output[1] - r.output[0], w, atol=1e-15)


def test_compliance_static_deflection_is_torque_over_stiffness(epson):
    eff = default_effects().only("compliance")
    q = seed_joints(epson)[None]
    r = VirtualRobot(epson, {}, eff, seed=0).static_response(q, [0])
    comp = eff.compliance
    want = gravity_torques(epson, q, comp) / np.array(comp.stiffness_nm_per_rad)
    np.testing.assert_allclose(r.output - q, want, atol=1e-15)


def test_transmission_phases_are_seeded(epson):
    t, q, _ = _circle_cmd(epson)
    eff = default_effects().only("transmission")
    a = VirtualRobot(epson, {}, eff, seed=3).tool_positions(t, q)
    b = VirtualRobot(epson, {}, eff, seed=3).tool_positions(t, q)
    c = VirtualRobot(epson, {}, eff, seed=4).tool_positions(t, q)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1e-3


def test_respond_rows_are_the_full_response_at_those_samples(epson):
    # history (lag, backlash) over the whole trajectory, per-sample parts at the rows only
    t, q, on = _circle_cmd(epson)
    robot = VirtualRobot(epson, {"a2": 0.1}, default_effects(), seed=2)
    full = robot.respond(t, q)
    rows = np.flatnonzero(on)[::7]
    part = robot.respond(t, q, rows=rows)
    np.testing.assert_array_equal(part.motor, full.motor[rows])
    np.testing.assert_array_equal(part.output, full.output[rows])
    np.testing.assert_array_equal(part.positions_mm, full.positions_mm[rows])
