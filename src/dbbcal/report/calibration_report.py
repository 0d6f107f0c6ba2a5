"""The calibration report: ``report.html``, ``results.json``, ``calibrated_robot.toml`` and
the figures, written into one output folder from a calibration result and its campaign.

What "before" and "after" mean here (the report says it too):

* **residuals**: measured minus predicted readings, mm; *before* with the nominal robot
  and the nominal set-up (centre balls as written in the campaign), *after* with the
  calibrated robot and the identified set-up;
* **per-circle profiles**: *before* is the measured profile (bar length + reading, or the
  measured position, about the nominal centre); *after* is the profile **predicted** for
  a re-measurement with compensated joint commands on the circle about the identified
  centre ball: the bar length plus what the calibrated model could not explain (the
  residual after). For position data it is ``commanded point + residual after`` about the
  nominal centre. A real re-measurement (``dbbcal verify``) is the check of that
  prediction; it also carries whatever set-up error the new set-up has.

Roundness error RE = max - min radius about the nominal centre (the paper's figure; it
includes the eccentricity of a centre-ball set-up error); G = ISO 230-4 circular
deviation about the least-squares centre (eccentricity removed). Both are reported.
"""

from __future__ import annotations

import html
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = [
    "PLAUSIBLE_CENTRE_SHIFT_MM",
    "PLAUSIBLE_CHANGE_DEG",
    "PLAUSIBLE_CHANGE_MM",
    "CircleOutcome",
    "circle_outcomes",
    "convergence_series",
    "identified_setup",
    "param_table",
    "plausibility_warnings",
    "results_json_text",
    "write_calibration_report",
    "write_failure_report",
]


@dataclass
class CircleOutcome:
    """Before/after of one circle test (mm, rad).

    ``residual_before_mm`` / ``residual_after_mm`` are the (rows,) residuals of its block
    (component-major for position data); ``radius_*_mm`` the (N,) profiles about the
    nominal centre; ``re_*_mm`` their roundness errors (after: predicted).
    """

    name: str
    kind: str
    centre_mm: np.ndarray
    angle_rad: np.ndarray
    radius_before_mm: np.ndarray
    radius_after_mm: np.ndarray
    residual_before_mm: np.ndarray
    residual_after_mm: np.ndarray
    identified_centre_mm: np.ndarray | None

    @property
    def re_before_mm(self) -> float:
        return float(self.radius_before_mm.max() - self.radius_before_mm.min())

    @property
    def re_after_mm(self) -> float:
        return float(self.radius_after_mm.max() - self.radius_after_mm.min())

    @property
    def g_before_mm(self) -> float:
        """ISO 230-4 circular deviation (LSC centre) of the measured profile, mm."""
        from dbbcal.metrology.circle import lsc

        return float(lsc(self.angle_rad, self.radius_before_mm).roundness_mm)

    @property
    def g_after_mm(self) -> float:
        """ISO 230-4 circular deviation (LSC centre) of the predicted profile, mm."""
        from dbbcal.metrology.circle import lsc

        return float(lsc(self.angle_rad, self.radius_after_mm).roundness_mm)


