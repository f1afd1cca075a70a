"""Hidden Markov models with Gaussian emissions: pure inference functions and Baum–Welch.

Inference (eq. 10–11) is written, as in dynamax, as functions of
``(initial_probs, transition_matrix, log_likelihoods)`` that return small NamedTuples; they know
nothing of letters, files or clocks. Every array may carry leading batch axes (one model per
letter, one sequence per demonstration) that broadcast, so the Cloud trains all 26 letters in one
pass and the Remote filters all 26 at once.

All recursions run on log-probabilities shifted by their running maximum, so an observation far
from every reachable state (a wrong letter's model, a noisy sample) neither underflows nor yields
NaN: the result is a very small but exact log-likelihood.

Shapes: ``K`` states, ``T`` samples, ``D`` features, ``...`` batch axes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .gaussian import log_mvn, precision_cholesky

TOPOLOGIES = ("left-to-right", "ergodic")


# --------------------------------------------------------------------------------------------
# Inference core
# --------------------------------------------------------------------------------------------
class FilterResult(NamedTuple):
    marginal_loglik: np.ndarray
    """(...,) log p(x_1..T)."""
    filtered_probs: np.ndarray
    """(..., T, K) p(z_t | x_1..t), eq. (10)."""
    log_norms: np.ndarray
    """(..., T) log p(x_t | x_1..t-1); their cumulative sum is the prefix log-likelihood."""


class PosteriorResult(NamedTuple):
    marginal_loglik: np.ndarray
    """(...,) log p(x_1..T)."""
    smoothed_probs: np.ndarray
    """(..., T, K) p(z_t | x_1..T)."""
    transition_counts: np.ndarray
    """(..., K, K) sum_t p(z_t = i, z_t+1 = j | x_1..T)."""


def predict(probs: np.ndarray, transition_matrix: np.ndarray) -> np.ndarray:
    """Push state probabilities ``(..., K)`` one step through the transitions."""
    A = transition_matrix
    if probs.ndim >= 2 and A.ndim == probs.ndim + 1 and A.shape[-3] == 1:
        # one matrix shared by a row of sequences: (..., N, K) @ (..., K, K), one BLAS call
        return np.matmul(probs, A[..., 0, :, :])
    return np.matmul(probs[..., None, :], A)[..., 0, :]


def condition_on(probs: np.ndarray, log_lik: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Multiply in one sample's likelihood and renormalize.

    Parameters
    ----------
    probs : array, shape (..., K)
        Predicted state probabilities p(z_t | x_1..t-1).
    log_lik : array, shape (..., K)
        log p(x_t | z_t = k).

    Returns
    -------
    filtered : array, shape (..., K)
        p(z_t | x_1..t).
    log_norm : array, shape (...)
        log p(x_t | x_1..t-1).
    """
    with np.errstate(divide="ignore"):
        lp = np.log(probs) + log_lik
    m = lp.max(-1, keepdims=True)
    p = np.exp(lp - m)
    s = p.sum(-1, keepdims=True)
    return p / s, (np.log(s) + m)[..., 0]


BANDED_MAX_DIAGONALS = 3
"""Transition matrices with at most this many non-zero diagonals (a left-to-right model has
two) take the banded recursions (:func:`_banded_diagonals`)."""


def _banded_diagonals(transition_matrix: np.ndarray) -> list | None:
    """The non-zero diagonals ``(offset o, A[..., i, i + o])`` of a batch of transition
    matrices, or None when there are more than :data:`BANDED_MAX_DIAGONALS`.

    Why: one step of a recursion is a small matrix product per model, ``(N, K) @ (K, K)``, whose
    cost is mostly the call; over a banded matrix it is instead a few elementwise products of
    the diagonals with shifted probabilities, and with the batch as the last axis (probabilities
    ``(K, P)`` for ``P`` sequences) these are long contiguous loops. The same terms as the
    matrix product without its exact zeros: the same numbers up to the rounding of the sum.
    """
    A = np.asarray(transition_matrix)
    K = A.shape[-1]
    diags = []
    for o in range(1 - K, K):
        d = np.diagonal(A, o, -2, -1)
        if np.any(d != 0):
            diags.append((o, d))
            if len(diags) > BANDED_MAX_DIAGONALS:
                return None
    return diags


