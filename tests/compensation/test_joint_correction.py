"""Compensation: corrected commands put the true robot on the commanded path."""

from __future__ import annotations

import numpy as np
import pytest

from campaign_helpers import campaign_from
from dbbcal.campaign.paper_campaign import PAPER_TOOL_RPY_DEG
from dbbcal.compensation.joint_correction import (
    JointProgram,
    compensate_poses,
    compensate_program,
    read_program_csv,
    write_program_csv,
)
from dbbcal.errors import InputError
from dbbcal.identification.blocks import blocks_from_campaign
from dbbcal.identification.identifiability import identifiability
from dbbcal.identification.identify import calibrate_campaign
from dbbcal.identification.observations import ObservationModel
from dbbcal.kinematics.circle_paths import circle_points, tool_poses


def _span(epson, camp):
    return identifiability(ObservationModel(epson, blocks_from_campaign(camp))).identifiable


def test_xy_model_puts_true_path_on_commanded_circle(epson, paper_base):
    xy = campaign_from(paper_base, epson, "xy")
    rng = np.random.default_rng(21)
    true = epson.perturbed({n: rng.normal() * 0.02 for n in _span(epson, xy)})
    res = calibrate_campaign(campaign_from(paper_base, true, "xy"), method="lm",
                             rule="columns")
    q_nom = np.vstack([c.joints_rad for c in paper_base.circles])
    # errors of 0.02 rad need corrections beyond the default 0.5 deg bound: off here
    comp = compensate_program(epson, res.calibrated, q_nom, max_correction_deg=None)
    assert comp.ok.all() and not comp.failures
    assert comp.pos_err_mm.max() < 1e-8
    commanded = np.vstack([c.commanded_points(paper_base.bar_length_mm)
                           for c in paper_base.circles])
    before = true.fk_positions(q_nom) - commanded
    after = true.fk_positions(comp.q) - commanded
    assert np.abs(before[:, :2]).max() > 0.1
    assert np.abs(after[:, :2]).max() < 1e-6
    assert np.degrees(np.abs(comp.corrections)).max() > 1e-3


def test_dbb_model_makes_readings_constant(epson, paper_base):
    rng = np.random.default_rng(22)
    true = epson.perturbed({n: rng.normal() * 0.02 for n in _span(epson, paper_base)})
    offs = rng.normal(size=(30, 3)) * 0.1
    offs[:, 2] = 0.0
    camp = campaign_from(paper_base, true, "dbb", centre_offsets_mm=offs)
    res = calibrate_campaign(camp, method="lm", rule="columns")
    centres = res.centres_mm()
    rpy = np.radians(PAPER_TOOL_RPY_DEG)
    L = paper_base.bar_length_mm
    for k, c in enumerate(camp.circles):
        # the corrected circle is commanded about the identified centre ball
        poses = tool_poses(circle_points(centres[c.name], L, np.radians(c.data.angle_deg)),
                           rpy)
        comp = compensate_poses(res.calibrated, poses, c.joints_rad, max_correction_deg=None)
        assert comp.ok.all()
        reading = np.linalg.norm(true.fk_positions(comp.q) - (c.centre_mm + offs[k]),
                                 axis=1) - L
        before = c.data.deviation_mm
        assert np.ptp(before) > 0.01
        assert np.ptp(reading) < 1e-6 and np.abs(reading).max() < 1e-6


def test_position_only_and_failures(epson, paper_base):
    q = paper_base.circles[0].joints_rad[:5]
    cal = epson.perturbed({"a2": 0.05})
    pts = epson.fk_positions(q)
    far = np.vstack([pts, [[5000.0, 0.0, 0.0]]])
    seed = np.vstack([q, q[:1]])
    comp = compensate_poses(cal, far, seed, position_only=True, names=[*"abcde", "far"])
    assert comp.ok[:5].all() and not comp.ok[5]
    ((idx, name, why),) = comp.failures
    assert idx == 5 and name == "far" and why
    assert np.abs(cal.fk_positions(comp.q[:5]) - pts).max() < 1e-8
    assert "not corrected: far" in comp.summary()


def test_joint_limit_is_named(epson, paper_base):
    q = paper_base.circles[0].joints_rad[:2].copy()
    lim = epson.limits[0, 1]
    q[1, 0] = lim - 1e-6                        # at the edge of joint 1
    cal = epson.perturbed({"theta1": -0.005})   # needs +0.005 rad more on joint 1
    comp = compensate_program(epson, cal, q)
    assert comp.ok[0] and not comp.ok[1]
    assert "limit" in comp.reasons[1]


