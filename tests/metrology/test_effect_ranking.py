"""The ranked effect diagnosis on synthetic profiles: the joint QR fit, what it reports for
correlated signatures, the harmonic order an arc determines, and the building blocks (the
joint-level effects' shapes from the parameter families, the periodogram) against direct
computations."""

from __future__ import annotations

import numpy as np
import pytest

from dbbcal.errors import InputError
from dbbcal.metrology.circle_signatures import CircleTerms, RunSignals
from dbbcal.metrology.cyclic_search import _scan_joint, _Search
from dbbcal.metrology.effect_diagnosis import diagnose_effects
from dbbcal.metrology.effect_ranking import EffectTerm, rank_effects
from dbbcal.metrology.harmonic_order import MAX_CONDITION, determined_order
from dbbcal.workflow.joint_effect_shapes import FamilyShapes

R = 150.0


def _term(key, cols, nuisance=False):
    cols = np.asarray(cols, float).reshape(len(cols), -1)
    return EffectTerm(key, key, cols, tuple((f"p{k}", "µm", 1e3) for k in range(cols.shape[1])),
                      "test", nuisance=nuisance)


def test_contributions_are_exact_and_shared_signatures_counted_once():
    """d = 3 a + 2 b with a and b 90 % alike: the joint fit gives each its own share (RMS of
    3a and 2b), while fitting each alone would count the shared part twice."""
    rng = np.random.default_rng(0)
    n = 400
    a = rng.normal(size=n)
    b = 0.9 * a + np.sqrt(1 - 0.81) * rng.normal(size=n)
    d = 3e-3 * a + 2e-3 * b
    r = rank_effects(d, [_term("a", a), _term("b", b)])
    assert r.item("a").rms_um == pytest.approx(3 * np.sqrt(np.mean(a**2)), rel=1e-9)
    assert r.item("b").rms_um == pytest.approx(2 * np.sqrt(np.mean(b**2)), rel=1e-9)
    assert r.residual_rms_um < 1e-9
    # one at a time each would take the other's shared part: double counting
    alone_a = abs(a @ d / (a @ a)) * np.sqrt(np.mean(a**2)) * 1e3
    assert alone_a > 1.4 * r.item("a").rms_um
    # the unique part is what a explains beyond b: smaller than its contribution, and the
    # item says with whom it shares
    assert r.item("a").unique_rms_um < 0.5 * r.item("a").rms_um
    assert r.item("a").shares_with == ("b",)


def test_a_signature_inside_the_others_is_not_determined():
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    c = np.ones_like(t)
    r = rank_effects(0.01 * c, [_term("mean", c), _term("copy", 2 * c + 1e-9 * np.cos(t))])
    # one of the two is left out (which is arbitrary: they are alike), naming the other
    (dropped, why), = r.not_determined
    kept = ({"mean", "copy"} - {dropped}).pop()
    assert f"within that of {kept}" in why and "independence" in why
    assert r.item(kept).rms_um == pytest.approx(10.0, rel=1e-6)


def test_significance_separates_noise_from_an_effect():
    rng = np.random.default_rng(1)
    t = np.linspace(0, 2 * np.pi, 1000, endpoint=False)
    d = 5e-3 * np.cos(2 * t) + rng.normal(0, 0.35e-3, t.size)
    r = rank_effects(d, [_term("c2", np.cos(2 * t)), _term("s3", np.sin(3 * t))])
    assert [it.key for it in r.found] == ["c2"]
    assert r.item("s3").status == "not significant"
    assert r.item("c2").values[0][1] == pytest.approx(5.0, abs=0.1)


def test_rank_effects_refuses_too_few_samples():
    with pytest.raises(InputError, match="cannot determine"):
        rank_effects(np.zeros(3), [_term("a", np.eye(3))])


@pytest.mark.parametrize(("arc_deg", "samples", "order"),
                         [(360, 720, 10), (220, 360, 3), (180, 360, 2), (90, 200, 1),
                          (45, 100, 0), (360, 6, 2)])
def test_order_the_arc_determines(arc_deg, samples, order):
    t = np.radians(np.linspace(0, arc_deg, samples, endpoint=arc_deg < 360))
    got = determined_order(t)
    assert got.order == order
    assert got.condition_number <= MAX_CONDITION
    assert got.next_condition_number is None or got.order == 10 or (
        got.next_condition_number > MAX_CONDITION or samples < 2 * order + 4)


