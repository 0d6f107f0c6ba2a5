"""The paper's campaign against the designed one on the virtual cell (issue 10).

For the EPSON preset: design a campaign (``dbbcal design`` defaults), then the same
Monte Carlo draws (virtual robots, set-ups, noise) for the paper's 30 circles and for
the design, calibrated with the default identification of ``dbbcal calibrate`` (rule
"auto", leave-one-set-up-out cross-validation, the gauge; fail-closed: a calibration
that is not applied is scored as the nominal model, and counted) and scored on held-out poses
(random tilted-tool poses of the validation volume, vertical-plane circles): RMS
position error, absolute and after a rigid fit, and the vertical circles' LSC roundness
of the compensated path (first order: commanded point + true - model position), mean
over the draws. Two cells: the
geometric errors only, and every effect on; the oracle (the same robots, no effects or
noise) beside. Then a laser tracker on the designed campaign's tool positions (xyz, 15 um
+ 6 um/m, six unknown registration parameters) with every effect on, and the ratio of the
ball bar's after-rigid-fit error to the tracker's.

Then the held-out yardstick (``dbbcal.simulate.held_out``; issues 20 and 22) on the
project's cell and on the independent-effects variant (``dbbcal.simulate.variant_cell``),
every effect on, ``--yardstick-draws`` robots each: 60 static poses of the design's
volume with the tool tilted up to 25 deg, after a rigid fit, for the nominal model, the
designed campaign's default calibration (with the parameter families; beside it the same
draws calibrated with the geometry only, the default before issue 22, unless
``--no-families``), the laser tracker's, and the best geometric model (every identifiable
geometric parameter fitted to the noise-free static positions of 150 other poses, the
robot's effects on); per robot and the mean, with the ratios.

    python3 benchmarks/design.py [--draws 50] [--workers 2] [--scheduler ADDRESS]
                                 [--min-setups 3] [--designed-only]
                                 [--yardstick-draws 3] [--yardstick-only]

CPU time: the sum over the draws of each draw's process CPU seconds (simulate, identify,
score; with the oracle's and the tracker's calibrations), and the CPU of this process and
its finished local workers (with ``--scheduler`` the cluster's workers are not counted
there).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import time
from dataclasses import replace

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import dbbcal  # noqa: E402
from dbbcal.design.candidates import DesignOptions  # noqa: E402
from dbbcal.design.plan import design_campaign  # noqa: E402
from dbbcal.simulate.design_monte_carlo import (  # noqa: E402
    HeldOutPoses,
    MCConfig,
    held_out_poses,
    paper_plan,
    plan_of_design,
    run_monte_carlo,
    summarise,
)
from dbbcal.simulate.held_out import yardstick_poses  # noqa: E402

CLASSES = ("tilted", "vertical")


def _row(label: str, s: dict, model: str) -> str:
    cells = []
    for cls in CLASSES:
        r = s[model][cls]
        cells.append(f"{r['abs_mean_mm'] * 1e3:8.1f} {r['rigid_mean_mm'] * 1e3:8.1f}")
    cells.append(f"{s[model]['vertical']['roundness_mean_mm'] * 1e3:9.1f}")
    return f"{label:26s} {'  '.join(cells)}"


def _effects_arg(text: str | None) -> dict:
    """``'variant:stiffness+thermal;project:compliance'`` -> ``{cell: [names]}``."""
    out: dict = {}
    for part in filter(None, (text or "").split(";")):
        cell, _, names = part.partition(":")
        out[cell.strip()] = [n.strip() for n in names.split("+") if n.strip()]
    return out


def _calibrate_options(a) -> dict:
    """The calibration's options: the default's (every parameter family tried) unless
    ``--no-families`` (the geometric model only, as before issue 22), with
    ``--lost-motion-flank``'s law when it is not the default."""
    if a.no_families:
        return {"families": ()}
    return {} if a.lost_motion_flank == "superposed" else {
        "lost_motion_flank": a.lost_motion_flank}