def test_program_csv_roundtrip(tmp_path, paper_base):
    q = paper_base.circles[0].joints_rad[:4]
    prog = JointProgram(q_rad=q, names=["p1", "p2", "p3", "p4"],
                        time_s=np.array([0.0, 0.1, 0.2, 0.3]))
    path = tmp_path / "prog.csv"
    write_program_csv(path, prog)
    back = read_program_csv(path, n_joints=6)
    assert np.array_equal(back.q_rad, np.radians(np.degrees(q)))
    assert np.abs(back.q_rad - q).max() < 1e-15
    assert back.names == prog.names and np.array_equal(back.time_s, prog.time_s)
    with pytest.raises(InputError, match="exists"):
        write_program_csv(path, prog)
    write_program_csv(tmp_path / "bare.csv", JointProgram(q_rad=q))
    assert read_program_csv(tmp_path / "bare.csv").names is None


@pytest.mark.parametrize("text, match", [
    ("q1,q2,q3,q4,q5,q6\n", "no data rows"),
    ("q1,q2,q4\n1,2,3\n", "'q3' is missing"),
    ("q1,q2,q3,q4,q5,qq6\n1,2,3,4,5,6\n", "unknown column 'qq6'"),
    ("q1,q2,q3,q4,q5,q6\n1,2,3,4,5\n", "5 values for 6 columns"),
    ("q1,q2,q3,q4,q5,q6\n1,2,x,4,5,6\n", "line 2, column 'q3'"),
    ("nam,q1,q2,q3,q4,q5,q6\na,1,2,3,4,5,6\n", "Did you mean 'name'"),
    ("q1,q2,q3\n1,2,3\n", "3 joint columns for a 6-joint robot"),
    ("", "empty"),
])
def test_program_csv_errors(tmp_path, text, match):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(InputError, match=match):
        read_program_csv(path, n_joints=6)
    with pytest.raises(InputError, match="no such file"):
        read_program_csv(tmp_path / "missing.csv")


def test_q_start_changes_where_the_iteration_starts_not_the_result(epson, paper_base):
    rng = np.random.default_rng(5)
    cal = epson.perturbed({"a2": 0.05, "alpha3": 2e-4, "d4": -0.03})
    q_nom = paper_base.circles[0].joints_rad
    targets = epson.fk(q_nom)
    plain = compensate_poses(cal, targets, q_nom)
    start = plain.q + rng.normal(0.0, 1e-6, plain.q.shape)
    started = compensate_poses(cal, targets, q_nom, q_start=start)
    assert plain.ok.all() and started.ok.all()
    np.testing.assert_allclose(started.q, plain.q, atol=1e-9)
    np.testing.assert_array_equal(started.q_nominal, q_nom)   # corrections refer to q_seed
    np.testing.assert_array_equal(started.needed_rad, plain.needed_rad)


def test_linear_estimate_matches_svd_and_pinv():
    # Gram eigenvalues / LU where well conditioned, SVD / pinv elsewhere: the same values
    from dbbcal.compensation.joint_correction import _linear_estimate

    rng = np.random.default_rng(8)
    jac = rng.normal(size=(30, 6, 6))
    jac[:5, :, 5] = jac[:5, :, 4] + 1e-9 * rng.normal(size=(5, 6))   # near singular
    err = rng.normal(size=(30, 6))
    sigma, needed = _linear_estimate(jac, err)
    want_s = np.linalg.svd(jac, compute_uv=False)[:, -1]
    want_n = np.linalg.norm(np.einsum("nij,nj->ni", np.linalg.pinv(jac), err), axis=1)
    np.testing.assert_allclose(sigma, want_s, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(needed, want_n, rtol=1e-8)
    wide_s, wide_n = _linear_estimate(jac[:, :3], err[:, :3])      # position rows only
    np.testing.assert_allclose(wide_s, np.linalg.svd(jac[:, :3], compute_uv=False)[:, -1],
                               rtol=1e-12)
    np.testing.assert_allclose(wide_n, np.linalg.norm(np.einsum(
        "nij,nj->ni", np.linalg.pinv(jac[:, :3]), err[:, :3]), axis=1), rtol=1e-12)
