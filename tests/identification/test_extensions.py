"""Model extensions (parameters beyond the geometry): their Jacobian columns against
complex-step differences on every block kind, a joint offset equal to the joint's theta,
a fit that recovers an extension's value, and bad extensions."""

from __future__ import annotations

import numpy as np
import pytest

from dbbcal.errors import InputError
from dbbcal.identification.blocks import blocks_from_campaign
from dbbcal.identification.extensions import LinearJointOffsets, joint_jacobian_t
from dbbcal.identification.identify import calibrate_campaign
from dbbcal.identification.observations import ObservationModel, observation_block
from dbbcal.kinematics.fk import fk_frames_t
from dbbcal.kinematics.jacobian import joint_jacobian

H = 1e-30  # complex step


def _constant_offsets(joints):
    """One parameter per listed joint (0-based): a constant offset of that joint, rad."""
    def basis(obs):
        b = np.zeros((obs.q.shape[0], obs.q.shape[1], len(joints)))
        for k, j in enumerate(joints):
            b[:, j, k] = 1.0
        return b
    return LinearJointOffsets("offsets", [f"offset:j{j + 1}" for j in joints], basis)


def _lag_like(obs):
    """A basis that varies along the samples (a stand-in for a velocity term): joint 2 and
    3 offsets proportional to sin(q1) and cos(q2), rad per unit."""
    b = np.zeros((obs.q.shape[0], obs.q.shape[1], 2))
    b[:, 1, 0] = np.sin(obs.q[:, 0])
    b[:, 2, 1] = np.cos(obs.q[:, 1])
    return b


def _mixed(epson, paper_base, extensions):
    rng = np.random.default_rng(3)
    blocks = blocks_from_campaign(paper_base)[:3]
    q = paper_base.circles[0].joints_rad[:8]
    blocks.append(observation_block("axis", "X", q, rng.normal(size=8),
                                    origin_mm=[0, 600, 120], direction=[1.0, 0.3, -0.1],
                                    sigma_mm=0.002))
    blocks.append(observation_block("xyz", "XYZ", q, rng.normal(size=(8, 3))))
    return ObservationModel(epson, blocks, bar_offset=True, extensions=extensions)


def test_joint_jacobian_t_is_the_kinematics_joint_jacobian(epson, paper_base):
    q = paper_base.circles[2].joints_rad
    frames, tool = fk_frames_t(epson, q)
    mine = joint_jacobian_t(epson.prismatic, frames, tool)
    ref = joint_jacobian(epson, q)[:, :3]                  # (N, 3, n)
    assert np.abs(mine.transpose(2, 0, 1) - ref).max() < 1e-9


def test_extension_columns_against_complex_step(epson, paper_base):
    ext = [_constant_offsets([0, 3]),
           LinearJointOffsets("lag", ["lag:a", "lag:b"], _lag_like, unit_mm=1.0)]
    obs = _mixed(epson, paper_base, ext)
    assert obs.param_names[-4:] == ["offset:j1", "offset:j4", "lag:a", "lag:b"]
    assert obs.n_robot == epson.n_kinematic
    rng = np.random.default_rng(7)
    x = obs.x0() + rng.normal(size=obs.x0().size) * 1e-3
    nu = obs.nuisance0 + rng.normal(size=obs.nuisance0.size) * 0.05
    r, jk, jn = obs.jacobians(x, nu)
    assert jk.shape == (obs.n_rows, x.size)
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
        d = obs.predict(x.astype(complex), nu + dn).imag / H * w
        assert np.abs(d - jn[:, k]).max() <= 1e-11, obs.nuisance_names[k]
    # a subset in any order gives those columns in that order
    sub = [x.size - 1, 2, x.size - 4]
    _, js, _ = obs.jacobians(x, nu, subset=sub)
    assert np.array_equal(js, jk[:, sub])
    # the residuals of real values equal those of the complex evaluation's real part
    assert np.allclose(r, (obs.measured - obs.predict(x.astype(complex), nu).real) * w,
                       rtol=0, atol=1e-9)


