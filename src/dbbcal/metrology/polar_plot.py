"""Polar deviation plot of circular tests (matplotlib, Agg backend): PNG or SVG.

The plot shows each trace's radial deviation ``radius - nominal`` magnified about the
nominal circle, as every ballbar package draws it: the polar axes' radial coordinate
is the deviation in micrometres with its origin moved inwards (``set_rorigin``), so the
nominal circle is the bold ring at 0 um and the rings are the deviation scale.

The scale is stated once and is exactly what is drawn: the rings are at whole steps
(1, 2, 2.5 or 5 times a power of ten), the outermost and innermost rings are the axis
limits, and the caption names that range and step. The rings' labels are not on the
plot, where traces would cross them: a ruler beside each panel, from the panel's
centre up, carries them at the height where each ring crosses the 90 deg line (every
ring, or every second or third one where they would crowd, always 0). Overlay
CW and CCW runs, or before/after calibration, by passing several traces; each legend
entry (below the panel) gives that trace's RE (max - min about the nominal centre) and
its ISO 230-4 circular deviation G (about its LSC centre), in um.
"""

from __future__ import annotations

import io
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dbbcal.errors import InputError
from dbbcal.fileio import atomic_write_bytes, check_writable
from dbbcal.metrology.circle import lsc
from dbbcal.plots.canvas import new_canvas
from dbbcal.plots.style import figure_png_bytes
from dbbcal.safe_names import literal_text

__all__ = [
    "STYLE",
    "PolarTrace",
    "deviation_limits_um",
    "legend_label",
    "plot_polar_deviation",
    "polar_deviation_figure",
    "ring_scale_um",
    "update_polar_figure",
]

_FORMATS = {".png": "png", ".svg": "svg"}

MIN_SIDE_IN = 2.5
"""Smallest side of a polar panel, inches (the rings and angle labels stay readable at
9 pt)."""


@dataclass(frozen=True)
class PolarTrace:
    """One path on the polar plot: (N,) angles (rad) and radii (mm) about the nominal centre."""

    angle_rad: np.ndarray
    radius_mm: np.ndarray
    label: str = ""


def legend_label(trace: PolarTrace) -> str:
    """Legend text of a trace: its label, RE and G (LSC centre), in um to 0.1 um."""
    r = np.asarray(trace.radius_mm, dtype=float)
    re_um = float(r.max() - r.min()) * 1e3
    g_um = lsc(trace.angle_rad, r).roundness_mm * 1e3
    head = f"{trace.label}: " if trace.label else ""
    return f"{head}RE {re_um:.1f} µm, G {g_um:.1f} µm"


STYLE = {"ccw": ("#1f5fa8", "-"), "cw": ("#d0641c", "-")}
"""Colour and line style of a run by direction (CCW blue, CW orange), on every page."""


def _prepare(traces: Sequence[PolarTrace], R: float, source: str, label_figures: bool):
    prepared = []
    for k, tr in enumerate(traces):
        t = np.asarray(tr.angle_rad, dtype=float)
        r = np.asarray(tr.radius_mm, dtype=float)
        if t.ndim != 1 or t.shape != r.shape or t.size < 3:
            raise InputError(
                f"{source}: trace {k} ({tr.label or 'unnamed'}): angle and radius must be 1-D "
                f"arrays of one length >= 3; got {t.shape} and {r.shape}."
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(r))):
            raise InputError(
                f"{source}: trace {k} ({tr.label or 'unnamed'}): non-finite angle or radius."
            )
        dev_um = (r - R) * 1e3
        label = legend_label(tr) if label_figures else tr.label
        order = np.argsort(np.mod(t, 2 * np.pi), kind="stable")
        tt = np.mod(t, 2 * np.pi)[order]
        dd = dev_um[order]
        prepared.append((np.r_[tt, tt[0] + 2 * np.pi], np.r_[dd, dd[0]], label, tr))
    return prepared


TEXT_PT = 9.0
"""Text size of the polar plots, pt (the report's smallest, dbbcal.plots.style)."""


