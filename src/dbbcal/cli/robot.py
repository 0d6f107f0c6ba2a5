"""``dbbcal robot``: robot models (presets and TOML files): list, show, check, fk.

Only wiring: every number comes from :mod:`dbbcal.workflow.robots` and the model's own
methods (``fk``). Angles are printed in degrees, lengths in mm.
"""

from __future__ import annotations

import click
import numpy as np

from dbbcal.cli.common import PAYLOAD_WHY, guard_paths, plausible, warn
from dbbcal.compensation.calibrated_robot import read_calibrated
from dbbcal.compensation.joint_correction import read_program_csv
from dbbcal.errors import InputError
from dbbcal.fileio import (
    MAX_JOINT_DEG,
    MAX_PAYLOAD_KG,
    atomic_write_text,
    check_writable,
    json_text,
    parse_number,
)
from dbbcal.kinematics import load_robot
from dbbcal.kinematics.urdf import BASE_LINK, TOOL_LINK, write_urdf
from dbbcal.presets import list_presets
from dbbcal.workflow.robots import (
    calibrated_poses,
    check_robot,
    model_summary,
    named_pose_rows,
    pose_rows,
    poses_csv,
    write_degree_exact_toml,
)

_ROBOT_ARG_HELP = "a preset name (see `dbbcal robot list`) or the path of a robot TOML file"


def _load(name_or_path: str):
    return load_robot(name_or_path)


def _load_calibrated(name_or_path: str):
    """The robot and its parameter families (:func:`~dbbcal.compensation.calibrated_robot.
    read_calibrated`)."""
    return read_calibrated(name_or_path)


def _fmt(v: float | None, width: int = 10, prec: int = 4) -> str:
    return " " * width if v is None else f"{v:{width}.{prec}f}"


def _print_summary(s: dict) -> None:
    click.echo(f"{s['name']}: {s['n_joints']} joints, {s['n_params']} parameters")
    if s["source"]:
        click.echo(f"source: {s['source']}")
    click.echo("")
    click.echo(f"{'joint':>5}  {'conv':<7}{'theta deg':>10}{'d mm':>10}{'a mm':>10}"
               f"{'alpha deg':>10}{'beta deg':>10}  {'limits deg':<18}velocity deg/s")
    for j in s["joints"]:
        lim = "" if "limits" not in j else f"[{j['limits'][0]:g}, {j['limits'][1]:g}]"
        vel = j.get("velocity_deg_s", j.get("velocity_mm_s"))
        click.echo(f"{j['index']:>5}  {j['convention']:<7}{_fmt(j['theta_deg'])}"
                   f"{_fmt(j.get('d_mm'))}{_fmt(j['a_mm'])}{_fmt(j['alpha_deg'])}"
                   f"{_fmt(j.get('beta_deg'))}  {lim:<18}{'' if vel is None else f'{vel:g}'}")
    for label in ("base", "tool"):
        f = s[label]
        click.echo(f"{label}: xyz = [{', '.join(f'{v:g}' for v in f['xyz_mm'])}] mm, "
                   f"rpy = [{', '.join(f'{v:g}' for v in f['rpy_deg'])}] deg")
    t = s["tool_at_zero"]
    click.echo(f"tool point at q = 0: [{', '.join(f'{v:.4f}' for v in t['xyz_mm'])}] mm, "
               f"rpy [{', '.join(f'{v:.4f}' for v in t['rpy_deg'])}] deg")
    c = s.get("controller")
    if c:
        parts = [f"sign = {c['sign']}"] if "sign" in c else []
        if "offset" in c:
            parts.append(f"offset = [{', '.join(f'{v:g}' for v in c['offset'])}]")
        parts += [f"q{k['joint']} += {k['factor']:g} * c{k['from']}"
                  for k in c.get("coupling", [])]
        click.echo("controller joints c -> model q (q = sign * c + offset + couplings): "
                   + "; ".join(parts))


