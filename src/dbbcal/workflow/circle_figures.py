"""The figures of one circle-test file (what ``dbbcal circle evaluate`` prints): the
paper's RE, the LSC / MZC / MCC / MIC circles and ISO 230-4 G and F
(:func:`dbbcal.metrology.evaluation.evaluate_circle`), the diagnostics (harmonics, joint
reversals: :func:`dbbcal.metrology.diagnostics.diagnose`), the ranked list of what each
error source contributes (:mod:`dbbcal.workflow.circle_diagnostics`; the joint-level
items need the joints of the samples and, to map them to the bar, the robot) and, with the
opposite-direction run of the same circle, the ISO 230-4 hysteresis H, bidirectional G(b)
and the set-up's ranked list from both runs.

Lengths mm, angles rad (files in degrees, docs/formats.md).
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass

import numpy as np

from dbbcal.errors import InputError
from dbbcal.metrology.circle_data import CircleData
from dbbcal.metrology.circle_io import check_same_circle, infer_direction, read_circle_csv
from dbbcal.metrology.diagnostics import CircleDiagnostics, diagnose
from dbbcal.metrology.effect_ranking import EffectRanking
from dbbcal.metrology.evaluation import CircleEvaluation, evaluate_circle
from dbbcal.metrology.iso230_4 import bidirectional_circular_deviation, circular_hysteresis
from dbbcal.workflow.circle_diagnostics import rank_runs, run_signals

__all__ = ["CircleFigures", "circle_figures", "direction", "file_bar_length",
           "read_circle_pair", "trace_label"]


def file_bar_length(path: str | os.PathLike) -> float:
    """The nominal bar length of a circle CSV's ``# nominal_length_mm`` line (mm);
    :class:`~dbbcal.errors.InputError` when it has none. The file's warnings are left to
    :func:`read_circle_pair`, which reads it again."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        head = read_circle_csv(path, range_mm=None)
    length_mm = head.meta.nominal_length_mm if head.meta is not None else None
    if length_mm is None:
        raise InputError(f"{path}: no '# nominal_length_mm' line; give the bar length "
                         "with --length MM.")
    return length_mm


def direction(data) -> str:
    """Direction of a run from its samples in recorded order (``cw`` or ``ccw``)."""
    return infer_direction(data.angle_deg)


def trace_label(data) -> str:
    """``"<name> CCW"`` (or CW) of a run, for a plot legend."""
    name = data.meta.name if data.meta and data.meta.name else ""
    return f"{name} {direction(data).upper()}".strip()


