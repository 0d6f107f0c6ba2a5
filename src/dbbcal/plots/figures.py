"""The standard figures of dbbcal reports, as functions of plain numpy data.

Every function takes arrays (mm, rad unless the argument name says otherwise) and returns a
:class:`matplotlib.figure.Figure` drawn on its own Agg canvas (pyplot's global state is
never touched, so the functions are safe in tests, threads and headless machines). Save a
figure with :func:`save_figure` (atomic, refuses to overwrite without ``force``) or pass it
to :meth:`dbbcal.report.html.Report.add_figure`.

Figures:

* :func:`identifiability_figure`: singular-value spectrum with the rank tolerance, and
  which parameters are identifiable;
* :func:`parameter_figure`: identified minus nominal with +-2 std error bars, lengths in
  µm and angles in arcsec; :func:`parameter_rows` gives the same data as a table;
* :func:`convergence_figure`: ||S|| (or the residual RMS) per iteration, log scale, one
  line per solver run, ticks labelled at plain values;
* :func:`polar_before_after`: one circle's radial deviation before/after (drawn by the
  metrology engineer's :mod:`dbbcal.metrology.polar_plot`, written to a PNG/SVG file);
* :func:`roundness_map`: roundness error over the working plane, before and after side
  by side on one colour scale (:func:`merge_by_centre` averages runs at one centre);
* :func:`plane_bars`: per-plane roundness before/after;
* :func:`residual_histogram`: residual distributions before/after;
* :func:`interferometer_figure`: positional deviation along an axis per target and
  direction, before/after; :func:`iso230_2_rows` gives the ISO 230-2 table.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from dbbcal.metrology.polar_plot import PolarTrace, plot_polar_deviation
from dbbcal.plots.bars import before_after_bars
from dbbcal.plots.line_figures import interferometer_figure, iso230_2_rows
from dbbcal.plots.maps import merge_by_centre, roundness_map
from dbbcal.plots.style import (
    _ARCSEC_PER_RAD,
    AFTER_COLOUR,
    BEFORE_COLOUR,
    MIN_TEXT_PT,
    STYLE,
    _new_figure,
    _vector,
    canvas_png_bytes,
    figure_png_bytes,
    legend_below,
    save_figure,
    styled,
    wrap_text,
)

__all__ = [
    "AFTER_COLOUR",
    "BEFORE_COLOUR",
    "STYLE",
    "canvas_png_bytes",
    "convergence_figure",
    "figure_png_bytes",
    "identifiability_figure",
    "interferometer_figure",
    "iso230_2_rows",
    "merge_by_centre",
    "parameter_figure",
    "parameter_rows",
    "plane_bars",
    "polar_before_after",
    "residual_histogram",
    "roundness_map",
    "save_figure",
    "styled",
]

def _plain_log_labels(axis) -> None:
    """Decade labels of a log axis as plain text ("1e-14"), not mathtext: matplotlib's
    default ($10^{-14}$) is parsed by mathtext on every draw, which cost more than the
    rest of the figure; minor ticks unlabelled."""
    from matplotlib.ticker import FuncFormatter, NullFormatter

    def label(v, _pos):
        if not (v > 0 and math.isfinite(v)):
            return ""
        e = math.log10(v)
        return f"1e{round(e)}" if abs(e - round(e)) < 1e-9 else f"{v:.3g}"

    axis.set_major_formatter(FuncFormatter(label))
    axis.set_minor_formatter(NullFormatter())


# ---------------------------------------------------------------------- identifiability
@styled
def identifiability_figure(
    param_names: Sequence[str],
    identifiable: Sequence[bool],
    singular_values: Sequence[float] | None = None,
    tolerance: float | None = None,
    title: str = "Identifiability",
):
    """Singular values of the scaled Jacobian (log scale, with the rank tolerance) and
    the identifiable / unidentifiable parameters.

    Parameters
    ----------
    param_names:
        (P,) names of the parameters the analysis considered.
    identifiable:
        (P,) True where the parameter is identifiable.
    singular_values:
        (k,) singular values of the column-scaled Jacobian, any order (optional).
    tolerance:
        Rank tolerance on the singular values, same scale (optional; drawn as a line).
    """
    names = list(param_names)
    ok = np.asarray(identifiable, dtype=bool).reshape(-1)
    if ok.size != len(names):
        raise ValueError(f"identifiable: expected {len(names)} flags, got {ok.size}")
    with_sv = singular_values is not None and len(singular_values) > 0
    fig = _new_figure(9.5 if with_sv else 7.0, max(3.6, 0.2 * len(names) + 1.6), left=0.85,
                      right=0.2, top=0.75, bottom=1.0, wspace=0.35)
    axes = fig.subplots(1, 2, width_ratios=[1.3, 1.0]) if with_sv else [fig.subplots()]
    if with_sv:
        ax = axes[0]
        sv = np.sort(np.abs(_vector(singular_values, "singular_values")))[::-1]
        floor = np.finfo(float).tiny
        idx = np.arange(1, sv.size + 1)
        above = sv > (tolerance if tolerance is not None else -1.0)
        ax.semilogy(idx[above], np.maximum(sv[above], floor), "o", color=AFTER_COLOUR,
                    label=f"above tolerance ({int(above.sum())})")
        if (~above).any():
            ax.semilogy(idx[~above], np.maximum(sv[~above], floor), "x", color=BEFORE_COLOUR,
                        label=f"below tolerance ({int((~above).sum())})")
        if tolerance is not None:
            ax.axhline(tolerance, color="0.3", ls="--", lw=1, label=f"tolerance {tolerance:.2g}")
        _plain_log_labels(ax.yaxis)
        from matplotlib.ticker import MaxNLocator  # (matplotlib is imported lazily)

        ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # an index is a whole number
        ax.set_xlabel("index")
        ax.set_ylabel("singular value (scaled Jacobian)")
        ax.set_title("Singular values")
        ax.grid(True, which="both", alpha=0.3)
        legend_below(fig, ax, ncol=1 if tolerance is None else 2)
    ax = axes[-1]
    y = np.arange(len(names))[::-1]
    # the names as tick labels, the verdict by colour (with a legend): a
    # third of the glyphs of a sentence per bar, the same content
    ax.barh(y[ok], np.ones(int(ok.sum())), color=AFTER_COLOUR, height=0.8,
            label="identifiable")
    ax.barh(y[~ok], np.ones(int((~ok).sum())), color=BEFORE_COLOUR, height=0.8,
            label="not identifiable")
    ax.set_xlim(0, 1)
    ax.set_ylim(-0.6, len(names) - 0.4)
    ax.set_xticks([])
    ax.set_yticks(y, names, fontsize=MIN_TEXT_PT)
    legend_below(fig, ax, ncol=2)
    ax.set_title(f"{int(ok.sum())} of {len(names)} identifiable")
    fig.suptitle(wrap_text(title, fig.get_figwidth() - 0.3, STYLE["figure.titlesize"]))
    return fig


# ---------------------------------------------------------------------- parameters
def parameter_rows(
    param_names: Sequence[str],
    nominal: Sequence[float],
    identified: Sequence[float],
    std: Sequence[float | None],
    identifiable: Sequence[bool],
    is_length: Sequence[bool],
) -> tuple[list[str], list[list]]:
    """Headers and rows of the parameter table: lengths in mm, angles in degrees;
    the change and its standard error in µm or arcsec.

    ``std`` may hold ``None`` or NaN where no standard error exists (parameter held).
    """
    names = list(param_names)
    n = len(names)
    nom, ide = _vector(nominal, "nominal", n), _vector(identified, "identified", n)
    sd = np.array([np.nan if s is None else float(s) for s in std], dtype=float)
    if sd.size != n:
        raise ValueError(f"std: expected {n} values, got {sd.size}")
    ok = np.asarray(identifiable, dtype=bool).reshape(-1)
    is_len = np.asarray(is_length, dtype=bool).reshape(-1)
    headers = ["parameter", "unit", "nominal", "identified", "change", "std of change",
               "change unit", "identifiable"]
    rows = []
    for i, name in enumerate(names):
        if is_len[i]:
            unit, scale, cunit = "mm", 1.0, "µm"
            nv, iv = nom[i], ide[i]
            k = 1e3
        else:
            unit, scale, cunit = "deg", 180.0 / math.pi, "arcsec"
            nv, iv = nom[i] * scale, ide[i] * scale
            k = _ARCSEC_PER_RAD
        change = (ide[i] - nom[i]) * k
        std_txt = "" if not np.isfinite(sd[i]) else f"{sd[i] * k:.4g}"
        rows.append([name, unit, f"{nv:.6f}", f"{iv:.6f}", f"{change:.4g}", std_txt, cunit,
                     "yes" if ok[i] else "no (held at nominal)"])
    return headers, rows


@styled
def parameter_figure(
    param_names: Sequence[str],
    nominal: Sequence[float],
    identified: Sequence[float],
    std: Sequence[float | None],
    identifiable: Sequence[bool],
    is_length: Sequence[bool],
    title: str = "Identified parameter changes (identified - nominal), +-2 std",
):
    """Bars of identified minus nominal with +-2 std error bars: lengths (µm) and angles
    (arcsec) in two panels; unidentifiable parameters are drawn hollow at their (zero)
    change."""
    names = list(param_names)
    n = len(names)
    nom, ide = _vector(nominal, "nominal", n), _vector(identified, "identified", n)
    sd = np.array([np.nan if s is None else float(s) for s in std], dtype=float)
    ok = np.asarray(identifiable, dtype=bool).reshape(-1)
    is_len = np.asarray(is_length, dtype=bool).reshape(-1)
    groups = [(is_len, 1e3, "length change (µm)"),
              (~is_len, _ARCSEC_PER_RAD, "angle change (arcsec)")]
    groups = [g for g in groups if g[0].any()]
    fig = _new_figure(9.5, 3.3 * len(groups) + 0.3, bottom=1.3, top=0.55, hspace=0.9)
    axes = np.atleast_1d(fig.subplots(len(groups), 1, squeeze=False)[:, 0])
    for ax, (mask, k, label) in zip(axes, groups, strict=True):
        idx = np.flatnonzero(mask)
        x = np.arange(idx.size)
        change = (ide[idx] - nom[idx]) * k
        err = np.where(np.isfinite(sd[idx]), 2 * sd[idx] * k, 0.0)
        good = ok[idx]
        ax.bar(x[good], change[good], yerr=err[good], color=AFTER_COLOUR, capsize=3,
               label="identified")
        if (~good).any():
            ax.bar(x[~good], change[~good], fill=False, edgecolor=BEFORE_COLOUR,
                   hatch="//", label="not identifiable (held)")
        ax.axhline(0, color="0.2", lw=0.8)
        ax.set_xticks(x, [names[i] for i in idx], rotation=60, fontsize=MIN_TEXT_PT)
        ax.set_ylabel(label)
        ax.grid(True, axis="y", alpha=0.3)
    handles, labels = [], []
    for ax in axes:  # one legend for the panels (their entries are alike)
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    legend_below(fig, axes[-1], ncol=len(labels), handles=handles, labels=labels)
    fig.suptitle(wrap_text(title, fig.get_figwidth() - 0.3, STYLE["figure.titlesize"]))
    return fig


# ---------------------------------------------------------------------- convergence
def _log_ticks(ax, values) -> None:
    """Labelled ticks on a log y axis whatever its span: decades when it spans two or
    more, else 1, 2 and 5 times the decades, or 1, 1.5, 2, 3, 5 and 7 times them, or (a
    span narrower still) four evenly spaced plain values: never a lone decade label."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter

    v = np.asarray([x for x in values if x > 0 and math.isfinite(x)], float)
    if v.size == 0:
        return
    lo, hi = float(v.min()), float(v.max())
    if hi / lo >= 100:
        _plain_log_labels(ax.yaxis)
        return
    inside = []
    for mantissas in ((1, 2, 5), (1, 1.5, 2, 3, 5, 7)):
        ticks = [m * 10.0**e for e in range(math.floor(math.log10(lo)) - 1,
                                            math.ceil(math.log10(hi)) + 1) for m in mantissas]
        inside = [t for t in ticks if lo / 1.05 <= t <= hi * 1.05]
        if len(inside) >= 3:
            break
    if len(inside) < 3:  # a narrow span: ticks at evenly spaced plain values
        inside = list(np.linspace(lo, hi, 4)) if hi > lo else [lo]
    ax.set_ylim(min(lo, inside[0]) / 1.15, max(hi, inside[-1]) * 1.15)
    ax.yaxis.set_major_locator(FixedLocator(inside))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda x, _p: f"{x:.3g}"))
    ax.yaxis.set_minor_formatter(NullFormatter())


