"""The DBB instrument model: readings, quantisation, noise, range, sampling."""

from __future__ import annotations

import numpy as np
import pytest

from dbbcal.errors import InputError
from dbbcal.metrology import (
    DbbInstrument,
    ReadingOutOfRangeError,
    dbb_readings,
    sample_trajectory,
    simulate_dbb_test,
)

C = np.array([35.0, 571.0, 120.0])
L = 150.0
IDEAL = DbbInstrument(resolution_mm=0.0, noise_mm=0.0)


def sphere_points(dev, n=500, seed=0):
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return C + (L + dev)[:, None] * u


def test_reading_is_distance_minus_nominal_length():
    dev = np.linspace(-0.9, 0.9, 500)
    got = dbb_readings(sphere_points(dev), C, L, IDEAL)
    np.testing.assert_allclose(got, dev, atol=1e-12)


def test_default_instrument_is_the_paper_notes_one():
    d = DbbInstrument()
    assert (d.resolution_mm, d.range_mm, d.sample_rate_hz) == (1e-4, 1.0, 1000.0)
    assert d.accuracy_bound_mm(1.0) == pytest.approx(0.7e-3 + 0.003)


def test_quantisation_to_resolution():
    dev = np.random.default_rng(1).uniform(-0.5, 0.5, 500)
    got = dbb_readings(sphere_points(dev), C, L, DbbInstrument(noise_mm=0.0))
    steps = got / 1e-4
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
    assert np.max(np.abs(got - dev)) <= 0.5e-4 + 1e-12


def test_scale_error_multiplies_the_reading():
    dev = np.linspace(-0.8, 0.8, 50)
    inst = DbbInstrument(resolution_mm=0.0, noise_mm=0.0, scale_error=0.002)
    np.testing.assert_allclose(dbb_readings(sphere_points(dev, 50), C, L, inst), dev * 1.002)
    drawn = DbbInstrument().with_random_scale(np.random.default_rng(0))
    assert 0 < abs(drawn.scale_error) <= 0.003


def test_noise_is_seeded_and_has_the_stated_std():
    n = 20000
    p = sphere_points(np.zeros(n), n)
    inst = DbbInstrument()
    a = dbb_readings(p, C, L, inst, np.random.default_rng(42))
    b = dbb_readings(p, C, L, inst, np.random.default_rng(42))
    np.testing.assert_array_equal(a, b)
    # quantisation adds q^2/12 to the variance; the sample std of n normal values has
    # relative standard error 1/sqrt(2n) = 0.5 %, so 3 % is a 6-sigma band
    expected = np.sqrt(inst.noise_mm**2 + inst.resolution_mm**2 / 12)
    assert np.std(a) == pytest.approx(expected, rel=0.03)
    # without a generator: no noise
    assert np.all(dbb_readings(p, C, L, inst) == 0)


def test_out_of_range_raises_with_indices_or_reads_nan():
    dev = np.array([0.0, 0.5, 1.2, -1.5, 0.1])
    p = sphere_points(dev, 5)
    with pytest.raises(ReadingOutOfRangeError, match=r"2 of 5 samples.*sample 2") as exc:
        dbb_readings(p, C, L)
    assert exc.value.indices.tolist() == [2, 3]
    assert exc.value.exit_code == 2
    got = dbb_readings(p, C, L, DbbInstrument(on_out_of_range="nan", noise_mm=0))
    assert np.isnan(got[[2, 3]]).all() and np.isfinite(got[[0, 1, 4]]).all()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"tool_positions_mm": np.zeros((3, 2))}, "shape"),
        ({"centre_mm": np.zeros(2)}, "shape"),
        ({"nominal_length_mm": -1.0}, "positive"),
    ],
)
def test_bad_arguments(kwargs, match):
    args = {
        "tool_positions_mm": sphere_points(np.zeros(3), 3),
        "centre_mm": C,
        "nominal_length_mm": L,
    }
    args.update(kwargs)
    with pytest.raises(InputError, match=match):
        dbb_readings(**args)
    with pytest.raises(InputError, match="resolution_mm"):
        DbbInstrument(resolution_mm=-1)


def test_sample_trajectory_at_instrument_rate():
    t = np.array([0.0, 0.5, 1.0])
    p = np.array([[0.0, 0, 0], [5.0, 1, 0], [10.0, 0, 0]])
    ts, ps = sample_trajectory(t, p, 1000.0)
    assert ts.size == 1001 and ts[0] == 0 and ts[-1] == pytest.approx(1.0)
    np.testing.assert_allclose(np.diff(ts), 1e-3, atol=1e-12)
    np.testing.assert_allclose(ps[:, 0], 10 * ts, atol=1e-12)  # piecewise linear: exact
    np.testing.assert_allclose(ps[500], [5, 1, 0], atol=1e-12)
    with pytest.raises(InputError, match="strictly increasing"):
        sample_trajectory([0.0, 1.0, 1.0], np.zeros((3, 3)))


def test_simulated_circle_test_reads_the_radial_error():
    # a circle of radius L + 0.01 mm at 1 rad/s, given at 10 ms steps
    tt = np.linspace(0, 2 * np.pi, 629)
    p = C + np.column_stack([(L + 0.01) * np.cos(tt), (L + 0.01) * np.sin(tt), 0 * tt])
    data = simulate_dbb_test(tt, p, C, L, IDEAL)
    assert data.n_samples == int(np.floor(tt[-1] * 1000)) + 1
    # interpolating along chords shortens the radius by at most the sagitta R(1 - cos(h/2))
    h = tt[1] - tt[0]
    sagitta = (L + 0.01) * (1 - np.cos(h / 2))
    assert np.all(data.deviation_mm <= 0.01 + 1e-12)
    assert data.deviation_mm.min() == pytest.approx(0.01 - sagitta, abs=1e-9)
    assert np.all(np.diff(data.angle_deg) > 0)  # unwrapped, counter-clockwise
    assert data.angle_deg[-1] - data.angle_deg[0] == pytest.approx(360.0, abs=0.1)
