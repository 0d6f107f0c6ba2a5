"""``dbbcal reproduce``: the paper's figures and tables side by side with ours.

Only wiring: the runs are :func:`dbbcal.simulate.reproduction.reproduce_paper`'s, the
figures :mod:`dbbcal.report.figures`', the data
:func:`dbbcal.simulate.outputs.write_experiment_data`' and the report
:func:`dbbcal.report.experiment_report.write_experiment_report`'; this adds the Fig. 5 section
to the report and prints the tables.
"""

from __future__ import annotations

import base64
import html
import json
import time

import click

from dbbcal.cli.common import (
    force_option,
    json_option,
    out_option,
    plausible,
    progress_reporter,
    quiet_option,
    seed_option,
    timestamped,
)
from dbbcal.fileio import atomic_write_text, json_text
from dbbcal.report import figures as F
from dbbcal.report.experiment_report import PAPER_TABLE5, PAPER_TABLE6, write_experiment_report
from dbbcal.run_folder import open_run_folder
from dbbcal.simulate.outputs import write_experiment_data
from dbbcal.simulate.paper_simulation import PAPER_FIG5_START_MM
from dbbcal.simulate.reproduction import fig5_label, reproduce_paper
from dbbcal.workflow.verdict import CHANGE_SIGN_NOTE


def _table(headers: list[str], rows: list[list]) -> str:
    cells = [[str(h) for h in headers]] + [[f"{c:.4f}" if isinstance(c, float) else str(c)
                                            for c in r] for r in rows]
    w = [max(len(r[j]) for r in cells) for j in range(len(headers))]
    lines = ["  ".join(c.ljust(w[j]) for j, c in enumerate(r)) for r in cells]
    lines.insert(1, "  ".join("-" * x for x in w))
    return "\n".join(lines)


def _print_tables(echo, runs, result, table5_draws: list[dict], draws_avg: dict,
                  warnings: list[str]) -> None:
    """The paper's Fig. 5, Table 5 (with the draws) and Table 6 beside ours, and the
    warnings, one ``echo`` a block."""
    rows5 = []
    for r in runs:
        rows5.append([_label(r), r.angle_unit, PAPER_FIG5_START_MM[r.level],
                      r.mean_modulus_start_mm, f"{r.rms_modulus_mm[-1]:.3g}",
                      "-" if r.iterations_to_nm is None else r.iterations_to_nm])
    echo("Fig. 5: mean error modulus at the start (mm), final RMS modulus (mm), iterations "
         "to < 1 nm (paper: 3-4)")
    echo(_table(["level", "angles in", "paper start", "ours start", "ours final",
                 "iterations to nm"], rows5))
    s = result.summary
    echo("\nTable 5: roundness error over the 30 sub-planes (mm)")
    echo(_table(["", "paper", "ours"], [
        ["mean before", PAPER_TABLE5["re_mean_before_mm"], s["re_mean_before_mm"]],
        ["std before", PAPER_TABLE5["re_std_before_mm"], s["re_std_before_mm"]],
        ["mean after", PAPER_TABLE5["re_mean_after_mm"], s["re_mean_after_mm"]],
        ["std after", PAPER_TABLE5["re_std_after_mm"], s["re_std_after_mm"]],
        ["change of the mean %", PAPER_TABLE5["change_pct"], f"{s['change_pct']:+.1f}"]]))
    if len(table5_draws) > 1:
        echo(f"\nTable 5 over {len(table5_draws)} virtual robots (mean RE, mm)")
        rows = [[str(d["seed"]), d["re_mean_before_mm"], d["re_mean_after_mm"],
                 f"{d['change_pct']:+.1f}"] for d in table5_draws]
        rows.append(["average", draws_avg["re_mean_before_mm"], draws_avg["re_mean_after_mm"],
                     f"{draws_avg['change_pct']:+.1f}"])
        rows.append(["paper", PAPER_TABLE5["re_mean_before_mm"], PAPER_TABLE5["re_mean_after_mm"],
                     f"{PAPER_TABLE5['change_pct']:+.1f}"])
        echo(_table(["seed", "before", "after", "change %"], rows))
    echo(CHANGE_SIGN_NOTE)
    for w in warnings:
        echo(f"warning: {w}")
    isum = result.interferometer_summary()
    rows6 = []
    for ax in ("x", "y"):
        for k, lab in (("range_before_mm", "range before"), ("std_before_mm", "std before"),
                       ("range_after_mm", "range after"), ("std_after_mm", "std after")):
            rows6.append([ax.upper(), lab, PAPER_TABLE6[ax][k], isum[ax][k]])
    echo("\nTable 6: interferometer positioning error (mm)")
    echo(_table(["axis", "", "paper", "ours"], rows6))


