"""Interferometer positioning: paper range/std and ISO 230-2 against a hand computation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dbbcal.errors import InputError
from dbbcal.metrology import (
    PositioningData,
    iso230_2,
    paper_range_std,
    read_positioning_csv,
    write_positioning_csv,
)

# Two targets (0 and 100 mm), two runs per direction. Deviations (measured - target), mm:
#   target   0: up 0.010, 0.014   down -0.002, 0.002
#   target 100: up 0.020, 0.020   down  0.009, 0.015
ROWS = [
    (0.0, 0.010, 1, 1), (0.0, 0.014, 1, 2), (0.0, -0.002, -1, 1), (0.0, 0.002, -1, 2),
    (100.0, 0.020, 1, 1), (100.0, 0.020, 1, 2), (100.0, 0.009, -1, 1), (100.0, 0.015, -1, 2),
]  # fmt: skip


def example() -> PositioningData:
    t = np.array([r[0] for r in ROWS])
    x = np.array([r[1] for r in ROWS])
    return PositioningData(t, t + x, [r[2] for r in ROWS], [r[3] for r in ROWS])


def test_paper_range_and_std_by_hand():
    rng_, std = paper_range_std(example())
    assert rng_ == pytest.approx(0.020 - (-0.002), abs=1e-12)
    # mean 0.011; squared deviations sum to 442e-6 mm^2; ddof = 1 -> / 7
    assert std == pytest.approx(math.sqrt(442e-6 / 7), abs=1e-12)
    assert paper_range_std(example(), ddof=0)[1] == pytest.approx(math.sqrt(442e-6 / 8))


def test_iso230_2_by_hand():
    with pytest.warns(UserWarning, match="asks for 5"):
        res = iso230_2(example())
    r2 = math.sqrt(2)
    np.testing.assert_allclose(res.targets_mm, [0, 100])
    np.testing.assert_allclose(res.mean_up_mm, [0.012, 0.020], atol=1e-12)
    np.testing.assert_allclose(res.mean_down_mm, [0.000, 0.012], atol=1e-12)
    # s of two values a, b is |a - b| / sqrt(2)
    np.testing.assert_allclose(res.s_up_mm, [0.004 / r2, 0.0], atol=1e-12)
    np.testing.assert_allclose(res.s_down_mm, [0.004 / r2, 0.006 / r2], atol=1e-12)
    np.testing.assert_allclose(res.B_j_mm, [0.012, 0.008], atol=1e-12)
    assert res.B_mm == pytest.approx(0.012, abs=1e-12)
    assert res.B_mean_mm == pytest.approx(0.010, abs=1e-12)
    assert res.R_up_mm == pytest.approx(4 * 0.004 / r2, abs=1e-12)
    assert res.R_down_mm == pytest.approx(4 * 0.006 / r2, abs=1e-12)
    # R_j = max(2 s_up + 2 s_down + |B_j|, R_up_j, R_down_j)
    np.testing.assert_allclose(
        res.R_j_mm, [4 * 0.004 / r2 + 0.012, max(2 * 0.006 / r2 + 0.008, 4 * 0.006 / r2)]
    )
    assert res.R_mm == pytest.approx(4 * 0.004 / r2 + 0.012, abs=1e-12)
    assert res.E_up_mm == pytest.approx(0.008, abs=1e-12)
    assert res.E_down_mm == pytest.approx(0.012, abs=1e-12)
    assert res.E_mm == pytest.approx(0.020, abs=1e-12)
    assert res.M_mm == pytest.approx(0.016 - 0.006, abs=1e-12)
    s = 0.004 / r2
    assert res.A_up_mm == pytest.approx(0.020 - (0.012 - 2 * s), abs=1e-12)
    assert res.A_down_mm == pytest.approx((0.012 + 2 * 0.006 / r2) - (0.0 - 2 * s), abs=1e-12)
    assert res.A_mm == pytest.approx((0.012 + 2 * 0.006 / r2) - (0.0 - 2 * s), abs=1e-12)
    assert res.runs == 2
    d = res.to_dict()
    assert d["A_mm"] == res.A_mm
    np.testing.assert_allclose(d["mean_up_mm"], [0.012, 0.02], atol=1e-12)


def test_iso230_2_needs_both_directions_and_two_runs():
    d = example()
    up = d.direction > 0
    only_up = PositioningData(d.target_mm[up], d.measured_mm[up], d.direction[up], d.run[up])
    with pytest.raises(InputError, match=r"0 reading\(s\) in direction down"):
        iso230_2(only_up)
    rep = PositioningData(d.target_mm, d.measured_mm, d.direction, np.ones(8, dtype=int))
    with pytest.raises(InputError, match="run number repeats"):
        iso230_2(rep)


def test_csv_round_trip_and_direction_words(tmp_path):
    p = write_positioning_csv(tmp_path / "x.csv", example())
    back = read_positioning_csv(p)
    np.testing.assert_array_equal(back.measured_mm, example().measured_mm)
    np.testing.assert_array_equal(back.direction, example().direction)
    q = tmp_path / "words.csv"
    q.write_text("# axis X\nrun,direction,target_mm,measured_mm\n1,UP,0,0.01\n1,down,0,0.0\n")
    w = read_positioning_csv(q)
    assert w.direction.tolist() == [1, -1]
    np.testing.assert_allclose(w.deviation_mm, [0.01, 0.0])
    with pytest.raises(InputError, match="already exists"):
        write_positioning_csv(p, example())


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("target,measured_mm,direction,run\n0,0,+,1\n", r"'target_mm' is missing \(found 'target'"),
        (
            "target_mm,measured_mm,direction,run\n0,0,left,1\n",
            r"line 2, column 'direction'.*'\+' or 'up'",
        ),
        ("target_mm,measured_mm,direction,run\n0,x,+,1\n", r"line 2, column 'measured_mm'"),
        ("target_mm,measured_mm,direction,run\n0,0,+,1.5\n", r"line 2, column 'run'"),
        ("target_mm,measured_mm,direction,run\n", r"no data rows"),
    ],
)
def test_csv_validation(tmp_path, text, match):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(InputError, match=match) as exc:
        read_positioning_csv(p)
    assert str(p) in str(exc.value)
