"""Named tool points of a robot model: the robot file's [tool_points] and at_point."""

from __future__ import annotations

import numpy as np
import pytest

import dbbcal
from dbbcal.errors import InputError
from dbbcal.kinematics.chain import workspace
from dbbcal.kinematics.fk import positions_kernel
from dbbcal.kinematics.jacobian import position_jacobian
from dbbcal.kinematics.robot_file import robot_from_dict


def _with_points():
    m = dbbcal.load_robot("ur5e")
    m = m.with_tool([5.0, -3.0, 20.0, 0.3, -0.2, 1.1])
    return m.with_tool_points({"SMR1": [10.0, 20.0, 30.0], "SMR2": (0.0, 0.0, -40.5)})


def test_at_point_is_the_tool_frame_times_the_point():
    m = _with_points()
    q = np.radians([[10, -40, 70, 20, 30, -60], [0, -90, 45, 0, 10, 5]])
    t = m.fk(q)
    for name, p in m.tool_points.items():
        tp = m.at_point(name).fk(q)
        np.testing.assert_allclose(tp[:, :3, 3], np.einsum("nij,j->ni", t[:, :3, :3], p)
                                   + t[:, :3, 3], atol=1e-9)
        np.testing.assert_allclose(tp[:, :3, :3], t[:, :3, :3], atol=1e-12)


def test_points_survive_derived_models_and_the_file(tmp_path):
    m = _with_points()
    for derived in (m.with_params(m.params), m.perturbed({"a2": 0.1}), m.with_tool(np.zeros(6)),
                    m.with_metadata({"method": "x"}), m.at_point("SMR1")):
        assert dict(derived.tool_points) == dict(m.tool_points)
    m.to_toml(tmp_path / "r.toml")
    back = dbbcal.load_robot(tmp_path / "r.toml")
    assert dict(back.tool_points) == dict(m.tool_points) and back == m
    assert "[tool_points]" in (tmp_path / "r.toml").read_text()
    assert not dbbcal.load_robot("ur5e").tool_points    # absent: none


def test_bad_points_are_refused():
    m = _with_points()
    with pytest.raises(InputError, match="no tool point 'SMR3'; known: SMR1, SMR2"):
        m.at_point("SMR3")
    doc = {"angle_unit": "deg", "joints": [{"convention": "dh", "theta": 0.0, "d": 0.0,
                                            "a": 100.0, "alpha": 0.0}]}
    for bad in ({"A": [1.0, 2.0]}, {"A": "x"}, [1, 2, 3], {"A": [1.0, float("nan"), 0.0]}):
        with pytest.raises(InputError, match="tool_points"):
            robot_from_dict({**doc, "tool_points": bad}, "r.toml")


def test_kernels_carry_per_pose_points():
    m = _with_points()
    rng = np.random.default_rng(3)
    q = rng.uniform(-2.0, 2.0, size=(70, 6))            # more than one block of the kernel
    names = rng.choice(list(m.tool_points), size=q.shape[0])
    pts = np.array([m.tool_points[n] for n in names])
    want = np.array([m.at_point(n).fk_positions(qi) for n, qi in zip(names, q, strict=True)])
    got = positions_kernel(workspace(m).segments, m.prismatic, q, points=pts)
    np.testing.assert_allclose(got, want, atol=1e-9)
    # without points: the tool point, bit for bit as before
    np.testing.assert_array_equal(positions_kernel(workspace(m).segments, m.prismatic, q),
                                  m.fk_positions(q))
    p, jac = position_jacobian(m, q, points=pts)
    np.testing.assert_allclose(p.T, want, atol=1e-9)
    # every column against central differences of the point positions (tool columns too)
    h = 1e-6
    for i in range(m.params.size):
        v = m.params.copy()
        v[i] += h
        m_up = m.with_params(v)                  # bound: a workspace needs its live model
        up = positions_kernel(workspace(m_up).segments, m.prismatic, q, points=pts)
        v[i] -= 2 * h
        m_dn = m.with_params(v)
        dn = positions_kernel(workspace(m_dn).segments, m.prismatic, q, points=pts)
        np.testing.assert_allclose(jac[:, i].T, (up - dn) / (2 * h), atol=2e-5,
                                   err_msg=m.param_names[i])
    p0, jac0 = position_jacobian(m, q)
    _, jac_none = position_jacobian(m, q, points=None)
    np.testing.assert_array_equal(jac0, jac_none)
    np.testing.assert_allclose(p0.T, m.fk_positions(q), atol=1e-9)   # two kernels: not bit-equal
