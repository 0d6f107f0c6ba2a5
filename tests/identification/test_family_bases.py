"""The parameter families' joint-offset bases (issue 22): each against an independent
formula of the same physics (the virtual cell's effects), their Jacobian columns in the
observation model against complex-step differences, the terms chosen for a campaign, and
the per-sample context."""

from __future__ import annotations

import numpy as np
import pytest

from dbbcal.errors import InputError
from dbbcal.identification.blocks import blocks_from_campaign
from dbbcal.identification.context import SampleContext, motion_context, stack_contexts
from dbbcal.identification.families.bases import (
    TOOL_POINT,
    compliance_basis,
    flank_state,
    gravity_levers,
    lost_motion_basis,
    lost_motion_width_derivative,
    play_columns,
    servo_basis,
    transmission_basis,
)
from dbbcal.identification.families.choose import (
    MIN_RATE_FRACTION,
    FamilyOptions,
    choose_families,
    mass_points,
)
from dbbcal.identification.families.extension import FamilyExtension
from dbbcal.identification.families.spec import (
    ComplianceFamily,
    LostMotionFamily,
    ServoFamily,
    TransmissionFamily,
)
from dbbcal.identification.observations import ObservationModel
from dbbcal.simulate.effects import (
    Compliance,
    ServoLag,
    TransmissionError,
    gravity_torques,
    play_operator,
)
from family_checks import assert_family_columns_match_complex_step


def _random_q(epson, n=40, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.2, 1.2, (n, epson.n_joints))


def test_gravity_levers_match_the_cells_gravity_torques(epson):
    # a 2 kg mass on link 3 at the end of its segment sits at joint 4's frame origin; the
    # payload at the tool point: the virtual cell's own formula (links' frames, backward
    # pass) gives the same torques as the levers (world frame, cross products)
    q = _random_q(epson)
    mass = [0.0, 0.0, 2.0, 0.0, 0.0, 0.0]
    comp = Compliance(link_mass_kg=tuple(mass), link_com_fraction=(1.0,) * 6, payload_kg=1.5)
    ref = gravity_torques(epson, q, comp)                      # (N, n) N m
    lev = gravity_levers(epson, q, [4, TOOL_POINT])            # (N, n, 2) N m / kg
    mine = 2.0 * lev[:, :, 0] + 1.5 * lev[:, :, 1]
    assert np.abs(mine - ref).max() <= 1e-12 * np.abs(ref).max()


def test_compliance_basis_columns(epson):
    q = _random_q(epson)
    ctx = SampleContext(approach=np.zeros(q.shape), travel_rad=np.zeros(q.shape),
                        payload_kg=np.linspace(0.0, 3.0, q.shape[0]))
    b = compliance_basis(q, ctx, robot=epson, pairs=[(2, 4), (3, TOOL_POINT)],
                         payload_joints=[3])
    lev = gravity_levers(epson, q, [4, TOOL_POINT])
    assert b.shape == (q.shape[0], 6, 3)
    assert np.array_equal(b[:, 1, 0], 1e-6 * lev[:, 1, 0])
    assert np.array_equal(b[:, 2, 1], 1e-6 * lev[:, 2, 1])
    assert np.allclose(b[:, 2, 2], 1e-6 * ctx.payload_kg * lev[:, 2, 1], rtol=0, atol=1e-20)
    assert np.count_nonzero(b[:, [0, 3, 4, 5]]) == 0


def test_transmission_basis_is_the_cells_harmonic(epson):
    q = _random_q(epson)
    orders = np.array([[1.0, 2.0]] * 6)
    amp = np.full((6, 2), 40e-6)
    ph = np.random.default_rng(1).uniform(0, 2 * np.pi, (6, 2))
    ref = TransmissionError.evaluate(q, orders, amp, ph)
    b = transmission_basis(q, terms=[(j, h) for j in range(1, 7) for h in (1, 2)])
    # A sin(h q + p) = A sin p cos(h q) + A cos p sin(h q), amplitudes in urad
    x = np.concatenate([[40 * np.sin(ph[j, k]), 40 * np.cos(ph[j, k])]
                        for j in range(6) for k in range(2)])
    assert np.abs(b @ x - ref).max() < 1e-15


