"""The lost motion's net-torque flank (issue 22): the law against the variant cell's own
formula away from its smooth change, its nesting of the motion's and the load's flanks,
its Jacobian columns against complex-step differences, the terms a campaign gets, and a
model file round trip (a file written before the law reads and evaluates as before); the
law is an option (``lost_motion_flank = "net"``), the default the superposed terms."""

from __future__ import annotations

import numpy as np
import pytest
import tomli_w

from dbbcal.compensation.calibrated_robot import CalibratedRobot, families_doc, read_calibrated
from dbbcal.errors import InputError
from dbbcal.identification.blocks import blocks_from_campaign
from dbbcal.identification.config import CalibrationConfig
from dbbcal.identification.context import SampleContext, motion_context, stack_contexts
from dbbcal.identification.families.bases import (
    TOOL_POINT,
    flank_state,
    lost_motion_basis,
    net_flank_state,
)
from dbbcal.identification.families.choose import FamilyOptions, choose_families
from dbbcal.identification.families.extension import FamilyExtension
from dbbcal.identification.families.spec import FittedFamily, LostMotionFamily
from dbbcal.identification.observations import ObservationModel
from dbbcal.kinematics.robot_file import robot_to_dict
from dbbcal.simulate.variant_effects import GradualLostMotion
from family_checks import assert_family_columns_match_complex_step


def _settled(approach):
    """A context of samples each approached as ``approach`` (N,) says, fully engaged."""
    a = np.asarray(approach, float)[:, None]
    return SampleContext(approach=a, travel_rad=np.full(a.shape, np.inf))


def test_net_flank_is_the_variants_law_away_from_its_smooth_change():
    # the variant cell's lost motion -h tanh((T_f d - T_g) / T_w) with d = +-1 settled:
    # where |T_f d - T_g| >= 12 T_w the tanh is +-1 to within 1e-10, the step law's value
    lm = GradualLostMotion(width_arcmin=(1.0,), transition_arcmin=(30.0,),
                           friction_nm=(1.5,), flank_torque_nm=(0.05,))
    h = lm.arrays(1)[0][0]
    rng = np.random.default_rng(4)
    a = rng.choice([-1.0, 1.0], 400)
    tg = rng.uniform(-4.0, 4.0, 400)
    keep = np.abs(1.5 * a - tg) >= 12 * 0.05
    a, tg = a[keep], tg[keep]
    want = lm.offset(a[:, None], tg[:, None])[:, 0]                   # rad
    s = net_flank_state(_settled(a), 1, 1e-4, tg, 1.5)
    assert np.abs(-h * s - want).max() < 1e-10 * h
    # both regimes are in the samples: the load's flank and the motion's
    assert np.any(np.abs(tg) > 1.5) and np.any(np.abs(tg) < 1.5)
    assert np.any((np.abs(tg) > 1.5) & (s != a))


def test_net_flank_nests_the_motion_and_the_load():
    ctx = motion_context(np.array([[0.0], [1.0], [0.5], [0.5004], [2.0]]))
    t = np.array([3.0, -1.0, -2.0, 0.5, 0.0])
    motion = flank_state(ctx, 1, 1e-3)
    assert np.array_equal(net_flank_state(ctx, 1, 1e-3, t, np.inf), motion)
    assert np.array_equal(net_flank_state(ctx, 1, 1e-3, t, 0.0), -np.sign(t))
    # in between: the motion's (with its transition) where |T| is below the level
    mid = net_flank_state(ctx, 1, 1e-3, t, 1.5)
    assert np.array_equal(mid, np.where(np.abs(t) < 1.5, motion, -np.sign(t)))
    assert 0 < abs(mid[3]) < 1                        # within the transition
    # an unknown approach: 0 where the motion's flank holds, the load's elsewhere
    unknown = SampleContext(approach=np.zeros((5, 1)), travel_rad=np.zeros((5, 1)))
    assert np.array_equal(net_flank_state(unknown, 1, 1e-3, t, 1.5), [-1, 0, 1, 0, 0])
    with pytest.raises(InputError, match="friction level"):
        net_flank_state(ctx, 1, 1e-3, t, -1.0)
    b = lost_motion_basis(np.zeros((5, 2)), ctx, joints=[], transition_rad=1e-3,
                          net_joints=[1], torques={1: t}, friction={1: 1.5})
    assert b.shape == (5, 2, 1) and np.array_equal(b[:, 0, 0], -0.5e-6 * mid)


