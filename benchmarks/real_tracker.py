"""Public real laser-tracker data of an industrial arm, through the pose campaign.

The data: R. A. Boby and A. Klimchik, "Laser Tracker Pose Data for Kinematic
Identification", https://github.com/RABKKK/LaserTrackerPoseData4KinIdent (commit
e143dda, December 2020), the data of their article "Combination of geometric and
parametric approaches for kinematic identification of an industrial robot" (Robotics and
Computer-Integrated Manufacturing, 2021). A FANUC R-2000iC/165F class arm (the reach,
1807 mm to the faceplate at zero, and the FANUC J2/J3 coupling of its joint log say so)
measured by a laser tracker at 36 poses, three reflectors (SMR) on a nest at every pose:
each joint swept on its own (6 poses per joint). The repository carries no licence, so
its files are not shipped with dbbcal: this script downloads them (or reads them from
``--data DIR``) and converts them into a pose campaign:

* ``robot.toml``: the nominal FANUC R-2000iC/165F (benchmarks/data/fanuc-r2000ic-165f.toml);
* ``tracker.csv``: the model joints (deg, converted from the controller's J1..J6, see the
  robot file), the tracker coordinates of each reflector (untouched), the point name and
  the pose id, one station (``frame = "instrument"``: the tracker's placement is fitted);
* ``[tool_points]``: the three reflectors in the faceplate frame, nominal values from the
  authors' identified faceplate-to-nest transform (TransFlangtoNest0.csv) and the mean
  reflector distances; they are fitted.

The split: the authors publish no held-out set with these data, so the held-out figures
are K-fold cross-validation by pose (all three reflectors of a pose in one fold; pose i in
fold i mod K, K = 6 by default: every fold holds one pose of every joint sweep out).

The baseline printed: a plain least squares of every identifiable parameter (the
identifiability analysis of dbbcal at the nominal model: joint parameters, tool points,
with the station placement free), solved by scipy's Levenberg-Marquardt with the exact
Jacobian, per fold; and the nominal model with only the station fitted. Beside them the
default: the command ``dbbcal calibrate`` with its defaults on each fold's training poses
(a campaign folder of those rows), its calibrated robot (tool points included) and the
station placement of its ``results.json`` predicting the held-out poses.

    python benchmarks/real_tracker.py [--data DIR] [--out DIR] [--folds K] [--no-default]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import resource
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

import dbbcal
from _github_data import github_files
from dbbcal.campaign.poses import PoseSet, read_pose_tables
from dbbcal.campaign.poses_write import pose_tables_toml, write_pose_csv
from dbbcal.compensation.calibrated_robot import read_calibrated
from dbbcal.identification.identifiability import analyse_jacobian, characteristic_length

HERE = Path(__file__).resolve().parent
ROBOT_FILE = HERE / "data" / "fanuc-r2000ic-165f.toml"
REPO = "RABKKK/LaserTrackerPoseData4KinIdent"
COMMIT = "e143dda2bf5280359912ed7618f2b63d7e262b58"
FILES = ("N1N2N3Jval.csv", "TransFlangtoNest0.csv")
POINT_NAMES = ("SMR1", "SMR2", "SMR3")
PUBLISHED = None
"""The authors' held-out figures on a stated split: none is published with these data."""


# ---------------------------------------------------------------- the source files
def load_source(data_dir: Path | None) -> dict[str, np.ndarray]:
    """The two source files as arrays, from ``data_dir`` or downloaded from GitHub."""
    files = github_files(data_dir, REPO, COMMIT, FILES, prefix="real-tracker-", timeout_s=30,
                         holds=f"{', '.join(FILES)} from https://github.com/{REPO}")
    out = {name: np.loadtxt(files[name]) for name in FILES}
    if out[FILES[0]].shape != (36, 21) or out[FILES[1]].shape != (3, 4):
        sys.exit(f"{data_dir}: not the files of {REPO} at {COMMIT[:7]} (unexpected shapes "
                 f"{out[FILES[0]].shape}, {out[FILES[1]].shape}).")
    return out


