"""The reversal spikes of every joint at once (:class:`ReversalSpikes`) are, to the bit,
the terms built joint by joint from each reversal's decay (the way round they replace,
kept here as the reference), at every decay the spike-width search tries."""

from __future__ import annotations

import math

import numpy as np

from dbbcal.metrology.circle_signatures import (
    ARCSEC_PER_RAD,
    CircleTerms,
    RunSignals,
    _decays,
    _reversals,
    _start_transient,
)
from dbbcal.metrology.effect_ranking import EffectTerm
from dbbcal.metrology.reversal_spikes import ReversalSpikes
from dbbcal.workflow.joint_effect_shapes import FamilyShapes


def _reference_spike_term(runs, decays, j, revs, directions, width_rad):
    """Joint j's (0-based) spikes summed reversal by reversal (the former
    ``circle_signatures._spike_term``)."""
    if not any(revs[k].get(j + 1) for k in range(len(runs))):
        return None
    spikes = []
    for k, r in enumerate(runs):
        shape = np.zeros(r.n)
        for i in revs[k].get(j + 1, []):
            shape += -directions[k][min(i + 1, r.n - 1), j] * decays[k][i]
        spikes.append(r.sensitivity_mm_per_rad[:, j] * shape)
    return EffectTerm(
        f"spikes:{j + 1}", "reversal spikes", np.concatenate(spikes)[:, None],
        (("amplitude", "arcsec", ARCSEC_PER_RAD),),
        f"a transient against the new direction at each reversal of the joint, decaying "
        f"over {math.degrees(width_rad):g} deg of bar travel, mapped through the "
        "joint's Jacobian", joint=j + 1)


def _run(n, turns, sign, seed) -> RunSignals:
    """4 joints: joint 1 turning at ``turns`` (0, 1 or 2 of them), joint 2 once in the
    middle, joint 3 never, joint 4 smoothly back and forth."""
    t = sign * np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    i = np.arange(n, dtype=float)
    q1 = i.copy()
    for k, at in enumerate(turns):
        q1 = np.where(i > at, (2 * at - q1) if k % 2 == 0 else (q1 - 2 * (q1 - at)), q1)
    q = np.column_stack([q1 * 3e-4, 0.02 * np.abs(i - n // 2) / n, 0.3 * t,
                         0.2 * np.sin(2 * t)])
    rng = np.random.default_rng(seed)
    sens = rng.uniform(50.0, 600.0, size=4) * np.column_stack(
        [np.cos(t), np.sin(t), np.cos(t - 1), 1 + 0 * t])
    time = i * 0.01
    return RunSignals(t, 1e-3 * rng.normal(size=n), 150.0, time, q, sens,
                      shapes=FamilyShapes.of_run(q, time))


def test_every_joints_spikes_at_once_are_the_joint_by_joint_terms():
    for runs in ([_run(360, (90, 250), 1.0, 0)],
                 [_run(360, (90, 250), 1.0, 1), _run(300, (120,), -1.0, 2)],
                 [_run(200, (), 1.0, 3), _run(240, (60, 150), -1.0, 4)]):
        revs = _reversals(runs, 0.01)
        travels = [r.travel_rad() for r in runs]
        directions = [r.shapes.directions for r in runs]
        joints = [0, 1, 2, 3]
        spikes = ReversalSpikes(runs, travels, revs, directions, joints)
        for width in (math.radians(2.0), math.radians(0.25), math.radians(16.0), 1e-7):
            decays = _decays(travels, revs, width)
            start, terms = spikes.terms(width)
            want_start = _start_transient(runs, decays)
            np.testing.assert_array_equal(start.columns, want_start.columns)
            assert (start.key, start.params, start.how, start.nuisance) == (
                want_start.key, want_start.params, want_start.how, want_start.nuisance)
            want = [w for j in joints
                    if (w := _reference_spike_term(runs, decays, j, revs, directions, width))]
            assert [t.key for t in terms] == [w.key for w in want] and want
            for got, ref in zip(terms, want, strict=True):
                np.testing.assert_array_equal(got.columns, ref.columns)
                assert got.columns.shape == ref.columns.shape
                assert (got.params, got.how, got.joint) == (ref.params, ref.how, ref.joint)
                assert got.summary(((None, 1.5, 0.2, "arcsec"),)) == \
                    "amplitude +1.5 arcsec (s.e. 0.2)"


def test_circle_terms_reevaluate_the_spikes_at_another_decay():
    runs = [_run(360, (90, 250), 1.0, 5), _run(360, (100, 260), -1.0, 6)]
    built = CircleTerms(runs, 4)
    before = {t.key: t.columns for t in built.fixed if t.key.startswith("spikes:")}
    assert before
    built.set_spike_width(0.5)
    built.set_spike_width(2.0)            # back to the default decay: the same columns
    after = {t.key: t.columns for t in built.fixed if t.key.startswith("spikes:")}
    assert before.keys() == after.keys()
    for key, cols in before.items():
        np.testing.assert_array_equal(cols, after[key])