def test_motion_flank_with_its_width_is_the_play_operator():
    # the flank ramps linearly over the transition: with the transition equal to the lost
    # motion itself the offset is the play (backlash) operator's, sample by sample
    x = np.concatenate([np.linspace(0, 0.01, 40), np.linspace(0.01, 0.004, 30),
                        np.linspace(0.004, 0.02, 50), np.linspace(0.02, 0.0195, 5)])
    width = 1e-3
    ctx = motion_context(x[:, None], approach0=[1])
    offset = -0.5 * width * flank_state(ctx, 1, width)
    ref = play_operator(x, width, 1) - x
    assert np.abs(offset - ref).max() < 1e-15
    b = lost_motion_basis(x[:, None], ctx, joints=[1], transition_rad=width)
    assert np.abs(b[:, 0, 0] * width * 1e6 - ref).max() < 1e-15


def test_lost_motion_width_derivative_is_the_plays_derivative():
    # d/db of the play offset b * basis(transition b), by central differences, away from
    # the kinks where a transition ends (the step is far below any sample's distance to one)
    x = np.concatenate([np.linspace(0, 0.01, 40), np.linspace(0.01, 0.004, 30),
                        np.linspace(0.004, 0.02, 50)])
    ctx = motion_context(x[:, None], approach0=[1])
    width, h = 1.1e-3, 1e-10

    def offset(b):
        return b * 1e6 * lost_motion_basis(x[:, None], ctx, joints=[1],
                                           transition_rad=b)[:, 0, 0]

    num = (offset(width + h) - offset(width - h)) / (2 * h) * 1e-6      # rad per urad
    got = lost_motion_width_derivative(x[:, None], ctx, joints=[1], width_rad=width)
    assert np.abs(got[:, 0, 0] - num).max() < 1e-12
    assert np.any(got[:, 0, 0] != lost_motion_basis(x[:, None], ctx, joints=[1],
                                                    transition_rad=width)[:, 0, 0])
    zero = lost_motion_width_derivative(x[:, None], ctx, joints=[1], width_rad=0.0)
    assert np.array_equal(zero, lost_motion_basis(x[:, None], ctx, joints=[1],
                                                  transition_rad=0.0))
    with pytest.raises(InputError, match="SampleContext"):
        lost_motion_width_derivative(x[:, None], None, joints=[1], width_rad=width)



def test_play_columns_are_the_bases_columns():
    """The diagnostics' per-joint columns carry the bits of the (N, n, 1) bases' columns."""
    rng = np.random.default_rng(2)
    q = np.cumsum(rng.normal(0, 2e-4, (300, 3)), axis=0)
    ctx = motion_context(q, approach0=[1, -1, 1])
    for joint in (1, 2, 3):
        for width in (0.0, 3e-4, 1.1e-3, 0.05):
            basis, slope = play_columns(ctx, joint, width)
            want_basis = lost_motion_basis(q, ctx, joints=[joint], transition_rad=width)
            want_slope = lost_motion_width_derivative(q, ctx, joints=[joint], width_rad=width)
            assert np.array_equal(basis, want_basis[:, joint - 1, 0])
            assert np.array_equal(slope, want_slope[:, joint - 1, 0])
    with pytest.raises(InputError, match="SampleContext"):
        play_columns(None, 1, 1e-3)

