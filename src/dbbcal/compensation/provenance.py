"""The calibrated robot as files for people and controllers: exact TOML in degrees with
provenance, a rounded table, and the calibration as the corrections a controller accepts.

* :func:`degree_exact` snaps every angle of a model to the nearest value a degree number
  represents exactly (``math.radians(deg) == rad``; not every float in radians is such a
  value, and one such angle made the robot file fall back to radians), so that the robot
  file is written in degrees at full precision and reads back *identically*. The change
  is at most half a unit in the last place of the degree value: below 4e-15 rad for
  angles up to 2 pi (4e-12 mm at 1 m).
* :func:`provenance`: where the model comes from (campaign file and its sha256, date,
  dbbcal version, method, observation kinds, options) and which parameters changed and
  by how much (mm, deg, with standard errors).
* :func:`parameter_table`: a rounded table for people (0.001 mm, 0.0001 deg).
* :func:`controller_corrections`: what a controller usually lets one change — joint zero
  offsets, the tool (TCP) and the base frame — fitted (SVD least squares over the
  campaign's poses) so that nominal kinematics + those corrections come as close as they
  can to the calibrated model's tool positions, and how close that is; the changes of
  link lengths, offsets and twists cannot be expressed that way (compensate the joint
  commands with ``dbbcal compensate`` instead).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import tomli_w

import dbbcal
from dbbcal.compensation.calibrated_robot import families_doc
from dbbcal.compensation.observed_kinds import observation_kinds
from dbbcal.compensation.validity import validity_domain
from dbbcal.errors import ComputationError
from dbbcal.fileio import atomic_write_text
from dbbcal.kinematics.robot_file import robot_to_dict

__all__ = ["controller_corrections", "degree_exact", "parameter_table", "provenance",
           "write_calibrated_robot"]

_REG = 1e-3
"""Weight of the corrections' size against the RMS position difference (mm per mm or
per mrad: 1 mm of correction counts as 1 um RMS)."""
_FIT_POSES = 2000
"""Most poses the controller corrections are fitted at (evenly spread over the given
ones; all of them are used to report what remains)."""


def _deg_exact(rad: float) -> float:
    """The float ``deg`` nearest ``degrees(rad)`` whose ``radians(deg)`` is closest to rad."""
    d = math.degrees(rad)
    cands = [d, math.nextafter(d, math.inf), math.nextafter(d, -math.inf)]
    return min(cands, key=lambda c: abs(math.radians(c) - rad))


def degree_exact(model):
    """``model`` with every angle (joint theta/alpha/beta, base and tool rotations, revolute
    limits) replaced by ``radians(deg)`` of its nearest exact degree value."""
    v = np.array(model.params, dtype=float)
    for i in range(v.size):
        if not model.is_length[i]:
            v[i] = math.radians(_deg_exact(float(v[i])))
    out = model.with_params(v)
    joints = []
    for j in out.joints:
        if j.limits is not None and j.joint_type == "revolute":
            j = replace(j, limits=tuple(math.radians(_deg_exact(float(x))) for x in j.limits))
        joints.append(j)
    return replace(out, joints=tuple(joints), angle_unit="deg")


def _sha256(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _unit(model, name: str) -> str:
    return "mm" if model.is_length[model.param_index[name]] else "deg"


def _result_unit(result, name: str) -> str:
    """The display unit of a considered parameter: mm, deg (for rad) or an extension's."""
    unit = result.unit(name) if hasattr(result, "unit") else _unit(result.nominal, name)
    return "deg" if unit == "rad" else unit


def _calibrated(result, i: int, name: str) -> float:
    """The calibrated value of considered parameter ``i``: the model's for a robot
    parameter (the gauge applied), the identified value for an extension's."""
    cal = result.calibrated
    k = cal.param_index.get(name)
    return float(result.identified_values[i]) if k is None else float(cal.params[k])