@click.group()
def robot() -> None:
    """Robot models: presets, robot TOML files, forward kinematics.

    \b
    Examples:
      dbbcal robot list
      dbbcal robot show epson-c4-a901
      dbbcal robot check my_robot.toml
      dbbcal robot fk epson-c4-a901 --q 0,0,0,0,0,0
    """


@robot.command("list")
@click.option("--json", "as_json", is_flag=True, help="Print the preset names as a JSON list.")
@click.option("--quiet", is_flag=True, help="Print nothing but errors (and --json).")
def list_(as_json: bool, quiet: bool) -> None:
    """List the robot presets shipped with dbbcal.

    \b
    Example:
      dbbcal robot list --json
    """
    names = list_presets()
    if as_json:
        click.echo(json_text(names, indent=None))
        return
    if quiet:
        return
    width = max(len(n) for n in names)
    for name in names:
        m = _load(name)
        click.echo(f"{name:<{width}}  {m.name} ({m.n_joints} joints)")


@robot.command("show")
@click.argument("robot_name", metavar="ROBOT")
@click.option("--json", "as_json", is_flag=True,
              help="Print joints, parameters (deg, mm) and tool pose at q = 0 as JSON.")
@click.option("--quiet", is_flag=True, help="Print nothing but errors (and --json).")
def show(robot_name: str, as_json: bool, quiet: bool) -> None:
    """Show the parameters of ROBOT (a preset name or a robot TOML file).

    Angles in degrees, lengths in mm; also the tool point at q = 0.

    \b
    Examples:
      dbbcal robot show epson-c4-a901
      dbbcal robot show calibrated_robot.toml --json
    """
    summary = model_summary(_load(robot_name))
    if as_json:
        click.echo(json_text(summary, indent=2))
    elif not quiet:
        _print_summary(summary)


@robot.command("check")
@click.argument("robot_name", metavar="ROBOT")
@click.option("--json", "as_json", is_flag=True, help="Print the checks as JSON.")
@click.option("--quiet", is_flag=True, help="Print nothing on success (exit code only).")
def check(robot_name: str, as_json: bool, quiet: bool) -> None:
    """Validate ROBOT (a robot TOML file or a preset) and check it round-trips.

    Reads the file strictly (unknown keys, missing values, bad units are named with the
    fix; exit 2), writes it back to TOML in memory and checks that reading that gives
    the identical parameters, and that forward kinematics at q = 0 and at the middle of
    the joint limits is finite.

    \b
    Example:
      dbbcal robot check my_robot.toml
    """
    model = _load(robot_name)
    result = check_robot(model, robot_name)
    roundtrip, finite = result["roundtrip_identical"], result["fk_finite"]
    if as_json:
        click.echo(json_text(result, indent=2))
    elif not quiet:
        click.echo(f"{robot_name}: {model.name}, {model.n_joints} joints "
                   f"({', '.join(j.convention for j in model.joints)}), "
                   f"{len(model.param_names)} parameters")
        click.echo(f"  TOML round trip identical: {'yes' if roundtrip else 'NO'}")
        click.echo(f"  forward kinematics finite: {'yes' if finite else 'NO'}")
        if result["ok"]:
            click.echo("  ok")
    if not result["ok"]:
        raise InputError(f"{robot_name}: the robot file does not round-trip or gives "
                         "non-finite forward kinematics; check its values")


def parse_joint_vector(text: str, n: int, option: str = "--q") -> list[float]:
    """Parse ``"a,b,c,..."`` into ``n`` finite floats; InputError naming the option."""
    vals = [parse_number(v) for v in text.replace(" ", "").split(",") if v != ""]
    if len(vals) != n or None in vals:
        raise InputError(f"{option} {text!r}: give {n} comma-separated finite numbers, one "
                         f"per joint, e.g. {option} {','.join(['0'] * n)}")
    if max(abs(v) for v in vals) > MAX_JOINT_DEG:
        raise InputError(f"{option} {text!r}: beyond the plausible range +-{MAX_JOINT_DEG:g} "
                         "(degrees; mm for prismatic joints)")
    return vals