def test_torque_flank_follows_the_torque_sign():
    q = np.zeros((4, 2))
    ctx = motion_context(np.array([[0.0, 0], [1, 0], [0.5, 0], [2, 0]]))
    s = flank_state(ctx, 1, 0.1, torque=np.array([3.0, -1.0, -2.0, 5.0]))
    assert np.array_equal(s, [1, -1, -1, 1])
    b = lost_motion_basis(q, ctx, joints=[2], transition_rad=0.1, torque_joints=[1],
                          torques={1: np.array([3.0, -1.0, -2.0, 5.0])})
    assert b.shape == (4, 2, 2)
    assert np.array_equal(b[:, 0, 1], -0.5e-6 * np.array([1, -1, -1, 1]))


def test_servo_basis_is_the_lag_at_constant_speed():
    # a first-order lag of tau trails a ramp by tau * v once settled: dq = -lag qdot
    t = np.linspace(0, 2.0, 2001)
    v = np.array([0.3, -0.2])
    q = t[:, None] * v[None]
    tau = np.array([0.008, 0.0083])
    motor = ServoLag(tuple(tau)).apply(t, q)
    ctx = motion_context(q, t)
    b = servo_basis(q, ctx, joints=[1, 2])
    settled = t > 0.2
    pred = b[:, :, 0] * 1e3 * tau[0] + b[:, :, 1] * 1e3 * tau[1]
    assert np.abs((motor - q)[settled] - pred[settled]).max() < 1e-12
    assert np.count_nonzero(servo_basis(q, None, joints=[1])) == 0   # static: nothing


def test_motion_context():
    q = np.array([[0, 0], [1, 0], [2, 0], [1.5, 0], [1.5, 1e-12], [3, 0.1]], float)
    c = motion_context(q, approach0=[1, 0])
    assert c.approach[:, 0].tolist() == [1, 1, 1, -1, -1, 1]
    assert c.travel_rad[:, 0].tolist() == [np.inf, np.inf, np.inf, 0.5, 0.5, 1.5]
    assert c.approach[:, 1].tolist() == [0, 0, 0, 0, 0, 1]
    t = np.arange(6.0)
    c = motion_context(q, t)
    assert np.allclose(c.qdot, np.gradient(q, t, axis=0, edge_order=2))
    assert np.count_nonzero(motion_context(q, t, moving=False).qdot) == 0
    with pytest.raises(InputError, match="increase"):
        motion_context(q, t[::-1])
    both = stack_contexts([c, None], [6, 3], 2)
    assert both.n_samples == 9 and both.time_s is None
    assert np.count_nonzero(both.qdot[6:]) == 0


def test_mass_points_merge_the_wrist(epson):
    # EPSON: the elbow's frames 3 and 4 share an origin, so do 5 and 6 (the wrist
    # centre); the tool ball is 150 mm beyond it
    assert mass_points(epson) == [2, 4, 6, TOOL_POINT]


def _obs_with(epson, paper_base, specs):
    blocks = blocks_from_campaign(paper_base)[:4]
    for k, b in enumerate(blocks):
        t = np.linspace(0.0, 6.0, b.n_samples)
        b.context = motion_context(b.q, t, approach0=[1, -1, 1, 1, -1, 1],
                                   payload_kg=1.0 + k)
    return ObservationModel(epson, blocks, extensions=[FamilyExtension(s) for s in specs])


def test_family_columns_against_complex_step(epson, paper_base):
    specs = [ComplianceFamily(pairs=((2, 4), (2, TOOL_POINT), (3, 6)), payload_joints=(2,)),
             TransmissionFamily(terms=((1, 1.0), (2, 3.0))),
             LostMotionFamily(joints=(1, 5), transition_rad=3e-4, torque_joints=(2,),
                              torque_points={2: ((4, 1.0), (TOOL_POINT, 0.5))}),
             ServoFamily(joints=(1, 2), reference=3)]
    obs = _obs_with(epson, paper_base, specs)
    assert obs.param_names[-2:] == ["servo:j1-j3", "servo:j2-j3"]
    assert_family_columns_match_complex_step(obs)


