"""Compensating a controller program (SPEL+, RAPID, KRL, URScript) with a calibrated robot
file: what ``dbbcal compensate --program FILE`` does for a program that is not a joint
CSV.

The language is chosen by the file type (:func:`dbbcal.compensation.programs.language_for`),
the nominal robot and the correction mode as for a joint CSV
(:mod:`dbbcal.workflow.compensation_run`), the targets corrected by
:func:`dbbcal.compensation.programs.correct.correct_program`. Before anything is written
the corrected texts are read back with the same reader and checked (:func:`reread`):
every joint target must give the corrected joints, and every Cartesian target, solved with
the nominal model in its configuration, joints with which the calibrated model reaches the
original target; a difference beyond :data:`REREAD_JOINT_DEG` / :data:`REREAD_MM` (the
precision the issue asks of every language's number format) is a computation error.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dbbcal.compensation.calibrated_robot import CalibratedRobot, read_calibrated
from dbbcal.compensation.program_csv import JointProgram
from dbbcal.compensation.programs import is_program, language_for
from dbbcal.compensation.programs.arm import arm_posture
from dbbcal.compensation.programs.correct import (
    ProgramCorrection,
    controller_map,
    correct_program,
    ordered_targets,
    with_program_tool,
)
from dbbcal.compensation.programs.nominal_ik import (
    choose_configuration,
    search_by_tool,
    solve_in_configuration,
)
from dbbcal.errors import ComputationError, InputError
from dbbcal.kinematics.transforms import rotation_log
from dbbcal.workflow.compensation_run import correction_mode, domain_check, nominal_for

__all__ = ["REREAD_JOINT_DEG", "REREAD_MM", "ProgramFileCompensation",
           "compensate_program_file", "is_program", "output_paths", "program_details_csv",
           "reread"]

REREAD_JOINT_DEG = 1e-4
"""Largest difference between the corrected joints and those the written program gives
back (deg): the precision every language's numbers keep at least."""
REREAD_MM = 1e-3
"""Largest distance between the original target and where the calibrated model puts the
joints the written program gives back (mm)."""

Notify = Callable[[str, str], None]


def _silent(text: str, level: str = "warning") -> None:
    pass


@dataclass(frozen=True)
class ProgramFileCompensation:
    """What :func:`compensate_program_file` found: the ``files`` to write (name ->
    bytes, names as the language requires), the ``correction``, the ``reread`` check,
    the per-target ``rows`` of ``--details``, the ``summary`` (``--json``) and the
    program's ``inputs`` (every file read)."""

    files: dict[str, bytes]
    correction: ProgramCorrection
    reread: dict
    rows: list[dict]
    summary: dict
    inputs: list[Path]

    @property
    def failures(self) -> list[tuple[int, str, str]]:
        return self.correction.result.failures


def output_paths(out, names: list[str], inputs: list[Path]) -> dict[str, Path]:
    """Where each written file goes: ``out`` itself for a single file (KRL: its name must
    be the module's), else the folder ``out`` (or ``out``'s folder when it names the
    first file). Never an input file."""
    out = Path(out)
    if out.is_dir():
        folder = out
    elif len(names) == 1 and out.suffix:
        if names[0].lower().endswith(".src") and out.stem.lower() != Path(names[0]).stem.lower():
            raise InputError(f"--out {out}: a KRL program must be named after its DEF "
                             f"({names[0]}); give --out FOLDER or FOLDER/{names[0]}")
        folder = None
    elif out.name.lower() == names[0].lower():
        folder = out.parent
    elif out.suffix:
        raise InputError(f"--out {out}: the program is written as {', '.join(names)}, the "
                         f"names its files require; give --out FOLDER (or FOLDER/{names[0]})")
    else:
        folder = out
    paths = {names[0]: out} if folder is None else {n: folder / n for n in names}
    resolved = {p.resolve() for p in inputs}
    for p in paths.values():
        if p.resolve() in resolved:
            raise InputError(f"--out {out}: would write {p}, an input file; write the "
                             "corrected program to another folder")
    return paths


def _details_rows(corr: ProgramCorrection, parsed, nominal) -> list[dict]:
    res, rows = corr.result, []
    for i, t in enumerate(corr.targets):
        use = corr.uses[i]
        model_t = with_program_tool(nominal, use.tool.matrix)
        before = np.linalg.solve(use.frame.matrix, model_t.fk(res.q_nominal[i]))
        after = np.linalg.solve(use.frame.matrix, model_t.fk(res.q[i]))
        rows.append({
            "file": parsed.sources[t.source].path.name, "line": t.line, "target": t.name,
            "kind": "joints" if t.kind == "joints" else "cartesian",
            "tool": use.tool.key, "frame": use.frame.key if t.kind == "pose" else "",
            "dq_deg": np.degrees(res.corrections[i]),
            "shift_mm": after[:3, 3] - before[:3, 3],
            "turn_deg": float(np.degrees(np.linalg.norm(rotation_log(
                (after[:3, :3] @ before[:3, :3].T)[None])[0]))),
            "pos_err_mm": float(res.pos_err_mm[i]), "rot_err_rad": float(res.rot_err_rad[i]),
            "sigma_min": float(res.sigma_min[i]),
            "needed_deg": float(np.degrees(res.needed_rad[i])), "ok": bool(res.ok[i]),
            "reason": res.reasons[i]})
    return rows


