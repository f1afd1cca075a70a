"""Compiled kernels of the synthesis (needs numba, the ``fast`` extra): the LQT's backward
pass and rollout, and the HSMM state prediction of a left-to-right model. :mod:`.lqt` and
:mod:`.reference` use them when numba imports (:data:`.lqt.USE_KERNEL`) and their numpy code
otherwise.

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

FM = {"reassoc", "contract"}
"""numba fastmath flags of the convolution's dot products (vectorized sums; no finite-math
assumption)."""


@njit(cache=True, nogil=True)
def riccati(M, Qa, idx, R, S, X):
    """Backward recursion on the augmented state, in place.

    Parameters
    ----------
    M : (na, na + m) ``[[A, 0, B], [0, 1, 0]]``
    Qa : (N, na, na) augmented stage weights, ``Qa[idx[t]]`` that of step ``t``
    idx : (T + 1,) int
    R : (1, m, m) one control weight for every step, or (T, m, m) one per step
    S : (T + 1, na, na) out: the augmented cost-to-go, ``S[T] = Qa[T]``
    X : (T, m, na) out: ``G_t^{-1} H_uz``, i.e. ``[K_t, -k_t]``

    ``H = M^T S M`` runs over the nonzero entries of ``M`` only (the double integrator's
    ``M`` has 13 of 35): the terms left out are exact zeros, so the sums are those of the
    dense products.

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
    H = np.empty((nz, nz))
    SM = np.empty((na, nz))
    L = np.zeros((m, m))
    # the nonzero rows of every column of M, ascending
    cnt = np.zeros(nz, np.int64)
    rows = np.empty((nz, na), np.uint64)  # unsigned: no negative-index test in the loops
    for b in range(nz):
        for d in range(na):
            if M[d, b] != 0.0:
                rows[b, cnt[b]] = d
                cnt[b] += 1
    for a in range(na):
        for b in range(na):
            S[T, a, b] = Qa[idx[T], a, b]
    for t in range(T - 1, -1, -1):
        Sn = S[t + 1]
        St = S[t]
        Qt = Qa[idx[t]]
        Xt = X[t]
        # H = M^T (S_{t+1} M)
        for c in range(na):
            for b in range(nz):
                sm = 0.0
                for e in range(cnt[b]):
                    d = rows[b, e]
                    sm += Sn[c, d] * M[d, b]
                SM[c, b] = sm
        for a in range(nz):
            for b in range(nz):
                h = 0.0
                for e in range(cnt[a]):
                    r = rows[a, e]
                    h += M[r, a] * SM[r, b]
                H[a, b] = h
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
                    s -= L[i, q] * Xt[q, col]
                Xt[i, col] = s / L[i, i]
            for i in range(m - 1, -1, -1):
                s = Xt[i, col]
                for q in range(i + 1, m):
                    s -= L[q, i] * Xt[q, col]
                Xt[i, col] = s / L[i, i]
        # S_t = Qa_t + (H_zz - H_zu X_t)
        for a in range(na):
            for b in range(na):
                s = 0.0
                for i in range(m):
                    s += H[a, na + i] * Xt[i, b]
                St[a, b] = Qt[a, b] + (H[a, b] - s)
    return -1, 0


@njit(cache=True, nogil=True, fastmath=FM, inline="always")
def _conv_dot(a, a0, b, b0, n):
    """``sum_i a[a0 + i] * b[b0 + i]`` over ``i < n`` (vectorized: reassociated)."""
    x = a[a0:a0 + n]
    y = b[b0:b0 + n]
    s = 0.0
    for i in range(n):
        s += x[i] * y[i]
    return s