def test_choose_families_for_the_paper_campaign(epson, paper_base):
    blocks = blocks_from_campaign(paper_base)
    q = np.concatenate([b.q for b in blocks])
    ctx = stack_contexts([b.context for b in blocks], [b.n_samples for b in blocks], 6)
    specs = choose_families(epson, q, ctx, 870.0, FamilyOptions())
    by = {s.name: s for s in specs}
    # the ball lies on joint 6's axis: no term of joint 6 moves it
    assert all(j != 6 for j, _ in by["compliance"].pairs)
    assert 6 not in by["lost_motion"].joints
    # joints 2 and 3 carry the arm: a torque-flank term beside the motion term where the
    # torque's sign changes (it does not on these planes), no net term by default
    assert set(by["lost_motion"].torque_joints) <= {2, 3}
    assert {2, 3} <= set(by["lost_motion"].joints) and not by["lost_motion"].net_joints
    assert "servo" not in by                       # no time column: no velocity
    only = choose_families(epson, q, ctx, 870.0, FamilyOptions(families=("compliance",)))
    assert [s.name for s in only] == ["compliance"]
    with pytest.raises(InputError, match="unknown parameter family"):
        FamilyOptions(families=("backlash",))


def test_a_joint_held_still_gets_no_servo_term(epson, paper_base):
    """A joint whose logged angle moves by rounding only (4.5e-12 rad/s on trust.py's
    command log) has no servo term: its column is noise, its effective lag 1e7 ms."""
    blocks = blocks_from_campaign(paper_base)
    q = np.concatenate([b.q for b in blocks])
    t = np.arange(q.shape[0]) * 0.01
    q = q.copy()
    q[:, 3] = 0.1 + 1e-13 * np.sin(np.arange(q.shape[0]))       # joint 4: still
    ctx = motion_context(q, t)
    rows = np.ones(q.shape[0], bool)
    specs = choose_families(epson, q, ctx, 870.0, FamilyOptions(families=("servo",)),
                            dynamic_rows=rows)
    servo = {s.name: s for s in specs}["servo"]
    assert 4 not in servo.joints and servo.reference not in servo.joints
    rms = np.sqrt(np.mean(ctx.qdot ** 2, axis=0))
    assert 0 < rms[3] < MIN_RATE_FRACTION * rms.max()
    # a slow joint above the fraction keeps its term
    q[:, 3] = 0.1 + 0.5 * np.sin(np.arange(q.shape[0]) * 0.05)
    ctx = motion_context(q, t)
    rms = np.sqrt(np.mean(ctx.qdot ** 2, axis=0))
    assert rms[3] > MIN_RATE_FRACTION * rms.max()
    specs = choose_families(epson, q, ctx, 870.0, FamilyOptions(families=("servo",)),
                            dynamic_rows=rows)
    assert 4 in {s.name: s for s in specs}["servo"].joints


def test_a_harmonic_is_tried_only_over_a_whole_period(epson, paper_base):
    """The paper's planes move each joint by less than 120 deg: no order of 1-3 covers a
    period, no transmission term; a joint swept over 200 deg gets order 2 and 3."""
    blocks = blocks_from_campaign(paper_base)
    q = np.concatenate([b.q for b in blocks])
    ctx = stack_contexts([b.context for b in blocks], [b.n_samples for b in blocks], 6)
    assert np.degrees(np.ptp(q, axis=0)).max() < 120.0
    specs = choose_families(epson, q, ctx, 870.0, FamilyOptions(families=("transmission",)))
    assert specs == []
    wide = q.copy()
    wide[:, 0] = np.linspace(-np.radians(100.0), np.radians(100.0), q.shape[0])
    specs = choose_families(epson, wide, ctx, 870.0, FamilyOptions(families=("transmission",)))
    assert [(j, h) for j, h in specs[0].terms] == [(1, 2.0), (1, 3.0)]
