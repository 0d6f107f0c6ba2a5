"""The report's figures as a person reads them, asserted on the matplotlib objects: a
polar plot's axis limits are its stated scale and its ring labels are off the traces, every
page's polar plots share one scale, no text is smaller than 11 px at 100 % zoom or cut by
the figure's edge, no legend covers a data artist, maps are drawn only where the data
cover the area and on one colour scale, the convergence plot has one line per solver run
and labelled ticks, and the interferometer legend states the range of the table."""

from __future__ import annotations

import itertools
import re

import numpy as np
import pytest
from matplotlib.collections import Collection
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.text import Text

from dbbcal.metrology.polar_plot import PolarTrace, polar_deviation_figure
from dbbcal.plots import figures as F
from dbbcal.plots.style import EMBED_DPI
from dbbcal.report.html import CONTENT_WIDTH_PX
from dbbcal.report.setup_figures import outcome_bars, workspace_figure

MIN_PX = 11.0
"""The issue's rule: no text below 11 px at 100 % zoom (the em size in CSS px)."""


def _draw(fig, dpi=EMBED_DPI):
    fig.set_dpi(dpi)
    fig.canvas.draw()
    return fig.canvas.get_renderer()


def _unshown_tick_labels(fig) -> set:
    """Tick labels matplotlib does not draw: their tick lies outside the view."""
    out = set()
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            lo, hi = sorted(axis.get_view_interval())
            tol = 1e-9 * max(1.0, abs(hi - lo))
            for tick in axis.get_major_ticks() + axis.get_minor_ticks():
                if not lo - tol <= tick.get_loc() <= hi + tol:
                    out.update({id(tick.label1), id(tick.label2)})
    return out


def _texts(fig):
    hidden = _unshown_tick_labels(fig)
    return [t for t in fig.findobj(Text) if t.get_visible() and t.get_text().strip()
            and t.get_figure() is not None and id(t) not in hidden]


def _min_text_px(fig, dpi=EMBED_DPI) -> float:
    """The smallest text as shown: its em size in figure pixels, times the page's scale
    (a figure wider than the page's content is shown narrower)."""
    _draw(fig, dpi)
    scale = min(1.0, CONTENT_WIDTH_PX / (fig.get_figwidth() * dpi))
    return min(t.get_fontsize() for t in _texts(fig)) * dpi / 72.0 * scale


def _data_extents(fig, renderer):
    """Window extents of the data artists: lines with points, patches of bars and
    histograms, collections (scatter, contours, bands); not the colour bars', not the
    axes' own background."""
    out = []
    for ax in fig.axes:
        if ax.get_label() == "<colorbar>":
            continue
        for art in ax.get_children():
            if isinstance(art, Line2D) and len(art.get_xdata()) and art.get_visible():
                out.append(art.get_window_extent(renderer))
            elif isinstance(art, Patch) and art is not ax.patch and art.get_visible() \
                    and art in ax.patches:
                out.append(art.get_window_extent(renderer))
            elif isinstance(art, Collection) and art.get_visible() and len(art.get_paths()):
                out.append(art.get_window_extent(renderer))
    return [e for e in out if e.width > 0 or e.height > 0]


def _legends(fig):
    return list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend()]


def assert_readable(fig, dpi=EMBED_DPI):
    """No text below 11 px, no text past the figure's edge, no legend over data."""
    assert _min_text_px(fig, dpi) >= MIN_PX
    renderer = _draw(fig, dpi)
    box = fig.bbox
    for t in _texts(fig):
        e = t.get_window_extent(renderer)
        assert e.x0 >= box.x0 - 1 and e.x1 <= box.x1 + 1 and e.y0 >= box.y0 - 1 \
            and e.y1 <= box.y1 + 1, f"text {t.get_text()!r} is cut by the figure's edge"
    data = _data_extents(fig, renderer)
    for leg in _legends(fig):
        le = leg.get_window_extent(renderer)
        hit = [d for d in data if le.overlaps(d)]
        assert not hit, f"legend {[x.get_text() for x in leg.get_texts()]} covers data"


