"""Finite-horizon, time-varying linear quadratic tracking (LQT), eq. (16).

Problem
-------
For the discrete-time linear system ``x_{t+1} = A x_t + B u_t`` minimise::

    J = sum_{t=0}^{T-1} [(x_t - r_t)^T Q_t (x_t - r_t) + u_t^T R_t u_t]
        + (x_T - r_T)^T Q_T (x_T - r_T)

over ``u_0 .. u_{T-1}``, from any initial state ``x_0``. The stage cost at ``t = 0`` does not
depend on the controls (``x_0`` is given); it only enters the optimal cost.

Solution (:func:`lqt_backward`)
-------------------------------
The cost-to-go is ``V_t(x) = x^T P_t x - 2 p_t^T x + c_t`` and the optimal law is the affine
feedback::

    u_t = -K_t x_t + k_t
    K_t = G_t^{-1} B^T P_{t+1} A,   k_t = G_t^{-1} B^T p_{t+1},   G_t = R_t + B^T P_{t+1} B
    P_t = Q_t + A^T P_{t+1} (A - B K_t),   p_t = Q_t r_t + (A - B K_t)^T p_{t+1}
    c_t = r_t^T Q_t r_t + c_{t+1} - k_t^T B^T p_{t+1}

with ``P_T = Q_T``, ``p_T = Q_T r_T``, ``c_T = r_T^T Q_T r_T``. Internally the recursion runs
on the augmented state ``z = [x; 1]`` with ``S_t = [[P_t, -p_t], [-p_t^T, c_t]]`` so that one
step is two products ``M^T S M`` (``M = [[A, 0, B], [0, 1, 0]]``), one Cholesky solve
(never an explicit inverse) and one update. The recursion is inherently sequential in ``t``
and its matrices are tiny, so where numba imports a step runs in a compiled kernel
(:mod:`._fast`, :data:`USE_KERNEL`; about 13x faster than the numpy calls it replaces at the
paper's ``n = 4``); otherwise it is a handful of small numpy calls (LAPACK ``dposv``).

Checks, in the manner of python-control's ``dlqr``: every matrix is checked by name for shape
and finiteness, ``Q_t`` for symmetry and positive semi-definiteness, ``R_t`` for symmetry and
positive definiteness, and a failure raises :class:`LQTError` (a ``ValueError``) saying which
matrix, and which time step, is wrong.
"""

from __future__ import annotations

import os
from functools import lru_cache
from math import factorial
from typing import NamedTuple

import numpy as np
from scipy.linalg import lapack

from . import _fast

SYMMETRY_RTOL = 1e-8
"""Relative tolerance of the symmetry checks (``|M - M^T| <= rtol * max|M|``)."""

PSD_RTOL = 1e-10
"""Eigenvalues of ``Q_t`` down to ``-PSD_RTOL * max|Q_t|`` count as zero (round-off)."""

KRON_MAX_STATE = 13
"""Largest augmented state ``n + 1`` for which a step uses the precomputed Kronecker operator
(its size grows as ``n^4``; beyond this, two plain matrix products are cheaper)."""

USE_KERNEL = _fast.available() and os.environ.get("TELESEG_ENGINE", "").strip().lower() != "numpy"
"""Run the backward pass and the unbounded rollout in the compiled kernels of :mod:`._fast`
(where numba imports; ``TELESEG_ENGINE=numpy`` keeps the numpy recursions, as it keeps the
recognition's numpy engine). Both give the same numbers to round-off."""

_dposv = lapack.get_lapack_funcs("posv", dtype=np.float64)


class LQTError(ValueError):
    """Bad input to the LQ tracking problem; the message names the offending matrix."""


