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
  or several runs;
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

from dbbcal.report.line_figures import interferometer_figure, iso230_2_rows
from dbbcal.report.style import (
    _ARCSEC_PER_RAD,
    AFTER_COLOUR,
    BEFORE_COLOUR,
    STYLE,
    _new_figure,
    _vector,
    canvas_png_bytes,
    figure_png_bytes,
    save_figure,
    styled,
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
    fig = _new_figure(9.5 if with_sv else 7.0, max(3.2, 0.22 * len(names) + 1.0), left=0.85,
                      right=0.2, top=0.75, wspace=0.15)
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
        ax.set_xlabel("index")
        ax.set_ylabel("singular value (scaled Jacobian)")
        ax.set_title("Singular values")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    ax = axes[-1]
    y = np.arange(len(names))[::-1]
    colours = [AFTER_COLOUR if o else BEFORE_COLOUR for o in ok]
    ax.barh(y, np.ones(len(names)), color=colours, height=0.8)
    for yi, n, o in zip(y, names, ok, strict=True):
        ax.text(0.03, yi, f"{n}: {'identifiable' if o else 'not identifiable'}",
                va="center", ha="left", color="white", fontsize=8)
    ax.set_xlim(0, 1)
    ax.set_ylim(-0.6, len(names) - 0.4)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(f"{int(ok.sum())} of {len(names)} identifiable")
    fig.suptitle(title)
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
    fig = _new_figure(9.5, 3.3 * len(groups), bottom=0.95, top=0.55, hspace=0.9)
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
        ax.set_xticks(x, [names[i] for i in idx], rotation=60, fontsize=8)
        ax.set_ylabel(label)
        ax.grid(True, axis="y", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    return fig


# ---------------------------------------------------------------------- convergence
@styled
def convergence_figure(
    runs: Sequence[float] | Mapping[str, Sequence[float]],
    accepted: Sequence[bool] | Mapping[str, Sequence[bool]] | None = None,
    ylabel: str = "||S|| (mm)",
    title: str = "Convergence",
    reference: Mapping[str, Sequence[float]] | None = None,
):
    """||S|| per iteration on a log scale (iteration 0 is the start).

    Parameters
    ----------
    runs:
        One sequence of values (iteration 0, 1, ...) or ``{label: sequence}``.
    accepted:
        Optional per-iteration flags (same shapes as ``runs``): rejected steps are
        drawn as red crosses.
    reference:
        Optional ``{label: sequence}`` drawn dashed (e.g. the paper's values).
    """
    series = dict(runs) if isinstance(runs, Mapping) else {"": runs}
    flags = (dict(accepted) if isinstance(accepted, Mapping)
             else {"": accepted} if accepted is not None else {})
    fig = _new_figure(7.5, 4.5, left=0.9)
    ax = fig.subplots()
    tiny = np.finfo(float).tiny
    for label, values in series.items():
        v = _vector(values, f"runs[{label!r}]")
        if v.size == 0:
            continue
        it = np.arange(v.size)
        line = ax.semilogy(it, np.maximum(v, tiny), "o-", label=label or None)[0]
        f = flags.get(label)
        if f is not None:
            f = np.asarray(f, dtype=bool).reshape(-1)
            if f.size == v.size and (~f).any():
                ax.semilogy(it[~f], np.maximum(v[~f], tiny), "x", color=BEFORE_COLOUR,
                            ms=9, label=f"{label + ': ' if label else ''}rejected step")
        del line
    for label, values in (reference or {}).items():
        v = _vector(values, f"reference[{label!r}]")
        ax.semilogy(np.arange(v.size), np.maximum(v, tiny), "s--", alpha=0.6,
                    label=f"{label}")
    ax.set_xlabel("iteration")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.xaxis.get_major_locator().set_params(integer=True)
    if any(series) or reference:
        ax.legend(fontsize=8)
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
) -> Path:
    """One circle's magnified radial deviation before (and after) calibration, written
    to ``path`` (.png or .svg) by :func:`dbbcal.metrology.polar_plot.plot_polar_deviation`.

    ``radius_*_mm`` are (N,) radii about the nominal centre (bar length + deviation);
    ``angle_after_rad`` defaults to ``angle_rad``; ``dpi`` the PNG resolution. Returns
    the path written.
    """
    from dbbcal.metrology.polar_plot import PolarTrace, plot_polar_deviation

    traces = [PolarTrace(np.asarray(angle_rad, float), np.asarray(radius_before_mm, float),
                         "before")]
    if radius_after_mm is not None:
        ta = angle_rad if angle_after_rad is None else angle_after_rad
        traces.append(PolarTrace(np.asarray(ta, float), np.asarray(radius_after_mm, float),
                                 "after"))
    return plot_polar_deviation(path, traces, nominal_radius_mm, title=title, force=force,
                                dpi=dpi)


def _map_panel(ax, xy: np.ndarray, values_um: np.ndarray, norm, cmap, names, title: str):
    sc = None
    if xy.shape[0] >= 4:
        # a surface only where the centres span the plane (not all on one line)
        centred = xy - xy.mean(axis=0)
        if np.linalg.matrix_rank(centred, tol=1e-6 * max(1.0, np.abs(centred).max())) == 2:
            # explicit levels over the shared range: tricontourf would otherwise pick
            # levels from this panel's own data and the panels would not compare
            levels = np.linspace(norm.vmin, norm.vmax, 15)
            sc = ax.tricontourf(xy[:, 0], xy[:, 1], values_um, levels=levels, cmap=cmap,
                                norm=norm, alpha=0.85, extend="both")
    pts = ax.scatter(xy[:, 0], xy[:, 1], c=values_um, cmap=cmap, norm=norm, s=70,
                     edgecolors="black", linewidths=0.6, zorder=3)
    # the value above each centre, its name below: labels of neighbouring rows then
    # share the gap between the rows instead of overlapping
    box = {"boxstyle": "round,pad=0.1", "fc": "white", "ec": "none", "alpha": 0.7}
    for (x, y), v, nm in zip(xy, values_um, names, strict=True):
        ax.annotate(f"{v:.0f}", (x, y), textcoords="offset points", xytext=(0, 6),
                    ha="center", va="bottom", fontsize=8, zorder=4, bbox=box)
        if nm:
            ax.annotate(nm, (x, y), textcoords="offset points", xytext=(0, -6), ha="center",
                        va="top", fontsize=8, color="0.2", zorder=4, bbox=box)
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    pad = np.maximum(0.12 * (hi - lo).max(), 30.0)
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    return sc if sc is not None else pts


def merge_by_centre(centres_mm, names: Sequence[str], *values):
    """Average the values of circles that share a centre (e.g. the CCW and CW runs of a
    set-up), for :func:`roundness_map`.

    ``centres_mm`` (N, 2|3); ``names`` (N,); each of ``values`` (N,) or None. Centres equal
    to within 1e-6 mm are one point; its name is the common prefix of the names (trailing
    ``-``, ``_`` and spaces removed), or the first name. Returns ``(centres (M, k),
    names (M,), *means (M,))`` in order of first appearance (None stays None).
    """
    c = np.asarray(centres_mm, dtype=float)
    keys = [tuple(np.round(row / 1e-6).astype(np.int64)) for row in c]
    order: dict[tuple, list[int]] = {}
    for i, k in enumerate(keys):
        order.setdefault(k, []).append(i)
    groups = list(order.values())
    out_c = np.array([c[g[0]] for g in groups])
    out_n = []
    for g in groups:
        members = [str(names[i]) for i in g]
        k = 0
        while all(len(m) > k and m[k] == members[0][k] for m in members):
            k += 1
        prefix = members[0][:k]
        # cut back to a whole token: "P01-ccw", "P01-cw" -> "P01", not "P01-c"
        if any(len(m) > k and m[k] not in "-_ " for m in members) and prefix[-1:] not in "-_ ":
            cut = max(prefix.rfind(ch) for ch in "-_ ")
            prefix = prefix[:cut] if cut > 0 else ""
        prefix = prefix.rstrip("-_ ")
        out_n.append(prefix or members[0])
    means = []
    for v in values:
        if v is None:
            means.append(None)
            continue
        arr = _vector(v, "values", c.shape[0])
        means.append(np.array([arr[g].mean() for g in groups]))
    return (out_c, out_n, *means)


@styled
def roundness_map(
    centres_mm: Sequence[Sequence[float]],
    re_before_mm: Sequence[float],
    re_after_mm: Sequence[float] | None = None,
    names: Sequence[str] | None = None,
    title: str = "Roundness error over the working plane (µm)",
    quantity: str = "roundness error RE",
):
    """Roundness error at each circle centre over the working plane: before and after
    side by side on one colour scale (µm), as the paper's Fig. 8.

    ``centres_mm`` is (N, 2) or (N, 3) (x, y used); ``re_*_mm`` are (N,) in mm.
    """
    c = np.asarray(centres_mm, dtype=float)
    if c.ndim != 2 or c.shape[1] not in (2, 3) or c.shape[0] == 0:
        raise ValueError(f"centres_mm must be (N, 2) or (N, 3), got {c.shape}")
    n = c.shape[0]
    before = _vector(re_before_mm, "re_before_mm", n) * 1e3
    after = None if re_after_mm is None else _vector(re_after_mm, "re_after_mm", n) * 1e3
    labels = list(names) if names is not None else [""] * n
    from matplotlib.colors import Normalize

    allv = before if after is None else np.concatenate([before, after])
    lo, hi = float(allv.min()), float(allv.max())
    norm = Normalize(lo, hi if hi > lo else lo + 1.0)
    cmap = "viridis"
    panels = [("before", before)] + ([] if after is None else [("after", after)])
    span = np.ptp(c[:, :2], axis=0) + 60.0
    wide = span[0] > 1.5 * span[1]  # a wide field: panels one above the other
    if wide:
        fig = _new_figure(9.0, len(panels) * (7.2 * span[1] / span[0] + 1.0) + 0.5, left=0.9,
                          right=0.2, top=0.75, hspace=0.45)
        axes = np.atleast_1d(fig.subplots(len(panels), 1, squeeze=False)[:, 0])
    else:
        fig = _new_figure(min(9.5, 4.4 * len(panels) + 1.0), 4.6, left=0.9, right=0.2,
                          top=0.75, wspace=0.3)
        axes = np.atleast_1d(fig.subplots(1, len(panels), squeeze=False)[0])
    for k, (ax, (label, vals)) in enumerate(zip(axes, panels, strict=True)):
        # the names once, on the first panel: the panels share their centres, and every
        # text costs as much to draw as the rest of a panel
        _map_panel(ax, c[:, :2], vals, norm, cmap, labels if k == 0 else [""] * n,
                   f"{label}: mean {vals.mean():.1f} µm")
    from matplotlib.cm import ScalarMappable

    # the colour bar shows the shared scale of both panels, not one panel's contours
    fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=list(axes),
                 label=f"{quantity} (µm)", shrink=0.85)
    fig.suptitle(title)
    return fig


