"""Commanded circles, geometric error draws, instruments."""

import numpy as np
import pytest

import dbbcal
from dbbcal.errors import InputError, UnreachableError
from dbbcal.kinematics.circle_paths import circle_points
from dbbcal.simulate.geometric import draw_geometric_errors, true_model
from dbbcal.simulate.instruments import line_targets, measure_line
from dbbcal.simulate.motion import CircleMotion, circle_knots, commanded_circle


@pytest.fixture(scope="module")
def epson():
    return dbbcal.load_robot("epson-c4-a901")


def test_commanded_circle_is_on_the_circle_and_at_constant_feed(epson):
    c = (-105.0, 631.0, 120.0)
    kn = circle_knots(epson, c, 150.0)
    m = CircleMotion(c, feed_mm_s=100.0, direction="cw")
    t, a, q, on = commanded_circle(m, kn)
    p = epson.fk_positions(q)
    # the spline through 0.5-deg IK knots: chord-free to 1e-7 mm (measured ~1e-8)
    assert np.abs(p - circle_points(c, 150.0, a)).max() < 1e-7
    speed = np.linalg.norm(np.diff(p[on], axis=0), axis=1) / np.diff(t[on])
    np.testing.assert_allclose(speed, 100.0, rtol=1e-6)
    # the data arc is one full turn from -90 deg, clockwise
    assert abs(np.degrees(a[on][0]) + 90.0) < 0.1
    assert abs(np.degrees(a[on][0] - a[on][-1]) - 360.0) < 0.1
    # dt = 1 ms (1 kHz)
    np.testing.assert_allclose(np.diff(t), 1e-3, atol=1e-12)


def test_unreachable_circle_names_the_circle(epson):
    """Knots every 10 deg (36) instead of the default 0.5 deg (720): the circle lies wholly
    beyond the arm's reach, so every knot fails at any spacing and the error names the
    circle either way; the failing knots' restarts are what takes the time."""
    with pytest.raises(UnreachableError, match="far"):
        circle_knots(epson, (0.0, 1200.0, 120.0), 150.0, name="far", knot_step_deg=10.0)


def test_geometric_draws(epson):
    e1 = draw_geometric_errors(epson, 0.1, 1e-3, np.random.default_rng(5))
    e2 = draw_geometric_errors(epson, 0.1, 1e-3, np.random.default_rng(5))
    assert e1 == e2 and len(e1) == epson.n_kinematic
    lengths = np.array([v for n, v in e1.items() if epson.is_length[epson.param_index[n]]])
    angles = np.array([v for n, v in e1.items() if not epson.is_length[epson.param_index[n]]])
    assert 0.01 < np.std(lengths) < 0.3 and 1e-4 < np.std(angles) < 3e-3
    const = draw_geometric_errors(epson, 0.01, 0.001, distribution="constant")
    assert const["a2"] == 0.01 and const["alpha2"] == 0.001
    uni = draw_geometric_errors(epson, 0.1, 1e-3, np.random.default_rng(1),
                                distribution="uniform", exclude=("d1",))
    assert "d1" not in uni and max(abs(v) for v in uni.values()) <= 0.1
    t = true_model(epson, {"a2": 0.5})
    assert t.params[epson.param_index["a2"]] == epson.params[epson.param_index["a2"]] + 0.5
    with pytest.raises(InputError, match="unknown parameter"):
        true_model(epson, {"a9": 1.0})
    with pytest.raises(InputError, match="rng"):
        draw_geometric_errors(epson, 0.1, 1e-3)


def test_interferometer_line_on_a_perfect_robot_reads_the_targets(epson):
    from dbbcal.simulate.effects import default_effects
    from dbbcal.simulate.robot import VirtualRobot

    robot = VirtualRobot(epson, {}, default_effects().off(), seed=0)
    offs = line_targets(150.0, 12)
    data = measure_line(robot, epson, (0.0, 601.0, 120.0), "x", offs, runs=2)
    assert data.target_mm.size == 2 * 2 * 12
    np.testing.assert_allclose(data.measured_mm, data.target_mm, atol=1e-8)
    assert set(data.direction.tolist()) == {1, -1}


def test_interferometer_shows_the_backlash_reversal(epson):
    from dbbcal.metrology.interferometer import iso230_2
    from dbbcal.simulate.effects import default_effects
    from dbbcal.simulate.robot import VirtualRobot

    robot = VirtualRobot(epson, {}, default_effects().only("backlash"), seed=0)
    data = measure_line(robot, epson, (0.0, 601.0, 120.0), "y", line_targets(150.0, 12), runs=5)
    iso = iso230_2(data)
    # lost motion of 0.75 arcmin on the arm joints at a ~600 mm lever: reversal of tens of um
    assert 0.01 < iso.B_mm < 0.5
    assert iso.R_up_mm < 1e-9        # no repeatability error switched on: runs identical


def test_measure_line_bad_axis(epson):
    from dbbcal.simulate.effects import default_effects
    from dbbcal.simulate.robot import VirtualRobot

    robot = VirtualRobot(epson, {}, default_effects().off(), seed=0)
    with pytest.raises(InputError, match="axis"):
        measure_line(robot, epson, (0.0, 601.0, 120.0), "w", [0.0, 10.0])
    with pytest.raises(InputError, match="non-zero"):
        measure_line(robot, epson, (0.0, 601.0, 120.0), [0.0, 0.0, 0.0], [0.0, 10.0])
    d = measure_line(robot, epson, (0.0, 601.0, 120.0), [1.0, 1.0, 0.0], [0.0, 10.0], runs=1)
    np.testing.assert_allclose(d.measured_mm, d.target_mm, atol=1e-8)


def test_knot_seeds_start_near_the_solutions_and_the_knots_meet_the_tolerances(epson):
    # the spline through every eighth solved knot starts the others within 1e-6 rad; the
    # solved knots reach their poses to the IK tolerances (1e-9 mm, 1e-9 rad)
    from dbbcal.kinematics.circle_paths import tool_poses
    from dbbcal.kinematics.ik import solve_ik_detailed
    from dbbcal.simulate.motion import knot_seeds

    c = (35.0, 571.0, 120.0)
    kn = circle_knots(epson, c, 150.0)
    poses = tool_poses(circle_points(c, 150.0, kn.angle_rad), np.radians([180.0, 0.0, 0.0]))
    start = knot_seeds(epson, poses, kn.angle_rad, kn.q[0])
    assert np.abs(start - kn.q).max() < 1e-6
    res = solve_ik_detailed(epson, poses, kn.q)
    assert res.converged.all() and res.iterations.max() == 0
    # a coarse knot that cannot be reached: the seed itself comes back
    far = poses.copy()
    far[::8, :3, 3] += 5000.0
    np.testing.assert_array_equal(knot_seeds(epson, far, kn.angle_rad, kn.q[0]),
                                  np.broadcast_to(kn.q[0], kn.q.shape))