class LQTSolution(NamedTuple):
    """Affine feedback law of :func:`lqt_backward`: ``u_t = -K[t] @ x_t + k[t]``."""

    K: np.ndarray
    """(T, m, n) feedback gains."""
    k: np.ndarray
    """(T, m) feedforward terms."""
    P: np.ndarray
    """(T + 1, n, n) quadratic part of the cost-to-go ``V_t(x) = x'P_t x - 2 p_t'x + c_t``."""
    p: np.ndarray
    """(T + 1, n) linear part of the cost-to-go."""
    c: np.ndarray
    """(T + 1,) constant part of the cost-to-go."""

    @property
    def horizon(self) -> int:
        return self.K.shape[0]

    def cost_to_go(self, x0: np.ndarray, t: int = 0) -> float:
        """Optimal cost ``V_t(x0)`` from state ``x0`` at step ``t`` (stage ``t`` included)."""
        x0 = np.asarray(x0, dtype=float)
        return float(x0 @ self.P[t] @ x0 - 2.0 * self.p[t] @ x0 + self.c[t])


# --------------------------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------------------------
def _as_float(name: str, a) -> np.ndarray:
    try:
        a = np.asarray(a, dtype=float)
    except (TypeError, ValueError) as exc:
        raise LQTError(f"{name} must be a numeric array ({exc})") from None
    if not np.all(np.isfinite(a)):
        raise LQTError(f"{name} contains NaN or inf")
    return a


def _check_symmetric(name: str, M: np.ndarray, per_step: bool) -> None:
    scale = np.abs(M).max(axis=(-1, -2))
    asym = np.abs(M - np.swapaxes(M, -1, -2)).max(axis=(-1, -2))
    bad = np.flatnonzero(np.atleast_1d(asym > SYMMETRY_RTOL * np.maximum(scale, 1e-300)))
    if bad.size:
        where = f"{name}[{bad[0]}]" if per_step else name
        a = np.atleast_1d(asym)[bad[0]]
        raise LQTError(f"{where} is not symmetric (max |M - M^T| = {a:.3g})")


def check_system(A, B) -> tuple[np.ndarray, np.ndarray]:
    """Validate ``A`` (n, n) and ``B`` (n, m); returns them as float arrays."""
    A = _as_float("A", A)
    B = _as_float("B", B)
    if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] == 0:
        raise LQTError(f"A must be a non-empty square matrix (n, n), got shape {A.shape}")
    n = A.shape[0]
    if B.ndim == 1 and n == B.shape[0]:
        B = B[:, None]
    if B.ndim != 2 or B.shape[0] != n or B.shape[1] == 0:
        raise LQTError(f"B must have shape (n, m) = ({n}, m) to match A {A.shape}, "
                       f"got shape {B.shape}")
    return A, B


def check_problem(A, B, Q, R, r) -> tuple[np.ndarray, ...]:
    """Validate an LQT problem; returns ``A, B, Q (T+1, n, n), R (T, m, m), r (T+1, n)``.

    ``Q`` may be one (n, n) matrix for every step and ``R`` one (m, m) matrix; ``r`` may be
    ``None`` (regulation to zero) when ``Q`` is given per step.
    """
    A, B = check_system(A, B)
    n, m = B.shape
    Q = _as_float("Q", Q)
    if r is None:
        if Q.ndim != 3:
            raise LQTError("r is None: Q must then have shape (T + 1, n, n) to give the horizon")
        r = np.zeros(Q.shape[:1] + (n,))
    r = _as_float("r", r)
    if r.ndim != 2 or r.shape[1] != n or r.shape[0] < 2:
        raise LQTError(f"r must have shape (T + 1, n) = (T + 1, {n}) with T >= 1, "
                       f"got shape {r.shape}")
    T = r.shape[0] - 1
    if Q.ndim == 2:
        Q = np.broadcast_to(Q, (T + 1,) + Q.shape)
    if Q.shape != (T + 1, n, n):
        raise LQTError(f"Q must have shape (T + 1, n, n) = ({T + 1}, {n}, {n}) or (n, n), "
                       f"got shape {Q.shape}")
    R = _as_float("R", R)
    if R.ndim == 0 and m == 1:
        R = R.reshape(1, 1)
    per_step_R = R.ndim == 3
    if R.ndim == 2:
        R = np.broadcast_to(R, (T,) + R.shape)
    if R.shape != (T, m, m):
        raise LQTError(f"R must have shape (m, m) = ({m}, {m}) or (T, m, m), got shape "
                       f"{R.shape}")
    _check_symmetric("Q", Q, True)
    _check_symmetric("R", R[:1] if not per_step_R else R, per_step_R)
    _check_psd_q(Q)
    _check_pd_r(R if per_step_R else R[:1], per_step_R)
    return A, B, Q, R, r


