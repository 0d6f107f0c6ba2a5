"""Forward-kinematics throughput: dbbcal against the peers installed here, one run.

Run: ``python3 benchmarks/fk.py [--poses N]``. Prints poses per second (single core,
best of several runs) and the ratio of ours to each peer. Targets (issue 2): at least
5 million poses/s for the EPSON model and at least 3x pinocchio driven from a Python loop.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import numpy as np

import dbbcal
from _peers import best_of, pinocchio_model, toolbox_model


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--poses", type=int, default=1_000_000)
    ap.add_argument("--peer-poses", type=int, default=20_000,
                    help="poses for the per-pose Python loops of the peers")
    ap.add_argument("--robot", default="epson-c4-a901")
    args = ap.parse_args()

    model = dbbcal.load_robot(args.robot)
    rng = np.random.default_rng(0)
    q = rng.uniform(-np.pi, np.pi, (args.poses, model.n_joints))
    qp = q[: args.peer_poses]
    rows = []
    t = best_of(lambda: model.fk_positions(q))
    ours_pos = args.poses / t
    rows.append(("dbbcal fk_positions (batched)", ours_pos))
    t = best_of(lambda: model.fk(q))
    ours_full = args.poses / t
    rows.append(("dbbcal fk, full 4x4 (batched)", ours_full))

    peers = []
    pin_built = pinocchio_model(model)
    if pin_built is not None:
        pin, pm, fid = pin_built
        data = pm.createData()

        def pin_loop():
            for k in range(len(qp)):
                pin.forwardKinematics(pm, data, qp[k])
                pin.updateFramePlacement(pm, data, fid)

        ref = []
        for k in range(5):
            pin.forwardKinematics(pm, data, qp[k])
            pin.updateFramePlacement(pm, data, fid)
            ref.append(data.oMf[fid].homogeneous.copy())
        assert np.allclose(np.array(ref), model.fk(qp[:5]), atol=1e-9)
        peers.append((f"pinocchio {pin.__version__} (Python loop)", len(qp) / best_of(pin_loop, 3)))
    else:
        print("pinocchio: not installed")
    robot = toolbox_model(model)
    if robot is not None:
        import roboticstoolbox as rtb

        sub = qp[:5000]
        peers.append((f"Robotics Toolbox {rtb.__version__} fkine (trajectory)",
                      len(sub) / best_of(lambda: robot.fkine(sub), 3)))
    else:
        print("roboticstoolbox: not installed")
    try:
        import pybotics  # noqa: F401

        print("pybotics: installed but not benchmarked here")
    except ImportError:
        print("pybotics: not installed")

    print(f"\nForward kinematics, {model.name}, one core ({args.poses:,} poses for dbbcal)")
    print(f"{'implementation':52s} {'poses/s':>14s} {'ours(full)/peer':>16s}")
    for name, rate in rows:
        print(f"{name:52s} {rate:14,.0f}")
    for name, rate in peers:
        print(f"{name:52s} {rate:14,.0f} {ours_full / rate:15.1f}x")
    print(f"\ntarget: >= 5,000,000 poses/s: positions {ours_pos:,.0f}, full {ours_full:,.0f}")


if __name__ == "__main__":
    main()
