"""The headline and the overview pages of the calibration report: render the headline of
:func:`dbbcal.workflow.circle_figure_changes.circle_figure_changes`, the roundness maps of
the set-ups, the parameter table, the identifiability summary and the workspace map of the
predicted change."""

from __future__ import annotations

import html
import math

import numpy as np

from dbbcal.report import figures as F
from dbbcal.report.identifiability_section import add_identifiability_section
from dbbcal.report.parameter_section import add_parameter_section
from dbbcal.report.setup_figures import outcome_bars, workspace_figure

__all__ = ["add_headline", "add_overview", "headline_kv"]


def _um(v, digits: int = 1) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{1e3 * v:.{digits}f}"


def _pct(b, a) -> str:
    """The signed change after relative to before (-x %: the figure fell by x %)."""
    if b is None or a is None or b == 0:
        return "-"
    return f"{100.0 * (a - b) / b:+.1f} %"


def headline_kv(rms: dict, ident: dict, fitted_combinations: int | None = None) -> dict:
    """Residual RMS, structural rank and fitted-combinations lines of the headline."""
    n_all = len(ident.get("identifiable", [])) + len(ident.get("unidentifiable", []))
    kv = {"residual RMS before -> after, in-sample (µm)":
          f"{_um(rms.get('before'), 2)} -> {_um(rms.get('after'), 2)}",
          "structural rank": f"{ident.get('rank')} of {n_all} parameters considered"}
    if fitted_combinations is not None:
        kv["fitted combinations"] = str(fitted_combinations)
    return kv


def add_headline(rep, head: dict, kv: dict, warnings: list[str], verdict: str = "") -> None:
    """The first section: the verdict (the state and exit code of the run), every warning
    (plausibility, then each judged class that got worse: the same list as results.json
    ``status.warnings`` and the command line's), G and RE per direction, held-out
    figures (or the statement that there are none), hysteresis, re-centring."""
    rep.add_heading("Headline")
    if verdict:
        css = " class='warning'" if warnings or "no model" in verdict else ""
        rep.add_html(f"<p{css}><strong>Verdict:</strong> {html.escape(verdict)}</p>")
    if warnings:
        items = "".join(f"<li>{html.escape(w)}</li>" for w in warnings)
        rep.add_html(f"<div class='warning'><strong>Warnings</strong><ul>{items}</ul></div>")
    if not head["all"]["circles"]:
        rep.add_paragraph("This campaign has no ball-bar circles, so G and RE do not "
                          "apply. Its held-out figures, where it has them, are the "
                          "cross-validation's (section 'Selection by cross-validation'), "
                          "its residuals per kind of reading those of the section of "
                          "that name.")
        rep.add_key_values(dict(kv))
        return
    if not head.get("worse_first"):
        rep.add_paragraph("Nothing got worse: G, RE and H decrease on every circle and "
                          "set-up (predicted).")
    rows = []
    blocks = [*head["by_direction"].items(), ("all", head["all"])]
    if head.get("held_out"):
        blocks.append(("held out only", head["held_out"]))
    for label, b in blocks:
        rows.append([label.upper() if label in ("ccw", "cw") else label, b["circles"],
                     _um(b["G_mean_before_mm"]), _um(b["G_mean_after_mm"]),
                     _pct(b["G_mean_before_mm"], b["G_mean_after_mm"]),
                     f"{len(b['G_worse'])} of {b['circles']}",
                     _um(b["RE_mean_before_mm"]), _um(b["RE_mean_after_mm"]),
                     _pct(b["RE_mean_before_mm"], b["RE_mean_after_mm"]),
                     f"{len(b['RE_worse'])} of {b['circles']}",
                     _um(b["recentring_part_of_RE_change_mm"])])
    rep.add_table(["circles", "count", "mean G before, measured (µm)",
                   "mean G after, predicted (µm)", "G change", "G worse",
                   "mean RE before, measured (µm)", "mean RE after, predicted (µm)",
                   "RE change", "RE worse", "re-centring part of the RE change (µm)"], rows,
                  caption="ISO 230-4 circular deviation G (least-squares centre) and the "
                  "paper's RE (nominal centre), per direction. Before: measured; after: "
                  f"{head['after_source']}. Changes are after relative to before: -x % "
                  "means the figure fell by x %")
    if not head.get("held_out"):
        rep.add_html("<p class='warning'><strong>No held-out figures.</strong> Every "
                     "'after' above is an in-sample prediction: the model was fitted to "
                     "these very circles, so it flatters. Cross-validated figures (each "
                     "circle predicted by a model fitted without it) replace them where "
                     "the calibration supplies them; a re-measurement (dbbcal compensate, "
                     "dbbcal verify) is the real test.</p>")
    kv = dict(kv)
    if head.get("H_mean_before_mm") is not None:
        kv["mean hysteresis H before (measured) -> after (predicted) (µm)"] = (
            f"{_um(head['H_mean_before_mm'])} -> {_um(head['H_mean_after_mm'])}")
    rep.add_key_values(kv)
    rep.add_paragraph(
        "RE = max - min radius about the nominal centre (the paper's figure, which includes "
        "the eccentricity of a centre-ball set-up error); G = ISO 230-4 circular deviation "
        "about the least-squares centre. The re-centring part of the RE change is "
        "(RE - G) after minus (RE - G) before, averaged (negative: re-centring lowers RE): "
        "the part of the RE change that the identified centre ball alone gives, not the "
        "robot model. The 'after' circles are "
        "predictions of a re-measurement with compensated joint commands on the circle "
        "about the identified centre ball (bar length plus the residual after, plus the "
        "servo's lags, which compensation does not remove).")