@robot.command("fk")
@click.argument("robot_name", metavar="ROBOT")
@click.option("--q", "q_texts", multiple=True,
              help="Joint values q1,...,qN (degrees unless --rad; mm for prismatic joints). "
              "Repeat for several poses.")
@click.option("--rad", is_flag=True, help="Joint values are in radians.")
@click.option("--program", "program_path", type=click.Path(dir_okay=False), default=None,
              help="A joint program CSV (q1..qN in degrees, optional name, time_s) instead "
              "of --q: prints (or writes with --out) one pose per point as CSV.")
@click.option("--out", "out_path", type=click.Path(dir_okay=False), default=None,
              help="With --program: write the poses CSV here instead of printing it.")
@click.option("--payload", "payload_kg", type=float, default=None,
              help="With a model that has a compliance family: the payload carried, kg.")
@click.option("--point", "point", default=None,
              help="The pose of this named tool point of the robot file's [tool_points] "
              "(e.g. a tracker reflector a pose campaign fitted) instead of the tool point.")
@click.option("--force", is_flag=True, help="Replace an existing --out file.")
@click.option("--json", "as_json", is_flag=True,
              help="Print each pose as JSON: xyz_mm, rpy_deg and the 4x4 matrix (mm).")
@click.option("--quiet", is_flag=True, help="Print nothing but errors (and --json).")
@guard_paths(inputs=("robot_name", "program_path"), outputs=("out_path",))
def fk(robot_name: str, q_texts: tuple[str, ...], rad: bool, program_path: str | None,
       point: str | None, out_path: str | None, payload_kg: float | None, force: bool,
       as_json: bool, quiet: bool = False) -> None:
    """Forward kinematics of ROBOT: tool position (mm) and orientation (rpy, deg).

    With --program, the poses of every point of a joint program, as a CSV
    (name, x_mm, y_mm, z_mm, roll_deg, pitch_deg, yaw_deg): e.g. to check a compensated
    program, whose poses under the calibrated robot are those of the original program
    under the nominal one.

    A calibrated model with parameter families ([families] in its file) is evaluated
    with them: the geometry at the joints plus the families' offsets, the lost motion's
    flank from the program's own motion (its row order; each --q pose on its own, whose
    approach is unknown: the middle of the lost motion), the payload --payload.

    With --point NAME, the pose of that named point of the robot file's [tool_points]
    (its position; the orientation is the tool's).

    \b
    Examples:
      dbbcal robot fk epson-c4-a901 --q 0,0,0,0,0,0
      dbbcal robot fk epson-c4-a901 --q 10,20,-30,0,45,0 --q 0,0,0,0,0,0 --json
      dbbcal robot fk cal/calibrated_robot.toml --program path_cal.csv --out poses.csv
      dbbcal robot fk cal/calibrated_robot.toml --program path.csv --point SMR1 --json
    """
    plausible("--payload", payload_kg, 0, MAX_PAYLOAD_KG, "kg", lo_open=False,
              why=PAYLOAD_WHY)
    cal = _load_calibrated(robot_name)
    if point is not None:
        cal = cal.at_point(point)
    model = cal.robot
    if program_path is not None:
        if q_texts:
            raise InputError("give either --q or --program, not both")

        if out_path is not None:
            check_writable(out_path, force)
        prog = read_program_csv(program_path, n_joints=model.n_joints)
        q = np.where(model.prismatic, np.degrees(prog.q_rad), prog.q_rad)  # mm stays mm
        names = prog.names or [f"point {i + 1}" for i in range(q.shape[0])]
        poses = calibrated_poses(cal, q, payload_kg, ordered=True)
        if as_json:
            click.echo(json_text(named_pose_rows(names, poses), indent=2))
        elif out_path is not None:
            atomic_write_text(out_path, poses_csv(names, poses), force=force)
        elif not quiet:
            click.echo(poses_csv(names, poses), nl=False)
        return
    if not q_texts:
        raise InputError("give the joint values with --q q1,...,qN (or a program with "
                         "--program FILE.csv)")
    if out_path is not None:
        raise InputError("--out goes with --program")
    qs = np.array([parse_joint_vector(t, model.n_joints) for t in q_texts])
    if not rad:
        qs = np.where(model.prismatic, qs, np.radians(qs))
    poses = calibrated_poses(cal, qs, payload_kg, ordered=False)
    out = []
    for q, row in zip(qs, pose_rows(poses), strict=True):
        qshow = q if rad else np.where(model.prismatic, q, np.degrees(q))
        out.append({"q": [float(v) for v in qshow], "q_unit": "rad" if rad else "deg", **row})
    if as_json:
        click.echo(json_text(out if len(out) > 1 else out[0], indent=2))
        return
    if quiet:
        return
    for o in out:
        click.echo(f"q = [{', '.join(f'{v:g}' for v in o['q'])}] {o['q_unit']}: "
                   f"xyz = [{', '.join(f'{v:.4f}' for v in o['xyz_mm'])}] mm, "
                   f"rpy = [{', '.join(f'{v:.4f}' for v in o['rpy_deg'])}] deg")