def provenance(result, campaign, campaign_file: str | os.PathLike | None = None, *,
               options: dict | None = None, date: str | None = None) -> dict:
    """Where a calibrated model comes from (a TOML/JSON-able dict; mm and deg).

    Keys: ``dbbcal_version``, ``date`` (UTC, ISO 8601), ``campaign`` {``file``, ``sha256``,
    ``name``}, ``method``, ``observations`` (kinds and counts), ``converged``,
    ``residual_rms_mm`` {before, after}, ``options``, ``changed`` (one entry per fitted
    parameter: ``name``, ``unit``, ``nominal``, ``calibrated``, ``change``, ``std``),
    ``held_at_nominal``.
    """
    changed = []
    for i in result.robot_params:
        n = result.param_names[i]
        if not result.fitted[i]:
            continue
        unit = _result_unit(result, n)
        conv = math.degrees if unit == "deg" else (lambda x: float(x))
        a, b = float(result.nominal_values[i]), _calibrated(result, i, n)
        s = float(result.std[i])
        changed.append({"name": n, "unit": unit, "nominal": conv(a),
                        "calibrated": conv(b), "change": conv(b) - conv(a),
                        "std": conv(s) if math.isfinite(s) else None})
    kinds = {}
    for c in campaign.circles:
        kind = "dbb" if getattr(c.data, "deviation_mm", None) is not None else "position"
        kinds[kind] = kinds.get(kind, 0) + 1
    if campaign.lines:
        kinds["interferometer"] = len(campaign.lines)
    if getattr(campaign, "poses", None):
        kinds["poses"] = sum(len(s.pose_names()) for s in campaign.poses)
    camp = {"name": campaign.name or ""}
    if campaign_file is not None:
        camp.update(file=str(campaign_file), sha256=_sha256(campaign_file))
    return {
        "dbbcal_version": dbbcal.__version__,
        "date": date or _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "campaign": camp,
        "method": result.method,
        "observations": {"kinds": sorted(kinds), "counts": kinds,
                         "readings": int(campaign.n_readings)},
        "converged": bool(result.converged),
        "residual_rms_mm": {"before": float(result.residual_rms_before_mm),
                            "after": float(result.residual_rms_after_mm)},
        "options": {k: v for k, v in (options or {}).items() if v is not None},
        "changed": changed,
        "held_at_nominal": list(result.held),
    }


def parameter_table(result) -> str:
    """Every considered parameter, rounded for people: nominal, calibrated, change, std
    (lengths 0.001 mm, angles 0.0001 deg) and whether it was fitted."""
    rows = [f"{'parameter':<10} {'unit':<4} {'nominal':>12} {'calibrated':>12} {'change':>10} "
            f"{'std':>8}  fitted"]
    for i in result.robot_params:
        n = result.param_names[i]
        unit = _result_unit(result, n)
        is_len = unit != "deg"
        conv = float if is_len else math.degrees
        p = 3 if is_len else 4
        a, b = conv(float(result.nominal_values[i])), conv(_calibrated(result, i, n))
        s = float(result.std[i])
        std = f"{conv(s):8.{p}f}" if math.isfinite(s) else f"{'-':>8}"
        rows.append(f"{n:<10} {unit:<4} {a:12.{p}f} {b:12.{p}f} "
                    f"{b - a:+10.{p}f} {std}  {'yes' if result.fitted[i] else 'no'}")
    return "\n".join(rows) + "\n"


def _refit_corrections(nominal, v: np.ndarray, cols: list[int], q_fit: np.ndarray,
                       target_fit: np.ndarray) -> np.ndarray:
    """Gauss-Newton on the correction columns ``cols`` of the parameter vector ``v``: the
    tool positions of ``nominal.with_params(v)`` at ``q_fit`` towards ``target_fit``,
    regularised towards the start (:data:`_REG`); returns the refined ``v`` (a copy)."""
    v = np.array(v, dtype=float)
    scale = np.where(nominal.is_length[cols], 1.0, 1.0e-3)      # unknowns in mm, mrad
    u0 = v[cols] / scale
    for _ in range(20):
        m = nominal.with_params(v)
        r = (m.fk_positions(q_fit) - target_fit).reshape(-1)
        jac = m.param_jacobian(q_fit)[:, :, cols].reshape(-1, len(cols)) * scale
        u = v[cols] / scale
        w = _REG * np.sqrt(r.size)          # per row of the position difference
        a = np.vstack([jac, w * np.eye(len(cols))])
        b = np.r_[-r, -w * (u - u0)]
        step = np.linalg.lstsq(a, b, rcond=None)[0]
        v[cols] = (u + step) * scale
        if np.max(np.abs(step)) < 1e-12:
            break
    return v