def _reference_play(x, width, start):
    h = 0.5 * width
    prev, side = x[0] - start * h, float(start)
    y, sides = [prev], [side]
    for xi in x[1:]:
        if prev < xi - h:
            prev, side = xi - h, 1.0
        elif prev > xi + h:
            prev, side = xi + h, -1.0
        y.append(prev)
        sides.append(side)
    return np.asarray(y) - x, np.asarray(sides)


def _monotone_runs(rng, n_runs: int, min_travel: float):
    """(N,) a path of ``n_runs`` monotone runs, each travelling more than ``min_travel``,
    with flats (samples rounded), as a joint moves on a circle."""
    parts, x = [], 0.0
    for k in range(n_runs):
        travel = min_travel * float(rng.uniform(1.05, 4.0))
        steps = rng.uniform(0.0, 1.0, int(rng.integers(5, 80)))
        seg = x + (-1) ** k * travel * np.cumsum(steps) / steps.sum()
        parts.append(seg)
        x = seg[-1]
    return np.round(np.concatenate([[0.0], *parts]), 3)


def test_lost_motion_shape_is_the_play_operator():
    """The families' flank (transition = the width) is the play operator of that width on
    joints that travel more than the width between reversals (a ball-bar circle's); the
    first direction of motion engaged at the first sample."""
    rng = np.random.default_rng(2)
    for _ in range(60):
        w = float(rng.uniform(0.01, 0.5))
        x = _monotone_runs(rng, int(rng.integers(1, 6)), w)
        x = x if rng.uniform() < 0.5 else -x
        q = np.column_stack([x, np.zeros_like(x)])
        shapes = FamilyShapes.of_run(q)
        off, _ = shapes.lost_motion(1, w)
        start = float(np.sign(x[np.flatnonzero(np.diff(x))[0] + 1] - x[0]))
        ref_off, _ = _reference_play(x, w, start)
        np.testing.assert_allclose(off, ref_off, atol=1e-12)


def test_lost_motion_slope_is_the_width_derivative():
    """The Gauss-Newton slope against central differences of the offset in the width
    (away from the samples where a transition starts or ends: there the offset has a kink,
    and the difference step is kept smaller than any sample's distance to one)."""
    t = np.linspace(0, 4 * np.pi, 2000)
    q = np.column_stack([0.3 * np.sin(t), 0.2 * np.cos(1.3 * t)])
    shapes = FamilyShapes.of_run(q, t)
    h = 1e-9
    for joint, w in ((1, 2e-3), (2, 5e-3)):
        num = (shapes.lost_motion(joint, w + h)[0] - shapes.lost_motion(joint, w - h)[0]) / (2 * h)
        np.testing.assert_allclose(shapes.lost_motion(joint, w)[1], num, atol=1e-6)
        # at width 0 the play switches at once: -1/2 of the direction of the last step
        off0, slope0 = shapes.lost_motion(joint, 0.0)
        assert not off0.any()
        step = np.diff(q[:, joint - 1])
        np.testing.assert_allclose(slope0[1:], -0.5 * np.sign(step))


def test_servo_and_transmission_shapes():
    time = np.linspace(0, 1, 50)
    q = time[:, None] * np.array([1.0, 2.0]) + 0.1 * time[:, None] ** 2
    shapes = FamilyShapes.of_run(q, time)
    np.testing.assert_allclose(shapes.servo_lag(), -np.gradient(q, time, axis=0,
                                                                edge_order=2), rtol=1e-12)
    assert FamilyShapes.of_run(q).servo_lag() is None          # no times, no rates
    tb = shapes.transmission(2, [3.0, 200.0])
    assert tb.shape == (50, 4)
    np.testing.assert_allclose(tb[:, 3], np.sin(200.0 * q[:, 1]), atol=1e-12)
    np.testing.assert_allclose(tb[:, 0], np.cos(3.0 * q[:, 1]), atol=1e-12)


def test_run_signals_need_the_shapes_with_the_sensitivities():
    t, q, sens, time = _joint_circle()
    with pytest.raises(ValueError, match="shapes"):
        RunSignals(t, np.zeros_like(t), R, time, q, sens)