def _net_spec(level=0.6):
    return LostMotionFamily(joints=(1,), transition_rad=3e-4, torque_joints=(3,),
                            torque_points={2: ((4, 1.0), (TOOL_POINT, 0.5)),
                                           3: ((6, 1.0),), 5: ((TOOL_POINT, 1.0),)},
                            net_joints=(2, 5), friction={2: 20.0, 5: level})


def test_net_columns_against_complex_step(epson, paper_base):
    blocks = blocks_from_campaign(paper_base)[:4]
    for b in blocks:
        b.context = motion_context(b.q, approach0=[1, -1, 1, 1, -1, 1])
    q = np.concatenate([b.q for b in blocks])
    mid = float(np.median(np.abs(_net_spec().torques(epson, q)[2])))
    spec = _net_spec().with_friction({2: mid, 5: 0.6})   # joint 2 in both regimes
    obs = ObservationModel(epson, blocks, extensions=[FamilyExtension(spec)])
    assert obs.param_names[-2:] == ["lost_motion:j2:net", "lost_motion:j5:net"]
    assert_family_columns_match_complex_step(obs)
    # joint 2's column has both regimes on these circles: the load's and the motion's
    tq = spec.torques(epson, obs.q)[2]
    assert np.mean(np.abs(tq) < mid) == pytest.approx(0.5, abs=0.01)


def _paper_samples(paper_base, q2_shift_deg=0.0):
    """The paper campaign's stacked joints (N, 6) rad, joint 2 shifted by
    ``q2_shift_deg`` (-25 deg: joint 3's gravity torque then takes both signs), and their
    stacked context."""
    blocks = blocks_from_campaign(paper_base)
    q = np.concatenate([b.q for b in blocks])
    q[:, 1] += np.radians(q2_shift_deg)
    ctx = stack_contexts([b.context for b in blocks], [b.n_samples for b in blocks], 6)
    return q, ctx


def _lost_motion_of(epson, q, ctx, **options):
    return {s.name: s for s in choose_families(epson, q, ctx, 870.0,
                                               FamilyOptions(**options))}["lost_motion"]


def test_the_default_is_the_superposed_law(epson, paper_base):
    # the terms the chooser gave before the net law (recorded from it at commit f65290d
    # on these samples): a motion term per moving joint, a torque-sign term on joint 3
    # (it holds the link of point 6; its torque takes both signs here), no net term
    q, ctx = _paper_samples(paper_base, -25.0)
    want = LostMotionFamily(joints=(1, 2, 3, 5), transition_rad=np.radians(1.0 / 60.0),
                            torque_joints=(3,), torque_points={3: ((6, 1.0),
                                                                   (TOOL_POINT, 1.0))})
    lm = _lost_motion_of(epson, q, ctx)
    assert lm == want and lm.friction == {}
    assert FamilyOptions().lost_motion_flank == "superposed"
    assert _lost_motion_of(epson, q, ctx, flank={3: "torque"}) == LostMotionFamily(
        joints=(1, 2, 5), transition_rad=want.transition_rad, torque_joints=(3,),
        torque_points=want.torque_points)
    # one joint forced to the net law, the others superposed
    one = _lost_motion_of(epson, q, ctx, flank={3: "net"})
    assert (one.joints, one.torque_joints, one.net_joints) == ((1, 2, 5), (), (3,))
    assert np.isinf(one.friction[3])


def test_the_net_option_gives_one_net_term_per_loaded_joint(epson, paper_base):
    q, ctx = _paper_samples(paper_base)
    lm = _lost_motion_of(epson, q, ctx, lost_motion_flank="net")
    comp = {s.name: s for s in choose_families(epson, q, ctx, 870.0)}["compliance"]
    paired = {j for j, _ in comp.pairs}
    # every joint with a compliance pair has its net term (level inf: the motion's flank
    # until the selection chooses it), no superposed torque term, no motion term
    assert {2, 3} <= set(lm.net_joints) <= paired and not lm.torque_joints
    assert not set(lm.joints) & set(lm.net_joints)
    assert all(np.isinf(lm.friction[j]) for j in lm.net_joints)
    lm_m = _lost_motion_of(epson, q, ctx, lost_motion_flank="net",
                           flank={j: "motion" for j in paired})
    assert not lm_m.net_joints and set(lm.net_joints) <= set(lm_m.joints)
    # under the net law a forced torque flank needs a pair only (the tool's will do)
    q3, ctx3 = _paper_samples(paper_base, -25.0)
    lm_t = _lost_motion_of(epson, q3, ctx3, lost_motion_flank="net", flank={3: "torque"})
    assert lm_t.torque_joints == (3,) and 3 not in lm_t.net_joints + lm_t.joints


