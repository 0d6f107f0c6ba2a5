"""The calibration report: ``report.html`` and ``figures/``, rendered into an output folder
from a calibration result, its campaign, its outcomes and its ``results.json`` contents.

The report renders what :mod:`dbbcal.workflow` computed (per-circle and per-set-up
outcomes, the headline, the workspace change, the results of
:func:`dbbcal.workflow.calibration_files.calibration_results`) and computes nothing; the
data files (``results.json``, ``calibrated_robot.toml``) are written by
:mod:`dbbcal.workflow.calibration_files`, and :func:`dbbcal.report.folders.write_report`
puts both into one folder. The definitions of "before", "after" and every figure are in
:mod:`dbbcal.workflow.outcomes` and docs/metrology.md. Its order: the
headline (figures that do not flatter first), the overview, one page per set-up, then the
details (convergence, residuals, per-circle table, lines).
"""

from __future__ import annotations

import html
import os
from pathlib import Path

import numpy as np

from dbbcal.fileio import json_text, prepare_output_dir
from dbbcal.progress import track
from dbbcal.report import figures as F
from dbbcal.report.html import Report
from dbbcal.report.identifiability_section import add_identifiability_section
from dbbcal.report.overview import add_headline, add_overview, headline_kv
from dbbcal.report.parameter_section import centre_shift_text
from dbbcal.report.pose_section import add_kinds_section, add_pose_section
from dbbcal.report.selection_section import add_selection_section
from dbbcal.report.setup_figures import SetupPolarRenderer
from dbbcal.report.setup_pages import add_setup_page, polar_limits_um
from dbbcal.safe_names import safe_file_stem
from dbbcal.workflow.calibration_outcomes import CalibrationOutcomes

__all__ = [
    "CalibrationOutcomes",
    "results_json_text",
    "write_calibration_report",
    "write_failure_report",
]


def _safe(name: str) -> str:
    return safe_file_stem(name)


def results_json_text(results: dict) -> str:
    """``results`` as strict JSON text (NaN and inf written as null)."""
    return json_text(results, indent=2) + "\n"


def _lines_section(rep, lines, figdir: Path, written: dict) -> None:
    rep.add_heading("Laser interferometer")
    iso_cols = {}
    rows = []
    for lf in lines:
        d = lf.data
        rows.append([lf.name, f"{1e3 * lf.range_mm:.2f}", f"{1e3 * lf.std_mm:.2f}"])
        fig = F.interferometer_figure(d.target_mm, d.deviation_mm, d.direction,
                                      axis_name=lf.name)
        p = F.save_figure(fig, figdir / f"interferometer_{_safe(lf.name)}.png", force=True)
        written[f"interferometer_{lf.name}"] = p
        rep.add_figure(p, caption=f"{lf.name}: positional deviation (measured)")
        if lf.iso230_2 is not None:
            iso_cols[lf.name] = lf.iso230_2
        else:
            rep.add_paragraph(f"{lf.name}: no ISO 230-2 figures ({lf.iso_note})")
    rep.add_table(["line", "range (µm)", "std (µm)"], rows,
                  caption="Range and std (ddof = 1) of the measured deviations")
    if iso_cols:
        h, r = F.iso230_2_rows(iso_cols)
        rep.add_table(h, r, caption="ISO 230-2:2006 figures of the measured lines")


def _new_report(campaign, title: str | None):
    parts = [f"{len(campaign.circles)} circle(s)", f"{len(campaign.lines)} line(s)"]
    poses = getattr(campaign, "poses", [])
    if poses:
        parts.append(f"{len(poses)} pose set(s)")
    bar = "" if campaign.bar_length_mm is None else f", bar {campaign.bar_length_mm:g} mm"
    return Report(title or f"Calibration of {campaign.robot.name}",
                  f"campaign {campaign.source}: {', '.join(parts)}{bar}")


def _campaign_name(campaign) -> str:
    src = Path(str(campaign.source))
    return campaign.name or (src.resolve().parent.name if src.exists() else src.stem)