@njit(cache=True, nogil=True, fastmath=FM)
def marginals(alpha, A, pmf_rev, absorbing, out):
    """State marginals of the next ``n`` samples of a left-to-right HSMM, in place: ``out``
    (n, K); the algorithm of :func:`teleseg.synthesis.reference.predict_state_marginals`.

    ``alpha`` (K, D) normalized filter state, ``A`` (K, K), ``pmf_rev`` (K, D) each state's
    duration pmf reversed (``pmf_rev[j, D - 1 - e] = p_j(e + 1)``, so that the convolution
    runs over contiguous memory), ``absorbing`` (K,) bool.
    """
    n, K = out.shape
    D = alpha.shape[1]
    w = min(D, n)
    ended = np.zeros((K, n))  # ended[j, tau]: a segment of j ends at sample now + tau
    inflow = np.zeros((K, n + 1))  # inflow[j, k]: j is entered at sample now + k
    for j in range(K):
        for tau in range(w):
            ended[j, tau] = alpha[j, tau]
    for j in range(K):
        for i in range(j):
            a = A[i, j]
            if a != 0.0:
                for k in range(1, n + 1):
                    inflow[j, k] += a * ended[i, k - 1]
        if not absorbing[j]:
            # ended[j, tau] += sum_k inflow[j, k] p_j(tau - k), 1 <= k <= tau, tau - k < D
            for tau in range(n):
                k0 = max(1, tau - D + 1)
                ended[j, tau] += _conv_dot(inflow[j], k0, pmf_rev[j], D - 1 - tau + k0,
                                           tau + 1 - k0)
    for j in range(K):
        m0 = 0.0
        for e in range(D):
            m0 += alpha[j, e]
        cum_in = 0.0
        cum_end = 0.0
        for tau in range(n):
            cum_in += inflow[j, tau + 1]
            cum_end += ended[j, tau]
            v = m0 + cum_in
            if not absorbing[j]:
                v -= cum_end
            out[tau, j] = max(v, 0.0)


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


@njit(cache=True, nogil=True)
def limited_loop(A, B, K, k, x, u, d, dt, a_max, v_max):
    """The loop of :func:`teleseg.synthesis.trajectory.rollout_limited`, in place from
    ``x[0]``: ``u_t = k_t - K_t x_t`` scaled back onto ``||u|| <= a_max``, then, if the next
    velocity (``x[d:]`` + ``dt u``) would leave ``||v|| <= v_max``, projected onto it and the
    control recomputed (and bounded again). Returns the number of steps changed."""
    T, m, n = K.shape
    clipped = 0
    ut = np.empty(m)
    vn = np.empty(d)
    for t in range(T):
        for i in range(m):
            s = 0.0
            for j in range(n):
                s += K[t, i, j] * x[t, j]
            ut[i] = k[t, i] - s
        changed = False
        s = 0.0
        for i in range(m):
            s += ut[i] * ut[i]
        na = math.sqrt(s)
        if na > a_max:
            f = a_max / na
            for i in range(m):
                ut[i] = ut[i] * f
            changed = True
        s = 0.0
        for i in range(d):
            vn[i] = x[t, d + i] + dt * ut[i]
            s += vn[i] * vn[i]
        sv = math.sqrt(s)
        if sv > v_max:
            f = v_max / sv
            s = 0.0
            for i in range(d):
                ut[i] = (vn[i] * f - x[t, d + i]) / dt
                s += ut[i] * ut[i]
            na = math.sqrt(s)
            if na > a_max:  # only when the current velocity is itself above v_max
                f = a_max / na
                for i in range(m):
                    ut[i] = ut[i] * f
            changed = True
        if changed:
            clipped += 1
        for i in range(m):
            u[t, i] = ut[i]
        for i in range(n):
            s = 0.0
            for j in range(n):
                s += A[i, j] * x[t, j]
            for j in range(m):
                s += B[i, j] * ut[j]
            x[t + 1, i] = s
    return clipped


def available() -> bool:
    """True where numba imports (the kernels are compiled)."""
    return numba is not None


def _frozen(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


def warm() -> None:
    """Compile (or load from numba's cache) the kernels on a tiny problem, with the argument
    types of the real calls: numba types a read-only array apart, and the weights, the
    control weight and the prediction's tables come from caches that are frozen."""
    if numba is None:
        return
    M = np.zeros((2, 3))
    M[0, 0] = M[1, 1] = M[0, 2] = 1.0
    Qa = np.zeros((2, 2, 2))
    Qa[:, 0, 0] = 1.0
    S, X = np.empty((2, 2, 2)), np.empty((1, 1, 2))
    riccati(M, _frozen(Qa), np.arange(2), _frozen(np.ones((1, 1, 1))), S, X)
    closed_loop(np.eye(1), np.ones((1, 1)), np.zeros((1, 1, 1)), np.zeros((1, 1)),
                np.zeros((2, 1)), np.empty((1, 1)))
    limited_loop(np.eye(2), np.array([[0.5], [1.0]]), np.zeros((1, 1, 2)), np.zeros((1, 1)),
                 np.zeros((2, 2)), np.empty((1, 1)), 1, 1.0, 1.0, 1.0)
    marginals(np.full((2, 2), 0.25), np.array([[0.0, 1.0], [0.0, 1.0]]),
              _frozen(np.full((2, 2), 0.5)), _frozen(np.array([False, True])), np.empty((3, 2)))