def ring_scale_um(lo: float, hi: float, rings: int = 6) -> tuple[float, float, float]:
    """The drawn scale for deviations from ``lo`` to ``hi`` um (0 included): (inner limit,
    outer limit, ring step), the limits whole steps, the step the smallest of 1, 2, 2.5 or
    5 times a power of ten that keeps them at most ``rings`` steps apart.

    A scale is its own scale (``ring_scale_um(*ring_scale_um(lo, hi)[:2])`` gives it
    back): a page that states the scale of its extremes and then draws its plots on those
    limits draws the rings it states."""
    lo, hi = min(float(lo), 0.0), max(float(hi), 0.0)
    span = max(hi - lo, 1e-3)
    mag = 10.0 ** math.floor(math.log10(span / rings))
    while True:
        for m in (1, 2, 2.5, 5):
            step = m * mag
            inner = math.floor(lo / step + 1e-9) * step
            outer = math.ceil(hi / step - 1e-9) * step
            if round((outer - inner) / step) <= rings:
                return inner, outer, step
        mag *= 10.0


def deviation_limits_um(traces: Sequence[PolarTrace], nominal_radius_mm: float
                        ) -> tuple[float, float]:
    """(low, high) radial deviation of ``traces`` in um, including 0 (the nominal circle)."""
    lo, hi = 0.0, 0.0
    for tr in traces:
        d = (np.asarray(tr.radius_mm, float) - float(nominal_radius_mm)) * 1e3
        lo, hi = min(lo, float(d.min())), max(hi, float(d.max()))
    return lo, hi


def polar_deviation_figure(
    panels: Sequence[tuple[str | None, Sequence[PolarTrace]]],
    nominal_radius_mm: float,
    *,
    limits_um: tuple[float, float] | None = None,
    label_figures: bool = True,
    colours: Sequence[str] | None = None,
    width_in: float | None = None,
    source: str = "polar plot",
):
    """A figure of one or more polar deviation panels side by side on one scale.

    Parameters
    ----------
    panels:
        ``[(panel title, traces)]``; every panel is drawn on the same radial scale.
    nominal_radius_mm:
        R, mm: the deviation drawn is radius - R, in um.
    limits_um:
        (low, high) deviation range in um that every panel must show (a fixed scale
        across figures); default the range of the traces and 0. The scale drawn is
        :func:`ring_scale_um` of it: whole ring steps around it.
    label_figures:
        Legend entries carry each trace's RE and G (computed here); with False the
        traces' labels are used as given.
    colours:
        One colour per trace position (default matplotlib's cycle).

    Returns
    -------
    matplotlib.figure.Figure on its own Agg canvas (pyplot is not touched), with
    ``fig.dbbcal_scale_um = (inner, outer, step)``: the scale drawn and stated.
    """
    from matplotlib.figure import Figure

    R = float(nominal_radius_mm)
    if not (np.isfinite(R) and R > 0):
        raise InputError(f"{source}: nominal radius {nominal_radius_mm!r} mm must be positive.")
    if not panels or any(not trs for _, trs in panels):
        raise InputError(f"{source}: nothing to plot; pass at least one trace per panel.")
    prepared = [(title, _prepare(trs, R, source, label_figures)) for title, trs in panels]
    rmin, rmax, step = ring_scale_um(*_deviation_range(prepared, limits_um))
    ticks = list(np.arange(rmin, rmax + 0.5 * step, step))
    n = len(prepared)
    w, h, side, top_in, ruler_w = _figure_layout(prepared, width_in)
    # a fixed layout (no constrained layout: it costs more than the drawing, and every
    # figure of a report then has the same geometry)
    fig = Figure(figsize=(w, h))
    new_canvas(fig)  # Agg, without touching pyplot's global backend
    top = (h - top_in) / h
    for k, (title, pr) in enumerate(prepared):
        left = (k + 0.5) / n - (side + ruler_w) / w / 2
        ax = fig.add_axes((left, top - side / h, side / w, side / h), projection="polar")
        _draw_panel(fig, ax, title, pr, (rmin, rmax, ticks), colours, ruler_w / w, side)
    fig.text(0.5, 0.012, f"radial deviation: scale {rmin:+g} to {rmax:+g} µm, {step:g} µm per "
             f"ring (labelled on the ruler)\nmagnified about the nominal radius {R:g} mm",
             fontsize=TEXT_PT, ha="center", va="bottom", linespacing=1.3)
    fig.dbbcal_scale_um = (float(rmin), float(rmax), float(step))
    return fig


