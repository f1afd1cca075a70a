"""Compiled kernels of the LQT (needs numba, the ``fast`` extra; :mod:`.lqt` uses them when
numba imports and falls back to its numpy recursion otherwise).

The recursion is inherently sequential in ``t`` and its matrices are tiny (the paper's planar
double integrator: ``n = 4``, ``m = 2``), so in numpy a step is a handful of calls that cost
far more than their arithmetic. Here a step is the same arithmetic as
:func:`.lqt._riccati_plain` written out in loops: ``H = M^T S_{t+1} M``, the Cholesky factor of
``G = H_uu + R_t``, ``X_t = G^{-1} H_uz`` by two triangular solves (never an inverse), and
``S_t = Qa_t + H_zz - H_zu X_t``; the same numbers to round-off (tested against the numpy
recursions, the DARE and the stacked least-squares optimum).
"""

from __future__ import annotations

import math

import numpy as np

try:  # the ``fast`` extra; without it the kernels below are plain Python (not used by lqt)
    import numba
    from numba import njit
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

    def njit(*args, **kwargs):
        return lambda f: f


@njit(cache=True, nogil=True)
def riccati(M, Qa, idx, R, S, X, H, L):
    """Backward recursion on the augmented state, in place.

    Parameters
    ----------
    M : (na, na + m) ``[[A, 0, B], [0, 1, 0]]``
    Qa : (N, na, na) augmented stage weights, ``Qa[idx[t]]`` that of step ``t``
    idx : (T + 1,) int
    R : (1, m, m) one control weight for every step, or (T, m, m) one per step
    S : (T + 1, na, na) out: the augmented cost-to-go, ``S[T] = Qa[T]``
    X : (T, m, na) out: ``G_t^{-1} H_uz``, i.e. ``[K_t, -k_t]``
    H : (na + m, na + m) work: ``M^T S M``
    L : (m, m) work: the Cholesky factor of ``G_t``

    Returns
    -------
    (t, i) : the step and the (1-based) pivot at which ``G_t`` is not positive definite
        (LAPACK's ``info``), or (-1, 0).
    """
    T = idx.shape[0] - 1
    na = Qa.shape[1]
    nz = M.shape[1]
    m = nz - na
    const_R = R.shape[0] == 1
    for a in range(na):
        for b in range(na):
            S[T, a, b] = Qa[idx[T], a, b]
    for t in range(T - 1, -1, -1):
        st = idx[t]
        # H = M^T (S_{t+1} M), a column of S_{t+1} M at a time
        for a in range(nz):
            for b in range(nz):
                H[a, b] = 0.0
        for c in range(na):
            for b in range(nz):
                sm = 0.0
                for d in range(na):
                    sm += S[t + 1, c, d] * M[d, b]
                for a in range(nz):
                    H[a, b] += M[c, a] * sm
        # G = H_uu + R_t, its lower Cholesky factor (LAPACK's test: a pivot <= 0 or NaN fails)
        tr = 0 if const_R else t
        for i in range(m):
            for j in range(i + 1):
                s = H[na + i, na + j] + R[tr, i, j]
                for q in range(j):
                    s -= L[i, q] * L[j, q]
                if i == j:
                    if not s > 0.0:
                        return t, i + 1
                    L[i, i] = math.sqrt(s)
                else:
                    L[i, j] = s / L[j, j]
        # X = G^{-1} H_uz: forward then backward substitution, column by column
        for col in range(na):
            for i in range(m):
                s = H[na + i, col]
                for q in range(i):
                    s -= L[i, q] * X[t, q, col]
                X[t, i, col] = s / L[i, i]
            for i in range(m - 1, -1, -1):
                s = X[t, i, col]
                for q in range(i + 1, m):
                    s -= L[q, i] * X[t, q, col]
                X[t, i, col] = s / L[i, i]
        # S_t = Qa_t + (H_zz - H_zu X_t)
        for a in range(na):
            for b in range(na):
                s = 0.0
                for i in range(m):
                    s += H[a, na + i] * X[t, i, b]
                S[t, a, b] = Qa[st, a, b] + (H[a, b] - s)
    return -1, 0


@njit(cache=True, nogil=True)
def closed_loop(A, B, K, k, x, u):
    """Roll ``u_t = k_t - K_t x_t``, ``x_{t+1} = A x_t + B u_t`` out from ``x[0]``, in place:
    ``x`` (T + 1, n), ``u`` (T, m)."""
    T, m, n = K.shape
    for t in range(T):
        for i in range(m):
            s = k[t, i]
            for j in range(n):
                s -= K[t, i, j] * x[t, j]
            u[t, i] = s
        for i in range(n):
            s = 0.0
            for j in range(n):
                s += A[i, j] * x[t, j]
            for j in range(m):
                s += B[i, j] * u[t, j]
            x[t + 1, i] = s


def available() -> bool:
    """True where numba imports (the kernels are compiled)."""
    return numba is not None


def warm() -> None:
    """Compile (or load from numba's cache) both kernels on a tiny problem."""
    if numba is None:
        return
    M = np.zeros((2, 3))
    M[0, 0] = M[1, 1] = M[0, 2] = 1.0
    Qa = np.zeros((2, 2, 2))
    Qa[:, 0, 0] = 1.0
    S, X = np.empty((2, 2, 2)), np.empty((1, 1, 2))
    riccati(M, Qa, np.arange(2), np.ones((1, 1, 1)), S, X, np.empty((3, 3)), np.empty((1, 1)))
    closed_loop(np.eye(1), np.ones((1, 1)), np.zeros((1, 1, 1)), np.zeros((1, 1)),
                np.zeros((2, 1)), np.empty((1, 1)))