def circle_outcomes(campaign, calibrated_model, nuisance_after: dict[str, np.ndarray],
                    bar_offset_mm: float = 0.0) -> tuple[list[CircleOutcome], np.ndarray,
                                                          np.ndarray]:
    """Per-circle outcomes and all residuals (before, after), from the models.

    Parameters
    ----------
    campaign:
        The (resolved or not) :class:`~dbbcal.calibration.campaign.Campaign`; its robot is
        the nominal model.
    calibrated_model:
        The calibrated :class:`~dbbcal.RobotModel` (same parameter layout).
    nuisance_after:
        ``{set-up name: identified nuisance}``: centre ball (3,) mm for DBB circles, the
        reading zero (1,) mm for interferometer lines; missing entries keep the nominal.
    bar_offset_mm:
        Identified bar-length offset (0 when not fitted).

    Returns
    -------
    (outcomes, residual_before (m,), residual_after (m,)): residuals in mm, unweighted.
    """
    from dbbcal.calibration.observations import ObservationModel, blocks_from_campaign
    from dbbcal.metrology.circle_io import plane_axes

    camp = campaign.resolved()
    nominal = camp.robot
    blocks = blocks_from_campaign(camp)
    cols = np.arange(len(nominal.params))
    obs = ObservationModel(nominal, blocks, columns=cols, bar_offset=bar_offset_mm != 0.0)
    nuis_after = obs.nuisance_from(nuisance_after, bar_offset_mm)
    r_before = obs.residuals(nominal.params, obs.nuisance0) / obs.weights
    r_after = obs.residuals(np.asarray(calibrated_model.params), nuis_after) / obs.weights
    rb_by = obs.block_residuals(r_before)
    ra_by = obs.block_residuals(r_after)
    nuis_by = obs.nuisance_of(nuis_after)
    L = camp.bar_length_mm
    outcomes = []
    for c in camp.circles:
        t, radius_before = c.data.profile(nominal_length_mm=L, centre_mm=c.centre_mm,
                                          plane=c.plane)
        cmd = c.commanded_points(L)
        e = ra_by[c.name]
        iu, iv, _ = plane_axes(c.plane)
        if c.kind == "dbb":
            # compensated commands on the circle about the identified centre ball: the
            # bar then reads what the calibrated model could not explain
            radius_after = L + e
            ident_centre = np.asarray(nuis_by.get(c.name, c.centre_mm), float)
        else:
            nc = 2 if c.kind == "xy" else 3
            p_after = cmd.copy()
            p_after[:, :nc] += e.reshape(nc, -1).T
            d = p_after - c.centre_mm
            radius_after = np.hypot(d[:, iu], d[:, iv])
            ident_centre = None
        outcomes.append(CircleOutcome(c.name, c.kind, c.centre_mm, t, radius_before,
                                      radius_after, rb_by[c.name], e, ident_centre))
    return outcomes, r_before, r_after


def _safe(name: str) -> str:
    keep = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)
    return keep or "unnamed"


def _fmt_um(v: float | None) -> str:
    return "" if v is None or not math.isfinite(v) else f"{1e3 * v:.3f}"


def _rms(v: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.asarray(v) ** 2))) if np.size(v) else 0.0


def _clean(o):
    """JSON-safe copy: numpy to Python, non-finite floats to None."""
    if isinstance(o, dict):
        return {str(k): _clean(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_clean(v) for v in o]
    if isinstance(o, np.ndarray):
        return _clean(o.tolist())
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, float | np.floating):
        return float(o) if math.isfinite(o) else None
    return o


def results_json_text(results: dict) -> str:
    """``results`` as strict JSON text (NaN and inf written as null)."""
    return json.dumps(_clean(results), indent=2, allow_nan=False) + "\n"


def _identifiability_section(rep, ident: dict, robot, figdir: Path, written: dict) -> None:
    from dbbcal.report import figures as F

    rep.add_heading("Identifiability")
    identifiable = list(ident.get("identifiable", []))
    considered = identifiable + list(ident.get("unidentifiable", []))
    ordered = [n for n in robot.param_names if n in considered]
    ok = [n in set(identifiable) for n in ordered]
    tol = ident.get("tolerance") or {}
    sv = [float(v) for v in ident.get("singular_values") or [] if v is not None]
    tol_abs = None
    if sv and isinstance(tol, dict) and tol.get("rtol") is not None:
        tol_abs = float(tol["rtol"]) * max(sv)
    fig = F.identifiability_figure(ordered, ok, sv or None, tol_abs,
                                   title=f"Identifiability: rank {ident.get('rank', '?')} "
                                   f"({ident.get('considered', 'parameters')})")
    written["identifiability"] = F.save_figure(fig, figdir / "identifiability.png", force=True)
    rep.add_figure(written["identifiability"],
                   caption="Singular values of the scaled Jacobian (dashed: rank tolerance) "
                   "and the identifiable parameters")
    kv = {"considered": ident.get("considered", ""),
          "rank": ident.get("rank"),
          "condition number": ident.get("condition_number")
          if ident.get("condition_number") is not None else "not defined (nothing identifiable)",
          "identifiable": ", ".join(identifiable) or "-",
          "not identifiable (held at nominal)": ", ".join(ident.get("unidentifiable", []))
          or "-",
          "set-up (nuisance) parameters": len(ident.get("nuisance", []))}
    if ident.get("nuisance_unidentifiable"):
        kv["set-up parameters held at nominal"] = ", ".join(ident["nuisance_unidentifiable"])
    if isinstance(tol, dict) and tol.get("reason"):
        kv["rank tolerance"] = tol["reason"]
    obs_idx = ident.get("observability") or {}
    if obs_idx:
        kv["observability indices"] = ", ".join(
            f"{k} {v:.4g}" for k, v in obs_idx.items() if isinstance(v, int | float))
    rep.add_key_values(kv)
    if ident.get("relations"):
        rows = [[k, " ".join(f"{c:+.4g}*{n}" for n, c in v.items()) or "0"]
                for k, v in ident["relations"].items()]
        rep.add_table(["parameter", "acts as (combination of identifiable parameters)"], rows,
                      caption="Related parameters: their errors are absorbed by these "
                      "combinations")