def test_a_bad_flank_law_is_refused():
    with pytest.raises(InputError, match=r"lost_motion_flank 'gross'.*'superposed', 'net'"):
        FamilyOptions(lost_motion_flank="gross")
    with pytest.raises(InputError, match=r"flank of joint 2: 'sign' must be 'motion', "
                                         r"'torque' or 'net'"):
        FamilyOptions(flank={2: "sign"})
    with pytest.raises(InputError, match=r"lost_motion_flank = 'Net'.*'superposed', 'net'"):
        CalibrationConfig(lost_motion_flank="Net")
    cfg = CalibrationConfig(lost_motion_flank="net")
    assert cfg.family_options().lost_motion_flank == "net"
    assert cfg.to_json_dict()["lost_motion_flank"] == "net"
    assert CalibrationConfig().family_options() == FamilyOptions()


def test_a_forced_flank_needs_gravity_on_its_joint(epson, paper_base):
    q, ctx = _paper_samples(paper_base)
    # joint 1's axis is vertical: no compliance pair, no gravity
    for law in ("torque", "net"):
        with pytest.raises(InputError, match=f"flank of joint 1: '{law}' needs gravity"):
            _lost_motion_of(epson, q, ctx, flank={1: law})


def test_model_file_round_trip_of_a_net_term(epson, tmp_path):
    geometry = epson.perturbed({"a2": 0.05})
    fam = FittedFamily(_net_spec(), np.array([200.0, -120.0, 250.0, 300.0]),
                       np.array([4.0, 3.0, np.nan, 6.0]), combinations_fitted=4)
    doc = robot_to_dict(geometry)
    doc["families"] = families_doc([fam])
    terms = doc["families"]["lost_motion"]["terms"]
    assert [t["flank"] for t in terms] == ["motion", "torque", "net", "net"]
    assert terms[3]["friction"] == 0.6 and terms[3]["torque_points"] == ["tool"]
    path = tmp_path / "calibrated_robot.toml"
    path.write_text(tomli_w.dumps(doc))
    back = read_calibrated(path)
    rng = np.random.default_rng(2)
    q = rng.uniform(-1.0, 1.0, (30, 6))
    ctx = back.context(q)
    assert np.array_equal(back.joint_offsets(q, ctx),
                          CalibratedRobot(geometry, (fam,)).joint_offsets(q, ctx))
    assert back.families[0].spec.friction == {2: 20.0, 5: 0.6}
    # a level of inf is the motion's flank: written as a motion term, same offsets
    inf = FittedFamily(_net_spec().with_friction({2: 20.0, 5: np.inf}), fam.values, fam.std)
    doc["families"] = families_doc([inf])
    assert doc["families"]["lost_motion"]["terms"][3]["flank"] == "motion"
    path.write_text(tomli_w.dumps(doc))
    back = read_calibrated(path)
    assert np.array_equal(back.joint_offsets(q, back.context(q)),
                          CalibratedRobot(geometry, (inf,)).joint_offsets(q, back.context(q)))
    bad = dict(doc["families"]["lost_motion"])
    bad["terms"] = [dict(terms[2], friction=-1.0)]
    doc["families"] = {"lost_motion": bad}
    path.write_text(tomli_w.dumps(doc))
    with pytest.raises(InputError, match=r"\[families.lost_motion\] term 1: friction"):
        read_calibrated(path)


def test_a_file_written_before_the_net_law_reads_as_before(epson, tmp_path):
    # the superposed motion and torque terms of a model file of the previous version
    table = {"model": "...", "transition_deg": 0.0166667, "terms": [
        {"joint": 1, "width": 250.0, "unit": "urad", "flank": "motion"},
        {"joint": 2, "width": 80.0, "unit": "urad", "flank": "motion"},
        {"joint": 2, "width": -60.0, "unit": "urad", "flank": "torque",
         "torque_points": ["o4", "tool"], "torque_weights": [1.0, 0.5]}]}
    doc = robot_to_dict(epson)
    doc["families"] = {"lost_motion": table}
    path = tmp_path / "old.toml"
    path.write_text(tomli_w.dumps(doc))
    back = read_calibrated(path)
    q = np.random.default_rng(3).uniform(-1.0, 1.0, (20, 6))
    ctx = back.context(q)
    tq = back.families[0].spec.torques(epson, q)[2]
    want = np.zeros((20, 6))
    want[:, 0] = -125e-6 * flank_state(ctx, 1, np.radians(0.0166667))
    want[:, 1] = (-40e-6 * flank_state(ctx, 2, np.radians(0.0166667))
                  + 30e-6 * np.sign(tq))
    assert np.abs(back.joint_offsets(q, ctx) - want).max() < 1e-18
