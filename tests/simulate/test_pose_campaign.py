"""The virtual cell's pose campaigns: files the pose reader takes, and the truth that
reproduces them."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest

import dbbcal
from dbbcal.campaign.poses import INSTRUMENTS, read_pose_tables
from dbbcal.errors import InputError
from dbbcal.simulate.effects import default_effects
from dbbcal.simulate.poses import PoseCellConfig, write_virtual_pose_campaign


def _read(folder):
    path = folder / "campaign.toml"
    doc = tomllib.loads(path.read_text(encoding="utf-8"))
    robot = dbbcal.load_robot(doc["robot"])
    points, sets = read_pose_tables(doc, str(path), folder, robot.n_joints,
                                    lambda f, where: folder / f)
    return robot, points, sets[0], json.loads((folder / "truth.json").read_text())


@pytest.mark.parametrize("frame, stations", [("instrument", 2), ("base", 1)])
def test_truth_reproduces_the_readings(tmp_path, frame, stations):
    # geometric robot, tiny noise: the true model at the logged joints, the true points
    # and the station placements give back every reading
    cfg = PoseCellConfig(seed=5, n_poses=12, frame=frame, stations=stations, noise_mm=1e-9,
                         effects=default_effects().off())
    write_virtual_pose_campaign(tmp_path / "c", cfg)
    _robot, points, s, truth = _read(tmp_path / "c")
    true = dbbcal.load_robot(tmp_path / "c" / "true_robot.toml")
    assert s.n_samples == 36 and len(s.pose_names()) == 12 and s.frame == frame
    assert set(points) == {"SMR1", "SMR2", "SMR3"}
    frames = true.fk(s.joints_rad)
    for r in range(s.n_samples):
        p = np.array(truth["tool_points_true_mm"][s.points[r]])
        t = frames[r]
        if frame == "instrument":
            t = np.array(truth["stations"][s.stations[r]]["instrument_from_base"]) @ t
        np.testing.assert_allclose(t[:3, :3] @ p + t[:3, 3], s.xyz_mm[r], atol=1e-6)
    if frame == "instrument":
        assert s.station_names() == ["T1", "T2"]
        a, b = (np.array(truth["stations"][k]["instrument_from_base"]) for k in ("T1", "T2"))
        assert np.abs(a - b).max() > 100.0         # two different placements
    else:
        assert s.stations is None and truth["stations"] == {}
    # the true points are off their nominal values, as a real nest is
    off = [np.linalg.norm(np.array(truth["tool_points_true_mm"][k]) - points[k]) for k in points]
    assert 0.01 < max(off) < 2.0


def test_noise_and_effects_show_in_the_readings(tmp_path):
    cfg = PoseCellConfig(seed=2, n_poses=10, frame="base")
    write_virtual_pose_campaign(tmp_path / "c", cfg)
    robot, _points, s, truth = _read(tmp_path / "c")
    assert s.noise_default and s.noise_mm == INSTRUMENTS["laser-tracker"].sigma_mm
    assert "compliance" in truth["effects_on"]
    true = dbbcal.load_robot(tmp_path / "c" / "true_robot.toml")
    frames = true.fk(s.joints_rad)
    pts = np.array([truth["tool_points_true_mm"][p] for p in s.points])
    pred = np.einsum("nij,nj->ni", frames[:, :3, :3], pts) + frames[:, :3, 3]
    err = np.linalg.norm(pred - s.xyz_mm, axis=1)
    # the drives' effects and the tracker's noise: more than the noise alone, less than
    # the geometric errors of the nominal model
    assert err.mean() > 3 * s.noise_mm
    nominal = robot.fk(s.joints_rad)
    pred_nom = np.einsum("nij,nj->ni", nominal[:, :3, :3], pts) + nominal[:, :3, 3]
    assert np.linalg.norm(pred_nom - s.xyz_mm, axis=1).mean() > err.mean()
    assert np.all(np.diff(s.time_s) > 0)


def test_same_seed_same_robot_as_the_circle_campaigns(tmp_path):
    from dbbcal.simulate.experiment import ExperimentConfig
    from dbbcal.simulate.geometric import draw_geometric_errors

    write_virtual_pose_campaign(tmp_path / "c", PoseCellConfig(seed=7, n_poses=2))
    truth = json.loads((tmp_path / "c" / "truth.json").read_text())
    cfg = ExperimentConfig(seed=7)
    nominal = dbbcal.load_robot(cfg.robot)
    errs = draw_geometric_errors(nominal, cfg.length_error_mm, np.radians(cfg.angle_error_deg),
                                 np.random.default_rng([7, 1]))
    assert truth["geometric_errors"] == pytest.approx(errs)


def test_bad_configs_are_refused(tmp_path):
    for kw in ({"frame": "world"}, {"instrument": "theodolite"}, {"stations": 2, "frame": "base"},
               {"n_poses": 0}, {"joint_share": 1.5}, {"noise_mm": 0.0}):
        with pytest.raises(InputError):
            PoseCellConfig(**kw)
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("mine")
    with pytest.raises(InputError, match="not empty"):
        write_virtual_pose_campaign(tmp_path / "full", PoseCellConfig(n_poses=2))


def test_simulate_measure_takes_a_pose_campaign(tmp_path):
    from click.testing import CliRunner

    from dbbcal.cli import main
    from dbbcal.compensation.joint_correction import JointProgram, write_program_csv

    write_virtual_pose_campaign(tmp_path / "c", PoseCellConfig(seed=1, n_poses=4))
    q = np.radians([[10, -20, 50, 5, 40, 10], [30, -10, 40, 0, 60, -20]])
    write_program_csv(tmp_path / "p.csv", JointProgram(q, names=["a", "b"]))
    r = CliRunner().invoke(main, ["simulate", "measure", "--robot-from", str(tmp_path / "c"),
                                  "--program", str(tmp_path / "p.csv"), "--out",
                                  str(tmp_path / "m.csv"), "--cycles", "2"])
    assert r.exit_code == 0, r.output
    rows = (tmp_path / "m.csv").read_text().splitlines()
    assert rows[0].startswith("pose,cycle") and len(rows) == 1 + 2 * 2
    r = CliRunner().invoke(main, ["simulate", "measure", "--robot-from", str(tmp_path / "c"),
                                  "--out", str(tmp_path / "after")])
    assert r.exit_code == 2 and "--program" in r.output