def _check_psd_q(Q: np.ndarray) -> None:
    """Positive semi-definiteness of every ``Q_t``: a cheap batched Cholesky of a slightly
    shifted ``Q_t``, and only on failure the eigenvalues to say which step and by how much."""
    n = Q.shape[-1]
    scale = np.abs(Q).max(axis=(-1, -2))
    shift = (PSD_RTOL * np.maximum(scale, 1e-300))[:, None, None] * np.eye(n)
    try:
        np.linalg.cholesky(Q + shift)
        return
    except np.linalg.LinAlgError:
        pass
    w = np.linalg.eigvalsh(0.5 * (Q + np.swapaxes(Q, -1, -2)))
    bad = np.flatnonzero(w[:, 0] < -PSD_RTOL * np.maximum(scale, 1e-300))
    if bad.size:  # (else an eigenvalue at exactly -PSD_RTOL * scale, shifted to 0: allowed)
        raise LQTError(f"Q[{bad[0]}] is not positive semi-definite (smallest eigenvalue "
                       f"{w[bad[0], 0]:.3g})")


def _check_pd_r(R: np.ndarray, per_step: bool) -> None:
    w = np.linalg.eigvalsh(R)
    scale = np.abs(R).max(axis=(-1, -2))
    bad = np.flatnonzero(w[:, 0] <= 1e-14 * np.maximum(scale, 1e-300))
    if bad.size:
        where = f"R[{bad[0]}]" if per_step else "R"
        raise LQTError(f"{where} is not positive definite (smallest eigenvalue "
                       f"{w[bad[0], 0]:.3g})")


# --------------------------------------------------------------------------------------------
# Backward pass, rollout, cost
# --------------------------------------------------------------------------------------------
def lqt_backward(A, B, Q, R, r) -> LQTSolution:
    """Solve the finite-horizon LQ tracking problem by the backward Riccati recursion.

    Parameters
    ----------
    A : array, shape (n, n)
    B : array, shape (n, m)
    Q : array, shape (T + 1, n, n) or (n, n)
        Symmetric positive semi-definite state weights; ``Q[T]`` is the terminal weight.
    R : array, shape (m, m) or (T, m, m)
        Symmetric positive definite control weight(s).
    r : array, shape (T + 1, n)
        Reference states.

    Returns
    -------
    LQTSolution
        ``u_t = -K[t] @ x_t + k[t]`` is optimal from any state ``x_t``.

    Raises
    ------
    LQTError
        On a shape, finiteness, symmetry or definiteness problem, naming the matrix; or when
        ``R_t + B^T P_{t+1} B`` is numerically singular.
    """
    A, B, Q, R, r = check_problem(A, B, Q, R, r)
    n, m = B.shape
    S, X = solve_augmented(A, B, augmented_weights(Q, r), np.arange(r.shape[0]), R)
    # the recursion keeps S symmetric in exact arithmetic; symmetrise the round-off away
    P = 0.5 * (S[:, :n, :n] + np.swapaxes(S[:, :n, :n], -1, -2))
    return LQTSolution(X[:, :, :n], -X[:, :, n], P, -S[:, :n, n], S[:, n, n].copy())