def _traces(seed=0, amp=0.1):
    t = np.linspace(0, 2 * np.pi, 360, endpoint=False)
    rng = np.random.default_rng(seed)
    r1 = 150 + amp * np.cos(2 * t) + 0.03 * np.sin(3 * t) + rng.normal(0, 2e-3, t.size)
    return [PolarTrace(t, r1, "CCW: RE 250.0 µm, G 231.0 µm"),
            PolarTrace(t, 150 - 0.8 * amp * np.cos(2 * t + 1), "CW: RE 160.0 µm, G 160.0 µm")]


def _caption_scale(fig) -> tuple[float, float, float]:
    text = " ".join(t.get_text() for t in fig.texts)
    m = re.search(r"scale ([+-]?[\d.]+) to ([+-]?[\d.]+) µm, ([\d.]+) µm per ring", text)
    assert m, text
    return tuple(float(v) for v in m.groups())


@pytest.mark.parametrize("limits", [None, (-365.0, 173.0)])
def test_polar_axis_limits_are_the_stated_scale_and_ring_labels_are_off_the_traces(limits):
    fig = polar_deviation_figure([("before", _traces()), ("after", _traces(1, 0.05))], 150.0,
                                 limits_um=limits, label_figures=False, width_in=9.0)
    lo, hi, step = _caption_scale(fig)
    assert (lo, hi, step) == fig.dbbcal_scale_um
    if limits is not None:  # the issue's -365..+173: drawn and stated -400..+200
        assert (lo, hi) == (-400.0, 200.0)
    renderer = _draw(fig)
    polar = [ax for ax in fig.axes if ax.name == "polar"]
    rulers = [ax for ax in fig.axes if ax.get_label() == "ring labels"]
    assert len(polar) == len(rulers) == 2
    for ax, rx in zip(polar, rulers, strict=True):
        assert ax.get_ylim() == pytest.approx((lo, hi))
        rings = ax.get_yticks()
        assert rings[0] == pytest.approx(lo) and rings[-1] == pytest.approx(hi)
        assert np.diff(rings) == pytest.approx(step)
        # no ring label on the plot; the ruler carries them, beside the plot
        assert all(not t.get_text() for t in ax.get_yticklabels())
        labels = rx.get_yticklabels()
        assert [float(t.get_text().replace("+", "")) for t in labels if t.get_text()] == \
            pytest.approx([v for v, t in zip(rings, labels, strict=True) if t.get_text()])
        assert "0" in [t.get_text() for t in labels] and len([t for t in labels
                                                               if t.get_text()]) >= 3
        assert rx.get_ylim()[1] == pytest.approx(hi)
        shown = [t.get_window_extent(renderer) for t in labels if t.get_text()]
        assert not any(a.overlaps(b) for i, a in enumerate(shown) for b in shown[i + 1:])
        traces = [ln.get_window_extent(renderer) for ln in ax.lines]
        for e in shown:
            assert not any(e.overlaps(tr) for tr in traces)
    assert_readable(fig)


def test_single_polar_plot_is_readable():
    fig = polar_deviation_figure([("P01 (CCW): before and after", _traces())], 150.0)
    assert_readable(fig, dpi=120)


@pytest.mark.parametrize("n", [8, 30])
def test_bars_fonts_and_legends(n):
    names = [f"P{k:02d}" for k in range(1, n + 1)]
    b = np.linspace(0.6, 0.7, n)
    fig = F.plane_bars(names, b, b * 0.5)
    assert_readable(fig)
    # the bars P25-P30 (the right end) are under no legend: the legend is below the axes
    ax = fig.axes[0]
    renderer = _draw(fig)
    assert fig.legends[0].get_window_extent(renderer).y1 < ax.get_window_extent(renderer).y0
    assert_readable(outcome_bars(names, b, b * 0.5, "G", "G per set-up"))