@robot.command("export")
@click.argument("robot_name", metavar="ROBOT")
@click.option("--urdf", "urdf_path", type=click.Path(dir_okay=False), default=None,
              help="Write the model as a URDF file here (lengths in m, angles in rad).")
@click.option("--toml", "toml_path", type=click.Path(dir_okay=False), default=None,
              help="Write the model as a robot TOML file here, angles in degrees at full "
              "precision (reads back identically).")
@click.option("--force", is_flag=True, help="Replace existing files.")
@click.option("--json", "as_json", is_flag=True, help="Print what was written as JSON.")
@click.option("--quiet", is_flag=True, help="Print nothing but errors (and --json).")
@guard_paths(inputs=("robot_name",), outputs=("urdf_path", "toml_path"))
def export(robot_name: str, urdf_path: str | None, toml_path: str | None, force: bool,
           as_json: bool, quiet: bool = False) -> None:
    """Export ROBOT (a preset or a robot TOML file, e.g. a calibrated one) as URDF or as
    a robot TOML file in degrees.

    URDF: joint origins come from the model's DH / MDH / Hayati chain exactly (base frame
    = base_link, tool point = tool0, a fixed frame); joint limits are kept; a revolute
    joint without limits becomes 'continuous'. TOML: every angle snapped to the nearest
    value a degree number represents exactly (a change below 4e-15 rad).

    \b
    Examples:
      dbbcal robot export cal/calibrated_robot.toml --urdf robot.urdf
      dbbcal robot export epson-c4-a901 --toml my_robot.toml
    """
    if urdf_path is None and toml_path is None:
        raise InputError("give --urdf FILE and/or --toml FILE")
    cal = _load_calibrated(robot_name)
    model = cal.robot
    for path in (urdf_path, toml_path):
        if path is not None:
            check_writable(path, force)
    info: dict = {"name": model.name, "joints": model.n_joints}
    lines = []
    if urdf_path is not None:
        info.update(urdf=str(write_urdf(model, urdf_path, force=force)), base_link=BASE_LINK,
                    tool_link=TOOL_LINK)
        lines.append(f"wrote {urdf_path} ({model.n_joints} joints, {BASE_LINK} -> {TOOL_LINK})")
        if cal.families:
            warn(f"{robot_name} has parameter families beyond geometry "
                 f"({', '.join(cal.family_names)}): URDF cannot hold them, so {urdf_path} is "
                 "the geometry only; a program run through it misses what they correct "
                 "(use dbbcal compensate or robot fk with the TOML model)")
            info["families_not_exported"] = cal.family_names
    if toml_path is not None:
        write_degree_exact_toml(model, toml_path, force=force, families=cal.families)
        info["toml"] = str(toml_path)
        lines.append(f"wrote {toml_path} (angles in degrees)")
    if as_json:
        click.echo(json_text(info, indent=2))
    elif not quiet:
        click.echo("\n".join(lines))
