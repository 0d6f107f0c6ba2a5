"""The verification report: the figures and ``report.html`` of what
:func:`dbbcal.workflow.verification.evaluate_verification` computed (renders only; its
``results.json`` is :meth:`dbbcal.workflow.results.Verification.write`'s, and
:func:`dbbcal.report.folders.write_report` writes both)."""

from __future__ import annotations

import html
import math
import os
from pathlib import Path

from dbbcal.fileio import prepare_output_dir
from dbbcal.metrology.polar_plot import PolarTrace, deviation_limits_um, plot_polar_deviation
from dbbcal.progress import track
from dbbcal.report import figures as F
from dbbcal.report.html import Report
from dbbcal.safe_names import safe_file_stem
from dbbcal.workflow.verdict import CHANGE_SIGN_NOTE, format_change
from dbbcal.workflow.verification import VerificationInputs

__all__ = ["write_verification_report"]


def _verdict_section(rep, results: dict) -> None:
    """The verdict of a verification with a calibration: predicted against measured."""
    if not results.get("verdict"):
        return
    rep.add_heading("Verdict: predicted against measured")
    css = " class='warning'" if results["verdict"] == "did not deliver" else ""
    rep.add_html(f"<p{css}><strong>{html.escape(results['verdict_text'])}</strong> "
                 f"(calibration {html.escape(str(results.get('calibration', '')))})</p>")
    items = "".join(f"<li>{html.escape(t)}</li>" for t in results.get("verdict_parts", []))
    rep.add_html(f"<ul>{items}</ul>")
    rep.add_paragraph("A prediction's uncertainty is the identified parameters' "
                      "(propagated to the figure) and the readings' noise; 'as "
                      "predicted' means within 2 standard uncertainties. It does not "
                      "cover what the data never determined (the rigid placement a ball "
                      "bar cannot see) nor changes of the cell between the measurements.")


def _roundness_section(rep, results: dict, after: VerificationInputs,
                       before: VerificationInputs, figdir: Path, written: dict[str, Path],
                       progress) -> None:
    """The circles: summary, table per circle, the bars, the map and a polar plot each (one
    scale for all)."""

    circles = results["circles"]
    s = results["summary"]
    rep.add_heading("Roundness")
    kv = {"circles": len(circles),
          "mean RE after (µm)": f"{1e3 * s['re_mean_after_mm']:.2f}",
          "std RE after (µm)": f"{1e3 * s['re_std_after_mm']:.2f}"}
    if "re_mean_before_mm" in s:
        kv.update({"mean RE before (µm)": f"{1e3 * s['re_mean_before_mm']:.2f}",
                   "std RE before (µm)": f"{1e3 * s['re_std_before_mm']:.2f}",
                   "change of the mean": format_change(s["change_pct"]),
                   "change of the std": format_change(s.get("re_std_change_pct"))})
    rep.add_key_values(kv, caption="Summary (RE = max - min radius about the nominal "
                       f"centre; std with ddof = 1; {CHANGE_SIGN_NOTE})")
    has_before = "re_before_mm" in circles[0]
    has_pred = any(c.get("re_predicted_mm") is not None for c in circles)
    headers = ["circle", "samples", "RE after (µm)", "G after (µm)"]
    if has_before:
        headers += ["RE before (µm)", "G before (µm)", "change of RE"]
    if has_pred:
        headers += ["RE predicted (µm)", "G predicted (µm)", "verdict"]
    rows = []
    for c in circles:
        row = [c["name"], c["samples"], f"{1e3 * c['re_after_mm']:.2f}",
               f"{1e3 * c['G_after_mm']:.2f}"]
        if has_before:
            row += [f"{1e3 * c['re_before_mm']:.2f}", f"{1e3 * c['G_before_mm']:.2f}",
                    format_change(c["change_pct"])]
        if has_pred:
            row += [_pm(c, "re"), _pm(c, "G"), c.get("verdict", "")]
        rows.append(row)
    rep.add_table(headers, rows, caption="Per circle (G: ISO 230-4 circular deviation, "
                  "LSC centre)")
    names = [c["name"] for c in circles]
    re_a = [c["re_after_mm"] for c in circles]
    re_b = [c["re_before_mm"] for c in circles] if has_before else None
    bars = F.plane_bars(names, re_b if has_before else re_a, re_a if has_before else None,
                        title="Roundness error per circle"
                        + (" (before, after)" if has_before else " (after)"))
    written["plane_bars"] = F.save_figure(bars, figdir / "plane_bars.png", force=True)
    rep.add_figure(written["plane_bars"], caption="Roundness error per circle")
    cents = [c["centre_mm"] for c in circles]
    merged = (F.merge_by_centre(cents, names, re_b if has_before else re_a,
                                re_a if has_before else None)
              if all(cc is not None for cc in cents) else None)
    if merged is not None and len(merged[1]) >= 2:
        fig = F.roundness_map(merged[0], merged[2], merged[3], merged[1])
        written["roundness_map"] = F.save_figure(fig, figdir / "roundness_map.png",
                                                 force=True)
        rep.add_figure(written["roundness_map"], caption="Roundness error over the plane")
    _polar_plots(rep, after, before, figdir, written, progress)