def _run_lines(campaign, result, readings: int) -> dict:
    """The headline's lines of the run: campaign, robot, method, solver status, readings."""
    return {"campaign": _campaign_name(campaign), "robot": campaign.robot.name,
            "method": {"lm": "Levenberg-Marquardt", "paper": "the paper's iterative least "
                       "squares"}.get(result.method, result.method),
            "status": ("converged" if result.converged else "NOT converged")
            + (f" ({result.message})" if result.message else ""),
            "readings": readings}


def _setup_pages(rep, outcomes: CalibrationOutcomes, polar_range_um, figdir: Path,
                 written: dict[str, Path], progress) -> None:
    """One page per set-up (its polar plots at one scale for all pages, its diagnostics)."""

    limits, scale_text = polar_limits_um(outcomes.setups, polar_range_um)
    renderer = SetupPolarRenderer(limits)
    diags = {d.name: d for d in getattr(outcomes, "diagnostics", [])}
    for s in track(outcomes.setups, "drawing set-up pages", progress):
        add_setup_page(rep, s, renderer, scale_text, figdir, written, _safe,
                       diags.get(s.name))


def _say_refused(rep, refused: str) -> None:
    """Why no calibrated robot was written, at the top of the report ("" : nothing)."""
    if refused:
        rep.add_html("<p class='warning'><strong>No calibrated robot was written:</strong> "
                     f"{html.escape(refused)}</p>")


def _closing_sections(rep, result, outcomes: CalibrationOutcomes, results: dict,
                      figdir: Path, written: dict[str, Path]) -> None:
    """The sections after the set-up pages: the selection, the kinds of readings, the
    poses, the parameter families, the details and the interferometer lines."""

    add_selection_section(rep, results.get("trust") or {})
    add_kinds_section(rep, outcomes.kinds, getattr(result, "kind_weights", None))
    add_pose_section(rep, outcomes.poses, outcomes.tool_points)
    _families_section(rep, results)
    _details(rep, result, outcomes, figdir, written)
    if outcomes.lines:
        _lines_section(rep, outcomes.lines, figdir, written)


def write_calibration_report(
    out_dir: str | os.PathLike,
    result,
    campaign,
    *,
    outcomes: CalibrationOutcomes,
    results: dict,
    force: bool = False,
    progress=None,
    title: str | None = None,
    warnings: list[str] | None = None,
    polar_range_um: tuple[float, float] | None = None,
    refused: str | None = None,
) -> dict[str, Path]:
    """Render the calibration report of ``result`` (a
    :class:`~dbbcal.identification.identify.CalibrationResult`) on ``campaign`` into
    ``out_dir``: ``report.html`` and ``figures/*.png``. Nothing is computed here.

    Parameters
    ----------
    out_dir:
        Output folder (created; a non-empty existing one only with ``force``; every file
        is written atomically).
    outcomes:
        What the report shows, from
        :func:`dbbcal.workflow.calibration_outcomes.calibration_outcomes` (held-out
        predictions of a cross-validation enter there).
    results:
        The run's ``results.json`` contents
        (:func:`dbbcal.workflow.calibration_files.calibration_results`).
    progress:
        Optional :data:`dbbcal.progress.Progress`, a step per set-up page.
    warnings:
        Messages shown at the top of the report (default the verdict's warnings,
        ``outcomes.warnings``: plausibility, then every judged class that got worse).
    polar_range_um:
        (low, high) radial deviation in µm of every polar plot (default: the worst
        circle's extremes).
    refused:
        Why the model must not be used (default the verdict's: not converged, refused
        under ``--strict``, not better than nominal on held-out set-ups, ...): said at the
        top of the report.

    Returns
    -------
    ``{label: path}`` of every file written.
    """
    out = prepare_output_dir(out_dir, force)
    figdir = out / "figures"
    figdir.mkdir(exist_ok=True)
    written: dict[str, Path] = {}
    robot = campaign.robot
    ident = result.identifiability.to_json_dict()
    warnings = list(outcomes.warnings if warnings is None else warnings)
    verdict = outcomes.verdict
    if refused is None:
        refused = verdict.refusal if verdict is not None else ""
    circles, setups, head = outcomes.circles, outcomes.setups, outcomes.circle_figure_changes
    r_before = outcomes.residual_before_mm

    rep = _new_report(campaign, title)
    _say_refused(rep, refused)
    kv = _run_lines(campaign, result, int(r_before.size))
    kv.update(headline_kv(results["residual_rms_mm"], ident,
                          (results.get("trust") or {}).get("fitted_combinations")))
    add_headline(rep, head, kv, warnings, verdict.line() if verdict is not None else "")
    if circles:
        add_overview(rep, outcomes, campaign, ident, figdir, written)
    else:
        add_identifiability_section(rep, ident, robot, figdir, written)
    if setups:
        _setup_pages(rep, outcomes, polar_range_um, figdir, written, progress)
    _closing_sections(rep, result, outcomes, results, figdir, written)
    written["report.html"] = rep.write(out / "report.html", force=True)
    return written


