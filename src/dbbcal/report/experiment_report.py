"""The report of a virtual experiment (``dbbcal demo``, ``dbbcal reproduce``): the
figures and ``report.html`` of an :class:`~dbbcal.simulate.experiment.ExperimentResult`.

Renders a given result, computes nothing: ``results.json`` and the interferometer CSVs
are written by :func:`dbbcal.simulate.outputs.write_experiment_data` (which also places
the seed among the documented draws); the CLI calls both. Figures come from
:mod:`dbbcal.report.figures`, the page from :class:`dbbcal.report.html.Report`; every
file is written atomically into a folder prepared by the caller.
"""

from __future__ import annotations

import html
import os
from pathlib import Path

import numpy as np

from dbbcal.metrology.polar_plot import PolarTrace, deviation_limits_um
from dbbcal.report import figures as F
from dbbcal.report.html import Report

__all__ = ["PAPER_TABLE5", "PAPER_TABLE6", "experiment_figures", "write_experiment_report"]

PAPER_TABLE5 = {"re_mean_before_mm": 0.4637, "re_std_before_mm": 0.0720,
                "re_mean_after_mm": 0.3644, "re_std_after_mm": 0.0656,
                "change_pct": -21.4, "re_std_change_pct": -8.9, "improvement_pct": 21.4}
"""Table 5 of the paper (mm; the change of the mean as the paper states it, 21.4 % down,
signed: -21.4 %; ``improvement_pct`` is the deprecated positive form)."""
PAPER_TABLE6 = {"x": {"range_before_mm": 0.4251, "std_before_mm": 0.1346,
                      "range_after_mm": 0.3218, "std_after_mm": 0.1025},
                "y": {"range_before_mm": 0.3603, "std_before_mm": 0.1327,
                      "range_after_mm": 0.2873, "std_after_mm": 0.0996}}
"""Table 6 of the paper (mm)."""


def experiment_figures(result, out: Path) -> dict[str, Path]:
    """Write the standard figures of an experiment as PNG files into ``out``.

    Returns ``{key: path}`` for: ``roundness_map`` (Fig. 8), ``plane_bars`` (Fig. 9),
    ``interferometer_x`` / ``interferometer_y`` (Fig. 12), ``polar_<plane>`` (the planes
    with the largest and the smallest RE before).
    """
    paths: dict[str, Path] = {}
    centres = np.array([p.centre_mm for p in result.planes])
    names = [p.name for p in result.planes]
    b = [p.re_before_mm for p in result.planes]
    a = [p.re_after_mm for p in result.planes]
    paths["roundness_map"] = F.save_figure(
        F.roundness_map(centres[:, :2], b, a, names=names), out / "roundness_map.png", force=True)
    paths["plane_bars"] = F.save_figure(F.plane_bars(names, b, a), out / "plane_bars.png",
                                        force=True)
    for ax, before in result.lines_before.items():
        after = result.lines_after[ax]
        fig = F.interferometer_figure(before.target_mm, before.deviation_mm, before.direction,
                                      after.deviation_mm, axis_name=ax.upper(),
                                      target_after_mm=after.target_mm,
                                      direction_after=after.direction)
        paths[f"interferometer_{ax}"] = F.save_figure(fig, out / f"interferometer_{ax}.png",
                                                      force=True)

    order = np.argsort(b)
    picks = [int(order[-1])] + ([int(order[0])] if len(order) > 1 else [])
    L = result.config.bar_length_mm
    # one scale for every polar plot of the page: the extremes of the traces drawn
    runs = [(result.planes[k].runs_before["ccw"].data, result.planes[k].runs_after["ccw"].data)
            for k in picks]
    limits = deviation_limits_um([PolarTrace(np.radians(d.angle_deg), L + d.deviation_mm)
                                  for pair in runs for d in pair], L)
    for k, (rb, ra) in zip(picks, runs, strict=True):
        p = result.planes[k]
        paths[f"polar_{p.name}"] = F.polar_before_after(
            out / f"polar_{p.name}.png", np.radians(rb.angle_deg), L + rb.deviation_mm,
            L + ra.deviation_mm, L, title=f"{p.name} (CCW): before and after",
            force=True, angle_after_rad=np.radians(ra.angle_deg), limits_um=limits)
    return paths