def test_a_constant_joint_offset_is_the_joints_theta(epson, paper_base):
    """Joint 2's constant offset moves the tool exactly as theta2 does: same predictions,
    same column."""
    obs = _mixed(epson, paper_base, [_constant_offsets([1])])
    x = obs.x0()
    x_ext = x.copy()
    x_ext[-1] = 2e-3
    i_theta = obs.param_names.index("theta2")
    x_theta = x.copy()
    x_theta[i_theta] += 2e-3
    nu = obs.nuisance0
    assert np.allclose(obs.predict(x_ext, nu), obs.predict(x_theta, nu), rtol=0, atol=1e-9)
    _, jk, _ = obs.jacobians(x, nu)
    assert np.allclose(jk[:, -1], jk[:, i_theta], rtol=0, atol=1e-9)
    robot, ext = obs.split(x_ext)
    assert np.array_equal(robot, epson.params) and ext == {"offsets": pytest.approx([2e-3])}
    assert obs.extension_groups()["family"].tolist() == [x.size - 1]


def test_unit_mm_scales_levers_by_the_characteristic_length(epson, paper_base):
    ext = LinearJointOffsets("e", ["e:a", "e:b"], _lag_like, unit_mm=[1.0, 2.0],
                             lever=[True, False])
    obs = _mixed(epson, paper_base, [ext])
    u = obs.unit_mm(500.0)
    assert u[-2:].tolist() == [500.0, 2.0]
    assert u[:obs.n_robot].tolist() == np.where(epson.is_length[:epson.n_kinematic],
                                                1.0, 500.0).tolist()


def test_fit_recovers_an_extension_value(epson, paper_base):
    """xyz data made with joint-2/3 offsets of the lag-like basis: the columns fit with the
    extension finds its values to rounding, and writes them to the result."""
    truth = np.array([3e-4, -2e-4])
    probe = ObservationModel(epson, blocks_from_campaign(paper_base), extensions=[
        LinearJointOffsets("lag", ["lag:a", "lag:b"], _lag_like)])
    q_eff = probe.effective_joints(np.concatenate([probe.x0()[:probe.n_robot], truth]))
    p = epson.fk_positions(q_eff)
    from dataclasses import replace

    from dbbcal.metrology.circle_io import CircleData
    start = 0
    circles = []
    for c in paper_base.circles:
        n = c.joints_rad.shape[0]
        circles.append(replace(c, data=CircleData(angle_deg=c.data.angle_deg,
                                                  xyz_mm=p[start:start + n].copy(),
                                                  joints_deg=c.data.joints_deg)))
        start += n
    camp = replace(paper_base, circles=circles)
    res = calibrate_campaign(camp, rule="columns", extensions=[
        LinearJointOffsets("lag", ["lag:a", "lag:b"], _lag_like)])
    assert res.extension_values["lag"] == pytest.approx(truth, abs=1e-9)
    assert res.residual_rms_after_mm < 1e-7
    d = res.to_json_dict()
    assert set(d["extension_params"]) == {"lag:a", "lag:b"}
    assert "lag:a" not in d["params"]


def test_bad_extensions_are_input_errors(epson, paper_base):
    blocks = blocks_from_campaign(paper_base)[:2]
    with pytest.raises(InputError, match="not a model extension"):
        ObservationModel(epson, blocks, extensions=[object()])
    with pytest.raises(InputError, match="already taken"):
        ObservationModel(epson, blocks, extensions=[
            LinearJointOffsets("a", ["theta2"], lambda o: np.zeros((*o.q.shape, 1)))])
    with pytest.raises(InputError, match="expected"):
        ObservationModel(epson, blocks, extensions=[
            LinearJointOffsets("a", ["a:1"], lambda o: np.zeros((3, 3, 1)))])
    with pytest.raises(InputError, match="group"):
        LinearJointOffsets("a", ["a:1"], _lag_like, group="other")


def test_basis_columns_are_einsums_sums_bit_for_bit():
    """The families' position columns summed joint by joint equal numpy's einsum of the
    same contraction to the bit (the same products summed in the same order), real and
    complex (the complex step), for the sizes of the families (k = 1..12)."""
    from dbbcal.identification.extensions import basis_columns

    rng = np.random.default_rng(7)
    for k in (1, 4, 12):
        jq = rng.normal(size=(3, 6, 257))
        basis = rng.normal(size=(257, 6, k))
        want = np.einsum("anN,Nnk->akN", jq, basis)
        assert np.array_equal(basis_columns(jq, basis), want)
        jc = jq + 1j * rng.normal(size=jq.shape)
        assert np.array_equal(basis_columns(jc, basis), np.einsum("anN,Nnk->akN", jc, basis))
