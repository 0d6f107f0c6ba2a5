"""ISO 230-4 figures: G, F, H, G(b) on paths with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from dbbcal.errors import InputError
from dbbcal.metrology import (
    bidirectional_circular_deviation,
    circular_deviation,
    circular_hysteresis,
    evaluate_circle,
    lsc,
    mzc,
    radial_deviation,
    xy_to_profile,
)

N = 720
T = np.linspace(0, 2 * np.pi, N, endpoint=False)


def test_g_uses_lsc_or_mzc_centre():
    r = 150 + 0.01 * np.cos(2 * T) + 0.004 * np.sin(5 * T + 0.3) + 0.002 * np.cos(T)
    assert circular_deviation(T, r) == pytest.approx(lsc(T, r).roundness_mm, abs=0)
    assert circular_deviation(T, r, centre="mzc") == pytest.approx(mzc(T, r).roundness_mm, abs=0)
    # the first harmonic is an offset of the centre; G removes it, F does not
    assert circular_deviation(T, r, "mzc") <= circular_deviation(T, r, "lsc")
    with pytest.raises(InputError, match="'lsc' or 'mzc'"):
        circular_deviation(T, r, centre="mcc")


def test_radial_deviation_is_actual_minus_nominal_about_nominal_centre():
    e = 0.02
    t, r = xy_to_profile(np.column_stack([150 * np.cos(T) + e, 150 * np.sin(T)]))
    fmax, fmin = radial_deviation(r, 150.0)
    assert fmax == pytest.approx(e, abs=1e-12)  # sample at t = 0 lies on the offset
    assert fmin == pytest.approx(-e, abs=1e-12)
    # while G (LSC centre) of the same offset circle is zero
    assert circular_deviation(t, r) < 1e-12


def test_hysteresis_of_opposite_ovals_is_twice_the_amplitude():
    a = 0.006
    cw = 150 + a * np.cos(2 * T)
    ccw = 150 - a * np.cos(2 * T)
    assert circular_hysteresis(T[::-1], cw[::-1], T, ccw) == pytest.approx(2 * a, abs=1e-12)


def test_hysteresis_with_different_sample_angles_within_interpolation_error():
    # Paths sampled on interleaved grids: linear interpolation of a cos 2t over a
    # step h errs by at most a (2h)^2 / 8.
    a, lag = 0.005, 0.003
    t2 = T + np.pi / N
    cw = 150 + a * np.cos(2 * T) + lag
    ccw = 150 + a * np.cos(2 * t2) - lag
    h = 2 * np.pi / N
    H = circular_hysteresis(T, cw, t2, ccw)
    assert H == pytest.approx(2 * lag, abs=a * (2 * h) ** 2 / 8 + 1e-12)


def test_bidirectional_g_of_two_concentric_circles_is_their_separation():
    cw = np.full(N, 150.004)
    ccw = np.full(N, 149.999)
    assert bidirectional_circular_deviation(T, cw, T, ccw) == pytest.approx(0.005, abs=1e-12)
    gb = bidirectional_circular_deviation(T, cw + 0.001 * np.cos(3 * T), T, ccw, centre="mzc")
    assert gb >= circular_deviation(T, cw + 0.001 * np.cos(3 * T), "mzc") - 1e-12
    assert gb == pytest.approx(0.005 + 0.001, abs=1e-9)


def test_evaluate_circle_dict_has_design_keys():
    r = 150 + 0.01 * np.cos(2 * T)
    d = evaluate_circle(T, r, 150.0).to_dict()
    assert d["samples"] == N
    assert d["re_mm"] == pytest.approx(0.02, abs=1e-12)
    for k in ("lsc", "mzc", "mcc", "mic"):
        assert set(d[k]) == {"centre_mm", "radius_mm", "roundness_mm"}
        assert len(d[k]["centre_mm"]) == 2
    assert {"G_mm", "F_max_mm", "F_min_mm"} <= set(d["iso230_4"])
    assert d["iso230_4"]["F_max_mm"] == pytest.approx(0.01, abs=1e-12)
    assert d["iso230_4"]["F_min_mm"] == pytest.approx(-0.01, abs=1e-12)
    assert d["mcc"]["radius_mm"] == pytest.approx(150.01, abs=1e-9)
    assert d["mic"]["radius_mm"] == pytest.approx(149.99, abs=1e-9)
