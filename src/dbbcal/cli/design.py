"""``dbbcal design``: plan the ball-bar set-ups that identify the most of a robot.

Only wiring: :func:`dbbcal.workflow.campaign_design.plan_campaign` designs,
:func:`dbbcal.design.plan_folder.write_design` writes, and the Monte Carlo runs on
the virtual cell (:mod:`dbbcal.simulate.design_monte_carlo`).
"""

from __future__ import annotations

import click

from dbbcal.cli.common import (
    MAX_NOISE_MM,
    NOISE_WHY,
    force_option,
    guard_paths,
    json_option,
    noise_options,
    out_option,
    plausible,
    seed_option,
)
from dbbcal.design.candidates import DesignOptions
from dbbcal.design.plan_folder import write_design
from dbbcal.design.setup_geometry import Volume
from dbbcal.errors import DbbcalError, InputError
from dbbcal.fileio import MAX_LENGTH_MM, json_text
from dbbcal.run_folder import open_run_folder
from dbbcal.simulate.design_monte_carlo import (
    MCConfig,
    held_out_poses,
    paper_plan,
    plan_of_design,
    run_monte_carlo,
    summarise,
)
from dbbcal.workflow.campaign_design import plan_campaign


def _numbers(text: str | None, n: int | None, option: str) -> list[float] | None:
    """The comma-separated lengths or positions of ``option`` (mm, within
    +-MAX_LENGTH_MM), ``n`` of them when given."""
    if text is None:
        return None
    try:
        vals = [float(x) for x in text.replace(" ", "").split(",") if x != ""]
    except ValueError:
        raise InputError(f"{option} {text!r}: give numbers separated by commas.") from None
    if n is not None and len(vals) != n:
        raise InputError(f"{option} {text!r}: give {n} numbers separated by commas.")
    if not vals or not all(abs(v) <= MAX_LENGTH_MM for v in vals):
        raise InputError(f"{option} {text!r}: give finite numbers of mm within "
                         f"+-{MAX_LENGTH_MM:g}.")
    return vals


@click.command("design")
@click.argument("robot_ref", metavar="ROBOT")
@out_option("Output folder: campaign.toml, programs/*.csv, design.json, report.md.",
            required=True)
@json_option("Print design.json on stdout.")
@click.option("--quiet", is_flag=True, help="Print nothing but errors (and --json).")
@force_option()
@click.option("--bar-lengths", default="150", show_default=True, metavar="MM,...",
              help="Bar lengths available (extension bars), mm, e.g. 100,150,300.")
@click.option("--setups", "max_setups", type=int, default=4, show_default=True,
              help="Largest number of pivot placements.")
@click.option("--min-setups", "min_setups", type=int, default=3, show_default=True,
              help="Fewest pivot placements (calibrate cross-validates by leaving one "
                   "set-up out and needs three).")
@click.option("--circles", "max_circles", type=int, default=16, show_default=True,
              help="Largest number of circles.")
@click.option("--pivot-cost", type=float, default=5.0, show_default=True,
              help="Cost of placing the pivot, in circles (changing plane or tool at one "
                   "pivot costs 1).")
@click.option("--tool-offset", default=None, metavar="X,Y,Z",
              help="Tool-ball centre in the flange frame, mm (replaces the robot file's "
                   "[tool] xyz).")
@click.option("--volume", default=None, metavar="XMIN,XMAX,YMIN,YMAX,ZMIN,ZMAX",
              help="Validation volume (base frame, mm): pivots are placed on a 3x3x3 grid "
                   "in it and the predicted error is taken there (default: a box in front "
                   "of the robot).")
@click.option("--floor", "floor_z_mm", type=float, default=0.0, show_default=True,
              help="Height of the floor/table plane, mm (base frame).")
@noise_options("Bar reading noise, mm (1 sigma).",
               "Noise rule: largest acceptable standard error of a combination, mm.",
               noise_mm=0.35e-3, max_std_mm=0.01)
@click.option("--consider", type=click.Choice(["joint", "joint+tool"]), default="joint",
              show_default=True, help="Parameters considered.")
@click.option("--step", "step_deg", type=float, default=5.0, show_default=True,
              help="Bar-angle step of the candidates' checks and Jacobian, deg.")
