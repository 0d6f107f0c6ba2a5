"""The paper's campaign against the designed one on the virtual cell (issue 10).

For the EPSON preset: design a campaign (``dbbcal design`` defaults), then the same
Monte Carlo draws (virtual robots, set-ups, noise) for the paper's 30 circles and for
the design, calibrated with the same identification and scored on held-out poses
(random tilted-tool poses of the validation volume, vertical-plane circles): RMS
position error, absolute and after a rigid fit, mean over the draws. Two cells: the
geometric errors only, and every effect on; the oracle (the same robots, no effects or
noise) beside. Then a laser tracker on the designed campaign's tool positions (xyz, 15 um
+ 6 um/m, six unknown registration parameters) with every effect on, and the ratio of the
ball bar's after-rigid-fit error to the tracker's.

    python3 benchmarks/design.py [--draws 50] [--workers 2] [--scheduler ADDRESS]
"""

from __future__ import annotations

import argparse
import json
import os
import time

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import dbbcal  # noqa: E402
from dbbcal.calibration.design import design_campaign  # noqa: E402
from dbbcal.simulate.design_mc import (  # noqa: E402
    MCConfig,
    held_out_poses,
    paper_plan,
    plan_of_design,
    run_monte_carlo,
    summarise,
)

CLASSES = ("tilted", "vertical")


def _row(label: str, s: dict, model: str) -> str:
    cells = []
    for cls in CLASSES:
        r = s[model][cls]
        cells.append(f"{r['abs_mean_mm'] * 1e3:8.1f} {r['rigid_mean_mm'] * 1e3:8.1f}")
    return f"{label:26s} {'  '.join(cells)}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=50)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--scheduler", default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None, help="also write the figures to this file")
    a = ap.parse_args()
    model = dbbcal.load_robot("epson-c4-a901")
    t0 = time.perf_counter()
    res = design_campaign(model, robot_ref="epson-c4-a901")
    print(f"design: rank {res.rank} of max_rank {res.max_rank} (paper's campaign "
          f"{res.paper_rank}); {len(res.setups)} pivots, {res.n_circles} circles; "
          f"{time.perf_counter() - t0:.0f} s")
    p = res.predicted
    print(f"first-order prediction (geometric, bar noise), after rigid fit: "
          f"{p['before_rigid_mm'] * 1e3:.1f} -> {p['after_rigid_mm'] * 1e3:.3f} um")
    held = held_out_poses(model, res.options.volume, a.seed)
    plans = {"paper": paper_plan(model), "designed": plan_of_design(res)}
    figures: dict = {"design": {"rank": res.rank, "max_rank": res.max_rank,
                                "paper_rank": res.paper_rank, "pivots": len(res.setups),
                                "circles": res.n_circles, "predicted": p},
                     "held_out_poses": {k: int(v.shape[0]) for k, v in held.items()}}
    kw = {"workers": a.workers, "scheduler": a.scheduler}
    for effects in (False, True):
        label = "all effects on" if effects else "geometric errors only"
        print(f"\n== {label}, {a.draws} draws: RMS held-out error, um "
              f"(absolute, after rigid fit) ==")
        print(f"{'':26s} {'tilted tool':>17s}  {'vertical planes':>17s}")
        out = {}
        for name, plan in plans.items():
            cfg = MCConfig(draws=a.draws, seed=a.seed, effects=effects,
                           tracker=effects and name == "designed")
            t1 = time.perf_counter()
            s = summarise(run_monte_carlo(model, plan, held, cfg, **kw))
            s["wall_s"] = time.perf_counter() - t1
            out[name] = s
            print(_row(f"{name}: nominal", s, "nominal"))
            print(_row(f"{name}: calibrated", s, "calibrated"))
            print(_row(f"{name}: oracle", s, "oracle"))
            if "tracker" in s:
                print(_row("laser tracker", s, "tracker"))
            print(f"  fitted rank {s['rank']}; CPU per draw {s['cpu_s_per_draw']['mean']:.2f} s "
                  f"(max {s['cpu_s_per_draw']['max']:.2f}); wall {s['wall_s']:.0f} s")
        for cls in CLASSES:
            d = out["designed"]
            cut = 1 - d["calibrated"][cls]["rigid_mean_mm"] / d["nominal"][cls]["rigid_mean_mm"]
            vs = 1 - (d["calibrated"][cls]["rigid_mean_mm"]
                      / out["paper"]["calibrated"][cls]["rigid_mean_mm"])
            print(f"  {cls}: designed cuts the after-rigid error by {100 * cut:.0f} % vs "
                  f"nominal, and is {100 * vs:.0f} % below the paper's campaign")
        if effects:
            d = out["designed"]
            for cls in CLASSES:
                ratio = d["calibrated"][cls]["rigid_mean_mm"] / d["tracker"][cls]["rigid_mean_mm"]
                print(f"  {cls}: ball bar / laser tracker after rigid fit = {ratio:.2f}")
        figures["effects_on" if effects else "geometric_only"] = out
    if a.json:
        with open(a.json, "w", encoding="utf-8") as fh:
            json.dump(figures, fh, indent=2)


if __name__ == "__main__":
    main()
