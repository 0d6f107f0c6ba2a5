"""The frames FK, the joint Jacobian and the IK iteration give the bits of their plain
forms: one numpy call per joint and column, the Jacobian component by component, the
IK gathering its active rows from the batch's arrays every iteration (the forms before
their calls were cut down). Every array is compared to the bit, not to a tolerance: the
campaign design breaks mirror-image ties by rounding, so a faster kernel must not move
a single bit."""

import numpy as np
import pytest
from kin_helpers import custom_models, perturbed_model, random_q

import dbbcal
from dbbcal.kinematics import ik, ik_newton
from dbbcal.kinematics.chain import workspace
from dbbcal.kinematics.fk import fk_frames, fk_frames_t, frames_cos_sin
from dbbcal.kinematics.jacobian import joint_jacobian_from_frames, joint_jacobian_t
from dbbcal.kinematics.transforms import half_angle_cos_sin, rotation_log


def models():
    rng = np.random.default_rng(23)
    return [perturbed_model(n, rng) for n in dbbcal.list_presets()] + custom_models()


def plain_frames_t(model, q, segs=None):
    """Joint by joint: the cos and sin of each joint, then each column of the turn."""
    segs = workspace(model).segments if segs is None else segs
    dtype = np.result_type(segs[0].dtype, float)
    n_pose, n = q.shape[0], model.n_joints
    frames = np.empty((n + 1, 3, 4, n_pose), dtype=dtype)
    frames[0] = np.eye(4, dtype=dtype)[:3, :, None]
    frames[1] = segs[0][:3, :, None]
    tmp = np.empty((2, 3, n_pose), dtype=dtype)
    for j in range(n):
        m = frames[j + 1]
        if j > 0:
            np.matmul(segs[j].T, frames[j], out=m)
        qj = q[:, j]
        if model.prismatic[j]:
            m[:, 3] += qj * m[:, 2]
        else:
            c, s = half_angle_cos_sin(qj)
            col0, col1 = m[:, 0], m[:, 1]
            np.multiply(c, col0, out=tmp[0])
            np.multiply(s, col1, out=tmp[1])
            np.multiply(s, col0, out=col0)
            np.multiply(c, col1, out=col1)
            np.subtract(col1, col0, out=col1)
            np.add(tmp[0], tmp[1], out=col0)
    return frames, np.matmul(segs[n].T, frames[n])


def plain_joint_jacobian(model, frames, tool):
    """From the poses-first frames, the cross product component by component."""
    p = tool[:, :, 3]
    z = frames[1:, :, :, 2].transpose(1, 0, 2)
    o = frames[1:, :, :, 3].transpose(1, 0, 2)
    d = p[:, None, :] - o
    jac = np.empty((z.shape[0], 6, z.shape[1]))
    jac[:, 0] = z[..., 1] * d[..., 2] - z[..., 2] * d[..., 1]
    jac[:, 1] = z[..., 2] * d[..., 0] - z[..., 0] * d[..., 2]
    jac[:, 2] = z[..., 0] * d[..., 1] - z[..., 1] * d[..., 0]
    jac[:, 3:] = z.transpose(0, 2, 1)
    pris = model.prismatic
    if pris.any():
        jac[:, :3, pris] = z[:, pris].transpose(0, 2, 1)
        jac[:, 3:, pris] = 0.0
    return jac


@pytest.mark.parametrize("model", models(), ids=lambda m: m.name)
def test_frames_and_joint_jacobian_have_the_plain_forms_bits(model):
    rng = np.random.default_rng(3)
    for n_pose in (1, 2, 7, 40, 301):
        q = random_q(model, n_pose, rng)
        frames, tool = fk_frames_t(model, q)
        ref_frames, ref_tool = plain_frames_t(model, q)
        np.testing.assert_array_equal(frames, ref_frames)
        np.testing.assert_array_equal(tool, ref_tool)
        again, _ = fk_frames_t(model, q, cos_sin=frames_cos_sin(model.prismatic, q))
        np.testing.assert_array_equal(again, ref_frames)
        jac = joint_jacobian_t(model.prismatic, frames, tool)
        assert jac.flags.c_contiguous and jac.shape == (n_pose, 6, model.n_joints)
        np.testing.assert_array_equal(jac, plain_joint_jacobian(model, *fk_frames(model, q)))
        np.testing.assert_array_equal(joint_jacobian_from_frames(model, *fk_frames(model, q)),
                                      jac)


