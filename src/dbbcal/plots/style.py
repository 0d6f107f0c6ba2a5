"""The report's figure style and output: colours, :data:`STYLE` (no text below
:data:`MIN_TEXT_PT`), the Agg figure factory, legends placed off the data
(:func:`legend_below`), and PNG/SVG encoding (palette PNGs)."""

from __future__ import annotations

import functools
import io
import math
import os
import textwrap
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from PIL import Image

from dbbcal.errors import InputError
from dbbcal.fileio import atomic_write_bytes, check_writable
from dbbcal.plots.canvas import new_canvas
from dbbcal.safe_names import literal_text

__all__ = [
    "AFTER_COLOUR",
    "BEFORE_COLOUR",
    "EMBED_DPI",
    "MIN_TEXT_PT",
    "PNG_COLOURS",
    "STYLE",
    "canvas_png_bytes",
    "figure_png_bytes",
    "legend_below",
    "save_figure",
    "styled",
    "wrap_text",
]

BEFORE_COLOUR = "#c0392b"
AFTER_COLOUR = "#1f77b4"
_ARCSEC_PER_RAD = 180.0 / math.pi * 3600.0


MIN_TEXT_PT = 9.0
"""The smallest text of any figure, pt: at :data:`EMBED_DPI` a point is 100/72 px, so 9 pt
is 12.5 px at 100 % zoom (11 px at the least, the report's rule), as long as the figure is
not shown narrower than its natural width (``report.html.CONTENT_WIDTH_PX``)."""
EMBED_DPI = 100
"""Resolution of the report's PNG figures: one figure pixel per CSS pixel."""
STYLE = {"font.size": 10.0, "axes.titlesize": 11.0, "axes.labelsize": 10.0,
         "xtick.labelsize": MIN_TEXT_PT, "ytick.labelsize": MIN_TEXT_PT,
         "legend.fontsize": MIN_TEXT_PT, "figure.titlesize": 12.0, "axes.grid": False,
         "lines.linewidth": 1.0, "axes.titley": 1.0}
"""The report's figure style: no text below :data:`MIN_TEXT_PT`. Figures are at most
9.5 in wide and embedded at 100 dpi, so at the report's page width (996 CSS px) they show
at their natural size. Axes titles sit at the top of their axes (``axes.titley`` 1.0):
matplotlib would otherwise lay out every tick label of the y axis once more per draw to
check that nothing sticks out above the axes, which in these figures (x ticks below)
never moves a title (the same pixels, one layout pass less)."""


def wrap_text(text: str, width_in: float, size_pt: float) -> str:
    """``text`` broken into lines that fit ``width_in`` inches at ``size_pt`` (an average
    character of DejaVu Sans is about 0.58 em wide: a title set wider than its figure is
    cut at both edges)."""
    chars = max(10, int(width_in * 72.0 / (0.58 * size_pt)))
    return "\n".join(textwrap.wrap(text, chars)) or text


def legend_below(fig, ax, *, ncol: int = 2, handles=None, labels=None, **kwargs):
    """A legend in the figure's bottom margin, centred under ``ax``: off every data
    artist (legends inside the axes cover bars and traces). The figure's bottom margin
    must leave room for it (about 0.22 in a row of entries, below the x labels)."""
    box = ax.get_position()
    if handles is None:  # this axes' entries only (a figure legend would take every axes')
        handles, labels = ax.get_legend_handles_labels()
    data_axes = [a for a in fig.axes if a.get_label() != "<colorbar>"]
    # one axes: centred on the figure (the margins are not symmetric, the legend may be
    # wider than the axes); several: under its own
    x = 0.5 if len(data_axes) == 1 else box.x0 + box.width / 2
    return fig.legend(handles, labels, loc="lower center", bbox_to_anchor=(x, 0.0),
                      bbox_transform=fig.transFigure, ncol=ncol, frameon=False,
                      borderaxespad=0.3, **kwargs)


