"""Correct the targets of a parsed program: the absolute-accuracy filter.

For every target (in the order the program first moves to it):

1. its **nominal joints**: a joint target's values through the robot file's
   ``[controller]`` map; a Cartesian target's pose in the world (its frame times its
   values) solved with the nominal model carrying the program's tool, in the branch its
   configuration data name (:mod:`.nominal_ik`);
2. the **correction** of ``compensate`` with the model given
   (:func:`dbbcal.compensation.joint_correction.compensate_program`, one call per tool): the
   joints with which the calibrated model reaches what the nominal model promised at the
   nominal joints (full pose, or position only);
3. the **written target**: a joint target gets the corrected joints (controller values);
   a Cartesian target gets the pose the *nominal* model reaches at the corrected joints,
   expressed in its frame, so that the controller, solving it with its nominal model,
   commands the corrected joints and the real (calibrated) robot goes where the original
   target was. Its configuration data must still describe the corrected joints.

The program's tool replaces nothing: it is placed after the model's own chain (whose end,
``[tool]`` included, is the controller's flange, tool 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dbbcal.compensation.calibrated_robot import CalibratedRobot
from dbbcal.compensation.family_correction import compensate_program_with_families
from dbbcal.compensation.joint_correction import (
    CompensationResult,
    check_joint_limits,
    compensate_program,
)
from dbbcal.compensation.programs.arm import arm_posture
from dbbcal.compensation.programs.core import Edit, ParsedProgram, Target, Use, apply_edits
from dbbcal.compensation.programs.nominal_ik import (
    choose_configuration,
    search_by_tool,
    solve_in_configuration,
)
from dbbcal.errors import InputError
from dbbcal.fileio import MAX_JOINT_DEG, MAX_LENGTH_MM
from dbbcal.identification.context import SampleContext
from dbbcal.kinematics.controller_joints import identity
from dbbcal.kinematics.transforms import matrix_to_rpy, xyz_rpy_to_matrix

__all__ = [
    "ProgramCorrection",
    "controller_map",
    "correct_program",
    "ordered_targets",
    "with_program_tool",
]


def with_program_tool(model, tool: np.ndarray):
    """``model`` with the program's tool (4x4, relative to the flange) after its chain."""
    if np.allclose(tool, np.eye(4), rtol=0.0, atol=0.0):
        return model
    own = xyz_rpy_to_matrix(model.tool[:3], model.tool[3:])
    both = own @ tool
    return model.with_tool(np.concatenate([both[:3, 3], matrix_to_rpy(both)]))


def controller_map(nominal, calibrated):
    """The ``[controller]`` map of the two robot files (they must agree)."""
    a, b = nominal.controller, calibrated.controller
    if a is not None and b is not None and a != b:
        raise InputError("the nominal and the calibrated robot files have different "
                         "[controller] tables; the map belongs to the controller: give both "
                         "the same table")
    ctrl = a if a is not None else b
    return ctrl if ctrl is not None else identity(nominal.n_joints)


def ordered_targets(parsed: ParsedProgram) -> tuple[list[str], dict[str, list[Use]]]:
    """Target keys in the order the program first moves to them, and their uses; refuses
    (into ``parsed.refusals``) targets never moved to and targets used with two tools or
    (Cartesian) two frames."""
    uses: dict[str, list[Use]] = {}
    for u in parsed.uses:
        uses.setdefault(u.key, []).append(u)
    src = parsed.sources
    for key, t in parsed.targets.items():
        if key not in uses:
            if key in parsed.blocked:
                continue
            parsed.refusals.add(src[t.source], t.line, f"{t.name} is not used by any motion "
                                "in the files read, so its tool and frame are unknown; "
                                "remove it or move to it", is_line=True)
            continue
        first = uses[key][0]
        for u in uses[key][1:]:
            if not u.tool.same_as(first.tool):
                parsed.refusals.add(src[u.source], u.line, f"{t.name} is used with two "
                                    f"different tools ({first.tool.key} at line {first.line}"
                                    f", {u.tool.key} here)", is_line=True)
            elif t.kind == "pose" and not u.frame.same_as(first.frame):
                parsed.refusals.add(src[u.source], u.line, f"{t.name} is used in two "
                                    f"different frames ({first.frame.key} at line "
                                    f"{first.line}, {u.frame.key} here)", is_line=True)
    order = [u.key for u in parsed.uses if u.key in parsed.targets]
    return list(dict.fromkeys(order)), uses


