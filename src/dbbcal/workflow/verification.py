"""Verification of a calibration from measurements: circle tests and interferometer runs
before and after compensation and their figures (rendered by
:func:`dbbcal.report.verification.write_verification_report`).

Inputs are the files a cell produces: circle CSVs (docs/formats.md), interferometer CSVs
(:mod:`dbbcal.metrology.interferometer` format) or campaign TOML files (whose circles and
``[[line]]`` tables are expanded). The kind of a CSV is recognised from its header row
(``angle_deg`` -> circle test, ``target_mm`` -> interferometer).

Figures computed (mm): per circle the paper's roundness error RE (max - min radius about
the nominal centre), ISO 230-4 G (about the LSC centre) and F_max/F_min; over all circles
the mean and sample std (ddof = 1) of RE, and its signed change ``change_pct = 100
(mean_after - mean_before) / mean_before`` (negative: the error fell; the older
``improvement_pct``, the same with the opposite sign, is kept for one release); per
interferometer axis the paper's range and std of the deviations (ddof = 1) and, when every
target has at least two runs in both directions, the ISO 230-2 figures; per ISO 9283 pose
file the pose accuracy AP and repeatability RP of every pose. What got worse is judged by
the verdict (:mod:`dbbcal.workflow.verdict`, :func:`~dbbcal.workflow.judged.
measured_classes`): one warning per class (circles' RE or G, the spread of RE, a line's
range or std, the poses' AP or RP) that got worse.
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dbbcal.campaign import read_campaign
from dbbcal.csv_core import read_head
from dbbcal.errors import InputError
from dbbcal.metrology.circle_io import read_circle_csv
from dbbcal.metrology.evaluation import evaluate_circle
from dbbcal.metrology.interferometer import (
    PositioningData,
    iso230_2,
    paper_range_std,
    read_positioning_csv,
)
from dbbcal.progress import Progress, track
from dbbcal.reprs import compact_repr
from dbbcal.workflow.judged import measured_classes
from dbbcal.workflow.pose_verification import pose_figures, read_pose_input
from dbbcal.workflow.verdict import change_pct, judge_classes

__all__ = [
    "CircleInput",
    "LineInput",
    "VerificationInputs",
    "evaluate_verification",
    "finite_positive",
    "load_inputs",
    "sniff_csv_kind",
]


@dataclass
class CircleInput:
    """One circle test: name, profile about the nominal centre, centre, source file."""

    __repr__ = compact_repr

    name: str
    angle_rad: np.ndarray
    radius_mm: np.ndarray
    nominal_length_mm: float
    centre_mm: np.ndarray | None
    source: str
    plane: str | None = None
    """The circle's plane when its file or campaign says it (None: not stated)."""


@dataclass
class LineInput:
    """One interferometer axis: name and its positioning data."""

    __repr__ = compact_repr

    name: str
    data: PositioningData
    source: str


@dataclass
class VerificationInputs:
    circles: list[CircleInput] = field(default_factory=list)
    lines: list[LineInput] = field(default_factory=list)
    poses: list = field(default_factory=list)
    """:class:`~dbbcal.workflow.pose_verification.PoseInput` per ISO 9283 pose file."""
    warnings: list[str] = field(default_factory=list)

    def __repr__(self) -> str:
        return (f"VerificationInputs({len(self.circles)} circle(s), {len(self.lines)} "
                f"line(s), {len(self.poses)} pose file(s))")


def sniff_csv_kind(path: str | os.PathLike) -> str:
    """``"circle"``, ``"interferometer"`` or ``"poses"`` (an ISO 9283 pose CSV) from the
    header row of a CSV (InputError if none)."""
    head = read_head(path, "CSV file", "angle_deg,deviation_mm")
    if "angle_deg" in head.header:
        return "circle"
    if "target_mm" in head.header:
        return "interferometer"
    if "x_cmd_mm" in head.header:
        return "poses"
    raise InputError(
        f"{head.where()}: header row {','.join(head.header)!r} is neither a circle test "
        "(needs an angle_deg column), an interferometer run (needs target_mm, "
        "measured_mm, direction, run) nor an ISO 9283 pose file (pose, cycle, x_cmd_mm, "
        "...); see docs/formats.md for the formats."
    )


def _circle_from_csv(path: Path, length_mm: float | None, range_mm: float | None,
                     name: str | None = None, centre=None,
                     notes: list[str] | None = None) -> CircleInput:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        data = read_circle_csv(path, range_mm=range_mm)
    if notes is not None:
        notes.extend(str(w.message) for w in caught)
    meta = data.meta
    L = length_mm if length_mm is not None else (meta.nominal_length_mm if meta else None)
    if L is None:
        raise InputError(f"{path}: the nominal bar length is unknown; pass --length MM or add "
                         "a '# nominal_length_mm: 150' line to the file.")
    c = centre if centre is not None else (meta.centre_mm if meta is not None else None)
    t, r = data.profile(nominal_length_mm=L, centre_mm=c)
    nm = name or (meta.name if meta is not None and meta.name else path.stem)
    plane = meta.plane if meta is not None and "plane" in meta.written else None
    return CircleInput(nm, t, r, float(L), None if c is None else np.asarray(c, float),
                       str(path), plane)


