"""Knots and compensated knots of several circles in one batch: those of one circle at a
time, bit for bit, errors included."""

import numpy as np
import pytest

import dbbcal
from dbbcal.errors import ComputationError, UnreachableError
from dbbcal.simulate.experiment import ExperimentConfig
from dbbcal.simulate.motion import (
    circle_knots,
    circle_knots_batch,
    compensated_knots,
    compensated_knots_batch,
)

RPY = (180.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def cell():
    nominal = dbbcal.load_robot("epson-c4-a901")
    centres, names = ExperimentConfig().resolved_centres()
    return nominal, centres[[0, 7, 14, 21, 29]], [names[i] for i in (0, 7, 14, 21, 29)]


def _same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.angle_rad, y.angle_rad)
        np.testing.assert_array_equal(x.q, y.q)
        if x.q_centre is None:
            assert y.q_centre is None
        else:
            np.testing.assert_array_equal(x.q_centre, y.q_centre)


def test_circle_knots_batch_is_circle_knots_bit_for_bit(cell):
    nominal, centres, names = cell
    batch = circle_knots_batch(nominal, centres, 150.0, RPY, names=names)
    _same(batch, [circle_knots(nominal, c, 150.0, RPY, name=n)
                  for c, n in zip(centres, names, strict=True)])
    # seeded, 50 mm above (the demo's off-plane circles)
    up = centres + np.array([0.0, 0.0, 50.0])
    seeds = [kn.q[0] for kn in batch]
    _same(circle_knots_batch(nominal, up, 150.0, RPY, q_seeds=seeds, names=names),
          [circle_knots(nominal, c, 150.0, RPY, q_seed=s, name=n)
           for c, s, n in zip(up, seeds, names, strict=True)])


def test_circle_knots_batch_raises_the_first_circles_error(cell):
    nominal, centres, names = cell
    bad = centres.copy()
    bad[1] = [2000.0, 0.0, 0.0]          # out of reach
    bad[3] = [2500.0, 0.0, 0.0]
    coarse = {"knot_step_deg": 10.0}     # 36 knots: the failing circle's restarts are slow
    with pytest.raises(UnreachableError) as one:
        circle_knots(nominal, bad[1], 150.0, RPY, name=names[1], **coarse)
    with pytest.raises(UnreachableError) as batch:
        circle_knots_batch(nominal, bad, 150.0, RPY, names=names, **coarse)
    assert str(batch.value) == str(one.value)
    assert names[1] in str(batch.value)
    with pytest.raises(dbbcal.errors.InputError, match="one of each per circle"):
        circle_knots_batch(nominal, centres, 150.0, RPY, names=names[:2])


def test_compensated_knots_batch_is_compensated_knots_bit_for_bit(cell):
    nominal, centres, names = cell
    rng = np.random.default_rng(5)
    calibrated = nominal.with_params(nominal.params + rng.normal(0.0, 1e-3, nominal.params.size))
    knots = circle_knots_batch(nominal, centres, 150.0, RPY, names=names)
    believed = [calibrated.fk_positions(kn.q_centre[None])[0] for kn in knots]
    batch = compensated_knots_batch(calibrated, knots, believed, 150.0, RPY, names=names)
    _same(batch, [compensated_knots(calibrated, kn, c, 150.0, RPY, name=n)
                  for kn, c, n in zip(knots, believed, names, strict=True)])
    moved = max(np.abs(b.q - kn.q).max() for b, kn in zip(batch, knots, strict=True))
    assert moved > 1e-6                   # the compensation did something


def test_compensated_knots_batch_raises_the_circles_error(cell):
    nominal, centres, names = cell
    knots = circle_knots_batch(nominal, centres[:2], 150.0, RPY, names=names[:2],
                               knot_step_deg=10.0)
    far = [np.array([2000.0, 0.0, 0.0]), centres[1]]   # the first circle cannot be reached
    with pytest.raises(ComputationError, match=f"compensation failed on {names[0]}"):
        compensated_knots_batch(nominal, knots, far, 150.0, RPY, names=names[:2])