def test_periodogram_equals_the_sums_of_squares_of_direct_fits():
    rng = np.random.default_rng(3)
    n = 600
    q = np.cumsum(np.abs(rng.normal(0, 2e-3, n)))
    s = 1.0 + 0.3 * np.sin(np.arange(n) / 50)
    r = rng.normal(size=n)
    shapes = FamilyShapes.of_run(q[:, None])     # the fit's own cyclic columns
    for orders in (np.arange(40.0, 300.0), np.array([41.0, 97.5, 233.0])):
        got = _scan_joint(q, s, r, orders)
        want = []
        for h in orders:
            a = s[:, None] * shapes.transmission(1, [h])
            x, *_ = np.linalg.lstsq(a, r, rcond=None)
            want.append(float((a @ x) @ (a @ x)))
        np.testing.assert_allclose(got, want, rtol=1e-7)



def test_the_search_keeps_what_does_not_depend_on_the_residual():
    """The cyclic search keeps each periodogram's exponentials per joint and orders, and
    each set of lines' residual: scanning another residual with what it kept gives the
    same bits as a fresh scan, and asking for a set of lines again (in any order) the
    same residual as a fresh search."""
    t, q, sens, time = _joint_circle()
    rng = np.random.default_rng(5)
    run = RunSignals(t, 1e-3 * rng.normal(size=t.size), R, time, q, sens,
                     shapes=FamilyShapes.of_run(q, time))
    built = CircleTerms([run], 4)
    search = _Search([run], run.deviation_mm, lambda lines: built.terms(None, lines))
    orders = np.array([40.0, 41.0, 43.0, 47.0])          # not evenly spaced: exponentials
    for j, stride in ((0, 1), (1, 2), (0, 1)):
        for _ in range(2):
            r = rng.normal(size=t.size)[::stride]
            want = _scan_joint(q[::stride, j], sens[::stride, j], r, orders)
            np.testing.assert_array_equal(search.scan(j, stride, r, orders), want)
    assert len(search._blocks) == 2
    lines = {1: [40.0, 47.0], 2: [12.0]}
    first, p = search.residual(lines)
    again, p2 = search.residual({2: [12.0], 1: [47.0, 40.0]})
    assert again is first and p2 == p
    fresh = _Search([run], run.deviation_mm, lambda lines: built.terms(None, lines))
    np.testing.assert_array_equal(fresh.residual(lines)[0], first)
    assert not first.flags.writeable

def _joint_circle(n=720, reversal=(200, 530)):
    """A synthetic run: joint 1 turning at the given samples, joint 2 moving smoothly, a
    constant sensitivity per joint (mm/rad)."""
    t = np.linspace(-np.pi / 2, 1.5 * np.pi, n, endpoint=False)
    s_idx = np.arange(n, dtype=float)
    i1, i2 = reversal
    q1 = np.where(s_idx <= i1, s_idx, np.where(s_idx <= i2, 2 * i1 - s_idx,
                                               2 * i1 - 2 * i2 + s_idx)) * 2e-4
    q2 = 0.4 * np.sin(t)
    q = np.column_stack([q1, q2])
    sens = np.column_stack([600.0 * np.cos(t - 0.3), 300.0 * np.sin(t)])
    return t, q, sens, np.arange(n) * 0.01


def test_lost_motion_width_is_recovered_with_its_transition():
    """A play of 0.8 arcmin on joint 1 read through its sensitivity, with its transitions:
    the diagnosis finds it as the largest item with that width (the exact model, so to the
    iteration's tolerance), and nothing else above 0.01 um."""
    t, q, sens, time = _joint_circle()
    w = np.radians(0.8 / 60)
    dev = sens[:, 0] * _reference_play(q[:, 0], w, 1.0)[0]
    run = RunSignals(t, dev, R, time, q, sens, shapes=FamilyShapes.of_run(q, time))
    r = diagnose_effects([run])
    top = r.found[0]
    assert top.key == "lost_motion:1"
    assert top.values[0][1] == pytest.approx(0.8, rel=1e-3)
    assert all(it.rms_um < 0.01 for it in r.items[1:] if it.key != "centre")