@dataclass
class ProgramCorrection:
    """The corrected program, target by target in ``keys`` order (first use): the
    ``targets`` as read, their first ``uses`` (tool and frame), the ``result`` of
    ``compensate_program`` (corrected model joints ``result.q``, rad), the nominal model
    joints ``q_nominal`` (N, n) rad, the ``new_values`` written (controller joints, rad,
    or 4x4 poses in the target's frame, mm), the new ``texts`` per source, and whether
    only positions were matched."""

    keys: list[str]
    targets: list[Target]
    uses: list[Use]
    result: CompensationResult
    q_nominal: np.ndarray
    texts: list[str]
    new_values: list[np.ndarray]
    position_only: bool
    context: SampleContext | None = None
    """The :class:`~dbbcal.identification.context.SampleContext` of the targets in this
    order (the program's own motion and the payload) when the model has parameter
    families, else None."""


def _nominal_joints(parsed, lang, nominal, ctrl, keys, uses):
    """(N, n) nominal model joints of the targets (rad) and per target why not. The
    configuration searches of the Cartesian targets with configuration data do not depend
    on one another and are solved together; the choices (nearest the previous target's
    joints) and the targets without configuration data are taken in program order."""
    n = nominal.n_joints
    q = np.full((len(keys), n), np.nan)
    why = [""] * len(keys)

    def config_sets(qq):
        return lang.config_sets(arm_posture(nominal, qq))

    found = search_by_tool(nominal, [
        (i, uses[key][0].tool.matrix, uses[key][0].frame.matrix @ parsed.targets[key].values)
        for i, key in enumerate(keys)
        if parsed.targets[key].kind != "joints" and parsed.targets[key].config is not None],
        with_program_tool)
    for i, key in enumerate(keys):
        t = parsed.targets[key]
        if t.kind == "joints":
            if t.values.shape != (n,):
                why[i] = f"has {t.values.size} joint values for a {n}-joint robot"
                continue
            q[i] = ctrl.to_model(t.values)
            continue
        use = uses[key][0]
        prev = q[i - 1] if i > 0 and np.all(np.isfinite(q[i - 1])) else None
        if "seed_c" in t.extra:              # the program names the joints to solve near
            prev = ctrl.to_model(t.extra["seed_c"])
        if i in found:
            sol, why[i] = choose_configuration(with_program_tool(nominal, use.tool.matrix),
                                               found[i], t.config, config_sets, prev,
                                               lang.describe_config)
            if sol is not None:
                q[i] = sol
            continue
        sol, reasons = solve_in_configuration(
            with_program_tool(nominal, use.tool.matrix), (use.frame.matrix @ t.values)[None],
            [t.config], config_sets, [prev], lang.describe_config)
        q[i] = sol[0]
        why[i] = reasons[0]
    return q, why


def _check_magnitudes(parsed: ParsedProgram, keys: list[str]) -> None:
    """Refuse joint values beyond MAX_JOINT_DEG and positions beyond MAX_LENGTH_MM (a
    unit or typing mistake, not a robot target)."""
    for key in keys:
        t = parsed.targets[key]
        if t.kind == "joints":
            big = np.degrees(np.abs(t.values)).max() > MAX_JOINT_DEG
        else:
            big = np.abs(t.values[:3, 3]).max() > MAX_LENGTH_MM
        if big:
            parsed.refusals.add(parsed.sources[t.source], t.line, f"{t.name}: a value beyond "
                                f"{MAX_JOINT_DEG:g} deg or {MAX_LENGTH_MM:g} mm (check the "
                                "units)", is_line=True)


