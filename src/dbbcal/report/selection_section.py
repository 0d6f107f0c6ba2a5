"""The report's section on what the default fit chose: the cross-validation curve with
its fold spread, the folds and why, the families tried, and the gauge's placement.

Renders ``results.json`` ``trust`` (:mod:`dbbcal.identification.selection`,
:mod:`dbbcal.identification.gauge`); computes nothing.
"""

from __future__ import annotations

__all__ = ["add_selection_section"]


def _um(v) -> str:
    return "-" if v is None else f"{1e3 * float(v):.2f}"


def add_selection_section(rep, trust: dict) -> None:
    """Add the section to ``rep`` (a :class:`~dbbcal.report.html.Report`) from the
    ``trust`` dictionary of results.json; nothing when it has no cross-validation."""
    cv = trust.get("cross_validation") or {}
    curve = cv.get("curve") or []
    folds = cv.get("folds") or {}
    if not curve:
        return
    rep.add_heading("Selection by cross-validation")
    rep.add_paragraph(
        f"Candidates: 0 (the nominal model) to {len(curve) - 1} combinations (the "
        f"structural rank), ordered by their standard error at the noise of the data; "
        f"{trust.get('candidates_at_noise', '?')} of them have a standard error below "
        f"{_um(trust.get('max_std_mm'))} µm (a label, not a limit). Rule: {cv.get('rule')}. "
        f"Folds: {folds.get('count', '?')}, {folds.get('kind', '?')}"
        + (f" ({folds['reason']})" if folds.get("reason") else "") + ".")
    chosen, best = cv.get("chosen"), cv.get("best")
    rows = []
    for c in curve:
        mark = " ".join(m for m, on in (("chosen", c["candidate"] == chosen),
                                        ("lowest", c["candidate"] == best)) if on)
        sp = c.get("fold_spread_mm") or {}
        rows.append([c["label"], _um(c["cv_rms_mm"]),
                     f"{_um(sp.get('min'))} - {_um(sp.get('max'))}",
                     "yes" if c.get("within_one_se_of_best") else "no",
                     ", ".join(str(f) for f in c.get("folds_lowering_rank") or []) or "-",
                     mark])
    rep.add_table(["candidate", "CV error, held-out RMS (µm)", "fold spread, RMS (µm)",
                   "within one SE of the lowest", "folds that lose its rank", "pick"], rows,
                  caption="The cross-validation curve (linearised fold refits); the chosen "
                  "candidate is then checked fold by fold on the nonlinear model: "
                  + str(cv.get("reason", "")))
    fams = cv.get("families") or []
    if fams:
        acc = [f["family"] for f in fams if f["accepted"]]
        rep.add_paragraph(f"Parameter families tried on top of the chosen combinations by "
                          f"the same rule: {len({f['family'] for f in fams})}; accepted: "
                          f"{', '.join(acc) or 'none'} (section Beyond geometry).")
    regeo = cv.get("geometry_given_families")
    if regeo:
        rms = regeo.get("cv_rms_mm") or []
        low = regeo.get("best")
        rep.add_paragraph(
            f"With the accepted families in every candidate the geometry was chosen again "
            f"by the same rule: {regeo.get('chosen')} combination(s) (before the families: "
            f"{regeo.get('before')}; lowest CV error with {low}"
            + (f", {_um(rms[low])} µm" if isinstance(low, int) and low < len(rms) else "")
            + ").")
    passes = cv.get("passes") or []
    if len(passes) > 1:
        rep.add_paragraph(
            "Passes of the selection, each linearised at the fit of the one before: "
            + "; ".join(f"at {p['linearised_at_combinations']} combination(s)"
                        + (f" and {', '.join(p['linearised_at_families'])}"
                           if p.get("linearised_at_families") else "")
                        + f", chose {p['chosen']}" for p in passes) + ".")
    gauge = trust.get("gauge") or {}
    if gauge.get("applied"):
        rep.add_paragraph(
            "Placement: " + str(gauge.get("note", "")) + ". Rule: "
            + str(gauge.get("rule", "")) + ".")
