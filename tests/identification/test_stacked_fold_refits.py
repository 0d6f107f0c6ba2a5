"""The nonlinear fold refits with the set-up fits of several folds stacked give the bits of
each fold fitted on its own, and the positions kept for them are those of their keys."""

from __future__ import annotations

import numpy as np
import pytest

import dbbcal.identification.cross_validation as cross_validation
import dbbcal.identification.full_rate as full_rate
import dbbcal.identification.setup_fit as setup_fit
from campaign_helpers import campaign_from
from dbbcal.identification.blocks import blocks_from_campaign
from dbbcal.identification.cv_folds import blocked_folds, leave_setups_out
from dbbcal.identification.extensions import LinearJointOffsets
from dbbcal.identification.kept_arrays import KeptArrays
from dbbcal.identification.observations import ObservationModel


@pytest.fixture(scope="module")
def measured(epson, paper_base):
    """30 DBB set-ups, noisy readings of a perturbed robot, centre balls off their places."""
    true = epson.perturbed({"a2": 0.05, "d4": -0.03, "alpha2": 2e-4})
    rng = np.random.default_rng(5)
    offsets = rng.normal(0.0, 0.05, (len(paper_base.circles), 3))
    return campaign_from(paper_base, true, "dbb", centre_offsets_mm=offsets,
                         noise_mm=0.002, rng=rng)


def _bend(o) -> np.ndarray:
    """(N, n, 2) basis of a joint-offset family: joint 2 bent with sin(q2), joint 3 shifted."""
    b = np.zeros((o.q.shape[0], o.q.shape[1], 2))
    b[:, 1, 0] = 1e-3 * np.sin(o.q[:, 1])
    b[:, 2, 1] = 1e-3
    return b


def _model(camp, family: bool = False) -> ObservationModel:
    ext = (LinearJointOffsets("bend", ("bend:a", "bend:b"), _bend),) if family else ()
    return ObservationModel(camp.robot, blocks_from_campaign(camp), extensions=ext)


def _problem(camp, plan_of, family: bool = False):
    """A model, a fold plan, a start, the free nuisance (the plane normals held: set-ups of
    several shapes) and three candidates per fold, each fold's its own."""
    obs = _model(camp, family)
    plan = plan_of(obs)
    rng = np.random.default_rng(7)
    x0 = obs.x0()
    n_hat = obs.nuisance0 + rng.normal(0.0, 0.03, obs.nuisance0.size)
    free = ~obs.plane_normal_nuisance()
    models = [[x0 + s * rng.normal(0.0, 1e-4, x0.size) for s in (0.0, 1.0, 0.5)]
              for _ in plan.folds]
    return obs, plan, n_hat, free, models


def _one_by_one(obs, plan, n_hat, free, models) -> np.ndarray:
    """The held-out sums of squares with every fold and candidate fitted alone (the
    public set-up fit of the whole model)."""
    groups, _ = obs.nuisance_groups()
    sse = np.zeros((len(plan.folds), len(models[0])))
    for f, fold in enumerate(plan.folds):
        weights, touched, _, _ = cross_validation._fold_scoring(obs, fold, groups, free)
        start = n_hat
        for j, x in enumerate(models[f]):
            start = obs.fit_local_nuisance(x, start, touched, row_weights=weights,
                                           tol_mm=cross_validation.FOLD_CENTRE_TOL_MM)
            e = (obs.measured - obs.predict(x, start))[fold.test]
            sse[f, j] = e @ e
    return sse


def _counted(monkeypatch) -> list[int]:
    """Record the number of set-ups of every group fit."""
    sizes: list[int] = []
    fit_group = setup_fit._fit_group
    monkeypatch.setattr(setup_fit, "_fit_group",
                        lambda pb, *a: sizes.append(pb.shape[0]) or fit_group(pb, *a))
    return sizes


@pytest.mark.parametrize("plan_of, part, family", [
    (lambda obs: blocked_folds(obs, {}, n_folds=8), 1.0, False),   # folds on the whole model
    (lambda obs: blocked_folds(obs, {}, n_folds=8), 1.0, True),    # with joint offsets
    (leave_setups_out, 0.5, True),                                 # every fold on its part
    (leave_setups_out, 0.0, False),                                # the same, whole model
])
def test_stacked_fold_refits_give_the_bits_of_each_fold_alone(measured, monkeypatch,
                                                              plan_of, part, family):
    monkeypatch.setattr(full_rate, "PART_AT_MOST", part)
    problem = _problem(measured, plan_of, family)
    assert len(problem[1].folds) >= 8
    sizes = _counted(monkeypatch)
    stacked = cross_validation.nonlinear_fold_errors(*problem)
    n_stacked = len(sizes)
    monkeypatch.setattr(cross_validation, "STACK_POSES_AT_MOST", 0)   # one fold a batch
    alone = cross_validation.nonlinear_fold_errors(*problem)
    assert len(sizes) - n_stacked > 2 * n_stacked          # the first run did stack folds
    assert stacked["sse"].tobytes() == alone["sse"].tobytes()
    for fs, fa in zip(stacked["residual"], alone["residual"], strict=True):
        for (rows_s, es), (rows_a, ea) in zip(fs, fa, strict=True):
            assert np.array_equal(rows_s, rows_a) and es.tobytes() == ea.tobytes()
    # and those of the plain set-up fit, fold by fold (the candidates do differ)
    assert stacked["sse"].tobytes() == _one_by_one(*problem).tobytes()
    assert not np.array_equal(stacked["sse"][:, 1], stacked["sse"][:, 2])


def test_kept_arrays_hand_back_only_their_own_key():
    kept = KeptArrays()
    kept.put(b"a", 1)
    kept.put(b"b", 2)
    assert kept.get(b"a") is None and kept.get(b"b") == 2 and len(kept) == 1
    with kept.holding(3):
        for k, v in ((b"c", 3), (b"d", 4), (b"e", 5)):
            kept.put(k, v)
        assert kept.get(b"b") is None                      # the oldest beyond three
        assert [kept.get(k) for k in (b"c", b"d", b"e")] == [3, 4, 5]
        assert kept.get(b"x") is None
        kept.get(b"c")                                     # now the most recent
    assert len(kept) == 1 and kept.get(b"c") == 3 and kept.capacity == 1


def test_positions_kept_for_several_vectors_are_each_their_own(measured):
    obs = _model(measured, family=True)
    rng = np.random.default_rng(1)
    xs = [obs.x0() + rng.normal(0.0, 1e-3, obs.x0().size) for _ in range(3)]
    fresh = _model(measured, family=True)
    with obs._kept_positions.holding(3), obs._kept_joints.holding(3):
        first = [obs.positions_at(x) for x in xs]
        joints = [obs.effective_joints(x) for x in xs]
        again = [obs.positions_at(x) for x in xs]
        assert all(a is b for a, b in zip(first, again, strict=True))     # kept
        assert all(q is obs.effective_joints(x) for q, x in zip(joints, xs, strict=True))
    for x, p, q in zip(xs, first, joints, strict=True):
        assert p.tobytes() == fresh.positions_at(x).tobytes()
        assert q.tobytes() == fresh.effective_joints(x).tobytes()
    assert not np.array_equal(joints[0], joints[1])
    assert not np.array_equal(first[0], first[1])
    assert obs.positions_at(xs[0]) is not first[0]          # one kept again after the block
    assert obs.positions_at(xs[0]) is obs.positions_at(xs[0])
