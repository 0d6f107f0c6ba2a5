"""``dbbcal verify --calibration CAL_FOLDER``: every AFTER item against what the calibration
predicted for it, with the prediction's uncertainty.

The calibration folder (what ``dbbcal calibrate`` wrote: results.json, calibrated_robot.toml,
nominal_robot.toml) must hold a model: its results.json ``status.state`` is
``calibrated`` (anything else is bad input, exit 2: it wrote no model to verify).

Per AFTER item (:mod:`dbbcal.workflow.prediction` for how a prediction and its
uncertainty are made):

* a circle the calibration used: the prediction it recorded (results.json
  ``circles[].re_after_predicted_mm`` with its ``_std_mm``; held out where its
  cross-validation supplied one, and labelled so);
* any other circle, and every interferometer line, of a ``--before`` campaign: predicted
  from those before-readings with the calibrated model;
* an ISO 9283 pose file whose ``--before`` file has joint columns: AP per pose predicted
  from it;
* anything else: no prediction (said, with why).

Keys added to the ``dbbcal verify`` results (docs/formats.md): per item
``<figure>_predicted_mm``, ``<figure>_predicted_std_mm`` (figures ``re`` and ``G`` of a
circle, ``range`` and ``std`` of a line, ``AP`` of a pose), ``prediction_source``,
``verdict`` (``as predicted``, ``did not deliver``, ``better than predicted``, or
``uncertainty unknown`` when the calibration states no finite standard errors) and
``verdict_text``; in ``summary`` the same for the mean RE and G over the predicted
circles; at the top ``verdict``, ``verdict_text`` and ``verdict_parts`` (one sentence per
judged mean figure) overall (over the mean figures of the circles, every line and the
poses' mean AP) and ``calibration`` (the folder). The
parameter part of a mean's uncertainty is the mean of the items' (they share the
parameters: at most fully correlated); the noise parts add in quadrature.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from dbbcal.campaign import read_campaign
from dbbcal.errors import InputError
from dbbcal.kinematics import load_robot
from dbbcal.kinematics.model import RobotModel
from dbbcal.workflow.prediction import (
    PREDICTION_FLOOR_MM,
    FigurePrediction,
    ParameterCovariance,
    judge_prediction,
    pose_predictions,
    predicted_figures,
)

__all__ = ["CalibrationFolder", "add_predictions", "read_calibration_folder"]

ORDER = {"did not deliver": 0, "uncertainty unknown": 1, "better than predicted": 2,
         "as predicted": 3}


@dataclass(frozen=True)
class CalibrationFolder:
    """A calibration folder read back: ``results`` (its results.json), the ``calibrated``
    and ``nominal`` robots, ``path``."""

    path: Path
    results: dict
    calibrated: RobotModel
    nominal: RobotModel

    def __repr__(self) -> str:
        return (f"CalibrationFolder({str(self.path)!r}, {self.results['status']['state']}, "
                f"{len(self.results.get('circles', []))} circles)")

    @property
    def covariance(self) -> ParameterCovariance:
        return ParameterCovariance.from_results_json(self.results)


def read_calibration_folder(folder: str | os.PathLike) -> CalibrationFolder:
    """Read what ``dbbcal calibrate`` wrote into ``folder``.

    Raises
    ------
    InputError
        No such folder, no results.json (not a calibration folder), a results.json that is
        not one, a state other than ``calibrated`` (no model was written), a missing or bad
        robot file (naming it).
    """
    path = Path(folder)
    if not path.is_dir():
        raise InputError(f"--calibration {path}: no such folder; give the --out folder of "
                         "`dbbcal calibrate`.")
    rj = path / "results.json"
    if not rj.is_file():
        raise InputError(f"--calibration {path}: no results.json: not a folder `dbbcal "
                         "calibrate` wrote; give its --out folder.")
    try:
        res = json.loads(rj.read_text(encoding="utf-8"))
        state = res["status"].get("state", "calibrated" if res["status"].get("ok")
                                  else "refused")
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise InputError(f"{rj}: not the results.json of `dbbcal calibrate` ({exc}).") from None
    if state != "calibrated":
        why = res["status"].get("why_no_model") or res["status"].get("message", "")
        raise InputError(f"--calibration {path}: its state is {state!r} ({why}): the "
                         "calibration wrote no model, so there is nothing to verify; "
                         "calibrate again and verify that folder.")
    for name in ("calibrated_robot.toml", "nominal_robot.toml"):
        if not (path / name).is_file():
            raise InputError(f"--calibration {path}: no {name}; give the complete --out "
                             "folder of `dbbcal calibrate`.")
    cal = load_robot(path / "calibrated_robot.toml")
    nom = load_robot(path / "nominal_robot.toml")
    if cal.param_names != nom.param_names:
        raise InputError(f"--calibration {path}: calibrated_robot.toml and nominal_robot.toml "
                         "are not the same robot (joints, conventions).")
    return CalibrationFolder(path, res, cal, nom)


def _put(row: dict, fig: str, pred: FigurePrediction, measured: float) -> tuple[str, str]:
    row[f"{fig}_predicted_mm"] = pred.value_mm
    row[f"{fig}_predicted_std_mm"] = pred.std_mm
    return judge_prediction(measured, pred)


def _judge_item(row: dict, preds: dict, measured: dict, source: str) -> tuple | None:
    """Fill one item's prediction keys; returns its per-figure verdicts."""
    if not preds:
        return None
    judged = {f: _put(row, f, p, measured[f]) for f, p in preds.items()}
    row["prediction_source"] = source
    verdicts = [v for v, _ in judged.values()]
    row["verdict"] = min(verdicts, key=ORDER.__getitem__)
    row["verdict_text"] = "; ".join(f"{f}: {t}" for f, (_, t) in judged.items())
    return judged