def controller_to_model_deg(j: np.ndarray) -> np.ndarray:
    """(N, 6) FANUC controller J1..J6 (deg) -> the robot file's joint variables (deg)."""
    j = np.asarray(j, dtype=float)
    return np.column_stack([j[:, 0], j[:, 1], -(j[:, 2] + j[:, 1]), -j[:, 3], -j[:, 4],
                            -j[:, 5]])


def nominal_tool_points(smr: np.ndarray, flange_to_nest: np.ndarray) -> dict:
    """The reflectors in the faceplate frame (mm): the nest frame of the authors (origin
    SMR2, x towards SMR1, SMR3 in the xy plane) from the mean measured distances, placed by
    their faceplate-to-nest transform."""
    d12, d23, d13 = (np.linalg.norm(smr[:, a] - smr[:, b], axis=1).mean()
                     for a, b in ((0, 1), (2, 1), (0, 2)))
    x3 = (d23 ** 2 + d12 ** 2 - d13 ** 2) / (2 * d12)
    nest = np.array([[d12, 0, 0], [0, 0, 0], [x3, np.sqrt(d23 ** 2 - x3 ** 2), 0]])
    pts = nest @ flange_to_nest[:, :3].T + flange_to_nest[:, 3]
    return dict(zip(POINT_NAMES, pts, strict=True))


def write_tracker_campaign(folder: Path, src: dict) -> Path:
    """Convert the source files into a pose campaign folder; returns the campaign TOML."""
    folder.mkdir(parents=True, exist_ok=True)
    raw = src[FILES[0]]
    smr = raw[:, :9].reshape(-1, 3, 3)                   # (36 poses, 3 reflectors, xyz)
    q = controller_to_model_deg(raw[:, 15:21])
    n = q.shape[0]
    pts = nominal_tool_points(smr, src[FILES[1]])
    s = PoseSet(name="tracker", data_file="tracker.csv", source="", frame="instrument",
                instrument="laser-tracker", noise_mm=0.0, noise_default=True,
                joints_deg=np.repeat(q, 3, axis=0), xyz_mm=smr.reshape(-1, 3),
                points=POINT_NAMES * n,
                poses=tuple(f"P{i + 1:02d}" for i in range(n) for _ in range(3)),
                stations=("T1",) * (3 * n), time_s=None, payload_kg=None,
                lines=np.zeros(3 * n, dtype=int))
    write_pose_csv(folder / "tracker.csv", s, force=True)
    (folder / "robot.toml").write_text(ROBOT_FILE.read_text(encoding="utf-8"),
                                       encoding="utf-8")
    toml = ['robot = "robot.toml"',
            f'name = "Boby & Klimchik laser-tracker data ({REPO}, {COMMIT[:7]})"']
    toml += pose_tables_toml([s], pts)
    (folder / "campaign.toml").write_text("\n".join(toml) + "\n", encoding="utf-8")
    return folder / "campaign.toml"


def read_tracker_campaign(path: Path):
    """The robot, tool points and pose set of the converted campaign (the pose reader)."""
    doc = tomllib.loads(path.read_text(encoding="utf-8"))
    robot = dbbcal.load_robot(path.parent / doc["robot"])
    points, sets = read_pose_tables(doc, str(path), path.parent, robot.n_joints,
                                    lambda f, where: path.parent / f)
    return robot, points, sets[0]


