"""The Agg canvas of every dbbcal figure: :func:`new_canvas` attaches it to a Figure.

It is matplotlib's Agg canvas with one change: a plain text (no mathtext, no OpenType
features or language set) is rasterised as one bitmap per string (FreeType lays the string
out and draws it in C, ``FT2Font.set_text`` / ``draw_glyphs_to_bitmap``), the way
matplotlib's Agg renderer drew text up to 3.10. matplotlib 3.11 lays each string out
again and draws it glyph by glyph from Python (about 0.25 ms a string plus 0.1 ms a glyph,
measured here), which on the calibration report of examples/epson-30-planes (850 texts,
5,900 glyphs) cost 0.8 s of its 3.9 s CPU. Glyph shapes, hinting, kerning and
anchoring are FreeType's and matplotlib's as before; a text may sit up to about one pixel
away from 3.11's subpixel placement (``tests/plots/test_canvas.py`` compares both). Anything
else (mathtext, features, a matplotlib without these calls) goes to the stock renderer.
"""

from __future__ import annotations

import math

__all__ = ["canvas_class", "new_canvas"]


def _classes():
    from matplotlib.backends.backend_agg import FigureCanvasAgg, RendererAgg, get_hinting_flag
    from matplotlib.ft2font import FT2Font

    usable = (all(hasattr(FT2Font, m) for m in ("set_text", "draw_glyphs_to_bitmap",
                                                 "get_image", "get_bitmap_offset",
                                                 "get_descent"))
              and hasattr(RendererAgg, "_prepare_font"))
    if not usable:
        return FigureCanvasAgg

    class _StringRenderer(RendererAgg):
        """Agg renderer drawing each plain text as one FreeType bitmap."""

        def draw_text(self, gc, x, y, s, prop, angle, ismath=False, mtext=None):
            special = mtext is not None and any(
                getattr(mtext, g, lambda: None)() for g in ("get_fontfeatures",
                                                            "get_language"))
            if ismath or special:
                return super().draw_text(gc, x, y, s, prop, angle, ismath, mtext)
            font = self._prepare_font(prop)
            # angle 0 here: draw_text_image rotates the bitmap in raster space
            font.set_text(s, 0, flags=get_hinting_flag())
            font.draw_glyphs_to_bitmap(antialiased=gc.get_antialiased())
            d = font.get_descent() / 64.0
            xo, yo = font.get_bitmap_offset()
            xo, yo = xo / 64.0, yo / 64.0
            xd = d * math.sin(math.radians(angle))
            yd = d * math.cos(math.radians(angle))
            self._renderer.draw_text_image(font.get_image(), round(x + xo + xd),
                                           round(y + yo + yd) + 1, angle, gc)

    class _StringCanvas(FigureCanvasAgg):
        """Agg canvas whose renderer is :class:`_StringRenderer`."""

        def get_renderer(self):
            w, h = self.get_width_height(physical=True)
            key = w, h, self.figure.dpi
            if self._lastKey != key:
                self.renderer = _StringRenderer(w, h, self.figure.dpi)
                self._lastKey = key
            return self.renderer

    return _StringCanvas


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
