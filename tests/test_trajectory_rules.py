"""What the Edge executes (synthesis/trajectory.py) on hand-made numbers: the limits and the
speed-up they allow, a trajectory's peaks (the initial velocity is given, not made), and the
limited rollout, step by step: the acceleration ball, the velocity ball, an initial velocity
above the limit brought down at no more than ``a_max``, and the count of modified steps."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.synthesis import InfeasibleSpeedup, Limits, LQTError, Trajectory, rollout_limited
from teleseg.synthesis.lqt import LQTSolution, double_integrator


def test_limits_are_positive_numbers_or_inf():
    assert Limits().v_max == np.inf and Limits(1e-9, 1e-9).a_max == 1e-9
    for kw in ({"v_max": 0.0}, {"a_max": -1.0}, {"v_max": "fast"}, {"a_max": None},
               {"v_max": float("nan")}):
        with pytest.raises(ValueError, match=f"Limits.{next(iter(kw))}"):
            Limits(**kw)


def test_the_speedup_the_limits_allow_scales_velocity_by_s_and_acceleration_by_s2():
    lim = Limits(v_max=60.0, a_max=800.0)
    assert lim.max_speedup(30.0, 100.0) == pytest.approx(2.0)  # velocity binds: 60 / 30
    assert lim.max_speedup(10.0, 200.0) == pytest.approx(2.0)  # acceleration: sqrt(800/200)
    assert lim.max_speedup(0.0, 50.0) == pytest.approx(4.0)  # no motion: no velocity bound
    assert lim.max_speedup(12.0, 0.0) == pytest.approx(5.0)
    assert lim.max_speedup(0.0, 0.0) == np.inf
    assert lim.max_speedup(0.5, 0.0) == pytest.approx(120.0)  # slow motions count too
    assert lim.max_speedup(0.0, 0.5) == pytest.approx(40.0)
    assert Limits().max_speedup(30.0, 100.0) == np.inf


def test_a_trajectory_within_limits_allows_their_relative_tolerance():
    traj = _traj(vel=[[100.0, 0.0], [60.0, 0.0], [0.0, 30.0]], u=[[-4000.0, 0.0], [0.0, 800.0]])
    assert traj.peak_speed == 60.0  # the initial 100 cm/s is given, not made
    assert traj.peak_acceleration == 4000.0
    assert Limits(60.0, 4000.0).satisfied_by(traj)
    assert Limits(60.0, 4000.0).satisfied_by(traj, rtol=0.0)  # exactly at both: within
    assert Limits(60.0 * (1 - 1e-6), 4000.0).satisfied_by(traj, rtol=1e-5)
    assert not Limits(60.0 * (1 - 1e-6), 4000.0).satisfied_by(traj)
    assert not Limits(60.0, 3999.0).satisfied_by(traj)
    assert traj.duration == pytest.approx(0.02)
    later = Trajectory(traj.t + 5.0, traj.positions, traj.velocities, traj.controls,
                       traj.states, traj.dt)
    assert later.duration == pytest.approx(0.02)
    np.testing.assert_allclose(traj.state[1], [1.0, 0.0, 60.0, 0.0])
    still = _traj(vel=[[5.0, 0.0]], u=np.zeros((0, 2)))
    assert still.peak_speed == 0.0 and still.peak_acceleration == 0.0 and still.n_steps == 0


def test_an_infeasible_speedup_says_what_is_feasible():
    e = InfeasibleSpeedup(3.0, 1.25, "peak 80 cm/s")
    assert e.requested == 3.0 and e.feasible == 1.25 and isinstance(e, ValueError)
    assert str(e) == ("speed-up s = 3 exceeds the limits; the largest feasible speed-up is "
                      "s = 1.25 (peak 80 cm/s)")
    assert str(InfeasibleSpeedup(2, 1)).endswith("s = 1")


def _traj(vel, u):
    vel = np.asarray(vel, float)
    n = len(vel)
    pos = np.column_stack([np.arange(n, dtype=float), np.zeros(n)])
    return Trajectory(0.01 * np.arange(n), pos, vel, np.asarray(u, float).reshape(-1, 2),
                      np.zeros(n, int), 0.01)


def _law(T, k, K=None, n=4, m=2):
    """A feedback law with gains ``K`` (default 0) and feedforward ``k`` per step."""
    K = np.zeros((T, m, n)) if K is None else K
    k = np.broadcast_to(np.asarray(k, float), (T, m)).copy()
    return LQTSolution(K, k, np.zeros((T + 1, n, n)), np.zeros((T + 1, n)), np.zeros(T + 1))


def test_the_limited_rollout_clips_the_control_to_the_acceleration_ball(kernel):
    dt = 0.5
    A, B = double_integrator(dt, 2)
    x, u, clipped = rollout_limited(_law(3, [30.0, 40.0]), A, B, np.zeros(4), 2,
                                    Limits(v_max=1e6, a_max=10.0))
    np.testing.assert_allclose(u, np.tile([6.0, 8.0], (3, 1)))  # 50 scaled back onto 10
    assert clipped == 3
    np.testing.assert_allclose(x[1:], x[:-1] @ A.T + u @ B.T)
    x, u, clipped = rollout_limited(_law(3, [3.0, 4.0]), A, B, np.zeros(4), 2,
                                    Limits(v_max=1e6, a_max=5.0))
    assert clipped == 0  # exactly on the ball: untouched
    np.testing.assert_allclose(u, np.tile([3.0, 4.0], (3, 1)))


def test_the_limited_rollout_projects_the_next_velocity_onto_the_velocity_ball(kernel):
    dt = 0.5
    A, B = double_integrator(dt, 2)
    # accelerate at 8 cm/s^2 along x: velocities 4, 8 (capped to 6), 6, ...
    x, u, clipped = rollout_limited(_law(4, [8.0, 0.0]), A, B, np.zeros(4), 2,
                                    Limits(v_max=6.0, a_max=100.0))
    np.testing.assert_allclose(x[:, 2], [0.0, 4.0, 6.0, 6.0, 6.0])
    np.testing.assert_allclose(u[:, 0], [8.0, 4.0, 0.0, 0.0])  # u = (v_next - v) / dt
    assert clipped == 3
    # a velocity exactly at the limit is not modified
    x, u, clipped = rollout_limited(_law(1, [12.0, 0.0]), A, B, np.zeros(4), 2,
                                    Limits(v_max=6.0, a_max=100.0))
    assert clipped == 0 and x[1, 2] == 6.0


def test_an_initial_velocity_above_the_limit_comes_down_at_no_more_than_a_max(kernel):
    dt = 0.5
    A, B = double_integrator(dt, 2)
    x0 = np.array([0.0, 0.0, 20.0, 0.0])  # 20 cm/s, the limit 6
    x, u, clipped = rollout_limited(_law(3, [0.0, 0.0]), A, B, x0, 2,
                                    Limits(v_max=6.0, a_max=10.0))
    np.testing.assert_allclose(u[:, 0], [-10.0, -10.0, -8.0])  # 20 -> 15 -> 10 -> 6
    np.testing.assert_allclose(x[:, 2], [20.0, 15.0, 10.0, 6.0])
    assert clipped == 3


def test_the_limited_rollout_feeds_back_on_the_clipped_state(kernel):
    dt = 0.5
    A, B = double_integrator(dt, 1)
    K = np.tile(np.array([[0.0, 1.0]]), (3, 1, 1))  # u = 10 - v
    x, u, _ = rollout_limited(_law(3, [10.0], K, n=2, m=1), A, B, np.zeros(2), 1,
                              Limits(v_max=1e6, a_max=4.0))
    np.testing.assert_allclose(u[:, 0], [4.0, 4.0, 4.0])
    np.testing.assert_allclose(x[:, 1], [0.0, 2.0, 4.0, 6.0])
    x, u, _ = rollout_limited(_law(2, [10.0], K[:2], n=2, m=1), A, B, np.zeros(2), 1,
                              Limits(v_max=1e6, a_max=1e6))
    np.testing.assert_allclose(u[:, 0], [10.0, 5.0])  # 10 - 0, then 10 - 5


def test_the_limited_rollout_needs_a_double_integrator_and_a_state_x0():
    A, B = double_integrator(0.5, 2)
    law = _law(2, [0.0, 0.0])
    lim = Limits(6.0, 10.0)
    with pytest.raises(LQTError, match="state \\(2 n_dims,\\)"):
        rollout_limited(law, A, B, np.zeros(4), 1, lim)
    A3, B3 = double_integrator(0.5, 2, order=3)
    with pytest.raises(LQTError, match="state \\(2 n_dims,\\)"):
        rollout_limited(law, A3, B3, np.zeros(6), 2, lim)
    with pytest.raises(LQTError, match="needs B of double_integrator"):
        rollout_limited(law, A, 2.0 * B, np.zeros(4), 2, lim)
    with pytest.raises(LQTError, match="needs B of double_integrator"):
        rollout_limited(law, A, -B, np.zeros(4), 2, lim)
    with pytest.raises(LQTError, match="needs B of double_integrator"):
        rollout_limited(law, A, 0.0 * B, np.zeros(4), 2, lim)  # dt = 0: no control at all
    with pytest.raises(LQTError, match="x0 must have shape \\(4,\\)"):
        rollout_limited(law, A, B, np.zeros(2), 2, lim)


@pytest.mark.parametrize("seed", range(6))
def test_the_compiled_limited_rollout_equals_the_python_loop(monkeypatch, seed):
    """On tracking problems whose law breaks both bounds (and starts above v_max for odd
    seeds): the same states and controls within 1e-12 relative and the same count."""
    from teleseg.synthesis import lqt

    if not lqt._fast.available():
        pytest.skip("the compiled kernels need numba")
    rng = np.random.default_rng(seed)
    A, B = double_integrator(0.01, 2)
    T = 150
    r = np.zeros((T + 1, 4))
    r[:, :2] = np.cumsum(rng.normal(size=(T + 1, 2)), axis=0)  # a jumpy path to track
    sol = lqt.lqt_backward(A, B, np.diag([1e3, 1e3, 1.0, 1.0]), 1e-6 * np.eye(2), r)
    x0 = np.r_[rng.normal(size=2), (400.0 if seed % 2 else 0.0) * rng.normal(size=2)]
    lim = Limits(v_max=float(rng.uniform(30, 80)), a_max=float(rng.uniform(500, 3000)))
    out = {}
    for k in (True, False):
        monkeypatch.setattr(lqt, "USE_KERNEL", k)
        out[k] = rollout_limited(sol, A, B, x0, 2, lim)
    assert out[True][2] == out[False][2] > 10
    for a, b in zip(out[True][:2], out[False][:2], strict=True):
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max()
