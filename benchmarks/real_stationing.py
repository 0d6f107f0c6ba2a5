"""Public real total-station data of a six-axis arm on a lifting column, through the pose
campaign: a second real set, with many stations and another instrument.

The data: Hilti Research, "Construction Robot Stationing Datasets",
https://github.com/Hilti-Research/construction_robot_stationing_datasets (commit f26546d,
July 2024), the data of "Enhancing Robotic Precision in Construction: A Modular Factor
Graph-based Framework for Deflection and Backlash Compensation Using High-Accuracy
Accelerometers". Licence CC BY-NC-SA 3.0: not shipped with dbbcal; this script downloads
the YAML files (or reads them from ``--data DIR``). A Doosan arm on Hilti's Trailblazer
(a tracked base with a lifting column) positioned at about 450 waypoints per dataset; a
Hilti PLT 300 total station measured a prism on the tool (the authors' standard deviation
0.75 mm per axis, from its datasheet). A *station* is one column height and one solution
space of the arm ("stationing" is the authors' word for fitting the robot's placement):
the placement of the arm's base there, column and mounting included, is fitted, so the
arm alone is the robot (benchmarks/data/doosan-dsr-arm.toml).

The authors' protocol, followed here: the robot is calibrated on ``flat.yaml`` ("dataset
used for calibration"); on each of the six other datasets (pallet, wooden slabs, seesaw,
outdoors at 9 C) every station of solution spaces 0 and 7 is placed by the rigid fit of
the model's prism positions to the four stationing points of the cross shape, and its
evaluation points are predicted. The figures are the authors' (95th percentiles of the
horizontal and vertical errors) and the mean and maximum 3-D error, for the nominal model
(the authors' own example), the default ``dbbcal calibrate`` and ``--rule columns``
(every identifiable parameter). The authors publish their results in the paper, not with
the data: none are printed beside ours.

    python benchmarks/real_stationing.py [--data DIR]
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

import dbbcal
from _github_data import github_files
from dbbcal.campaign.poses import PoseSet
from dbbcal.campaign.poses_write import pose_tables_toml, write_pose_csv
from dbbcal.compensation.calibrated_robot import CalibratedRobot, read_calibrated
from dbbcal.identification.pose_block import kabsch

HERE = Path(__file__).resolve().parent
ROBOT_FILE = HERE / "data" / "doosan-dsr-arm.toml"
REPO = "Hilti-Research/construction_robot_stationing_datasets"
COMMIT = "f26546d2f8fc8cf2adf619ffff69505126b0794e"
CALIBRATION = "flat"
EVALUATION = ("pallet", "orthogonal_wood", "wood_left_track", "seesaw", "diagonal_wood",
              "outdoor")
PRISM_MM = (1.01828, -100.91023, 335.65636)
"""The prism in the URDF's tool_link frame (its prism_calib joint), mm: the nominal."""
SIGMA_MM = 0.75
"""The authors' standard deviation of a total-station position, per axis (mm)."""
CROSS = ([0.25, 0.15, 0.48], [0.25, -0.15, 0.48], [0.4, 0.0, 0.48], [0.1, 0.0, 0.48])
"""The Cartesian commands of the authors' four stationing points (the cross shape)."""
SPACES = (0, 7)


def load(data_dir: Path | None) -> dict[str, dict]:
    """Every dataset's YAML, from ``data_dir`` or downloaded from GitHub."""
    try:
        import yaml
    except ImportError:
        sys.exit("this benchmark reads YAML: pip install pyyaml")
    names = (CALIBRATION, *EVALUATION)
    files = github_files(data_dir, REPO, COMMIT, [f"data/datasets/{n}.yaml" for n in names],
                         prefix="real-stationing-", holds="the datasets' YAML files")
    return {n: yaml.safe_load(files[f"{n}.yaml"].read_text(encoding="utf-8")) for n in names}


def measurements(doc: dict):
    """``(station name, kind, measurement dict)`` of every measurement of a dataset;
    kind is ``"stationing"`` or ``"evaluation"``."""
    for h, hd in doc["column_heights"].items():
        for space, sd in hd["solution_spaces"].items():
            for kind in ("stationing", "evaluation"):
                for m in sd.get(f"{kind}_measurements") or []:
                    yield f"h{float(h):g}-s{space}", space, kind, m


def pose_set(doc: dict, name: str) -> PoseSet:
    """Every measurement of a dataset as a pose set in the total station's frame (one
    station per column height and solution space; time from the first reading)."""
    rows = list(measurements(doc))
    q = np.degrees([np.asarray(m["joint_states"][1:7], float) for *_, m in rows])
    xyz = 1000.0 * np.array([m["prism_position"] for *_, m in rows], float)
    t = np.array([m["time"] for *_, m in rows], float)
    return PoseSet(name=name, data_file=f"{name}.csv", source="", frame="instrument",
                   instrument="optical", noise_mm=SIGMA_MM, noise_default=False,
                   joints_deg=q, xyz_mm=xyz, points=("prism",) * len(rows),
                   poses=tuple(f"{st}:{k[0]}{m['id']}" for st, _, k, m in rows),
                   stations=tuple(st for st, *_ in rows), time_s=t - t.min(),
                   payload_kg=None, lines=np.zeros(len(rows), dtype=int))