def program_details_csv(rows: list[dict]) -> str:
    """The ``--details`` CSV of a program: one row per target (file, line, target,
    kind, tool, frame, dq1..dqN_deg, dx/dy/dz_mm and turn_deg of the commanded TCP in the
    target's frame, remaining errors, ok, reason)."""
    n = len(rows[0]["dq_deg"]) if rows else 0
    cols = (["file", "line", "target", "kind", "tool", "frame"]
            + [f"dq{k}_deg" for k in range(1, n + 1)]
            + ["dx_mm", "dy_mm", "dz_mm", "turn_deg", "pos_err_mm", "rot_err_rad",
               "sigma_min", "needed_deg", "ok", "reason"])
    out = [",".join(cols)]
    clean = lambda s: str(s).replace(",", ";").replace("\n", " ")  # noqa: E731
    for r in rows:
        cells = [clean(r["file"]), str(r["line"]), clean(r["target"]), r["kind"],
                 clean(r["tool"]), clean(r["frame"])]
        cells += [repr(float(v)) for v in r["dq_deg"]]
        cells += [repr(float(v)) for v in r["shift_mm"]]
        cells += [repr(r["turn_deg"]), repr(r["pos_err_mm"]), repr(r["rot_err_rad"]),
                  repr(r["sigma_min"]), repr(r["needed_deg"]), "1" if r["ok"] else "0",
                  clean(r["reason"])]
        out.append(",".join(cells))
    return "\n".join(out) + "\n"


def reread(lang, files: dict[str, bytes], program_name: str, frames, corr: ProgramCorrection,
           nominal, calibrated) -> dict:
    """Read the written ``files`` back (in a temporary folder, under their names) and
    compare: joints given back vs corrected (deg), and for Cartesian targets where the
    calibrated model puts the joints the nominal model solves them to vs the original
    target (mm, deg)."""
    fams = tuple(getattr(calibrated, "families", ()))
    calibrated = getattr(calibrated, "robot", calibrated)
    ctrl = controller_map(nominal, calibrated)
    nominal, calibrated = nominal.with_controller(ctrl), calibrated.with_controller(ctrl)
    with tempfile.TemporaryDirectory(prefix="dbbcal-reread-") as tmp:
        for name, data in files.items():
            Path(tmp, name).write_bytes(data)
        parsed = lang.read(Path(tmp, program_name), frames)
        keys, _ = ordered_targets(parsed)
    if parsed.refusals or len(keys) != len(corr.keys):
        raise ComputationError("the corrected program does not read back as the original "
                               "did (a filter error); nothing was written")
    def config_sets(qq):
        return lang.config_sets(arm_posture(nominal, qq))

    found = search_by_tool(nominal, [                  # independent searches: one batch
        (i, corr.uses[i].tool.matrix, corr.uses[i].frame.matrix @ parsed.targets[key].values)
        for i, key in enumerate(keys)
        if parsed.targets[key].kind != "joints" and parsed.targets[key].config is not None],
        with_program_tool)
    joint_diff, pos_err, rot_err, prev = 0.0, 0.0, 0.0, None
    for i, key in enumerate(keys):
        t, orig, use = parsed.targets[key], corr.targets[i], corr.uses[i]
        if t.kind == "joints":
            q = ctrl.to_model(t.values)
        else:
            if "seed_c" in t.extra:
                prev = ctrl.to_model(t.extra["seed_c"])
            nom_t = with_program_tool(nominal, use.tool.matrix)
            if i in found:
                q, why = choose_configuration(nom_t, found[i], t.config, config_sets, prev,
                                              lang.describe_config)
            else:
                sol, whys = solve_in_configuration(
                    nom_t, (use.frame.matrix @ t.values)[None], [t.config], config_sets,
                    [prev], lang.describe_config)
                q, why = sol[0], whys[0]
            if why:
                raise ComputationError(f"the corrected {t.name} does not read back: {why}")
            model = with_program_tool(calibrated, use.tool.matrix)
            reached = (CalibratedRobot(model, fams).fk(q, corr.context.take([i]))
                       if fams else model.fk(q))
            goal = use.frame.matrix @ orig.values
            pos_err = max(pos_err, float(np.linalg.norm(reached[:3, 3] - goal[:3, 3])))
            if not corr.position_only:
                rot_err = max(rot_err, float(np.degrees(np.linalg.norm(rotation_log(
                    (reached[:3, :3] @ goal[:3, :3].T)[None])[0]))))
        if corr.result.ok[i]:
            joint_diff = max(joint_diff, float(np.degrees(np.max(np.abs(
                q - corr.result.q[i])))))
        prev = q
    return {"max_joint_diff_deg": joint_diff, "max_cartesian_pos_err_mm": pos_err,
            "max_cartesian_rot_err_deg": rot_err}