def _lines_section(rep, campaign, figdir: Path, written: dict) -> None:
    import warnings

    from dbbcal.errors import InputError
    from dbbcal.metrology.interferometer import iso230_2, paper_range_std
    from dbbcal.report import figures as F

    rep.add_heading("Laser interferometer")
    iso_cols = {}
    rows = []
    for ln in campaign.lines:
        d = ln.data
        rng_mm, std_mm = paper_range_std(d)
        rows.append([ln.name, f"{1e3 * rng_mm:.2f}", f"{1e3 * std_mm:.2f}"])
        fig = F.interferometer_figure(d.target_mm, d.deviation_mm, d.direction,
                                      axis_name=ln.name)
        p = F.save_figure(fig, figdir / f"interferometer_{_safe(ln.name)}.png", force=True)
        written[f"interferometer_{ln.name}"] = p
        rep.add_figure(p, caption=f"{ln.name}: positional deviation (measured)")
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                iso_cols[ln.name] = iso230_2(d)
        except InputError as exc:
            rep.add_paragraph(f"{ln.name}: no ISO 230-2 figures ({exc})")
    rep.add_table(["line", "range (um)", "std (um)"], rows,
                  caption="Range and std (ddof = 1) of the measured deviations")
    if iso_cols:
        h, r = F.iso230_2_rows(iso_cols)
        rep.add_table(h, r, caption="ISO 230-2:2006 figures of the measured lines")


def _new_report(campaign, title: str | None):
    from dbbcal.report.html import Report

    return Report(title or f"Calibration of {campaign.robot.name}",
                  f"campaign {campaign.source}: {len(campaign.circles)} circle(s), "
                  f"{len(campaign.lines)} line(s), bar {campaign.bar_length_mm:g} mm")


def _campaign_name(campaign) -> str:
    src = Path(str(campaign.source))
    return campaign.name or (src.resolve().parent.name if src.exists() else src.stem)


def convergence_series(result) -> tuple[list[float], list[bool]]:
    """||S|| at the start, at the start of every iteration and at the end, with the
    acceptance flags (the paper's method) or one point per Jacobian evaluation (LM), from a
    :class:`~dbbcal.calibration.identify.CalibrationResult` (unit weights: ||S|| in mm)."""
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


def param_table(result) -> dict:
    """Parameter table data of a CalibrationResult: names, nominal, identified, std,
    identifiable (fitted), is_length."""
    robot = result.nominal
    return {"names": list(result.param_names),
            "nominal": np.asarray(result.nominal_values, float),
            "identified": np.asarray(result.identified_values, float),
            "std": [None if not np.isfinite(v) else float(v) for v in result.std],
            "identifiable": np.asarray(result.fitted, bool),
            "is_length": [bool(robot.is_length[robot.param_index[n]])
                          for n in result.param_names]}


