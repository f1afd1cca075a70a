"""The LQ tracking solver's checks and conventions (synthesis/lqt.py) at their boundaries:
the shapes it accepts, the round-off its symmetry and definiteness tests allow and no more,
which step an error names, per-step control weights, the bounded rollout, the cost."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.synthesis.lqt import (
    PSD_RTOL,
    SYMMETRY_RTOL,
    LQTError,
    check_problem,
    check_system,
    double_integrator,
    lqt_backward,
    lqt_cost,
    rollout,
)


def _problem(T=4, n_dims=1):
    A, B = double_integrator(0.1, n_dims)
    n = A.shape[0]
    Q = np.tile(np.eye(n), (T + 1, 1, 1))
    r = np.column_stack([np.linspace(0, 1, T + 1)] * n)
    return A, B, Q, np.eye(n_dims), r


def test_the_system_is_a_square_a_and_a_matching_b():
    A, B = check_system(np.eye(2), [1.0, 2.0])  # a vector B is one control
    assert B.shape == (2, 1)
    with pytest.raises(LQTError, match="A must be a non-empty square"):
        check_system(np.zeros((0, 0)), np.zeros((0, 1)))
    with pytest.raises(LQTError, match="A must be a non-empty square"):
        check_system(np.ones((2, 3)), np.ones((2, 1)))  # B would fit its rows
    with pytest.raises(LQTError, match="A must be a non-empty square"):
        check_system(np.zeros((2, 2, 2)), np.zeros((2, 1)))
    with pytest.raises(LQTError, match="B must have shape"):
        check_system(np.eye(2), np.zeros((2, 0)))
    with pytest.raises(LQTError, match="B must have shape"):
        check_system(np.eye(2), np.zeros(3))
    with pytest.raises(LQTError, match="B must have shape"):
        check_system(np.eye(2), np.zeros((2, 1, 1)))
    with pytest.raises(LQTError, match="A contains NaN"):
        check_system(np.full((2, 2), np.inf), np.zeros((2, 1)))


def test_the_horizon_comes_from_r_or_from_a_per_step_q():
    A, B, Q, R, r = _problem()
    *_, Qc, Rc, rc = check_problem(A, B, Q[0], R, r)  # one Q for every step
    assert Qc.shape == (5, 2, 2) and Rc.shape == (4, 1, 1)
    *_, rz = check_problem(A, B, Q, R, None)  # regulation to zero
    np.testing.assert_array_equal(rz, np.zeros((5, 2)))
    with pytest.raises(LQTError, match="r is None"):
        check_problem(A, B, Q[0], R, None)
    with pytest.raises(LQTError, match="T >= 1"):
        check_problem(A, B, Q[:1], R, r[:1])  # no step to take
    assert check_problem(A, B, Q[:2], R, r[:2])[3].shape == (1, 1, 1)  # one step is fine
    *_, Rs, _ = check_problem(A, B, Q, 2.0, r)  # a number for one control
    np.testing.assert_array_equal(Rs, np.full((4, 1, 1), 2.0))
    with pytest.raises(LQTError, match="R must have shape"):
        check_problem(*_problem(n_dims=2)[:3], 2.0, _problem(n_dims=2)[4])
    with pytest.raises(LQTError, match="R must have shape"):
        check_problem(A, B, Q, np.ones((3, 1, 1)), r)  # per step, one too few


def test_symmetry_and_definiteness_allow_round_off_and_no_more():
    A, B, Q, R, r = _problem()
    ok = Q.copy()
    ok[2, 0, 1] += 0.5 * SYMMETRY_RTOL
    check_problem(A, B, ok, R, r)
    edge = Q.copy()
    edge[2] = [[1.0, SYMMETRY_RTOL], [0.0, 1.0]]  # |M - M^T| exactly rtol * max|M|: allowed
    check_problem(A, B, edge, R, r)
    bad = Q.copy()
    bad[2, 0, 1] += 3 * SYMMETRY_RTOL
    with pytest.raises(LQTError, match=r"^Q\[2\] is not symmetric"):
        check_problem(A, B, bad, R, r)
    near = Q.copy()
    near[3] = np.diag([1.0, -0.5 * PSD_RTOL])  # an eigenvalue -0 by round-off
    check_problem(A, B, near, R, r)
    neg = Q.copy()
    neg[3] = np.diag([1.0, -10 * PSD_RTOL])
    with pytest.raises(LQTError, match=r"^Q\[3\] is not positive semi-definite"):
        check_problem(A, B, neg, R, r)
    zero = Q.copy()
    zero[1] = 0.0  # no weight at a step: semi-definite, fine
    check_problem(A, B, zero, R, r)
    check_problem(A, B, Q, 1e-13 * np.ones((1, 1)), r)  # small but definite
    with pytest.raises(LQTError, match=r"^R is not positive definite"):
        check_problem(A, B, Q, np.zeros((1, 1)), r)


def test_per_step_control_weights_are_checked_and_used_per_step():
    A, B, Q, R, r = _problem()
    Rs = np.stack([R * w for w in (1.0, 2.0, 0.5, 4.0)])
    bad = Rs.copy()
    bad[2] = -1.0
    with pytest.raises(LQTError, match=r"^R\[2\] is not positive definite"):
        check_problem(A, B, Q, bad, r)
    A2, B2, Q2, R2, r2 = _problem(n_dims=2)
    Rs2 = np.tile(R2, (4, 1, 1))
    Rs2[1, 0, 1] = 0.3
    with pytest.raises(LQTError, match=r"^R\[1\] is not symmetric"):
        check_problem(A2, B2, Q2, Rs2, r2)
    # per-step weights: the same law as one weight where they are equal, another where not
    same = lqt_backward(A, B, Q, np.tile(R, (4, 1, 1)), r)
    one = lqt_backward(A, B, Q, R, r)
    np.testing.assert_allclose(same.K, one.K)
    np.testing.assert_allclose(same.k, one.k)
    varying = lqt_backward(A, B, Q, Rs, r)
    x, u = rollout(varying, A, B, np.zeros(2))
    cost = lqt_cost(Q, Rs, r, x, u)
    # optimal: any other control sequence costs more (the last step's u perturbed)
    for du in (1e-3, -1e-3):
        u2 = u.copy()
        u2[-1] += du
        x2 = np.empty_like(x)
        x2[0] = x[0]
        for t in range(len(u2)):
            x2[t + 1] = A @ x2[t] + B @ u2[t]
        assert lqt_cost(Q, Rs, r, x2, u2) > cost
    assert varying.cost_to_go(np.zeros(2)) == pytest.approx(cost, rel=1e-9)
    assert not np.allclose(varying.K, one.K)


def test_the_cost_counts_tracking_and_effort_with_one_or_per_step_weights():
    Q = np.diag([2.0, 0.0])
    R = np.array([[3.0]])
    r = np.array([[1.0, 0.0], [0.0, 0.0]])
    x = np.array([[0.0, 5.0], [2.0, 1.0]])
    u = np.array([[2.0]])
    # tracking: (0-1)^2 * 2 + (2-0)^2 * 2 = 10; effort: 2^2 * 3 = 12
    assert lqt_cost(Q, R, r, x, u) == 22.0
    assert lqt_cost(np.stack([Q, Q]), R[None], r, x, u) == 22.0
    assert lqt_cost(np.stack([Q, 2 * Q]), 2 * R[None], r, x, u) == 2 + 16 + 24


def test_the_bounded_rollout_scales_back_only_what_exceeds_the_bound():
    A, B, Q, R, r = _problem()
    r = r * 50.0  # a far reference: large controls
    sol = lqt_backward(A, B, Q, 1e-6 * R, r)
    x, u = rollout(sol, A, B, np.zeros(2))
    peak = np.abs(u).max()
    xb, ub = rollout(sol, A, B, np.zeros(2), u_limit=peak / 2)
    assert np.abs(ub).max() == pytest.approx(peak / 2)
    np.testing.assert_allclose(xb[1:], xb[:-1] @ A.T + ub @ B.T)
    xs, us = rollout(sol, A, B, np.zeros(2), u_limit=peak)  # the bound not exceeded
    np.testing.assert_allclose(us, u, rtol=1e-9)
    np.testing.assert_allclose(xs, x, rtol=1e-9, atol=1e-9)
    for bad in (0.0, -1.0):
        with pytest.raises(LQTError, match="u_limit must be positive"):
            rollout(sol, A, B, np.zeros(2), u_limit=bad)


def test_the_cost_to_go_at_a_later_step():
    A, B, Q, R, r = _problem()
    sol = lqt_backward(A, B, Q, R, r)
    x, u = rollout(sol, A, B, np.array([0.3, -0.2]))
    tail = lqt_cost(Q[2:], R, r[2:], x[2:], u[2:])
    assert sol.cost_to_go(x[2], t=2) == pytest.approx(tail, rel=1e-9)
    assert sol.horizon == 4


def test_double_integrator_checks_its_arguments():
    for kw, match in (({"dt": "x"}, "dt"), ({"dt": float("nan")}, "dt"), ({"dt": -0.1}, "dt"),
                      ({"n_dims": 0}, "n_dims"), ({"n_dims": 1.5}, "n_dims"),
                      ({"order": 0}, "order"), ({"order": 2.5}, "order")):
        args = dict(dt=0.1, n_dims=2, order=2)
        args.update(kw)
        with pytest.raises(LQTError, match=match):
            double_integrator(**args)
    A, B = double_integrator(0.5, 1, order=1)  # one integrator: x' = x + dt u
    np.testing.assert_array_equal(A, [[1.0]])
    np.testing.assert_array_equal(B, [[0.5]])
    A, B = double_integrator(0.5, 1, order=3)
    np.testing.assert_allclose(A, [[1, 0.5, 0.125], [0, 1, 0.5], [0, 0, 1]])
    np.testing.assert_allclose(B, [[0.5 ** 3 / 6], [0.125], [0.5]])
    A[0, 0] = 7.0  # a copy: the cached matrices are not changed
    assert double_integrator(0.5, 1, order=3)[0][0, 0] == 1.0


def test_symmetry_is_relative_to_the_matrix_scale_and_one_state_is_a_system():
    A, B, Q, R, r = _problem()
    big = 1e4 * Q
    big[1, 0, 1] += 0.5 * SYMMETRY_RTOL * 1e4  # within the tolerance, relative to 1e4
    check_problem(A, B, big, R, r)
    small = 1e-3 * Q
    small[1, 0, 1] += 3 * SYMMETRY_RTOL * 1e-3  # beyond it, relative to 1e-3
    with pytest.raises(LQTError, match=r"^Q\[1\] is not symmetric"):
        check_problem(A, B, small, R, r)
    A1, B1 = check_system(np.eye(1), [[0.5]])  # a single state and control
    assert A1.shape == (1, 1) and B1.shape == (1, 1)


def test_an_eigenvalue_exactly_at_the_round_off_allowance_counts_as_zero():
    # "down to -PSD_RTOL * max|Q_t|": exactly there the shifted Cholesky meets a zero pivot
    # and fails; the eigenvalues, which decide, allow it (it used to raise)
    A, B, Q, R, r = _problem()
    at = Q.copy()
    at[3] = np.diag([1.0, -PSD_RTOL])
    check_problem(A, B, at, R, r)
    # judged by its symmetric part: the lower triangle alone would have an eigenvalue of
    # -2.5e-9, the symmetric part has 0
    lop = Q.copy()
    lop[1] = [[1.0, 1.0 - 0.25e-8], [1.0 + 0.25e-8, 1.0]]
    check_problem(A, B, lop, R, r)


@pytest.mark.parametrize("scale", [1e3, 1e-3])
def test_the_definiteness_allowance_is_relative_to_each_steps_scale(scale):
    A, B, Q, R, r = _problem()
    near = Q * scale
    near[3] = scale * np.diag([1.0, -0.5 * PSD_RTOL])  # round-off at this scale: allowed
    check_problem(A, B, near, R, r)
    neg = Q * scale
    neg[1] = scale * np.diag([1.0, -0.5 * PSD_RTOL])  # round-off, and before it in time
    neg[3] = scale * np.diag([1.0, -10 * PSD_RTOL])  # ten times the allowance: refused
    with pytest.raises(LQTError, match=r"^Q\[3\] is not positive semi-definite") as err:
        check_problem(A, B, neg, R, r)
    assert err.value.args[0].endswith(f"(smallest eigenvalue {-10 * PSD_RTOL * scale:.3g})")


def test_the_first_step_beyond_the_allowance_is_named():
    A, B, Q, R, r = _problem()
    neg = Q.copy()
    neg[1] = np.diag([1.0, -10 * PSD_RTOL])
    neg[3] = np.diag([1.0, -20 * PSD_RTOL])  # more negative, but later
    neg[2] = np.diag([1.0, -PSD_RTOL])  # exactly the allowance: zero
    with pytest.raises(LQTError, match=r"^Q\[1\] is not positive semi-definite"):
        check_problem(A, B, neg, R, r)
    with pytest.raises(LQTError, match=r"= \(5, 2, 2\) or \(n, n\)"):  # T + 1 = 5 steps
        check_problem(A, B, Q[:3], R, r)


def test_r_is_definite_above_1e14_of_its_scale_at_any_scale():
    A, B, Q, R, r = _problem(n_dims=2)
    check_problem(A, B, Q, 1e-15 * np.eye(2), r)  # tiny, but definite
    with pytest.raises(LQTError, match=r"^R is not positive definite"):
        check_problem(A, B, Q, np.diag([1.0, 1e-14]), r)  # exactly 1e-14 of it: zero


def test_the_cost_to_go_is_exactly_symmetric():
    A, B, Q, R, r = _problem(n_dims=2)
    rng = np.random.default_rng(4)
    W = rng.normal(size=Q.shape)
    sol = lqt_backward(A, B, W @ np.swapaxes(W, -1, -2) + Q, R, r)
    assert np.array_equal(sol.P, np.swapaxes(sol.P, -1, -2))


def test_a_bounded_rollout_starts_at_x0_and_takes_bounds_below_one():
    A, B, Q, R, r = _problem()
    sol = lqt_backward(A, B, Q, R, 100 * r)
    x0 = np.array([3.0, -1.0])
    x, u = rollout(sol, A, B, x0, u_limit=0.5)
    np.testing.assert_array_equal(x[0], x0)
    np.testing.assert_allclose(x[1], A @ x0 + B @ u[0])
    assert np.all(np.linalg.norm(u, axis=-1) <= 0.5 + 1e-12)
    assert np.any(np.linalg.norm(u, axis=-1) > 0.5 - 1e-9)  # the bound was met


def test_the_default_system_is_the_papers_planar_double_integrator():
    dt = 0.1
    A, B = double_integrator(dt)  # two axes, order 2: [x, y, vx, vy], u the acceleration
    np.testing.assert_allclose(A, np.kron([[1.0, dt], [0.0, 1.0]], np.eye(2)))
    np.testing.assert_allclose(B, np.kron([[dt * dt / 2], [dt]], np.eye(2)))
