"""Inverse kinematics: accuracy, success rate, nearest-to-seed, paths, limits, failures."""

import numpy as np
import pytest
from kin_helpers import random_q

import dbbcal
from dbbcal.errors import UnreachableError
from dbbcal.kinematics.circle_paths import circle_points, tool_poses
from dbbcal.kinematics.ik import ik_multistart, solve_ik_detailed
from dbbcal.kinematics.transforms import rotation_log

TOL_MM = 1e-9
TOL_RAD = 1e-9
ROUNDING = 1e-12
"""The solver stops at TOL_MM by its own frames (``fk_frames``); :func:`reached` measures
with ``fk``, another kernel that agrees with it to ~1e-13 mm, so a point the solver
stopped at exactly TOL_MM may read up to this much more (mm or rad)."""


def reached(model, q, targets):
    t = model.fk(q)
    pos = np.linalg.norm(t[:, :3, 3] - targets[:, :3, 3], axis=1)
    rot = np.linalg.norm(rotation_log(targets[:, :3, :3] @ t[:, :3, :3].transpose(0, 2, 1)),
                         axis=1)
    return pos, rot


@pytest.mark.slow
@pytest.mark.parametrize("name", dbbcal.list_presets())
def test_ten_thousand_random_reachable_targets(name):
    model = dbbcal.load_robot(name)
    rng = np.random.default_rng(2026)
    q_true = random_q(model, 10_000, rng)
    targets = model.fk(q_true)
    seeds = q_true + rng.normal(0.0, 0.2, q_true.shape)
    res = solve_ik_detailed(model, targets, seeds)
    rate = res.converged.mean()
    failures = [(int(i), res.reasons[i]) for i in res.failed]
    assert rate >= 0.999, f"{name}: solved {rate:.4%}; failures: {failures}"
    assert all(r for _, r in failures)  # every failure is reported with a reason
    ok = res.converged
    pos, rot = reached(model, res.q[ok], targets[ok])
    assert pos.max() <= TOL_MM + ROUNDING and rot.max() <= TOL_RAD + ROUNDING
    assert np.all(res.q >= model.limits[:, 0]) and np.all(res.q <= model.limits[:, 1])


def test_solution_is_the_one_nearest_the_seed():
    model = dbbcal.load_robot("puma560-mdh")
    rng = np.random.default_rng(7)
    q_true = random_q(model, 500, rng)
    # away from singularities (where two solutions merge and "nearest" is ill-posed):
    # keep poses whose length-weighted joint Jacobian has a condition number below 100
    jac = model.joint_jacobian(q_true)
    jac[:, 3:] *= 500.0
    sv = np.linalg.svd(jac, compute_uv=False)
    q_true = q_true[sv[:, -1] / sv[:, 0] > 0.01]
    assert len(q_true) > 100
    seeds = q_true + rng.normal(0.0, 0.05, q_true.shape)
    q = model.ik(model.fk(q_true), seeds)
    np.testing.assert_allclose(q, q_true, atol=1e-7)


def test_revolute_result_is_moved_by_whole_turns_towards_the_seed():
    model = dbbcal.load_robot("ur5e")  # limits +-360 deg: two turns available
    q_true = np.array([0.3, -1.2, 1.1, -0.4, 1.2, -0.5])
    seed = q_true + np.array([0, 0, 0, 0, 0, 2 * np.pi]) + 0.01
    q = model.ik(model.fk(q_true), seed)
    assert q[5] == pytest.approx(q_true[5] + 2 * np.pi, abs=1e-9)


def test_position_only_and_single_target_shapes():
    model = dbbcal.load_robot("epson-c4-a901")
    q_true = np.deg2rad([10.0, -30.0, 40.0, 5.0, 20.0, 60.0])
    p = model.fk_positions(q_true)
    q = model.ik(p, q_true + 0.1, position_only=True)
    assert q.shape == (6,)
    np.testing.assert_allclose(model.fk_positions(q), p, atol=TOL_MM)