def _cell(key: str, value: float | None):
    """A table cell: changes (``*_pct``) signed to 0.1 %, lengths to 0.1 um."""
    if key.endswith("pct"):
        return "n/a" if value is None else f"{value:+.1f}"
    return round(value, 4)


def _rows_side_by_side(ours: dict, paper: dict, keys) -> list[list]:
    return [[label, _cell(k, paper[k]), _cell(k, ours[k])] for label, k in keys]


def _interferometer_section(rep, result, figs: dict[str, Path]) -> None:
    """Table 6 beside the run's interferometer figures, and Fig. 12 per axis."""
    rep.add_heading("Laser interferometer (Table 6, Fig. 12)")
    isum = result.interferometer_summary()
    rows = []
    for ax in ("x", "y"):
        if ax not in isum:
            continue
        for k, label in (("range_before_mm", "range before"), ("std_before_mm", "std before"),
                         ("range_after_mm", "range after"), ("std_after_mm", "std after")):
            rows.append([ax.upper(), label + " (mm)", PAPER_TABLE6[ax][k],
                         round(isum[ax][k], 4)])
    rep.add_table(["axis", "figure", "paper", "this run"], rows,
                  caption=f"{result.config.line_targets} targets over "
                          f"+-{result.config.line_half_range_mm:g} mm through "
                          "[" + ", ".join(f"{v:.1f}" for v in result.line_origin_mm) + "] mm, "
                          "bidirectional, "
                          f"{result.config.line_runs} runs; range and std of every "
                          "deviation (measured - target).")
    for ax in ("x", "y"):
        if f"interferometer_{ax}" in figs:
            rep.add_figure(figs[f"interferometer_{ax}"],
                           caption=f"Fig. 12: positioning error along {ax.upper()} (the "
                           "legend's range and std are those of the table).")


def _identification_section(rep, result) -> None:
    """The identification: method, rank, the rule and what it fitted, the residuals, and
    the true error of every parameter beside its identified change."""
    cal = result.calibration
    rep.add_heading("Identification")
    kv = {"method": cal.method, "structural rank": cal.identifiability.rank,
          "a basis of the structural rank": ", ".join(cal.identifiability.identifiable)}
    tr = getattr(cal, "combination_fit", None)
    if tr is not None:
        d = tr.to_json_dict()
        cv = (d.get("cross_validation") or {}).get("held_out_rms_mm") or {}
        kv["rule"] = ("auto (as dbbcal calibrate): the combinations the data determine, "
                      "their number chosen by leave-set-ups-out cross-validation")
        kv["fitted combinations"] = d["fitted_combinations"]
        kv["applied"] = "yes" if d["applied"] else f"no ({d['reason']})"
        if cv:
            kv["held-out set-ups, residual RMS nominal -> calibrated (mm)"] = (
                f"{cv['before']:.4g} -> {cv['after']:.4g}")
    else:
        kv["rule"] = "columns (version 1): " + ", ".join(
            f"{k} {v}" for k, v in result.config.calibrate_options.items())
    rep.add_key_values({
        **kv,
        "residual RMS before (mm)": cal.residual_rms_before_mm,
        "residual RMS after (mm)": cal.residual_rms_after_mm,
        "converged": cal.converged})
    rows = []
    err = result.errors
    for i in cal.robot_params:
        n, nom, ide, f = (cal.param_names[i], cal.nominal_values[i], cal.identified_values[i],
                          cal.fitted[i])
        unit = "mm" if cal.nominal.is_length[cal.nominal.param_index[n]] else "rad"
        rows.append([n, unit, f"{err.get(n, 0.0):+.6f}", f"{ide - nom:+.6f}",
                     "fitted" if f else "held at nominal"])
    rep.add_table(["parameter", "unit", "true error", "identified change", "status"], rows,
                  caption="An identified change estimates an identifiable combination of "
                          "parameters, not the parameter alone (docs/method.md).")