@click.option("--one-direction", is_flag=True,
              help="Run each circle one way only (default: both, CCW and CW over the same "
                   "poses, as ball-bar practice and the cross-validation want).")
@click.option("--correlation", "correlation_deg", type=float, default=45.0,
              show_default=True, metavar="DEG",
              help="Correlation of the misfit along a circle the fold check assumes, deg of "
                   "bar angle.")
@click.option("--program-step", "program_step_deg", type=float, default=1.0,
              show_default=True, help="Bar-angle step of the joint programs, deg.")
@seed_option("Seeds the generic rank, the validation poses and the Monte Carlo.")
@click.option("--draws", type=int, default=0, show_default=True,
              help="Monte Carlo draws on the virtual cell (0: first-order prediction only); "
                   "the paper's campaign is run beside the design when the robot reaches it.")
@click.option("--geometric-only", is_flag=True,
              help="Monte Carlo with the geometric errors only (non-geometric effects off).")
@click.option("--workers", type=int, default=None,
              help="Local worker processes of the Monte Carlo (default: the CPU count).")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Run the Monte Carlo on this Dask distributed scheduler instead.")
@guard_paths(inputs=("robot_ref",), outputs=("out_dir",), folders=("out_dir",))
def design(robot_ref: str, out_dir: str, as_json: bool, quiet: bool, force: bool,
           bar_lengths: str,
           max_setups: int, min_setups: int, max_circles: int, pivot_cost: float,
           tool_offset: str | None, volume: str | None, floor_z_mm: float, noise_mm: float,
           max_std_mm: float, consider: str, step_deg: float, one_direction: bool,
           correlation_deg: float, program_step_deg: float, seed: int, draws: int,
           geometric_only: bool, workers: int | None, scheduler: str | None) -> None:
    """Plan a ball-bar campaign for ROBOT (a preset name or a robot TOML file).

    Candidate circles (pivots on a grid of the validation volume; xy, yz, zx planes;
    tool vertical and tilted; the bar lengths given) are kept if the robot can run them
    (reach, joint limits, singularity margin, floor, bar clearance from the links, bar
    stroke); set-ups and circles are then chosen by the D-criterion on the ball bar's
    Jacobian with the centre of each set-up unknown, a pivot placement costing
    --pivot-cost circles.

    \b
    Examples:
      dbbcal design epson-c4-a901 --out plan
      dbbcal design my_robot.toml --out plan --tool-offset 30,0,0 --setups 6 --json
      dbbcal design epson-c4-a901 --out plan --draws 50 --scheduler tcp://host:8786
    """
    lengths = _checked_lengths(bar_lengths)
    _check_counts_and_steps(max_setups, min_setups, max_circles, noise_mm, max_std_mm,
                            step_deg, program_step_deg, pivot_cost, floor_z_mm,
                            correlation_deg)
    run = open_run_folder(out_dir, force, "design")  # checked and locked before the work
    xyz = None if tool_offset is None else _numbers(tool_offset, 3, "--tool-offset")
    vol = None if volume is None else _volume(volume)
    opts = DesignOptions(bar_lengths_mm=tuple(lengths), max_setups=max_setups,
                         min_setups=min_setups,
                         max_circles=max_circles, pivot_cost=pivot_cost, volume=vol,
                         floor_z_mm=floor_z_mm, noise_mm=noise_mm, max_std_mm=max_std_mm,
                         consider=consider, step_deg=step_deg, seed=seed,
                         both_directions=not one_direction, correlation_deg=correlation_deg)
    plausible("--draws", draws, 0, 100_000, lo_open=False)
    plausible("--workers", workers, 1, 1024, lo_open=False)
    plan = plan_campaign(robot_ref, opts, tool_xyz_mm=xyz, program_step_deg=program_step_deg)
    result = plan.result
    if draws:
        result.predicted["monte_carlo"] = _monte_carlo(plan.model, result, draws, seed,
                                                       not geometric_only, workers, scheduler)
    write_design(result, run.path, force=True)
    out = run.commit()
    doc = plan.document()
    if as_json:
        click.echo(json_text(doc, indent=2))
    elif not quiet:
        _echo_summary(doc, noise_mm, out)


def _checked_lengths(bar_lengths: str) -> list[float]:
    """The positive bar lengths (mm) of ``--bar-lengths``."""
    lengths = _numbers(bar_lengths, None, "--bar-lengths")
    if any(v <= 0 for v in lengths):
        raise InputError(f"--bar-lengths {bar_lengths!r}: lengths must be positive (mm).")
    return lengths


