"""Result objects of the front door (:mod:`dbbcal.workflow.api`), in the manner of
scipy's ``OptimizeResult``: a repr that fits on a line, ``summary()`` (plain text, a
screenful), ``to_json_dict()`` (strict JSON: no NaN), ``write(folder)`` and plotting
helpers that return matplotlib figures (the caller shows or saves them).

They wrap today's library results (``CalibrationResult``, ``IdentifiabilityResult``,
``CompensationResult`` and the verification figures) without copying their numbers, so
``.result`` always gives the underlying object.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from dbbcal.campaign.campaign import Campaign
from dbbcal.compensation.joint_correction import CompensationResult
from dbbcal.compensation.program_csv import JointProgram
from dbbcal.errors import ComputationError
from dbbcal.fileio import json_safe
from dbbcal.identification.config import CalibrationConfig
from dbbcal.identification.identifiability import IdentifiabilityResult
from dbbcal.identification.result import CalibrationResult

if TYPE_CHECKING:
    from dbbcal.workflow.calibration_outcomes import CalibrationOutcomes
    from dbbcal.workflow.verdict import Verdict
from dbbcal.compensation.calibrated_robot import CalibratedRobot
from dbbcal.compensation.joint_correction import write_program_csv
from dbbcal.fileio import atomic_write_text, prepare_output_dir
from dbbcal.plots import figures as F
from dbbcal.workflow.calibration_files import calibration_results, write_calibration_data
from dbbcal.workflow.outcomes import param_table
from dbbcal.workflow.verification_result import Verification

__all__ = ["Calibration", "CompensatedProgram", "Identifiability", "RunOutcome",
           "Verification"]


def _um(v: float | None) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{1e3 * v:.2f} um"


def _names(names, n: int = 6) -> str:
    names = list(names)
    return ", ".join(names[:n]) + (f" (+{len(names) - n})" if len(names) > n else "") or "-"


_clean = json_safe
"""JSON-safe copy: numpy to Python, non-finite floats to None (dbbcal.fileio.json_safe)."""


def _write_json(folder: str | os.PathLike, name: str, data: dict, force: bool) -> Path:
    out = prepare_output_dir(folder, force)
    return atomic_write_text(out / name, json.dumps(_clean(data), indent=2, allow_nan=False)
                             + "\n", force=True)


@dataclass(frozen=True, repr=False)
class Identifiability:
    """Which parameters a campaign determines, at the nominal model (:func:`dbbcal.analyse`).

    ``result`` is the :class:`~dbbcal.identification.identifiability.IdentifiabilityResult`;
    its fields (``rank``, ``identifiable``, ``unidentifiable``, ``relations``,
    ``singular_values``, ...) are also readable here.
    """

    result: IdentifiabilityResult
    config: CalibrationConfig

    def __getattr__(self, name: str):
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self.result, name)

    def __repr__(self) -> str:
        r = self.result
        return (f"Identifiability(structural rank {r.rank} of {len(r.param_names)}: basis "
                f"{_names(r.identifiable)}; condition {r.condition_number:.3g})")

    def summary(self) -> str:
        return self.result.summary()

    def to_json_dict(self) -> dict:
        return _clean({**self.result.to_json_dict(), "config": self.config.to_json_dict()})

    def write(self, folder: str | os.PathLike, force: bool = False) -> Path:
        """Write ``identifiability.json`` into ``folder``; returns its path."""
        return _write_json(folder, "identifiability.json", self.to_json_dict(), force)

    def plot(self):
        """Singular values with the rank tolerance and the identifiable parameters."""
        r = self.result
        return F.identifiability_figure(r.param_names,
                                        [n in r.identifiable for n in r.param_names],
                                        r.singular_values, r.tolerance.get("rtol"))


@dataclass(frozen=True, repr=False)
class RunOutcome:
    """Before and after of one run: a circle test (``kind`` dbb / xy / xyz) or an
    interferometer line (``kind`` line). Lengths mm, angles rad.

    *before* is measured (nominal robot, set-up as written in the campaign); *after* is
    the calibrated model's prediction of a re-measurement with compensated commands
    (``dbbcal.verify`` measures it). RE = max - min radius about the nominal centre;
    G = ISO 230-4 circular deviation about the least-squares centre. The profiles
    (``angle_rad``, ``radius_before_mm``, ``radius_after_mm``) are None for a line.
    """

    name: str
    kind: str
    residual_rms_before_mm: float
    residual_rms_after_mm: float
    centre_mm: np.ndarray | None = None
    identified_centre_mm: np.ndarray | None = None
    re_before_mm: float | None = None
    re_after_predicted_mm: float | None = None
    g_before_mm: float | None = None
    g_after_predicted_mm: float | None = None
    angle_rad: np.ndarray | None = field(default=None, repr=False)
    radius_before_mm: np.ndarray | None = field(default=None, repr=False)
    radius_after_mm: np.ndarray | None = field(default=None, repr=False)

    def __repr__(self) -> str:
        rms = (f"residual RMS {_um(self.residual_rms_before_mm)} -> "
               f"{_um(self.residual_rms_after_mm)}")
        if self.re_before_mm is None:
            return f"RunOutcome({self.name!r}, {self.kind}, {rms})"
        return (f"RunOutcome({self.name!r}, {self.kind}, RE {_um(self.re_before_mm)} -> "
                f"{_um(self.re_after_predicted_mm)} predicted, {rms})")

    def to_json_dict(self) -> dict:
        """The entry of ``results.json`` ``circles`` (a line: name, kind, residuals)."""
        out = {"name": self.name, "kind": self.kind}
        if self.kind != "line":
            out.update({
                "centre_mm": self.centre_mm, "identified_centre_mm": self.identified_centre_mm,
                "re_before_mm": self.re_before_mm,
                "re_after_predicted_mm": self.re_after_predicted_mm,
                "G_before_mm": self.g_before_mm, "G_after_predicted_mm": self.g_after_predicted_mm})
        out.update({"residual_rms_before_mm": self.residual_rms_before_mm,
                    "residual_rms_after_mm": self.residual_rms_after_mm})
        return _clean(out)


@dataclass(frozen=True, repr=False)
class Calibration:
    """An identified robot (:func:`dbbcal.calibrate`) with what it was learned from.

    ``result`` is the :class:`~dbbcal.identification.identify.CalibrationResult` (all numbers);
    ``calibrated`` the identified :class:`~dbbcal.RobotModel`; ``runs`` the outcome of
    every circle test and interferometer line (:class:`RunOutcome`, campaign order:
    circles, then lines); ``setups`` the circles grouped by set-up (one centre-ball
    placement, usually a CCW and a CW run, with the ISO 230-4 hysteresis of the pair:
    :class:`dbbcal.workflow.outcomes.SetupOutcome`); ``verdict`` the one judgement of
    the result (:class:`~dbbcal.workflow.verdict.Verdict`), which ``applied``,
    ``worse``, ``warnings``, ``refused`` and ``state`` read, as ``dbbcal calibrate``'s
    exit code, results.json ``status`` and the report's headline do. ``params`` maps each
    parameter's name to its (value, std); ``combinations`` lists what was fitted and
    ``fitted`` every parameter's status (:mod:`dbbcal.workflow.fitted_parameters`).
    """

    result: CalibrationResult
    campaign: Campaign
    config: CalibrationConfig
    identifiability: Identifiability
    runs: tuple[RunOutcome, ...]
    verdict: Verdict | None = None
    setups: tuple = field(default=(), repr=False)
    residuals_before_mm: np.ndarray | None = field(default=None, repr=False)
    outcomes: CalibrationOutcomes | None = field(default=None, repr=False)
    """The :class:`~dbbcal.workflow.calibration_outcomes.CalibrationOutcomes` (everything
    the report shows)."""

    @property
    def calibrated(self):
        return self.result.calibrated

    @property
    def model(self):
        """The calibrated model as compensation uses it: a
        :class:`~dbbcal.compensation.calibrated_robot.CalibratedRobot` (the geometry and
        the parameter families the calibration accepted; none: the geometry alone)."""
        return CalibratedRobot(self.result.calibrated,
                               tuple(f for f in self.result.families if f.spec.in_model))

    @property
    def nominal(self):
        return self.result.nominal

    @property
    def converged(self) -> bool:
        return bool(self.result.converged)

    @property
    def state(self) -> str:
        """``calibrated``, ``not-applied`` or ``refused`` (:data:`dbbcal.workflow.verdict.
        STATES`)."""
        return self.verdict.state

    @property
    def warnings(self) -> tuple[str, ...]:
        """Every warning: plausibility, then each judged class that got worse."""
        return tuple(self.verdict.warnings)

    @property
    def worse(self) -> bool:
        """Something judged got worse (a class of the verdict: the residuals, a
        direction's G or RE, a circle, the set-ups' H, a line); which: ``verdict.worse``."""
        return bool(self.verdict.worse)

    @property
    def applied(self) -> bool:
        """The model may be used for compensation (``dbbcal calibrate`` writes it): the
        verdict's state is ``calibrated``."""
        return bool(self.verdict.model_written)

    @property
    def refused(self) -> str:
        """Why this calibration must not be used as a model ("" if it may)."""
        return self.verdict.refusal

    @property
    def fitted(self):
        """The parameters as fitted (:class:`~dbbcal.workflow.fitted_parameters.
        FittedParameters`): the fitted combinations and every parameter's status."""
        return self.outcomes.fitted

    @property
    def params(self) -> dict:
        """``{name: (value, std)}`` of every robot parameter (mm, rad): its value in the
        calibrated model and its standard error (None for a held parameter)."""
        return self.fitted.params

    @property
    def combinations(self) -> tuple:
        """The fitted combinations (:class:`~dbbcal.workflow.fitted_parameters.
        FittedCombination`: value, standard error, loadings, what it does)."""
        return self.fitted.combinations

    def run(self, name: str) -> RunOutcome:
        """The outcome of the run (circle test or interferometer line) called ``name``."""
        for s in self.runs:
            if s.name == name:
                return s
        raise KeyError(f"no run {name!r}; runs: {_names(s.name for s in self.runs)}")

    def _circles(self) -> list[RunOutcome]:
        return [s for s in self.runs if s.kind != "line"]

    def __repr__(self) -> str:
        r = self.result
        state = self.state + ("" if self.converged else ", NOT converged")
        if self.warnings:
            state += f", {len(self.warnings)} warning(s)"
        text = (f"Calibration({r.method}, {state}, structural rank {r.identifiability.rank}"
                + (f", {r.combination_fit.k} fitted combination(s)"
                   if r.combination_fit is not None else "")
                + (f" and {'+'.join(r.combination_fit.families)}"
                   if r.combination_fit is not None and r.combination_fit.families else "")
                + f", residual RMS {_um(r.residual_rms_before_mm)} -> "
                f"{_um(r.residual_rms_after_mm)}, {len(self._circles())} circles")
        circles = self._circles()
        if circles:
            rb = np.mean([s.re_before_mm for s in circles])
            ra = np.mean([s.re_after_predicted_mm for s in circles])
            text += f", mean RE {_um(rb)} -> {_um(ra)} predicted"
        return text + ")"

    def summary(self) -> str:
        """What was identified, how well, and per set-up before/after (a screenful)."""
        r = self.result
        ident = r.identifiability
        lines = [repr(self),
                 f"robot {self.nominal.name}; {self.campaign.n_readings} readings; config "
                 f"{self.config!r}",
                 f"structural rank {ident.rank} (a basis: "
                 f"{', '.join(ident.identifiable) or '-'})",
                 f"held at nominal: {', '.join(self.fitted.by_status('held')) or '-'}",
                 f"solver: {r.message}"]
        for w in self.warnings:
            lines.append(f"warning: {w}")
        for c in self.combinations:
            sd = "-" if c.std_mm is None else f"{1e3 * c.std_mm:.2f}"
            lines.append(f"fitted combination {c.index}: {1e3 * c.value_mm:+.2f} +- {sd} um "
                         f"at L_c ({'determined' if c.determined else 'not determined'})")
        lines.append("parameter      change (effective)   std         status")
        for ch in self.fitted.changes:
            if ch.change is None:
                if ch.status != "held":
                    lines.append(f"  {ch.name:10s} {'':31s} {ch.status}")
                continue
            if ch.unit not in ("mm", "rad"):                # a family's own unit
                lines.append(f"  {ch.name:10s} {ch.change:+11.5g} {ch.unit}  "
                             f"{ch.std or 0:10.5g} {ch.status}")
            elif ch.unit == "mm":
                lines.append(f"  {ch.name:10s} {ch.change:+11.5f} mm  {ch.std or 0:10.5f} mm  "
                             f"{ch.status}")
            else:
                lines.append(f"  {ch.name:10s} {math.degrees(ch.change):+11.6f} deg "
                             f"{math.degrees(ch.std or 0):10.6f} deg {ch.status}")
        lines.append("run          RE before   RE after (pred.)   residual RMS before -> after")
        shown = self.runs[:20]
        for s in shown:
            lines.append(f"  {s.name:10s} {_um(s.re_before_mm):>11s} "
                         f"{_um(s.re_after_predicted_mm):>14s}     "
                         f"{_um(s.residual_rms_before_mm)} -> {_um(s.residual_rms_after_mm)}")
        if len(self.runs) > len(shown):
            lines.append(f"  ... and {len(self.runs) - len(shown)} more (see .runs)")
        return "\n".join(lines)

    def results_json_dict(self, extra: dict | None = None) -> dict:
        """The ``results.json`` ``dbbcal calibrate`` writes (docs/formats.md) without
        ``files``; ``extra`` adds top-level keys (the command adds ``campaign``,
        ``robot``, ``options`` and ``joint_check``)."""
        return calibration_results(self.result, self.outcomes, extra=extra)

    def to_json_dict(self) -> dict:
        """:meth:`results_json_dict` plus ``robot``, ``config`` (the
        :class:`~dbbcal.identification.config.CalibrationConfig`) and ``runs`` (every
        :class:`RunOutcome`, lines included)."""
        out = self.results_json_dict()
        out["runs"] = [s.to_json_dict() for s in self.runs]
        out["robot"] = self.nominal.name
        out["config"] = self.config.to_json_dict()
        return _clean(out)

    def write(self, folder: str | os.PathLike, force: bool = False, *,
              extra: dict | None = None, campaign_file: str | os.PathLike | None = None,
              options: dict | None = None,
              written: dict[str, Path] | None = None) -> dict[str, Path]:
        """Write the data files of this calibration into ``folder``: ``results.json``
        and, when the model may be used (:attr:`refused` is ""), ``calibrated_robot.toml``
        (with its provenance), ``calibrated_robot.txt``, ``calibration_provenance.json``,
        ``controller_corrections.json`` and ``nominal_robot.toml``. The report
        (``report.html``, ``figures/``) is :func:`dbbcal.write_report`'s, which calls
        this. Refuses a non-empty folder unless ``force``. ``extra``: more top-level keys
        of results.json (default ``campaign``, ``robot`` and ``config``);
        ``campaign_file``: the campaign TOML recorded (with its sha256) in the model's
        provenance (default the campaign's source, when it is a file); ``options``: the
        options recorded there (default the config's); ``written``:
        files already in the folder, listed in results.json. Returns ``{label: path}``."""
        out = prepare_output_dir(folder, force)
        if extra is None:
            extra = {"campaign": str(self.campaign.source), "robot": self.nominal.name,
                     "config": self.config.to_json_dict()}
        src = campaign_file if campaign_file is not None else str(self.campaign.source)
        return write_calibration_data(out, self.result, self.campaign,
                                      self.results_json_dict(extra), refused=self.refused,
                                      campaign_file=src,
                                      options=options or self.config.to_json_dict(),
                                      written=dict(written or {}))

    def plot_parameters(self):
        """Identified minus nominal per parameter, +-2 std (matplotlib figure)."""
        pt = param_table(self.result)
        return F.parameter_figure(pt["names"], pt["nominal"], pt["identified"], pt["std"],
                                  pt["identifiable"], pt["is_length"])

    def plot_setups(self):
        """RE per circle, measured before and predicted after (matplotlib figure)."""
        c = self._circles()
        return F.plane_bars([s.name for s in c], [s.re_before_mm for s in c],
                            [s.re_after_predicted_mm for s in c],
                            title="Roundness error per circle (before: measured; after: "
                                  "predicted)")

    def plot_residuals(self):
        """Histogram of the residuals before and after (matplotlib figure)."""
        before = (np.zeros(0) if self.residuals_before_mm is None
                  else np.asarray(self.residuals_before_mm))
        return F.residual_histogram(before, np.asarray(self.result.residuals_after))

    def plot_circle(self, name: str):
        """Radial deviation of one circle against the bar angle, measured before and
        predicted after, um (matplotlib figure)."""
        import matplotlib.figure

        s = self.run(name)
        if s.angle_rad is None:
            raise KeyError(f"{name!r} is an interferometer line, not a circle")
        L = float(self.campaign.bar_length_mm)
        fig = matplotlib.figure.Figure(figsize=(6.4, 3.6))
        ax = fig.add_subplot()
        t = np.degrees(s.angle_rad)
        ax.plot(t, 1e3 * (s.radius_before_mm - L), label=f"before, measured: RE "
                f"{_um(s.re_before_mm)}")
        ax.plot(t, 1e3 * (s.radius_after_mm - L), label=f"after, predicted: RE "
                f"{_um(s.re_after_predicted_mm)}")
        ax.set_xlabel("bar angle (deg)")
        ax.set_ylabel("radius - bar length (um)")
        ax.set_title(name)
        ax.legend()
        return fig


