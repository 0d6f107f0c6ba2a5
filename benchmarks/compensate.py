"""Compensation on the example campaign's virtual robot: full pose vs position-only
(minimum-norm), with and without the safety checks, inside and outside the validity domain.

The example campaign (examples/epson-30-planes, virtual cell seed 1, every effect on) is
calibrated with the default ``dbbcal calibrate`` (or ``--model`` gives a calibrated robot
TOML), then two programs of 40 random tool-down targets are compensated and replayed on
the virtual robot at rest (``VirtualRobot.static_position``: geometry, gravity compliance,
backlash, transmission error of the truth.json of the example):

* ``in-plane``: targets inside the area the 30 circles swept, at their height z = 120 mm
  (inside the validity domain);
* ``3-D``: targets in x -250..250, y 450..750, z 20..320 mm (mostly outside it).

Prints per program and method the RMS / max absolute position error, the RMS after a best
rigid fit (Kabsch), the largest joint correction, the points refused, and how many rows
the validity domain flags. Seeded; one run takes about a minute.

    python3 benchmarks/compensate.py [--model cal/calibrated_robot.toml]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

import dbbcal
from dbbcal.campaign import read_campaign
from dbbcal.compensation.joint_correction import compensate_program
from dbbcal.compensation.validity import check_rows, validity_domain
from dbbcal.kinematics.circle_paths import tool_poses

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "epson-30-planes"
N_TARGETS = 40
TOOL_RPY_DEG = (180.0, 0.0, 0.0)


def _calibrated(model_arg: str | None):
    if model_arg:
        return dbbcal.load_robot(model_arg)
    from click.testing import CliRunner

    from dbbcal.cli import main

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "cal"
        r = CliRunner().invoke(main, ["calibrate", str(EXAMPLE / "campaign.toml"), "--out",
                                      str(out), "--quiet"])
        if r.exit_code != 0:
            raise SystemExit(f"dbbcal calibrate failed: {r.output}")
        return dbbcal.load_robot(out / "calibrated_robot.toml")


def _rigid_rms(p: np.ndarray, t: np.ndarray) -> float:
    """RMS of |p - t| after the best rigid motion of p onto t (Kabsch, by SVD)."""
    pc, tc = p - p.mean(0), t - t.mean(0)
    u, _, vt = np.linalg.svd(pc.T @ tc)
    d = np.sign(np.linalg.det(u @ vt))
    r = u @ np.diag([1.0, 1.0, d]) @ vt
    return float(np.sqrt(np.mean(np.sum((pc @ r - tc) ** 2, axis=1))))


def _program(nominal, seed_q, rng, kind: str, hull_lo, hull_hi):
    if kind == "in-plane":
        pts = np.c_[rng.uniform(hull_lo[0], hull_hi[0], N_TARGETS),
                    rng.uniform(hull_lo[1], hull_hi[1], N_TARGETS), np.full(N_TARGETS, 120.0)]
    else:
        pts = np.c_[rng.uniform(-250, 250, N_TARGETS), rng.uniform(450, 750, N_TARGETS),
                    rng.uniform(20, 320, N_TARGETS)]
    poses = tool_poses(pts, np.radians(TOOL_RPY_DEG))
    return nominal.ik(poses, seed_q), pts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=None, help="calibrated robot TOML (default: calibrate "
                    "the example campaign now)")
    args = ap.parse_args()
    from dbbcal.simulate.effects import default_effects
    from dbbcal.simulate.robot import VirtualRobot

    camp = read_campaign(EXAMPLE / "campaign.toml")
    nominal = camp.robot
    truth = json.loads((EXAMPLE / "truth.json").read_text())
    robot = VirtualRobot(nominal, truth["geometric_errors"], default_effects(),
                         seed=truth["seed"])
    cal = _calibrated(args.model)
    domain = validity_domain(camp)
    # an inner box of the campaign's swept area (the hull is a rounded rectangle)
    hull = np.array(domain.planes[0].hull_mm)
    lo, hi = hull.min(0) + 60.0, hull.max(0) - 60.0
    seed_q = camp.circles[0].joints_rad[0]
    rng = np.random.default_rng(20261216)
    methods = [
        ("nominal (uncompensated)", None),
        ("full pose, no checks (before)", dict(position_only=False, max_correction_deg=None,
                                               singular_tol=0, correction_ratio=None)),
        ("full pose, checks", dict(position_only=False)),
        ("position-only min-norm, checks", dict(position_only=True)),
    ]
    print(f"domain: {domain.describe()}")
    print(f"{'program':9s} {'method':32s} {'rms mm':>8s} {'max mm':>8s} {'rigid rms':>9s} "
          f"{'max dq deg':>10s} {'refused':>7s}")
    for kind in ("in-plane", "3-D"):
        q, pts = _program(nominal, seed_q, rng, kind, lo, hi)
        check = check_rows(domain, nominal, q)
        for label, opts in methods:
            if opts is None:
                qc, refused, dq = q, 0, 0.0
            else:
                res = compensate_program(nominal, cal, q, **opts)
                qc = np.where(res.ok[:, None], res.q, q)   # refused points run uncorrected
                refused = int((~res.ok).sum())
                dq = float(np.degrees(np.abs(res.corrections[res.ok])).max()) if res.ok.any() \
                    else 0.0
            reached = robot.static_position(qc)
            err = np.linalg.norm(reached - pts, axis=1)
            print(f"{kind:9s} {label:32s} {np.sqrt(np.mean(err ** 2)):8.3f} {err.max():8.3f} "
                  f"{_rigid_rms(reached, pts):9.3f} {dq:10.3f} {refused:7d}")
        print(f"{kind:9s} validity domain: {len(check.outside)} of {len(q)} rows outside"
              f"{'; ' + check.plane if check.plane else ''}")


if __name__ == "__main__":
    main()
