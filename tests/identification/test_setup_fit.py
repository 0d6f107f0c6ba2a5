"""The set-up fit's shortcuts give the bits of the plain computation: the fit plan kept
per pattern of free nuisance and row weights, a group of set-ups against each set-up
alone, and the positions of a new parameter vector without making its model."""

from __future__ import annotations

import numpy as np
import pytest

from campaign_helpers import campaign_from
from dbbcal.errors import InputError
from dbbcal.identification.blocks import blocks_from_campaign
from dbbcal.identification.observations import ObservationModel
from dbbcal.kinematics.chain import chain_segments, workspace
from dbbcal.kinematics.model import Joint, RobotModel


@pytest.fixture(scope="module")
def measured(epson, paper_base):
    """30 DBB set-ups (one circle each, all of one size) measured on a perturbed robot
    whose centre balls are off their nominal places."""
    true = epson.perturbed({"a2": 0.05, "d4": -0.03, "alpha2": 2e-4})
    rng = np.random.default_rng(3)
    offsets = rng.normal(0.0, 0.05, (len(paper_base.circles), 3))
    return campaign_from(paper_base, true, "dbb", centre_offsets_mm=offsets)


def _model(camp):
    return ObservationModel(camp.robot, blocks_from_campaign(camp))


def test_the_fit_plan_is_kept_per_pattern_not_reused_for_another(measured):
    obs = _model(measured)
    x = obs.x0()
    rng = np.random.default_rng(0)
    free_a = np.ones(obs.nuisance0.size, bool)
    free_b = free_a.copy()
    free_b[2::3] = False                              # the centre heights held
    rw_a = (rng.uniform(size=obs.n_rows) > 0.3).astype(float)
    rw_b = (rng.uniform(size=obs.n_rows) > 0.3).astype(float)
    calls = [(free_a, None), (free_a, rw_a), (free_a, rw_b), (free_b, rw_b), (free_b, None),
             (free_a, rw_a)]
    for free, rw in calls:
        got = obs.fit_local_nuisance(x, obs.nuisance0, free, row_weights=rw)
        fresh = _model(measured).fit_local_nuisance(x, obs.nuisance0, free, row_weights=rw)
        assert got.tobytes() == fresh.tobytes()
    # the plan holds no robot: another parameter vector with the kept pattern
    x2 = x + 1e-3 * rng.normal(size=x.size)
    got = obs.fit_local_nuisance(x2, obs.nuisance0, free_a, row_weights=rw_a)
    fresh = _model(measured).fit_local_nuisance(x2, obs.nuisance0, free_a, row_weights=rw_a)
    assert got.tobytes() == fresh.tobytes()
    # and the patterns do give different fits (the check above can fail)
    other = obs.fit_local_nuisance(x, obs.nuisance0, free_a, row_weights=rw_b)
    assert other.tobytes() != obs.fit_local_nuisance(x, obs.nuisance0, free_a,
                                                     row_weights=rw_a).tobytes()


def test_a_group_of_set_ups_fits_each_to_its_own_bits(measured):
    """All 30 set-ups fitted as one group (set-ups leave it at different iterations) and
    each fitted alone (a group of one) agree to the bit."""
    obs = _model(measured)
    x = obs.x0()
    start = obs.nuisance0 + np.repeat(np.linspace(-0.3, 0.3, obs.nuisance0.size // 3), 3)
    all_free = np.ones(obs.nuisance0.size, bool)
    together = obs.fit_local_nuisance(x, start, all_free)
    assert not np.array_equal(together, start)
    for _, ns, _ in obs._setups:
        free = np.zeros(obs.nuisance0.size, bool)
        free[ns] = True
        alone = obs.fit_local_nuisance(x, start, free)
        assert alone[ns].tobytes() == together[ns].tobytes()


def test_chain_segments_are_those_of_the_model_with_the_parameters(epson):
    mixed = RobotModel(                   # every convention, a prismatic joint, base, tool
        (Joint("dh", theta=0.1, d=300.0, a=50.0, alpha=np.pi / 2),
         Joint("hayati", theta=0.2, a=400.0, alpha=0.01, d=None, beta=0.02),
         Joint("mdh", theta=-0.3, d=10.0, a=30.0, alpha=-np.pi / 2),
         Joint("dh", theta=0.0, d=100.0, a=0.0, alpha=0.3, joint_type="prismatic")),
        base=[10.0, -20.0, 30.0, 0.1, -0.2, 0.3], tool=[1.0, 2.0, 150.0, 0.05, 0.1, -0.15])
    rng = np.random.default_rng(1)
    for model in [epson, mixed]:
        p = model.params + rng.normal(0.0, 0.01, model.params.size)
        moved = model.with_params(p)          # kept alive: its workspace holds it weakly
        want = workspace(moved).segments
        got = chain_segments(model, p)
        assert [s.tobytes() for s in got] == [s.tobytes() for s in want]


def test_positions_of_non_finite_parameters_are_refused(measured):
    obs = _model(measured)
    x = obs.x0()
    x[0] = np.nan
    with pytest.raises(InputError, match="finite"):
        obs.positions_at(x)