def read_circle_pair(path, reverse_path, length_mm: float, range_mm: float,
                     centre_mm) -> tuple[CircleData, CircleData | None, list[str]]:
    """Read a circle CSV and (or None) its opposite-direction run; returns both
    :class:`~dbbcal.metrology.circle_io.CircleData` and the notes: the readers' warnings
    (an open arc, an ignored column), a file length that ``length_mm`` overrides,
    position data without a centre."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        data = read_circle_csv(path, range_mm=range_mm)
        other = None if reverse_path is None else read_circle_csv(reverse_path,
                                                                  range_mm=range_mm)
    notes = [str(w.message) for w in caught]
    for d in (data, other):
        if d is None:
            continue
        meta_len = d.meta.nominal_length_mm if d.meta is not None else None
        if d.deviation_mm is not None and meta_len is not None and meta_len != length_mm:
            notes.append(
                f"{d.source}: the file says nominal_length_mm {meta_len:g} but --length is "
                f"{length_mm:g}; radii use --length."
            )
        if d.deviation_mm is None and centre_mm is None and d.meta is None:
            notes.append(
                f"{d.source}: position data without a centre (no --centre and no "
                "'# centre_mm' line): radii are taken about the origin."
            )
    return data, other, notes


@dataclass(frozen=True)
class CircleFigures:
    """The figures of a run (and its reverse): ``evaluation`` (a
    :class:`~dbbcal.metrology.evaluation.CircleEvaluation`), ``diagnostics`` (a
    :class:`~dbbcal.metrology.diagnostics.Diagnostics`), the profile ``traces``
    ``[(angle_rad, radius_mm, label)]`` for the polar plot, and with a reverse run
    ``bidirectional``: ``H_mm``, ``G_b_mm``, ``G_b_mzc_mm``, ``reverse`` (its
    evaluation), ``reverse_diagnostics``, ``reverse_source``."""

    data: CircleData
    other: CircleData | None
    length_mm: float
    evaluation: CircleEvaluation
    diagnostics: CircleDiagnostics
    traces: list
    bidirectional: dict | None = None
    ranking: EffectRanking | None = None
    """:class:`~dbbcal.metrology.effect_ranking.EffectRanking` of the run."""
    setup_ranking: EffectRanking | None = None
    """The same of both runs together (with a reverse run), or None."""

    def to_json_dict(self, notes: list[str]) -> dict:
        """The JSON of ``dbbcal circle evaluate --json`` (keys: docs/formats.md)."""
        data, other, bidir = self.data, self.other, self.bidirectional
        out = self.evaluation.to_dict()
        out["diagnostics"] = self.diagnostics.to_dict()
        if self.ranking is not None:
            out["diagnostics"]["ranked"] = self.ranking.to_dict()
        out["source"] = data.source
        out["direction"] = direction(data)
        out["coverage_deg"] = data.coverage_deg()
        out["warnings"] = notes
        if bidir is not None:
            out["iso230_4"]["H_mm"] = bidir["H_mm"]
            out["iso230_4"]["G_b_mm"] = bidir["G_b_mm"]
            out["iso230_4"]["G_b_mzc_mm"] = bidir["G_b_mzc_mm"]
            out["reverse"] = bidir["reverse"].to_dict()
            out["reverse"]["diagnostics"] = bidir["reverse_diagnostics"].to_dict()
            if bidir.get("reverse_ranking") is not None:
                out["reverse"]["diagnostics"]["ranked"] = bidir["reverse_ranking"].to_dict()
            if self.setup_ranking is not None:
                out["setup_diagnostics"] = {"ranked": self.setup_ranking.to_dict()}
            out["reverse"]["source"] = bidir["reverse_source"]
            out["reverse"]["direction"] = direction(other)
        return out


def _ranking(data, t, r, length_mm, robot, harmonics, others=()):
    """The ranked list of ``data`` (and of ``others`` with it: one set-up)."""
    def signals(d, tt, rr):
        q = None if d.joints_deg is None else np.radians(d.joints_deg)
        plane = d.meta.plane if d.meta is not None else "xy"
        name = d.meta.name if d.meta is not None and d.meta.name else str(d.source)
        return run_signals(tt, rr, length_mm, time_s=d.time_s, joints_rad=q, model=robot,
                           plane=plane, name=name)

    runs = [signals(data, t, r)] + [signals(*o) for o in others]
    return rank_runs(runs, orders=harmonics, source=str(data.source))


def circle_figures(data, other, length_mm: float, centre_mm=None, *, robot=None,
                   harmonics: int | None = None) -> CircleFigures:
    """Evaluate ``data`` (and ``other``, the opposite-direction run of the same circle,
    or None) at bar length ``length_mm`` about ``centre_mm`` (position data; None: the
    file's centre). ``robot``: the robot model that maps the joints of the samples to the
    bar (the joint-level diagnostics); ``harmonics``: the harmonic order (None: what the
    arc determines). :class:`~dbbcal.errors.InputError` when ``other`` is not the same
    circle or runs in the same direction, or the data do not determine ``harmonics``."""
    t, r = data.profile(nominal_length_mm=length_mm, centre_mm=centre_mm)
    result = evaluate_circle(t, r, length_mm)
    traces = [(t, r, trace_label(data))]
    bidir = None
    setup_ranking = None
    if other is not None:
        check_same_circle(data, other)
        t2, r2 = other.profile(nominal_length_mm=length_mm, centre_mm=centre_mm)
        if direction(data) == direction(other):
            raise InputError(
                f"{other.source}: --reverse must be the opposite-direction run, but both "
                f"files run {direction(data)}. Pass the other direction's file."
            )
        bidir = {
            "H_mm": circular_hysteresis(t, r, t2, r2),
            "G_b_mm": bidirectional_circular_deviation(t, r, t2, r2),
            "G_b_mzc_mm": bidirectional_circular_deviation(t, r, t2, r2, centre="mzc"),
            "reverse": evaluate_circle(t2, r2, length_mm),
            "reverse_diagnostics": diagnose(t2, r2, length_mm, joints_deg=other.joints_deg,
                                            orders=harmonics, source=str(other.source)),
            "reverse_ranking": _ranking(other, t2, r2, length_mm, robot, harmonics),
            "reverse_source": other.source,
        }
        setup_ranking = _ranking(data, t, r, length_mm, robot, harmonics,
                                 [(other, t2, r2)])
        traces.append((t2, r2, trace_label(other)))
    diag = diagnose(t, r, length_mm, joints_deg=data.joints_deg, orders=harmonics,
                    source=str(data.source))
    return CircleFigures(data, other, length_mm, result, diag, traces, bidir,
                         _ranking(data, t, r, length_mm, robot, harmonics), setup_ranking)