def _recorded(res: dict) -> dict[str, dict]:
    """The calibration's own per-circle predictions: ``{name: (entry)}``."""
    return {c["name"]: c for c in res.get("circles", [])
            if (c.get("prediction") or {}).get("re") is not None}


def _before_campaigns(paths, nominal, range_mm, allow_outside_data):
    out = []
    for p in paths:
        if Path(p).suffix.lower() != ".toml":
            continue
        camp = read_campaign(p, resolve=False, range_mm=range_mm,
                             allow_outside_data=allow_outside_data)
        if camp.robot.param_names != nominal.param_names:
            raise InputError(f"{p}: its robot {camp.robot.name!r} is not the robot "
                             f"the calibration calibrated ({nominal.name!r}).")
        out.append(replace(camp, robot=nominal).resolved())
    return out


def _mean_prediction(preds: list[FigurePrediction], source: str) -> FigurePrediction:
    par = float(np.mean([p.parameter_std_mm for p in preds]))
    noise = float(np.sqrt(np.sum([p.noise_std_mm ** 2 for p in preds]))) / len(preds)
    value = float(np.mean([p.value_mm for p in preds]))

    std = float(np.hypot(par, noise))
    return FigurePrediction(value, max(std, PREDICTION_FLOOR_MM) if np.isfinite(std)
                            else float("nan"), par, noise, source)


