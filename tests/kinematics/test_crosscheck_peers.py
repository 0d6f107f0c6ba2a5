"""Independent cross-checks of forward kinematics against pinocchio and the Robotics Toolbox.

Both peers are test-only dependencies; each model is rebuilt here from the DH tables with
the peer's own primitives, not from dbbcal's internal chain.
"""

import numpy as np
import pytest
from kin_helpers import perturbed_model, random_q

import dbbcal

TOL_MM = 1e-9


def _pin_model(model):
    pin = pytest.importorskip("pinocchio")

    def rx(a):
        return pin.SE3(pin.utils.rotate("x", a), np.zeros(3))

    def ry(a):
        return pin.SE3(pin.utils.rotate("y", a), np.zeros(3))

    def rz(a):
        return pin.SE3(pin.utils.rotate("z", a), np.zeros(3))

    def tx(v):
        return pin.SE3(np.eye(3), np.array([v, 0.0, 0.0]))

    def tz(v):
        return pin.SE3(np.eye(3), np.array([0.0, 0.0, v]))

    def frame(f):
        return (pin.SE3(np.eye(3), np.array(f[:3])) * rz(f[5]) * ry(f[4]) * rx(f[3]))

    pm = pin.Model()
    parent, pending = 0, frame(model.base)
    for i, j in enumerate(model.joints):
        if j.convention == "mdh":
            placement = pending * rx(j.alpha) * tx(j.a) * rz(j.theta)
            after = tz(j.d)
        elif j.convention == "hayati":
            placement = pending * rz(j.theta)
            after = tx(j.a) * rx(j.alpha) * ry(j.beta)
        else:
            placement = pending * rz(j.theta)
            after = tz(j.d) * tx(j.a) * rx(j.alpha)
        parent = pm.addJoint(parent, pin.JointModelRZ(), placement, f"j{i + 1}")
        pending = after
    tool = pending * frame(model.tool)
    pm.addFrame(pin.Frame("tool", parent, 0, tool, pin.FrameType.OP_FRAME))
    return pin, pm


@pytest.mark.parametrize("name", dbbcal.list_presets())
def test_fk_matches_pinocchio(name):
    model = perturbed_model(name, np.random.default_rng(31))  # every term non-zero
    pin, pm = _pin_model(model)
    data = pm.createData()
    fid = pm.getFrameId("tool")
    q = random_q(model, 200, np.random.default_rng(32))
    ours = model.fk(q)
    for k in range(len(q)):
        pin.forwardKinematics(pm, data, q[k])
        pin.updateFramePlacement(pm, data, fid)
        ref = data.oMf[fid].homogeneous
        np.testing.assert_allclose(ours[k], ref, atol=TOL_MM, rtol=0)


@pytest.mark.parametrize("name", ["epson-c4-a901", "puma560-mdh", "ur5e"])
def test_fk_matches_robotics_toolbox(name):
    rtb = pytest.importorskip("roboticstoolbox")
    from spatialmath import SE3

    model = dbbcal.load_robot(name)
    rng = np.random.default_rng(33)
    # the toolbox has no Hayati beta: perturb everything else (beta2 stays 0 on the EPSON)
    deltas = {n: rng.normal(0, 0.01) for n in model.param_names
              if not n.startswith(("beta", "base", "tool"))}
    model = model.perturbed(deltas)
    links = []
    for j in model.joints:
        if j.convention == "mdh":
            links.append(rtb.RevoluteMDH(d=j.d, a=j.a, alpha=j.alpha, offset=j.theta))
        else:
            assert j.convention == "dh" or j.beta == 0.0
            links.append(rtb.RevoluteDH(d=j.d or 0.0, a=j.a, alpha=j.alpha, offset=j.theta))
    robot = rtb.DHRobot(links)
    q = random_q(model, 200, np.random.default_rng(34))
    ours = model.fk(q)
    for k in range(len(q)):
        ref = robot.fkine(q[k]).A
        np.testing.assert_allclose(ours[k], ref, atol=TOL_MM, rtol=0)
    assert isinstance(robot.fkine(q[0]), SE3)
