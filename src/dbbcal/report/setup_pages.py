"""One report page per set-up (CCW and CW of one circle): test conditions, the figures per
direction before and after, the diagnostics, and the polar pair on the report's fixed
scale. Renders :class:`~dbbcal.workflow.outcomes.SetupOutcome` objects; computes nothing."""

from __future__ import annotations

import math

from dbbcal.fileio import atomic_write_bytes
from dbbcal.metrology.polar_plot import ring_scale_um

__all__ = ["add_setup_page", "polar_limits_um"]


def _um(v, digits: int = 1) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{1e3 * v:.{digits}f}"


def polar_limits_um(setups, user_range_um: tuple[float, float] | None = None
                    ) -> tuple[tuple[float, float], str]:
    """The fixed radial scale of every polar plot, (low, high) µm as drawn, and the text
    that states it: whole ring steps around the user's range, or around the extremes of
    the worst circle, before or after (so no trace is clipped)."""
    if user_range_um is not None:
        lo, hi = (float(v) for v in user_range_um)
        why = f"the rings around {lo:+g} to {hi:+g} µm, chosen by the user"
    else:
        lo = hi = 0.0
        for s in setups:
            for o in s.runs:
                for fig in (o.before, o.after):
                    lo, hi = min(lo, 1e3 * fig.F_min_mm), max(hi, 1e3 * fig.F_max_mm)
        why = (f"the rings around the extremes of the worst circle ({lo:+.0f} to {hi:+.0f} "
               "µm, before or after) over all set-ups")
    inner, outer, step = ring_scale_um(lo, hi)
    return (inner, outer), f"{inner:+g} to {outer:+g} µm, {step:g} µm per ring: {why}"


def _figure_rows(setup) -> tuple[list[str], list[list[str]]]:
    runs = sorted(setup.runs, key=lambda o: o.direction != "ccw")
    headers = ["figure (µm)"]
    for o in runs:
        headers += [f"{o.direction.upper()} before, measured",
                    f"{o.direction.upper()} after, predicted"]
    rows = []
    for label, get in (("RE (paper, nominal centre)", lambda f: f.re_mm),
                       ("G (ISO 230-4, LSC centre)", lambda f: f.G_mm),
                       ("F max (ISO 230-4, nominal centre)", lambda f: f.F_max_mm),
                       ("F min", lambda f: f.F_min_mm)):
        row = [label]
        for o in runs:
            row += [_um(get(o.before)), _um(get(o.after))]
        rows.append(row)
    row = ["residual RMS (measured - model: nominal, then the fit; in-sample)"]
    for o in runs:
        row += [_um(o.residual_rms_before_mm, 2), _um(o.residual_rms_after_mm, 2)]
    rows.append(row)
    for k in (1, 2, 3, 4):
        row = [f"harmonic {k}: amplitude @ phase"
               + {1: " (centre offset)", 2: " (ellipticity)"}.get(k, "")]
        for o in runs:
            for f in (o.before, o.after):
                d = f.diagnostics
                h = None if d is None or k > len(d.harmonics) else d.harmonics[k - 1]
                if d is not None and k > len(d.harmonics):
                    row.append("not determined")   # above the order the arc determines
                else:
                    row.append("-" if h is None or h.amplitude_mm is None
                               else f"{1e3 * h.amplitude_mm:.1f} @ {h.phase_deg:.0f}°")
        rows.append(row)
    row = ["joint reversals: count, largest free |step|"]
    for o in runs:
        for f in (o.before, o.after):
            d = f.diagnostics
            steps = [] if d is None else [abs(r.step_mm) for r in d.reversals
                                          if r.step_mm is not None]
            if d is None:
                row.append("-")
            elif steps:
                row.append(f"{len(d.reversals)}, {1e3 * max(steps):.1f}")
            else:
                row.append(f"{len(d.reversals)}")
    rows.append(row)
    return headers, rows


def _ranked_rows(ranking) -> list[list[str]]:
    rows = []
    for k, it in enumerate(ranking.found, 1):
        rows.append([str(k), it.label, f"{it.rms_um:.2f}", f"{it.unique_rms_um:.2f}",
                     it.summary, it.how])
    rest = [it.label for it in ranking.items if it.status != "found"]
    if rest:
        rows.append(["", "looked for, not found", "", "", "; ".join(rest), ""])
    for effect, why in ranking.not_determined:
        rows.append(["", effect, "", "", "not fitted", why])
    return rows


def add_diagnostics(rep, diag) -> None:
    """The ranked lists of a set-up (a :class:`~dbbcal.workflow.setup_diagnostics.
    SetupDiagnostics`): one table per run and one per CCW/CW pair."""
    headers = ["rank", "effect", "RMS (µm)", "alone (µm)", "found", "how it was found"]
    blocks = [(f"{names[0]} + {names[1]}" if len(names) == 2 else " + ".join(names), r,
               "both directions together") for names, r in diag.pairs]
    blocks += [(name, r, "this run alone") for name, r in diag.runs.items()]
    for title, r, what in blocks:
        rep.add_table(headers, _ranked_rows(r), caption=(
            f"Diagnostics of {title} ({what}, as measured): what each error source "
            f"contributes, ranked by the RMS of the radial deviation it explains "
            f"(deviation with the centre offset removed {r.deviation_rms_um:.2f} µm, "
            f"left unexplained {r.residual_rms_um:.2f} µm). {r.method[0].upper()}"
            f"{r.method[1:]}. {' '.join(r.notes)}"))
    for name, why in diag.skipped.items():
        rep.add_paragraph(f"No diagnostics of {name}: {why}")


def add_setup_page(rep, setup, renderer, scale_text: str, figdir, written: dict,
                   safe, diagnostics=None) -> None:
    """Append the page of ``setup`` to the report ``rep`` (a new section); ``renderer`` a
    :class:`~dbbcal.report.setup_figures.SetupPolarRenderer` (one fixed scale);
    ``diagnostics`` its :class:`~dbbcal.workflow.setup_diagnostics.SetupDiagnostics`."""
    rep.add_heading(f"Set-up {setup.name}")
    rep.add_key_values(setup.conditions, caption="Test conditions")
    headers, rows = _figure_rows(setup)
    sources = sorted({o.after_source for o in setup.runs})
    rep.add_table(headers, rows, caption="Before: measured. After: " + "; ".join(sources))
    if setup.H_before_mm is not None:
        rep.add_key_values({"hysteresis H (ISO 230-4, CW vs CCW) before, measured":
                            f"{_um(setup.H_before_mm)} µm",
                            "hysteresis H after, predicted": f"{_um(setup.H_after_mm)} µm"})
    held = any(o.held_out for o in setup.runs)
    png = renderer.png(setup, "after (held-out prediction)" if held
                       else "after (predicted, in-sample)")
    path = atomic_write_bytes(figdir / f"setup_{safe(setup.name)}.png", png, force=True)
    written[f"setup_{setup.name}"] = path
    rep.add_figure(path, caption=f"{setup.name}: radial deviation, CCW (blue) and CW (orange) "
                   f"overlaid; fixed scale {scale_text}, the same on every set-up page",
                   alt=f"polar plot of set-up {setup.name}")
    if diagnostics is not None:
        add_diagnostics(rep, diagnostics)