def _band_step(q: np.ndarray, diags: list, out: np.ndarray) -> np.ndarray:
    """``q @ A`` into ``out`` for probabilities ``q`` (K, P), ``A`` given by its diagonals:
    offset o and ``A[i, i + o]`` of shape (K - |o|, P) (a caller may have multiplied a factor
    of the target state ``i + o`` into them)."""
    K = q.shape[0]
    main = [d for o, d in diags if o == 0]
    if main:
        np.multiply(q, main[0], out=out)
    else:
        out[...] = 0.0
    for o, d in diags:  # A[i, i + o] carries q[i] to i + o
        if o > 0:
            out[o:] += q[:K - o] * d
        elif o < 0:
            out[:K + o] += q[-o:] * d
    return out


class _Banded(NamedTuple):
    """The scaled forward pass in the banded layout: axes (T, K, P), batch last."""

    alpha: np.ndarray  # (T, K, P)
    c: np.ndarray  # (T, P)
    B: np.ndarray  # (T, K, P)
    diags: list  # offset, (K - |o|, P)
    batch: tuple


def _banded_forward(initial_probs, transition_matrix, log_likelihoods,
                    diags) -> tuple[_Banded, np.ndarray] | None:
    """:func:`_scaled_forward` over the banded matrix of ``diags``
    (:func:`_banded_diagonals`): the pass and the emissions' shift ``(..., T, 1)``, or None on
    underflow."""
    T, K = log_likelihoods.shape[-2:]
    batch = np.broadcast_shapes(log_likelihoods.shape[:-2], np.shape(initial_probs)[:-1],
                                np.shape(transition_matrix)[:-2])
    P = int(np.prod(batch))

    def lay(a, tail):  # (..., *tail) -> (*tail, P)
        a = np.broadcast_to(a, batch + tail).reshape((P,) + tail)
        return np.ascontiguousarray(np.moveaxis(a, 0, -1))

    shift = _max_last(log_likelihoods)
    B = lay(np.exp(log_likelihoods - shift), (T, K))
    d = [(o, lay(v, (K - abs(o),))) for o, v in diags]
    alpha = np.empty((T, K, P))
    c = np.empty((T, P))
    # the diagonals times the emission factors of the states they lead to, for every sample
    db = [(o, v[None] * (B[:, o:] if o >= 0 else B[:, :K + o])) for o, v in d]
    ones = np.ones(K)
    q = np.multiply(lay(initial_probs, (K,)), B[0], out=alpha[0])
    with np.errstate(divide="ignore", invalid="ignore"):
        for t in range(T):
            if t:
                q = _band_step(q, [(o, v[t]) for o, v in db], alpha[t])
            np.dot(ones, q, out=c[t])
            q /= c[t]
    if not np.all(c > 0) or not np.all(np.isfinite(c)):
        return None
    return _Banded(alpha, c, B, d, batch), shift


def _unlay(a: np.ndarray, batch: tuple) -> np.ndarray:
    """(*tail, P) -> (..., *tail), contiguous."""
    return np.ascontiguousarray(np.moveaxis(a, -1, 0)).reshape(batch + a.shape[:-1])


