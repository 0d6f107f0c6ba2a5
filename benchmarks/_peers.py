"""Build peer models (pinocchio, Robotics Toolbox) from a dbbcal model, for benchmarks."""

from __future__ import annotations

import numpy as np


def pinocchio_model(model):
    """(pinocchio module, Model, tool frame id) or None when pinocchio is not installed."""
    try:
        import pinocchio as pin
    except ImportError:
        return None

    def se3(t):
        return pin.SE3(t[:3, :3].copy(), t[:3, 3].copy())

    segs = model.chain()[0]
    pm = pin.Model()
    parent = 0
    for i in range(model.n_joints):
        parent = pm.addJoint(parent, pin.JointModelRZ(), se3(segs[i]), f"j{i + 1}")
    fid = pm.addFrame(pin.Frame("tool", parent, 0, se3(segs[-1]), pin.FrameType.OP_FRAME))
    return pin, pm, fid


def toolbox_model(model):
    """A roboticstoolbox DHRobot (standard or modified DH, no Hayati beta) or None."""
    try:
        import roboticstoolbox as rtb
    except ImportError:
        return None
    links = []
    for j in model.joints:
        if j.convention == "mdh":
            links.append(rtb.RevoluteMDH(d=j.d, a=j.a, alpha=j.alpha, offset=j.theta))
        elif j.convention == "dh" or (j.convention == "hayati" and j.beta == 0.0):
            links.append(rtb.RevoluteDH(d=j.d or 0.0, a=j.a, alpha=j.alpha, offset=j.theta))
        else:
            return None
    return rtb.DHRobot(links)


def best_of(fn, repeat: int = 5) -> float:
    """Smallest wall time of ``repeat`` calls (s): the steady-state figure."""
    import time

    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best