def _label(run) -> str:
    """:func:`dbbcal.simulate.reproduction.fig5_label`, imported when used (``dbbcal
    --help`` loads every verb's module; the virtual cell pulls in scipy.optimize)."""
    return fig5_label(run)

@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@out_option("Output folder (default: a new dbbcal-reproduce-YYYYmmdd-HHMMSS).")
@seed_option("Seed of the virtual cell.", non_negative=True)
@click.option("--samples", type=int, default=120, show_default=True,
              help="Points per circle of the Fig. 5 simulation.")
@click.option("--draws", type=int, default=8, show_default=True,
              help="Virtual robots (seeds SEED, SEED+1, ...) Table 5 is averaged over.")
@force_option()
@quiet_option("No progress bar and no tables.")
@json_option("Print results.json to stdout.")
def reproduce(out_dir: str | None, seed: int, samples: int, draws: int, force: bool,
              quiet: bool, as_json: bool) -> None:
    """Recompute the paper's figures and tables and print them beside the paper's values.

    Fig. 5 (convergence of the paper's method for A1-1..3 and A2-1..3, angle errors read
    as degrees and as radians), Table 5 and Figs. 8-9 (roundness over the 30 sub-planes
    before/after, on the virtual cell), Table 6 and Fig. 12 (interferometer). Writes
    results.json, the figures and report.html to --out.

    \b
    Example:
      dbbcal reproduce --out paper-vs-ours
    """
    plausible("--samples", samples, 8, 100_000, "points per circle", lo_open=False)
    plausible("--draws", draws, 1, 1000, "virtual robots", lo_open=False)
    run = open_run_folder(out_dir or timestamped("dbbcal-reproduce"), force, "reproduce")
    out = run.path  # written there, moved to run.target when complete
    t0 = time.perf_counter()
    rep = reproduce_paper(seed=seed, samples=samples, draws=draws,
                          phase=lambda label: progress_reporter(quiet, label))
    runs, result = rep.fig5, rep.experiment
    table5_draws, draws_avg = rep.table5_draws, rep.draws_average

    fig5 = {}
    for unit in ("rad", "deg"):
        sel = [r for r in runs if r.angle_unit == unit]
        fig = F.convergence_figure(
            {_label(r): r.rms_modulus_mm for r in sel},
            accepted={_label(r): r.accepted for r in sel}, ylabel="RMS error modulus (mm)",
            title=f"Fig. 5: the paper's method, angle errors read in {unit}",
            reference={f"paper start {lv}": [v] for lv, v in PAPER_FIG5_START_MM.items()
                       if unit == "rad"} or None)
        fig5[unit] = F.save_figure(fig, out / f"fig5_convergence_{unit}.png", force=True)
    extra = {"fig5": [r.to_json_dict() for r in runs],
             "table5_draws": {"per_seed": table5_draws, "average": draws_avg},
             "paper": {"table5": PAPER_TABLE5, "table6": PAPER_TABLE6,
                       "fig5_start_mm": PAPER_FIG5_START_MM}}
    paths, payload = write_experiment_data(result, out, extra_json=extra)
    paths.update(write_experiment_report(
        result, out, seed_among_draws=payload["seed_among_draws"],
        title="dbbcal reproduce: the paper's figures and tables beside ours",
        warnings=payload["warnings"]))
    # add Fig. 5 to the report: rebuild it with the convergence section first
    _add_fig5_section(out / "report.html", runs, fig5, table5_draws, draws_avg)
    elapsed = time.perf_counter() - t0
    payload = json.loads(paths["results"].read_text(encoding="utf-8"))
    payload["timings_s"]["reproduce_total"] = elapsed
    atomic_write_text(paths["results"], json_text(payload, indent=2) + "\n", force=True)
    out = run.commit()
    if as_json:
        click.echo(json_text(payload, indent=2))
    if quiet:
        return
    echo = (lambda s: click.echo(s, err=True)) if as_json else click.echo
    _print_tables(echo, runs, result, table5_draws, draws_avg, payload["warnings"])
    echo(f"\nFigs. 5, 8, 9, 12 and report.html in {out} ({elapsed:.1f} s)")