def controller_corrections(nominal, calibrated, q_rad: np.ndarray) -> dict:
    """The calibration as joint zero offsets, tool (TCP) and base corrections.

    The corrections ``Δθ_i`` (deg; ``Δd_i`` mm of a prismatic joint), tool ``x, y, z``
    (mm) and base ``x, y, z, rx, ry, rz`` (mm, deg) start at the calibrated model's own
    changes of those parameters and are refined by Gauss-Newton (SVD least squares) to
    bring the tool positions of ``nominal + corrections`` as close as they come to the
    calibrated model's at the poses ``q_rad`` (N, n) — e.g. the campaign's — regularised
    towards the start (1 mm or 1 mrad of correction weighs as 1 um RMS of position
    difference), since the poses of one campaign leave combinations of the corrections
    barely determined. The tool's rotation does not move the tool point and is passed through.
    Returns the corrections, the remaining position difference (RMS, max, mm) at those
    poses, and the parameter changes that cannot be expressed as corrections.
    """
    names = nominal.param_names
    idx = nominal.param_index
    expr = [f"theta{i + 1}" if not nominal.prismatic[i] else f"d{i + 1}"
            for i in range(nominal.n_joints)]
    expr += [f"base_{k}" for k in ("x", "y", "z", "rx", "ry", "rz")]
    expr += ["tool_x", "tool_y", "tool_z"]
    cols = [idx[n] for n in expr]
    v = np.array(nominal.params, dtype=float)
    delta = np.array(calibrated.params) - v
    v[cols] += delta[cols]
    for k in ("tool_rx", "tool_ry", "tool_rz"):
        v[idx[k]] += delta[idx[k]]
    target = calibrated.fk_positions(q_rad)
    # the fit at no more than _FIT_POSES poses spread evenly over the campaign's (the
    # readings along one circle are hundreds of nearly equal poses; on the EPSON example,
    # every 10th of its 21600 moved the corrections by at most 2 um and 1e-4 deg, along
    # the combinations the poses barely determine, and the remaining RMS by 0.5 nm, at a
    # seventh of the time); what remains is evaluated at every pose
    fit = np.unique(np.linspace(0, q_rad.shape[0] - 1, min(_FIT_POSES, q_rad.shape[0]))
                    .round().astype(int))
    q_fit, target_fit = q_rad[fit], target[fit]
    # poses of one campaign leave combinations of these corrections barely determined
    # (e.g. base z against tool z when the tool is always vertical): regularise towards
    # the directly transferred values, a change of 1 mm (1 mrad) weighing as much as
    # 1 um RMS of position difference, so the smallest corrections that fit are chosen
    v = _refit_corrections(nominal, v, cols, q_fit, target_fit)
    m = nominal.with_params(v)
    res = np.linalg.norm(m.fk_positions(q_rad) - target, axis=1)
    direct = nominal.with_params(np.where(np.isin(np.arange(v.size), cols),
                                          np.array(nominal.params) + delta,
                                          np.array(nominal.params)))
    res_direct = np.linalg.norm(direct.fk_positions(q_rad) - target, axis=1)
    corr = np.array(v) - np.array(nominal.params)

    def val(name: str) -> float:
        x = float(corr[idx[name]])
        return x if nominal.is_length[idx[name]] else math.degrees(x)

    inexpressible = [{"name": n, "unit": _unit(nominal, n), "change": (
        float(delta[idx[n]]) if nominal.is_length[idx[n]] else math.degrees(delta[idx[n]]))}
        for n in names if n not in expr and not n.startswith("tool_r") and delta[idx[n]] != 0]
    return {
        "joint_zero_offsets": [{"joint": i + 1, "unit": "mm" if nominal.prismatic[i] else "deg",
                                "offset": val(expr[i])} for i in range(nominal.n_joints)],
        "tool": {"xyz_mm": [val("tool_x"), val("tool_y"), val("tool_z")],
                 "rpy_deg": [val("tool_rx"), val("tool_ry"), val("tool_rz")]},
        "base": {"xyz_mm": [val("base_x"), val("base_y"), val("base_z")],
                 "rpy_deg": [val("base_rx"), val("base_ry"), val("base_rz")]},
        "poses": int(q_rad.shape[0]),
        "remaining_mm": {"rms": float(np.sqrt(np.mean(res ** 2))), "max": float(res.max())},
        "remaining_without_refit_mm": {"rms": float(np.sqrt(np.mean(res_direct ** 2))),
                                       "max": float(res_direct.max())},
        "not_expressible": inexpressible,
        "note": ("Corrections to the nominal model, in the robot file's conventions (a "
                 "controller's own sign and frame conventions may differ). The remaining "
                 "difference is what they cannot express: use `dbbcal compensate` for it."),
    }


