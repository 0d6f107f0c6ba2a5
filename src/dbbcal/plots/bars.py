"""Bars of one figure per item before and after (µm): the report's per-plane, per-circle
and per-set-up charts.

Up to :data:`COLUMNS_UP_TO` items stand side by side with their names under them (turned
when they would crowd); more are drawn as rows, one name per row down the left, so every
bar keeps a readable label (60 circles side by side left each turned name over its
neighbours at the report's width). The means are dashed lines; the legend is below the
axes, off every bar.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from dbbcal.plots.style import AFTER_COLOUR, BEFORE_COLOUR, MIN_TEXT_PT, _new_figure, legend_below

__all__ = ["COLUMNS_UP_TO", "ROW_IN", "before_after_bars"]

COLUMNS_UP_TO = 30
"""Most items drawn as columns; more are drawn as rows."""
ROW_IN = 0.22
"""Height of one row, in (22 px at the report's 100 dpi: room for a name of 12.5 px)."""


def before_after_bars(names: Sequence[str], before_um, after_um=None, *, before_label: str,
                      after_label: str = "", value_label: str, title: str,
                      width_in: float = 9.5, turn: int = 60):
    """The bars of ``before_um`` (n,) and ``after_um`` (n,) or None, µm, named ``names``;
    ``value_label`` the value axis' label, ``turn`` the angle of the names under columns
    when there are more than 10 (deg). Returns the figure (one data axes)."""
    labels = list(names)
    n = len(labels)
    before = np.asarray(before_um, float)
    after = None if after_um is None else np.asarray(after_um, float)
    rows = n > COLUMNS_UP_TO
    if rows:
        longest = max((len(s) for s in labels), default=1)
        fig = _new_figure(width_in, n * ROW_IN + 1.6, left=0.35 + 0.085 * longest,
                          bottom=1.15, top=0.5)
    else:
        fig = _new_figure(width_in, 4.6 if turn != 90 else 3.8,
                          bottom=(1.25 if turn != 90 else 1.6) if n > 10 else 0.9)
    ax = fig.subplots()
    x = np.arange(n)
    w = 0.4 if after is not None else 0.7
    offset = w / 2 if after is not None else 0.0
    draw, mean_line = (ax.barh, ax.axvline) if rows else (ax.bar, ax.axhline)
    draw(x - offset, before, w, color=BEFORE_COLOUR, label=before_label)
    mean_line(before.mean(), color=BEFORE_COLOUR, ls="--", lw=1)
    if after is not None:
        draw(x + offset, after, w, color=AFTER_COLOUR, label=after_label)
        mean_line(after.mean(), color=AFTER_COLOUR, ls="--", lw=1)
    if rows:
        ax.set_yticks(x, labels, fontsize=MIN_TEXT_PT)
        ax.set_ylim(n - 0.5, -0.5)                     # the first item at the top
        ax.set_xlabel(value_label)
        ax.grid(True, axis="x", alpha=0.3)
    else:
        ax.set_xticks(x, labels, rotation=turn if n > 10 else 0, fontsize=MIN_TEXT_PT)
        ax.set_ylabel(value_label)
        ax.grid(True, axis="y", alpha=0.3)
    ax.set_title(title)
    legend_below(fig, ax, ncol=2)
    return fig
