"""The candidates' pivot solves are made once per pose, and a candidate's information
matrices once per candidate, with the bits of solving and multiplying again."""

from __future__ import annotations

import numpy as np

import dbbcal
from dbbcal.design import candidates
from dbbcal.design.candidates import TEACH_RPY_DEG, Candidate, design_seeds
from dbbcal.kinematics.circle_paths import tool_poses


def test_a_pose_solved_again_is_taken_from_the_answers(monkeypatch):
    model = dbbcal.load_robot("ur5e")
    seeds = design_seeds(model)
    calls = []
    solve = candidates.solve_ik_detailed

    def counted(*args, **kwargs):
        calls.append(1)
        return solve(*args, **kwargs)

    monkeypatch.setattr(candidates, "solve_ik_detailed", counted)
    teach = tool_poses(np.array([[450.0, 100.0, 300.0]]), np.radians(TEACH_RPY_DEG))
    fresh = candidates._solve_one(model, teach, seeds)
    n_fresh = len(calls)
    solved: dict = {}
    first = candidates._solve_one(model, teach, seeds, solved)
    same_pose = tool_poses(np.array([[450.0, 100.0, 300.0]]),
                           np.radians(np.asarray((180.0, 0.0, 0.0))))
    again = candidates._solve_one(model, same_pose, seeds, solved)
    assert len(calls) == 2 * n_fresh                          # the second pose: no solve
    assert again is first and len(solved) == 1
    np.testing.assert_array_equal(first, fresh)
    far = tool_poses(np.array([[5000.0, 0.0, 300.0]]), np.radians(TEACH_RPY_DEG))
    assert candidates._solve_one(model, far, seeds, solved) is None
    n = len(calls)
    assert candidates._solve_one(model, far, seeds, solved) is None and len(calls) == n


def test_candidate_information_is_made_once_and_is_the_products():
    rng = np.random.default_rng(0)
    rows, centre = rng.normal(size=(40, 24)), rng.normal(size=(40, 3))
    c = Candidate(0, np.zeros(3), "xy", np.eye(3), np.array([180.0, 0, 0]), 150.0, 0.0,
                  360.0, "ccw", np.arange(40.0), np.zeros((40, 6)), rows, centre, 40)
    a, b, cc = c.info
    assert c.info is c.info
    np.testing.assert_array_equal(a, rows.T @ rows)
    np.testing.assert_array_equal(b, rows.T @ centre)
    np.testing.assert_array_equal(cc, centre.T @ centre)