def _add_fig5_section(report_path, runs, fig5_paths, draws=(), draws_avg=None) -> None:
    """Insert the Fig. 5 section into the written report (a self-contained page)."""
    text = report_path.read_text(encoding="utf-8")
    rows = "".join(
        f"<tr><td>{_label(r)}</td><td>{r.angle_unit}</td><td>{PAPER_FIG5_START_MM[r.level]}</td>"
        f"<td>{r.mean_modulus_start_mm:.4f}</td><td>{r.rms_modulus_mm[-1]:.3g}</td>"
        f"<td>{'-' if r.iterations_to_nm is None else r.iterations_to_nm}</td></tr>"
        for r in runs)
    imgs = "".join(
        f"<figure><img alt='Fig. 5 ({u})' src='data:image/png;base64,"
        f"{base64.b64encode(p.read_bytes()).decode('ascii')}'><figcaption>Fig. 5, angle "
        f"errors read in {html.escape(u)}.</figcaption></figure>" for u, p in fig5_paths.items())
    section = (
        "<section><h2 id='fig5'>Simulation: convergence (Fig. 5)</h2>"
        "<p>Noise-free xy data on the 30 circles, every joint parameter perturbed at the levels "
        "of Tables 2-3, the paper's iterative least squares (eps = 0.01). Only the reading of "
        "the angle errors in radians reproduces the paper's starting values. The step bound "
        "max|eta| < eps slows the largest level (A2-3 read in radians) down; without it "
        "(last row) the nanometre level is reached in 4 iterations, as the paper reports.</p>"
        "<div class='tablewrap'><table><thead><tr><th>level</th><th>angles in</th>"
        "<th>paper start (mm)</th><th>ours start (mm)</th><th>ours final RMS (mm)</th>"
        "<th>iterations to &lt; 1 nm</th></tr></thead><tbody>" + rows +
        "</tbody></table></div>" + imgs + "</section>")
    if len(draws) > 1:
        body = "".join(
            f"<tr><td>{d['seed']}</td><td>{d['re_mean_before_mm']:.4f}</td>"
            f"<td>{d['re_mean_after_mm']:.4f}</td><td>{d['change_pct']:+.1f}</td></tr>"
            for d in draws)
        body += (f"<tr><td>average</td><td>{draws_avg['re_mean_before_mm']:.4f}</td>"
                 f"<td>{draws_avg['re_mean_after_mm']:.4f}</td>"
                 f"<td>{draws_avg['change_pct']:+.1f}</td></tr>"
                 "<tr><td>paper</td><td>0.4637</td><td>0.3644</td><td>-21.4</td></tr>")
        section += (
            "<section><h2 id='draws'>Table 5 over several virtual robots</h2><p>The gain "
            "depends on the drawn geometric errors; the same experiment on robots drawn from "
            "consecutive seeds.</p><div class='tablewrap'><table><thead><tr><th>seed</th>"
            "<th>mean RE before (mm)</th><th>mean RE after (mm)</th><th>change (%; -x: the "
            "error fell)</th>"
            "</tr></thead><tbody>" + body + "</tbody></table></div></section>")
    marker = "<section>"
    i = text.find(marker)
    text = text[:i] + section + text[i:] if i >= 0 else text
    atomic_write_text(report_path, text, force=True)
