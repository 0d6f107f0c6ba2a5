"""The analytic Jacobians against complex-step and central differences (relative 1e-9)."""

import numpy as np
import pytest
from kin_helpers import custom_models, perturbed_model, random_q

import dbbcal
from dbbcal.kinematics.fk import fk_frames
from dbbcal.kinematics.transforms import rotation_log


def all_models():
    rng = np.random.default_rng(21)
    return [perturbed_model(n, rng) for n in dbbcal.list_presets()] + custom_models()


def complex_step_position_jacobian(model, q, h=1e-30):
    """d p / d params by complex step: exact to rounding, no subtraction error."""
    jac = np.empty((q.shape[0], 3, model.params.size))
    for k in range(model.params.size):
        p = model.params.astype(complex)
        p[k] += 1j * h
        _, tool = fk_frames(model, q, p)
        jac[:, :, k] = tool[:, :, 3].imag / h
    return jac


@pytest.mark.parametrize("model", all_models(), ids=lambda m: m.name)
def test_position_jacobian_matches_complex_step(model):
    q = random_q(model, 50, np.random.default_rng(4))
    jac = model.param_jacobian(q)
    ref = complex_step_position_jacobian(model, q)
    scale = np.linalg.norm(ref, axis=1, keepdims=True).max(axis=2, keepdims=True)
    assert np.max(np.abs(jac - ref) / scale) < 1e-9
    # the single-pose form agrees with the batch
    np.testing.assert_allclose(model.param_jacobian(q[3]), jac[3], rtol=0, atol=1e-12)


@pytest.mark.parametrize("model", all_models(), ids=lambda m: m.name)
def test_orientation_jacobian_matches_central_differences(model):
    q = random_q(model, 20, np.random.default_rng(6))
    jac = model.pose_param_jacobian(q)
    r0 = model.fk(q)[:, :3, :3]
    h = 1e-6  # truncation ~h^2 = 1e-12 rad, rounding ~1e-16/h = 1e-10: both below 1e-9
    for k in range(model.params.size):
        d = np.zeros(model.params.size)
        d[k] = h
        rp = model.with_params(model.params + d).fk(q)[:, :3, :3]
        rm = model.with_params(model.params - d).fk(q)[:, :3, :3]
        num = (rotation_log(rp @ r0.transpose(0, 2, 1))
               - rotation_log(rm @ r0.transpose(0, 2, 1))) / (2 * h)
        np.testing.assert_allclose(jac[:, 3:, k], num, atol=1e-9)


@pytest.mark.parametrize("model", all_models(), ids=lambda m: m.name)
def test_joint_jacobian_matches_central_differences(model):
    q = random_q(model, 30, np.random.default_rng(8))
    jac = model.joint_jacobian(q)
    t0 = model.fk(q)
    h = 1e-6
    for j in range(model.n_joints):
        dq = np.zeros(model.n_joints)
        dq[j] = h
        tp, tm = model.fk(q + dq), model.fk(q - dq)
        lin = (tp[:, :3, 3] - tm[:, :3, 3]) / (2 * h)
        ang = (rotation_log(tp[:, :3, :3] @ t0[:, :3, :3].transpose(0, 2, 1))
               - rotation_log(tm[:, :3, :3] @ t0[:, :3, :3].transpose(0, 2, 1))) / (2 * h)
        # rounding of positions ~1e3 mm: 1e3 * 2.2e-16 / (2h) ~ 1e-7 mm/rad
        np.testing.assert_allclose(jac[:, :3, j], lin, atol=5e-7)
        np.testing.assert_allclose(jac[:, 3:, j], ang, atol=1e-9)


def test_jacobian_shapes_and_zero_columns_of_epson():
    m = dbbcal.load_robot("epson-c4-a901")
    q = random_q(m, 7, np.random.default_rng(0))
    assert m.param_jacobian(q).shape == (7, 3, 36)
    assert m.pose_param_jacobian(q).shape == (7, 6, 36)
    assert m.joint_jacobian(q).shape == (7, 6, 6)
    assert m.param_jacobian(q[0]).shape == (3, 36)
    # theta6 spins the tool about its own axis, which holds the tool-ball centre:
    # its position column is exactly zero (an "unrecognised" parameter)
    assert np.all(m.param_jacobian(q)[:, :, m.param_index["theta6"]] == 0.0) or np.allclose(
        m.param_jacobian(q)[:, :, m.param_index["theta6"]], 0.0, atol=1e-10)