def identified_setup(result) -> tuple[dict[str, np.ndarray], float]:
    """Identified set-up of a CalibrationResult: ``{set-up: centre (3,) or zero (1,)}``
    and the bar-length offset (0 if not fitted)."""
    out: dict[str, np.ndarray] = dict(result.centres_mm())
    offset = 0.0
    for n, v in zip(result.nuisance_names, result.nuisance_values, strict=True):
        if n.endswith(":zero"):
            out[n[: -len(":zero")]] = np.array([float(v)])
        elif n == "bar_length_offset":
            offset = float(v)
    return out, offset


PLAUSIBLE_CHANGE_MM = 5.0
"""A length change beyond this (mm) is flagged: manufacturing and assembly errors of
industrial arms are tenths of a millimetre, so a change of several millimetres means a
degenerate fit (a weakly determined parameter ran away), not a robot error."""
PLAUSIBLE_CHANGE_DEG = 1.0
"""An angle change beyond this (deg) is flagged, for the same reason (real errors are
hundredths of a degree)."""
PLAUSIBLE_CENTRE_SHIFT_MM = 5.0
"""An identified centre ball this far (mm) from its nominal position is flagged: the set-up
puts it within about a millimetre."""


def plausibility_warnings(result, campaign) -> list[str]:
    """Warnings about a result that fits the data but is physically implausible: the fit
    made the residuals worse, a parameter changed by more than
    :data:`PLAUSIBLE_CHANGE_MM` / :data:`PLAUSIBLE_CHANGE_DEG`, or an identified centre ball
    lies more than :data:`PLAUSIBLE_CENTRE_SHIFT_MM` from its nominal position (the
    campaign's ``centre``)."""
    out = []
    if result.residual_rms_after_mm > result.residual_rms_before_mm * (1 + 1e-9):
        out.append(f"the fit made the residuals worse: RMS {result.residual_rms_before_mm:.6g} "
                   f"mm before, {result.residual_rms_after_mm:.6g} mm after")
    robot = result.nominal
    big = []
    for n, v0, v in zip(result.param_names, result.nominal_values, result.identified_values,
                        strict=True):
        d = float(v - v0)
        if robot.is_length[robot.param_index[n]]:
            if abs(d) > PLAUSIBLE_CHANGE_MM:
                big.append(f"{n} {d:+.4g} mm")
        elif abs(math.degrees(d)) > PLAUSIBLE_CHANGE_DEG:
            big.append(f"{n} {math.degrees(d):+.4g} deg")
    if big:
        out.append("implausibly large parameter changes (" + ", ".join(big) + "): the fit is "
                   "probably degenerate (a weakly determined parameter ran away); do not "
                   "compensate with this model. Try --joints ik, --noise/--max-std, or add "
                   "set-ups (dbbcal identifiability)")
    nominal = {c.name: np.asarray(c.centre_mm, float) for c in campaign.circles}
    far = []
    for name, c in result.centres_mm().items():
        if name in nominal:
            shift = float(np.linalg.norm(np.asarray(c) - nominal[name]))
            if shift > PLAUSIBLE_CENTRE_SHIFT_MM:
                far.append(f"{name} {shift:.4g} mm")
    if far:
        out.append("identified centre balls implausibly far from their nominal positions ("
                   + ", ".join(far[:6]) + (f" and {len(far) - 6} more" if len(far) > 6 else "")
                   + "): a set-up places them within about a millimetre; the fit is probably "
                   "degenerate")
    return out