def write_campaign(folder: Path, doc: dict) -> Path:
    """The calibration dataset as a campaign folder; returns its TOML."""
    folder.mkdir(parents=True, exist_ok=True)
    s = pose_set(doc, "total_station")
    write_pose_csv(folder / s.data_file, s, force=True)
    shutil.copy(ROBOT_FILE, folder / "robot.toml")
    toml = ['robot = "robot.toml"',
            f'name = "Hilti stationing data, {CALIBRATION}.yaml ({REPO}, {COMMIT[:7]})"']
    toml += pose_tables_toml([s], {"prism": PRISM_MM})
    (folder / "campaign.toml").write_text("\n".join(toml) + "\n", encoding="utf-8")
    return folder / "campaign.toml"


def calibrate(campaign: Path, out: Path, options=()) -> dbbcal.RobotModel | None:
    """The command ``dbbcal calibrate`` on the campaign: the calibrated robot (None when
    none was written)."""
    done = subprocess.run([sys.executable, "-m", "dbbcal", "calibrate", str(campaign),
                           "--out", str(out), "--force", "--quiet", *options],
                          capture_output=True, text=True)
    if done.returncode not in (0, 1) or not (out / "results.json").exists():
        sys.exit(f"dbbcal calibrate failed ({done.returncode}): {done.stderr}")
    f = out / "calibrated_robot.toml"
    res = json.loads((out / "results.json").read_text())
    if done.returncode == 1:                      # no model: why, and the nominal stays
        print(f"  {' '.join(options) or 'default':14s} no model: "
              f"{res['status'].get('why_no_model', done.stderr.strip())[:160]}")
        return None
    print(f"  {' '.join(options) or 'default':14s} {res['status']['state']}, "
          f"{res['trust']['fitted_combinations'] if res.get('trust') else '-'} combinations "
          f"of rank {res['identifiability']['rank']}; in sample "
          f"{1e3 * res['residual_rms_by_kind_mm']['pose']['before']:.0f} -> "
          f"{1e3 * res['residual_rms_by_kind_mm']['pose']['after']:.0f} um RMS")
    return read_calibrated(f) if f.exists() else None


def stationing_errors(model, doc: dict) -> np.ndarray:
    """(n, 3) errors of every evaluation point of a dataset (solution spaces 0 and 7),
    each station placed by the rigid fit on its cross-shaped stationing points, mm."""
    if not isinstance(model, CalibratedRobot):         # a nominal RobotModel
        model = CalibratedRobot(model)
    by_station: dict[str, dict[str, list]] = {}
    for st, space, kind, m in measurements(doc):
        if space not in SPACES:
            continue
        d = by_station.setdefault(st, {"stationing": [], "evaluation": []})
        if kind == "evaluation" or (m["doosan_cmd"] in CROSS
                                    and len(d["stationing"]) < len(CROSS)):
            d[kind].append(m)
    out = []
    for d in by_station.values():
        if len(d["stationing"]) < 3 or not d["evaluation"]:
            continue

        def pos(ms):
            q = np.array([m["joint_states"][1:7] for m in ms], float)
            p = model.fk_positions(q, model.context(q, ordered=False), point="prism")
            return p, 1000.0 * np.array([m["prism_position"] for m in ms])

        p_s, y_s = pos(d["stationing"])
        r, t = kabsch(p_s, y_s)
        p_e, y_e = pos(d["evaluation"])
        out.append(y_e - (p_e @ r.T + t))
    return np.vstack(out)


def figures(e: np.ndarray) -> str:
    d3 = np.linalg.norm(e, axis=1)
    return (f"95 % xy {np.percentile(np.linalg.norm(e[:, :2], axis=1), 95):6.2f}  "
            f"95 % z {np.percentile(np.abs(e[:, 2]), 95):6.2f}  mean {d3.mean():6.2f}  "
            f"max {d3.max():6.2f} mm")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, help="folder with the datasets' YAML (else download)")
    a = ap.parse_args(argv)
    docs = load(a.data)
    work = Path(tempfile.mkdtemp(prefix="real-stationing-run-"))
    camp = write_campaign(work / "campaign", docs[CALIBRATION])
    s = dbbcal.read_campaign(camp).poses[0]
    print(f"calibration campaign {camp}: {s.n_samples} points, {len(s.station_names())} "
          f"stations, {s.instrument} {s.noise_mm:g} mm")
    nominal = dbbcal.load_robot(ROBOT_FILE).with_tool_points({"prism": PRISM_MM})
    models = {"nominal model": nominal,
              "default dbbcal calibrate": calibrate(camp, work / "cal"),
              "dbbcal calibrate --rule columns": calibrate(camp, work / "cal-columns",
                                                           ("--rule", "columns"))}
    print("held out: the other six datasets, each station placed on its 4 stationing points")
    for label, model in models.items():
        if model is None:
            print(f"  {label:32s} no model written")
            continue
        e = np.vstack([stationing_errors(model, docs[n]) for n in EVALUATION])
        print(f"  {label:32s} {figures(e)} ({e.shape[0]} points)")
    print("  the authors' figures: in their paper, not published with the data")
    return 0


if __name__ == "__main__":
    sys.exit(main())
