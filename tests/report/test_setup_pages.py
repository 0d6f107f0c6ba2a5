"""The set-up pages' polar pair: one fixed scale on every page, blitting gives the pixels
of a full redraw, and the scale is the worst circle's unless the user gives one."""

from __future__ import annotations

import numpy as np
import pytest

from dbbcal.report.figures import figure_png_bytes
from dbbcal.report.setup_figures import SetupPolarRenderer, setup_polar_figure
from dbbcal.report.setup_pages import polar_limits_um
from dbbcal.workflow.outcomes import CircleOutcome, SetupOutcome, run_figures

L = 150.0


def _setup(name, amp_mm, phase):
    t = np.linspace(0, 2 * np.pi, 180, endpoint=False)
    runs = []
    for d, lag in (("ccw", 0.0), ("cw", 0.004)):
        rb = L + amp_mm * np.cos(2 * t - phase) + lag
        ra = L + 0.3 * amp_mm * np.cos(3 * t) + lag
        runs.append(CircleOutcome(f"{name}-{d}", "dbb", np.zeros(3), t, rb, ra, rb - L, ra - L,
                                  np.zeros(3), run_figures(t, rb, L), run_figures(t, ra, L),
                                  direction=d))
    return SetupOutcome(name, runs, L, 0.004, 0.004, {})


def _rgb(png: bytes) -> np.ndarray:
    import io

    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def test_blitted_pages_equal_full_redraws_on_one_scale():
    setups = [_setup("A", 0.05, 0.3), _setup("B", 0.02, 1.2), _setup("C", 0.08, 2.0)]
    limits, text = polar_limits_um(setups)
    # the worst circle: F extremes over all runs, before and after, in whole ring steps
    f = [v for s in setups for o in s.runs for v in (o.before.F_min_mm, o.before.F_max_mm,
                                                      o.after.F_min_mm, o.after.F_max_mm)]
    assert limits[0] <= 1e3 * min(min(f), 0) and limits[1] >= 1e3 * max(max(f), 0)
    assert "worst" in text and text.startswith(f"{limits[0]:+g} to {limits[1]:+g} µm")
    r = SetupPolarRenderer(limits)
    for s in setups:
        fast = _rgb(r.png(s, "after (predicted, in-sample)"))
        full = setup_polar_figure(s, L, limits, "after (predicted, in-sample)")
        slow = _rgb(figure_png_bytes(full, line_colours=["#1f5fa8", "#d0641c"]))
        assert fast.shape == slow.shape and np.array_equal(fast, slow), s.name
    (lo, hi), text = polar_limits_um(setups, (-100.0, 120.0))
    assert (lo, hi) == (-100.0, 150.0) and "user" in text  # 50 µm rings around it


def test_the_scale_is_the_same_on_every_page():
    setups = [_setup("A", 0.05, 0.3), _setup("B", 0.01, 1.2)]
    limits, _ = polar_limits_um(setups)
    ylims = set()
    for s in setups:
        fig = setup_polar_figure(s, L, limits)
        for ax in fig.axes:
            if ax.name == "polar":
                ylims.add(tuple(np.round(ax.get_ylim(), 9)))
                ylims.add(tuple(np.round(ax.get_yticks(), 9)))
    assert len(ylims) == 2  # one radial range and one set of rings on every panel


def test_a_short_arc_page_says_which_harmonics_it_does_not_determine():
    """A 150 deg arc determines harmonic 1 only (order 2's condition number is 46): the
    page's rows for orders 2-4 say so instead of failing (the table used to index orders
    1..10 always)."""
    from dbbcal.report.setup_pages import _figure_rows

    t = np.linspace(0, np.radians(150.0), 60)
    rb = L + 0.01 * np.cos(2 * t)
    o = CircleOutcome("S-ccw", "dbb", np.zeros(3), t, rb, rb, rb - L, rb - L, np.zeros(3),
                      run_figures(t, rb, L), run_figures(t, rb, L))
    assert len(o.before.diagnostics.harmonics) == 1
    _, rows = _figure_rows(SetupOutcome("S", [o], L))
    by = {r[0].split(":")[0]: r[1:] for r in rows}
    assert by["harmonic 2"] == by["harmonic 4"] == ["not determined"] * 2
    assert by["harmonic 1"][0].endswith("°")


def test_the_page_states_the_rings_its_plots_draw():
    """The page's caption and every plot on it give one ring step: the extremes of the
    calibration report's example (-365 to +105 µm) used to be stated as 100 µm rings while
    the plots, re-rounding the page's -400..+200 limits, drew 200 µm ones."""
    import re

    t = np.linspace(0, 2 * np.pi, 360, endpoint=False)
    rb = L - 0.130 + 0.235 * np.cos(2 * t)                  # F from -365 to +105 µm
    o = CircleOutcome("W-ccw", "dbb", np.zeros(3), t, rb, rb, rb - L, rb - L, np.zeros(3),
                      run_figures(t, rb, L), run_figures(t, rb, L), direction="ccw")
    setup = SetupOutcome("W", [o], L)
    limits, text = polar_limits_um([setup])
    stated = tuple(float(v) for v in re.match(
        r"([+-][\d.]+) to ([+-][\d.]+) µm, ([\d.]+) µm per ring", text).groups())
    fig = setup_polar_figure(setup, L, limits)
    assert stated == fig.dbbcal_scale_um == (-400.0, 200.0, 100.0)
    for ax in fig.axes:
        if ax.name == "polar":
            assert np.diff(ax.get_yticks()) == pytest.approx(stated[2])


def test_a_ring_scale_is_its_own_scale():
    from dbbcal.metrology.polar_plot import ring_scale_um

    rng = np.random.default_rng(4)
    for _ in range(2000):
        lo, hi = -rng.uniform(0, 10) ** rng.uniform(-1, 4), rng.uniform(0, 10) ** rng.uniform(-1, 4)
        inner, outer, step = ring_scale_um(lo, hi)
        assert inner <= min(lo, 0) + 1e-9 * step and outer >= max(hi, 0) - 1e-9 * step
        assert round((outer - inner) / step) <= 6
        assert ring_scale_um(inner, outer) == pytest.approx((inner, outer, step))
