"""Polar deviation plot: files are written, decode, carry the values, and bad input fails."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import matplotlib.image as mpimg
import numpy as np
import pytest

from dbbcal.errors import InputError
from dbbcal.metrology.polar_plot import PolarTrace, legend_label, plot_polar_deviation

T = np.linspace(0, 2 * np.pi, 720, endpoint=False)
CW = PolarTrace(T[::-1], 150 + 0.01 * np.cos(2 * T[::-1]), "CW")
CCW = PolarTrace(T, 150 + 0.004 * np.cos(3 * T) + 0.002, "CCW")


def test_png_is_written_and_decodes(tmp_path):
    p = plot_polar_deviation(tmp_path / "polar.png", [CW, CCW], 150.0)
    img = mpimg.imread(p)
    assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 300
    # not a blank canvas: the traces put colour on it
    assert np.ptp(img[..., :3]) > 0.5


def test_svg_is_valid_xml_with_the_values_in_the_legend(tmp_path):
    before = PolarTrace(T, 150 + 0.02 * np.cos(2 * T), "before")
    after = PolarTrace(T, 150 + 0.005 * np.cos(2 * T), "after")
    p = plot_polar_deviation(tmp_path / "polar.svg", [before, after], 150.0, title="P01")
    root = ET.parse(p).getroot()
    assert root.tag.endswith("svg")
    text = p.read_text()
    assert "before: RE 40.0 µm, G 40.0 µm" in text
    assert "after: RE 10.0 µm, G 10.0 µm" in text


def test_legend_label_values():
    # RE = max - min about the nominal centre; G about the LSC centre removes the offset
    e = 0.01
    t = np.linspace(0, 2 * np.pi, 360, endpoint=False)
    x, y = 150 * np.cos(t) + e, 150 * np.sin(t)
    tr = PolarTrace(np.arctan2(y, x), np.hypot(x, y), "offset")
    assert legend_label(tr) == "offset: RE 20.0 µm, G 0.0 µm"


@pytest.mark.parametrize(
    ("name", "traces", "nominal", "match"),
    [
        ("p.jpg", [CW], 150.0, "use .png or .svg"),
        ("p.png", [], 150.0, "nothing to plot"),
        ("p.png", [CW], -1.0, "must be positive"),
        ("p.png", [PolarTrace(T, T[:-1])], 150.0, "one length"),
        ("p.png", [PolarTrace(T, np.full(T.size, np.nan))], 150.0, "non-finite"),
    ],
)
def test_bad_input_fails_and_writes_nothing(tmp_path, name, traces, nominal, match):
    with pytest.raises(InputError, match=match):
        plot_polar_deviation(tmp_path / name, traces, nominal)
    assert not (tmp_path / name).exists()


def test_existing_file_needs_force(tmp_path):
    p = tmp_path / "p.png"
    p.write_bytes(b"user file")
    with pytest.raises(InputError, match="already exists"):
        plot_polar_deviation(p, [CW], 150.0)
    assert p.read_bytes() == b"user file"
    plot_polar_deviation(p, [CW], 150.0, force=True)
    assert mpimg.imread(p).ndim == 3


@pytest.mark.parametrize("panels", [1, 2])
def test_a_set_up_of_many_circles_still_gets_square_panels(panels):
    """A designed campaign's set-up holds many circles: their legend is taller than the
    figure's height budget, which gave a negative axes height (ValueError from
    matplotlib, a traceback of `dbbcal calibrate` on the user guide's IRB 120)."""
    from dbbcal.metrology.polar_plot import MIN_SIDE_IN, polar_deviation_figure

    traces = [PolarTrace(T, 150 + 0.001 * k * np.cos(2 * T), f"circle {k}") for k in range(16)]
    fig = polar_deviation_figure([(f"panel {p}", traces) for p in range(panels)], 150.0)
    w, h = fig.get_size_inches()
    for ax in fig.axes:
        if ax.name != "polar":
            continue
        box = ax.get_position()
        assert box.width * w == pytest.approx(box.height * h)       # square
        assert box.height * h >= MIN_SIDE_IN - 1e-9 and box.y0 >= 0
