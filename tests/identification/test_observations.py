"""Observation models: every Jacobian against complex-step differences, and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from dbbcal.errors import InputError
from dbbcal.identification.blocks import AxisBlock, DbbBlock, XYBlock, blocks_from_campaign
from dbbcal.identification.observations import ObservationModel, observation_block
from dbbcal.kinematics.jacobian import position_jacobian

H = 1e-30  # complex step: no subtractive cancellation, so any tiny step is exact


def _mixed_model(epson, paper_base):
    rng = np.random.default_rng(3)
    blocks = blocks_from_campaign(paper_base)[:3]
    q = paper_base.circles[0].joints_rad[:8]
    blocks.append(observation_block("axis", "X", q, rng.normal(size=8),
                                    origin_mm=[0, 600, 120], direction=[1.0, 0.3, -0.1],
                                    sigma_mm=0.002))
    blocks.append(observation_block("xy", "XY", q, rng.normal(size=(8, 2)), sigma_mm=0.5))
    blocks.append(observation_block("xyz", "XYZ", q, rng.normal(size=(8, 3))))
    return ObservationModel(epson, blocks, columns=range(epson.params.size), bar_offset=True)


def test_position_jacobian_matches_kinematics(epson, paper_base):
    q = paper_base.circles[4].joints_rad
    p, jac = position_jacobian(epson, q)
    assert np.allclose(p.T, epson.fk_positions(q), atol=1e-10)
    ref = epson.param_jacobian(q)
    assert np.abs(jac.transpose(2, 0, 1) - ref).max() < 1e-9


@pytest.mark.parametrize("perturb", [False, True])
def test_jacobians_against_complex_step(epson, paper_base, perturb):
    obs = _mixed_model(epson, paper_base)
    rng = np.random.default_rng(5)
    x = obs.x0() + (rng.normal(size=obs.x0().size) * 1e-3 if perturb else 0.0)
    nu = obs.nuisance0 + rng.normal(size=obs.nuisance0.size) * 0.05
    r, jk, jn = obs.jacobians(x, nu)
    assert r.shape == (obs.n_rows,) and jk.shape == (obs.n_rows, x.size)
    assert jn.shape == (obs.n_rows, len(obs.nuisance_names))
    w = obs.weights
    for k in range(x.size):
        dx = np.zeros(x.size, complex)
        dx[k] = 1j * H
        d = obs.predict(x + dx, nu).imag / H * w
        assert np.abs(d - jk[:, k]).max() <= 1e-9 * max(1.0, np.abs(jk[:, k]).max()), k
    for k in range(nu.size):
        dn = np.zeros(nu.size, complex)
        dn[k] = 1j * H
        d = obs.predict(x.astype(complex), nu + dn).imag / H * w
        assert np.abs(d - jn[:, k]).max() <= 1e-12, obs.nuisance_names[k]
    # residuals are measured minus predicted, weighted
    assert np.allclose(r, (obs.measured - obs.predict(x, nu)) * w)


def test_nuisance_names_and_start(epson, paper_base):
    obs = _mixed_model(epson, paper_base)
    assert obs.nuisance_names[:3] == ["P01:cx", "P01:cy", "P01:cz"]
    assert "X:zero" in obs.nuisance_names and obs.nuisance_names[-1] == "bar_length_offset"
    assert np.array_equal(obs.nuisance0[:3], paper_base.circles[0].centre_mm)


def test_dbb_prediction_is_bar_deviation(epson, paper_base):
    c = paper_base.circles[2]
    obs = ObservationModel(epson, blocks_from_campaign(paper_base)[2:3])
    nu = obs.nuisance0 + np.array([0.1, -0.2, 0.3])
    p = epson.fk_positions(c.joints_rad)
    want = np.linalg.norm(p - nu, axis=1) - paper_base.bar_length_mm
    assert np.allclose(obs.predict(obs.x0(), nu), want, atol=1e-12)


def test_bad_blocks(epson, paper_base):
    q = paper_base.circles[0].joints_rad
    with pytest.raises(InputError, match="expected"):
        XYBlock("A", q, np.zeros((q.shape[0], 3)))
    with pytest.raises(InputError, match="centre_mm"):
        DbbBlock("A", q, np.zeros(q.shape[0]))
    with pytest.raises(InputError, match="kind"):
        observation_block("radial", "A", q, np.zeros(q.shape[0]))
    with pytest.raises(InputError, match="NaN"):
        AxisBlock("A", q, np.full(q.shape[0], np.nan), origin_mm=[0, 0, 0],
                  direction=[1, 0, 0])
    with pytest.raises(InputError, match="joint values"):
        ObservationModel(epson, [XYBlock("A", q[:, :5], np.zeros((36, 2)))])
    with pytest.raises(InputError, match="no observations"):
        ObservationModel(epson, [])


def test_dbb_blocks_evaluated_together_equal_block_by_block(epson, paper_base):
    """The model evaluates all dbb blocks in one pass; it must give what each block's own
    predict / kinematic_rows / nuisance_rows give, also with the dbb blocks not
    contiguous (a line and a position circle between them), two circles sharing a
    set-up and the shared bar offset."""
    rng = np.random.default_rng(7)
    dbb = blocks_from_campaign(paper_base)[:3]
    shared = DbbBlock(name="C1b", q=dbb[1].q[::-1], measured=dbb[1].measured[::-1],
                      centre_mm=dbb[1].centre_mm, bar_length_mm=dbb[1].bar_length_mm + 50.0,
                      setup=dbb[1].setup)
    q = paper_base.circles[0].joints_rad[:8]
    blocks = [dbb[0],
              observation_block("axis", "X", q, rng.normal(size=8), origin_mm=[0, 600, 120],
                                direction=[1.0, 0.3, -0.1], sigma_mm=0.002),
              dbb[1], observation_block("xy", "XY", q, rng.normal(size=(8, 2)), sigma_mm=0.5),
              shared, dbb[2]]
    obs = ObservationModel(epson, blocks, columns=range(epson.params.size), bar_offset=True)
    assert isinstance(obs._dbb_plan[0], np.ndarray)      # the non-contiguous case
    x = obs.x0() + rng.normal(size=obs.x0().size) * 1e-3
    nu = obs.nuisance0 + rng.normal(size=obs.nuisance0.size) * 0.05
    r, jk, jn = obs.jacobians(x, nu)
    p, jac = position_jacobian(epson, obs.q, params=obs._full_params(x), columns=obs.columns)
    pred = np.empty(obs.n_rows)
    jk_ref = np.empty_like(jk)
    jn_ref = np.zeros_like(jn)
    for b, ps, rs, ns in zip(obs.blocks, obs._pose_slices, obs._row_slices, obs._nuis_slices,
                             strict=True):
        pred[rs], g = b.predict(p[:, ps], nu[ns], nu[-1])
        jk_ref[rs] = b.kinematic_rows(jac[:, :, ps], g)
        jn_ref[rs, ns] = b.nuisance_rows(g)
        if b.uses_bar_length:
            jn_ref[rs, -1] = -1.0
    w = obs.weights
    np.testing.assert_allclose(r, (obs.measured - pred) * w, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(jk, jk_ref * w[:, None], rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(jn, jn_ref * w[:, None], rtol=0.0, atol=1e-15)
    np.testing.assert_allclose(obs.predict(x, nu), pred, rtol=0.0, atol=1e-9)


@pytest.mark.parametrize("perturb", [False, True])
def test_jacobians_in_pieces_equal_whole(epson, paper_base, monkeypatch, perturb):
    """Many poses (full-rate data) have their Jacobians computed piece by piece over the
    poses; it is the same arithmetic element by element, so the same bits: with the dbb
    blocks (two circles sharing a set-up) followed by a line and a position circle, the
    shared bar offset, pieces that split blocks, and the model's own or changed
    parameters."""
    import dbbcal.identification.full_rate as full_rate

    rng = np.random.default_rng(11)
    dbb = blocks_from_campaign(paper_base)[:3]
    shared = DbbBlock(name="C1b", q=dbb[1].q[::-1], measured=dbb[1].measured[::-1],
                      centre_mm=dbb[1].centre_mm, bar_length_mm=dbb[1].bar_length_mm + 50.0,
                      setup=dbb[1].setup)
    q = paper_base.circles[0].joints_rad[:8]
    blocks = [dbb[0], dbb[1], shared, dbb[2],
              observation_block("axis", "X", q, rng.normal(size=8), origin_mm=[0, 600, 120],
                                direction=[1.0, 0.3, -0.1], sigma_mm=0.002),
              observation_block("xy", "XY", q, rng.normal(size=(8, 2)), sigma_mm=0.5)]
    x = None
    got = []
    for above, piece in ((10**9, 1), (10, 7)):
        monkeypatch.setattr(full_rate, "PIECES_ABOVE", above)
        monkeypatch.setattr(full_rate, "POSES_PER_PIECE", piece)
        obs = ObservationModel(epson, blocks, columns=range(epson.params.size),
                               bar_offset=True)
        assert full_rate.in_pieces(obs) == (above == 10)
        if x is None:
            x = obs.x0() + (rng.normal(size=obs.x0().size) * 1e-3 if perturb else 0.0)
            nu = obs.nuisance0 + rng.normal(size=obs.nuisance0.size) * 0.05
        got.append(obs.jacobians(x, nu))
        got.append(obs.jacobians(x, nu, subset=[0, 3, 5]))
    for whole, pieces in zip(got[:2], got[2:], strict=True):
        for a, b in zip(whole, pieces, strict=True):
            assert np.array_equal(a, b)
