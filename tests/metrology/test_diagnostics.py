"""Circle diagnostics: harmonics 1..10 fitted jointly with steps and spikes at joint
reversals, through the library and ``dbbcal circle evaluate --json``.

Tolerance 1e-5 mm (the issue's): the synthetic profiles below are exact sums of model
terms, so the fit returns them to rounding error (~1e-13 mm); the true ellipse differs
from a pure second harmonic by terms of order (a - b)^2 / R = 3e-6 mm.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from dbbcal.cli import main
from dbbcal.errors import InputError
from dbbcal.metrology import CircleData, CircleMeta, write_circle_csv
from dbbcal.metrology.diagnostics import diagnose, joint_reversals

R = 150.0
N = 720
TOL = 1e-5


def _csv(tmp_path, name, angle_deg, dev_mm, joints_deg=None):
    meta = CircleMeta(name, np.array([0.0, 600.0, 120.0]), R)
    data = CircleData(angle_deg=angle_deg, deviation_mm=dev_mm, joints_deg=joints_deg,
                      time_s=np.arange(angle_deg.size) * 1e-3, meta=meta)
    return write_circle_csv(tmp_path / f"{name}.csv", data)


def _evaluate(path):
    res = CliRunner().invoke(main, ["circle", "evaluate", str(path), "--length", str(R),
                                    "--json"])
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)["diagnostics"]


def _harm(diag, order):
    (h,) = [h for h in diag["harmonics"] if h["order"] == order]
    return h


def _phase_close(a_deg, b_deg, amplitude_mm):
    # a phase error dphi moves the harmonic by amplitude * dphi: compare in mm
    d = (a_deg - b_deg + 180.0) % 360.0 - 180.0
    return abs(np.radians(d)) * amplitude_mm < TOL


def test_known_ellipse(tmp_path):
    """A true ellipse with semi-axes a, b, major axis at 30 deg: order 2 has amplitude
    (a - b) / 2 and phase 2 * 30 deg; the mean term is (a + b) / 2 - R."""
    a, b, axis = R + 0.012, R - 0.008, np.radians(30.0)
    ang = np.linspace(-90.0, 270.0, N, endpoint=False)
    th = np.radians(ang) - axis
    r = a * b / np.sqrt((b * np.cos(th)) ** 2 + (a * np.sin(th)) ** 2)
    diag = _evaluate(_csv(tmp_path, "ellipse", ang, r - R))
    assert [h["order"] for h in diag["harmonics"]] == list(range(1, 11))
    h2 = _harm(diag, 2)
    assert h2["amplitude_mm"] == pytest.approx((a - b) / 2, abs=TOL)
    assert _phase_close(h2["phase_deg"], 60.0, h2["amplitude_mm"])
    assert diag["mean_mm"] == pytest.approx((a + b) / 2 - R, abs=TOL)
    for k in (1, 3, 4, 5, 6, 7, 8, 9, 10):
        assert _harm(diag, k)["amplitude_mm"] < TOL
    assert diag["reversals"] == [] and diag["reversals_source"].startswith("none")


def test_known_third_harmonic_and_centre_offset(tmp_path):
    """4 um cos(3t - 200 deg) plus a 6 um offset of the centre towards 135 deg: order 3
    and order 1 come back with those amplitudes and phases."""
    ang = np.linspace(0.0, 360.0, N, endpoint=False)
    t = np.radians(ang)
    e, phi = 0.006, np.radians(135.0)
    # the exact distance from the nominal centre of a circle of radius R centred at e
    x, y = e * np.cos(phi), e * np.sin(phi)
    p = x * np.cos(t) + y * np.sin(t)
    r_offset = p + np.sqrt(R**2 - e**2 + p**2)
    dev = r_offset - R + 0.004 * np.cos(3 * t - np.radians(200.0))
    diag = _evaluate(_csv(tmp_path, "lobe3", ang, dev))
    h3, h1 = _harm(diag, 3), _harm(diag, 1)
    assert h3["amplitude_mm"] == pytest.approx(0.004, abs=TOL)
    assert _phase_close(h3["phase_deg"], 200.0, 0.004)
    assert h1["amplitude_mm"] == pytest.approx(e, abs=TOL)
    assert _phase_close(h1["phase_deg"], 135.0, e)
    assert diag["residual_rms_mm"] < TOL


def test_known_steps_at_joint_reversals(tmp_path):
    """Steps of +8 um and -5 um where joint 1 reverses (a joint path with turning points at
    the chosen samples), with a 3 um second harmonic: all three come back, no spike."""
    ang = np.linspace(-90.0, 270.0, N, endpoint=False)
    t = np.radians(ang)
    i1, i2 = 200, 530
    s = np.arange(N, dtype=float)
    # q1 rises to sample i1, falls to i2, rises again: turning points exactly there
    q1 = np.where(s <= i1, s, np.where(s <= i2, 2 * i1 - s, 2 * i1 - 2 * i2 + s)) * 0.05
    q = np.column_stack([q1, 10.0 + 0.0 * s, 20.0 * np.ones(N)])
    dev = (0.003 * np.cos(2 * t - np.radians(40.0)) + 0.008 * (s > i1) - 0.005 * (s > i2))
    diag = _evaluate(_csv(tmp_path, "steps", ang, dev, joints_deg=q))
    revs = diag["reversals"]
    assert [(r["joint"], r["index"]) for r in revs] == [(1, i1), (1, i2)]
    assert [r["angle_deg"] for r in revs] == pytest.approx(list(ang[[i1, i2]] % 360.0))
    assert revs[0]["step_mm"] == pytest.approx(0.008, abs=TOL)
    assert revs[1]["step_mm"] == pytest.approx(-0.005, abs=TOL)
    assert all(abs(r["spike_mm"]) < TOL for r in revs)
    h2 = _harm(diag, 2)
    assert h2["amplitude_mm"] == pytest.approx(0.003, abs=TOL)
    assert _phase_close(h2["phase_deg"], 40.0, 0.003)
    # fitted one after the other (harmonics first) the steps would leak into them
    harm_only = diagnose(t, R + dev, R)
    assert harm_only.residual_rms_mm > 10 * TOL
    assert abs(harm_only.harmonic(1).amplitude_mm) > 1e-3


def test_spike_recovered():
    t = np.linspace(0, 2 * np.pi, N, endpoint=False)
    i = 300
    travel = np.abs(t - t[i])
    dev = np.where(np.arange(N) > i, 0.01 * np.exp(-travel / np.radians(2.0)), 0.0)
    d = diagnose(t, R + dev, R, reversal_indices=[i])
    assert d.reversals[0].spike_mm == pytest.approx(0.01, abs=1e-12)
    assert abs(d.reversals[0].step_mm) < 1e-12


def test_reversals_ignore_encoder_noise():
    rng = np.random.default_rng(3)
    s = np.linspace(0, 1, 400)
    q = np.column_stack([np.sin(2 * np.pi * s) * 20 + rng.normal(0, 1e-4, 400),
                         1e-12 * s])
    revs = joint_reversals(q)
    assert [j for j, _ in revs] == [1, 1]
    assert [abs(i - k) <= 3 for (_, i), k in zip(revs, (100, 300), strict=True)] == [True] * 2


def test_a_short_arc_fits_only_what_it_determines():
    # on a 3 deg arc even order 1 is ill-conditioned (kappa 3e3): only the mean is fitted
    t = np.linspace(0, np.radians(3.0), 60)
    d = diagnose(t, R + 0.01 * t, R)
    assert d.harmonics == [] and d.order.order == 0
    assert "condition number" in d.order.reason
    with pytest.raises(InputError, match="determine up to order 0"):
        diagnose(t, R + 0.01 * t, R, orders=1)


def test_bad_input():
    with pytest.raises(InputError, match="not determined"):
        diagnose(np.linspace(0, 1, 10), np.full(10, R), R, orders=10)
    with pytest.raises(InputError, match="integer from 0 to 10"):
        diagnose(np.linspace(0, 6, 50), np.full(50, R), R, orders=11)


def test_a_design_kept_for_the_same_angles_and_joints_gives_the_fresh_fit():
    """diagnose keeps the design (reversals, order, columns, SVD) of the last angles and
    joints it saw: the fit of a second profile on them is the one made from scratch."""
    from dbbcal.metrology import diagnostics as D

    t = np.linspace(0.0, 2 * np.pi, 240, endpoint=False)
    q = np.column_stack([np.degrees(np.sin(t)), np.degrees(np.cos(2 * t))])
    profiles = [R + 1e-3 * np.cos(2 * t - 0.3) + 2e-4 * (np.arange(t.size) > 60),
                R + 5e-4 * np.sin(3 * t)]
    D._DESIGNS.clear()
    kept = [diagnose(t, r, R, joints_deg=q).to_dict() for r in profiles]
    assert len(D._DESIGNS) == 1
    fresh = []
    for r in profiles:
        D._DESIGNS.clear()
        fresh.append(diagnose(t, r, R, joints_deg=q).to_dict())
    assert kept == fresh
    other = diagnose(t, profiles[0], R, joints_deg=q + 1.0, spike_width_deg=3.0)
    assert len(D._DESIGNS) == 2 and other.spike_width_deg == 3.0
    for k in range(2 * D._DESIGNS_KEPT):
        diagnose(t, profiles[1], R, orders=k % 4)
    assert len(D._DESIGNS) == D._DESIGNS_KEPT