def _scaled_forward(initial_probs, transition_matrix, log_likelihoods):
    """Textbook scaled forward pass: fast, but gives up (returns None) on underflow.

    Emission factors ``B_t = exp(ll_t - max_k ll_t)`` are taken once for all samples; if every
    reachable state's factor underflows at some ``t`` (a sample ~750 nats less likely under the
    reachable states than under an unreachable one), the caller falls back to log space.
    """
    shift = log_likelihoods.max(-1, keepdims=True)
    B = np.exp(log_likelihoods - shift)
    T = B.shape[-2]
    shape = np.broadcast_shapes(B.shape, np.shape(initial_probs)[:-1] + (1, 1))
    alpha = np.empty(shape)
    c = np.empty(shape[:-1] + (1,))
    ones = np.ones((shape[-1], 1))
    q = initial_probs * B[..., 0, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        for t in range(T):
            if t:
                q = predict(q, transition_matrix) * B[..., t, :]
            s = q @ ones
            q = q / s
            alpha[..., t, :] = q
            c[..., t, :] = s
    if not np.all(c > 0) or not np.all(np.isfinite(c)):
        return None
    log_norms = np.log(c[..., 0]) + shift[..., 0]
    return alpha, c, B, log_norms


def _filter_log_space(initial_probs, transition_matrix, log_likelihoods) -> FilterResult:
    T = log_likelihoods.shape[-2]
    filtered = np.empty(np.broadcast_shapes(log_likelihoods.shape,
                                            np.shape(initial_probs)[:-1] + (1, 1)))
    norms = np.empty(filtered.shape[:-1])
    probs = np.broadcast_to(initial_probs, filtered.shape[:-2] + filtered.shape[-1:])
    for t in range(T):
        if t:
            probs = predict(probs, transition_matrix)
        probs, norms[..., t] = condition_on(probs, log_likelihoods[..., t, :])
        filtered[..., t, :] = probs
    return FilterResult(norms.sum(-1), filtered, norms)


def forward_filter(initial_probs: np.ndarray, transition_matrix: np.ndarray,
                   log_likelihoods: np.ndarray) -> FilterResult:
    """Forward filtering (eq. 10–11) over a whole sequence.

    The same numbers as repeated :func:`predict` / :func:`condition_on`; computed with the
    scaled recursion where it does not underflow, else in log space.
    """
    diags = _banded_diagonals(transition_matrix)
    if diags is not None:
        fast = _banded_forward(initial_probs, transition_matrix, log_likelihoods, diags)
        if fast is None:
            return _filter_log_space(initial_probs, transition_matrix, log_likelihoods)
        band, shift = fast
        log_norms = _unlay(np.log(band.c), band.batch) + shift[..., 0]
        return FilterResult(log_norms.sum(-1), _unlay(band.alpha, band.batch), log_norms)
    fast = _scaled_forward(initial_probs, transition_matrix, log_likelihoods)
    if fast is None:
        return _filter_log_space(initial_probs, transition_matrix, log_likelihoods)
    alpha, _, _, log_norms = fast
    return FilterResult(log_norms.sum(-1), alpha, log_norms)


def _log_forward(initial_probs, transition_matrix, log_likelihoods):
    """Unnormalized log alpha, shape (..., T, K), via max-shifted products."""
    T = log_likelihoods.shape[-2]
    shape = np.broadcast_shapes(log_likelihoods.shape, np.shape(initial_probs)[:-1] + (1, 1))
    la = np.empty(shape)
    with np.errstate(divide="ignore"):
        la[..., 0, :] = np.log(initial_probs) + log_likelihoods[..., 0, :]
        for t in range(1, T):
            prev = la[..., t - 1, :]
            m = prev.max(-1, keepdims=True)
            q = predict(np.exp(prev - m), transition_matrix)
            la[..., t, :] = np.log(q) + m + log_likelihoods[..., t, :]
    return la


def _log_backward(transition_matrix, log_likelihoods, shape):
    T = shape[-2]
    lb = np.zeros(shape)
    at = np.swapaxes(transition_matrix, -1, -2)
    with np.errstate(divide="ignore"):
        for t in range(T - 2, -1, -1):
            v = log_likelihoods[..., t + 1, :] + lb[..., t + 1, :]
            m = v.max(-1, keepdims=True)
            lb[..., t, :] = np.log(predict(np.exp(v - m), at)) + m
    return lb


def _max_last(a: np.ndarray) -> np.ndarray:
    """``a.max(-1, keepdims=True)``, as running maxima of the last axis' slices: the same
    numbers, about three times faster on a short last axis (K states) than the reduction."""
    m = np.maximum(a[..., 0], a[..., 1]) if a.shape[-1] > 1 else a[..., 0].copy()
    for k in range(2, a.shape[-1]):
        np.maximum(m, a[..., k], out=m)
    return m[..., None]


def _logsumexp(a, axis):
    m = np.max(a, axis=axis, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    return (np.log(np.sum(np.exp(a - m), axis=axis, keepdims=True)) + m).squeeze(axis)


def _forward_backward_log_space(initial_probs, transition_matrix, log_likelihoods):
    la = _log_forward(initial_probs, transition_matrix, log_likelihoods)
    lb = _log_backward(transition_matrix, log_likelihoods, la.shape)
    loglik = _logsumexp(la[..., -1, :], -1)
    gamma = np.exp(la + lb - loglik[..., None, None])
    # xi_t(i, j) = alpha_t(i) A_ij b_j(x_t+1) beta_t+1(j) / p(x); shifted per t for stability
    a = la[..., :-1, :]
    w = log_likelihoods[..., 1:, :] + lb[..., 1:, :]
    am = a.max(-1, keepdims=True)
    wm = w.max(-1, keepdims=True)
    am = np.where(np.isfinite(am), am, 0.0)
    wm = np.where(np.isfinite(wm), wm, 0.0)
    scale = np.exp(am + wm - loglik[..., None, None])  # (..., T-1, 1)
    counts = np.matmul(np.swapaxes(np.exp(a - am) * scale, -1, -2), np.exp(w - wm))
    return PosteriorResult(loglik, gamma, counts * transition_matrix)


def _banded_backward(band: _Banded, shift, transition_matrix) -> PosteriorResult:
    """The backward pass of :func:`forward_backward` in the banded layout."""
    alpha, c, B, diags, batch = band
    T = alpha.shape[0]
    back = [(-o, d) for o, d in diags]  # A.T's diagonals: A[i, i + o] is A.T[i + o, i]
    beta = np.empty_like(alpha)
    beta[T - 1] = 1.0
    # w_t = B_t / c_t * beta_t, the factor both beta and the transition counts need
    w = B / c[:, None, :]
    for t in range(T - 2, -1, -1):
        w[t] *= _band_step(w[t + 1], back, beta[t])
    gamma = _unlay(alpha * beta, batch)
    # counts_ij = sum_t alpha_t(i) w_t+1(j) on the band only (A_ij is 0 elsewhere)
    K, P = alpha.shape[1:]
    counts = np.zeros((P, K, K))
    for o, _ in diags:
        lo, hi = max(0, -o), K - max(0, o)  # rows i of the diagonal, columns i + o
        i = np.arange(lo, hi)
        counts[:, i, i + o] = np.einsum("tkp,tkp->pk", alpha[:-1, lo:hi], w[1:, lo + o:hi + o])
    counts = counts.reshape(batch + (K, K))
    log_norms = _unlay(np.log(c), batch) + shift[..., 0]
    return PosteriorResult(log_norms.sum(-1), gamma, counts * transition_matrix)


def forward_backward(initial_probs: np.ndarray, transition_matrix: np.ndarray,
                     log_likelihoods: np.ndarray) -> PosteriorResult:
    """Smoothed state posteriors and expected transition counts (the E-step).

    Scaled recursions (alpha_hat, beta_hat with the forward normalizers c_t) where they do not
    underflow, else the same quantities in log space.
    """
    diags = _banded_diagonals(transition_matrix)
    if diags is not None:
        fast = _banded_forward(initial_probs, transition_matrix, log_likelihoods, diags)
        if fast is None:
            return _forward_backward_log_space(initial_probs, transition_matrix,
                                               log_likelihoods)
        return _banded_backward(*fast, transition_matrix)
    fast = _scaled_forward(initial_probs, transition_matrix, log_likelihoods)
    if fast is None:
        return _forward_backward_log_space(initial_probs, transition_matrix, log_likelihoods)
    alpha, c, B, log_norms = fast
    T = alpha.shape[-2]
    at = np.swapaxes(transition_matrix, -1, -2)
    beta = np.empty_like(alpha)
    beta[..., T - 1, :] = 1.0
    # w_t = B_t * beta_t / c_t, the factor both beta and the transition counts need
    w = np.empty_like(alpha)
    w[..., T - 1, :] = B[..., T - 1, :] / c[..., T - 1, :]
    for t in range(T - 2, -1, -1):
        beta[..., t, :] = predict(w[..., t + 1, :], at)
        w[..., t, :] = B[..., t, :] * beta[..., t, :] / c[..., t, :]
    gamma = alpha * beta
    counts = np.matmul(np.swapaxes(alpha[..., :-1, :], -1, -2), w[..., 1:, :])
    return PosteriorResult(log_norms.sum(-1), gamma, counts * transition_matrix)


def viterbi(initial_probs: np.ndarray, transition_matrix: np.ndarray,
            log_likelihoods: np.ndarray) -> np.ndarray:
    """Most likely state sequence, shape (..., T), int."""
    T = log_likelihoods.shape[-2]
    with np.errstate(divide="ignore"):
        log_a = np.log(transition_matrix)
        delta = np.log(initial_probs) + log_likelihoods[..., 0, :]
    shape = np.broadcast_shapes(log_likelihoods.shape, np.shape(initial_probs)[:-1] + (1, 1))
    back = np.zeros(shape, dtype=np.intp)
    delta = np.broadcast_to(delta, shape[:-2] + shape[-1:])
    for t in range(1, T):
        scores = delta[..., :, None] + log_a  # (..., i, j)
        back[..., t, :] = scores.argmax(-2)
        delta = np.take_along_axis(scores, back[..., t, None, :], -2)[..., 0, :]
        delta = delta + log_likelihoods[..., t, :]
    states = np.empty(shape[:-1], dtype=np.intp)
    states[..., -1] = delta.argmax(-1)
    for t in range(T - 1, 0, -1):
        states[..., t - 1] = np.take_along_axis(back[..., t, :], states[..., t, None], -1)[..., 0]
    return states


# --------------------------------------------------------------------------------------------
# Parameters, initialisation, Baum–Welch
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class HMMParams:
    """Parameters of one (or a batch of) Gaussian HMMs.

    Attributes
    ----------
    initial_probs : array, shape (..., K)
    transition_matrix : array, shape (..., K, K), rows sum to 1
    means : array, shape (..., K, D)
    covs : array, shape (..., K, D, D)
    """

    initial_probs: np.ndarray
    transition_matrix: np.ndarray
    means: np.ndarray
    covs: np.ndarray

    @property
    def n_states(self) -> int:
        return self.means.shape[-2]

    def log_likelihoods(self, x: np.ndarray) -> np.ndarray:
        """Emission log-densities, shape (..., T, K), for ``x`` of shape (..., T, D)."""
        return log_mvn(x, self.means, self.covs)

    def __getitem__(self, i) -> HMMParams:
        return HMMParams(self.initial_probs[i], self.transition_matrix[i], self.means[i],
                         self.covs[i])


def topology_matrix(n_states: int, topology: str, self_prob: float | None = None) -> np.ndarray:
    """An initial transition matrix; its zeros are kept by Baum–Welch.

    ``left-to-right``: each state stays or moves to the next one; the last is absorbing.
    ``ergodic``: every transition allowed.
    """
    K = n_states
    if topology == "left-to-right":
        p = 1.0 - 1.0 / max(K, 2) if self_prob is None else self_prob
        A = np.eye(K) * p + np.eye(K, k=1) * (1.0 - p)
        A[-1, -1] = 1.0
        return A
    if topology == "ergodic":
        p = 0.5 if self_prob is None else self_prob
        off = (1.0 - p) / max(K - 1, 1)
        return np.full((K, K), off) + np.eye(K) * (p - off)
    raise ValueError(f"topology must be one of {TOPOLOGIES}, got {topology!r}")


def initial_probs_for(n_states: int, topology: str) -> np.ndarray:
    if topology == "left-to-right":
        pi = np.zeros(n_states)
        pi[0] = 1.0
        return pi
    return np.full(n_states, 1.0 / n_states)


@dataclass(frozen=True)
class CovariancePrior:
    """Regularization as a fixed prior, so that EM stays exact and monotone.

    The M-step sets ``cov_k = (S_k + psi) / N_k`` with ``S_k`` the weighted scatter of state k:
    the exact maximizer of ``Q - 0.5 * sum_k tr(psi inv(cov_k))``. ``psi`` is
    ``reg * diag(var(X)) * N / K``, so a state that holds its share of the ``N`` training samples
    gets about ``reg`` times the data variance added to its covariance.
    """

    psi: np.ndarray  # (..., D, D)

    @classmethod
    def from_data(cls, x: np.ndarray, weights: np.ndarray, n_states: int, reg: float):
        """``x`` (M, N, T, D), ``weights`` (M, N) -> prior per model (M, D, D)."""
        w = weights[..., None, None] * np.ones(x.shape[:-1] + (1,))
        tot = w.sum((1, 2))
        mean = (w * x).sum((1, 2)) / tot
        var = (w * (x - mean[:, None, None]) ** 2).sum((1, 2)) / tot
        var = np.maximum(var, 1e-12)
        scale = reg * tot / n_states
        return cls(np.eye(x.shape[-1]) * (var * scale)[:, :, None])

    def log_prior(self, covs: np.ndarray) -> np.ndarray:
        """``-0.5 * sum_k tr(psi inv(cov_k))`` per model, shape (M,)."""
        inv = np.linalg.inv(covs)
        return -0.5 * np.einsum("mde,mked->m", self.psi, inv)


def time_sliced_init(x: np.ndarray, weights: np.ndarray, n_states: int,
                     prior: CovariancePrior) -> tuple[np.ndarray, np.ndarray]:
    """Means and covariances from K equal time slices of every sequence (pbdlib's ``kbins``).

    ``x`` (M, N, T, D) -> means (M, K, D), covs (M, K, D, D).
    """
    M, N, T, D = x.shape
    if T < n_states:
        raise ValueError(f"{T} samples per sequence cannot be split into {n_states} states")
    edges = np.linspace(0, T, n_states + 1).round().astype(int)
    resp = np.zeros((T, n_states))
    for k in range(n_states):
        resp[edges[k]:edges[k + 1], k] = 1.0
    gamma = weights[:, :, None, None] * resp  # (M, N, T, K)
    return _gaussian_m_step(x, gamma, prior)


class SampleMoments(NamedTuple):
    """What the Gaussian M-step needs of the samples, whatever the responsibilities: computed
    once per EM (:func:`sample_moments`), not at every iteration."""

    center: np.ndarray
    """(M, 1, D) mean sample of each model's batch (the shift of a well-conditioned scatter)."""
    features: np.ndarray
    """(M, N*T, 1 + D + D*D): per sample ``1``, ``x - center`` and its outer product, so that
    one matrix product with the responsibilities gives counts, sums and second moments."""


def sample_moments(x: np.ndarray) -> SampleMoments:
    """``x`` (M, N, T, D) -> :class:`SampleMoments`."""
    M, N, T, D = x.shape
    center = x.reshape(M, -1, D).mean(1)[:, None, :]
    xf = x.reshape(M, N * T, D) - center
    feats = np.empty((M, N * T, 1 + D + D * D))
    feats[..., 0] = 1.0
    feats[..., 1:1 + D] = xf
    feats[..., 1 + D:] = (xf[..., :, None] * xf[..., None, :]).reshape(M, N * T, D * D)
    return SampleMoments(center, feats)


def _gaussian_m_step(x, gamma, prior: CovariancePrior, moments: SampleMoments | None = None,
                     models: np.ndarray | None = None):
    """Weighted means and prior-regularized covariances. x (M,N,T,D), gamma (M,N,T,K);
    ``moments``: ``sample_moments`` of the whole batch, when the caller keeps them across
    iterations, and ``models``: the batch's model of each of the M rows (default: all, in
    order; the features are not copied for a subset)."""
    M, N, T, D = x.shape
    K = gamma.shape[-1]
    center, feats = sample_moments(x) if moments is None else moments
    gt = np.swapaxes(gamma.reshape(M, N * T, K), 1, 2)
    # counts, sums and second moments about the center in one product: (M, K, 1 + D + D*D)
    if models is None:
        stats = np.matmul(gt, feats)
    else:
        center = center[models]
        stats = np.stack([gt[j] @ feats[m] for j, m in enumerate(models)])
    nk = stats[..., 0]  # (M, K)
    nk_safe = np.maximum(nk, 1e-10)
    mean_c = stats[..., 1:1 + D] / nk_safe[..., None]  # (M, K, D)
    second = stats[..., 1 + D:].reshape(M, K, D, D)
    scatter = second - nk[..., None, None] * mean_c[..., :, None] * mean_c[..., None, :]
    means = mean_c + center
    covs = (scatter + prior.psi[:, None]) / nk_safe[..., None, None]
    covs = 0.5 * (covs + np.swapaxes(covs, -1, -2))
    return means, covs


@dataclass
class EMTrace:
    """What Baum–Welch did, per model."""

    history: list[list[float]] = field(default_factory=list)
    """Per model, the penalized log-likelihood (log p(X) + log prior) at each iteration."""
    n_iter: np.ndarray | None = None
    converged: np.ndarray | None = None


def record_and_stop(history: list[list[float]], idx: np.ndarray, obj: np.ndarray,
                    min_gain: np.ndarray, active: np.ndarray) -> np.ndarray:
    """The batched EMs' stopping rule: append the objective ``obj[j]`` of each model
    ``idx[j]`` still iterating to its ``history``; a model whose last gain is below
    ``min_gain[m]`` is done (``active[m] = False``). Returns the mask over ``idx`` of the
    models whose M-step is kept."""
    keep = np.ones(len(idx), dtype=bool)
    for j, m in enumerate(idx):
        h = history[m]
        h.append(float(obj[j]))
        if len(h) > 1 and h[-1] - h[-2] < min_gain[m]:
            active[m] = False
            keep[j] = False
    return keep


def initial_params(x: np.ndarray, weights: np.ndarray, n_states: int, topology: str,
                   prior: CovariancePrior) -> HMMParams:
    """The EM start for every model of a batch ``x`` (M, N, T, D): the topology's initial and
    transition probabilities, and means and covariances from :func:`time_sliced_init`."""
    M = x.shape[0]
    mu, cov = time_sliced_init(x, weights, n_states, prior)
    return HMMParams(np.broadcast_to(initial_probs_for(n_states, topology), (M, n_states)),
                     np.broadcast_to(topology_matrix(n_states, topology),
                                     (M, n_states, n_states)), mu, cov)


def baum_welch(x: np.ndarray, params: HMMParams, weights: np.ndarray | None = None,
               prior: CovariancePrior | None = None, reg: float = 1e-3, max_iter: int = 50,
               tol: float = 1e-4, callback=None) -> tuple[HMMParams, EMTrace]:
    """Baum–Welch for a batch of M independent HMMs, each with N equal-length sequences.

    Parameters
    ----------
    x : array, shape (M, N, T, D)
    params : HMMParams with arrays of shape (M, K, ...)
    weights : array, shape (M, N), optional
        1 for a real sequence, 0 for padding (models with fewer sequences than N).
    prior : CovariancePrior, optional; default built from the data with ``reg``
    max_iter : int
    tol : float
        A model stops when its penalized log-likelihood per sample rises by less than ``tol``.
    callback : callable(iteration, objective (M,)), optional (progress bars)

    Returns
    -------
    params : HMMParams, fitted
    trace : EMTrace

    Zero transitions of ``params.transition_matrix`` stay zero (a left-to-right model stays
    left-to-right; cf. hmmlearn#77).
    """
    x = np.asarray(x, dtype=float)
    M, N, T, D = x.shape
    K = params.n_states
    weights = np.ones((M, N)) if weights is None else np.asarray(weights, dtype=float)
    if prior is None:
        prior = CovariancePrior.from_data(x, weights, K, reg)
    allowed = params.transition_matrix > 0
    pi, A, mu, cov = (np.array(a, dtype=float) for a in
                      (params.initial_probs, params.transition_matrix, params.means, params.covs))
    n_samples = weights.sum(1) * T
    active = np.ones(M, dtype=bool)
    n_iter = np.zeros(M, dtype=int)
    history: list[list[float]] = [[] for _ in range(M)]
    objective = np.full(M, np.nan)
    moments = sample_moments(x)
    for it in range(max_iter + 1):
        # only the models that are still improving pay for an E-step
        idx = np.flatnonzero(active)
        every = len(idx) == M
        xs, ws = (x, weights) if every else (x[idx], weights[idx])
        ll = log_mvn(xs, mu[idx, None],
                     factors=tuple(f[:, None] for f in precision_cholesky(cov[idx])))
        post = forward_backward(pi[idx, None], A[idx, None], ll)
        sub_prior = CovariancePrior(prior.psi[idx])
        obj = (ws * post.marginal_loglik).sum(1) + sub_prior.log_prior(cov[idx])
        objective[idx] = obj
        keep = record_and_stop(history, idx, obj, tol * n_samples, active)
        if callback is not None:
            callback(it, objective)
        if it == max_iter or not active.any():
            break
        gamma = post.smoothed_probs * ws[:, :, None, None]
        counts = (post.transition_counts * ws[:, :, None, None]).sum(1)
        new_pi = gamma[:, :, 0].sum(1)
        new_pi /= new_pi.sum(-1, keepdims=True)
        counts = np.where(allowed[idx], counts, 0.0)
        rows = counts.sum(-1, keepdims=True)
        new_A = np.where(rows > 0, counts / np.where(rows > 0, rows, 1.0), A[idx])
        new_mu, new_cov = _gaussian_m_step(xs, gamma, sub_prior, moments,
                                           None if every else idx)
        unvisited = gamma.sum((1, 2)) < 1e-10  # keep an unvisited state as it was
        new_mu = np.where(unvisited[..., None], mu[idx], new_mu)
        new_cov = np.where(unvisited[..., None, None], cov[idx], new_cov)
        u = idx[keep]
        pi[u], A[u], mu[u], cov[u] = new_pi[keep], new_A[keep], new_mu[keep], new_cov[keep]
        n_iter[u] += 1
    trace = EMTrace(history, n_iter, ~active)
    return HMMParams(pi, A, mu, cov), trace


# --------------------------------------------------------------------------------------------
# Estimator (hmmlearn / scikit-learn conventions)
# --------------------------------------------------------------------------------------------
def split_sequences(X: np.ndarray, lengths=None) -> list[np.ndarray]:
    X = np.asarray(X, dtype=float)
    if X.ndim == 3:
        return list(X)
    if X.ndim != 2:
        raise ValueError(f"X must have shape (n_samples, n_features), got {X.shape}")
    if lengths is None:
        return [X]
    lengths = np.asarray(lengths, dtype=int)
    if lengths.sum() != len(X) or np.any(lengths < 1):
        raise ValueError(f"lengths sum to {lengths.sum()}, X has {len(X)} samples")
    return np.split(X, np.cumsum(lengths)[:-1])


def stack_equal(seqs: list[np.ndarray]) -> np.ndarray:
    lens = {len(s) for s in seqs}
    if len(lens) != 1:
        raise ValueError(f"training sequences must have equal lengths (resample them first), "
                         f"got {sorted(lens)}")
    return np.stack(seqs)


class GaussianHMM:
    """Gaussian HMM with full covariances, fitted by Baum–Welch.

    Parameters
    ----------
    n_states : int
    topology : ``"left-to-right"`` or ``"ergodic"``
    reg : float
        Covariance regularization, relative to the data variance (see :class:`CovariancePrior`).
    max_iter, tol : EM stopping rule (``tol`` in nats per training sample)
    """

    def __init__(self, n_states: int = 8, topology: str = "left-to-right", reg: float = 1e-3,
                 max_iter: int = 50, tol: float = 1e-4):
        self.n_states = n_states
        self.topology = topology
        self.reg = reg
        self.max_iter = max_iter
        self.tol = tol

    def fit(self, X, lengths=None) -> GaussianHMM:
        x = stack_equal(split_sequences(X, lengths))[None]
        w = np.ones(x.shape[:2])
        prior = CovariancePrior.from_data(x, w, self.n_states, self.reg)
        p0 = initial_params(x, w, self.n_states, self.topology, prior)
        params, trace = baum_welch(x, p0, w, prior, max_iter=self.max_iter, tol=self.tol)
        self.params_ = params[0]
        self.history_ = trace.history[0]
        self.n_iter_ = int(trace.n_iter[0])
        self.converged_ = bool(trace.converged[0])
        return self

    @property
    def startprob_(self):
        return self.params_.initial_probs

    @property
    def transmat_(self):
        return self.params_.transition_matrix

    @property
    def means_(self):
        return self.params_.means

    @property
    def covars_(self):
        return self.params_.covs

    def score(self, X, lengths=None) -> float:
        p = self.params_
        return float(sum(forward_filter(p.initial_probs, p.transition_matrix,
                                        p.log_likelihoods(s)).marginal_loglik
                         for s in split_sequences(X, lengths)))

    def predict_proba(self, X) -> np.ndarray:
        p = self.params_
        return forward_backward(p.initial_probs, p.transition_matrix,
                                p.log_likelihoods(np.asarray(X, float))).smoothed_probs

    def filter(self, X) -> FilterResult:
        p = self.params_
        return forward_filter(p.initial_probs, p.transition_matrix,
                              p.log_likelihoods(np.asarray(X, float)))

    def predict(self, X) -> np.ndarray:
        p = self.params_
        ll = p.log_likelihoods(np.asarray(X, float))
        return viterbi(p.initial_probs, p.transition_matrix, ll)