@pytest.mark.parametrize("names", [[f"P{k:02d}" for k in range(1, 31)],
                                   [f"P{k:02d}-{d}" for k in range(1, 31)
                                    for d in ("ccw", "cw")]])
def test_bar_labels_do_not_overlap(names):
    """Every bar keeps its label readable: the verify report's 60 circles ("P01-ccw",
    ...) were labelled at 60 deg, each label over its neighbours."""
    b = np.linspace(0.3, 0.6, len(names))
    for fig in (F.plane_bars(names, b, b * 0.9), outcome_bars(names, b, b * 0.5, "RE", "RE")):
        assert_readable(fig)
        renderer = _draw(fig)
        ax = fig.axes[0]
        rows = len(names) > 30              # many items: one row each, names down the left
        labels = ax.get_yticklabels() if rows else ax.get_xticklabels()
        boxes = [t.get_window_extent(renderer) for t in labels if t.get_text()]
        assert [t.get_text() for t in labels] == names
        spans = sorted((e.y0, e.y1) if rows else (e.x0, e.x1) for e in boxes)
        for (_, end), (start, _) in itertools.pairwise(spans):
            assert end <= start + 0.5, "tick labels overlap"
        # every item's two bars sit at its own name's tick
        ticks = ax.get_yticks() if rows else ax.get_xticks()
        centres = sorted((p.get_y() + p.get_height() / 2) if rows else
                         (p.get_x() + p.get_width() / 2) for p in ax.patches)
        assert len(centres) == 2 * len(names)
        np.testing.assert_allclose(np.reshape(centres, (-1, 2)).mean(axis=1), ticks)
        # the legend stays below the axes, off every bar
        assert fig.legends[0].get_window_extent(renderer).y1 < ax.get_window_extent(renderer).y0


def test_standard_figures_are_readable():
    rng = np.random.default_rng(2)
    names = [f"p{k}" for k in range(24)]
    ok = rng.random(24) > 0.3
    ident = F.identifiability_figure(names, ok, np.geomspace(1, 1e-12, 18), 1e-9)
    assert_readable(ident)
    # the singular values' index axis has whole-number ticks only (was 2.5, 7.5, ...)
    ticks = [t for t in ident.axes[0].get_xticks()
             if ident.axes[0].get_xlim()[0] <= t <= ident.axes[0].get_xlim()[1]]
    assert ticks and all(float(t).is_integer() for t in ticks)
    is_len = np.arange(24) % 2 == 0
    nom = rng.normal(size=24)
    assert_readable(F.parameter_figure(names, nom, nom + 1e-4, [1e-5] * 24, ok, is_len))
    assert_readable(F.residual_histogram(rng.normal(0, 0.1, 500), rng.normal(0, 0.01, 500)))
    t = np.repeat(np.linspace(-150, 150, 12), 10)
    d = np.tile(np.repeat([1, -1], 5), 12)
    assert_readable(F.interferometer_figure(t, 1e-3 * t + 0.01 * d, d, 1e-4 * t, "X"))
    # the demo's figures: three-digit ranges and stds in both sets
    assert_readable(F.interferometer_figure(t, 1.8e-3 * t + 0.06 * d, d,
                                            4e-4 * t + 0.05 * d, "X"))
    assert_readable(F.convergence_figure({"run 1": [21.7, 10.05, 10.05],
                                          "run 2": [21.7, 10.27, 10.27]}))


def _grid(nx, ny):
    x, y = np.meshgrid(np.linspace(-250, 250, nx), np.linspace(510, 690, ny))
    return np.column_stack([x.ravel(), y.ravel()])


def _has_contour(fig) -> bool:
    from matplotlib.contour import ContourSet

    return any(isinstance(c, ContourSet) for ax in fig.axes for c in ax.get_children())