def correct_program(parsed: ParsedProgram, lang, nominal, calibrated, *,
                    position_only: bool, max_correction_deg: float = 0.5,
                    tol_mm: float = 1e-9, payload_kg: float | None = None
                    ) -> ProgramCorrection:
    """Correct every target of ``parsed`` (module docstring). Raises InputError for what
    cannot be interpreted (every refusal, with file and line); targets the correction
    refuses are in ``result.failures``.

    ``calibrated`` a RobotModel, or a
    :class:`~dbbcal.compensation.calibrated_robot.CalibratedRobot` whose families are
    inverted with the geometry: each joint's approach is that of the program's own motion
    (the targets in the order they are first used), the payload ``payload_kg``."""
    keys, uses = ordered_targets(parsed)
    _check_magnitudes(parsed, keys)
    parsed.refusals.raise_if_any(_files(parsed))
    fams = tuple(getattr(calibrated, "families", ()))
    calibrated = getattr(calibrated, "robot", calibrated)
    ctrl = controller_map(nominal, calibrated)
    nominal = nominal.with_controller(ctrl)
    calibrated = calibrated.with_controller(ctrl)
    targets = [parsed.targets[k] for k in keys]
    q_nom, why = _nominal_joints(parsed, lang, nominal, ctrl, keys, uses)
    for i, w in enumerate(why):
        if w:
            t = targets[i]
            parsed.refusals.add(parsed.sources[t.source], t.line, f"{t.name}: {w}",
                                is_line=True)
    parsed.refusals.raise_if_any(_files(parsed))
    labels = [f"{t.name} ({parsed.sources[t.source].path.name} line {t.line})"
              for t in targets]
    check_joint_limits(nominal, q_nom, labels, source=_files(parsed))
    context = CalibratedRobot(calibrated, fams).context(q_nom, payload_kg) if fams else None
    parts: dict[int, CompensationResult] = {}
    groups: dict[str, list[int]] = {}
    for i, key in enumerate(keys):
        groups.setdefault(_tool_id(uses[key][0].tool.matrix), []).append(i)
    for rows in groups.values():
        tool = uses[keys[rows[0]]][0].tool.matrix
        options = {"position_only": position_only, "names": [labels[i] for i in rows],
                   "check_limits": False, "max_correction_deg": max_correction_deg,
                   "tol_mm": tol_mm}
        if fams:
            res = compensate_program_with_families(
                with_program_tool(nominal, tool),
                CalibratedRobot(with_program_tool(calibrated, tool), fams), q_nom[rows],
                context=context.take(np.asarray(rows)), **options)
        else:
            res = compensate_program(with_program_tool(nominal, tool),
                                     with_program_tool(calibrated, tool), q_nom[rows],
                                     **options)
        for k, i in enumerate(rows):
            parts[i] = _row(res, k)
    result = CompensationResult.concatenate([parts[i] for i in range(len(keys))])
    new_values = []
    for i, t in enumerate(targets):
        use = uses[keys[i]][0]
        if t.kind == "joints":
            new_values.append(ctrl.to_controller(result.q[i]))
        else:
            reached = with_program_tool(nominal, use.tool.matrix).fk(result.q[i])
            new_values.append(np.linalg.solve(use.frame.matrix, reached))
    _check_configurations(parsed, lang, nominal, targets, result)
    texts = _edited_texts(parsed, lang, targets, new_values, result.ok)
    return ProgramCorrection(keys, targets, [uses[k][0] for k in keys], result, q_nom, texts,
                             new_values, position_only, context)


def _files(parsed: ParsedProgram) -> str:
    return ", ".join(s.name for s in parsed.sources)


def _tool_id(m: np.ndarray) -> str:
    return np.round(m, 12).tobytes().hex()


def _row(res: CompensationResult, k: int) -> CompensationResult:
    sl = slice(k, k + 1)
    return CompensationResult(
        q=res.q[sl], q_nominal=res.q_nominal[sl], pos_err_mm=res.pos_err_mm[sl],
        rot_err_rad=res.rot_err_rad[sl], ok=res.ok[sl].copy(), reasons=[res.reasons[k]],
        names=[res.names[k]], sigma_min=res.sigma_min[sl], needed_rad=res.needed_rad[sl],
        position_only=res.position_only)


def _check_configurations(parsed, lang, nominal, targets, result) -> None:
    """Refuse (InputError) a corrected target whose configuration data no longer
    describe its corrected joints."""
    rows = [i for i, t in enumerate(targets) if t.config is not None and result.ok[i]]
    if not rows:
        return
    sets = lang.config_sets(arm_posture(nominal, result.q[rows]))
    for k, i in enumerate(rows):
        t = targets[i]
        bad = [j for j, (s, w) in enumerate(zip(sets[k], t.config, strict=True))
               if w is not None and w not in s]
        if bad:
            now = tuple(sorted(s)[0] if len(s) == 1 else t.config[j]
                        for j, s in enumerate(sets[k]))
            parsed.refusals.add(parsed.sources[t.source], t.line,
                                f"{t.name}: its configuration {lang.describe_config(t.config)}"
                                f" no longer describes the corrected joints (they have "
                                f"{lang.describe_config(now)}); the target lies on a "
                                "configuration boundary: move it away from it", is_line=True)
    parsed.refusals.raise_if_any(_files(parsed))


def _edited_texts(parsed, lang, targets, new_values, ok) -> list[str]:
    edits: list[list[Edit]] = [[] for _ in parsed.sources]
    for t, v, good in zip(targets, new_values, ok, strict=True):
        if not good:
            continue
        texts = lang.write_joints(t, v) if t.kind == "joints" else lang.write_pose(t, v)
        for num, new in zip(t.numbers, texts, strict=True):
            edits[num.source].append(Edit(num.start, num.end, new))
    return [apply_edits(s.text, e) for s, e in zip(parsed.sources, edits, strict=True)]