def _deviation_range(prepared, limits_um) -> tuple[float, float]:
    """(low, high) deviation, um, to show: ``limits_um`` if given, else the prepared
    traces' range."""
    if limits_um is None:
        lo = min(min(float(d.min()) for _, d, _, _ in pr) for _, pr in prepared)
        hi = max(max(float(d.max()) for _, d, _, _ in pr) for _, pr in prepared)
        return lo, hi
    lo, hi = (float(v) for v in limits_um)
    return lo, hi


def _figure_layout(prepared, width_in: float | None) -> tuple[float, ...]:
    """(figure width, height, panel side, top margin, ruler width), inches.

    Square axes as large as the width allows (room left for the angle labels, 0.4 in a
    side, and the ruler), at most 6.4 (one panel) or 5.6 in high in all, but never below
    :data:`MIN_SIDE_IN` (a set-up of many circles has a tall legend: the figure grows
    instead); the figure is then as high as its content: titles on top, the legend and
    the caption's two lines below.
    """
    n = len(prepared)
    entries = max(len(pr) for _, pr in prepared) + 1
    legend_h = 0.3 + 0.24 * entries            # inches below each panel
    ruler_w = 0.75                               # inches right of each panel: the ruler
    w = width_in or (6.4 if n == 1 else 4.6 * n)
    top_in = 0.65 if any(t for t, _ in prepared) else 0.4
    bottom_in = legend_h + 0.42      # legend, then the caption's two lines under it all
    side = min(max((6.4 if n == 1 else 5.6) - top_in - bottom_in, MIN_SIDE_IN),
               w / n - ruler_w - 0.8)
    h = side + top_in + bottom_in
    return w, h, side, top_in, ruler_w


def _draw_panel(fig, ax, title, pr, scale, colours, ruler_frac: float, side: float) -> None:
    """One panel on polar axes ``ax``: the nominal circle, the prepared traces ``pr``, the
    rings ``scale`` = (inner um, outer um, ring radii um), title, ruler (``ruler_frac`` of
    the figure's width) and legend (below the ``side`` inches high axes)."""
    rmin, rmax, ticks = scale
    # the centre of the plot sits 0.6 spans inside the inner limit: magnification about
    # the nominal circle, with the inner part of the disc left empty as in ballbar plots
    origin = rmin - 0.6 * (rmax - rmin)
    ax.set_rorigin(origin)
    ax.set_ylim(rmin, rmax)
    ring = np.linspace(0, 2 * np.pi, 361)
    ax.plot(ring, np.zeros_like(ring), color="black", lw=1.2, label="nominal circle (0 µm)")
    for j, (t, d, label, _) in enumerate(pr):
        kw = {"color": colours[j]} if colours is not None and j < len(colours) else {}
        ax.plot(t, d, lw=0.9, label=label, **kw)
    ax.set_yticks(ticks)
    ax.set_yticklabels([])          # the ring labels are on the ruler
    ax.tick_params(axis="x", labelsize=TEXT_PT, pad=1)
    ax.grid(True, lw=0.5, alpha=0.5)
    if title:
        ax.set_title(title, fontsize=TEXT_PT + 1, pad=16)
    _ruler(fig, ax, origin, rmax, ticks, ruler_frac)
    # left-aligned under the panel: an entry's place does not depend on the length of
    # any label (a renderer may then redraw only the labels, see update_polar_figure)
    ax.legend(loc="upper left", bbox_to_anchor=(0.0, -0.3 / side), fontsize=TEXT_PT,
              ncol=1, frameon=False, borderaxespad=0.0)


def _ruler(fig, ax, origin: float, outer: float, ticks, width_frac: float):
    """The ring labels of polar axes ``ax`` on a ruler to its right: an axes from the
    centre's height to the top edge whose values match the rings' radii at 90 deg."""
    box = ax.get_position()
    rx = fig.add_axes((box.x1 + 0.15 * width_frac, box.y0 + box.height / 2,
                       0.05 * width_frac, box.height / 2))
    rx.set_ylim(origin, outer)
    # every ring labelled when the labels fit between the rings (1.8 lines apart), else
    # every second or third one, always the nominal circle's
    gap_in = box.height * fig.get_figheight() / 2 * (ticks[1] - ticks[0]) / (outer - origin) \
        if len(ticks) > 1 else 1.0
    every = max(1, math.ceil(1.8 * TEXT_PT / 72.0 / gap_in))
    zero = min(range(len(ticks)), key=lambda i: abs(ticks[i]))
    shown = [v if (i - zero) % every == 0 else None for i, v in enumerate(ticks)]
    rx.set_yticks(ticks, ["" if v is None else (f"{v:+g}" if v else "0") for v in shown],
                  fontsize=TEXT_PT)
    rx.yaxis.tick_right()
    rx.set_xticks([])
    for side in ("left", "top", "bottom"):
        rx.spines[side].set_visible(False)
    rx.set_title("µm", fontsize=TEXT_PT, pad=10, loc="left")
    rx.patch.set_visible(False)
    rx.set_label("ring labels")
    return rx