def test_maps_only_where_the_data_cover_the_area_on_one_colour_scale():
    four = np.array([[35.0, 571.0], [35.0, 631.0], [35.0, 691.0], [-35.0, 571.0]])
    fig = F.roundness_map(four, [0.34, 0.38, 0.40, 0.32], [0.33, 0.39, 0.41, 0.32],
                          ["P01", "P02", "P03", "P04"])
    assert not _has_contour(fig)           # 4 centres: the values, no interpolation
    assert_readable(fig)
    c = _grid(8, 4)
    before = 0.6 + 0.1 * np.sin(c[:, 0] / 100)
    fig = F.roundness_map(c, before, before / 2, quantity="roundness error RE (paper)",
                          title="roundness error RE (paper) per set-up (mean of its runs), "
                          "µm: measured before, predicted after, one colour scale")
    assert _has_contour(fig)
    # before and after on one colour scale: every mappable of the figure shares one norm
    assert len({(m.norm.vmin, m.norm.vmax) for m in _mappables(fig)}) == 1
    assert_readable(fig)


def _mappables(fig):
    """The colour-mapped artists of the data axes (contours, scatters)."""
    return [m for ax in fig.axes if ax.get_label() != "<colorbar>" for m in ax.collections
            if getattr(m, "get_array", lambda: None)() is not None]


def test_workspace_figure_has_one_colour_scale():
    from types import SimpleNamespace

    u, v = np.meshgrid(np.linspace(-300, 300, 15), np.linspace(400, 800, 15))
    change = np.stack([1e-3 * u / 3, 1e-3 * (v - 600) / 4, np.full_like(u, 0.02)], axis=-1)
    ws = SimpleNamespace(magnitude_mm=np.linalg.norm(change, axis=-1), change_mm=change,
                         u_mm=u, v_mm=v, centres_mm=_grid(4, 3), axes=("x", "y"),
                         height_mm=120.0)
    fig = workspace_figure(ws)
    maps = _mappables(fig)
    assert maps and len({(m.norm.vmin, m.norm.vmax) for m in maps}) == 1
    assert sum(ax.get_label() == "<colorbar>" for ax in fig.axes) == 1
    assert_readable(fig)


def test_convergence_one_line_per_run_with_real_ticks():
    fig = F.convergence_figure({"solver run 1": [21.7, 10.05, 10.05, 10.05],
                                "solver run 2": [21.7, 10.27, 10.27, 10.27]})
    ax = fig.axes[0]
    runs = [ln for ln in ax.lines if ln.get_label().startswith("solver run")]
    assert [len(ln.get_xdata()) for ln in runs] == [4, 4]
    assert [list(ln.get_xdata()) for ln in runs] == [[0, 1, 2, 3]] * 2  # each from its start
    _draw(fig)
    lo, hi = ax.get_ylim()
    labelled = [t for t in ax.get_yticklabels() if t.get_text()
                and lo <= t.get_position()[1] <= hi]
    assert len(labelled) >= 3
    # plain numbers, no lone decade ("1e1")
    assert all(re.fullmatch(r"[\d.]+", t.get_text()) for t in labelled)
    # no rejected step: nothing in the legend names one
    assert not any("rejected" in t.get_text() for t in fig.legends[0].get_texts())


def test_interferometer_legend_states_the_range_of_every_reading():
    t = np.repeat(np.linspace(-150, 150, 12), 10)
    d = np.tile(np.repeat([1, -1], 5), 12)
    dev = 1e-3 * t + 0.02 * d
    fig = F.interferometer_figure(t, dev, d, 0.1 * dev, "X")
    texts = [x.get_text() for x in fig.legends[0].get_texts()]
    assert f"before: range {1e3 * np.ptp(dev):.1f} µm" in texts[0]
    assert f"std {1e3 * np.std(dev, ddof=1):.1f} µm" in texts[0]
    assert any(f"range {1e3 * np.ptp(0.1 * dev):.1f} µm" in x for x in texts)
