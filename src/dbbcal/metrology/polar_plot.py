"""Polar deviation plot of circular tests (matplotlib, Agg backend): PNG or SVG.

The plot shows each trace's radial deviation ``radius - nominal`` magnified about the
nominal circle, as every ballbar package draws it: the polar axes' radial coordinate
is the deviation in micrometres with its origin moved inwards (``set_rorigin``), so the
nominal circle is the bold ring at 0 um and the labelled rings are the deviation scale.
Overlay CW and CCW runs, or before/after calibration, by passing several traces; each
legend entry gives that trace's RE (max - min about the nominal centre) and its ISO
230-4 circular deviation G (about its LSC centre), in um.
"""

from __future__ import annotations

import io
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dbbcal.errors import InputError
from dbbcal.fileio import atomic_write_bytes, check_writable

__all__ = ["PolarTrace", "legend_label", "plot_polar_deviation"]

_FORMATS = {".png": "png", ".svg": "svg"}


@dataclass(frozen=True)
class PolarTrace:
    """One path on the polar plot: (N,) angles (rad) and radii (mm) about the nominal centre."""

    angle_rad: np.ndarray
    radius_mm: np.ndarray
    label: str = ""


def legend_label(trace: PolarTrace) -> str:
    """Legend text of a trace: its label, RE and G (LSC centre), in um to 0.1 um."""
    from dbbcal.metrology.circle import lsc

    r = np.asarray(trace.radius_mm, dtype=float)
    re_um = float(r.max() - r.min()) * 1e3
    g_um = lsc(trace.angle_rad, r).roundness_mm * 1e3
    head = f"{trace.label}: " if trace.label else ""
    return f"{head}RE {re_um:.1f} um, G {g_um:.1f} um"


def plot_polar_deviation(
    path: str | os.PathLike,
    traces: Sequence[PolarTrace],
    nominal_radius_mm: float,
    *,
    title: str | None = None,
    force: bool = False,
    dpi: int = 120,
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
    prepared = []
    for k, tr in enumerate(traces):
        t = np.asarray(tr.angle_rad, dtype=float)
        r = np.asarray(tr.radius_mm, dtype=float)
        if t.ndim != 1 or t.shape != r.shape or t.size < 3:
            raise InputError(
                f"{p}: trace {k} ({tr.label or 'unnamed'}): angle and radius must be 1-D arrays "
                f"of one length >= 3; got {t.shape} and {r.shape}."
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(r))):
            raise InputError(
                f"{p}: trace {k} ({tr.label or 'unnamed'}): non-finite angle or radius."
            )
        dev_um = (r - R) * 1e3
        label = legend_label(tr)
        order = np.argsort(np.mod(t, 2 * np.pi), kind="stable")
        tt = np.mod(t, 2 * np.pi)[order]
        dd = dev_um[order]
        prepared.append((np.r_[tt, tt[0] + 2 * np.pi], np.r_[dd, dd[0]], label))

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    lo = min(float(d.min()) for _, d, _ in prepared)
    hi = max(float(d.max()) for _, d, _ in prepared)
    lo, hi = min(lo, 0.0), max(hi, 0.0)
    span = max(hi - lo, 1e-3)
    rmin, rmax = lo - 0.1 * span, hi + 0.1 * span
    fig = Figure(figsize=(6.4, 6.4))
    FigureCanvasAgg(fig)  # Agg, without touching pyplot's global backend
    ax = fig.add_subplot(projection="polar")
    # the centre of the plot sits one span inside the inner limit: magnification about
    # the nominal circle, with the inner part of the disc left empty as in ballbar plots
    ax.set_rorigin(rmin - 1.0 * span)
    ax.set_ylim(rmin, rmax)
    ring = np.linspace(0, 2 * np.pi, 361)
    ax.plot(ring, np.zeros_like(ring), color="black", lw=1.5, label="nominal circle (0 um)")
    for t, d, label in prepared:
        ax.plot(t, d, lw=1.0, label=label)
    from matplotlib.ticker import MaxNLocator

    locator = MaxNLocator(nbins=5, steps=[1, 2, 2.5, 5, 10])
    ticks = [v for v in locator.tick_values(rmin, rmax) if rmin <= v <= rmax]
    ax.set_yticks(ticks)
    ax.set_yticklabels([f"{v:+g}" if v else "0" for v in ticks], fontsize="small")
    ax.set_rlabel_position(100.0)  # labels up the (nearly) vertical axis, well apart
    step = ticks[1] - ticks[0] if len(ticks) > 1 else span
    ax.set_ylabel(f"radial deviation (um), {step:g} um per ring", labelpad=28)
    ax.set_title(title or f"Radial deviation, nominal radius {R:g} mm (magnified)")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.06), fontsize="small", ncol=1)
    from dbbcal.safe_names import literal_text

    literal_text(fig)  # a '$' in a circle's name is text, not mathtext
    fig.tight_layout()
    import matplotlib

    buf = io.BytesIO()
    with matplotlib.rc_context({"svg.fonttype": "none"}):  # SVG text stays text
        fig.savefig(buf, format=fmt, dpi=dpi)
    return atomic_write_bytes(p, buf.getvalue(), force=force)
