"""The string canvas of dbbcal's figures draws what matplotlib's Agg canvas draws: the same
pixels for everything but text, and each text at the same place (within a pixel) with the
same ink; mathtext is the stock renderer's."""

from __future__ import annotations

import numpy as np
import pytest


def _figure(texts: bool = True, math: bool = False):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4.0, 3.0), dpi=100)
    ax = fig.add_axes((0.2, 0.2, 0.7, 0.7))
    ax.plot([0, 1, 2], [0, 1, 0.5], lw=1.5)
    if texts:
        ax.set_title("Title: RE 378.7 µm, G 307.7 µm")
        ax.set_ylabel("deviation (µm)")           # rotated 90 degrees
        ax.text(0.5, 0.3, "P01 $10 a", parse_math=False, fontsize=8)
        ax.text(0.5, 0.1, "P01 $10 a", parse_math=False, fontsize=13)  # same string, larger
        ax.text(1.2, 0.8, "tilted 30°", rotation=30, fontsize=9, color="#d0641c")
        ax.text(0.2, 0.8, "Wq\nsecond line", fontsize=8, ha="center", va="top")
    else:
        ax.set_xticks([])
        ax.set_yticks([])
    if math:
        ax.text(0.5, 0.6, r"$\alpha_2 = 10^{-3}$")
    return fig


def _pixels(fig, canvas_cls) -> np.ndarray:
    canvas_cls(fig)
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(float)


def _both(**kw):
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from dbbcal.plots.canvas import canvas_class

    return _pixels(_figure(**kw), FigureCanvasAgg), _pixels(_figure(**kw), canvas_class())


def test_string_canvas_is_in_use_on_this_matplotlib():
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from dbbcal.plots.canvas import canvas_class

    # a matplotlib without the calls would fall back silently: say so here instead
    assert canvas_class() is not FigureCanvasAgg


def test_no_text_same_pixels():
    stock, ours = _both(texts=False)
    assert np.array_equal(stock, ours)


def test_mathtext_is_the_stock_renderers():
    stock_t, ours_t = _both(texts=False, math=True)
    assert np.array_equal(stock_t, ours_t)


def test_text_same_place_and_ink():
    stock, ours = _both()
    ink_s = 255.0 - stock.mean(axis=2)
    ink_o = 255.0 - ours.mean(axis=2)
    if np.array_equal(stock, ours):
        pytest.skip("this matplotlib's Agg draws whole strings itself (<= 3.10)")
    # the same amount of ink (text drawn, nothing doubled or lost), within 3 %
    assert ink_o.sum() == pytest.approx(ink_s.sum(), rel=0.03)
    # each text where the stock renderer puts it: in every 20 x 20 pixel tile the ink and
    # its centroid agree to 2 px (measured: 0.7 px for level text, 1.5 px across the
    # rotated label, which 3.11 places by glyph; a character is 5-7 px wide)
    h, w = ink_s.shape
    yy, xx = np.mgrid[0:h, 0:w]
    for y0 in range(0, h, 20):
        for x0 in range(0, w, 20):
            sl = np.s_[y0:y0 + 20, x0:x0 + 20]
            a, b = ink_s[sl].sum(), ink_o[sl].sum()
            assert abs(a - b) <= 0.25 * max(a, b) + 2000.0, (y0, x0, a, b)
            if min(a, b) > 5000.0:
                for grid in (yy, xx):
                    ca = (grid[sl] * ink_s[sl]).sum() / a
                    cb = (grid[sl] * ink_o[sl]).sum() / b
                    assert abs(ca - cb) < 2.0, (y0, x0, ca, cb)


def test_a_string_drawn_again_is_the_same():
    from dbbcal.plots import canvas

    first = _pixels(_figure(), canvas.canvas_class())
    canvas._STRINGS.clear()  # every string laid out afresh
    fresh = _pixels(_figure(), canvas.canvas_class())
    again = _pixels(_figure(), canvas.canvas_class())  # every string from the cache
    assert np.array_equal(first, fresh) and np.array_equal(fresh, again)
