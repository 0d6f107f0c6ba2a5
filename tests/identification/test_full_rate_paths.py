"""The paths of large data (Jacobians in pieces above ``full_rate.PIECES_ABOVE`` poses;
cross-validation folds scored on their part of the model when it holds at most
``full_rate.PART_AT_MOST`` of the poses) give the same bits as the whole-model paths:
forced on and off on a small campaign, the calibration is the same to the bit."""

from __future__ import annotations

import json

import numpy as np
import pytest

import dbbcal.identification.cross_validation as cross_validation
import dbbcal.identification.full_rate as full_rate
from dbbcal.identification.identify import calibrate_campaign

pytestmark = pytest.mark.xdist_group("identification-full_rate_paths")
"""Keeps this module on one xdist worker: its ``designed_campaign`` is built once."""


@pytest.fixture(scope="module")
def designed_campaign(epson):
    """The small designed campaign of tests/identification/test_selection.py, measured on
    the virtual cell (seed 3): the same campaign for both path comparisons, designed and
    measured once. Read-only (a calibration does not change its campaign)."""
    from tests.identification.test_selection import _measured, _small_design

    from dbbcal.simulate.design_monte_carlo import plan_of_design

    return _measured(epson, plan_of_design(_small_design(epson)))


def test_pieces_and_fold_parts_change_no_bit(designed_campaign, monkeypatch):
    camp = designed_campaign
    # the geometry's selection, every fold on the whole model
    monkeypatch.setattr(full_rate, "PART_AT_MOST", 0.0)
    whole = calibrate_campaign(camp, families=())
    monkeypatch.setattr(full_rate, "PART_AT_MOST", 1.0)
    monkeypatch.setattr(full_rate, "PIECES_ABOVE", 0)
    monkeypatch.setattr(full_rate, "POSES_PER_PIECE", 13)
    calls = []
    scored = cross_validation._part_errors
    monkeypatch.setattr(cross_validation, "_part_errors",
                        lambda *a: calls.append(1) or scored(*a))
    parts = calibrate_campaign(camp, families=())
    assert calls                                  # the folds were scored on their parts
    assert np.array_equal(whole.calibrated.params, parts.calibrated.params)
    assert json.dumps(whole.to_json_dict(), sort_keys=True, default=str) == \
        json.dumps(parts.to_json_dict(), sort_keys=True, default=str)
    assert whole.to_json_dict()["trust"]["cross_validation"]["folds"]["count"] >= 2


def test_stacked_set_up_triangles_give_the_fold_refits(epson, paper_base, monkeypatch):
    """Leave-one-set-up-out fold refits from each set-up's triangle computed once equal
    those of the QR of every training row, to rounding (the same least-squares problems;
    1e-9 relative is far above the rounding of these 30 set-ups and far below any
    difference between candidates the rule could see)."""
    from dbbcal.identification import fold_triangles
    from dbbcal.identification.blocks import blocks_from_campaign
    from dbbcal.identification.cross_validation import FoldSolver, linearise
    from dbbcal.identification.cv_folds import leave_setups_out
    from dbbcal.identification.observations import ObservationModel

    rng = np.random.default_rng(2)
    blocks = blocks_from_campaign(paper_base)
    for b in blocks:
        b.measured = b.measured + rng.normal(0.0, 0.002, b.measured.shape)
    obs = ObservationModel(epson, blocks)
    x0, n0 = obs.x0(), obs.nuisance0
    fit_n = np.flatnonzero(~obs.plane_normal_nuisance())
    scale = np.ones(x0.size)
    lin = linearise(obs, x0, n0, fit_n, scale, x0, n0)
    plan = leave_setups_out(obs)
    assert len(plan.folds) >= 8
    c = lin.a @ rng.normal(size=(x0.size, 6))
    got = []
    for above in (10**9, 0):
        monkeypatch.setattr(fold_triangles, "STACK_ABOVE_ROWS", above)
        got.append(FoldSolver(lin, plan, 1e-12).solve(c, range(7)))
    plain, stacked = got
    np.testing.assert_allclose(stacked["sse"], plain["sse"], rtol=1e-9)
    assert np.array_equal(stacked["readings"], plain["readings"])
    assert np.array_equal(stacked["lowers_rank"], plain["lowers_rank"])
    for zp, zs in zip(plain["z"], stacked["z"], strict=True):
        for a, b in zip(zp, zs, strict=True):
            size = max(1.0, np.abs(a).max(initial=0.0))
            np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-12 * size)