def _polar_plots(rep, after: VerificationInputs, before: VerificationInputs, figdir: Path,
                 written: dict[str, Path], progress) -> None:
    """A polar plot per circle (before and after where both were measured), one scale for
    every plot of the page."""

    bmap = {b.name: b for b in before.circles}

    # one scale for every polar plot of the page (bar lengths may differ per circle)
    limits = [deviation_limits_um([PolarTrace(c.angle_rad, c.radius_mm)], c.nominal_length_mm)
              for c in [*after.circles, *(bmap[a.name] for a in after.circles
                                          if a.name in bmap)]]
    scale = (min(v[0] for v in limits), max(v[1] for v in limits)) if limits else None
    for a in track(after.circles, "drawing circles", progress):
        b = bmap.get(a.name)
        path = figdir / f"polar_{_safe(a.name)}.png"
        if b is not None:
            # before first (drawn as "before"), after second
            F.polar_before_after(path, b.angle_rad, b.radius_mm, a.radius_mm,
                                 a.nominal_length_mm, title=f"{a.name}", force=True,
                                 angle_after_rad=a.angle_rad, limits_um=scale)
        else:
            plot_polar_deviation(path, [PolarTrace(a.angle_rad, a.radius_mm, "after")],
                                 a.nominal_length_mm, title=a.name, force=True,
                                 limits_um=scale)
        written[f"polar_{a.name}"] = path
        rep.add_figure(path, caption=f"{a.name}: radial deviation (magnified), on the "
                       "scale of every polar plot of this page")


def _interferometer_section(rep, results: dict, after: VerificationInputs,
                            before: VerificationInputs, figdir: Path,
                            written: dict[str, Path]) -> None:
    """The interferometer lines: a figure per axis, range and std, ISO 230-2 figures."""

    rep.add_heading("Laser interferometer")
    amap = {ln.name: ln for ln in after.lines}
    bmap_l = {ln.name: ln for ln in before.lines}
    iso_cols = {}
    rows = []
    for name, e in results["interferometer"].items():
        rows.append([name, f"{1e3 * e['range_after_mm']:.2f}", f"{1e3 * e['std_after_mm']:.2f}",
                     "" if "range_before_mm" not in e else f"{1e3 * e['range_before_mm']:.2f}",
                     "" if "std_before_mm" not in e else f"{1e3 * e['std_before_mm']:.2f}",
                     _pm(e, "range"), _pm(e, "std"), e.get("verdict", "")])
        a = amap[name].data
        b = bmap_l[name].data if name in bmap_l else None
        fig = F.interferometer_figure(
            b.target_mm if b is not None else a.target_mm,
            b.deviation_mm if b is not None else a.deviation_mm,
            b.direction if b is not None else a.direction,
            a.deviation_mm if b is not None else None, axis_name=name,
            target_after_mm=a.target_mm if b is not None else None,
            direction_after=a.direction if b is not None else None)
        path = F.save_figure(fig, figdir / f"interferometer_{_safe(name)}.png", force=True)
        written[f"interferometer_{name}"] = path
        rep.add_figure(path, caption=f"{name}: positional deviation"
                       + (" (red before, blue after)" if b is not None else ""))
        if e.get("iso230_2_before"):
            iso_cols[f"{name} before"] = e["iso230_2_before"]
        if e.get("iso230_2_after"):
            iso_cols[f"{name} after"] = e["iso230_2_after"]
    rep.add_table(["axis", "range after (µm)", "std after (µm)", "range before (µm)",
                   "std before (µm)", "range predicted (µm)", "std predicted (µm)",
                   "verdict"], rows,
                  caption="Range and std of the deviations (the paper's Table 6 figures)")
    if iso_cols:
        h, r = F.iso230_2_rows(iso_cols)
        rep.add_table(h, r, caption="ISO 230-2:2006 figures")