def _corrections_text(c: dict) -> str:
    out = ["Controller corrections (add to the nominal values):"]
    for j in c["joint_zero_offsets"]:
        out.append(f"  joint {j['joint']} zero offset: {j['offset']:+.4f} {j['unit']}")
    for label in ("tool", "base"):
        f = c[label]
        out.append(f"  {label}: xyz {', '.join(f'{v:+.3f}' for v in f['xyz_mm'])} mm, "
                   f"rpy {', '.join(f'{v:+.4f}' for v in f['rpy_deg'])} deg")
    rem = c["remaining_mm"]
    out.append(f"With only these, the tool positions differ from the calibrated model's by "
               f"{1e3 * rem['rms']:.1f} um RMS ({1e3 * rem['max']:.1f} um max) over the "
               f"{c['poses']} poses of the campaign.")
    if c["not_expressible"]:
        out.append("Not expressible as controller corrections (use `dbbcal compensate`): "
                   + ", ".join(f"{d['name']} {d['change']:+.4g} {d['unit']}"
                               for d in c["not_expressible"]))
    return "\n".join(out) + "\n"


def _no_none(v):
    """``v`` without None entries (TOML has no null: a missing std is left out)."""
    if isinstance(v, dict):
        return {k: _no_none(x) for k, x in v.items() if x is not None}
    if isinstance(v, list):
        return [_no_none(x) for x in v if x is not None]
    return v


def write_calibrated_robot(out_dir, result, campaign, campaign_file=None, *,
                           options: dict | None = None) -> dict[str, Path]:
    """Write into ``out_dir``: ``calibrated_robot.toml`` (degrees, full precision, reads
    back identically; the provenance in its ``[calibration.provenance]`` table, the model's
    other metadata kept), ``calibration_provenance.json`` (the same, with nulls),
    ``calibrated_robot.txt`` (rounded table and the controller corrections) and
    ``controller_corrections.json``. Returns ``{file name: path}``."""
    out = Path(out_dir)
    prov = provenance(result, campaign, campaign_file, options=options)
    model = degree_exact(result.calibrated)
    src = (f"calibrated by dbbcal {prov['dbbcal_version']} on {prov['date']} from "
           f"{prov['campaign'].get('file', 'a campaign')} ({prov['method']}); nominal: "
           f"{result.nominal.name}")
    model = replace(model, name=f"{result.nominal.name} (calibrated)", source=src)
    meta = model.metadata_dict()
    meta["provenance"] = _no_none(prov)
    # what `dbbcal compensate` needs: what was measured (a DBB never measures orientation,
    # so its models compensate position only) and where the model is valid

    meta["observation_kinds"] = observation_kinds(campaign)
    if campaign.circles:
        meta["validity_domain"] = validity_domain(campaign).to_dict()
    model = model.with_metadata(meta)
    doc = robot_to_dict(model)
    fams = [f for f in getattr(result, "families", ()) if f.spec.in_model]
    if fams:
        doc["families"] = families_doc(fams)
    if doc["angle_unit"] != "deg":      # degree_exact guarantees it; never write otherwise

        raise ComputationError("the calibrated robot could not be written in exact degrees")
    head = ["# calibrated robot written by dbbcal: angles in degrees at full precision "
            "(reads back identically)",
            f"# campaign {prov['campaign'].get('file', '-')} sha256 "
            f"{prov['campaign'].get('sha256', '-')}",
            f"# method {prov['method']}, observations {', '.join(prov['observations']['kinds'])}"
            f", residual RMS {prov['residual_rms_mm']['before']:.6g} -> "
            f"{prov['residual_rms_mm']['after']:.6g} mm",
            "# changed: " + (", ".join(f"{c['name']} {c['change']:+.6g} {c['unit']}"
                                       for c in prov["changed"]) or "nothing"),
            "# provenance in full: [calibration.provenance] below"]
    if fams:
        head.insert(-1, "# parameter families beyond geometry (joint offsets, units per term): "
                        + ", ".join(f"[families.{f.name}]" for f in fams)
                        + "; URDF cannot hold them")
    written = {}
    written["calibrated_robot.toml"] = atomic_write_text(
        out / "calibrated_robot.toml", "\n".join(head) + "\n" + tomli_w.dumps(doc), force=True)
    written["calibration_provenance.json"] = atomic_write_text(
        out / "calibration_provenance.json", json.dumps(prov, indent=2) + "\n", force=True)
    q = [c.joints_rad for c in campaign.circles if c.joints_rad is not None]
    q += [ln.joints_rad for ln in campaign.lines if ln.joints_rad is not None]
    text = (f"{model.name}\n{src}\n\n" + parameter_table(result))
    if q:
        corr = controller_corrections(result.nominal, result.calibrated, np.vstack(q))
        written["controller_corrections.json"] = atomic_write_text(
            out / "controller_corrections.json", json.dumps(corr, indent=2) + "\n", force=True)
        text += "\n" + _corrections_text(corr)
    written["calibrated_robot.txt"] = atomic_write_text(out / "calibrated_robot.txt", text,
                                                        force=True)
    return written