def write_calibration_report(
    out_dir: str | os.PathLike,
    result,
    campaign,
    *,
    force: bool = False,
    progress=None,
    extra: dict | None = None,
    title: str | None = None,
    warnings: list[str] | None = None,
    refused: str = "",
) -> dict[str, Path]:
    """Write the calibration report folder of ``result`` (a
    :class:`~dbbcal.calibration.identify.CalibrationResult`) on ``campaign``.

    Files: ``results.json`` (``result.to_json_dict()``: DESIGN.md keys; plus ``circles``
    (per circle: RE measured before, RE predicted after, residual RMS, identified centre),
    ``summary``, ``status``, ``files`` and the entries of ``extra``),
    ``calibrated_robot.toml``, ``report.html`` and ``figures/*.png``.

    Parameters
    ----------
    out_dir:
        Output folder (created; a non-empty existing one only with ``force``; every file
        is written atomically).
    progress:
        Optional ``(iterable, label) -> iterable`` (a progress bar).
    extra:
        More top-level keys for ``results.json`` (e.g. the command's options).
    warnings:
        Messages shown at the top of the report and kept in ``status.warnings`` (e.g.
        :func:`plausibility_warnings`).
    refused:
        Why the model must not be used (not converged, rejected by ``--strict``, not
        better than nominal on held-out set-ups, ...): then no ``calibrated_robot.toml``
        is written, ``status.ok`` is False and ``status.model_written`` says so.

    Returns
    -------
    ``{label: path}`` of every file written.
    """
    from dbbcal.fileio import prepare_output_dir
    from dbbcal.report import figures as F

    wrap = progress or (lambda it, label: it)
    out = prepare_output_dir(out_dir, force)
    figdir = out / "figures"
    figdir.mkdir(exist_ok=True)
    written: dict[str, Path] = {}
    robot = campaign.robot
    ident = result.identifiability.to_json_dict()
    nuis, bar_offset_mm = identified_setup(result)
    outcomes, r_before, r_after = circle_outcomes(campaign, result.calibrated, nuis,
                                                  bar_offset_mm)

    if not refused:
        result.calibrated.to_toml(out / "calibrated_robot.toml", force=True)
        written["calibrated_robot.toml"] = out / "calibrated_robot.toml"
        # the nominal robot beside it, so that `dbbcal compensate` knows what was calibrated
        robot.to_toml(out / "nominal_robot.toml", force=True)
        written["nominal_robot.toml"] = out / "nominal_robot.toml"
    res = result.to_json_dict()
    worse = result.residual_rms_after_mm > result.residual_rms_before_mm * (1 + 1e-9)
    res["status"] = {"ok": bool(result.converged) and not worse and not refused,
                     "converged": bool(result.converged),
                     "message": result.message, "warnings": list(warnings or []),
                     "model_written": not refused}
    res["status"]["state"] = ("calibrated" if not refused else
                              "not-applied" if not getattr(result, "applied", True)
                              else "refused")
    if refused:
        res["status"]["why_no_model"] = refused
    res["circles"] = [{"name": o.name, "kind": o.kind,
                       "centre_mm": [float(v) for v in o.centre_mm],
                       "identified_centre_mm": None if o.identified_centre_mm is None
                       else [float(v) for v in o.identified_centre_mm],
                       "re_before_mm": o.re_before_mm,
                       "re_after_predicted_mm": o.re_after_mm,
                       "G_before_mm": o.g_before_mm,
                       "G_after_predicted_mm": o.g_after_mm,
                       "residual_rms_before_mm": _rms(o.residual_before_mm),
                       "residual_rms_after_mm": _rms(o.residual_after_mm)}
                      for o in outcomes]
    res.update(extra or {})

    rep = _new_report(campaign, title)
    rep.add_heading("Summary")
    rms = res["residual_rms_mm"]
    n_ident = len(ident.get("identifiable", []))
    n_all = n_ident + len(ident.get("unidentifiable", []))
    kv = {"campaign": _campaign_name(campaign), "robot": robot.name,
          "method": {"lm": "Levenberg-Marquardt", "paper": "the paper's iterative least "
                     "squares"}.get(result.method, result.method),
          "status": ("converged" if result.converged else "NOT converged")
          + (f" ({result.message})" if result.message else ""),
          "readings": int(r_before.size),
          "residual RMS before (um)": _fmt_um(rms.get("before")),
          "residual RMS after (um)": _fmt_um(rms.get("after")),
          "identifiable parameters": f"{n_ident} of {n_all} considered"}
    if outcomes:
        rb = np.array([o.re_before_mm for o in outcomes])
        ra = np.array([o.re_after_mm for o in outcomes])
        kv["mean RE before, measured (um)"] = f"{1e3 * rb.mean():.2f}"
        kv["mean RE after, predicted (um)"] = f"{1e3 * ra.mean():.2f}"
        res["summary"] = {"re_mean_before_mm": float(rb.mean()),
                          "re_std_before_mm": float(rb.std(ddof=1)) if rb.size > 1 else 0.0,
                          "re_mean_after_predicted_mm": float(ra.mean()),
                          "re_std_after_predicted_mm": float(ra.std(ddof=1))
                          if ra.size > 1 else 0.0,
                          "G_mean_before_mm": float(np.mean([o.g_before_mm for o in outcomes])),
                          "G_mean_after_predicted_mm": float(np.mean([o.g_after_mm
                                                                     for o in outcomes]))}
        kv["mean G before, measured (um)"] = f"{1e3 * res['summary']['G_mean_before_mm']:.2f}"
        kv["mean G after, predicted (um)"] = (
            f"{1e3 * res['summary']['G_mean_after_predicted_mm']:.2f}")
    rep.add_key_values(kv)
    if refused:
        rep.add_html("<p class='warning'><strong>No calibrated robot was written:</strong> "
                     f"{html.escape(refused)}</p>")
    for w in warnings or []:
        rep.add_html(f"<p class='warning'><strong>Warning:</strong> {html.escape(w)}</p>")
    rep.add_paragraph(
        "Residuals are measured minus predicted readings: before with the nominal robot and "
        "the set-up as written in the campaign, after with the calibrated robot and the "
        "identified set-up (centre balls). The 'after' circles are predictions of a "
        "re-measurement with compensated joint commands on the circle about the identified "
        "centre ball (bar length plus the residual after); measure them with dbbcal "
        "compensate and dbbcal verify. RE = max - min radius about the nominal centre (the "
        "paper's figure, which includes the eccentricity of a centre-ball set-up error); "
        "G = ISO 230-4 circular deviation about the least-squares centre.")

    _identifiability_section(rep, ident, robot, figdir, written)

    rep.add_heading("Parameters")
    pt = param_table(result)
    headers, rows = F.parameter_rows(pt["names"], pt["nominal"], pt["identified"], pt["std"],
                                     pt["identifiable"], pt["is_length"])
    rep.add_table(headers, rows, caption="Nominal and identified parameters (std: standard "
                  "error from the covariance scaled by the residual variance; an identified "
                  "value estimates the combination its parameter stands for)")
    fig = F.parameter_figure(pt["names"], pt["nominal"], pt["identified"], pt["std"],
                             pt["identifiable"], pt["is_length"])
    written["parameters"] = F.save_figure(fig, figdir / "parameters.png", force=True)
    rep.add_figure(written["parameters"], caption="Identified minus nominal, +-2 std")

    rep.add_heading("Convergence")
    norms, accepted = convergence_series(result)
    if len(norms) > 1:
        fig = F.convergence_figure(norms, accepted, ylabel="||S|| (mm)",
                                   title=f"Convergence ({result.method})")
        written["convergence"] = F.save_figure(fig, figdir / "convergence.png", force=True)
        rep.add_figure(written["convergence"], caption="Norm of the residual vector S per "
                       "iteration (red crosses: rejected steps)")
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
    fig = F.residual_histogram(r_before, r_after)
    written["residual_histogram"] = F.save_figure(fig, figdir / "residual_histogram.png",
                                                  force=True)
    rep.add_figure(written["residual_histogram"], caption="Residuals before and after")

    if outcomes:
        rep.add_heading("Circles")
        names = [o.name for o in outcomes]
        rb_l = [o.re_before_mm for o in outcomes]
        ra_l = [o.re_after_mm for o in outcomes]
        fig = F.plane_bars(names, rb_l, ra_l, title="Roundness error per circle (before: "
                           "measured; after: predicted)")
        written["plane_bars"] = F.save_figure(fig, figdir / "plane_bars.png", force=True)
        rep.add_figure(written["plane_bars"], caption="Roundness error per circle")
        mc, mn, mb, ma = F.merge_by_centre([o.centre_mm for o in outcomes], names, rb_l, ra_l)
        if len(mn) >= 2:
            fig = F.roundness_map(mc, mb, ma, mn,
                                  title="Roundness error over the working plane (um): "
                                  "measured before, predicted after"
                                  + (" (mean of the runs at each centre)"
                                     if len(mn) < len(names) else ""))
            written["roundness_map"] = F.save_figure(fig, figdir / "roundness_map.png",
                                                     force=True)
            rep.add_figure(written["roundness_map"], caption="Roundness map")
        crow = []
        for o in outcomes:
            shift = ("" if o.identified_centre_mm is None else
                     ", ".join(f"{1e3 * v:+.1f}" for v in o.identified_centre_mm - o.centre_mm))
            crow.append([o.name, o.kind, f"{1e3 * o.re_before_mm:.2f}",
                         f"{1e3 * o.re_after_mm:.2f}", f"{1e3 * o.g_before_mm:.2f}",
                         f"{1e3 * o.g_after_mm:.2f}", f"{1e3 * _rms(o.residual_before_mm):.3f}",
                         f"{1e3 * _rms(o.residual_after_mm):.3f}", shift])
        rep.add_table(["circle", "data", "RE before (um)", "RE after, predicted (um)",
                       "G before (um)", "G after, predicted (um)",
                       "residual RMS before (um)", "residual RMS after (um)",
                       "centre ball: identified - nominal (um)"], crow)
        for o in wrap(outcomes, "drawing circles"):
            path = figdir / f"polar_{_safe(o.name)}.png"
            F.polar_before_after(path, o.angle_rad, o.radius_before_mm, o.radius_after_mm,
                                 campaign.bar_length_mm,
                                 title=f"{o.name}: measured (before), predicted (after)",
                                 force=True, dpi=90)
            written[f"polar_{o.name}"] = path
            rep.add_figure(path, caption=f"{o.name}: radial deviation, magnified")

    if campaign.lines:
        _lines_section(rep, campaign, figdir, written)

    return _finish(out, rep, res, written)