def _families_section(rep, results: dict) -> None:
    """The parameter families tried beyond geometry and the thermal growth, as
    results.json records them (nothing when none was tried)."""
    cv = (results.get("trust") or {}).get("cross_validation") or {}
    trials = cv.get("families")
    thermal = results.get("thermal")
    if not trials and thermal is None:
        return
    rep.add_heading("Beyond geometry")
    if trials:
        def um(v):
            return "" if v is None else f"{1e3 * v:.2f}"
        rows = []
        for t in trials:
            gain = ("" if t.get("cv_mse_gain_mm2") is None else
                    f"{1e6 * t['cv_mse_gain_mm2']:.3g} ± {1e6 * t['se_of_difference_mm2']:.2g}")
            rows.append([t["family"] + ("" if t.get("attempt", 1) == 1 else " (again)"),
                         "yes" if t["accepted"] else "no",
                         f"{t.get('combinations_fitted', '')} of "
                         f"{len(t.get('combination_std_mm', []))}",
                         um(t["cv_rms_without_mm"]), um(t["cv_rms_with_mm"]), gain,
                         t.get("reason", "")])
        rep.add_table(["family", "accepted", "combinations", "CV RMS without (µm)",
                       "CV RMS with (µm)", "gain in CV MSE (µm²)", "why"], rows,
                      caption="Each family one block on top of the chosen geometry, on the "
                      "selection's folds, tried in this order; accepted when it lowers the "
                      "cross-validated mean squared error by more than one standard error "
                      "of the paired per-fold differences (the geometry's rule)")
    for name, doc in (results.get("families") or {}).items():
        rows = []
        for term in doc["terms"]:
            vals = {k: v for k, v in term.items() if k not in ("joint", "unit")}
            rows.append([str(term["joint"]), ", ".join(
                f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                for k, v in vals.items() if not isinstance(v, list)), term.get("unit", "")])
        where = "in the model file" if doc.get("in_model") else \
            "a nuisance of this campaign, not in the model file"
        if doc.get("values_are") == "effective":
            # a transmission term holds two values (cos, sin): say fewer than the values
            where += (f"; {doc['combinations_fitted']} combination(s) fitted, fewer than "
                      "its values: they are effective, the minimum-norm split of what "
                      "the data determine (only the family's joint offsets as a whole are "
                      "determined, not each term)")
        rep.add_table(["joint", "values", "unit"], rows,
                      caption=f"{name}: {doc.get('model', '')} ({where})")
    if thermal is not None:
        rep.add_paragraph(f"Thermal growth from repeated circles: {thermal['summary']}. "
                          + " ".join(thermal["notes"]))


