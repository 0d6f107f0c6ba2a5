"""Per-circle and per-set-up outcomes of a calibration: every figure the report shows,
computed here so that the report only renders them.

What "before" and "after" mean:

* **residuals**: measured minus predicted readings, mm; *before* with the nominal robot
  and the nominal set-up (centre balls as written in the campaign), *after* with the
  calibrated robot and the identified set-up;
* **per-circle profiles**: *before* is the measured profile (bar length + reading, or the
  measured position, about the nominal centre); *after* is the profile **predicted** for a
  re-measurement with compensated joint commands on the circle about the identified centre
  ball: the bar length plus the residual after plus the servo's lags (a nuisance that
  compensating leaves, :func:`_uncompensated`); for position data ``commanded point +
  residual after`` about the nominal centre.
* **held out**: where a cross-validation supplies, for a circle, the residuals predicted
  by the model of the fold that did *not* use that circle (:class:`HeldOutPrediction`),
  the 'after' profile is built from those instead, and ``after_source`` says so. Without
  one it is the in-sample prediction (the model saw that circle), labelled as such.

Figures per run (:class:`RunFigures`): RE = max - min radius about the nominal centre (the
paper's figure, it includes the eccentricity of a centre-ball set-up error); ISO 230-4 G
about the least-squares centre (eccentricity removed); F_max / F_min = radial deviation
extremes about the nominal centre; per set-up (CCW + CW) the hysteresis H.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from dbbcal.errors import InputError
from dbbcal.identification.blocks import blocks_from_campaign
from dbbcal.identification.families.extension import FamilyExtension
from dbbcal.identification.identify import campaign_extensions
from dbbcal.identification.observations import ObservationModel
from dbbcal.identification.pose_block import station_placements
from dbbcal.metrology.circle import lsc
from dbbcal.metrology.circle_io import CONDITION_KEYS, arc_coverage_deg, plane_axes
from dbbcal.metrology.diagnostics import CircleDiagnostics, diagnose
from dbbcal.metrology.iso230_4 import circular_hysteresis, radial_deviation
from dbbcal.reprs import compact_repr
from dbbcal.workflow.line_outcomes import LineFigures, line_figures
from dbbcal.workflow.pose_outcomes import point_offsets

__all__ = [
    "CircleOutcome",
    "HeldOutPrediction",
    "LineFigures",
    "RunFigures",
    "SetupOutcome",
    "after_profile",
    "circle_outcomes",
    "convergence_series",
    "group_setups",
    "held_out_predictions",
    "identified_setup",
    "line_figures",
    "param_table",
    "run_figures",
]

AFTER_IN_SAMPLE = "predicted, in-sample (the model was fitted to this circle)"


@dataclass(frozen=True)
class HeldOutPrediction:
    """A cross-validated 'after' for one circle.

    ``residual_mm`` (rows,) are the circle's residuals (measured minus predicted, mm,
    unweighted, the block layout of the observation model) under the robot identified by
    the fold ``fold`` that held this circle out (its own set-up, e.g. the centre ball,
    re-fitted with that robot held fixed).
    """

    residual_mm: np.ndarray
    fold: str = ""


def held_out_predictions(result) -> dict[str, HeldOutPrediction]:
    """The held-out predictions a calibration result carries: its ``held_out`` attribute
    (``{circle name: HeldOutPrediction}``, or name -> residual array); {} when it has none."""
    raw = getattr(result, "held_out", None) or {}
    out = {}
    for name, v in dict(raw).items():
        out[str(name)] = (v if isinstance(v, HeldOutPrediction)
                          else HeldOutPrediction(np.asarray(v, dtype=float)))
    return out


@dataclass(frozen=True)
class RunFigures:
    """Figures of one run's profile (mm): paper RE, ISO 230-4 G (LSC centre), F_max, F_min,
    and the diagnostics (:class:`~dbbcal.metrology.diagnostics.CircleDiagnostics`)."""

    __repr__ = compact_repr

    re_mm: float
    G_mm: float
    F_max_mm: float
    F_min_mm: float
    diagnostics: CircleDiagnostics | None = None

    def to_json_dict(self) -> dict:
        return {"re_mm": self.re_mm, "G_mm": self.G_mm, "F_max_mm": self.F_max_mm,
                "F_min_mm": self.F_min_mm,
                "diagnostics": None if self.diagnostics is None
                else self.diagnostics.to_dict()}


def run_figures(angle_rad, radius_mm, nominal_radius_mm: float, joints_deg=None
                ) -> RunFigures:
    """RE, G, F and diagnostics of one profile (time order), mm."""
    t = np.asarray(angle_rad, float)
    r = np.asarray(radius_mm, float)
    fmax, fmin = radial_deviation(r, nominal_radius_mm)
    try:
        diag = diagnose(t, r, nominal_radius_mm, joints_deg=joints_deg)
    except Exception as exc:  # too few samples for the orders: figures without diagnostics

        if not isinstance(exc, InputError):
            raise
        diag = None
    return RunFigures(float(r.max() - r.min()), float(lsc(t, r).roundness_mm), fmax, fmin,
                      diag)


@dataclass
class CircleOutcome:
    """Before/after of one circle test (mm, rad).

    ``residual_before_mm`` / ``residual_after_mm`` are the (rows,) residuals of its block
    (component-major for position data); ``radius_*_mm`` the (N,) profiles about the
    nominal centre, time order; ``before`` / ``after`` their figures; ``after_source`` what
    the 'after' is (in-sample prediction or the held-out fold).
    """

    __repr__ = compact_repr

    name: str
    kind: str
    centre_mm: np.ndarray
    angle_rad: np.ndarray
    radius_before_mm: np.ndarray
    radius_after_mm: np.ndarray
    residual_before_mm: np.ndarray
    residual_after_mm: np.ndarray
    identified_centre_mm: np.ndarray | None
    before: RunFigures
    after: RunFigures
    direction: str = "ccw"
    after_source: str = AFTER_IN_SAMPLE
    held_out: bool = False
    residual_after_in_sample_mm: np.ndarray | None = None

    @property
    def re_before_mm(self) -> float:
        return self.before.re_mm

    @property
    def re_after_mm(self) -> float:
        return self.after.re_mm

    @property
    def g_before_mm(self) -> float:
        return self.before.G_mm

    @property
    def g_after_mm(self) -> float:
        return self.after.G_mm

    @property
    def residual_rms_before_mm(self) -> float:
        return _rms(self.residual_before_mm)

    @property
    def residual_rms_after_mm(self) -> float:
        return _rms(self.residual_after_mm)


@dataclass
class SetupOutcome:
    """The runs of one set-up (centre ball, plane, tool orientation): usually a CCW and a
    CW circle, with one bar length ``bar_length_mm``. ``H_*_mm`` is the ISO 230-4
    hysteresis of the pair (None without both directions); ``conditions`` the test
    conditions (label -> text)."""

    __repr__ = compact_repr

    name: str
    runs: list[CircleOutcome]
    bar_length_mm: float
    H_before_mm: float | None = None
    H_after_mm: float | None = None
    conditions: dict[str, str] = field(default_factory=dict)

    def run(self, direction: str) -> CircleOutcome | None:
        for o in self.runs:
            if o.direction == direction:
                return o
        return None


def _rms(v) -> float:
    v = np.asarray(v, float)
    return float(np.sqrt(np.mean(v**2))) if v.size else 0.0


def identified_setup(result) -> tuple[dict[str, np.ndarray], float]:
    """Identified set-up of a CalibrationResult: ``{set-up: centre (3,), zero (1,) or a
    station's placement (6,)}`` and the bar-length offset (0 if not fitted)."""
    out: dict[str, np.ndarray] = dict(result.centres_mm())
    offset = 0.0
    for n, v in zip(result.nuisance_names, result.nuisance_values, strict=True):
        if n.endswith(":zero"):
            out[n[: -len(":zero")]] = np.array([float(v)])
        elif n == "bar_length_offset":
            offset = float(v)
    out.update(station_placements(result.nuisance_names, result.nuisance_values))
    return out, offset


def param_table(result) -> dict:
    """Parameter table data of a CalibrationResult: names, nominal, identified, std,
    identifiable (fitted), is_length, units; the parameter families' parameters have
    their own table (``result.robot_params``)."""
    i = np.array(result.robot_params, int)
    names = [result.param_names[k] for k in i]
    return {"names": names,
            "nominal": np.asarray(result.nominal_values, float)[i],
            "identified": np.asarray(result.identified_values, float)[i],
            "std": [None if not np.isfinite(v) else float(v)
                    for v in np.asarray(result.std, float)[i]],
            "identifiable": np.asarray(result.fitted, bool)[i],
            "is_length": [result.is_length(n) for n in names],
            "units": [result.unit(n) for n in names]}


def convergence_series(result) -> tuple[list[float], list[bool]]:
    """||S|| at the start, at the start of every iteration and at the end, with the
    acceptance flags (the paper's method) or one point per Jacobian evaluation (LM), from a
    :class:`~dbbcal.identification.identify.CalibrationResult` (unit weights: ||S|| in mm)."""
    recs = list(result.iterations)
    norms = [float(r.residual_norm) for r in recs]
    flags = [bool(r.accepted) for r in recs]
    # the starting point (LM records its first Jacobian after the first step); with unit
    # weights ||S|| = RMS * sqrt(m)
    start = float(result.residual_rms_before_mm) * math.sqrt(max(result.residuals_after.size, 1))
    if not norms or abs(norms[0] - start) > 1e-9 * max(1.0, start):
        norms.insert(0, start)
        flags.insert(0, True)
    final = float(np.linalg.norm(result.residuals_after))
    if result.method == "paper" and recs and recs[-1].accepted:
        final = float(recs[-1].residual_norm_after)
    if not norms or abs(norms[-1] - final) > 1e-12 * max(1.0, final):
        norms.append(final)
        flags.append(True)
    return norms, flags


def after_profile(c, L: float, e: np.ndarray, cmd: np.ndarray, plane_axes) -> np.ndarray:
    """The predicted profile (N,) of circle ``c`` after compensation from its residual
    ``e`` (module docstring), mm."""
    if c.kind == "dbb":
        # compensated commands on the circle about the identified centre ball: the bar
        # then reads what the calibrated model could not explain
        return L + e
    iu, iv, _ = plane_axes(c.plane)
    nc = 2 if c.kind == "xy" else 3
    p_after = cmd.copy()
    p_after[:, :nc] += e.reshape(nc, -1).T
    d = p_after - c.centre_mm
    return np.hypot(d[:, iu], d[:, iv])


def _after_residuals(name: str, in_sample: np.ndarray, held: HeldOutPrediction | None
                     ) -> tuple[np.ndarray, str, bool]:
    """A circle's 'after' residuals (rows,) mm, their source and whether held out: the
    held-out prediction ``held`` where there is one (InputError when its rows do not
    match the block's), else the in-sample residuals."""
    if held is None:
        return in_sample, AFTER_IN_SAMPLE, False
    e = np.asarray(held.residual_mm, float).reshape(-1)
    if e.shape != in_sample.shape:
        raise InputError(f"held-out prediction of circle {name!r}: {e.size} "
                         f"residuals for a block of {in_sample.size} rows")
    return e, "predicted, held out" + (f" (fold {held.fold})" if held.fold else ""), True


def circle_outcomes(campaign, calibrated_model, nuisance_after: dict[str, np.ndarray],
                    bar_offset_mm: float = 0.0,
                    held_out: Mapping[str, HeldOutPrediction] | None = None,
                    families=(),
                    ) -> tuple[list[CircleOutcome], np.ndarray, np.ndarray]:
    """Per-circle outcomes and all residuals (before, after), from the models.

    Parameters
    ----------
    campaign:
        The (resolved or not) :class:`~dbbcal.campaign.Campaign`; its robot is
        the nominal model.
    calibrated_model:
        The calibrated :class:`~dbbcal.RobotModel` (same parameter layout).
    nuisance_after:
        ``{set-up name: identified nuisance}``: centre ball (3,) mm for DBB circles, the
        reading zero (1,) mm for interferometer lines; missing entries keep the nominal.
    bar_offset_mm:
        Identified bar-length offset (0 when not fitted).
    held_out:
        Optional ``{circle name: HeldOutPrediction}``: the 'after' of those circles comes
        from the fold that held them out.
    families:
        The :class:`~dbbcal.identification.families.spec.FittedFamily` list the
        calibration accepted (the servo's nuisance included): the 'after' residuals are
        those of the fitted model, families and all, as the identification's own.

    Returns
    -------
    (outcomes, residual_before (m,), residual_after (m,)): residuals in mm, unweighted,
    in-sample (the held-out residuals are in the outcomes only).
    """
    held_out = dict(held_out or {})
    camp = campaign.resolved()
    nominal = camp.robot
    blocks = blocks_from_campaign(camp)
    cols = np.arange(len(nominal.params))
    exts = campaign_extensions(camp)
    fams = [FamilyExtension(f.spec) for f in families]
    obs = ObservationModel(nominal, blocks, columns=cols, bar_offset=bar_offset_mm != 0.0,
                           extensions=(*exts, *fams))
    nuis_after = obs.nuisance_from(nuisance_after, bar_offset_mm)
    x_before, x_after = obs.x0(), obs.x0()
    x_after[:cols.size] = np.asarray(calibrated_model.params)
    n_points = sum(len(e.names) for e in exts)
    x_after[cols.size:cols.size + n_points] = point_offsets(exts, calibrated_model)
    if families:
        x_after[cols.size + n_points:] = np.concatenate(
            [np.asarray(f.values, float) for f in families])
    r_before = obs.residuals(x_before, obs.nuisance0) / obs.weights
    r_after = obs.residuals(x_after, nuis_after) / obs.weights
    rb_by, ra_by = obs.block_residuals(r_before), obs.block_residuals(r_after)
    nuis_by = obs.nuisance_of(nuis_after)
    kept_by = _uncompensated(obs, x_after, nuis_after, r_after, families, cols.size + n_points)
    unknown = sorted(set(held_out) - {c.name for c in camp.circles})
    if unknown:
        raise InputError(f"held-out predictions for circles not in the campaign: "
                         f"{', '.join(unknown)}")
    outcomes = []
    for c in camp.circles:
        L = c.length(camp.bar_length_mm)
        t, radius_before = c.data.profile(nominal_length_mm=L, centre_mm=c.centre_mm,
                                          plane=c.plane)
        cmd = c.commanded_points(L)
        e_in = ra_by[c.name]
        e, source, is_held = _after_residuals(c.name, e_in, held_out.get(c.name))
        e = e + kept_by.get(c.name, 0.0)      # what compensation leaves: the servo's part
        radius_after = after_profile(c, L, e, cmd, plane_axes)
        ident_centre = (np.asarray(nuis_by.get(c.name, c.centre_mm), float)
                        if c.kind == "dbb" else None)
        q = None if c.joints_rad is None else np.degrees(c.joints_rad)
        outcomes.append(CircleOutcome(
            c.name, c.kind, np.asarray(c.centre_mm, float), t, radius_before, radius_after,
            rb_by[c.name], e, ident_centre,
            before=run_figures(t, radius_before, L, q),
            after=run_figures(t, radius_after, L, q),
            direction=getattr(c, "direction", "ccw") or "ccw",
            after_source=source, held_out=is_held,
            residual_after_in_sample_mm=e_in))
    return outcomes, r_before, r_after


def _uncompensated(obs, x_after, nuis_after, r_after, families, start: int) -> dict:
    """``{block: (n,) mm}`` the servo's part of the fit: a compensated program keeps it."""
    if all(f.spec.in_model for f in families):
        return {}                                   # nothing the model leaves out
    x, i = np.array(x_after, float), start
    for f in families:
        k = len(np.asarray(f.values))
        if not f.spec.in_model:
            x[i:i + k] = 0.0
        i += k
    kept = obs.block_residuals(obs.residuals(x, nuis_after) / obs.weights - r_after)
    return {name: e for name, e in kept.items() if np.any(e != 0.0)}


_DIR_SUFFIX = re.compile(r"[-_ .]?(ccw|cw)$", re.IGNORECASE)


def _explicit_setup(c) -> str:
    """The circle's set-up name when the campaign gave one (a circle without one is its
    own set-up by default, which says nothing about pairing)."""
    name = str(getattr(c, "setup", "") or "")
    return "" if name == c.name else name


def _setup_key(c) -> tuple:
    name = _explicit_setup(c)
    if name:
        return ("setup", name)
    return ("geometry", tuple(np.round(np.asarray(c.centre_mm, float), 6)),
            tuple(np.round(np.asarray(getattr(c, "frame", None)
                                      if getattr(c, "frame", None) is not None
                                      else [0.0], float).ravel(), 9)),
            getattr(c, "bar_length_mm", None),
            tuple(np.round(np.asarray(getattr(c, "tool_rpy_deg", (0, 0, 0)), float), 6)))


def _setup_name(circles) -> str:
    s = _explicit_setup(circles[0])
    if s:
        return s
    stems = {_DIR_SUFFIX.sub("", c.name) for c in circles}
    if len(stems) == 1 and next(iter(stems)):
        return next(iter(stems))
    return " / ".join(c.name for c in circles)


def _conditions(campaign, circles) -> dict[str, str]:
    """The test conditions of a set-up as label -> text (only what the data say)."""
    c0 = circles[0]
    L = c0.length(campaign.bar_length_mm) if hasattr(c0, "length") else float(
        campaign.bar_length_mm)
    out = {"set-up": _setup_name(circles),
           "runs": ", ".join(f"{c.name} ({getattr(c, 'direction', '?').upper()})"
                             for c in circles),
           "bar length": f"{L:g} mm",
           "radius": f"{L:g} mm (bar length)" if c0.kind == "dbb" else f"{L:g} mm",
           "centre ball": ", ".join(f"{v:g}" for v in c0.centre_mm) + " mm (base frame)",
           "plane": (getattr(c0, "plane", "xy") if not getattr(c0, "custom_plane", False)
                     else "normal " + ", ".join(f"{v:.4g}" for v in c0.frame[2])
                     + f" (nearest {c0.plane})"),
           "tool orientation": "rpy " + ", ".join(f"{v:g}" for v in c0.tool_rpy_deg)
           + " deg"}
    starts, arcs, samples, feeds = [], [], [], []
    for c in circles:
        a = np.asarray(c.data.angle_deg, float)
        starts.append(f"{a[0] % 360.0:.1f} deg")
        arcs.append(f"{arc_coverage_deg(a):.1f} deg")
        samples.append(str(a.size))
        tt = c.data.time_s
        if tt is not None and tt.size > 1 and tt[-1] > tt[0]:
            travel = float(np.abs(np.diff(np.unwrap(np.radians(a)))).sum())  # rad
            feeds.append(f"{travel * L / (tt[-1] - tt[0]):.1f} mm/s")
    out["start angle"] = " / ".join(starts)
    out["arc"] = " / ".join(arcs)
    out["samples"] = " / ".join(samples)
    if feeds:
        out["mean feed (from time_s)"] = " / ".join(feeds)
    out["joints"] = " / ".join(sorted({getattr(c, "joints_source", "") or "?"
                                       for c in circles}))

    labels = {"setup": "set-up (file header)", "date": "date", "instrument": "instrument",
              "feed_mm_s": "feed (file header)", "temperature_air_c": "air temperature",
              "temperature_machine_c": "machine temperature",
              "temperature_bar_c": "bar temperature"}
    for key in CONDITION_KEYS:
        vals = []
        for c in circles:
            v = (getattr(c.data.meta, "conditions", None) or {}).get(key)
            if v is not None:
                unit = CONDITION_KEYS[key]
                vals.append(f"{v:g} {unit}" if unit else str(v))
        if vals:
            out[labels.get(key, key)] = " / ".join(dict.fromkeys(vals))
    if not any(k in out for k in ("date", "instrument", "air temperature")):
        out["not recorded"] = ("date, instrument, temperatures (add '# date:', "
                               "'# instrument:', '# temperature_air_c:' to the circle CSVs)")
    return out


def group_setups(campaign, outcomes: list[CircleOutcome]) -> list[SetupOutcome]:
    """Group the circle outcomes by set-up (the circle's ``setup`` name if the campaign
    gives one, else the same centre ball, plane, bar length and tool orientation), in
    campaign order, with the
    hysteresis H of each CCW/CW pair before and after."""
    by_name = {o.name: o for o in outcomes}
    groups: dict[tuple, list] = {}
    for c in campaign.circles:
        if c.name in by_name:
            groups.setdefault(_setup_key(c), []).append(c)
    out = []
    for circles in groups.values():
        runs = [by_name[c.name] for c in circles]
        ccw = next((o for o in runs if o.direction == "ccw"), None)
        cw = next((o for o in runs if o.direction == "cw"), None)
        hb = ha = None
        if ccw is not None and cw is not None:
            hb = circular_hysteresis(cw.angle_rad, cw.radius_before_mm, ccw.angle_rad,
                                     ccw.radius_before_mm)
            ha = circular_hysteresis(cw.angle_rad, cw.radius_after_mm, ccw.angle_rad,
                                     ccw.radius_after_mm)
        L = (circles[0].length(campaign.bar_length_mm) if hasattr(circles[0], "length")
             else float(campaign.bar_length_mm))
        out.append(SetupOutcome(_setup_name(circles), runs, L, hb, ha,
                                _conditions(campaign, circles)))
    return out