@dataclass(frozen=True, repr=False)
class CompensatedProgram:
    """Corrected joint commands (:func:`dbbcal.compensate`).

    ``program`` is the corrected :class:`~dbbcal.compensation.joint_correction.JointProgram`
    (rad; names and times of the input), ``result`` the
    :class:`~dbbcal.compensation.joint_correction.CompensationResult` (per point: correction,
    remaining error, ok, reason). ``ok`` is True when every point was corrected.
    """

    program: JointProgram
    result: CompensationResult

    @property
    def ok(self) -> bool:
        return bool(np.all(self.result.ok))

    @property
    def failures(self) -> list[tuple[int, str, str]]:
        return self.result.failures

    @property
    def corrections_rad(self) -> np.ndarray:
        return self.result.corrections

    def __repr__(self) -> str:
        r = self.result
        n = r.ok.size
        worst = float(np.abs(np.degrees(r.corrections)).max()) if n else 0.0
        return (f"CompensatedProgram({int(r.ok.sum())} of {n} points corrected, largest "
                f"correction {worst:.4g} deg)")

    def summary(self) -> str:
        return self.result.summary()

    def to_json_dict(self) -> dict:
        r = self.result
        corr = np.degrees(np.abs(r.corrections))
        return _clean({
            "points": int(r.ok.size), "corrected": int(r.ok.sum()),
            "max_correction_deg": corr.max(axis=0) if r.ok.size else [],
            "max_pos_err_mm": float(r.pos_err_mm[r.ok].max()) if r.ok.any() else None,
            "max_rot_err_rad": float(r.rot_err_rad[r.ok].max()) if r.ok.any() else None,
            "failures": [{"index": i, "name": nm, "reason": why} for i, nm, why in r.failures]})

    def write(self, path: str | os.PathLike, force: bool = False) -> Path:
        """Write the corrected program CSV (degrees; docs/formats.md). Refuses when a point
        could not be corrected (a partly corrected program must not run) and an existing
        file unless ``force``."""
        if not self.ok:
            shown = ", ".join(f"{nm} ({why})" for _, nm, why in self.failures[:10])
            raise ComputationError(f"{path}: not written: {len(self.failures)} point(s) "
                                   f"cannot be corrected: {shown}")
        return write_program_csv(path, self.program, force=force)

