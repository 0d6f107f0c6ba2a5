"""A calibrated model with parameter families (issue 22): the model file's [families]
tables, the forward kinematics at the effective joints, and compensation with each family
against an independent solve."""

from __future__ import annotations

import numpy as np
import pytest
import tomli_w
from scipy.optimize import least_squares

from dbbcal.compensation.calibrated_robot import CalibratedRobot, families_doc, read_calibrated
from dbbcal.compensation.family_correction import (
    compensate_poses_with_families,
    compensate_program_with_families,
)
from dbbcal.errors import InputError
from dbbcal.identification.families.bases import TOOL_POINT
from dbbcal.identification.families.spec import (
    ComplianceFamily,
    FittedFamily,
    LostMotionFamily,
    ServoFamily,
    TransmissionFamily,
)
from dbbcal.kinematics.robot_file import robot_to_dict
from dbbcal.kinematics.transforms import rotation_log

FAMILIES = {
    "compliance": FittedFamily(
        ComplianceFamily(pairs=((2, 4), (2, TOOL_POINT), (3, 6)), payload_joints=(2,)),
        np.array([120.0, 40.0, 60.0, 25.0]), np.array([5.0, 2.0, 3.0, np.nan])),
    "transmission": FittedFamily(
        TransmissionFamily(terms=((1, 1.0), (2, 2.0), (3, 3.0))),
        np.array([40.0, -25.0, 60.0, 10.0, -30.0, 20.0]), np.full(6, 1.5)),
    "lost_motion": FittedFamily(
        LostMotionFamily(joints=(1, 4), transition_rad=3e-4, torque_joints=(2,),
                         torque_points={2: ((4, 1.0), (6, 0.5))}),
        np.array([220.0, 290.0, 180.0]), np.array([10.0, 12.0, 9.0])),
}


@pytest.fixture(scope="module")
def geometry(epson):
    return epson.perturbed({"theta2": 2e-4, "a2": 0.05, "alpha3": -3e-4, "d4": 0.08})


def _program(epson, n=12, seed=3):
    """A short joint path (its rows in the order the robot visits them), reachable with
    a 2-deg margin to every singularity of the wrist."""
    rng = np.random.default_rng(seed)
    base = np.radians([10.0, 30.0, -40.0, 20.0, -60.0, 15.0])
    steps = rng.normal(size=(n, 6)) * np.radians(3.0)
    return base + np.cumsum(steps, axis=0)


def test_without_families_the_robot_is_the_geometry(geometry, epson):
    cal = CalibratedRobot(geometry)
    q = _program(epson)
    assert np.array_equal(cal.fk(q), geometry.fk(q))
    assert np.array_equal(cal.fk_positions(q), geometry.fk_positions(q))
    assert np.count_nonzero(cal.joint_offsets(q)) == 0


def test_fk_is_the_geometry_at_the_effective_joints(geometry, epson):
    fams = tuple(FAMILIES.values())
    cal = CalibratedRobot(geometry, fams)
    q = _program(epson)
    ctx = cal.context(q, payload_kg=2.0)
    dq = sum(f.spec.basis(geometry, q, ctx) @ f.values for f in fams)
    assert np.abs(dq).max() > 1e-5                      # tens of urad: visible, small
    assert np.array_equal(cal.fk(q, ctx), geometry.fk(q + dq))
    with pytest.raises(InputError, match="nuisance"):
        CalibratedRobot(geometry, (FittedFamily(ServoFamily((1,), 2), np.ones(1),
                                                np.ones(1)),))


def test_at_a_named_point_the_families_keep_the_files_tool(geometry, epson):
    """At a named tool point the geometry moves to the point, and the families are still
    evaluated with the model file's tool (the lumped mass the compliance was identified
    with stays where it was): the joint offsets are those of the model itself."""
    geo = geometry.with_tool_points({"SMR1": (80.0, -40.0, 120.0)})
    cal = CalibratedRobot(geo, (FAMILIES["compliance"],))
    q = _program(epson)
    ctx = cal.context(q, payload_kg=2.0)
    at = cal.at_point("SMR1")
    assert np.array_equal(at.joint_offsets(q, ctx), cal.joint_offsets(q, ctx))
    moved = FAMILIES["compliance"].spec.basis(geo.at_point("SMR1"), q, ctx)
    assert np.abs(moved @ FAMILIES["compliance"].values - cal.joint_offsets(q, ctx)).max() \
        > 1e-7                              # the mass at the point would be another model
    want = geo.at_point("SMR1").fk_positions(q + cal.joint_offsets(q, ctx))
    assert np.array_equal(at.fk_positions(q, ctx), want)
    assert np.array_equal(cal.fk_positions(q, ctx, point="SMR1"), want)