@styled
def convergence_figure(
    runs: Sequence[float] | Mapping[str, Sequence[float]],
    accepted: Sequence[bool] | Mapping[str, Sequence[bool]] | None = None,
    ylabel: str = "||S|| (mm)",
    title: str = "Convergence",
    reference: Mapping[str, Sequence[float]] | None = None,
):
    """||S|| per iteration on a log scale, one line per solver run (iteration 0 is each
    run's start), with ticks labelled at plain values whatever the span.

    Parameters
    ----------
    runs:
        One sequence of values (iteration 0, 1, ...) or ``{label: sequence}``, one per run.
    accepted:
        Optional per-iteration flags (same shapes as ``runs``): rejected steps are
        drawn as red crosses (and only then named in the legend).
    reference:
        Optional ``{label: sequence}`` drawn dashed (e.g. the paper's values).
    """
    series = dict(runs) if isinstance(runs, Mapping) else {"": runs}
    flags = (dict(accepted) if isinstance(accepted, Mapping)
             else {"": accepted} if accepted is not None else {})
    entries = len(series) + len(reference or {}) + 1
    fig = _new_figure(7.5, 4.5 + 0.22 * ((entries + 1) // 2), left=0.9,
                      bottom=0.8 + 0.22 * ((entries + 1) // 2))
    ax = fig.subplots()
    tiny = np.finfo(float).tiny
    drawn = []
    for label, values in series.items():
        v = _vector(values, f"runs[{label!r}]")
        if v.size == 0:
            continue
        it = np.arange(v.size)
        ax.semilogy(it, np.maximum(v, tiny), "o-", label=label or "||S||")
        drawn += list(v)
        f = flags.get(label)
        if f is not None:
            f = np.asarray(f, dtype=bool).reshape(-1)
            if f.size == v.size and (~f).any():
                ax.semilogy(it[~f], np.maximum(v[~f], tiny), "x", color=BEFORE_COLOUR,
                            ms=9, label=f"{label + ': ' if label else ''}rejected step")
    for label, values in (reference or {}).items():
        v = _vector(values, f"reference[{label!r}]")
        ax.semilogy(np.arange(v.size), np.maximum(v, tiny), "s--", alpha=0.6,
                    label=f"{label}")
        drawn += list(v)
    _log_ticks(ax, drawn)
    ax.set_xlabel("iteration (of each run)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.xaxis.get_major_locator().set_params(integer=True)
    legend_below(fig, ax, ncol=2)
    return fig


# ---------------------------------------------------------------------- circles
def polar_before_after(
    path: str | os.PathLike,
    angle_rad: Sequence[float],
    radius_before_mm: Sequence[float],
    radius_after_mm: Sequence[float] | None,
    nominal_radius_mm: float,
    title: str | None = None,
    force: bool = False,
    angle_after_rad: Sequence[float] | None = None,
    dpi: int = 120,
    limits_um: tuple[float, float] | None = None,
) -> Path:
    """One circle's magnified radial deviation before (and after) calibration, written
    to ``path`` (.png or .svg) by :func:`dbbcal.metrology.polar_plot.plot_polar_deviation`.

    ``radius_*_mm`` are (N,) radii about the nominal centre (bar length + deviation);
    ``angle_after_rad`` defaults to ``angle_rad``; ``dpi`` the PNG resolution;
    ``limits_um`` the deviation range every polar plot of the page shows (default this
    circle's). Returns the path written.
    """
    traces = [PolarTrace(np.asarray(angle_rad, float), np.asarray(radius_before_mm, float),
                         "before")]
    if radius_after_mm is not None:
        ta = angle_rad if angle_after_rad is None else angle_after_rad
        traces.append(PolarTrace(np.asarray(ta, float), np.asarray(radius_after_mm, float),
                                 "after"))
    return plot_polar_deviation(path, traces, nominal_radius_mm, title=title, force=force,
                                dpi=dpi, limits_um=limits_um)


@styled
def plane_bars(
    names: Sequence[str],
    re_before_mm: Sequence[float],
    re_after_mm: Sequence[float] | None = None,
    title: str = "Roundness error per plane",
    ylabel: str = "roundness error RE (µm)",
):
    """Per-plane roundness error before/after (µm) with the means as dashed lines, as
    the paper's Fig. 9; any other per-item figure in mm (shown in µm) with its
    ``ylabel``."""
    n = len(names)
    before = _vector(re_before_mm, "re_before_mm", n) * 1e3
    after = None if re_after_mm is None else _vector(re_after_mm, "re_after_mm", n) * 1e3
    return before_after_bars(
        names, before, after, before_label=f"before (mean {before.mean():.1f} µm)",
        after_label="" if after is None else f"after (mean {after.mean():.1f} µm)",
        value_label=ylabel, title=title, width_in=min(9.5, max(7.0, 0.22 * n + 2.5)))


@styled
def residual_histogram(
    residual_before_mm: Sequence[float],
    residual_after_mm: Sequence[float] | None = None,
    title: str = "Residuals of the observation model",
    bins: int = 60,
):
    """Histograms of the residuals (measured minus model, µm) before and after, with
    their RMS in the legend."""
    b = _vector(residual_before_mm, "residual_before_mm") * 1e3
    a = None if residual_after_mm is None else _vector(residual_after_mm,
                                                       "residual_after_mm") * 1e3
    if b.size == 0:
        raise ValueError("residual_before_mm is empty")
    allv = b if a is None else np.concatenate([b, a])
    lo, hi = float(allv.min()), float(allv.max())
    if hi <= lo:
        lo, hi = lo - 0.5, hi + 0.5
    edges = np.linspace(lo, hi, bins + 1)
    fig = _new_figure(7.5, 4.6, bottom=0.9)
    ax = fig.subplots()
    rms_b = float(np.sqrt(np.mean(b**2)))
    # each histogram one filled outline ("stepfilled"): the same bars as 60 rectangles,
    # without building and drawing 60 artists per histogram
    ax.hist(b, bins=edges, color=BEFORE_COLOUR, alpha=0.55, histtype="stepfilled",
            label=f"before, RMS {rms_b:.3g} µm")
    if a is not None and a.size:
        rms_a = float(np.sqrt(np.mean(a**2)))
        ax.hist(a, bins=edges, color=AFTER_COLOUR, alpha=0.55, histtype="stepfilled",
                label=f"after, RMS {rms_a:.3g} µm")
    ax.set_xlabel("residual (µm)")
    ax.set_ylabel("count")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    legend_below(fig, ax, ncol=2)
    return fig