def _finish(out: Path, rep, res: dict, written: dict[str, Path]) -> dict[str, Path]:
    """List the files in ``res["files"]``, then write results.json and report.html."""
    from dbbcal.fileio import atomic_write_text

    files = {k: str(v.relative_to(out)) for k, v in written.items()}
    files.update({"report.html": "report.html", "results.json": "results.json"})
    res["files"] = files
    written["results.json"] = atomic_write_text(out / "results.json", results_json_text(res))
    written["report.html"] = rep.write(out / "report.html", force=True)
    return written


def write_failure_report(
    out_dir: str | os.PathLike,
    campaign,
    reason: str,
    *,
    identifiability=None,
    force: bool = False,
    extra: dict | None = None,
    title: str | None = None,
) -> dict[str, Path]:
    """What a calibration that failed (nothing identifiable, solver failure) learned:
    ``results.json`` (``status`` with the reason, the ``identifiability`` analysis when
    there is one) and ``report.html`` with the identifiability section and the reason.
    No calibrated robot is written."""
    from dbbcal.fileio import prepare_output_dir

    out = prepare_output_dir(out_dir, force)
    figdir = out / "figures"
    figdir.mkdir(exist_ok=True)
    written: dict[str, Path] = {}
    ident = None
    if identifiability is not None:
        ident = (identifiability.to_json_dict() if hasattr(identifiability, "to_json_dict")
                 else dict(identifiability))
    res = {"status": {"ok": False, "converged": False, "message": reason},
           "identifiability": ident, "params": {}, "residual_rms_mm": None, "iterations": []}
    res.update(extra or {})
    rep = _new_report(campaign, title)
    rep.add_heading("Calibration failed")
    rep.add_paragraph(reason)
    rep.add_paragraph("No calibrated robot was written. What the analysis found is below: "
                      "add set-ups that determine the parameters (other planes, heights, "
                      "tool orientations or bar lengths) and check them with "
                      "dbbcal identifiability before measuring again.")
    if ident is not None:
        _identifiability_section(rep, ident, campaign.robot, figdir, written)
    if campaign.lines:
        _lines_section(rep, campaign, figdir, written)
    return _finish(out, rep, res, written)