def _check_counts_and_steps(max_setups: int, min_setups: int, max_circles: int,
                            noise_mm: float, max_std_mm: float, step_deg: float,
                            program_step_deg: float, pivot_cost: float, floor_z_mm: float,
                            correlation_deg: float) -> None:
    """InputError for an implausible count, noise (mm), step (deg), pivot cost (circles),
    floor height (mm) or correlation (deg) option."""
    for name, v, hi in (("--setups", max_setups, 100), ("--circles", max_circles, 1000),
                        ("--min-setups", min_setups, 100)):
        plausible(name, v, 1, hi, lo_open=False)
    if min_setups > max_setups:
        raise InputError(f"--min-setups {min_setups} is more than --setups {max_setups}.")
    for name, v in (("--noise", noise_mm), ("--max-std", max_std_mm)):
        plausible(name, v, 0, MAX_NOISE_MM, "mm", why=NOISE_WHY)
    for name, v in (("--step", step_deg), ("--program-step", program_step_deg)):
        plausible(name, v, 0, 360, "deg")
    plausible("--pivot-cost", pivot_cost, 0, 1000, "circles", lo_open=False)
    plausible("--floor", floor_z_mm, -MAX_LENGTH_MM, MAX_LENGTH_MM, "mm", lo_open=False)
    plausible("--correlation", correlation_deg, 0, 360, "deg")
    if step_deg > 30 or program_step_deg > step_deg:
        raise InputError("--step must be at most 30 deg and --program-step at most --step.")


def _volume(volume: str) -> Volume:
    """The validation volume of ``--volume XMIN,XMAX,YMIN,YMAX,ZMIN,ZMAX`` (mm)."""
    b = _numbers(volume, 6, "--volume")
    try:
        return Volume((b[0], b[2], b[4]), (b[1], b[3], b[5]))
    except ValueError as exc:
        raise InputError(f"--volume {volume!r}: {exc}.") from None


def _echo_summary(doc: dict, noise_mm: float, out) -> None:
    """The design's few lines for the terminal: rank, folds, set-ups, predicted error (mm)
    and what was written to ``out``."""
    click.echo(f"structural rank {doc['rank']} of max_rank {doc['max_rank']} "
               f"({doc['rank_at_noise']} at noise {noise_mm:g} mm); paper's campaign: "
               f"{doc['paper_campaign_rank']}")
    v = doc.get("validation") or {}
    if v:
        click.echo(f"cross-validation folds ({v['kind']}, {v['folds']}): "
                   + ("every fold determines the plan's combinations" if v["ok"] else
                      f"{len(v['folds_losing_rank'])} fold(s) do not determine all "
                      f"{v['rank']} combinations")
                   + (f" ({v['circles_added']} circle(s) added)" if v["circles_added"]
                      else ""))
    click.echo(f"{doc['pivot_placements']} pivot placements, {doc['circles']} circles; "
               f"predicted held-out error after rigid fit "
               f"{doc['predicted']['before_rigid_mm']:.4f} -> "
               f"{doc['predicted']['after_rigid_mm']:.4f} mm (first order)")
    click.echo(f"wrote {out}/campaign.toml, {doc['circles']} programs, design.json, "
               "report.md")


def _monte_carlo(model, result, draws: int, seed: int, effects: bool, workers, scheduler
                 ) -> dict:
    """Monte Carlo of the design and, where the robot reaches it, the paper's campaign."""
    cfg = MCConfig(draws=draws, seed=seed, effects=effects)
    held = held_out_poses(model, result.options.volume, seed)
    out = {"draws": draws, "effects": "all on" if effects else "geometric errors only",
           "readings_per_deg": cfg.readings_per_deg,
           "held_out_poses": {k: int(v.shape[0]) for k, v in held.items()},
           "designed": summarise(run_monte_carlo(model, plan_of_design(result), held, cfg,
                                                 workers=workers, scheduler=scheduler))}
    try:
        paper = paper_plan(model)
    except DbbcalError:
        paper = None
    if paper is not None:
        out["paper"] = summarise(run_monte_carlo(model, paper, held, cfg, workers=workers,
                                                 scheduler=scheduler))
    return out