@pytest.mark.parametrize("model", models()[-2:], ids=lambda m: m.name)
def test_complex_step_frames_have_the_plain_forms_bits(model):
    """With complex parameters (the complex-step checks) the turn keeps its four calls."""
    from dbbcal.kinematics.chain import chain_form

    q = random_q(model, 9, np.random.default_rng(8))
    params = model.params.astype(complex)
    params[2] += 1e-20j
    frames, tool = fk_frames_t(model, q, params)
    ref_frames, ref_tool = plain_frames_t(model, q, chain_form(model, params)[0])
    np.testing.assert_array_equal(frames, ref_frames)
    np.testing.assert_array_equal(tool, ref_tool)


def test_row_norms_are_numpys_norms_to_the_bit():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(50, 3)) * 10.0 ** rng.integers(-8, 8, (50, 1))
    for a in (x, np.asfortranarray(x), x[::2], np.ascontiguousarray(x.T).T):
        np.testing.assert_array_equal(ik_newton.row_norms(a), np.linalg.norm(a, axis=1))


def plain_errors(model, q, tgt, position_only, w):
    frames, tool = fk_frames(model, q)
    e_pos = tgt[:, :3, 3] - tool[:, :, 3] if not position_only else tgt - tool[:, :, 3]
    jac = plain_joint_jacobian(model, frames, tool)
    if position_only:
        return e_pos, np.zeros(len(q)), e_pos, jac[:, :3]
    e_rot = rotation_log(tgt[:, :3, :3] @ tool[:, :, :3].transpose(0, 2, 1))
    e = np.concatenate([e_pos, w * e_rot], axis=1)
    jac[:, 3:] *= w
    return e_pos, np.linalg.norm(e_rot, axis=1), e, jac


def plain_damped_step(jac, err, lam):
    m, n = jac.shape[1:]
    jt = jac.transpose(0, 2, 1)
    gram = jac @ jt if m < n else jt @ jac
    ev = np.linalg.eigvalsh(gram)
    mu = lam * ev[:, -1]
    k = gram.shape[1]
    gram[:, np.arange(k), np.arange(k)] += mu[:, None]
    ok = ev[:, -1] + mu < ik_newton.STEP_COND_MAX * (np.maximum(ev[:, 0], 0.0) + mu)
    dq = np.empty((jac.shape[0], n))
    if np.any(ok):
        if m < n:
            dq[ok] = np.einsum("nij,nj->ni", jt[ok],
                               np.linalg.solve(gram[ok], err[ok][..., None])[..., 0])
        else:
            rhs = np.einsum("nji,nj->ni", jac[ok], err[ok])
            dq[ok] = np.linalg.solve(gram[ok], rhs[..., None])[..., 0]
    if not np.all(ok):
        dq[~ok] = ik_newton.svd_step(jac[~ok], err[~ok], lam[~ok])
    return dq