def _from_campaign(path: Path, range_mm: float | None, out: VerificationInputs,
                   allow_outside_data: bool = False) -> None:
    camp = read_campaign(path, resolve=False, range_mm=range_mm,
                         allow_outside_data=allow_outside_data)
    for circ in camp.circles:
        L = circ.length(camp.bar_length_mm)  # the circle's own bar, else the campaign's
        t, r = circ.data.profile(nominal_length_mm=L, centre_mm=circ.centre_mm,
                                 plane=circ.plane)
        out.circles.append(CircleInput(circ.name, t, r, L, np.asarray(circ.centre_mm, float),
                                       circ.data.source, circ.plane))
    for line in camp.lines:
        out.lines.append(LineInput(line.name, line.data, line.data.source))


def load_inputs(paths: list[str | os.PathLike], length_mm: float | None = None,
                range_mm: float | None = 1.0,
                allow_outside_data: bool = False) -> VerificationInputs:
    """Read circle CSVs, interferometer CSVs, ISO 9283 pose CSVs and campaign TOMLs into
    one set of inputs.

    ``length_mm`` overrides the bar length of circle CSVs (campaigns carry their own).
    """
    out = VerificationInputs()
    for raw in paths:
        p = Path(raw)
        if p.suffix.lower() == ".toml":
            if not p.exists():
                raise InputError(f"{p}: no such campaign file; check the path.")
            _from_campaign(p, range_mm, out, allow_outside_data)
            continue
        kind = sniff_csv_kind(p)
        if kind == "circle":
            out.circles.append(_circle_from_csv(p, length_mm, range_mm, notes=out.warnings))
        elif kind == "poses":
            out.poses.append(read_pose_input(p))
        else:
            out.lines.append(LineInput(p.stem, read_positioning_csv(p), str(p)))
    names = [c.name for c in out.circles]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"circle name {dup[0]!r} appears more than once in the inputs "
                         f"({', '.join(c.source for c in out.circles if c.name == dup[0])}); "
                         "give each circle test its own name ('# name: ...' line) or file name")
    return out


def _circle_figures(c: CircleInput) -> dict:
    ev = evaluate_circle(c.angle_rad, c.radius_mm, c.nominal_length_mm)
    return {"re_mm": ev.re_mm, "G_mm": ev.G_lsc_mm, "F_max_mm": ev.F_max_mm,
            "F_min_mm": ev.F_min_mm, "samples": ev.samples}


def _line_figures(line: LineInput) -> dict:
    rng_mm, std_mm = paper_range_std(line.data)
    out = {"range_mm": rng_mm, "std_mm": std_mm, "iso230_2": None, "iso230_2_note": ""}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            out["iso230_2"] = iso230_2(line.data).to_dict()
    except InputError as exc:
        out["iso230_2_note"] = str(exc)
    return out


def _pair(after: list, before: list, what: str) -> list[tuple[object, object | None]]:
    if not before:
        return [(a, None) for a in after]
    bmap = {b.name: b for b in before}
    if all(a.name in bmap for a in after):
        return _same_tests([(a, bmap[a.name]) for a in after], what)
    if len(before) == len(after):
        return _same_tests(list(zip(after, before, strict=True)), what)
    missing = [a.name for a in after if a.name not in bmap]
    raise InputError(f"{what} {missing[0]!r} has no 'before' measurement of the same name and "
                     f"the numbers differ ({len(after)} after, {len(before)} before); give "
                     "--before files with the same names (or in the same order)")


def _same_tests(pairs: list, what: str) -> list:
    """``pairs`` unchanged, or InputError naming the first pair that is not the same
    circle test (nominal centre within 0.1 mm: both runs command the same circle, so their
    nominal centres agree to the digits written; the same bar length; the same plane where
    both files say it)."""
    for a, b in pairs:
        if what != "circle":
            continue
        if abs(a.nominal_length_mm - b.nominal_length_mm) > 1e-9:
            raise InputError(f"circle {a.name!r} ({a.source}) has bar length "
                             f"{a.nominal_length_mm:g} mm but its 'before' {b.name!r} "
                             f"({b.source}) {b.nominal_length_mm:g} mm: not the same test")
        if a.plane is not None and b.plane is not None and a.plane != b.plane:
            raise InputError(f"circle {a.name!r} ({a.source}) lies in the {a.plane} plane but "
                             f"its 'before' {b.name!r} ({b.source}) in the {b.plane} plane: "
                             "not the same test; give the 'before' files of the same circles")
        if (a.centre_mm is not None and b.centre_mm is not None
                and float(np.abs(a.centre_mm - b.centre_mm).max()) > 0.1):
            raise InputError(f"circle {a.name!r} ({a.source}) is centred at "
                             f"{a.centre_mm.tolist()} mm but its 'before' {b.name!r} "
                             f"({b.source}) at {b.centre_mm.tolist()} mm: not the same circle; "
                             "give the 'before' files of the same circles")
    return pairs