def compensate_program_file(model_path: str | os.PathLike, program_path: str | os.PathLike,
                            *, nominal: str | None = None, frames=None,
                            position_only: bool = False, full_pose: bool = False,
                            strict: bool = False, max_correction_deg: float = 0.5,
                            tol_mm: float = 1e-9, payload_kg: float | None = None,
                            notify: Notify = _silent,
                            check_outputs: Callable[[list[str], list[Path]], None] | None = None
                            ) -> ProgramFileCompensation:
    """Correct the targets of the controller program at ``program_path`` with the
    calibrated robot TOML at ``model_path`` (module docstring). ``frames`` optionally
    names a file of the same language defining tools and frames the program uses. A
    model with ``[families]`` is inverted with them (the approach of every joint from the
    program's own motion, the payload ``payload_kg``).

    ``check_outputs(names, inputs)``, given, is called once the program is read and
    before any correction: the names of the files the program's corrected copy will have
    and the paths of the files it was read from (the command refuses an existing output
    or an input as output there, before the work).

    Raises InputError for anything the filter cannot interpret (each place named) and
    ComputationError for a program outside the validity domain with ``strict`` or a
    read-back that does not match; targets that cannot be corrected are in ``failures``.
    """
    mp = Path(model_path)
    with_families = read_calibrated(mp)
    calibrated = with_families.robot
    if payload_kg is not None and not any(f.name == "compliance"
                                          for f in with_families.families):
        notify(f"--payload {payload_kg:g} kg: {mp} has no compliance family; the payload "
               "changes nothing", "note")
    model = with_families if with_families.families else calibrated
    nom, nominal_src = nominal_for(mp, nominal)
    if nom.param_names != calibrated.param_names:
        raise InputError(f"--model {mp} and the nominal robot {nominal_src} do not have the "
                         "same joints and conventions; give the nominal robot that was "
                         "calibrated (--nominal)")
    use_position, why_mode = correction_mode(calibrated, mp, position_only, full_pose, notify)
    lang = language_for(program_path)
    parsed = lang.read(program_path, frames)
    if check_outputs is not None:
        check_outputs(list(parsed.outputs), [src.path for src in parsed.sources])
    corr = correct_program(parsed, lang, nom, model, position_only=use_position,
                           max_correction_deg=max_correction_deg, tol_mm=tol_mm,
                           payload_kg=payload_kg)
    labels = corr.result.names
    domain = domain_check(calibrated, mp, nom, JointProgram(
        q_rad=corr.q_nominal, names=labels, source=str(program_path)), labels, strict, notify)
    files = {name: parsed.sources[k].encode(text)
             for k, (name, text) in enumerate(zip(parsed.outputs, corr.texts, strict=True))}
    check = {}
    if not corr.result.failures:
        check = reread(lang, files, parsed.outputs[0], frames, corr, nom, model)
        if (check["max_joint_diff_deg"] > REREAD_JOINT_DEG
                or check["max_cartesian_pos_err_mm"] > REREAD_MM):
            raise ComputationError(f"the corrected program reads back {check}, beyond "
                                   f"{REREAD_JOINT_DEG} deg / {REREAD_MM} mm (a filter "
                                   "error); nothing was written")
    rows = _details_rows(corr, parsed, nom.with_controller(controller_map(nom, calibrated)))
    res = corr.result
    summary = {
        "program": str(program_path), "language": lang.name, "files": list(files),
        "model": str(mp), "nominal": nominal_src, "targets": len(rows),
        "joint_targets": sum(r["kind"] == "joints" for r in rows),
        "cartesian_targets": sum(r["kind"] == "cartesian" for r in rows),
        "corrected": int(res.ok.sum()), "position_only": bool(use_position),
        "mode_reason": why_mode, "precision": dict(lang.precision),
        "max_correction_deg": [float(v) for v in np.degrees(np.abs(res.corrections)).max(
            axis=0)] if rows else [],
        "max_shift_mm": max((float(np.linalg.norm(r["shift_mm"])) for r in rows),
                            default=0.0),
        "validity_domain": domain, "reread": check,
        **({"families": with_families.family_names, "payload_kg": payload_kg}
           if with_families.families else {}),
        "failures": [{"target": labels[i], "reason": why} for i, _, why in res.failures],
    }
    return ProgramFileCompensation(files, corr, check, rows, summary,
                                   [s.path for s in parsed.sources])