def plain_solve_batch(model, tgt, seed, position_only, max_iter=100, respect_limits=True):
    """The iteration indexing the batch's arrays by the active rows (q, errors, iterations)."""
    n_tgt = seed.shape[0]
    lo, hi = (model.limits[:, 0], model.limits[:, 1]) if respect_limits else (-np.inf, np.inf)
    w = ik._rotation_weight(model)
    q = np.clip(ik._into_limits(model, seed) if respect_limits else seed, lo, hi)
    iters = np.zeros(n_tgt, dtype=int)
    lam, nu = np.full(n_tgt, 1e-6), np.full(n_tgt, 2.0)
    active = np.arange(n_tgt)
    e_pos, rot_err, e, jac = plain_errors(model, q, tgt, position_only, w)
    cost = np.einsum("ij,ij->i", e, e)
    pos_err = np.linalg.norm(e_pos, axis=1)
    for _ in range(max_iter):
        active = active[~((pos_err[active] <= 1e-9) & (rot_err[active] <= 1e-9))]
        if active.size == 0:
            break
        iters[active] += 1
        ja, ea = jac[active], e[active]
        dq = plain_damped_step(ja, ea, lam[active])
        if respect_limits:
            blocked = (q[active] + dq < lo) | (q[active] + dq > hi)
            if np.any(blocked):
                rows = np.flatnonzero(blocked.any(axis=1))
                dq[rows] = plain_damped_step(ja[rows] * ~blocked[rows, None, :], ea[rows],
                                             lam[active[rows]])
        q_new = np.clip(q[active] + dq, lo, hi)
        dq = q_new - q[active]
        ep_n, er_n, e_n, j_n = plain_errors(model, q_new, tgt[active], position_only, w)
        cost_n = np.einsum("ij,ij->i", e_n, e_n)
        lin = ea - np.einsum("nij,nj->ni", ja, dq)
        predicted = cost[active] - np.einsum("ij,ij->i", lin, lin)
        better = cost_n < cost[active]
        rho = np.where(predicted > 0, (cost[active] - cost_n)
                       / np.where(predicted > 0, predicted, 1.0), 0.0)
        idx = active[better]
        q[idx] = q_new[better]
        e[idx], jac[idx], cost[idx] = e_n[better], j_n[better], cost_n[better]
        pos_err[idx] = np.linalg.norm(ep_n[better], axis=1)
        rot_err[idx] = er_n[better]
        shrink = np.maximum(1.0 / 3.0, 1.0 - (2.0 * rho[better] - 1.0) ** 3)
        lam[idx] = np.maximum(lam[idx] * shrink, 1e-15)
        nu[idx] = 2.0
        worse = active[~better]
        lam[worse] *= nu[worse]
        nu[worse] *= 2.0
        active = active[lam[active] < 1e6]
    return q, pos_err, rot_err, iters


@pytest.mark.parametrize("model", models(), ids=lambda m: m.name)
@pytest.mark.parametrize("position_only", [False, True])
def test_ik_iteration_has_the_plain_forms_bits(model, position_only):
    """Targets near and far from their seeds, some beyond reach and some only reachable
    outside the limits, so rows leave the batch at different iterations, steps are
    refused, joints are blocked at limits and the damping runs away."""
    rng = np.random.default_rng(17)
    q_true = random_q(model, 24, rng)
    tgt = model.fk(q_true)
    far = tgt[:3, :3, 3] - model.base[:3]
    tgt[:3, :3, 3] = model.base[:3] + 3.0 * ik.reach_bound_mm(model) * far / np.linalg.norm(
        far, axis=1, keepdims=True)                           # out of reach
    seed = q_true + rng.normal(0.0, 0.4, q_true.shape)
    seed[3:6] = q_true[3:6] + 2.5                             # far from the solution
    if position_only:
        tgt = np.ascontiguousarray(tgt[:, :3, 3])
    for respect_limits in (True, False):
        res = ik._solve_batch(model, tgt, seed, position_only, 1e-9, 1e-9, 100,
                              respect_limits, diagnose=False)
        q, pos_err, rot_err, iters = plain_solve_batch(model, tgt, seed, position_only,
                                                       respect_limits=respect_limits)
        if respect_limits:
            q = ik._nearest_turn(model, q, seed)
        np.testing.assert_array_equal(res.q, q)
        np.testing.assert_array_equal(res.pos_err_mm, pos_err)
        np.testing.assert_array_equal(res.rot_err_rad, rot_err)
        np.testing.assert_array_equal(res.iterations, iters)
        assert not res.converged[:3].any() and res.converged.any()


def test_damped_step_has_the_plain_forms_bits_conditioned_or_not():
    """Rows solved directly, rows sent to the SVD (a frozen joint), and the m < n form."""
    rng = np.random.default_rng(2)
    jac = rng.normal(size=(30, 6, 6)) * 100.0
    jac[::4, :, 2] = 0.0                                      # rank-deficient rows
    err = rng.normal(size=(30, 6))
    lam = 10.0 ** rng.uniform(-15, -1, 30)
    for j, e, la in ((jac[1::4], err[1::4], lam[1::4]), (jac, err, lam),
                     (np.ascontiguousarray(jac[:, :3]), err[:, :3], lam)):
        np.testing.assert_array_equal(ik_newton.damped_step(j.copy(), e, la),
                                      plain_damped_step(j.copy(), e, la))
