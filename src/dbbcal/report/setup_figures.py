"""Figures of the set-up pages and the overview: the CCW/CW polar pair on a fixed scale,
per set-up bars, and the workspace map of the predicted change. Functions of given
results only (they draw, they compute nothing but the drawing)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from dbbcal.metrology.polar_plot import PolarTrace, polar_deviation_figure, update_polar_figure
from dbbcal.plots.bars import before_after_bars
from dbbcal.plots.style import (
    STYLE,
    _new_figure,
    styled,
    wrap_text,
)
from dbbcal.report.figures import canvas_png_bytes

__all__ = [
    "DIRECTION_COLOURS",
    "SetupPolarRenderer",
    "outcome_bars",
    "setup_polar_figure",
    "workspace_figure",
]

DIRECTION_COLOURS = {"ccw": "#1f5fa8", "cw": "#d0641c"}
"""CCW blue, CW orange on every page."""


def _um(v_mm) -> str:
    return "-" if v_mm is None else f"{1e3 * v_mm:.1f}"


def _panels(setup, after_label: str):
    runs = sorted(setup.runs, key=lambda o: o.direction != "ccw")

    def traces(after: bool):
        out = []
        for o in runs:
            fig = o.after if after else o.before
            r = o.radius_after_mm if after else o.radius_before_mm
            out.append(PolarTrace(o.angle_rad, r, f"{o.direction.upper()}: RE {_um(fig.re_mm)} "
                                  f"µm, G {_um(fig.G_mm)} µm"))
        return out

    colours = [DIRECTION_COLOURS.get(o.direction, "0.3") for o in runs]
    return [("before (measured)", traces(False)), (after_label, traces(True))], colours


def setup_polar_figure(setup, nominal_radius_mm: float, limits_um: tuple[float, float],
                       after_label: str = "after (predicted)"):
    """Two polar panels, before (measured) and after (predicted), each with the CCW and
    CW runs of ``setup`` (a :class:`~dbbcal.workflow.outcomes.SetupOutcome`) overlaid on the
    same fixed radial scale ``limits_um``; legend entries give RE and G per run."""
    panels, colours = _panels(setup, after_label)
    return polar_deviation_figure(panels, nominal_radius_mm, limits_um=limits_um,
                                  label_figures=False, colours=colours, width_in=9.0,
                                  source=f"set-up {setup.name}")


class SetupPolarRenderer:
    """Draws the polar pair of many set-ups on one fixed scale with one figure: the axes,
    rings, titles and legend handles are drawn once as a background, and each page blits
    only its traces and legend labels onto it (the legend is left-aligned, so a label's
    place does not depend on the labels: the same pixels as a full redraw, at a fraction
    of the time)."""

    def __init__(self, limits_um: tuple[float, float], dpi: int = 100) -> None:
        self.limits_um = limits_um
        self.dpi = dpi
        self._fig = None
        self._key = None
        self._background = None

    def _polar(self):
        return [ax for ax in self._fig.axes if ax.name == "polar"]

    def _dynamic(self):
        """The artists of one page: the traces and their legend labels."""
        for ax in self._polar():
            yield from ax.lines[1:]
            yield from ax.get_legend().get_texts()[1:]

    def png(self, setup, after_label: str) -> bytes:
        """The set-up's figure as PNG bytes (palette as
        :func:`~dbbcal.report.figures.figure_png_bytes`)."""
        panels, colours = _panels(setup, after_label)
        # the caption names the bar length; titles are part of the background
        key = (tuple(colours), setup.bar_length_mm, after_label)
        if (self._fig is None or key != self._key
                or not update_polar_figure(self._fig, panels, setup.bar_length_mm)):
            self._fig = setup_polar_figure(setup, setup.bar_length_mm, self.limits_um,
                                           after_label)
            self._key = key
            self._fig.set_dpi(self.dpi)
            labels = [(t, t.get_text()) for ax in self._polar()
                      for t in ax.get_legend().get_texts()[1:]]
            for artist in self._dynamic():
                artist.set_animated(True)
            for t, _ in labels:  # the legend places its (empty) labels, draws the handles
                t.set_text("")
            self._fig.canvas.draw()  # everything but the traces and the labels
            self._background = self._fig.canvas.copy_from_bbox(self._fig.bbox)
            for t, text in labels:
                t.set_text(text)
        for t in (t for t in self._dynamic() if hasattr(t, "set_parse_math")):
            t.set_parse_math("$" not in t.get_text())  # a '$' in a name is text
        canvas = self._fig.canvas
        canvas.restore_region(self._background)
        renderer = canvas.get_renderer()
        for ax in self._polar():
            for line in ax.lines[1:]:
                ax.draw_artist(line)
        for artist in self._dynamic():
            if not isinstance(artist, type(self._polar()[0].lines[0])):
                artist.draw(renderer)
        return canvas_png_bytes(self._fig, line_colours=list(DIRECTION_COLOURS.values()))


@styled
def workspace_figure(ws):
    """The predicted change over the workspace (a
    :class:`~dbbcal.workflow.workspace.WorkspaceChange`): its length and, beside it, its
    length with the mean change over the grid removed (a rigid shift that no ball-bar
    reading sees), both in µm, with the circle centres marked."""
    mag = ws.magnitude_mm * 1e3
    ch = ws.change_mm
    mean = np.nanmean(ch.reshape(-1, 3), axis=0)
    rel = np.linalg.norm(ch - mean, axis=-1) * 1e3
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    fig = _new_figure(9.5, 4.7, left=0.75, right=0.1, top=1.1, wspace=0.3)
    axes = fig.subplots(1, 2)
    # one colour scale for both panels (one colour bar), so that they compare
    finite = np.concatenate([v[np.isfinite(v)] for v in (mag, rel)])
    norm = Normalize(0.0, float(finite.max()) if finite.size and finite.max() > 0 else 1.0)
    levels = np.linspace(norm.vmin, norm.vmax, 13)
    for ax, vals, title in ((axes[0], mag, "change |FK_cal - FK_nom| (µm)"),
                            (axes[1], rel, "change minus its mean\n"
                             f"({', '.join(f'{1e3 * v:+.0f}' for v in mean)} µm)")):
        ax.contourf(ws.u_mm, ws.v_mm, vals, levels=levels, cmap="viridis", norm=norm)
        ax.plot(ws.centres_mm[:, 0], ws.centres_mm[:, 1], "o", ms=3, mfc="white",
                mec="black", mew=0.6)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel(f"{ws.axes[0]} (mm)")
        ax.set_ylabel(f"{ws.axes[1]} (mm)")
        ax.set_title(title)
    fig.colorbar(ScalarMappable(norm=norm, cmap="viridis"), ax=list(axes), label="µm",
                 shrink=0.9)
    fig.suptitle(wrap_text(f"Predicted change of the tool position at {ws.axes[0]}"
                           f"{ws.axes[1]}-plane height {ws.height_mm:g} mm (dots: circle "
                           "centres; one colour scale)", 9.2, STYLE["figure.titlesize"]))
    return fig


@styled
def outcome_bars(names: Sequence[str], before_mm, after_mm, quantity: str, title: str):
    """Per set-up bars of a figure before/after (µm)
    (:func:`~dbbcal.plots.bars.before_after_bars`)."""
    b = np.asarray(before_mm, float) * 1e3
    a = np.asarray(after_mm, float) * 1e3
    return before_after_bars(names, b, a, before_label=f"before, mean {b.mean():.1f} µm",
                             after_label=f"after (predicted), mean {a.mean():.1f} µm",
                             value_label=f"{quantity} (µm)", title=title, turn=90)