def improvement_pct(before: float, after: float) -> float | None:
    """Deprecated: ``100 (before - after) / before`` (positive: the error fell), or None
    when ``before`` is 0; use :func:`~dbbcal.workflow.verdict.change_pct` (the opposite
    sign), which every output now reports."""
    pct = change_pct(before, after)
    return None if pct is None else -pct


def evaluate_verification(after: VerificationInputs, before: VerificationInputs | None = None,
                          progress: Progress | None = None) -> dict:
    """The verification figures (JSON-ready) of ``after``, compared with ``before``.

    Keys: ``circles`` [{name, source, centre_mm, re_after_mm, G_after_mm, F_max_after_mm,
    F_min_after_mm, and the same with ``_before_`` when given, with the circle's
    ``improvement_pct`` of RE}], ``summary`` (as the demo's:
    ``re_mean_after_mm``, ``re_std_after_mm``, and with before data ``re_mean_before_mm``,
    ``re_std_before_mm``, ``improvement_pct``), ``interferometer`` {axis: {range_after_mm,
    std_after_mm, [range_before_mm, std_before_mm], iso230_2_after, [iso230_2_before]}}.

    ``progress``: an optional :data:`dbbcal.progress.Progress`, a step per circle.
    """
    before = before or VerificationInputs()
    circle_pairs = _pair(after.circles, before.circles, "circle")
    line_pairs = _pair(after.lines, before.lines, "interferometer axis")
    circles = []
    for a, b in track(circle_pairs, "evaluating circles", progress):
        fa = _circle_figures(a)
        row = {"name": a.name, "source": a.source,
               "centre_mm": None if a.centre_mm is None else [float(v) for v in a.centre_mm],
               "samples": fa["samples"]}
        for k in ("re", "G", "F_max", "F_min"):
            row[f"{k}_after_mm"] = fa[f"{k}_mm"]
        if b is not None:
            fb = _circle_figures(b)
            row["before_source"] = b.source
            for k in ("re", "G", "F_max", "F_min"):
                row[f"{k}_before_mm"] = fb[f"{k}_mm"]
            row["change_pct"] = change_pct(fb["re_mm"], fa["re_mm"])
            row["improvement_pct"] = improvement_pct(fb["re_mm"], fa["re_mm"])  # deprecated
        circles.append(row)
    summary: dict = {}
    if circles:
        ra = np.array([c["re_after_mm"] for c in circles])
        summary["re_mean_after_mm"] = float(ra.mean())
        summary["re_std_after_mm"] = float(ra.std(ddof=1)) if ra.size > 1 else 0.0
        if before.circles:
            rb = np.array([c["re_before_mm"] for c in circles])
            summary["re_mean_before_mm"] = float(rb.mean())
            summary["re_std_before_mm"] = float(rb.std(ddof=1)) if rb.size > 1 else 0.0
            summary["change_pct"] = change_pct(rb.mean(), ra.mean())
            summary["re_std_change_pct"] = change_pct(summary["re_std_before_mm"],
                                                      summary["re_std_after_mm"])
            summary["improvement_pct"] = improvement_pct(rb.mean(), ra.mean())  # deprecated
    lines = {}
    for a, b in line_pairs:
        fa = _line_figures(a)
        entry = {"source": a.source, "range_after_mm": fa["range_mm"],
                 "std_after_mm": fa["std_mm"], "iso230_2_after": fa["iso230_2"]}
        if fa["iso230_2_note"]:
            entry["iso230_2_after_note"] = fa["iso230_2_note"]
        if b is not None:
            fb = _line_figures(b)
            entry.update({"before_source": b.source, "range_before_mm": fb["range_mm"],
                          "std_before_mm": fb["std_mm"], "iso230_2_before": fb["iso230_2"],
                          "range_change_pct": change_pct(fb["range_mm"], fa["range_mm"]),
                          "std_change_pct": change_pct(fb["std_mm"], fa["std_mm"])})
        lines[a.name] = entry
    out = {"circles": circles, "summary": summary, "interferometer": lines,
           "poses": pose_figures(after.poses, before.poses),
           "warnings": list(after.warnings) + list(before.warnings)}
    verdict = judge_classes(measured_classes(out))
    out["judged"] = [c.to_json_dict() for c in verdict.classes]
    out["warnings"] += list(verdict.warnings)
    return out


def finite_positive(value: float | None, option: str) -> None:
    """InputError unless ``value`` (a command-line option in mm) is None or a positive
    finite number."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise InputError(f"{option} {value!r}: must be a positive number of mm")
