"""The configuration search of the programs' Cartesian targets: solved together, each
target's solutions are those it gets alone (to the bit), and the choice follows the
configuration and the previous joints."""

import numpy as np
import pytest

import dbbcal
from dbbcal.compensation.programs.correct import with_program_tool
from dbbcal.compensation.programs.nominal_ik import (
    STARTS,
    choose_configuration,
    configuration_search,
    search_by_tool,
)


@pytest.fixture(scope="module")
def abb_targets():
    robot = dbbcal.load_robot("examples/programs/abb-irb120.toml")
    rng = np.random.default_rng(7)
    q = rng.uniform(-0.6, 0.6, (5, robot.n_joints))
    return robot, robot.fk(q), q


def test_batched_search_gives_each_target_its_own_solutions_to_the_bit(abb_targets):
    robot, targets, _ = abb_targets
    together = configuration_search(robot, targets)
    for k in range(targets.shape[0]):
        alone = configuration_search(robot, targets[k:k + 1])[0]
        assert len(alone) == len(together[k]) > 0
        assert all(np.array_equal(a, b) for a, b in zip(alone, together[k], strict=True))
    assert all(len(f) <= STARTS for f in together)


def test_search_by_tool_groups_targets_by_tool(abb_targets):
    robot, targets, _ = abb_targets
    tools = [np.eye(4), np.eye(4)]
    tools[1][:3, 3] = [0.0, 0.0, 50.0]
    seen = []

    def with_tool(model, tool):
        seen.append(float(tool[2, 3]))
        return with_program_tool(model, tool)

    requests = [(k, tools[k % 2], targets[k]) for k in range(targets.shape[0])]
    found = search_by_tool(robot, requests, with_tool)
    assert sorted(seen) == [0.0, 50.0] and set(found) == set(range(targets.shape[0]))
    alone = configuration_search(with_program_tool(robot, tools[1]), targets[3:4])[0]
    assert all(np.array_equal(a, b) for a, b in zip(alone, found[3], strict=True))


def test_choice_by_configuration_and_previous_joints(abb_targets):
    robot, targets, q = abb_targets
    found = configuration_search(robot, targets[:1])[0]

    def by_sign_of_joint_1(qq):
        return [(frozenset({bool(v[0] >= 0)}),) for v in qq]

    wanted = (bool(q[0, 0] >= 0),)
    sol, why = choose_configuration(robot, found, wanted, by_sign_of_joint_1, q[0])
    assert why == "" and sol[0] * q[0, 0] >= 0
    # the target was made from q[0]: of the configuration's solutions the nearest the
    # previous joints (q[0]) is q[0] itself
    assert np.max(np.abs(sol - q[0])) < 1e-9
    other, why = choose_configuration(robot, found, (not wanted[0],), by_sign_of_joint_1,
                                      q[0])
    # the other branch of joint 1 (q1 - 180 deg) is outside the IRB 120's +-165 deg
    assert other is None and why.startswith("no solution of the nominal model has its "
                                            "configuration")
    none, why = choose_configuration(robot, [], wanted, by_sign_of_joint_1, q[0])
    assert none is None and "does not reach" in why
