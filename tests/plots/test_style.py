"""The report's style fixes axes titles at the top of their axes (no automatic placement):
in every standard figure a title then still clears every tick label and axis label."""

from __future__ import annotations

import numpy as np
import pytest

from dbbcal.report import figures as F

R = np.random.default_rng(4)
FIGURES = {
    "map": lambda: F.roundness_map(np.c_[np.linspace(-200, 200, 8).repeat(2),
                                         np.tile([500.0, 600.0], 8)],
                                   R.uniform(0.2, 0.3, 16), R.uniform(0.1, 0.2, 16),
                                   [f"P{i}" for i in range(16)]),
    "identifiability": lambda: F.identifiability_figure(
        [f"p{i}" for i in range(12)], [i % 2 == 0 for i in range(12)],
        np.logspace(2, -14, 12), 1e-8),
    "convergence": lambda: F.convergence_figure([1.0, 0.3, 0.1], [True, False, True]),
    "histogram": lambda: F.residual_histogram(R.normal(0, 0.05, 500), R.normal(0, 0.02, 500)),
    "interferometer": lambda: F.interferometer_figure(
        np.repeat(np.linspace(-100, 100, 5), 4), R.normal(0, 0.01, 20), np.tile([1, -1], 10)),
    "bars": lambda: F.plane_bars([f"P{i:02d}" for i in range(20)], R.uniform(0.2, 0.3, 20),
                                 R.uniform(0.1, 0.2, 20)),
}


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_titles_clear_their_axes_texts(name):
    fig = FIGURES[name]()
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    titled = [ax for ax in fig.axes if ax.get_title()]
    assert titled and all(ax.title.get_position()[1] == 1.0 for ax in titled)
    for ax in titled:
        title = ax.title.get_window_extent(r)
        others = [t for t in (*ax.get_xticklabels(), *ax.get_yticklabels(),
                              ax.xaxis.label, ax.yaxis.label) if t.get_visible()
                  and t.get_text()]
        assert others
        for t in others:
            assert not title.overlaps(t.get_window_extent(r)), (name, t.get_text())
