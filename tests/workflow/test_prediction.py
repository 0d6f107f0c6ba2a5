"""Predictions after compensation and their verdict (dbbcal.workflow.prediction)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dbbcal.workflow.prediction import (
    PREDICTION_FLOOR_MM,
    FigurePrediction,
    ParameterCovariance,
    judge_prediction,
)


def test_judge_prediction_within_above_below_and_unknown():
    pred = FigurePrediction(0.100, 0.010, 0.008, 0.006, "predicted, held out")
    assert judge_prediction(0.115, pred)[0] == "as predicted"        # +1.5 std
    assert judge_prediction(0.125, pred)[0] == "did not deliver"     # +2.5 std
    assert judge_prediction(0.075, pred)[0] == "better than predicted"
    verdict, text = judge_prediction(0.2, FigurePrediction(0.1, math.nan, math.nan, 0.0))
    assert verdict == "uncertainty unknown" and "not judged" in text


def test_a_covariance_without_finite_standard_errors_propagates_nothing():
    """One set-up: the clustered covariance is undefined (std inf, correlation NaN); the
    prediction's uncertainty is then unknown, not the noise part alone (which would
    claim a precision the calibration does not have)."""
    inf = ParameterCovariance(("a", "b"), np.array([[np.inf, np.nan], [np.nan, np.inf]]))
    assert not inf.finite and inf.directions(["a", "b", "c"]).shape == (3, 0)
    ok = ParameterCovariance(("a", "b"), np.array([[4.0, 0.0], [0.0, 1.0]]))
    d = ok.directions(["c", "b", "a"])
    assert ok.finite and d.shape == (3, 2)
    assert np.allclose(d @ d.T, [[0, 0, 0], [0, 1, 0], [0, 0, 4]])   # the covariance back


def test_prediction_json_round_trip_keeps_an_unknown_uncertainty_unknown():
    import json

    from dbbcal.fileio import json_text

    p = FigurePrediction(0.1, math.nan, math.nan, 0.002, "s")
    back = FigurePrediction.from_json_dict(json.loads(json_text(p.to_json_dict())))
    assert math.isnan(back.std_mm) and back.noise_std_mm == pytest.approx(0.002)
    q = FigurePrediction(0.1, PREDICTION_FLOOR_MM, 0.0, 0.0, "s")
    assert FigurePrediction.from_json_dict(q.to_json_dict()) == q


def test_a_batch_function_is_kept_for_its_last_two_batches():
    from dbbcal.workflow.prediction import _kept_for_batches

    calls = []

    def f(ee):
        calls.append(ee)
        return ee * 2.0

    g = _kept_for_batches(f)
    a, b, c = np.ones((2, 3)), np.zeros((2, 3)), np.ones((2, 3))
    assert g(a) is g(a)
    g(b)
    g(a)
    assert len(calls) == 2                       # a and b kept
    np.testing.assert_array_equal(g(c), c * 2.0)  # equal values, another batch: computed
    assert len(calls) == 3
    g(b)                                          # kept: the last two are b and c
    g(a)                                          # a was dropped
    assert len(calls) == 4


def test_known_figures_are_used_only_for_the_very_same_profile():
    from dbbcal.workflow.prediction import _known_values

    t = np.linspace(0.0, 6.0, 7)
    r = 150.0 + 1e-3 * np.sin(t)
    assert _known_values(None, t, r) is None
    assert _known_values((t, r.copy(), 0.1, 0.2), t, r) == {"re": 0.1, "G": 0.2}
    assert _known_values((t, r + 1e-15 * 150.0, 0.1, 0.2), t, r) is None
    assert _known_values((t[:-1], r[:-1], 0.1, 0.2), t, r) is None
    z = np.zeros(3)
    assert _known_values((z, -z, 0.0, 0.0), z, z) is None     # -0.0 is not 0.0's bits
