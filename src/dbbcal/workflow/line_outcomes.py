"""Figures of the measured interferometer lines of a campaign: the paper's range and std
and the ISO 230-2 result (:func:`line_figures`; re-exported by
:mod:`dbbcal.workflow.outcomes`)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

from dbbcal.errors import InputError
from dbbcal.metrology.interferometer import (
    Iso230_2Result,
    PositioningData,
    iso230_2,
    paper_range_std,
)
from dbbcal.reprs import compact_repr

__all__ = ["LineFigures", "line_figures"]


@dataclass
class LineFigures:
    """Figures of one measured interferometer line (mm): the paper's range and std (ddof
    = 1) of every reading, the ISO 230-2 result (None with the reason when the data do not
    allow it), and the data for the figure."""

    __repr__ = compact_repr

    name: str
    range_mm: float
    std_mm: float
    iso230_2: Iso230_2Result | None
    iso_note: str
    data: PositioningData


def line_figures(campaign) -> list[LineFigures]:
    """:class:`LineFigures` of every line of ``campaign`` (measured data only)."""
    out = []
    for ln in campaign.lines:
        rng_mm, std_mm = paper_range_std(ln.data)
        iso, note = None, ""
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                iso = iso230_2(ln.data)
        except InputError as exc:
            note = str(exc)
        out.append(LineFigures(ln.name, rng_mm, std_mm, iso, note, ln.data))
    return out
