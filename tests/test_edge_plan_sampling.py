"""Reading a plan (protocols.edge.Plan) on a hand-made trajectory: the reference between and
at its samples, where on it the robot is (the nearest sample in a window, then the nearest
point on the two pieces around it), and the progress of plans shorter than a second."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.protocols.edge import Plan
from teleseg.synthesis.trajectory import Trajectory


def _plan(pos, progress0=1.0, progress_end=3.0):
    pos = np.asarray(pos, float)
    n = len(pos) - 1
    vel = np.column_stack([np.arange(n + 1.0), -np.arange(n + 1.0)])
    acc = np.column_stack([10.0 + np.arange(n), np.zeros(n)])
    traj = Trajectory(0.01 * np.arange(n + 1), pos, vel, acc, np.zeros(n + 1, int), 0.01)
    return Plan(traj, 0.0, progress0, progress_end, "letter", "O")


def _line(n=10):
    x = np.arange(n + 1.0)
    return np.column_stack([x, np.zeros(n + 1)])


def test_the_reference_interpolates_between_samples_and_holds_the_control_of_its_step():
    p = _plan(_line())
    pos, vel, acc = p.sample(2.25)
    np.testing.assert_allclose(pos, [2.25, 0.0])
    np.testing.assert_allclose(vel, [2.25, -2.25])
    np.testing.assert_allclose(acc, [12.0, 0.0])  # the control held over [t_2, t_3)
    pos, vel, acc = p.sample(10.0)  # the plan's end: its last sample, the last control
    np.testing.assert_allclose(pos, [10.0, 0.0])
    np.testing.assert_allclose(vel, [10.0, -10.0])
    np.testing.assert_allclose(acc, [19.0, 0.0])
    one = _plan(_line(1))  # one step: still interpolated, not held at the start
    np.testing.assert_allclose(one.sample(0.5)[0], [0.5, 0.0])
    np.testing.assert_allclose(one.sample(0.5)[1], [0.5, -0.5])


def test_a_plan_of_no_steps_is_its_one_sample_at_rest():
    p = _plan([[3.0, 4.0]], progress0=2.0, progress_end=2.0)
    pos, vel, acc = p.sample(0.0)
    np.testing.assert_allclose(pos, [3.0, 4.0])
    assert not vel.any() and not acc.any()


def test_u_of_a_plan_shorter_than_a_second_of_progress():
    p = _plan(_line(), progress0=1.0, progress_end=1.5)
    assert p.u_of(1.25) == pytest.approx(5.0)
    assert p.u_of(1.05) == pytest.approx(1.0)


def test_the_nearest_sample_is_searched_back_and_ahead_of_the_guess_only():
    p = _plan(_line(20))
    assert p.nearest_u(np.array([7.2, 1.0]), 9.0) == 7.0
    # the window: 40 back, 8 ahead by default; a point far ahead is found at the window's end
    assert p.nearest_u(np.array([19.0, 0.0]), 5.0) == 13.0
    assert p.nearest_u(np.array([19.0, 0.0]), 5.0, ahead=14) == 19.0
    assert p.nearest_u(np.array([1.0, 0.0]), 12.0, back=4) == 8.0
    assert p.nearest_u(np.array([0.0, 0.0]), 12.0) == 0.0  # 40 back reaches the start
    assert p.nearest_u(np.array([20.0, 0.0]), 18.0) == 20.0  # the window ends at the plan's
    assert p.nearest_u(np.array([25.0, 0.0]), 19.5, ahead=0.5) == 20.0  # ... and includes it


def test_the_nearest_point_is_on_the_two_pieces_around_the_sample():
    # an L: along x from (0, 0) to (4, 0), then up to (4, 4)
    P = np.array([[0, 0], [1, 0], [2, 0], [3, 0], [4, 0], [4, 1], [4, 2], [4, 3], [4, 4]], float)
    p = _plan(P)
    assert p.nearest_point(np.array([2.3, 0.5]), 2.0) == pytest.approx(2.3)  # piece ahead
    assert p.nearest_point(np.array([1.6, -0.5]), 2.0) == pytest.approx(1.6)  # piece behind
    assert p.nearest_point(np.array([3.5, 1.5]), 5.0) == pytest.approx(5.5)  # up the leg
    assert p.nearest_point(np.array([3.5, 0.5]), 4.0) == pytest.approx(3.5)  # the corner
    assert p.nearest_point(np.array([2.0, 3.0]), 2.0) == pytest.approx(2.0)  # nothing nearer
    # at the ends: only the piece that exists; projections clamp to the piece
    assert p.nearest_point(np.array([-1.0, 0.3]), 0.0) == pytest.approx(0.0)
    assert p.nearest_point(np.array([0.4, 0.3]), 0.0) == pytest.approx(0.4)
    assert p.nearest_point(np.array([4.2, 5.0]), 8.0) == pytest.approx(8.0)
    assert p.nearest_point(np.array([4.2, 3.5]), 8.0) == pytest.approx(7.5)
    # a piece of no length (the robot at rest in the plan) is its point
    Z = np.array([[0, 0], [1, 0], [1, 0], [2, 0]], float)
    assert _plan(Z).nearest_point(np.array([1.0, 0.2]), 2.0) == pytest.approx(2.0)
    assert _plan(Z).nearest_point(np.array([1.5, 0.0]), 2.0) == pytest.approx(2.5)


def test_the_nearest_sample_is_searched_forty_samples_back_at_most():
    p = _plan(_line(60))
    assert p.nearest_u(np.array([9.0, 0.0]), 50.0) == 10.0  # 50 - 40: no further back
    assert p.nearest_u(np.array([9.0, 0.0]), 50.0, back=41) == 9.0


def test_the_nearest_point_projects_onto_pieces_of_any_length():
    p = _plan([[0.0, 0.0], [2.0, 0.0], [4.0, 0.0]])
    assert p.nearest_point(np.array([1.5, 0.1]), 1.0) == pytest.approx(0.75)
    assert p.nearest_point(np.array([3.0, -0.1]), 1.0) == pytest.approx(1.5)