@styled
def plane_bars(
    names: Sequence[str],
    re_before_mm: Sequence[float],
    re_after_mm: Sequence[float] | None = None,
    title: str = "Roundness error per plane",
):
    """Per-plane roundness error before/after (µm) with the means as dashed lines, as
    the paper's Fig. 9."""
    labels = list(names)
    n = len(labels)
    before = _vector(re_before_mm, "re_before_mm", n) * 1e3
    after = None if re_after_mm is None else _vector(re_after_mm, "re_after_mm", n) * 1e3
    fig = _new_figure(min(9.5, max(7.0, 0.22 * n + 2.5)), 4.3,
                      bottom=0.95 if n > 10 else 0.6)
    ax = fig.subplots()
    x = np.arange(n)
    w = 0.4 if after is not None else 0.7
    ax.bar(x - (w / 2 if after is not None else 0), before, w, color=BEFORE_COLOUR,
           label=f"before (mean {before.mean():.1f} µm)")
    ax.axhline(before.mean(), color=BEFORE_COLOUR, ls="--", lw=1)
    if after is not None:
        ax.bar(x + w / 2, after, w, color=AFTER_COLOUR,
               label=f"after (mean {after.mean():.1f} µm)")
        ax.axhline(after.mean(), color=AFTER_COLOUR, ls="--", lw=1)
    ax.set_xticks(x, labels, rotation=60 if n > 10 else 0, fontsize=8)
    ax.set_ylabel("roundness error RE (µm)")
    ax.set_title(title)
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    return fig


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
    fig = _new_figure(7.5, 4.3)
    ax = fig.subplots()
    rms_b = float(np.sqrt(np.mean(b**2)))
    ax.hist(b, bins=edges, color=BEFORE_COLOUR, alpha=0.55, label=f"before, RMS {rms_b:.3g} µm")
    if a is not None and a.size:
        rms_a = float(np.sqrt(np.mean(a**2)))
        ax.hist(a, bins=edges, color=AFTER_COLOUR, alpha=0.55,
                label=f"after, RMS {rms_a:.3g} µm")
    ax.set_xlabel("residual (µm)")
    ax.set_ylabel("count")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return fig