def write_experiment_report(result, out_dir: str | os.PathLike, *, seed_among_draws: dict,
                            title: str = "dbbcal demo: the paper's experiment on a virtual "
                            "cell", warnings=()) -> dict[str, Path]:
    """Write the figures and ``report.html`` of ``result`` (an
    :class:`~dbbcal.simulate.experiment.ExperimentResult`) into ``out_dir`` (which must
    exist); ``seed_among_draws`` is ``results.json``'s entry of that name
    (:func:`dbbcal.simulate.draws.seed_among_draws`), ``warnings`` its ``warnings`` (the
    verdict's: every judged class that got worse). Returns the paths written, by key
    (``report``, and those of :func:`experiment_figures`)."""
    out = Path(out_dir)
    where = seed_among_draws
    figs = experiment_figures(result, out)
    paths: dict[str, Path] = dict(figs)
    s = result.summary
    rep = Report(title, subtitle=(
        f"{s['planes']} sub-planes, bar {result.config.bar_length_mm:g} mm, feed "
        f"{result.config.feed_mm_s:g} mm/s, seed {result.config.seed}; every number below "
        "was computed by this run."))
    rep.add_heading("Roundness error before and after (Table 5)")
    rep.add_table(["figure", "paper", "this run"], _rows_side_by_side(s, PAPER_TABLE5, [
        ("mean RE before (mm)", "re_mean_before_mm"), ("std RE before (mm)", "re_std_before_mm"),
        ("mean RE after (mm)", "re_mean_after_mm"), ("std RE after (mm)", "re_std_after_mm"),
        ("change of the mean (%)", "change_pct"), ("change of the std (%)",
                                                    "re_std_change_pct")]),
        caption="RE = max - min of the DBB readings (the paper's definition), per plane the "
                "mean of its CCW and CW runs; std with ddof = 1; changes are after "
                "relative to before (-x %: the error fell by x %).")
    rep.add_paragraph(f"{s['planes_improved']} of {s['planes']} planes improved.")
    for w in warnings:
        rep.add_html(f"<p class='warning'><strong>Warning:</strong> {html.escape(w)}</p>")
    rep.add_html("<p class='warning'>" + html.escape(where["text"][0].upper()
                                                     + where["text"][1:]) + ".</p>")
    rep.add_figure(figs["roundness_map"], caption="Fig. 8: roundness error over the working "
                                                  "plane, before and after.")
    rep.add_figure(figs["plane_bars"], caption="Fig. 9: roundness error per plane.")
    for key, path in figs.items():
        if key.startswith("polar_"):
            rep.add_figure(path, caption=f"{key[6:]}: DBB trace before and after (CCW), on "
                           "the scale of every polar plot of this page.")
    if result.lines_before:
        _interferometer_section(rep, result, figs)
    ho = result.held_out_summary()
    off = result.offplane_summary()
    if ho or off:
        rep.add_heading("Held-out checks (not in the paper)")
        rows = []
        for label, d in (("planes used for the fit", result.calibration_summary()),
                         ("planes held out", ho), ("circles off the calibration plane", off)):
            if d:
                rows.append([label, d["planes"], round(d["re_mean_before_mm"], 4),
                             round(d["re_mean_after_mm"], 4), f"{d['change_pct']:+.1f}"])
        rep.add_table(["circles", "count", "mean RE before (mm)", "mean RE after (mm)",
                       "change (%)"], rows)
    _identification_section(rep, result)
    rep.add_heading("The virtual cell")
    rep.add_key_values({
        "non-geometric effects on": ", ".join(result.config.effects.enabled_names()) or "none",
        "geometric error levels": (f"{result.config.length_error_mm:g} mm, "
                                   f"{result.config.angle_error_deg:g} deg (1 sigma)"
                                   if result.config.errors is None else "given explicitly"),
        "centre-ball set-up error (mm, 1 sigma per axis)": result.config.setup_sigma_mm,
        "run time (s)": round(result.timings_s.get("total", float("nan")), 2)})
    paths["report"] = rep.write(out / "report.html", force=True)
    return paths