def augmented_weights(Q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Stage weights on the augmented state ``[x; 1]``: ``[[Q, -Q r], [-(Q r)^T, r^T Q r]]``,
    shape (N, n + 1, n + 1), of ``Q`` (N, n, n) and ``r`` (N, n) (not checked)."""
    n = Q.shape[-1]
    Qr = np.einsum("tij,tj->ti", Q, r)
    Qa = np.empty((Q.shape[0], n + 1, n + 1))
    Qa[:, :n, :n] = Q
    Qa[:, :n, n] = -Qr
    Qa[:, n, :n] = -Qr
    Qa[:, n, n] = np.einsum("ti,ti->t", r, Qr)
    return Qa


def solve_augmented(A: np.ndarray, B: np.ndarray, Qa: np.ndarray, idx: np.ndarray,
                    R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The backward recursion of :func:`lqt_backward` on checked input, stage ``t`` weighted
    by ``Qa[idx[t]]`` (:func:`augmented_weights`; a synthesis has one per HSMM state),
    ``R`` (T, m, m) (a broadcast view for one weight). Returns the augmented cost-to-go ``S``
    (T + 1, n + 1, n + 1) and ``X`` (T, m, n + 1) = ``[K_t, -k_t]``.

    :func:`lqt_backward` checks its input and calls this; callers that build their weights
    from checked parts (:func:`teleseg.synthesis.reference.synthesize`) call it directly."""
    n, m = B.shape
    na = n + 1
    M = np.zeros((na, na + m))
    M[:n, :n] = A
    M[n, n] = 1.0
    M[:n, na:] = B
    if USE_KERNEL:
        return _riccati_compiled(M, Qa, idx, R, n, m)
    Qa = Qa[idx]
    if na <= KRON_MAX_STATE:
        return _riccati_kron(M, Qa, R, n, m)
    return _riccati_plain(M, Qa, R, n, m)


def _riccati_compiled(M, Qa, idx, R, n, m):
    """Backward recursion in the compiled kernel :func:`._fast.riccati`."""
    T = idx.shape[0] - 1
    na = n + 1
    R = np.ascontiguousarray(R[:1] if R.strides[0] == 0 else R)
    S = np.empty((T + 1, na, na))
    X = np.empty((T, m, na))
    t, info = _fast.riccati(M, np.ascontiguousarray(Qa), np.ascontiguousarray(idx, np.intp),
                            R, S, X)
    if t >= 0:
        raise _singular(t, info)
    return S, X


def _riccati_kron(M, Qa, R, n, m):
    """Backward recursion with ``H = M^T S M`` as one product of a precomputed operator.

    Row ``t + 1`` of the work array holds ``[vec(S_{t+1}), 1, vec(Qa_t)]`` and the operator
    maps it to ``[vec(R + B_a^T S B_a), vec(B_a^T S A_a), vec(Qa_t + A_a^T S A_a)]`` (row-major
    vec), so a constant ``R`` and the stage weight come for free. The blocks are preset views of
    one output buffer; a step is one matrix-vector product, one Cholesky solve (``posv``) and
    ``S_t = H_zz - H_zu X_t`` in two calls.
    """
    T = Qa.shape[0] - 1
    na = n + 1
    nz = na + m
    const_R = R.strides[0] == 0
    MT = M.T
    # vec(M^T S M) = (M^T kron M^T) vec(S), row-major: L[(a, b), (c, d)] = MT[a, c] MT[b, d]
    L = (MT[:, None, :, None] * MT[None, :, None, :]).reshape(nz * nz, na * na)
    order = np.arange(nz * nz).reshape(nz, nz)
    rows = np.concatenate([order[na:, na:].ravel(), order[na:, :na].ravel(),
                           order[:na, :na].ravel()])
    n_s = na * na
    op = np.zeros((rows.size, 2 * n_s + 1))
    op[:, :n_s] = L[rows]
    if const_R:
        op[:m * m, n_s] = R[0].ravel()
    op[rows.size - n_s:, n_s + 1:] = np.eye(n_s)
    work = np.empty((T + 1, 2 * n_s + 1))
    work[:, n_s] = 1.0
    work[1:, n_s + 1:] = Qa[:-1].reshape(T, n_s)
    work[0, n_s + 1:] = 0.0
    S = work[:, :n_s].reshape(T + 1, na, na)
    S[T] = Qa[T]
    h = np.empty(rows.size)
    G = h[:m * m].reshape(m, m)
    Huz = h[m * m:m * m + m * na].reshape(m, na)
    HzuT = Huz.T
    Hzz = h[m * m + m * na:].reshape(na, na)
    tmp = np.empty((na, na))
    X = np.empty((T, m, na))
    for t in range(T - 1, -1, -1):
        np.dot(op, work[t + 1], out=h)
        _, x, info = _dposv(G if const_R else G + R[t], Huz)
        if info != 0:
            raise _singular(t, info)
        X[t] = x
        np.dot(HzuT, x, out=tmp)
        np.subtract(Hzz, tmp, out=S[t])
    return S, X


def _riccati_plain(M, Qa, R, n, m):
    """Backward recursion with two matrix products per step (for large states)."""
    T = Qa.shape[0] - 1
    na = n + 1
    MT = np.ascontiguousarray(M.T)
    S = np.empty((T + 1, na, na))
    X = np.empty((T, m, na))
    S[T] = Qa[T]
    Sn = S[T]
    for t in range(T - 1, -1, -1):
        H = MT @ (Sn @ M)
        _, x, info = _dposv(H[na:, na:] + R[t], H[na:, :na])
        if info != 0:
            raise _singular(t, info)
        X[t] = x
        Sn = Qa[t] + (H[:na, :na] - H[:na, na:] @ x)
        S[t] = Sn
    return S, X


def _singular(t: int, info: int) -> LQTError:
    return LQTError(f"R + B^T P B is not positive definite at step {t} (its leading minor of "
                    f"order {info} is not); R is too small for the scale of Q")


def rollout(sol: LQTSolution, A, B, x0, u_limit: float | None = None
            ) -> tuple[np.ndarray, np.ndarray]:
    """Run the feedback law of ``sol`` from any initial state.

    Parameters
    ----------
    sol : LQTSolution from :func:`lqt_backward` for the same ``A, B``
    A : array, shape (n, n)
    B : array, shape (n, m)
    x0 : array, shape (n,)
        The actual initial state (e.g. the robot's), not necessarily the reference's.
    u_limit : float, optional
        Bound on the Euclidean norm of every ``u_t``. A law output beyond it is scaled back onto
        the ball; the feedback then acts on the actual (clipped) trajectory, so the loop stays
        closed. Without it the rollout is the exact optimum of the unconstrained problem.

    Returns
    -------
    x : array, shape (T + 1, n)
    u : array, shape (T, m)
    """
    A, B = check_system(A, B)
    n, m = B.shape
    T = sol.K.shape[0]
    if sol.K.shape[1:] != (m, n):
        raise LQTError(f"sol.K has shape {sol.K.shape}, expected (T, {m}, {n}) for B "
                       f"{B.shape}")
    x0 = _as_float("x0", x0)
    if x0.shape != (n,):
        raise LQTError(f"x0 must have shape ({n},), got {x0.shape}")
    if u_limit is None:
        return closed_loop(sol.K, sol.k, A, B, x0)
    x = np.empty((T + 1, n))
    x[0] = x0
    K, k = sol.K, sol.k
    u_limit = float(u_limit)
    if not u_limit > 0:
        raise LQTError(f"u_limit must be positive, got {u_limit}")
    u = np.empty((T, m))
    xt = x[0]
    for t in range(T):
        ut = k[t] - K[t] @ xt
        nu = np.sqrt(ut @ ut)
        if nu > u_limit:
            ut = ut * (u_limit / nu)
        u[t] = ut
        xt = A @ xt + B @ ut
        x[t + 1] = xt
    return x, u


def closed_loop(K: np.ndarray, k: np.ndarray, A: np.ndarray, B: np.ndarray, x0: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """The unbounded rollout of :func:`rollout` on checked input: ``x`` (T + 1, n) from
    ``x0`` under ``u_t = k_t - K_t x_t`` (``K`` (T, m, n), ``k`` (T, m)), and ``u`` (T, m)."""
    T, m, n = K.shape
    if USE_KERNEL:
        x = np.empty((T + 1, n))
        x[0] = x0
        u = np.empty((T, m))
        _fast.closed_loop(np.ascontiguousarray(A), np.ascontiguousarray(B),
                          np.ascontiguousarray(K), np.ascontiguousarray(k), x, u)
        return x, u
    # closed loop z_{t+1} = [[A - B K_t, B k_t], [0, 1]] z_t on z = [x; 1], built in a few
    # batched calls; then one product per step
    F = np.zeros((T, n + 1, n + 1))
    F[:, :n, :n] = A - B @ K
    F[:, :n, n] = k @ B.T
    F[:, n, n] = 1.0
    z = np.empty((T + 1, n + 1))
    z[0, :n] = x0
    z[0, n] = 1.0
    for t in range(T):
        np.dot(F[t], z[t], out=z[t + 1])
    x = z[:, :n]
    u = k - np.einsum("tij,tj->ti", K, x[:-1])
    return np.ascontiguousarray(x), u


def lqt_cost(Q, R, r, x, u) -> float:
    """The cost ``J`` of eq. (16) of a trajectory ``x`` (T + 1, n) driven by ``u`` (T, m)."""
    Q = np.asarray(Q, dtype=float)
    R = np.asarray(R, dtype=float)
    x, u, r = (np.asarray(a, dtype=float) for a in (x, u, r))
    e = x - r
    if Q.ndim == 2:
        tracking = np.einsum("ti,ij,tj->", e, Q, e)
    else:
        tracking = np.einsum("ti,tij,tj->", e, Q, e)
    if R.ndim == 2:
        effort = np.einsum("ti,ij,tj->", u, R, u)
    else:
        effort = np.einsum("ti,tij,tj->", u, R, u)
    return float(tracking + effort)


# --------------------------------------------------------------------------------------------
# Dynamics
# --------------------------------------------------------------------------------------------
def double_integrator(dt: float, n_dims: int = 2, order: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of a chain of ``order`` integrators per axis.

    ``order = 2`` (the paper's double integrator): state ``[pos (n_dims), vel (n_dims)]``,
    control the acceleration held constant over a step::

        pos' = pos + dt vel + dt^2 / 2 u,    vel' = vel + dt u

    ``order = 3``: state ``[pos, vel, acc]``, control the jerk. In general
    ``A[i, j] = dt^(j-i) / (j-i)!`` (``j >= i``) and ``B[i] = dt^(order-i) / (order-i)!`` per
    axis, laid out block-wise (all positions, then all velocities, ...), the order of
    :func:`teleseg.data.features.features` with kinds ``("pos", "vel", ...)``.

    Returns
    -------
    A : array, shape (order * n_dims, order * n_dims)
    B : array, shape (order * n_dims, n_dims)
    """
    try:
        dt = float(dt)
    except (TypeError, ValueError):
        raise LQTError(f"dt must be a positive number, got {dt!r}") from None
    if not (np.isfinite(dt) and dt > 0):
        raise LQTError(f"dt must be a positive number, got {dt}")
    if int(n_dims) != n_dims or n_dims < 1:
        raise LQTError(f"n_dims must be a positive integer, got {n_dims}")
    if int(order) != order or order < 1:
        raise LQTError(f"order must be a positive integer, got {order}")
    A, B = _chain_of_integrators(dt, int(n_dims), int(order))
    return A.copy(), B.copy()


@lru_cache(maxsize=32)
def _chain_of_integrators(dt: float, n_dims: int, order: int) -> tuple[np.ndarray, np.ndarray]:
    A1 = np.zeros((order, order))
    for i in range(order):
        for j in range(i, order):
            A1[i, j] = dt ** (j - i) / factorial(j - i)
    B1 = np.array([[dt ** (order - i) / factorial(order - i)] for i in range(order)])
    eye = np.eye(n_dims)
    return np.kron(A1, eye), np.kron(B1, eye)