# ---------------------------------------------------------------- the plain fit
def kabsch(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R and translation t minimising ||R a + t - b|| over rows (N, 3)."""
    ca, cb = a.mean(0), b.mean(0)
    u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
    d = np.diag([1.0, 1.0, np.sign(np.linalg.det(vt.T @ u.T))])
    r = vt.T @ d @ u.T
    return r, cb - r @ ca


class PoseFit:
    """Residuals and exact Jacobian of the measured reflector positions.

    Variables: the robot's 24 joint parameters, the three points' xyz (tool frame) and the
    station placement (the robot's base parameters: tracker <- robot base); the robot
    file's [tool] is the identity and held.
    """

    def __init__(self, robot, points: dict, s: PoseSet, rows: np.ndarray):
        self.robot = robot
        self.names = list(points)
        self.q = s.joints_rad[rows]
        self.meas = s.xyz_mm[rows]
        self.which = np.array([self.names.index(p) for p in np.array(s.points)[rows]])
        self.nk = robot.n_kinematic
        self.x_names = (robot.param_names[:self.nk]
                        + [f"{p}_{c}" for p in self.names for c in "xyz"]
                        + robot.param_names[self.nk:self.nk + 6])

    def unpack(self, x: np.ndarray):
        v = self.robot.params.copy()
        v[:self.nk] = x[:self.nk]
        v[self.nk:self.nk + 6] = x[-6:]
        pts = x[self.nk:-6].reshape(-1, 3)
        return self.robot.with_params(v), pts

    def start(self, points: dict) -> np.ndarray:
        """Nominal parameters, nominal points, station from a rigid fit of the nominal."""
        pts = np.array([points[n] for n in self.names])
        x = np.concatenate([self.robot.params[:self.nk], pts.ravel(), np.zeros(6)])
        model, _ = self.unpack(x)
        r, t = kabsch(self._predict(model, pts), self.meas)
        rpy = Rotation.from_matrix(r).as_euler("ZYX")[::-1]
        x[-6:] = np.concatenate([t, rpy])
        return x

    def _predict(self, model, pts) -> np.ndarray:
        out = np.empty_like(self.meas)
        for k, p in enumerate(pts):
            m = self.which == k
            out[m] = model.with_tool([*p, 0.0, 0.0, 0.0]).fk_positions(self.q[m])
        return out

    def residuals(self, x: np.ndarray) -> np.ndarray:
        model, pts = self.unpack(x)
        return (self.meas - self._predict(model, pts)).ravel()

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """d(predicted)/dx, (3N, len(x))."""
        model, pts = self.unpack(x)
        jac = np.zeros((self.meas.shape[0], 3, x.size))
        for k, p in enumerate(pts):
            m = self.which == k
            jk = model.with_tool([*p, 0.0, 0.0, 0.0]).param_jacobian(self.q[m])
            jac[m, :, :self.nk] = jk[:, :, :self.nk]
            jac[m, :, -6:] = jk[:, :, self.nk:self.nk + 6]
            jac[m, :, self.nk + 3 * k:self.nk + 3 * k + 3] = jk[:, :, self.nk + 6:self.nk + 9]
        return jac.reshape(-1, x.size)

    def errors(self, x: np.ndarray) -> np.ndarray:
        """(N,) 3-D distance of each prediction from its measurement, mm."""
        return np.linalg.norm(self.residuals(x).reshape(-1, 3), axis=1)


def identifiable_columns(fit: PoseFit, x: np.ndarray) -> tuple[np.ndarray, object]:
    """Indices of x fitted by the plain least squares: the identifiable joint parameters and
    point coordinates (dbbcal's analysis, station placement as nuisance) plus the station."""
    jac = fit.jacobian(x)
    nk = fit.nk + 3 * len(fit.names)
    is_len = np.concatenate([fit.robot.is_length[:fit.nk], np.ones(nk - fit.nk, bool)])
    lc = characteristic_length(fit.meas)
    ident = analyse_jacobian(jac[:, :nk], jac[:, nk:], fit.x_names[:nk], fit.x_names[nk:],
                             is_len, lc)
    cols = [fit.x_names.index(n) for n in ident.identifiable]
    cols += [fit.x_names.index(n) for n in ident.nuisance_identifiable]
    return np.array(sorted(cols)), ident


def plain_least_squares(fit: PoseFit, x0: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """LM over ``cols`` of x (the others held at ``x0``); returns the solution."""
    def f(z):
        x = x0.copy()
        x[cols] = z
        return fit.residuals(x)

    def jac(z):
        x = x0.copy()
        x[cols] = z
        return -fit.jacobian(x)[:, cols]

    sol = least_squares(f, x0[cols], jac=jac, method="lm", x_scale="jac", xtol=1e-12,
                        ftol=1e-12, gtol=1e-12, max_nfev=200)
    x = x0.copy()
    x[cols] = sol.x
    return x


def default_calibration(campaign: Path, s: PoseSet, train: np.ndarray, work: Path,
                        options: tuple[str, ...] = ()):
    """``dbbcal calibrate`` (the command, its defaults) on the training rows of ``s``:
    the calibrated robot (None when it wrote none) and the station placement (4, 4) it
    found, and the CPU seconds the command took."""
    folder = work / "train"
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    sub = dataclasses.replace(
        s, joints_deg=s.joints_deg[train], xyz_mm=s.xyz_mm[train],
        points=tuple(np.array(s.points)[train]), poses=tuple(np.array(s.poses)[train]),
        stations=tuple(np.array(s.stations)[train]), lines=s.lines[train])
    write_pose_csv(folder / "tracker.csv", sub, force=True)
    for name in ("campaign.toml", "robot.toml"):
        shutil.copy(campaign.parent / name, folder / name)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    done = subprocess.run([sys.executable, "-m", "dbbcal", "calibrate",
                           str(folder / "campaign.toml"), "--out", str(work / "cal"),
                           "--force", "--quiet", *options], capture_output=True, text=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if done.returncode not in (0,):
        sys.exit(f"dbbcal calibrate failed on a fold ({done.returncode}): {done.stderr}")
    res = json.loads((work / "cal" / "results.json").read_text())
    model_file = work / "cal" / "calibrated_robot.toml"
    # the model file with its parameter families (the geometry alone when it has none)
    model = read_calibrated(model_file) if model_file.exists() else None
    placement = np.array(res["poses"][0]["station_placement"]["instrument_from_base"])
    return model, placement, cpu, res


def default_errors(model, placement, s: PoseSet, rows: np.ndarray) -> np.ndarray:
    """(n,) 3-D errors of the rows under a calibrated model (a
    :class:`~dbbcal.compensation.calibrated_robot.CalibratedRobot`: its tool points and
    parameter families, each pose static) placed by the station placement ``placement``
    (4, 4)."""
    out = np.empty(rows.size)
    for name in dict.fromkeys(np.array(s.points)[rows]):
        m = np.array(s.points)[rows] == name
        q = s.joints_rad[rows][m]
        p = model.fk_positions(q, model.context(q, ordered=False), point=name)
        out[m] = np.linalg.norm(p @ placement[:3, :3].T + placement[:3, 3]
                                - s.xyz_mm[rows][m], axis=1)
    return out


def cross_validate(robot, points, s: PoseSet, k_folds: int, campaign: Path | None = None,
                   options: tuple[str, ...] = ()) -> dict:
    """Held-out errors of the plain fit, of the nominal (station only) and, with the
    ``campaign`` file, of the default ``dbbcal calibrate``, K folds by pose."""
    pose = s.pose_index()
    held = {"plain": [], "nominal": [], "default": []}
    ranks, cpu = [], {"plain": 0.0, "default": 0.0}
    work = Path(tempfile.mkdtemp(prefix="real-tracker-folds-"))
    for k in range(k_folds):
        test = pose % k_folds == k
        train = np.flatnonzero(~test)
        fit = PoseFit(robot, points, s, train)
        x0 = fit.start(points)
        t0 = time.process_time()
        cols, ident = identifiable_columns(fit, x0)
        x_plain = plain_least_squares(fit, x0, cols)
        cpu["plain"] += time.process_time() - t0
        ranks.append(ident.rank)
        x_nom = plain_least_squares(fit, x0, np.arange(x0.size - 6, x0.size))
        other = PoseFit(robot, points, s, np.flatnonzero(test))
        held["plain"].append(other.errors(x_plain))
        held["nominal"].append(other.errors(x_nom))
        if campaign is not None:
            model, placement, c, _ = default_calibration(campaign, s, train, work, options)
            cpu["default"] += c
            if model is None:                 # nothing applied: the nominal model
                held["default"].append(other.errors(x_nom))
            else:
                held["default"].append(default_errors(model, placement, s,
                                                      np.flatnonzero(test)))
    return {"ranks": ranks, "cpu_s": cpu,
            **{k: np.concatenate(v) for k, v in held.items() if v}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, help="folder with the source files (else download)")
    ap.add_argument("--out", type=Path, help="write the converted campaign here (else a "
                    "temporary folder)")
    ap.add_argument("--folds", type=int, default=6, help="K of the K-fold split by pose")
    ap.add_argument("--no-default", action="store_true",
                    help="skip the default `dbbcal calibrate` of every fold")
    ap.add_argument("--option", action="append", default=[],
                    help="an option passed to `dbbcal calibrate` (repeat; e.g. --option "
                    "--rule --option columns); default none: the defaults")
    a = ap.parse_args(argv)
    src = load_source(a.data)
    out = a.out or Path(tempfile.mkdtemp(prefix="real-tracker-campaign-"))
    path = write_tracker_campaign(out, src)
    robot, points, s = read_tracker_campaign(path)
    print(f"campaign: {path} ({s.n_samples} rows, {len(s.pose_names())} poses, points "
          f"{', '.join(s.point_names())}, {s.instrument}, {s.noise_mm:g} mm 1 sigma)")
    full = PoseFit(robot, points, s, np.arange(s.n_samples))
    x0 = full.start(points)
    cols, ident = identifiable_columns(full, x0)
    t0 = time.process_time()
    x = plain_least_squares(full, x0, cols)
    cpu = time.process_time() - t0
    e_nom = full.errors(plain_least_squares(full, x0, np.arange(x0.size - 6, x0.size)))
    e_fit = full.errors(x)
    print(f"all {len(s.pose_names())} poses: {ident.rank} identifiable combinations of "
          f"{len(ident.param_names)} (joint parameters and point coordinates; station free)")
    print(f"  fit residual, nominal model (station only): mean {e_nom.mean():.3f} max "
          f"{e_nom.max():.3f} mm")
    print(f"  fit residual, plain least squares:          mean {e_fit.mean():.3f} max "
          f"{e_fit.max():.3f} mm ({cpu:.2f} s CPU)")
    options = tuple(a.option)
    cv = cross_validate(robot, points, s, a.folds, None if a.no_default else path, options)
    print(f"held out, {a.folds}-fold by pose (ranks {sorted(set(cv['ranks']))}):")
    for key, label in (("nominal", "nominal model (station only)"),
                       ("plain", "plain least squares, every identifiable parameter"),
                       ("default", "`dbbcal calibrate " + " ".join(options)
                        + "` (the command)" if options else
                        "default `dbbcal calibrate` (the command)")):
        if key not in cv:
            continue
        e = cv[key]
        cpu = f" ({cv['cpu_s'][key]:.1f} s CPU)" if key in cv["cpu_s"] else ""
        print(f"  {label:52s} mean {e.mean():.3f} max {e.max():.3f} mm{cpu}")
    if "default" in cv:
        print(f"  default / plain (mean held-out error): "
              f"{cv['default'].mean() / cv['plain'].mean():.3f}")
    print("  authors' published held-out figures: none published with these data "
          "(no held-out split)" if PUBLISHED is None else f"  authors: {PUBLISHED}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