def _iso9283_section(rep, iso: dict) -> None:
    """ISO 9283 pose accuracy and repeatability (AP, RP) and distance accuracy (AD, RD)."""
    rep.add_heading("Pose accuracy and repeatability (ISO 9283)")
    rep.add_table(["pose", "cycles", "AP (µm)", "APx (µm)", "APy (µm)", "APz (µm)",
                   "RP (µm)"],
                  [[p["pose"], p["cycles"], *(f"{1e3 * p[k]:.1f}" for k in (
                      "AP_mm", "APx_mm", "APy_mm", "APz_mm", "RP_mm"))]
                   for p in iso["poses"]],
                  caption="AP: distance of the attained barycentre from the commanded "
                  "position; RP = mean + 3 std of the distances to the barycentre "
                  "(commanded and attained in one frame, no registration)")
    if iso["distances"]:
        rep.add_table(["from", "to", "cycles", "D commanded (mm)", "AD (µm)", "RD (µm)"],
                      [[d["from"], d["to"], d["cycles"], f"{d['D_commanded_mm']:.3f}",
                        f"{1e3 * d['AD_mm']:+.1f}", f"{1e3 * d['RD_mm']:.1f}"]
                       for d in iso["distances"]],
                      caption="Distance accuracy AD (mean attained minus commanded "
                      "distance) and repeatability RD = 3 std, consecutive poses")


def write_verification_report(out_dir: str | os.PathLike, results: dict,
                              after: VerificationInputs,
                              before: VerificationInputs | None = None,
                              force: bool = False, progress=None) -> dict[str, Path]:
    """Render ``results`` (the figures of :func:`~dbbcal.workflow.verification.
    evaluate_verification`) with the measurements ``after`` and ``before`` into
    ``out_dir`` (created; a non-empty existing folder only with ``force``): the figures
    (``figures/``) and ``report.html``. Returns ``{label: path}``."""

    before = before or VerificationInputs()
    out = prepare_output_dir(out_dir, force)
    figdir = out / "figures"
    figdir.mkdir(exist_ok=True)
    written: dict[str, Path] = {}
    rep = Report("dbbcal verification",
                 "circle tests and interferometer runs after compensation"
                 + (", compared with before" if before.circles or before.lines else ""))
    circles = results["circles"]
    _verdict_section(rep, results)
    for w in results.get("warnings", []):
        rep.add_html(f"<p class='warning'><strong>Warning:</strong> {html.escape(w)}</p>")
    if circles:
        _roundness_section(rep, results, after, before, figdir, written, progress)
    if results["interferometer"]:
        _interferometer_section(rep, results, after, before, figdir, written)
    _poses_section(rep, results.get("poses") or {})
    iso = results.get("iso9283")
    if iso:
        _iso9283_section(rep, iso)
    written["report.html"] = rep.write(out / "report.html", force=True)
    return written


def _pm(row: dict, fig: str) -> str:
    v = row.get(f"{fig}_predicted_mm")
    if v is None:
        return ""
    std = row.get(f"{fig}_predicted_std_mm")
    if std is None or not math.isfinite(std):   # no standard error: the value alone
        return f"{1e3 * v:.2f}"
    return f"{1e3 * v:.2f} ± {1e3 * std:.2f}"


def _poses_section(rep, poses: dict) -> None:
    """ISO 9283 pose files after (and before, and predicted) per pose."""
    for name, e in poses.items():
        rep.add_heading(f"Pose accuracy (ISO 9283): {name}")
        has_b = any("AP_before_mm" in p for p in e["poses"])
        has_p = any(p.get("AP_predicted_mm") is not None for p in e["poses"])
        headers = ["pose", "cycles", "AP after (µm)", "RP after (µm)"]
        headers += ["AP before (µm)", "RP before (µm)", "change of AP"] if has_b else []
        headers += ["AP predicted (µm)", "verdict"] if has_p else []
        rows = []
        for p in e["poses"]:
            row = [p["pose"], p["cycles"], f"{1e3 * p['AP_after_mm']:.1f}",
                   f"{1e3 * p['RP_after_mm']:.1f}"]
            if has_b:
                row += [f"{1e3 * p['AP_before_mm']:.1f}", f"{1e3 * p['RP_before_mm']:.1f}",
                        format_change(p["AP_change_pct"])]
            if has_p:
                row += [_pm(p, "AP"), p.get("verdict", "")]
            rows.append(row)
        rep.add_table(headers, rows, caption=f"{e['source']}: AP = distance of the attained "
                      f"barycentre from the commanded position, RP = mean + 3 std of the "
                      f"distances to it; {CHANGE_SIGN_NOTE}")


def _safe(name: str) -> str:
    return safe_file_stem(name)
