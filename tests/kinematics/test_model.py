"""RobotModel: parameters, immutability, presets and the paper's geometry."""

import numpy as np
import pytest

import dbbcal
from dbbcal.kinematics.model import Joint, RobotModel


def test_presets_listed_and_load():
    names = dbbcal.list_presets()
    assert {"epson-c4-a901", "puma560-mdh", "ur5e"} <= set(names)
    for name in names:
        model = dbbcal.load_robot(name)
        assert model.n_joints == (7 if name == "franka-panda" else 6)
        assert model.source  # every preset names where its numbers come from


def test_epson_is_table1_read_as_dh_with_hayati_beta():
    m = dbbcal.load_robot("epson-c4-a901")
    assert [j.convention for j in m.joints] == ["dh", "hayati", "dh", "dh", "dh", "dh"]
    assert m.param_names[:8] == ["theta1", "d1", "a1", "alpha1", "theta2", "a2", "alpha2",
                                 "beta2"]
    assert len([n for n in m.param_names if not n.startswith(("base", "tool"))]) == 24
    t0 = m.fk(np.zeros(6))
    # docs/paper.md section 2: tool-ball centre at (0, 650.13, 720) mm, tool axis along +y
    np.testing.assert_allclose(t0[:3, 3], [0.0, 650.13, 720.0], atol=1e-9)
    np.testing.assert_allclose(t0[:3, 2], [0.0, 1.0, 0.0], atol=1e-12)


def test_param_names_include_base_and_tool():
    m = dbbcal.load_robot("ur5e")
    assert m.param_names[-12:] == [f"{f}_{k}" for f in ("base", "tool")
                                   for k in ("x", "y", "z", "rx", "ry", "rz")]
    assert m.params.shape == (36,)
    assert m.is_length[m.param_index["d1"]] and not m.is_length[m.param_index["alpha1"]]
    assert m.is_length[m.param_index["tool_z"]] and not m.is_length[m.param_index["tool_rz"]]


def test_models_are_immutable_and_with_params_returns_new():
    m = dbbcal.load_robot("epson-c4-a901")
    with pytest.raises(ValueError):
        m.params[0] = 1.0
    m2 = m.perturbed({"a2": 0.5, "tool_z": 1.0})
    assert m2 is not m
    assert m2.params[m.param_index["a2"]] == pytest.approx(400.5)
    assert m.params[m.param_index["a2"]] == 400.0
    assert m.with_params(m.params) == m
    with pytest.raises(KeyError, match="unknown parameter"):
        m.perturbed({"a9": 1.0})
    with pytest.raises(ValueError, match="36 parameter values"):
        m.with_params(np.zeros(5))


def test_base_and_tool_transforms_enter_fk():
    m = dbbcal.load_robot("epson-c4-a901")
    q = np.array([0.1, -0.2, 0.3, 0.4, -0.5, 0.6])
    shifted = m.perturbed({"base_x": 10.0, "base_z": -5.0})
    np.testing.assert_allclose(shifted.fk(q)[:3, 3] - m.fk(q)[:3, 3], [10.0, 0.0, -5.0],
                               atol=1e-9)
    tooled = m.with_tool([0.0, 0.0, 20.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(tooled.fk(q)[:3, 3], m.fk(q)[:3, 3] + 20.0 * m.fk(q)[:3, 2],
                               atol=1e-9)


def test_joint_validation():
    with pytest.raises(ValueError, match="Hayati"):
        Joint("hayati", theta=0.0, a=1.0, alpha=0.0, d=0.0, beta=None)
    with pytest.raises(ValueError, match="lower < upper"):
        Joint("dh", theta=0.0, a=1.0, alpha=0.0, limits=(1.0, -1.0))
    with pytest.raises(ValueError, match="convention"):
        Joint("xyz", theta=0.0, a=1.0, alpha=0.0)
    with pytest.raises(ValueError, match="at least one joint"):
        RobotModel(())


def test_paper_circles_are_reachable_with_tool_down():
    """Every Table 4 circle point (radius 150 mm, z = 120 mm) with the tool vertical."""
    from dbbcal.kinematics.circle_paths import circle_points, tool_poses

    m = dbbcal.load_robot("epson-c4-a901")
    xs = [35, 35, 35, -35, -35, -35, 105, 105, 105, 105, -105, -105, -105, -105,
          175, 175, 175, 175, -175, -175, -175, -175, 245, 245, 245, 245, -245, -245, -245, -245]
    ys = [571, 631, 691] * 2 + [511, 571, 631, 691] * 6
    angles = np.deg2rad(np.arange(-90.0, 270.0, 10.0))
    q_seed = np.deg2rad([0.0, -30.0, 40.0, 0.0, 15.0, 90.0])  # elbow up, wrist down
    down = np.deg2rad([180.0, 0.0, 0.0])
    for x, y in zip(xs, ys, strict=True):
        targets = tool_poses(circle_points([x, y, 120.0], 150.0, angles), down)
        q = m.ik(targets, q_seed, path=True)
        np.testing.assert_allclose(m.fk(q)[:, :3, 3], targets[:, :3, 3], atol=1e-8)
