"""The Agg canvas of every dbbcal figure: :func:`new_canvas` attaches it to a Figure.

It is matplotlib's Agg canvas with one change: a plain text (no mathtext, no OpenType
features or language set) is rasterised as one bitmap per string (FreeType lays the string
out and draws it in C, ``FT2Font.set_text`` / ``draw_glyphs_to_bitmap``), the way
matplotlib's Agg renderer drew text up to 3.10, and that bitmap is kept (at most 2048
strings, least recently used dropped): matplotlib measures a string before drawing it,
and axes repeat their labels from figure to figure, so most strings are laid out once.
matplotlib 3.11 lays each string out twice and draws it glyph by glyph from Python, a
cost that grows with every glyph of a report. Glyph shapes, hinting, kerning and
anchoring are FreeType's and matplotlib's as before; a text may sit up to about one
pixel away from 3.11's subpixel placement (``tests/plots/test_canvas.py`` compares
both). Anything else (mathtext, features, a matplotlib without these calls) goes to the
stock renderer.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict

import numpy as np

__all__ = ["canvas_class", "new_canvas"]


_STRINGS: OrderedDict = OrderedDict()
"""Rasterised strings, most recently used last: key -> (bitmap, x offset, y offset,
descent, width, height) in pixels (see :func:`_classes`)."""
_MAX_STRINGS = 2048
_LOCK = threading.Lock()
_HEIGHTS: dict = {}
"""Ascent, descent and line gap (pixels) per font properties and dpi."""


def _classes():
    """The string-caching canvas class, or stock ``FigureCanvasAgg`` where matplotlib lacks
    the FreeType calls it needs (imports matplotlib: deliberately lazy)."""
    import matplotlib as mpl
    from matplotlib.backends.backend_agg import FigureCanvasAgg, RendererAgg, get_hinting_flag
    from matplotlib.ft2font import FT2Font

    usable = (all(hasattr(FT2Font, m) for m in ("set_text", "draw_glyphs_to_bitmap",
                                                 "get_image", "get_bitmap_offset",
                                                 "get_descent", "get_width_height"))
              and hasattr(RendererAgg, "_prepare_font"))
    if not usable:
        return FigureCanvasAgg
    renderer_cls = _string_renderer_class(mpl, RendererAgg, get_hinting_flag)

    class _StringCanvas(FigureCanvasAgg):
        """Agg canvas whose renderer is :class:`_StringRenderer`."""

        def get_renderer(self):
            w, h = self.get_width_height(physical=True)
            key = w, h, self.figure.dpi
            if self._lastKey != key:
                self.renderer = renderer_cls(w, h, self.figure.dpi)
                self._lastKey = key
            return self.renderer

    return _StringCanvas


def _rasterise(font, s: str, flags, antialiased: bool) -> tuple:
    """FreeType lays out and draws ``s`` with ``font`` (at its size and dpi) at angle 0
    (draw_text_image rotates the bitmap in raster space). Returns (bitmap, x offset,
    y offset, descent, width, height), pixels."""
    font.set_text(s, 0, flags=flags)
    font.draw_glyphs_to_bitmap(antialiased=antialiased)
    w, h = font.get_width_height()
    xo, yo = font.get_bitmap_offset()
    return (np.array(font.get_image()), xo / 64.0, yo / 64.0,
            font.get_descent() / 64.0, w / 64.0, h / 64.0)


def _font_height_metrics(font, prop, dpi: float) -> tuple:
    """(ascent, descent, line gap) in pixels from the font's OS/2 table, else its hhea
    table, at ``prop``'s size and ``dpi``; ``(None, None, None)`` if it has neither."""
    for table_name, gap, ascent, descent in (
            ("OS/2", "sTypoLineGap", "sTypoAscender", "sTypoDescender"),
            ("hhea", "lineGap", "ascent", "descent")):
        table = font.get_sfnt_table(table_name)
        if table is None:
            continue
        scale = (prop.get_size_in_points() * dpi / 72
                 / font.get_sfnt_table("head")["unitsPerEm"])
        return (table[ascent] * scale, -table[descent] * scale, table[gap] * scale)
    return (None, None, None)


def _string_renderer_class(mpl, RendererAgg, get_hinting_flag):
    """The Agg renderer subclass drawing each plain text as one cached FreeType bitmap
    (``mpl``, ``RendererAgg``, ``get_hinting_flag``: matplotlib's, imported lazily)."""

    class _StringRenderer(RendererAgg):
        """Agg renderer drawing each plain text as one FreeType bitmap, laid out once:
        measuring a string (which matplotlib does before drawing it) rasterises it, and
        drawing it, or the same string again in any figure, reuses that bitmap."""

        def _string(self, s, prop, antialiased):
            # keyed by the font properties, as matplotlib keys its text metrics
            flags = get_hinting_flag()
            key = (s, hash(prop), self.dpi, flags, bool(antialiased),
                   mpl.rcParams["text.hinting_factor"], mpl.rcParams["text.kerning_factor"])
            with _LOCK:
                hit = _STRINGS.get(key)
                if hit is not None:
                    _STRINGS.move_to_end(key)
                    return hit
            font = self._prepare_font(prop)  # the font of this text at its size and dpi
            hit = _rasterise(font, s, flags, bool(antialiased))
            with _LOCK:
                _STRINGS[key] = hit
                if len(_STRINGS) > _MAX_STRINGS:
                    _STRINGS.popitem(last=False)
            return hit

        def _get_font_height_metrics(self, prop):
            # matplotlib >= 3.11 asks the renderer for a font's ascent, descent and line
            # gap before laying out any text (else it reads them from the font's tables,
            # as below, for every text); kept per font properties and dpi
            key = (hash(prop), self.dpi)
            hit = _HEIGHTS.get(key)
            if hit is None:
                hit = _font_height_metrics(self._prepare_font(prop), prop, self.dpi)
                _HEIGHTS[key] = hit
            return hit

        def get_text_width_height_descent(self, s, prop, ismath):
            if ismath:
                return super().get_text_width_height_descent(s, prop, ismath)
            _, _, _, d, w, h = self._string(s, prop, mpl.rcParams["text.antialiased"])
            return w, h, d

        def draw_text(self, gc, x, y, s, prop, angle, ismath=False, mtext=None):
            special = mtext is not None and any(
                getattr(mtext, g, lambda: None)() for g in ("get_fontfeatures",
                                                            "get_language"))
            if ismath or special:
                return super().draw_text(gc, x, y, s, prop, angle, ismath, mtext)
            image, xo, yo, d, _, _ = self._string(s, prop, gc.get_antialiased())
            xd = d * math.sin(math.radians(angle))
            yd = d * math.cos(math.radians(angle))
            self._renderer.draw_text_image(image, round(x + xo + xd), round(y + yo + yd) + 1,
                                           angle, gc)

    return _StringRenderer


_CANVAS = None


def canvas_class():
    """The canvas class of dbbcal's figures (built once; stock Agg where matplotlib lacks
    the calls the string renderer needs)."""
    global _CANVAS
    if _CANVAS is None:
        _CANVAS = _classes()
    return _CANVAS


def new_canvas(fig):
    """Attach dbbcal's Agg canvas to ``fig`` (a :class:`matplotlib.figure.Figure`) and
    return it; pyplot's global state is not touched."""
    return canvas_class()(fig)
