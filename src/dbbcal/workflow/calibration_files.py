"""The data files of a calibration run: the contents of ``results.json`` (docs/formats.md)
assembled from a result and its outcomes, and the writing of ``results.json`` and the
calibrated robot's files into an output folder.

The report (:mod:`dbbcal.report.calibration_report`) renders the same results into
``report.html`` and ``figures/`` and computes nothing; :func:`dbbcal.write_report` puts
both into one folder, as ``dbbcal calibrate`` does.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from dbbcal.compensation.provenance import write_calibrated_robot
from dbbcal.fileio import atomic_write_text, json_text
from dbbcal.workflow.fitted_parameters import centre_fitted
from dbbcal.workflow.verdict import Verdict, change_pct

__all__ = ["calibration_results", "failure_results", "write_calibration_data",
           "write_results_json"]


def _circle_json(o, pred: dict | None = None) -> dict:
    pred = pred or {}
    std = {k: None if k not in pred else pred[k].std_mm for k in ("re", "G")}
    return {"name": o.name, "kind": o.kind, "direction": o.direction,
            "centre_mm": [float(v) for v in o.centre_mm],
            "identified_centre_mm": None if o.identified_centre_mm is None
            else [float(v) for v in o.identified_centre_mm],
            "re_before_mm": o.re_before_mm,
            "re_after_predicted_mm": o.re_after_mm,
            "re_after_predicted_std_mm": std["re"],
            "re_change_predicted_pct": change_pct(o.re_before_mm, o.re_after_mm),
            "G_before_mm": o.g_before_mm,
            "G_after_predicted_mm": o.g_after_mm,
            "G_after_predicted_std_mm": std["G"],
            "G_change_predicted_pct": change_pct(o.g_before_mm, o.g_after_mm),
            "before": o.before.to_json_dict(), "after": o.after.to_json_dict(),
            "after_source": o.after_source, "held_out": o.held_out,
            "prediction": {k: p.to_json_dict() for k, p in pred.items()},
            "residual_rms_before_mm": o.residual_rms_before_mm,
            "residual_rms_after_mm": o.residual_rms_after_mm}


def calibration_results(result, outcomes, *, extra: dict | None = None) -> dict:
    """The ``results.json`` of a calibration, without ``files``.

    ``result`` is the :class:`~dbbcal.identification.identify.CalibrationResult`,
    ``outcomes`` its :class:`~dbbcal.workflow.calibration_outcomes.CalibrationOutcomes`.
    Keys: ``result.to_json_dict()`` plus ``status`` (the verdict's,
    :meth:`~dbbcal.workflow.verdict.Verdict.status`: state, exit code, every warning, the
    classes that got worse), ``verdict`` (every judged class), ``circles`` (per circle:
    RE, G before and predicted after, residual RMS, identified centre, what the 'after'
    is, combination shares, which centre coordinates were fitted), ``fitted_parameters``
    (:class:`~dbbcal.workflow.fitted_parameters.FittedParameters`: the fitted
    combinations, each parameter's status; also ``params[].status``), ``setups`` (runs, H
    before/after, test conditions, the ranked ``diagnostics`` of the measured runs),
    ``headline``, ``summary`` (means over the circles), and the entries of ``extra`` (e.g.
    the command's ``campaign`` and ``options``).
    """
    res = result.to_json_dict()
    res["status"] = outcomes.verdict.status(result)
    res["verdict"] = outcomes.verdict.to_json_dict()
    res["circles"] = [_circle_json(o, outcomes.predictions.get(o.name))
                      for o in outcomes.circles]
    fitted = getattr(outcomes, "fitted", None)
    if fitted is not None:
        res["fitted_parameters"] = fitted.to_json_dict()
        for ch in fitted.changes:
            if ch.name in res["params"]:
                res["params"][ch.name]["status"] = ch.status
    held = centre_fitted(result)
    for c in res["circles"]:
        if c["name"] in held:
            c["identified_centre_fitted"] = list(held[c["name"]])
        if c["name"] in outcomes.shares:
            c["combination_shares"] = [p.to_json_dict() for p in outcomes.shares[c["name"]]]
    res["setups"] = [{"name": s.name, "circles": [o.name for o in s.runs],
                      "H_before_mm": s.H_before_mm, "H_after_mm": s.H_after_mm,
                      "conditions": dict(s.conditions)} for s in outcomes.setups]
    res["residual_rms_by_kind_mm"] = dict(outcomes.kinds)
    if outcomes.poses:
        res["poses"] = [p.to_json_dict() for p in outcomes.poses]
        res["tool_points"] = dict(outcomes.tool_points)
    diags = {d.name: d for d in getattr(outcomes, "diagnostics", [])}
    for s in res["setups"]:
        if s["name"] in diags:   # the ranked lists of the measured circles (um)
            s["diagnostics"] = diags[s["name"]].to_json_dict()
    head = outcomes.circle_figure_changes
    res["headline"] = head
    if outcomes.circles:
        rb = np.array([o.re_before_mm for o in outcomes.circles])
        ra = np.array([o.re_after_mm for o in outcomes.circles])
        res["summary"] = {"re_mean_before_mm": float(rb.mean()),
                          "re_std_before_mm": float(rb.std(ddof=1)) if rb.size > 1 else 0.0,
                          "re_mean_after_predicted_mm": float(ra.mean()),
                          "re_std_after_predicted_mm": float(ra.std(ddof=1))
                          if ra.size > 1 else 0.0,
                          "re_change_predicted_pct": change_pct(rb.mean(), ra.mean()),
                          "G_mean_before_mm": head["all"]["G_mean_before_mm"],
                          "G_mean_after_predicted_mm": head["all"]["G_mean_after_mm"],
                          "G_change_predicted_pct": head["all"]["G_change_pct"],
                          "after_source": head["after_source"]}
    res.update(extra or {})
    return res


def failure_results(reason: str, identifiability=None, extra: dict | None = None) -> dict:
    """The ``results.json`` of a calibration that failed (without ``files``): ``status``
    with the reason, the ``identifiability`` analysis at the nominal model when there is
    one (an :class:`~dbbcal.identification.identifiability.IdentifiabilityResult` or its
    dict), empty ``params``, and the entries of ``extra``."""
    ident = None
    if identifiability is not None:
        ident = (identifiability.to_json_dict() if hasattr(identifiability, "to_json_dict")
                 else dict(identifiability))

    status = dict(Verdict("failed", refusal=reason).status(), converged=False, message=reason)
    res = {"status": status,
           "identifiability": ident, "params": {}, "residual_rms_mm": None, "iterations": []}
    res.update(extra or {})
    return res


def write_results_json(out_dir: str | os.PathLike, results: dict,
                       written: dict[str, Path]) -> Path:
    """Write ``results`` as ``results.json`` into ``out_dir`` (strict JSON, atomically),
    with ``files``: every file of ``written`` (``{label: path}``) relative to the folder,
    and ``results.json`` itself. Adds the path to ``written`` and returns it."""
    out = Path(out_dir)
    files = {k: str(Path(v).relative_to(out)) for k, v in written.items()}
    files["results.json"] = "results.json"
    results = dict(results, files=files)
    written["results.json"] = atomic_write_text(out / "results.json",
                                                json_text(results, indent=2) + "\n",
                                                force=True)
    return written["results.json"]


def write_calibration_data(out_dir: str | os.PathLike, result, campaign, results: dict, *,
                           refused: str = "", campaign_file: str | os.PathLike | None = None,
                           options: dict | None = None,
                           written: dict[str, Path] | None = None) -> dict[str, Path]:
    """Write the data files of a calibration into the existing folder ``out_dir``:
    unless ``refused``, ``calibrated_robot.toml`` with its provenance, the rounded table
    and the controller corrections
    (:func:`~dbbcal.compensation.provenance.write_calibrated_robot`) and
    ``nominal_robot.toml`` (so that ``dbbcal compensate`` knows what was calibrated);
    then ``results.json`` listing these files and those already in ``written`` (e.g. the
    report's). Returns ``{label: path}`` of every file (``written`` updated)."""
    out = Path(out_dir)
    written = {} if written is None else written
    if not refused:
        src = None if campaign_file is None else Path(campaign_file)
        written.update(write_calibrated_robot(out, result, campaign,
                                              src if src is not None and src.is_file()
                                              else None, options=options))
        nominal = campaign.robot
        if getattr(campaign, "tool_points", None):    # the points as the campaign drew them
            nominal = nominal.with_tool_points({**nominal.tool_points, **campaign.tool_points})
        nominal.to_toml(out / "nominal_robot.toml", force=True)
        written["nominal_robot.toml"] = out / "nominal_robot.toml"
    write_results_json(out, results, written)
    return written