def add_overview(rep, outcomes, campaign, ident: dict, figdir, written: dict) -> None:
    """Overview: the maps, the parameter table, the workspace map and identifiability."""
    rep.add_heading("Overview")
    setups = outcomes.setups
    names = [s.name for s in setups]
    cents = np.array([s.runs[0].centre_mm for s in setups])
    for key, label, get_b, get_a in (
            ("G", "circular deviation G (ISO 230-4)", lambda o: o.g_before_mm,
             lambda o: o.g_after_mm),
            ("RE", "roundness error RE (paper)", lambda o: o.re_before_mm,
             lambda o: o.re_after_mm)):
        gb = [float(np.mean([get_b(o) for o in s.runs])) for s in setups]
        ga = [float(np.mean([get_a(o) for o in s.runs])) for s in setups]
        if len(setups) >= 2:
            fig = F.roundness_map(cents, gb, ga, names, quantity=label,
                                  title=f"{label} per set-up (mean of its runs), µm: "
                                  "measured before, predicted after, one colour scale")
            written[f"map_{key}"] = F.save_figure(fig, figdir / f"map_{key}.png", force=True)
            rep.add_figure(written[f"map_{key}"], caption=f"{key} over the working plane")
        else:
            fig = outcome_bars(names, gb, ga, label, f"{label} per set-up")
            written[f"bars_{key}"] = F.save_figure(fig, figdir / f"bars_{key}.png", force=True)
            rep.add_figure(written[f"bars_{key}"], caption=f"{key} per set-up")
    add_parameter_section(rep, getattr(outcomes, "fitted", None))
    ws = outcomes.workspace
    if ws is not None and np.isfinite(ws.magnitude_mm).any():
        fig = workspace_figure(ws)
        written["workspace_change"] = F.save_figure(fig, figdir / "workspace_change.png",
                                                    force=True)
        rep.add_figure(written["workspace_change"], caption=(
            "Predicted change: where the calibrated model puts the tool minus where the "
            "nominal model does, at the nominal joints of each grid point (blank: out of "
            "reach). Right: with its mean removed (a rigid shift of the tool, which no ball-bar "
            "reading can see)."))
    elif outcomes.workspace_note:
        rep.add_paragraph(f"No workspace map: {outcomes.workspace_note}")
    _shares_table(rep, outcomes.shares)
    add_identifiability_section(rep, ident, campaign.robot, figdir, written)


def _shares_table(rep, shares: dict) -> None:
    """What each fitted combination does to each circle (workflow.combination_shares), one row a
    circle: the share of its re-centred predicted change and the RMS of that part."""
    if not shares:
        return
    k = len(next(iter(shares.values())))
    headers = ["circle"] + [f"combination {i + 1}: share (RMS µm)" for i in range(k)]
    rows = [[name] + [f"{100 * c.share:.0f} % ({1e3 * c.rms_mm:.1f})" for c in parts]
            for name, parts in shares.items()]
    rep.add_table(headers, rows, caption=(
        "What each fitted combination does to each circle: its share of the circle's "
        "predicted change of shape (first order, with the circle's centre ball re-fitted; "
        "shares of the individual contributions, which add to 100 %). The combinations "
        "are those of results.json trust.combinations, with their loadings."))