def yardstick_section(model, res, a, kw: dict) -> tuple[dict, list, float]:
    """The held-out yardstick on both cells (module docstring): (figures, verdicts, CPU
    seconds of the draws)."""
    ys = yardstick_poses(model, res.options.volume, a.seed)
    classes = held_out_poses(model, res.options.volume, a.seed)
    held = HeldOutPoses(classes, classes.circles, ys)
    plan = plan_of_design(res)
    print(f"\n== held-out yardstick, designed campaign, "
          f"{a.yardstick_draws} robots per cell: {ys.summary()}; RMS um ==")
    figures, verdicts, cpu = {"poses": ys.summary()}, [], 0.0
    for cell in a.yardstick_cells.split(","):
        only = a.yardstick_effects.get(cell)
        cfg = MCConfig(draws=a.yardstick_draws, seed=a.seed, tracker=True, cell=cell,
                       effects=tuple(only) if only is not None else True,
                       calibrate_options=_calibrate_options(a))
        draws = run_monte_carlo(model, plan, held, cfg, **kw)
        s = summarise(draws)
        cpu += float(sum(d["cpu_s"] for d in draws))
        y = s["yardstick"]
        base = None
        if not a.no_families:      # the baseline: the same draws, the geometry only
            g = run_monte_carlo(model, plan, held, replace(
                cfg, tracker=False, oracle=False, calibrate_options={"families": ()}), **kw)
            cpu += float(sum(d["cpu_s"] for d in g))
            base = summarise(g)["yardstick"]
            s["geometry_only_yardstick"] = base
        print(f"-- {cell} cell, effects on: {'all' if only is None else ', '.join(only)} "
              f"(best geometric model: rank {y['best_rank']}) --")
        print(f"{'draw':>4} {'k':>3} {'nominal':>16} {'calibrated':>16} {'best geom.':>16} "
              f"{'tracker':>16} {'cal/best':>8} {'cal/trk':>8}"
              + (f" {'geometry only':>16} {'geo/best':>8}" if base else "")
              + "   (absolute / after rigid fit)")
        rows_g = (base["per_draw"] + [dict(base["mean"], draw="mean")]) if base else None
        for i, p in enumerate(y["per_draw"] + [dict(y["mean"], draw="mean", fitted="")]):
            def cellv(m, p=p):
                v = p[m]
                a_, r_ = (v["abs_mean_mm"], v["rigid_mean_mm"]) if isinstance(v, dict) else v
                return f"{a_ * 1e3:7.1f} /{r_ * 1e3:7.1f}", r_
            txt = [cellv(m) for m in ("nominal", "calibrated", "best_geometric", "tracker")]
            line = (f"{p['draw']!s:>4} {p['fitted']!s:>3} "
                    + " ".join(f"{t:>16}" for t, _ in txt)
                    + f" {txt[1][1] / txt[2][1]:8.2f} {txt[1][1] / txt[3][1]:8.2f}")
            if rows_g:
                t_g, r_g = cellv("calibrated", rows_g[i])
                line += f" {t_g:>16} {r_g / txt[2][1]:8.2f}"
            print(line)
        m = y["mean"]
        ratio = m["calibrated"]["rigid_mean_mm"] / m["best_geometric"]["rigid_mean_mm"]
        for cls in CLASSES:
            r_t = s["calibrated"][cls]["rigid_mean_mm"] / s["tracker"][cls]["rigid_mean_mm"]
            print(f"  {cls}: ball bar / laser tracker after rigid fit = {r_t:.2f}")
        grew = [p["draw"] for p in y["per_draw"] if p["calibrated"][0] > p["nominal"][0]]
        print(f"  absolute error on the yardstick grew against nominal in draws "
              f"{grew or 'none'}; not applied: {s['not_applied']}")
        if "domain_abs" in s:
            da = s["domain_abs"]
            print(f"  absolute RMS over the validity domain's sampling: nominal "
                  f"{da['nominal_mean_mm'] * 1e3:.1f} -> calibrated "
                  f"{da['calibrated_mean_mm'] * 1e3:.1f} um; grew in draws "
                  f"{da['grew_in_draws'] or 'none'}")
        if only is None:
            verdicts.append((f"{cell} cell: designed within 1.5x of the best geometric "
                             f"model (mean {ratio:.2f}x)", ratio <= 1.5))
        figures[cell] = s
    return figures, verdicts, cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=50)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--scheduler", default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--min-setups", type=int, default=3,
                    help="fewest pivots of the design (dbbcal design --min-setups)")
    ap.add_argument("--designed-only", action="store_true",
                    help="skip the paper's campaign (its figures do not depend on the design)")
    ap.add_argument("--json", default=None, help="also write the figures to this file")
    ap.add_argument("--yardstick-draws", type=int, default=3,
                    help="robots per cell for the held-out yardstick (0: skip it)")
    ap.add_argument("--yardstick-only", action="store_true",
                    help="only the held-out yardstick (skip the 50-draw tables)")
    ap.add_argument("--yardstick-cells", default="project,variant",
                    help="cells of the yardstick: project, variant or both (comma list)")
    ap.add_argument("--yardstick-effects", default=None, metavar="CELL:NAMES",
                    help="only these effects on, e.g. 'variant:stiffness+thermal' "
                         "(';' between cells; default every effect on)")
    ap.add_argument("--no-families", action="store_true",
                    help="calibrate the geometry only (no parameter families, issue 22)")
    ap.add_argument("--lost-motion-flank", choices=("superposed", "net"),
                    default="superposed",
                    help="the lost motion's law of a gravity-loaded joint's flank")
    a = ap.parse_args()
    a.yardstick_effects = _effects_arg(a.yardstick_effects)
    model = dbbcal.load_robot("epson-c4-a901")
    t0 = time.perf_counter()
    res = design_campaign(model, DesignOptions(min_setups=a.min_setups),
                          robot_ref="epson-c4-a901")
    print(f"design: rank {res.rank} of max_rank {res.max_rank} (paper's campaign "
          f"{res.paper_rank}); {len(res.setups)} pivots, {res.n_circles} circles; "
          f"{time.perf_counter() - t0:.0f} s")
    p = res.predicted
    print(f"first-order prediction (geometric, bar noise), after rigid fit: "
          f"{p['before_rigid_mm'] * 1e3:.1f} -> {p['after_rigid_mm'] * 1e3:.3f} um")
    held = held_out_poses(model, res.options.volume, a.seed)
    plans = {"paper": paper_plan(model), "designed": plan_of_design(res)}
    if a.designed_only:
        del plans["paper"]
    figures: dict = {"design": {"rank": res.rank, "max_rank": res.max_rank,
                                "paper_rank": res.paper_rank, "pivots": len(res.setups),
                                "circles": res.n_circles, "predicted": p},
                     "held_out_poses": {k: int(v.shape[0]) for k, v in held.items()},
                     "held_out_circles": len(held.circles)}
    kw = {"workers": a.workers, "scheduler": a.scheduler}
    cpu_draws = 0.0
    verdicts = []
    for effects in (() if a.yardstick_only else (False, True)):
        label = "all effects on" if effects else "geometric errors only"
        print(f"\n== {label}, {a.draws} draws: RMS held-out error, um "
              f"(absolute, after rigid fit); vertical circles' LSC roundness, um ==")
        print(f"{'':26s} {'tilted tool':>17s}  {'vertical planes':>17s}  {'roundness':>9s}")
        out = {}
        for name, plan in plans.items():
            cfg = MCConfig(draws=a.draws, seed=a.seed, effects=effects,
                           tracker=effects and name == "designed",
                           calibrate_options=_calibrate_options(a))
            t1 = time.perf_counter()
            draws = run_monte_carlo(model, plan, held, cfg, **kw)
            s = summarise(draws)
            s["wall_s"] = time.perf_counter() - t1
            s["cpu_s_total"] = float(sum(d["cpu_s"] for d in draws))
            cpu_draws += s["cpu_s_total"]
            out[name] = s
            print(_row(f"{name}: nominal", s, "nominal"))
            print(_row(f"{name}: calibrated", s, "calibrated"))
            print(_row(f"{name}: oracle", s, "oracle"))
            if "tracker" in s:
                print(_row("laser tracker", s, "tracker"))
            if s["failed"]:
                print(f"  {s['failed']} draw(s) failed and are left out: {s['failures']}")
            print(f"  cross-validation folds {{kind: draws}}: {s.get('folds')}")
            print(f"  structural rank {s['rank']}; combinations fitted {{value: draws}}: "
                  f"calibrated {s['fitted']}, oracle {s['oracle_fitted']}"
                  + (f", tracker {s['tracker_fitted']}" if "tracker_fitted" in s else ""))
            print(f"  not applied (scored as nominal): {s['not_applied']}"
                  + (f"; e.g. {s['not_applied_reasons'][:2]}" if s["not_applied_reasons"]
                     else ""))
            if "domain_abs" in s:
                da = s["domain_abs"]
                print(f"  absolute RMS over the validity domain's sampling: nominal "
                      f"{da['nominal_mean_mm'] * 1e3:.1f} -> calibrated "
                      f"{da['calibrated_mean_mm'] * 1e3:.1f} um; grew in draws "
                      f"{da['grew_in_draws'] or 'none'}")
            print(f"  CPU per draw {s['cpu_s_per_draw']['mean']:.2f} s "
                  f"(max {s['cpu_s_per_draw']['max']:.2f}), {s['cpu_s_total']:.0f} s in all; "
                  f"wall {s['wall_s']:.0f} s")
        line = "  vertical circles' roundness, calibrated vs nominal:"
        for name in out:
            r0, r1 = (out[name][m]["vertical"]["roundness_mean_mm"]
                      for m in ("nominal", "calibrated"))
            line += f" {name} {100 * (r1 / r0 - 1):+.1f} %"
        print(line)
        for cls in CLASSES:
            d = out["designed"]
            cut = 1 - d["calibrated"][cls]["rigid_mean_mm"] / d["nominal"][cls]["rigid_mean_mm"]
            print(f"  {cls}: designed cuts the after-rigid error by {100 * cut:.1f} % vs "
                  "nominal")
            if "paper" not in out:
                if not effects:
                    verdicts.append((f"geometric only, {cls}: >= 60 % cut vs nominal",
                                     cut >= 0.60))
                continue
            vs = 1 - (d["calibrated"][cls]["rigid_mean_mm"]
                      / out["paper"]["calibrated"][cls]["rigid_mean_mm"])
            print(f"  {cls}: designed is {100 * vs:.1f} % below the paper's campaign")
            if effects:
                verdicts.append((f"all effects, {cls}: >= 25 % below the paper's", vs >= 0.25))
            else:
                verdicts.append((f"geometric only, {cls}: >= 60 % cut vs nominal", cut >= 0.60))
        if not effects:
            d = out["designed"]
            print(f"  predicted (first order, geometric, the bar's noise) after rigid fit: "
                  f"{p['before_rigid_mm'] * 1e3:.1f} -> {p['after_rigid_mm'] * 1e3:.3f} um; "
                  f"realised (tilted tool): {d['nominal']['tilted']['rigid_mean_mm'] * 1e3:.1f}"
                  f" -> {d['calibrated']['tilted']['rigid_mean_mm'] * 1e3:.3f} um")
        if effects:
            d = out["designed"]
            for cls in CLASSES:
                ratio = d["calibrated"][cls]["rigid_mean_mm"] / d["tracker"][cls]["rigid_mean_mm"]
                print(f"  {cls}: ball bar / laser tracker after rigid fit = {ratio:.2f}")
                verdicts.append((f"moonshot, {cls}: ball bar within 1.5x of the tracker",
                                 ratio <= 1.5))
        figures["effects_on" if effects else "geometric_only"] = out
    if a.yardstick_draws > 0:
        figures["yardstick"], more, cpu = yardstick_section(model, res, a, kw)
        verdicts += more
        cpu_draws += cpu
    use = [resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
    total = sum(u.ru_utime + u.ru_stime for u in use)
    figures["cpu_s"] = {"draws": cpu_draws, "total": total}
    print(f"\nCPU: {cpu_draws:.0f} s in the draws; {total:.0f} s in all (this process and "
          f"its finished workers: the design, the held-out poses, the draws); wall "
          f"{time.perf_counter() - t0:.0f} s")
    for what, ok in verdicts:
        print(f"  {'met   ' if ok else 'MISSED'} {what}")
    figures["verdicts"] = {what: bool(ok) for what, ok in verdicts}
    if a.json:
        with open(a.json, "w", encoding="utf-8") as fh:
            json.dump(figures, fh, indent=2)


if __name__ == "__main__":
    main()