def update_polar_figure(fig, panels: Sequence[tuple[str | None, Sequence[PolarTrace]]],
                        nominal_radius_mm: float, *, source: str = "polar plot") -> bool:
    """Redraw a figure of :func:`polar_deviation_figure` with new traces, keeping its axes,
    scale and style (much faster than a new figure). Legend entries take the traces'
    labels as given. Returns False (figure unchanged) when the number of panels or of
    traces per panel differs from the figure's: build a new one then."""
    axes = [ax for ax in fig.axes if ax.name == "polar"]
    if len(axes) != len(panels):
        return False
    if any(len(ax.lines) != len(trs) + 1 for ax, (_, trs) in zip(axes, panels, strict=True)):
        return False
    for ax, (title, trs) in zip(axes, panels, strict=True):
        pr = _prepare(trs, float(nominal_radius_mm), source, False)
        for line, (t, d, label, _) in zip(ax.lines[1:], pr, strict=True):
            line.set_data(t, d)
            line.set_label(label)
        texts = ax.get_legend().get_texts()
        for txt, (_, _, label, _) in zip(texts[1:], pr, strict=True):
            txt.set_text(label)
        ax.set_title(title or "", fontsize=TEXT_PT + 1, pad=16)
    return True


def plot_polar_deviation(
    path: str | os.PathLike,
    traces: Sequence[PolarTrace],
    nominal_radius_mm: float,
    *,
    title: str | None = None,
    force: bool = False,
    dpi: int = 120,
    limits_um: tuple[float, float] | None = None,
) -> Path:
    """Draw the magnified radial deviation of ``traces`` about the nominal circle.

    Parameters
    ----------
    path:
        Output file; its suffix chooses the format, ``.png`` or ``.svg``.
    traces:
        One or more :class:`PolarTrace` (e.g. CW and CCW, or before and after).
    nominal_radius_mm:
        Nominal radius (bar length), mm; the deviation plotted is radius minus it.
    title:
        Figure title (default: the nominal radius).
    force:
        Replace an existing file.
    limits_um:
        (low, high) deviation range, um, the plot must show: the page's fixed scale
        (default the traces' own range).

    Returns
    -------
    pathlib.Path
        The file written (atomically).

    Raises
    ------
    InputError
        Unknown suffix, no traces, a trace with mismatched or non-finite arrays or
        fewer than 3 points, a non-positive nominal radius, or an existing file
        without ``force``.
    """
    p = Path(path)
    fmt = _FORMATS.get(p.suffix.lower())
    if fmt is None:
        raise InputError(f"{p}: the plot format comes from the suffix; use .png or .svg.")
    check_writable(p, force)
    if not traces:
        raise InputError(f"{p}: nothing to plot; pass at least one trace.")
    R = float(nominal_radius_mm)
    if not (np.isfinite(R) and R > 0):
        raise InputError(f"{p}: nominal radius {nominal_radius_mm!r} mm must be positive.")
    fig = polar_deviation_figure(
        [(title or f"Radial deviation, nominal radius {R:g} mm (magnified)", traces)], R,
        source=str(p), limits_um=limits_um)
    if fmt == "png":
        # a palette PNG (the report's): a third of the RGBA size, drawn once
        return atomic_write_bytes(p, figure_png_bytes(fig, dpi=dpi), force=force)
    import matplotlib

    literal_text(fig)  # a '$' in a circle's name is text, not mathtext
    buf = io.BytesIO()
    with matplotlib.rc_context({"svg.fonttype": "none"}):  # SVG text stays text
        fig.savefig(buf, format=fmt, dpi=dpi)
    return atomic_write_bytes(p, buf.getvalue(), force=force)