def test_continuous_path_on_a_paper_circle_stays_on_one_branch():
    model = dbbcal.load_robot("epson-c4-a901")
    angles = np.deg2rad(np.linspace(-90.0, 270.0, 721))
    targets = tool_poses(circle_points([245.0, 511.0, 120.0], 150.0, angles),
                         np.deg2rad([180.0, 0.0, 0.0]))
    seed = ik_multistart(model, targets[0])
    q = model.ik(targets, seed, path=True)
    pos, rot = reached(model, q, targets)
    assert pos.max() <= TOL_MM and rot.max() <= TOL_RAD
    step = np.abs(np.diff(q, axis=0)).max()
    assert step < np.deg2rad(2.0)  # 0.5 deg of bar angle never needs a joint jump


def test_unreachable_targets_are_named_with_reasons():
    model = dbbcal.load_robot("epson-c4-a901")
    good = model.fk(np.deg2rad([0.0, -30.0, 40.0, 0.0, 15.0, 90.0]))
    far = good.copy()
    far[:3, 3] = [3000.0, 0.0, 500.0]
    with pytest.raises(UnreachableError) as info:
        model.ik(np.stack([good, far, good]), np.deg2rad([0.0, -30.0, 40.0, 0.0, 15.0, 90.0]))
    assert info.value.indices == [1]
    assert "out of reach" in info.value.reasons[0]
    assert "#1 (out of reach" in str(info.value)


def test_joint_limits_are_respected_and_reported():
    model = dbbcal.load_robot("epson-c4-a901")  # joint 1 limited to +-170 deg
    q_out = np.deg2rad([178.0, -30.0, 40.0, 0.0, 15.0, 90.0])
    target = model.fk(q_out)
    res = solve_ik_detailed(model, target[None], np.deg2rad([160.0, -30.0, 40.0, 0.0, 15.0,
                                                             90.0]), restarts=0)
    assert np.all(np.abs(res.q[:, 0]) <= np.deg2rad(170.0) + 1e-12)
    assert not res.converged[0]
    expected = "joint limit (joint 1 needs 178.00 deg outside [-170.00 deg, 170.00 deg]"
    assert expected in res.reasons[0]
    # without limits the same target is reached
    free = solve_ik_detailed(model, target[None], np.deg2rad([160.0, -30.0, 40.0, 0.0, 15.0,
                                                              90.0]), respect_limits=False)
    assert free.converged[0]


@pytest.mark.parametrize("bad", [np.zeros(5), np.full(6, np.nan)])
def test_ik_bad_seed_or_target(bad):
    model = dbbcal.load_robot("epson-c4-a901")
    with pytest.raises(ValueError, match=r"\(N, 6\)"):
        model.ik(np.eye(4), bad)
    with pytest.raises(ValueError, match=r"\(N, 4, 4\)"):
        model.ik(np.zeros((3, 3)), np.zeros(6))


def test_damped_step_matches_the_svd_filter():
    # normal-system steps equal the SVD filter s / (s^2 + lam s_1^2); ill-conditioned and
    # wide (position-only) Jacobians included
    from dbbcal.kinematics.ik_newton import damped_step as _damped_step
    from dbbcal.kinematics.ik_newton import svd_step as _svd_step

    rng = np.random.default_rng(3)
    jac = rng.normal(size=(40, 6, 6))
    jac[:10, :, 5] = jac[:10, :, 4] * (1 + 1e-10)      # nearly singular: SVD fallback
    err = rng.normal(size=(40, 6))
    for lam in (0.0, 1e-15, 1e-6, 1.0):
        lam_v = np.full(40, lam)
        want = _svd_step(jac, err, lam_v)
        got = _damped_step(jac, err, lam_v)
        scale = np.linalg.norm(want, axis=1)[:, None]
        np.testing.assert_allclose(got[10:], want[10:], atol=1e-9 * scale[10:].max())
        np.testing.assert_allclose(got[:10], want[:10], atol=1e-12 * scale[:10].max())
        wide = jac[10:, :3]
        np.testing.assert_allclose(_damped_step(wide, err[10:, :3], lam_v[10:]),
                                   _svd_step(wide, err[10:, :3], lam_v[10:]), atol=1e-9)
