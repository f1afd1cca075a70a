"""Finite-horizon LQT against oracles: the DARE, the stacked least-squares QP, the exact ZOH."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import given, settings
from hypothesis import strategies as st

from teleseg.synthesis import lqt
from teleseg.synthesis.lqt import (
    LQTError,
    double_integrator,
    lqt_backward,
    lqt_cost,
    rollout,
)


def random_problem(rng, n, m, T, rank_deficient=False, per_step_R=False):
    A = rng.normal(size=(n, n)) / np.sqrt(n)
    B = rng.normal(size=(n, m))
    k = max(1, n - 1) if rank_deficient else n
    G = rng.normal(size=(T + 1, n, k))
    Q = G @ np.swapaxes(G, -1, -2)  # PSD, singular when k < n
    if per_step_R:
        H = rng.normal(size=(T, m, m))
        R = H @ np.swapaxes(H, -1, -2) + 0.1 * np.eye(m)
    else:
        H = rng.normal(size=(m, m))
        R = H @ H.T + 0.1 * np.eye(m)
    r = rng.normal(size=(T + 1, n))
    x0 = rng.normal(size=n)
    return A, B, Q, R, r, x0


def least_squares(A, B, Q, R, r, x0):
    """Direct solution: x = Sx x0 + Su u, minimise the stacked quadratic (normal equations)."""
    n, m = B.shape
    T = r.shape[0] - 1
    Sx = np.zeros(((T + 1) * n, n))
    Su = np.zeros(((T + 1) * n, T * m))
    for t in range(T + 1):
        Sx[t * n:(t + 1) * n] = np.linalg.matrix_power(A, t)
        for s in range(t):
            Su[t * n:(t + 1) * n, s * m:(s + 1) * m] = np.linalg.matrix_power(A, t - 1 - s) @ B
    Qb = sla.block_diag(*Q)
    Rb = sla.block_diag(*(R if R.ndim == 3 else [R] * T))
    u = np.linalg.solve(Su.T @ Qb @ Su + Rb, Su.T @ Qb @ (r.ravel() - Sx @ x0))
    x = Sx @ x0 + Su @ u
    return x.reshape(T + 1, n), u.reshape(T, m)


# --------------------------------------------------------------------------------------------
# Oracles
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("system", ["double_integrator", "random"])
def test_long_horizon_gains_converge_to_dare(system):
    rng = np.random.default_rng(1)
    if system == "double_integrator":
        A, B = double_integrator(0.1, 2)
        Q = np.diag([10.0, 10.0, 1.0, 1.0])
        R = 0.1 * np.eye(2)
    else:
        n, m = 5, 2
        A = rng.normal(size=(n, n)) / np.sqrt(n)
        B = rng.normal(size=(n, m))
        W = rng.normal(size=(n, n))
        Q = W @ W.T + 0.1 * np.eye(n)
        R = np.eye(m)
    T = 500
    sol = lqt_backward(A, B, Q, R, np.zeros((T + 1, A.shape[0])))
    P = sla.solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    np.testing.assert_allclose(sol.K[0], K, rtol=0, atol=1e-8)
    np.testing.assert_allclose(sol.P[0], P, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(sol.k, 0.0, atol=1e-12)  # zero reference: no feedforward


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("variant", ["plain", "rank_deficient_Q", "per_step_R"])
def test_riccati_rollout_equals_least_squares(seed, variant):
    rng = np.random.default_rng(seed)
    T = int(rng.integers(5, 11))
    n, m = int(rng.integers(2, 6)), int(rng.integers(1, 4))
    A, B, Q, R, r, x0 = random_problem(rng, n, m, T, variant == "rank_deficient_Q",
                                       variant == "per_step_R")
    sol = lqt_backward(A, B, Q, R, r)
    x, u = rollout(sol, A, B, x0)
    x_ls, u_ls = least_squares(A, B, Q, R, r, x0)
    np.testing.assert_allclose(u, u_ls, rtol=0, atol=1e-8)
    np.testing.assert_allclose(x, x_ls, rtol=0, atol=1e-8)
    J = lqt_cost(Q, R, r, x, u)
    assert abs(J - sol.cost_to_go(x0)) <= 1e-8 * max(1.0, abs(J))


def test_kronecker_and_plain_recursions_agree(monkeypatch):
    rng = np.random.default_rng(7)
    A, B, Q, R, r, x0 = random_problem(rng, 4, 2, 30)
    monkeypatch.setattr(lqt, "USE_KERNEL", False)
    fast = lqt_backward(A, B, Q, R, r)
    monkeypatch.setattr(lqt, "KRON_MAX_STATE", 0)
    plain = lqt_backward(A, B, Q, R, r)
    for a, b in zip(fast, plain, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10)


def _max_rel(a, b):
    return np.abs(a - b).max() / max(np.abs(b).max(), 1e-300)


@pytest.mark.skipif(not lqt._fast.available(), reason="the compiled kernels need numba")
@pytest.mark.parametrize("per_step_R", [False, True])
@pytest.mark.parametrize("n, m, T", [(4, 2, 200), (1, 1, 3), (3, 2, 1), (6, 3, 40),
                                     (lqt.KRON_MAX_STATE + 1, 2, 12)])
def test_the_compiled_kernels_equal_the_numpy_recursions(monkeypatch, n, m, T, per_step_R):
    rng = np.random.default_rng(n * 100 + T)
    A, B, Q, R, r, x0 = random_problem(rng, n, m, T, per_step_R=per_step_R)
    # a stable A: an unstable one amplifies round-off backwards in t (any two recursions part)
    A = 0.9 * A / max(1.0, np.abs(np.linalg.eigvals(A)).max())
    monkeypatch.setattr(lqt, "USE_KERNEL", True)
    sol = lqt_backward(A, B, Q, R, r)
    x, u = rollout(sol, A, B, x0)
    monkeypatch.setattr(lqt, "USE_KERNEL", False)
    ref = lqt_backward(A, B, Q, R, r)
    x_ref, u_ref = rollout(ref, A, B, x0)
    for a, b in zip(list(sol) + [x, u], list(ref) + [x_ref, u_ref], strict=True):
        assert a.shape == b.shape
        assert _max_rel(a, b) <= 1e-12
    np.testing.assert_array_equal(sol.P, np.swapaxes(sol.P, -1, -2))
    np.testing.assert_array_equal(x[0], x0)


@pytest.mark.parametrize("T", [1, 4])
def test_a_control_weight_too_small_for_q_names_the_step(kernel, T):
    A, B = double_integrator(0.1, 2)
    b = B @ np.ones(2)  # B^T Q_T B = c (B^T b)(B^T b)^T: rank one, equal entries
    Q = np.zeros((T + 1, 4, 4))
    Q[T] = 1e30 * np.outer(b, b)  # G = R + that: its second pivot is exactly 0 in doubles
    with pytest.raises(LQTError, match=rf"^R \+ B\^T P B is not positive definite at step "
                                       rf"{T - 1} \(its leading minor of order 2 is not\)"):
        lqt_backward(A, B, Q, 1e-5 * np.eye(2), np.zeros((T + 1, 4)))


def test_large_state_uses_plain_recursion_and_matches_least_squares():
    rng = np.random.default_rng(3)
    n = lqt.KRON_MAX_STATE + 2
    A, B, Q, R, r, x0 = random_problem(rng, n, 2, 6)
    x, u = rollout(lqt_backward(A, B, Q, R, r), A, B, x0)
    x_ls, u_ls = least_squares(A, B, Q, R, r, x0)
    np.testing.assert_allclose(u, u_ls, atol=1e-8)


def test_feedback_law_is_optimal_from_any_initial_state():
    rng = np.random.default_rng(11)
    A, B, Q, R, r, _ = random_problem(rng, 4, 2, 8)
    sol = lqt_backward(A, B, Q, R, r)
    for _ in range(3):
        x0 = 5 * rng.normal(size=4)
        _, u = rollout(sol, A, B, x0)
        np.testing.assert_allclose(u, least_squares(A, B, Q, R, r, x0)[1], atol=1e-8)


@pytest.mark.parametrize("order", [1, 2, 3])
@pytest.mark.parametrize("n_dims", [1, 2, 3])
def test_double_integrator_is_exact_zoh(order, n_dims):
    dt = 0.037
    d = n_dims
    n = order * d
    Ac = np.zeros((n, n))
    for i in range(order - 1):
        Ac[i * d:(i + 1) * d, (i + 1) * d:(i + 2) * d] = np.eye(d)
    Bc = np.zeros((n, d))
    Bc[(order - 1) * d:] = np.eye(d)
    # Van Loan: expm([[Ac, Bc], [0, 0]] dt) = [[Ad, Bd], [0, I]]
    E = sla.expm(np.block([[Ac, Bc], [np.zeros((d, n)), np.zeros((d, d))]]) * dt)
    A, B = double_integrator(dt, n_dims, order)
    np.testing.assert_allclose(A, E[:n, :n], atol=1e-14)
    np.testing.assert_allclose(B, E[:n, n:], atol=1e-14)


def test_u_limit_bounds_every_control():
    A, B = double_integrator(0.01, 2)
    T = 100
    r = np.zeros((T + 1, 4))
    r[:, 0] = 5.0
    sol = lqt_backward(A, B, np.diag([100.0, 100.0, 0.0, 0.0]), 1e-6 * np.eye(2), r)
    x_free, u_free = rollout(sol, A, B, np.zeros(4))
    assert np.linalg.norm(u_free, axis=1).max() > 100
    x, u = rollout(sol, A, B, np.zeros(4), u_limit=100.0)
    assert np.linalg.norm(u, axis=1).max() <= 100 * (1 + 1e-12)
    np.testing.assert_allclose(x[1:], (A @ x[:-1].T + B @ u.T).T, atol=1e-12)
    # a bound that is never reached changes nothing
    loose = 1.01 * np.linalg.norm(u_free, axis=1).max()
    x2, u2 = rollout(sol, A, B, np.zeros(4), u_limit=loose)
    np.testing.assert_allclose(u2, u_free, atol=1e-9)
    np.testing.assert_allclose(x2, x_free, atol=1e-9)


# --------------------------------------------------------------------------------------------
# Properties
# --------------------------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 5), m=st.integers(1, 3),
       T=st.integers(1, 12), scale=st.floats(1e-3, 1e3))
def test_riccati_cost_is_minimal(seed, n, m, T, scale):
    rng = np.random.default_rng(seed)
    A, B, Q, R, r, x0 = random_problem(rng, n, m, T, rank_deficient=bool(seed % 2))
    R = R * scale
    sol = lqt_backward(A, B, Q, R, r)
    x, u = rollout(sol, A, B, x0)
    J = lqt_cost(Q, R, r, x, u)
    assert abs(J - sol.cost_to_go(x0)) <= 1e-7 * max(1.0, abs(J))
    for _ in range(5):
        du = rng.normal(size=u.shape) * 10.0 ** rng.uniform(-4, 1)
        xp = np.empty_like(x)
        xp[0] = x0
        for t in range(T):
            xp[t + 1] = A @ xp[t] + B @ (u[t] + du[t])
        assert J <= lqt_cost(Q, R, r, xp, u + du) + 1e-9 * max(1.0, abs(J))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), T=st.integers(1, 15))
def test_cost_to_go_is_psd_and_symmetric(seed, T):
    rng = np.random.default_rng(seed)
    A, B, Q, R, r, _ = random_problem(rng, 3, 2, T)
    sol = lqt_backward(A, B, Q, R, r)
    np.testing.assert_allclose(sol.P, np.swapaxes(sol.P, -1, -2), atol=0)
    assert np.linalg.eigvalsh(sol.P).min() >= -1e-9 * np.abs(sol.P).max()
    assert sol.K.shape == (T, 2, 3) and sol.k.shape == (T, 2)
    assert sol.P.shape == (T + 1, 3, 3) and sol.p.shape == (T + 1, 3)


# --------------------------------------------------------------------------------------------
# Bad input names the matrix
# --------------------------------------------------------------------------------------------
def _good():
    A, B = double_integrator(0.1, 2)
    T = 5
    return A, B, np.tile(np.eye(4), (T + 1, 1, 1)), np.eye(2), np.zeros((T + 1, 4))


def _with(**kw):
    A, B, Q, R, r = _good()
    d = {"A": A, "B": B, "Q": Q, "R": R, "r": r}
    d.update(kw)
    return d


def _asym_Q():
    Q = _good()[2].copy()
    Q[3, 0, 1] = 0.5
    return Q


def _indefinite_Q():
    Q = _good()[2].copy()
    Q[2] = np.diag([1.0, 1.0, -1.0, 1.0])
    return Q


@pytest.mark.parametrize("kw, match", [
    (dict(A=np.ones((4, 3))), r"^A must be a non-empty square"),
    (dict(B=np.ones((3, 2))), r"^B must have shape \(n, m\) = \(4, m\)"),
    (dict(Q=np.eye(3)), r"^Q must have shape"),
    (dict(Q=_asym_Q()), r"^Q\[3\] is not symmetric"),
    (dict(Q=_indefinite_Q()), r"^Q\[2\] is not positive semi-definite"),
    (dict(Q=np.full((6, 4, 4), np.nan)), r"^Q contains NaN"),
    (dict(R=np.eye(3)), r"^R must have shape"),
    (dict(R=np.array([[1.0, 0.3], [0.0, 1.0]])), r"^R is not symmetric"),
    (dict(R=np.diag([1.0, 0.0])), r"^R is not positive definite"),
    (dict(R=np.diag([1.0, -2.0])), r"^R is not positive definite"),
    (dict(r=np.zeros((6, 3))), r"^r must have shape"),
    (dict(r="abc"), r"^r must be a numeric array"),
])
def test_bad_input_raises_lqt_error_naming_the_matrix(kw, match):
    with pytest.raises(LQTError, match=match):
        lqt_backward(**_with(**kw))


def test_lqt_error_is_a_value_error_and_rollout_checks_x0():
    assert issubclass(LQTError, ValueError)
    A, B, Q, R, r = _good()
    sol = lqt_backward(A, B, Q, R, r)
    with pytest.raises(LQTError, match=r"^x0 must have shape \(4,\)"):
        rollout(sol, A, B, np.zeros(3))
    with pytest.raises(LQTError, match="sol.K"):
        rollout(sol, np.eye(3), np.ones((3, 2)), np.zeros(3))
    with pytest.raises(LQTError, match="dt"):
        double_integrator(0.0)