def test_model_file_round_trip(geometry, epson, tmp_path):
    fams = tuple(FAMILIES.values())
    doc = robot_to_dict(geometry)
    doc["families"] = families_doc(fams)
    path = tmp_path / "calibrated_robot.toml"
    path.write_text(tomli_w.dumps(doc))
    back = read_calibrated(path)
    assert back.family_names == ["compliance", "transmission", "lost_motion"]
    q = _program(epson)
    ctx = back.context(q, payload_kg=1.5)
    assert np.array_equal(back.joint_offsets(q, ctx),
                          CalibratedRobot(geometry, fams).joint_offsets(q, ctx))
    assert np.isnan(back.families[0].std[3])          # a missing std stays missing
    bad = dict(doc, families={"compliance": {"terms": [{"joint": 9, "point": "o4",
                                                        "value": 1.0}]}})
    path.write_text(tomli_w.dumps(bad))
    with pytest.raises(InputError, match=r"\[families.compliance\] term 1: joint 9"):
        read_calibrated(path)


def _independent_full_pose(cal, ctx, targets, q0):
    """The commands that make the full calibrated model reach the poses, solved on their
    own: scipy's least squares on position and rotation errors, numerical Jacobian."""
    out = np.empty_like(q0)
    for i in range(q0.shape[0]):
        sub = ctx.take(slice(i, i + 1))

        def err(q, i=i, sub=sub):
            t = cal.fk(q[None], sub)[0]
            return np.concatenate([t[:3, 3] - targets[i, :3, 3],
                                   500.0 * rotation_log(targets[i, :3, :3] @ t[:3, :3].T)])

        out[i] = least_squares(err, q0[i], xtol=1e-15, ftol=1e-15, gtol=1e-15).x
    return out


@pytest.mark.parametrize("name", sorted(FAMILIES))
def test_compensation_with_each_family_against_an_independent_solve(name, geometry, epson):
    cal = CalibratedRobot(geometry, (FAMILIES[name],))
    q_nom = _program(epson)
    ctx = cal.context(q_nom, payload_kg=2.0)
    res = compensate_program_with_families(epson, cal, q_nom, context=ctx,
                                           max_correction_deg=None)
    assert res.ok.all(), res.summary()
    targets = epson.fk(q_nom)
    ref = _independent_full_pose(cal, ctx, targets, q_nom)
    assert np.abs(res.q - ref).max() < 1e-9                   # rad
    assert res.pos_err_mm.max() < 1e-8 and res.rot_err_rad.max() < 1e-10
    # the families matter here: the geometry alone would miss by more than a micrometre
    geo_only = compensate_program_with_families(epson, CalibratedRobot(geometry), q_nom,
                                                max_correction_deg=None)
    miss = np.linalg.norm(cal.fk_positions(geo_only.q, ctx) - targets[:, :3, 3], axis=1)
    assert miss.max() > 1e-3


def test_position_only_compensation_reaches_the_points(geometry, epson):
    fams = tuple(FAMILIES.values())
    cal = CalibratedRobot(geometry, fams)
    q_nom = _program(epson)
    targets = epson.fk_positions(q_nom)
    res = compensate_poses_with_families(cal, targets, q_nom, position_only=True,
                                         payload_kg=2.0)
    assert res.ok.all(), res.summary()
    ctx = cal.context(q_nom, payload_kg=2.0)
    assert np.linalg.norm(cal.fk_positions(res.q, ctx) - targets, axis=1).max() < 1e-8
    assert res.pos_err_mm.max() < 1e-8
