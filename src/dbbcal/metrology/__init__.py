"""Metrology: circle-test data, the DBB instrument, roundness, ISO 230-4/230-2, polar plots.

Independent of the kinematics. Units: mm and radians (files say degrees explicitly).
Modules (each importable on its own):

* :mod:`~dbbcal.metrology.circle_data`: :class:`CircleData`, :class:`CircleMeta`, plane axes;
* :mod:`~dbbcal.metrology.circle_io`: circle CSV read/write (on :mod:`dbbcal.csv_core`);
* :mod:`~dbbcal.metrology.ballbar`: the DBB instrument model and trajectory sampling;
* :mod:`~dbbcal.metrology.circle`: RE, LSC, MZC, MCC, MIC of a profile (fits in
  :mod:`~dbbcal.metrology.circle_lsc` and :mod:`~dbbcal.metrology.circle_minimax`);
* :mod:`~dbbcal.metrology.iso230_4`: G, F, H, G(b);
* :mod:`~dbbcal.metrology.evaluation`: all figures of one profile;
* :mod:`~dbbcal.metrology.interferometer`: positioning range/std and ISO 230-2;
* :mod:`~dbbcal.metrology.polar_plot`: the polar deviation plot (matplotlib, imported lazily).
"""

from __future__ import annotations

from dbbcal.metrology.ballbar import (
    DbbInstrument,
    ReadingOutOfRangeError,
    bar_angle_deg,
    dbb_readings,
    sample_trajectory,
    simulate_dbb_test,
)
from dbbcal.metrology.circle import (
    CircleFit,
    fit_all,
    lsc,
    lsc_equal_spacing,
    mcc,
    mic,
    mzc,
    paper_re,
    profile_to_xy,
    xy_to_profile,
)
from dbbcal.metrology.circle_io import (
    CircleData,
    CircleMeta,
    OpenArcWarning,
    arc_coverage_deg,
    infer_direction,
    plane_axes,
    read_circle_csv,
    write_circle_csv,
)
from dbbcal.metrology.evaluation import CircleEvaluation, evaluate_circle
from dbbcal.metrology.interferometer import (
    Iso230_2Result,
    PositioningData,
    iso230_2,
    paper_range_std,
    read_positioning_csv,
    write_positioning_csv,
)
from dbbcal.metrology.iso230_4 import (
    bidirectional_circular_deviation,
    circular_deviation,
    circular_hysteresis,
    radial_deviation,
)

__all__ = [
    "CircleData",
    "CircleEvaluation",
    "CircleFit",
    "CircleMeta",
    "DbbInstrument",
    "Iso230_2Result",
    "OpenArcWarning",
    "PositioningData",
    "ReadingOutOfRangeError",
    "arc_coverage_deg",
    "bar_angle_deg",
    "bidirectional_circular_deviation",
    "circular_deviation",
    "circular_hysteresis",
    "dbb_readings",
    "evaluate_circle",
    "fit_all",
    "infer_direction",
    "iso230_2",
    "lsc",
    "lsc_equal_spacing",
    "mcc",
    "mic",
    "mzc",
    "paper_range_std",
    "paper_re",
    "plane_axes",
    "profile_to_xy",
    "radial_deviation",
    "read_circle_csv",
    "read_positioning_csv",
    "sample_trajectory",
    "simulate_dbb_test",
    "write_circle_csv",
    "write_positioning_csv",
    "xy_to_profile",
]