def _new_figure(width_in: float, height_in: float, *, left: float = 0.8,
                right: float = 0.25, bottom: float = 0.6, top: float = 0.5,
                wspace: float = 0.25, hspace: float = 0.35):
    """A figure on its own Agg canvas with a fixed layout: margins in inches (``left``
    room for the y tick labels and label, ``bottom`` for the x ones, ``top`` for the
    title), ``wspace``/``hspace`` as fractions of the mean axes size. No layout engine:
    constrained layout measured every text twice and cost more than the drawing (0.3 s
    a figure); the report's figures have known content, so fixed margins fit them."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in))
    new_canvas(fig)
    fig.subplots_adjust(left=left / width_in, right=1.0 - right / width_in,
                        bottom=bottom / height_in, top=1.0 - top / height_in,
                        wspace=wspace, hspace=hspace)
    return fig


def styled(func):
    """Build the figure under :data:`STYLE` (rc parameters are read when artists are
    created, so the whole function runs inside the context)."""
    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        import matplotlib

        with matplotlib.rc_context(STYLE):
            return func(*args, **kwargs)

    return wrapper


def _vector(values, name: str, n: int | None = None) -> np.ndarray:
    arr = np.asarray(values, dtype=float).reshape(-1)
    if n is not None and arr.size != n:
        raise ValueError(f"{name}: expected {n} values, got {arr.size}")
    return arr


PNG_COLOURS = 64
"""Palette size of the report's PNGs: the figures are line art in a few colours, so a
64-colour palette (Pillow's fast octree) keeps them visually unchanged at about 1/4 of the
RGBA size."""


PNG_COMPRESS_LEVEL = 5
"""zlib level of the report's PNGs: on a set-up page's figure level 5 is 0.7 % larger than
6 and 30 % faster to write (level 9: 7 % smaller, 8x slower)."""


@functools.lru_cache(maxsize=8)
def _palette_image(colours: tuple[str, ...]):
    return _blend_palette(colours)


def _blend_palette(colours: Sequence[str]):
    """A palette image of every colour in ``colours`` (plus black and grey) blended with
    white in 12 steps: exactly the colours anti-aliased lines on white produce."""
    from matplotlib.colors import to_rgb

    bases = [to_rgb(c) for c in (*colours, "black", "0.5")]
    alphas = np.linspace(0.0, 1.0, 12)
    pal = [np.array(b) * a + (1 - a) for b in bases for a in alphas]
    flat = np.clip(np.round(255 * np.array(pal)), 0, 255).astype(np.uint8).ravel().tolist()
    img = Image.new("P", (1, 1))
    img.putpalette(flat + [255] * (768 - len(flat)))
    return img


def figure_png_bytes(fig, dpi: int = 100, palette: bool = True,
                     line_colours: Sequence[str] | None = None) -> bytes:
    """The figure as PNG bytes; with ``palette`` rendered once on its Agg canvas and
    quantised to :data:`PNG_COLOURS` colours (line art: 3-4x smaller, no visible change),
    or, given ``line_colours``, mapped onto those colours blended with white (exact for a
    line plot in those colours, and a lookup instead of a colour search)."""
    literal_text(fig)  # a '$' in a circle's name is text, not mathtext
    if not palette:
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=dpi)
        return buf.getvalue()
    fig.set_dpi(dpi)
    fig.canvas.draw()
    return canvas_png_bytes(fig, line_colours)


def canvas_png_bytes(fig, line_colours: Sequence[str] | None = None) -> bytes:
    """What the figure's Agg canvas holds now, as palette PNG bytes (no redraw: for a
    canvas updated by blitting); palette as in :func:`figure_png_bytes`."""
    w, h = fig.canvas.get_width_height(physical=True)
    # RGBA -> RGB in Pillow's C code (a numpy slice of the buffer would be copied twice)
    rgb = Image.frombuffer("RGBA", (w, h), fig.canvas.buffer_rgba(), "raw", "RGBA", 0,
                           1).convert("RGB")
    if line_colours is not None:
        img = rgb.quantize(palette=_palette_image(tuple(line_colours)),
                           dither=Image.Dither.NONE)
    else:
        # fast octree rather than median cut: the same file size on line art, a cheaper search
        img = rgb.quantize(colors=PNG_COLOURS, method=Image.Quantize.FASTOCTREE)
    out = io.BytesIO()
    img.save(out, format="png", compress_level=PNG_COMPRESS_LEVEL)
    return out.getvalue()


def save_figure(fig, path: str | os.PathLike, force: bool = False, dpi: int = 100) -> Path:
    """Write ``fig`` atomically as PNG (palette-compressed, :func:`figure_png_bytes`) or
    SVG (text kept as text), by suffix; refuses an existing file unless ``force``."""
    p = Path(path)
    fmt = {".png": "png", ".svg": "svg"}.get(p.suffix.lower())
    if fmt is None:
        raise InputError(f"{p}: a figure is written as .png or .svg; change the suffix")
    check_writable(p, force)
    if fmt == "png":
        return atomic_write_bytes(p, figure_png_bytes(fig, dpi), force=force)
    import matplotlib

    literal_text(fig)
    buf = io.BytesIO()
    with matplotlib.rc_context({"svg.fonttype": "none", "svg.hashsalt": "dbbcal"}):
        fig.savefig(buf, format=fmt, metadata={"Date": None})
    return atomic_write_bytes(p, buf.getvalue(), force=force)
