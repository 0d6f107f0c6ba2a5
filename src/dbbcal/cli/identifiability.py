"""``dbbcal identifiability``: which parameters a campaign can determine.

Only wiring: :func:`dbbcal.read_campaign` and :func:`dbbcal.analyse` with a
:class:`~dbbcal.CalibrationConfig` of the options.
"""

from __future__ import annotations

import click

import dbbcal
from dbbcal.errors import InputError
from dbbcal.fileio import json_text


@click.command("identifiability")
@click.argument("campaign_file", metavar="CAMPAIGN.toml",
                type=click.Path(dir_okay=False, path_type=str))
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
@click.option("--quiet", is_flag=True, help="Print nothing but errors (and --json).")
@click.option("--base-tool", is_flag=True,
              help="Also consider the base and tool parameters (default: the joint "
                   "parameters only, the kinematic part).")
@click.option("--bar-offset", is_flag=True,
              help="Treat the bar length as unknown (one offset shared by all DBB set-ups).")
@click.option("--noise", "noise_mm", type=float, default=None, metavar="MM",
              help="Reading noise (1 sigma, mm) for the noise rule; needs --max-std.")
@click.option("--max-std", "max_std_mm", type=float, default=None, metavar="MM",
              help="Largest acceptable standard error of an identified combination (mm at "
                   "the arm's reach); combinations worse than this are unidentifiable.")
@click.option("--pose-precision", "pose_precision_mm", type=float, default=1e-6,
              show_default=True, metavar="MM",
              help="Precision of the poses (mm) in the rank tolerance.")
@click.option("--allow-outside-data", is_flag=True,
              help="Accept data files outside the campaign's folder.")
def identifiability(campaign_file: str, as_json: bool, quiet: bool, base_tool: bool,
                    bar_offset: bool,
                    noise_mm: float | None, max_std_mm: float | None,
                    pose_precision_mm: float, allow_outside_data: bool = False) -> None:
    """Rank, identifiable and unidentifiable parameters of a campaign, at the nominal model.

    The analysis removes what the set-up parameters (centre balls, interferometer zeros)
    explain, then finds zero columns ("unrecognised") and dependent columns ("related")
    by SVD and QR with column pivoting, and prints the combinations in which the
    unidentifiable parameters enter, the condition number and the observability indices.

    \b
    Examples:
      dbbcal identifiability campaign.toml
      dbbcal identifiability campaign.toml --json > ident.json
      dbbcal identifiability campaign.toml --base-tool --noise 0.0005 --max-std 0.01
    """
    if (noise_mm is None) != (max_std_mm is None):
        raise InputError("--noise and --max-std go together: give both (mm) or neither.")
    for name, v in (("--noise", noise_mm), ("--max-std", max_std_mm),
                    ("--pose-precision", pose_precision_mm)):
        if v is not None and not v > 0:
            raise InputError(f"{name} must be a positive number of mm; got {v!r}.")
    config = dbbcal.CalibrationConfig(include_base_tool=base_tool, bar_offset=bar_offset,
                                      noise_mm=noise_mm, max_std_mm=max_std_mm,
                                      pose_precision_mm=pose_precision_mm)
    campaign = dbbcal.read_campaign(campaign_file, config, range_check=False,
                                    allow_outside_data=allow_outside_data)
    result = dbbcal.analyse(campaign, config).result
    robot = campaign.robot
    if as_json:
        click.echo(json_text(result.to_json_dict(), indent=2))
    elif not quiet:
        click.echo(f"campaign: {campaign_file} ({len(campaign.circles)} circle(s), "
                   f"{len(campaign.lines)} line(s)); robot {robot.name}")
        click.echo(result.summary())