def _details(rep, result, outcomes, figdir: Path, written: dict) -> None:
    rep.add_heading("Convergence")
    runs = list(getattr(outcomes, "convergence_runs", None) or [])
    if not runs:
        norms, accepted = outcomes.convergence
        runs = [("solver run", norms, accepted)]
    if max(len(r[1]) for r in runs) > 1:
        fig = F.convergence_figure({lab: v for lab, v, _ in runs},
                                   {lab: f for lab, _, f in runs}, ylabel="||S|| (mm)",
                                   title=f"Convergence ({result.method})")
        written["convergence"] = F.save_figure(fig, figdir / "convergence.png", force=True)
        rejected = any(not f for _, _, fl in runs for f in fl)
        rep.add_figure(written["convergence"], caption=(
            "Norm of the residual vector S per iteration, "
            + ("one line per solver run" if len(runs) > 1 else "one solver run")
            + ("; red crosses: rejected steps" if rejected else "")))
    trows = [[r.iteration, f"{r.residual_norm:.6g}",
              "" if not np.isfinite(r.residual_norm_after) else f"{r.residual_norm_after:.6g}",
              "" if not np.isfinite(r.max_abs_eta) else f"{r.max_abs_eta:.3g}", r.rank,
              "yes" if r.accepted else "no", r.reason] for r in result.iterations]
    if trows:
        rep.add_table(["iteration", "||S|| (mm)", "||S'|| (mm)", "max|eta|", "rank",
                       "accepted", "note"], trows, caption=f"Iterations. Solver: "
                      f"{result.message}")
    else:
        rep.add_paragraph("No iteration history was recorded.")

    rep.add_heading("Residuals")
    fig = F.residual_histogram(outcomes.residual_before_mm, outcomes.residual_after_mm)
    written["residual_histogram"] = F.save_figure(fig, figdir / "residual_histogram.png",
                                                  force=True)
    rep.add_figure(written["residual_histogram"], caption="Residuals (measured - model) "
                   "with the nominal model and with the fit, in-sample")
    if not outcomes.circles:
        return
    rep.add_heading("Circles")
    crow = []
    fitted = getattr(outcomes, "fitted", None)
    flags = fitted.centres_fitted if fitted is not None else {}
    for o in outcomes.circles:
        shift = centre_shift_text(o.identified_centre_mm, o.centre_mm, flags.get(o.name))
        crow.append([o.name, o.direction.upper(), f"{1e3 * o.re_before_mm:.2f}",
                     f"{1e3 * o.re_after_mm:.2f}", f"{1e3 * o.g_before_mm:.2f}",
                     f"{1e3 * o.g_after_mm:.2f}", f"{1e3 * o.residual_rms_before_mm:.3f}",
                     f"{1e3 * o.residual_rms_after_mm:.3f}", shift,
                     "held out" if o.held_out else "in-sample"])
    rep.add_table(["circle", "direction", "RE before, measured (µm)",
                   "RE after, predicted (µm)", "G before, measured (µm)",
                   "G after, predicted (µm)", "residual RMS, nominal (µm)",
                   "residual RMS of the fit (µm)", "centre ball: identified - nominal (µm)",
                   "prediction"], crow, caption="Every circle: before measured, after "
                  "predicted (a re-measurement with compensated commands); a centre "
                  "coordinate the fit held is shown as held (the model's rigid placement "
                  "moves it with the model, which no ball-bar reading determines)")


def write_failure_report(
    out_dir: str | os.PathLike,
    campaign,
    reason: str,
    *,
    identifiability=None,
    lines=None,
    force: bool = False,
    title: str | None = None,
) -> dict[str, Path]:
    """Render what a calibration that failed (nothing identifiable, solver failure)
    learned into ``out_dir``: ``report.html`` with the reason, the identifiability section
    (``identifiability``: an analysis at the nominal model or its dict) and the
    interferometer ``lines`` (:func:`dbbcal.workflow.outcomes.line_figures`) if given, and
    its figures. ``results.json`` is :func:`dbbcal.workflow.calibration_files.
    failure_results`; :func:`dbbcal.report.folders.write_failure_folder` writes both."""
    out = prepare_output_dir(out_dir, force)
    figdir = out / "figures"
    figdir.mkdir(exist_ok=True)
    written: dict[str, Path] = {}
    ident = None
    if identifiability is not None:
        ident = (identifiability.to_json_dict() if hasattr(identifiability, "to_json_dict")
                 else dict(identifiability))
    rep = _new_report(campaign, title)
    rep.add_heading("Calibration failed")
    rep.add_paragraph(reason)
    rep.add_paragraph("No calibrated robot was written. What the analysis found is below: "
                      "add set-ups that determine the parameters (other planes, heights, "
                      "tool orientations or bar lengths) and check them with "
                      "dbbcal identifiability before measuring again.")
    if ident is not None:
        add_identifiability_section(rep, ident, campaign.robot, figdir, written)
    if lines:
        _lines_section(rep, lines, figdir, written)
    written["report.html"] = rep.write(out / "report.html", force=True)
    return written
