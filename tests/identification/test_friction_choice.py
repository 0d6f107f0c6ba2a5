"""The net-torque flank's friction level (trial.py step 5): a level is eligible only when
the flank state it gives takes both signs on at least MIN_FLANK_SHARE of the samples each
(a flank that never changes is a joint offset, not lost motion); on the virtual cell's
command-log campaign, joint 2's gravity torque keeps one sign, so its level 0 (the load's
flank everywhere) is never chosen."""

from __future__ import annotations

import numpy as np
import pytest

import dbbcal
from dbbcal.identification.blocks import blocks_from_campaign
from dbbcal.identification.context import SampleContext, stack_contexts
from dbbcal.identification.families.choose import MIN_FLANK_SHARE, both_flanks
from dbbcal.identification.families.trial import eligible_friction_levels
from dbbcal.simulate.campaign import write_virtual_campaign
from dbbcal.simulate.experiment import ExperimentConfig


def _settled(approach):
    a = np.asarray(approach, float)[:, None]
    return SampleContext(approach=a, travel_rad=np.full(a.shape, np.inf))


def test_both_flanks_is_the_share_rule():
    n = 1000
    k = int(MIN_FLANK_SHARE * n)
    s = np.zeros(n)
    s[:k], s[k:2 * k] = 1.0, -1.0
    assert both_flanks(s)
    s[0] = 0.4                                   # within the transition: not on a flank
    assert not both_flanks(s)
    assert not both_flanks(np.ones(n)) and not both_flanks(np.zeros(0))


def test_a_level_whose_flank_never_changes_is_not_eligible():
    rng = np.random.default_rng(7)
    n = 2000
    a = np.where(np.arange(n) % 2, 1.0, -1.0)            # the motion: both flanks, half each
    t = rng.uniform(1.0, 5.0, n)                           # the torque: one sign
    levels = [0.0, *np.quantile(t, [0.03, 0.5, 0.95]), np.inf]
    ok = eligible_friction_levels(_settled(a), 1, 1e-4, t, levels)
    # 0: the load's flank, -1 everywhere (a joint offset); 3 %: the motion's flank on 3 %
    # of the samples, 1.5 % on each (below MIN_FLANK_SHARE); the median, 95 % and inf
    # (the motion's flank) carry both
    assert ok.tolist() == [False, False, True, True, True]
    # a joint that moves one way only and whose torque changes sign: the load's flank
    # (level 0) is lost motion, the motion's (inf) an offset
    t2 = rng.uniform(-5.0, 5.0, n)
    ok2 = eligible_friction_levels(_settled(np.ones(n)), 1, 1e-4, t2,
                                   [0.0, float(np.quantile(np.abs(t2), 0.97)), np.inf])
    assert ok2.tolist() == [True, False, False]


@pytest.mark.slow
def test_a_constant_torque_sign_gets_no_level_zero(tmp_path):
    # the virtual cell, seed 1, command-joint log (benchmarks/trust.py's first case):
    # joint 2's gravity torque never changes sign on these circles; the level chosen by
    # in-sample fit alone was 0 there (a constant flank: a plain joint-2 offset, and
    # joint 5's width tripled to take joint 2's lost motion)
    folder = tmp_path / "cell"
    write_virtual_campaign(folder, ExperimentConfig(seed=1, log_joints="command"), samples=60)
    camp = dbbcal.read_campaign(folder / "campaign.toml")
    res = dbbcal.calibrate(camp, dbbcal.CalibrationConfig(lost_motion_flank="net")).result
    lm = {f.name: f for f in res.families}["lost_motion"].spec
    assert 2 in lm.net_joints
    blocks = blocks_from_campaign(camp.resolved())
    q = np.concatenate([b.q for b in blocks])
    ctx = stack_contexts([b.context for b in blocks], [b.n_samples for b in blocks], 6)
    t2 = lm.torques(res.calibrated, q)[2]
    assert np.all(t2 > 0) or np.all(t2 < 0)
    assert lm.friction[2] != 0.0
    assert eligible_friction_levels(ctx, 2, lm.transition_rad, t2, [lm.friction[2]])[0]
