"""Pose data in the identification: the pose block's and the tool points' Jacobian against
complex-step differences, the rigid station fit, K-fold by pose, recovery of a geometric
truth (tool points and stations included), and the gauge moving the stations."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest

import dbbcal
from dbbcal.identification.blocks import blocks_from_campaign
from dbbcal.identification.cv_folds import MIN_FOLDS, blocked_folds, leave_setups_out
from dbbcal.identification.identify import calibrate_campaign, campaign_extensions
from dbbcal.identification.observations import ObservationModel
from dbbcal.identification.pose_block import PoseBlock, kabsch, station_matrix
from dbbcal.simulate.effects import default_effects
from dbbcal.simulate.poses import PoseCellConfig, write_virtual_pose_campaign

H = 1e-30  # complex step


@pytest.fixture(scope="module")
def geometric(tmp_path_factory):
    """A virtual tracker campaign of a purely geometric robot, 30 poses, two stations,
    noise 1 nm: the truth can be recovered to the noise."""
    out = tmp_path_factory.mktemp("pose") / "c"
    cfg = PoseCellConfig(seed=11, n_poses=30, stations=2, noise_mm=1e-6,
                         effects=default_effects().off())
    write_virtual_pose_campaign(out, cfg)
    return dbbcal.read_campaign(out / "campaign.toml"), json.loads(
        (out / "truth.json").read_text()), dbbcal.load_robot(out / "true_robot.toml")


def _obs(campaign, columns=None):
    robot = campaign.robot
    cols = list(range(robot.n_kinematic + 6)) if columns is None else columns
    return ObservationModel(robot, blocks_from_campaign(campaign), columns=cols,
                            extensions=campaign_extensions(campaign))


def test_jacobian_against_complex_step(geometric):
    campaign, _, _ = geometric
    obs = _obs(campaign)
    assert obs.param_names[-9:] == [f"SMR{i}:{c}" for i in (1, 2, 3) for c in "xyz"]
    assert [n.rsplit(":", 1)[1] for n in obs.nuisance_names] == ["tx", "ty", "tz", "rx",
                                                                 "ry", "rz"] * 2
    rng = np.random.default_rng(5)
    x = obs.x0() + rng.normal(size=obs.x0().size) * 1e-3
    nu = obs.nuisance0 + rng.normal(size=obs.nuisance0.size) * 1e-2
    r, jk, jn = obs.jacobians(x, nu)
    w = obs.weights
    for k in range(x.size):
        dx = np.zeros(x.size, complex)
        dx[k] = 1j * H
        d = obs.predict(x + dx, nu).imag / H * w
        assert np.abs(d - jk[:, k]).max() <= 1e-9 * max(1.0, np.abs(jk[:, k]).max()), \
            obs.param_names[k]
    for k in range(nu.size):
        dn = np.zeros(nu.size, complex)
        dn[k] = 1j * H
        d = obs.predict(x, nu + dn).imag / H * w
        assert np.abs(d - jn[:, k]).max() <= 1e-9 * max(1.0, np.abs(jn[:, k]).max()), \
            obs.nuisance_names[k]
    np.testing.assert_allclose(r, (obs.measured - obs.predict(x, nu)) * w)


def test_readings_are_the_station_times_the_point(geometric):
    campaign, truth, true = geometric
    obs = _obs(campaign)
    b = obs.blocks[0]
    assert isinstance(b, PoseBlock) and b.placed
    # predicted with the true robot, points and the true placement = measured (1 nm noise)
    x = obs.x0()
    x[:true.n_kinematic + 6] = true.params[:true.n_kinematic + 6]
    for i, p in enumerate(("SMR1", "SMR2", "SMR3")):
        x[obs.n_robot + 3 * i:obs.n_robot + 3 * i + 3] = (
            np.array(truth["tool_points_true_mm"][p]) - campaign.tool_points[p])
    nu = obs.nuisance0.copy()
    for blk, ns in zip(obs.blocks, obs._nuis_slices, strict=True):
        t = np.array(truth["stations"][blk.station]["instrument_from_base"])
        r = t[:3, :3] @ blk.r0.T
        from dbbcal.identification.pose_block import _rpy

        nu[ns] = np.concatenate([t[:3, 3], _rpy(r)])
        np.testing.assert_allclose(station_matrix(nu[ns], blk.r0), t, atol=1e-12)
    assert np.abs(obs.measured - obs.predict(x, nu)).max() < 1e-5


def test_station_fit_is_the_rigid_fit(geometric):
    campaign, _, _ = geometric
    obs = _obs(campaign)
    b = obs.blocks[0]
    p = obs.positions_at(obs.x0())[:, obs._pose_slices[0]]
    nu = b.fit_station(p, b.nuisance_start() + 0.3, np.ones(6, bool))
    r, t = kabsch(p.T, b.measured)
    np.testing.assert_allclose(station_matrix(nu, b.r0)[:3, :3], r, atol=1e-12)
    np.testing.assert_allclose(nu[:3], t, atol=1e-9)
    # with some components held, Gauss-Newton on the others only, never worse
    held = np.array([True, True, False, True, False, True])
    start = nu + 0.01
    part = b.fit_station(p, start, held)
    assert np.array_equal(part[~held], start[~held])
    cost = lambda v: float(np.sum((b.predict(p, v, 0.0)[0] - b.measured_rows()) ** 2))  # noqa: E731
    assert cost(part) < cost(start)


def test_folds_keep_the_points_of_a_pose_together(geometric):
    campaign, _, _ = geometric
    obs = _obs(campaign)
    pose_of_row = np.empty(obs.n_rows, dtype=object)
    for b, rs in zip(obs.blocks, obs._row_slices, strict=True):
        pose_of_row[rs] = np.tile(np.array(b.pose_ids, dtype=object), 3)
    # both fold plans of the selection: the stations are not folds of their own
    for plan in (leave_setups_out(obs), blocked_folds(obs, {})):
        assert len(plan.folds) == MIN_FOLDS
        rows = np.concatenate([f.test for f in plan.folds])
        assert np.array_equal(np.sort(rows), np.arange(obs.n_rows))    # every row once
        for f in plan.folds:
            assert np.array_equal(np.sort(f.test), np.flatnonzero(~f.train))  # no buffer
            inside = set(pose_of_row[f.test])
            outside = set(pose_of_row[f.train])
            assert inside and not inside & outside


def test_a_geometric_truth_is_recovered(geometric):
    campaign, truth, true = geometric
    res = calibrate_campaign(campaign)            # the default rule, CV by pose
    assert res.applied and res.residual_rms_after_mm < 1e-4
    # cross-validated by pose: every pose reading has a held-out residual, and those
    # reproduce the readings (tool points and stations fitted on the training poses)
    assert "pose" in json.dumps(res.combination_fit.cv["folds"])
    pose_rows = {b.name: b.n_rows for b in blocks_from_campaign(campaign) if b.kind == "pose"}
    assert {k: v.size for k, v in res.combination_fit.held_out_poses.items()} == pose_rows
    for b in res.combination_fit.held_out_poses.values():
        assert np.abs(b).max() < 1e-3
    cal = res.calibrated
    for name in ("SMR1", "SMR2", "SMR3"):
        assert name in cal.tool_points
    # absolute positions are not what an instrument frame determines: compare the
    # distances between points of the calibrated and the true robot at new poses
    rng = np.random.default_rng(2)
    q = rng.uniform(-1.0, 1.0, size=(20, 6))
    for a, b in (("SMR1", "SMR2"), ("SMR2", "SMR3")):
        pa_c, pb_c = cal.at_point(a).fk_positions(q), cal.at_point(b).fk_positions(q)
        tp = truth["tool_points_true_mm"]
        pa_t = true.with_tool_points(tp).at_point(a).fk_positions(q)
        pb_t = true.with_tool_points(tp).at_point(b).fk_positions(q)
        np.testing.assert_allclose(np.linalg.norm(pa_c - pb_c, axis=1),
                                   np.linalg.norm(pa_t - pb_t, axis=1), atol=1e-4)
    # shape over a volume: after a rigid fit the calibrated points match the truth
    pc = cal.at_point("SMR2").fk_positions(q)
    pt = true.with_tool_points(truth["tool_points_true_mm"]).at_point("SMR2").fk_positions(q)
    r, t = kabsch(pc, pt)
    assert np.abs(pc @ r.T + t - pt).max() < 1e-3


def test_base_frame_data_fit_the_base_and_leave_no_gauge(tmp_path):
    cfg = PoseCellConfig(seed=4, n_poses=25, frame="base", noise_mm=1e-6,
                         effects=default_effects().off(),
                         errors={"a2": 0.3, "theta3": 2e-4, "base_x": 0.4, "base_rz": 3e-4})
    write_virtual_pose_campaign(tmp_path / "c", cfg)
    campaign = dbbcal.read_campaign(tmp_path / "c" / "campaign.toml")
    res = calibrate_campaign(campaign)
    assert "base_x" in res.param_names and res.applied
    assert res.combination_fit.gauge["determined_directions"] == 6
    truth = json.loads((tmp_path / "c" / "truth.json").read_text())
    true = dbbcal.load_robot(tmp_path / "c" / "true_robot.toml").with_tool_points(
        truth["tool_points_true_mm"])
    q = np.random.default_rng(1).uniform(-1.0, 1.0, size=(20, 6))
    err = np.linalg.norm(res.calibrated.at_point("SMR1").fk_positions(q)
                         - true.at_point("SMR1").fk_positions(q), axis=1)
    assert err.max() < 1e-3                       # absolute, no rigid fit needed


def test_calibrated_robot_file_carries_the_points(geometric, tmp_path):
    campaign, _, _ = geometric
    res = calibrate_campaign(campaign)
    res.write_robot(tmp_path / "cal.toml")
    doc = tomllib.loads((tmp_path / "cal.toml").read_text())
    assert set(doc["tool_points"]) == {"SMR1", "SMR2", "SMR3"}
    back = dbbcal.load_robot(tmp_path / "cal.toml")
    assert dict(back.tool_points) == dict(res.calibrated.tool_points)
    np.testing.assert_array_equal(back.tool, campaign.robot.tool)    # [tool] held


def test_pose_standard_errors_cluster_by_pose_not_by_row_order(geometric):
    """The standard errors of pose data take the poses as independent clusters: the sum
    over poses of the squared pattern-weighted residual of each pose, floored at the
    instrument's white noise; reordering the poses in the file changes nothing (the
    autocorrelation along a circle's path has no meaning for static poses)."""
    from dbbcal.identification.combinations import _pose_cluster_variance
    from dbbcal.identification.noise import setup_noise

    campaign, _, _ = geometric
    obs = _obs(campaign)
    b = obs.blocks[0]
    n = b.n_samples
    rng = np.random.default_rng(2)
    u = rng.normal(size=(3 * n, 4))
    e = rng.normal(size=3 * n) * 0.1
    got = _pose_cluster_variance(b, u, e, 0.0)
    pose = np.tile(np.array(b.pose_ids, dtype=object), 3)
    want = sum((u[pose == p] * e[pose == p, None]).sum(axis=0) ** 2 for p in set(b.pose_ids))
    np.testing.assert_allclose(got, want, rtol=1e-12)
    perm = rng.permutation(n)                      # the samples in another order
    rows = np.concatenate([perm + c * n for c in range(3)])
    shuffled = PoseBlock(name=b.name, q=b.q[perm], measured=b.measured[perm],
                         point_index=b.point_index[perm], point_names=b.point_names,
                         points_mm=b.points_mm, pose_ids=tuple(np.array(b.pose_ids)[perm]),
                         frame=b.frame, instrument=b.instrument, noise_mm=b.noise_mm,
                         setup=b.setup, r0=b.r0, t0=b.t0)
    np.testing.assert_allclose(_pose_cluster_variance(shuffled, u[rows], e[rows], 0.0), got,
                               rtol=1e-12)
    floor = 1.0                                    # a floor far above: the white variance
    np.testing.assert_allclose(_pose_cluster_variance(b, u, e, floor),
                               (u * u).sum(axis=0), rtol=1e-12)
    # and the noise of a pose set has no autocorrelation time along the file (a residual
    # that varies slowly along the rows would give a path a long one)
    slow = np.sin(np.arange(obs.n_rows) / 20.0)
    assert all(s.tau == 1.0 for s in setup_noise(obs, slow))