def add_predictions(results: dict, cal: CalibrationFolder, before_paths, after, before, *,
                    range_mm: float | None = 1.0, allow_outside_data: bool = False) -> None:
    """Add the predictions and verdicts of ``cal`` to ``results`` (the figures of
    :func:`~dbbcal.workflow.verification.evaluate_verification` of ``after`` against
    ``before``, both :class:`~dbbcal.workflow.verification.VerificationInputs`, read from
    ``before_paths``), in place (module docstring)."""
    cov = cal.covariance
    recorded = _recorded(cal.results)
    camps = _before_campaigns(before_paths or (), cal.nominal, range_mm, allow_outside_data)
    computed: dict[str, dict] = {}
    for camp in camps:
        computed.update(predicted_figures(camp, cal.calibrated, cov))
    circle_preds: dict[str, list] = {"re": [], "G": []}
    overall = []
    unpredicted = []
    for row in results["circles"]:
        name = row["name"]
        rec = recorded.get(name)
        if rec is not None:
            _check_same_circle(row, rec, cal.path)
            preds = {f: FigurePrediction.from_json_dict(rec["prediction"][f])
                     for f in ("re", "G")}
            src = f"the calibration's prediction ({rec.get('after_source', '')})"
        elif name in computed:
            preds, src = computed[name], "predicted from the before-measurement"
        else:
            unpredicted.append(name)
            row["verdict"] = "no prediction"
            continue
        _judge_item(row, preds, {"re": row["re_after_mm"], "G": row["G_after_mm"]}, src)
        for f in ("re", "G"):
            circle_preds[f].append((preds[f], row[f"{f}_after_mm"]))
    s = results["summary"]
    for f, key in (("re", "re"), ("G", "G")):
        pairs = circle_preds[f]
        if not pairs:
            continue
        mp = _mean_prediction([p for p, _ in pairs], "mean of the circles")
        measured = float(np.mean([m for _, m in pairs]))
        s[f"{key}_mean_predicted_mm"] = mp.value_mm
        s[f"{key}_mean_predicted_std_mm"] = mp.std_mm
        s[f"{key}_mean_measured_mm"] = measured
        v, text = judge_prediction(measured, mp)
        s[f"{key}_mean_verdict"] = v
        overall.append((v, f"mean {'RE' if f == 're' else f} of {len(pairs)} circle(s): "
                            f"{text}"))
    for name, e in results["interferometer"].items():
        if name not in computed:
            unpredicted.append(name)
            e["verdict"] = "no prediction"
            continue
        judged = _judge_item(e, computed[name], {"range": e["range_after_mm"],
                                                "std": e["std_after_mm"]},
                             "predicted from the before-measurement")
        overall += [(v, f"line {name} {f}: {t}") for f, (v, t) in judged.items()]
    _pose_predictions(results, cal, cov, after, before, overall, unpredicted)
    _overall(results, overall, unpredicted, cal.path)


def _check_same_circle(row: dict, rec: dict, path: Path) -> None:
    a, b = row.get("centre_mm"), rec.get("centre_mm")
    if a is not None and b is not None and float(np.abs(np.subtract(a, b)).max()) > 0.1:
        raise InputError(f"circle {row['name']!r} is centred at {a} mm but the calibration "
                         f"{path} has it at {b} mm: not the same circle; give the after "
                         "measurements of the calibration's circles")


def _pose_predictions(results, cal, cov, after, before, overall, unpredicted) -> None:
    if not results.get("poses"):
        return
    befores = list(before.poses) if before is not None else []
    for (name, entry), b in zip(results["poses"].items(), befores or [None] * len(
            results["poses"]), strict=True):
        preds = pose_predictions(b.data, cal.calibrated, cov) if b is not None else {}
        if not preds:
            unpredicted.append(name)
            continue
        judged = []
        for p in entry["poses"]:
            if p["pose"] in preds:
                _judge_item(p, {"AP": preds[p["pose"]]}, {"AP": p["AP_after_mm"]},
                            preds[p["pose"]].source)
                judged.append((preds[p["pose"]], p["AP_after_mm"]))
        if judged:
            mp = _mean_prediction([p for p, _ in judged], "mean of the poses")
            measured = float(np.mean([m for _, m in judged]))
            entry["AP_mean_predicted_mm"] = mp.value_mm
            entry["AP_mean_predicted_std_mm"] = mp.std_mm
            v, text = judge_prediction(measured, mp)
            entry["verdict"] = v
            overall.append((v, f"mean AP of {name}: {text}"))


def _overall(results: dict, overall: list, unpredicted: list, path: Path) -> None:
    results["calibration"] = str(path)
    if not overall:
        results["verdict"] = "no prediction"
        results["verdict_text"] = ("nothing of AFTER could be predicted: give the --before "
                                   "campaign TOML (or the calibration's circles)")
        return
    v = min((x for x, _ in overall), key=ORDER.__getitem__)
    results["verdict"] = v
    head = {"as predicted": "as predicted: every measured figure lies within the "
                            "prediction's uncertainty",
            "did not deliver": "the model did not deliver",
            "uncertainty unknown": "not judged: the prediction's uncertainty is unknown",
            "better than predicted": "better than predicted"}[v]
    parts = [t for _, t in overall]
    if unpredicted:
        parts.append(f"no prediction for {', '.join(unpredicted[:6])}" + (
            f" and {len(unpredicted) - 6} more" if len(unpredicted) > 6 else ""))
    results["verdict_text"] = head
    results["verdict_parts"] = parts
    if v == "did not deliver":
        results["warnings"].append("the model did not deliver: " + "; ".join(
            t for x, t in overall if x == "did not deliver"))
