"""The set-up diagnosis's shortcuts give the bits of the way round they replace: the plays
of every joint at once (:meth:`CircleTerms.play_parts`,
:meth:`FamilyShapes.lost_motion_columns`) against the per-joint play terms, each kept per
widths (a cache keyed on anything less would hand one widths' plays to another); the
spikes' decays of every reversal at once against one reversal's; the cyclic search's
exponentials kept per order against the direct product."""

from __future__ import annotations

import numpy as np

from dbbcal.metrology.circle_signatures import CircleTerms, RunSignals, _decays, _spike_shape
from dbbcal.metrology.cyclic_search import (
    SharedExponentials,
    _Exponentials,
    _scan_joint,
    _Search,
)
from dbbcal.workflow.joint_effect_shapes import FamilyShapes

R = 150.0
ARCMIN = np.radians(1 / 60)


def _run(n=540, reversals=(150, 400), seed=0, sign=1.0) -> RunSignals:
    """A synthetic run of a 3-joint robot: joint 1 turning at ``reversals``, joint 2
    moving smoothly, joint 3 reversing once; sensitivities of a few 100 mm/rad."""
    t = sign * np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    i = np.arange(n, dtype=float)
    i1, i2 = reversals
    q1 = np.where(i <= i1, i, np.where(i <= i2, 2 * i1 - i, 2 * i1 - 2 * i2 + i)) * 2e-4
    q2 = 0.4 * np.sin(t)
    q3 = 0.05 * np.abs(i - n / 2) / n
    q = np.column_stack([q1, q2, q3])
    sens = np.column_stack([600.0 * np.cos(t - 0.3), 300.0 * np.sin(t), 80.0 + 0 * t])
    time = i * 0.01
    dev = 1e-3 * np.random.default_rng(seed).normal(size=n)
    return RunSignals(t, dev, R, time, q, sens, shapes=FamilyShapes.of_run(q, time))


def test_every_joints_play_at_once_is_each_joints_play_to_the_bit():
    run = _run()
    shapes = run.shapes
    joints = np.array([1, 2, 3])
    for widths in ([0.0, 0.0, 0.0], [0.8 * ARCMIN, 0.0, 3.0 * ARCMIN],
                   [1e-9, 2.5 * ARCMIN, 0.3 * ARCMIN], [1.0, 1.0, 1.0]):
        play, slope = shapes.lost_motion_columns(joints, widths)
        for k, (j, w) in enumerate(zip(joints, widths, strict=True)):
            want_play, want_slope = shapes.lost_motion(int(j), w)
            np.testing.assert_array_equal(play[:, k], want_play)
            np.testing.assert_array_equal(slope[:, k], want_slope)


def test_play_parts_are_the_play_terms_kept_per_widths():
    built = CircleTerms([_run(seed=1), _run(seed=2, sign=-1.0)], 4)
    joints = built.lost_motion_joints
    assert len(joints) >= 2
    rng = np.random.default_rng(3)
    trials = [np.zeros(3)] + [np.where(rng.random(3) < 0.3, 0.0, rng.random(3) * 4 * ARCMIN)
                              for _ in range(6)]
    trials.append(trials[1].copy())                            # asked again
    for widths in trials + trials[::-1]:
        offsets, cols = built.play_parts(widths)
        for k, j in enumerate(joints):
            term = built.play_term(j, widths[j])
            np.testing.assert_array_equal(cols[:, k], term.columns[:, 0])
            if term.offset is None:
                assert widths[j] == 0.0
            else:
                np.testing.assert_array_equal(offsets[:, k], term.offset)
    assert len(built._play_parts) == len({w.tobytes() for w in trials})


def test_the_decays_of_all_reversals_at_once_are_each_spike_shape():
    run = _run()
    travel = run.travel_rad()
    n = travel.size
    revs = [{1: [150, 400], 2: [0, 150], 3: [n - 1]}]
    for width in (np.radians(2.0), np.radians(0.25), 1e-6):
        decays = _decays([travel], revs, width)[0]
        assert sorted(decays) == [-1, 0, 150, 400, n - 1]
        for index, row in decays.items():
            np.testing.assert_array_equal(row, _spike_shape(travel, index, width))


def test_exponentials_kept_per_order_are_the_direct_products():
    q = 0.4 * np.sin(np.linspace(0.0, 6.0, 301)) + 0.1
    orders = np.arange(20.0, 90.0)
    table = _Exponentials(q, orders)
    rng = np.random.default_rng(4)
    for _ in range(5):                     # overlapping subsets, in and out of order
        h = np.unique(rng.choice(orders, 17))
        np.testing.assert_array_equal(table.of(h, 10**9), np.exp(1j * q[:, None] * h[None, :]))
    assert 0 < table.kept < orders.size * q.size
    kept = table.kept
    for h in (np.array([20.5, 30.0]), orders[[3, 5, 69]] - 100):     # not in the range
        np.testing.assert_array_equal(table.of(h, 10**9), np.exp(1j * q[:, None] * h[None, :]))
    h = np.setdiff1d(orders, orders[table.done])[:4]
    np.testing.assert_array_equal(table.of(h, 0), np.exp(1j * q[:, None] * h[None, :]))
    assert table.kept == kept                                         # over the budget


def test_the_search_scans_uneven_orders_sharing_exponentials_to_the_bit():
    run = _run()
    built = CircleTerms([run], 4)
    search = _Search([run], run.deviation_mm, lambda lines: built.terms(None, lines))
    j = 1
    base = search.orders[j]
    rng = np.random.default_rng(6)
    for cut in (3, 8, 3):
        orders = np.delete(base, [cut, cut + 5])[: 40]           # gaps: not evenly spaced
        r = rng.normal(size=run.n)
        want = _scan_joint(run.joints_rad[:, j], run.sensitivity_mm_per_rad[:, j], r, orders)
        np.testing.assert_array_equal(search.scan(j, 1, r, orders), want)
    assert search._exponentials[j, 1].kept > 0


def test_a_setups_search_stacks_its_runs_exponentials_to_the_bit():
    runs = [_run(seed=7), _run(seed=8, sign=-1.0)]
    shared = SharedExponentials()
    singles = []
    for run in runs:                            # each run's own search keeps its blocks
        built = CircleTerms([run], 4)
        singles.append(_Search([run], run.deviation_mm,
                               lambda lines, b=built: b.terms(None, lines), shared=shared))
    built = CircleTerms(runs, 4)
    d = np.concatenate([r.deviation_mm for r in runs])
    both = _Search(runs, d, lambda lines: built.terms(None, lines), shared=shared)
    alone = _Search(runs, d, lambda lines: built.terms(None, lines))
    rng = np.random.default_rng(9)
    j = 1
    base = both.orders[j]
    for orders in (base[::3], np.delete(base, [4, 9])[:50], base[10:30]):
        for search in singles:
            search.scan(j, 1, rng.normal(size=search.q.shape[0]), orders)
        r = rng.normal(size=d.size)
        np.testing.assert_array_equal(both.scan(j, 1, r, orders), alone.scan(j, 1, r, orders))
        key = (j, 1, orders.tobytes())
        for got, want in zip(both._blocks[key], alone._blocks[key], strict=True):
            np.testing.assert_array_equal(got.z, want.z)
            np.testing.assert_array_equal(got.det, want.det)
    assert shared.kept > 0
    # the uneven orders' exponentials: the set-up's search stacked its runs', the plain
    # search computed its own
    assert both._exponentials[j, 1].kept == 0 < alone._exponentials[j, 1].kept