def test_pieces_and_fold_parts_with_the_families_change_no_bit(designed_campaign, monkeypatch):
    """The same with the parameter families tried (the default): their joint offsets and
    position columns taken from their bases' rows of each piece and of each fold's part.
    """
    camp = designed_campaign
    monkeypatch.setattr(full_rate, "PART_AT_MOST", 0.0)
    whole = calibrate_campaign(camp)
    monkeypatch.setattr(full_rate, "PART_AT_MOST", 1.0)
    monkeypatch.setattr(full_rate, "PIECES_ABOVE", 0)
    monkeypatch.setattr(full_rate, "POSES_PER_PIECE", 13)
    calls, pieces = [], []
    scored, in_pieces = cross_validation._part_errors, full_rate.jacobians_in_pieces
    monkeypatch.setattr(cross_validation, "_part_errors",
                        lambda *a: calls.append(1) or scored(*a))
    monkeypatch.setattr(full_rate, "jacobians_in_pieces",
                        lambda obs, *a: pieces.append(bool(obs.extensions))
                        or in_pieces(obs, *a))
    parts = calibrate_campaign(camp)
    assert calls and any(pieces)          # folds on their parts, families' Jacobians in pieces
    assert np.array_equal(whole.calibrated.params, parts.calibrated.params)
    assert json.dumps(whole.to_json_dict(), sort_keys=True, default=str) == \
        json.dumps(parts.to_json_dict(), sort_keys=True, default=str)


def test_kept_pieces_follow_a_rebound_family(epson, paper_base, monkeypatch):
    """The Jacobians kept at a point are not handed back once a family is bound to a new
    basis (a family's specification changed, e.g. the lost motion's torque weights): the
    pieces then give the whole-model Jacobian of the new basis. Away from the nominal the
    two paths build the chain's tables their own ways (rounding: 1e-13 of entries of
    tens of mm here, so 1e-10 relative), while doubling the basis doubles the family's
    columns (to 1e-3: the joints also move by the new offsets, about 1e-4 rad here)."""
    from dbbcal.identification.blocks import blocks_from_campaign
    from dbbcal.identification.extensions import LinearJointOffsets
    from dbbcal.identification.observations import ObservationModel

    rng = np.random.default_rng(3)
    shape = {"scale": 1e-3}

    def basis_of(o):
        b = np.zeros((o.q.shape[0], o.q.shape[1], 2))
        b[:, 1, 0] = shape["scale"] * np.sin(o.q[:, 1])
        b[:, 2, 1] = shape["scale"]
        return b

    ext = LinearJointOffsets("bend", ("bend:a", "bend:b"), basis_of)
    obs = ObservationModel(epson, blocks_from_campaign(paper_base), extensions=(ext,))
    x = obs.x0() + rng.normal(0.0, 1e-4, obs.x0().size)
    n0 = obs.nuisance0
    monkeypatch.setattr(full_rate, "PIECES_ABOVE", 0)
    monkeypatch.setattr(full_rate, "POSES_PER_PIECE", 13)
    assert full_rate.in_pieces(obs)
    first = obs.jacobians(x, n0)[1]
    shape["scale"] = 2e-3
    ext.bind(obs)                                    # a new basis, the same point
    pieces = obs.jacobians(x, n0)[1]
    monkeypatch.setattr(full_rate, "PIECES_ABOVE", 10**9)
    obs.__dict__.pop("_in_pieces")
    whole = obs.jacobians(x, n0)[1]
    tol = 1e-10 * np.abs(whole).max()
    np.testing.assert_allclose(pieces, whole, rtol=0.0, atol=tol)
    fam = slice(obs.n_robot, None)        # the family's columns about doubled
    assert np.abs(pieces[:, fam] - first[:, fam]).max() > 1e4 * tol
    np.testing.assert_allclose(pieces[:, fam], 2.0 * first[:, fam], rtol=1e-3, atol=1e-3 *
                               np.abs(first[:, fam]).max())
