"""The report's parameters as fitted: the fitted combinations (value, standard error, what
each does), then the parameter changes they imply, labelled by status
(:mod:`dbbcal.workflow.fitted_parameters`). Renders; computes nothing."""

from __future__ import annotations

import math

__all__ = ["add_parameter_section", "centre_shift_text", "combination_rows",
           "parameter_rows"]

STATUS_TEXT = {
    "effective": "effective (the minimum-norm split of the fitted combinations)",
    "fitted": "fitted (a column of the fit)",
    "not determined": "not determined",
    "held": "held at nominal",
    "placement": "held (moved with the rigid placement)",
}


def combination_rows(fitted) -> tuple[list[str], list[list[str]]]:
    """Rows of the fitted-combinations table (µm of tool displacement at L_c)."""
    headers = ["fitted combination", "value (µm)", "standard error (µm)", "determined",
               "what it does"]
    rows = [[str(c.index), f"{1e3 * c.value_mm:+.2f}",
             "-" if c.std_mm is None else f"{1e3 * c.std_mm:.2f}",
             "yes" if c.determined else "no (within 2 s.e.)", c.meaning]
            for c in fitted.combinations]
    return headers, rows


def parameter_rows(fitted) -> tuple[list[str], list[list[str]]]:
    """Rows of the parameter table: nominal and model value (mm, deg), the change shown
    only for an ``effective`` or ``fitted`` status (µm or deg), its standard error, the
    status and why."""
    headers = ["parameter", "unit", "nominal", "in the calibrated model", "change",
               "standard error", "change unit", "status"]
    rows = []
    for c in fitted.changes:
        is_len, is_angle = c.unit == "mm", c.unit == "rad"
        k_val = 180.0 / math.pi if is_angle else 1.0
        k_chg = 1e3 if is_len else k_val
        held = c.status in ("held", "placement")
        value = c.nominal if c.status == "held" else c.value
        change = "" if c.change is None else f"{c.change * k_chg:+.4g}"
        status = STATUS_TEXT.get(c.status, c.status) + (f": {c.why}" if c.why else "")
        if c.combinations and not held:
            status += f" (combination(s) {', '.join(map(str, c.combinations))})"
        unit = "deg" if is_angle else c.unit
        rows.append([c.name, unit, f"{c.nominal * k_val:.6f}",
                     f"{value * k_val:.6f}", change,
                     "" if c.std is None or held else f"{c.std * k_chg:.3g}",
                     "µm" if is_len else unit, status])
    return headers, rows


def centre_shift_text(identified, nominal, fitted_flags) -> str:
    """A centre ball's identified minus nominal position (µm) per coordinate, ``held``
    for a coordinate that was not fitted."""
    if identified is None:
        return ""
    flags = fitted_flags if fitted_flags is not None else (True, True, True)
    return ", ".join(f"{1e3 * (a - b):+.1f}" if f else "held"
                     for a, b, f in zip(identified, nominal, flags, strict=True))


def add_parameter_section(rep, fitted) -> None:
    """The fitted combinations and the parameter table."""
    if fitted is None:
        return
    if fitted.combinations:
        headers, rows = combination_rows(fitted)
        rep.add_table(headers, rows, caption=(
            f"Fitted combinations ({len(fitted.combinations)}): what the default fit "
            "adjusts. Value and standard error in µm of tool displacement at the arm's "
            f"reach L_c = {fitted.length_scale_mm:.0f} mm (the set-up-clustered standard "
            "error); 'what it does': its leading parameter loadings and the tool "
            "displacement it makes over this campaign's poses at the nominal model"))
    headers, rows = parameter_rows(fitted)
    shown = sum(1 for c in fitted.changes if c.change is not None)
    word = "effective" if fitted.rule == "combinations" else "fitted"
    rep.add_table(headers, rows, caption=(
        f"Parameters: {shown} {word} change(s). "
        + ("Each change is implied by the fitted combinations (their minimum-norm split "
           "over the parameters that load on them): effective, not a measurement of that "
           "parameter; parameters loading alike move alike. " if word == "effective"
           else "")
        + "A change within 2 standard errors or below numerical noise is shown as not "
        "determined; a parameter not fitted is held and shown without a change"))
