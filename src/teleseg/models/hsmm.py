"""Hidden semi-Markov models with explicit state durations (eq. 12–15).

Representation
--------------
The forward variable is kept over ``(state j, remaining duration r)`` pairs, an array of shape
``(..., K, Dmax)`` whose entry ``[j, r - 1]`` is ``p(z_t = j, the segment of j ends at t + r - 1,
x_1..t)``. One step costs ``O(K·Dmax + K²)``, whatever ``t`` is, which is what the Remote needs
to filter every sample of every letter online. The paper's eq. (12) variable
``α_t,i = p(segment of i ends at t, x_1..t)`` is the ``r = 1`` column.

Generative model: ``z_1 ~ initial_probs``; on entering state ``j`` a duration ``d ~ p_j(d)``,
``d = 1..Dmax``, is drawn; after ``d`` samples the next state is drawn from row ``j`` of the
transition matrix. A left-to-right letter model has zero diagonal except for its last state,
which re-enters itself (the pen rests there until the letter is done). Emissions are Gaussian,
one per state, through the same ``(..., T, K)`` log-likelihood seam as the HMM.

The likelihood of a prefix ``x_1..t`` sums over every path whose last segment is still running
or ends at ``t`` (right-censored), so it is the likelihood of a *partial* demonstration.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..data.features import check_tempo
from .gaussian import log_mvn
from .hmm import (
    CovariancePrior,
    HMMParams,
    baum_welch,
    initial_params,
    viterbi,
)

DURATION_KINDS = ("gaussian", "lognormal")

SHARPEN_MIN_SIGMA = 0.5
"""Floor of a sharpened duration spread, in samples: a Gaussian of spread 0.5 over whole
samples already puts up to 79 % on one duration; much below that it is a single value."""

LOG_FACTOR_CAP = 500.0
"""Largest log emission factor a state gets in one step. A state only needs more when its
predicted probability is below ``exp(-500)``: such a state is kept at (effectively) zero."""


# --------------------------------------------------------------------------------------------
# Duration models
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DurationModel:
    """Parametric state durations, in samples, truncated to ``1..max_duration``.

    ``gaussian``: ``p(d) ∝ N(d; mu, sigma²)``. ``lognormal``: ``p(d) ∝ LogN(d; mu, sigma²)``, with
    ``mu, sigma`` the mean and standard deviation of ``log d``. Arrays of shape (..., K).
    """

    kind: str
    mu: np.ndarray
    sigma: np.ndarray
    max_duration: int

    def __post_init__(self):
        if self.kind not in DURATION_KINDS:
            raise ValueError(f"duration kind must be one of {DURATION_KINDS}, got {self.kind!r}")
        if self.max_duration < 1:
            raise ValueError(f"max_duration must be >= 1, got {self.max_duration}")
        if np.any(~np.isfinite(self.sigma)) or np.any(np.asarray(self.sigma) <= 0):
            raise ValueError("duration sigma must be positive and finite")

    def pmf(self) -> np.ndarray:
        """Probabilities of durations ``1..max_duration``, shape (..., K, max_duration)."""
        d = np.arange(1, self.max_duration + 1, dtype=float)
        mu = np.asarray(self.mu, float)[..., None]
        sg = np.asarray(self.sigma, float)[..., None]
        if self.kind == "gaussian":
            logp = -0.5 * ((d - mu) / sg) ** 2
        else:
            logp = -0.5 * ((np.log(d) - mu) / sg) ** 2 - np.log(d)
        logp -= logp.max(-1, keepdims=True)
        p = np.exp(logp)
        return p / p.sum(-1, keepdims=True)

    def mean(self) -> np.ndarray:
        """Mean duration in samples of the truncated pmf, shape (..., K)."""
        return self.pmf() @ np.arange(1, self.max_duration + 1)

    def untruncated_mean(self) -> np.ndarray:
        """Mean duration of the fitted distribution before truncation to ``1..max_duration``,
        shape (..., K): for the Gaussian the mean of the run lengths it was fitted on. (The
        truncated pmf's :meth:`mean` is larger where a wide spread is cut at 1.)"""
        mu = np.asarray(self.mu, float)
        if self.kind == "gaussian":
            return mu
        return np.exp(mu + 0.5 * np.asarray(self.sigma, float) ** 2)

    def sharpened(self, scale: float, min_sigma: float = SHARPEN_MIN_SIGMA) -> DurationModel:
        """The same model with every spread times ``scale``, floored at ``min_sigma`` samples
        (for the log-normal, at the matching spread of ``log d``).

        Why: the spread of each state's duration is fitted alone, from run lengths whose
        boundaries the segmentation places only roughly; an early boundary makes one state
        short and the next one long. The errors of neighbouring durations cancel in the time
        at which the motion reaches a state, so independent durations with these spreads make
        that time far more uncertain than it is (on 2Dletters its variance is 0.35–0.5 times
        the sum of the states' variances after a few states). The recognizer takes a
        ``scale`` < 1 chosen by cross-validation
        (:func:`teleseg.recognition.calibrate.calibrate_temperature`).
        """
        scale = float(scale)
        if not (np.isfinite(scale) and scale > 0):
            raise ValueError(f"duration scale must be a positive number, got {scale}")
        sg = np.asarray(self.sigma, float) * scale
        if self.kind == "gaussian":
            floor = min_sigma
        else:
            floor = np.log1p(min_sigma / np.exp(np.asarray(self.mu, float)))
        return DurationModel(self.kind, self.mu, np.maximum(sg, floor), self.max_duration)

    def retimed(self, tempo: float, min_sigma: float = SHARPEN_MIN_SIGMA) -> DurationModel:
        """The durations of the same motion drawn ``tempo`` times as fast (1.25: a quarter
        faster, every state a fifth shorter), sampled at the same rate.

        Gaussian: mean and spread divided by ``tempo``; log-normal: ``log tempo`` off the mean
        of ``log d``, its spread unchanged. The spread is floored at ``min_sigma`` samples (for
        the log-normal, at the matching spread of ``log d``), as in :meth:`sharpened`.
        ``max_duration`` stretches with a slower tempo (never shrinks: the longest
        durations of a faster operator still fit).
        """
        tempo = check_tempo(tempo)
        if tempo == 1.0:
            return self
        dmax = max(self.max_duration, int(np.ceil(self.max_duration / tempo)))
        mu = np.asarray(self.mu, float)
        sg = np.asarray(self.sigma, float)
        if self.kind == "gaussian":
            return DurationModel(self.kind, mu / tempo, np.maximum(sg / tempo, min_sigma), dmax)
        mu = mu - np.log(tempo)
        return DurationModel(self.kind, mu, np.maximum(sg, np.log1p(min_sigma / np.exp(mu))),
                             dmax)


def fit_durations(samples: list[np.ndarray], kind: str = "gaussian", max_duration: int = 100,
                  min_sigma: float = 1.0, min_cv: float = 0.1) -> DurationModel:
    """Fit one duration model per state from observed run lengths (samples).

    ``samples[k]`` holds the durations of state ``k`` seen in the training data. The spread is
    floored at ``max(min_sigma, min_cv * mean)`` samples (for the log-normal, at the matching
    spread of ``log d``) so that a state seen with identical durations stays usable.
    """
    mu, sg = [], []
    for k, s in enumerate(samples):
        s = np.asarray(s, dtype=float)
        if s.size == 0:
            raise ValueError(f"state {k}: no duration samples")
        if np.any(s < 1):
            raise ValueError(f"state {k}: durations must be >= 1 sample")
        if kind == "gaussian":
            m = s.mean()
            mu.append(m)
            sg.append(max(s.std(), min_sigma, min_cv * m))
        elif kind == "lognormal":
            ls = np.log(s)
            m = s.mean()
            mu.append(ls.mean())
            floor = np.log1p(max(min_sigma, min_cv * m) / m)
            sg.append(max(ls.std(), floor))
        else:
            raise ValueError(f"duration kind must be one of {DURATION_KINDS}, got {kind!r}")
    return DurationModel(kind, np.array(mu), np.array(sg), int(max_duration))


def run_lengths(states: np.ndarray, n_states: int) -> list[list[int]]:
    """Durations of each state's runs in state sequences ``(..., T)``; censored runs included."""
    out: list[list[int]] = [[] for _ in range(n_states)]
    for seq in np.reshape(states, (-1, np.shape(states)[-1])):
        change = np.flatnonzero(np.diff(seq)) + 1
        starts = np.concatenate([[0], change])
        ends = np.concatenate([change, [len(seq)]])
        for s, e in zip(starts, ends, strict=True):
            out[int(seq[s])].append(int(e - s))
    return out


def semi_markov_transitions(transition_matrix: np.ndarray) -> np.ndarray:
    """HSMM transitions from HMM ones: drop self-loops and renormalize; a state with no way
    out (the last state of a left-to-right model) keeps its self-loop."""
    A = np.array(transition_matrix, dtype=float)
    K = A.shape[-1]
    off = A * (1.0 - np.eye(K))
    rows = off.sum(-1, keepdims=True)
    absorbing = rows[..., 0] <= 1e-12
    out = np.where(rows > 1e-12, off / np.where(rows > 1e-12, rows, 1.0), 0.0)
    eye = np.broadcast_to(np.eye(K), out.shape)
    return np.where(absorbing[..., None], eye, out)


# --------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class HSMMParams:
    """Parameters of one (or a batch of) Gaussian HSMMs.

    Attributes
    ----------
    initial_probs : array, shape (..., K)
    transition_matrix : array, shape (..., K, K)
    means : array, shape (..., K, D)
    covs : array, shape (..., K, D, D)
    duration_pmf : array, shape (..., K, Dmax)
        ``[k, d - 1] = p_k(d)``.
    """

    initial_probs: np.ndarray
    transition_matrix: np.ndarray
    means: np.ndarray
    covs: np.ndarray
    duration_pmf: np.ndarray

    @property
    def n_states(self) -> int:
        return self.means.shape[-2]

    @property
    def max_duration(self) -> int:
        return self.duration_pmf.shape[-1]

    def log_likelihoods(self, x: np.ndarray) -> np.ndarray:
        return log_mvn(x, self.means, self.covs)

    def __getitem__(self, i) -> HSMMParams:
        return HSMMParams(self.initial_probs[i], self.transition_matrix[i], self.means[i],
                          self.covs[i], self.duration_pmf[i])


# --------------------------------------------------------------------------------------------
# Inference core
# --------------------------------------------------------------------------------------------
class HSMMFilterResult(NamedTuple):
    marginal_loglik: np.ndarray
    """(...,) log p(x_1..T) of the (partial) sequence."""
    filtered_probs: np.ndarray
    """(..., T, K) p(z_t | x_1..t), eq. (10) for the HSMM."""
    log_norms: np.ndarray
    """(..., T) log p(x_t | x_1..t-1)."""
    alpha: np.ndarray
    """(..., K, Dmax) normalized forward variable at the last sample."""


class HSMMPosteriorResult(NamedTuple):
    marginal_loglik: np.ndarray
    smoothed_probs: np.ndarray
    """(..., T, K) p(z_t | x_1..T) (Fig. 5 II)."""


def initial_alpha(initial_probs: np.ndarray, duration_pmf: np.ndarray) -> np.ndarray:
    """Prior over (state, remaining duration) at the first sample: ``pi_j p_j(r)``."""
    return initial_probs[..., None] * duration_pmf


def predict(alpha: np.ndarray, transition_matrix: np.ndarray,
            duration_pmf: np.ndarray) -> np.ndarray:
    """One step of the semi-Markov prior: count down, and re-enter where a segment ended.

    ``alpha`` (..., K, Dmax) at t -> prior (..., K, Dmax) at t + 1.
    """
    ended = alpha[..., 0]
    inflow = np.matmul(ended[..., None, :], transition_matrix)[..., 0, :]
    out = inflow[..., None] * duration_pmf
    out[..., :-1] += alpha[..., 1:]
    return out


def condition_on(prior: np.ndarray, log_lik: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Multiply in one sample's state log-likelihoods ``(..., K)`` and renormalize.

    Works per state (``K`` exponentials, not ``K·Dmax``): the shift ``m`` is the largest
    ``log p(z = j) + log_lik_j``, so every used factor is at most ``1 / p(z = j)`` and finite;
    factors of unreachable states are capped, which leaves them at exactly zero.
    """
    state_mass = prior.sum(-1)
    with np.errstate(divide="ignore"):
        lp = np.log(state_mass) + log_lik
    m = lp.max(-1, keepdims=True)
    factor = np.exp(np.minimum(log_lik - m, LOG_FACTOR_CAP))
    post = prior * factor[..., None]
    s = post.sum((-1, -2))
    return post / s[..., None, None], np.log(s) + m[..., 0]


def forward_filter(params: HSMMParams, log_likelihoods: np.ndarray) -> HSMMFilterResult:
    """Forward filtering over a whole (partial) sequence ``(..., T, K)``."""
    T = log_likelihoods.shape[-2]
    A, pmf = params.transition_matrix, params.duration_pmf
    alpha = initial_alpha(params.initial_probs, pmf)
    batch = np.broadcast_shapes(log_likelihoods.shape[:-2], alpha.shape[:-2])
    filtered = np.empty(batch + (T, params.n_states))
    norms = np.empty(batch + (T,))
    for t in range(T):
        if t:
            alpha = predict(alpha, A, pmf)
        alpha, norms[..., t] = condition_on(alpha, log_likelihoods[..., t, :])
        filtered[..., t, :] = alpha.sum(-1)
    return HSMMFilterResult(norms.sum(-1), filtered, norms, alpha)


class OnlineState(NamedTuple):
    """State of the online filter: what the Remote keeps between samples."""

    alpha: np.ndarray
    """(..., K, Dmax) normalized forward variable (``None`` semantics: not started)."""
    loglik: np.ndarray
    """(...,) log p(x_1..t)."""
    t: int
    """Samples seen so far."""


def online_init(params: HSMMParams) -> OnlineState:
    alpha = initial_alpha(params.initial_probs, params.duration_pmf)
    return OnlineState(alpha, np.zeros(alpha.shape[:-2]), 0)


def online_step(params: HSMMParams, state: OnlineState, log_lik: np.ndarray) -> OnlineState:
    """Take one sample's state log-likelihoods ``(..., K)``; constant cost in ``t``."""
    prior = state.alpha if state.t == 0 else predict(state.alpha, params.transition_matrix,
                                                     params.duration_pmf)
    alpha, norm = condition_on(prior, log_lik)
    return OnlineState(alpha, state.loglik + norm, state.t + 1)


class HSMMLogFilterResult(NamedTuple):
    prefix_loglik: np.ndarray
    """(..., T) log p(x_1..t) for every prefix."""
    filtered_probs: np.ndarray
    """(..., T, K) p(z_t | x_1..t)."""
    log_alpha: np.ndarray
    """(..., K, Dmax) log of the normalized forward variable at the last sample."""


def log_forward_filter(params: HSMMParams, log_likelihoods: np.ndarray) -> HSMMLogFilterResult:
    """:func:`forward_filter` with every quantity kept as a logarithm: nothing underflows,
    whatever the durations ask of a path (an operator at half the models' tempo on sharp
    durations: every path's probability is far below the smallest double). Slow (a
    ``logaddexp`` per entry and sample); the oracle of the recognition engine."""
    T = log_likelihoods.shape[-2]
    with np.errstate(divide="ignore"):
        log_a = np.log(params.transition_matrix)
        log_pmf = np.log(params.duration_pmf)
        la = np.log(params.initial_probs)[..., None] + log_pmf
    batch = np.broadcast_shapes(log_likelihoods.shape[:-2], la.shape[:-2])
    prefix = np.empty(batch + (T,))
    filtered = np.empty(batch + (T, params.n_states))
    total = np.zeros(batch)
    with np.errstate(divide="ignore", invalid="ignore"):
        for t in range(T):
            if t:
                ended = la[..., 0]
                inflow = _logsumexp(ended[..., :, None] + log_a, -2)
                new = inflow[..., None] + log_pmf
                new[..., :-1] = np.logaddexp(new[..., :-1], la[..., 1:])
                la = new
            la = la + log_likelihoods[..., t, :, None]
            norm = _logsumexp(_logsumexp(la, -1), -1)
            la = la - norm[..., None, None]
            total = total + norm
            prefix[..., t] = total
            filtered[..., t, :] = np.exp(_logsumexp(la, -1))
    return HSMMLogFilterResult(prefix, filtered, la)


def _logsumexp(a: np.ndarray, axis: int) -> np.ndarray:
    """log Σ exp(a) along ``axis``; -inf where every term is -inf."""
    m = np.max(a, axis=axis, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(divide="ignore"):
        return np.log(np.sum(np.exp(a - m), axis=axis)) + np.squeeze(m, axis)


def forward_backward(params: HSMMParams, log_likelihoods: np.ndarray) -> HSMMPosteriorResult:
    """Smoothed state probabilities p(z_t | x_1..T) (right-censored end)."""
    T = log_likelihoods.shape[-2]
    A, pmf = params.transition_matrix, params.duration_pmf
    alpha = initial_alpha(params.initial_probs, pmf)
    batch = np.broadcast_shapes(log_likelihoods.shape[:-2], alpha.shape[:-2])
    alphas = np.empty(batch + (T,) + pmf.shape[-2:])
    shifts = np.empty(batch + (T, 1))
    norms = np.empty(batch + (T,))
    for t in range(T):
        if t:
            alpha = predict(alpha, A, pmf)
        state_mass = alpha.sum(-1)
        with np.errstate(divide="ignore"):
            m = (np.log(state_mass) + log_likelihoods[..., t, :]).max(-1, keepdims=True)
        shifts[..., t, :] = m
        alpha, norms[..., t] = condition_on(alpha, log_likelihoods[..., t, :])
        alphas[..., t, :, :] = alpha
    # emission factors exactly as condition_on used them, and the step normalizers c_t
    factors = np.exp(np.minimum(log_likelihoods - shifts, LOG_FACTOR_CAP))  # (..., T, K)
    c = np.exp(norms - shifts[..., 0])  # (..., T)
    beta = np.ones(alphas.shape[:-3] + alphas.shape[-2:])
    smoothed = np.empty(batch + (T, params.n_states))
    smoothed[..., T - 1, :] = alphas[..., T - 1, :, :].sum(-1)
    for t in range(T - 2, -1, -1):
        eb = factors[..., t + 1, :, None] * beta  # (..., K, Dmax)
        new = np.empty_like(beta)
        new[..., 1:] = eb[..., :-1]
        enter = (pmf * eb).sum(-1)  # (..., K)
        new[..., 0] = np.matmul(A, enter[..., :, None])[..., 0]
        beta = new / c[..., t + 1, None, None]
        g = (alphas[..., t, :, :] * beta).sum(-1)
        smoothed[..., t, :] = g / g.sum(-1, keepdims=True)
    return HSMMPosteriorResult(norms.sum(-1), smoothed)


def predict_states(params: HSMMParams, alpha: np.ndarray, n_steps: int) -> np.ndarray:
    """State marginals of the next ``n_steps`` samples with no further observation.

    ``alpha`` (..., K, Dmax) is the filtered forward variable at t; returns (..., n_steps, K)
    for t + 1 .. t + n_steps. Its argmax along K is the future state sequence of eq. (14).
    """
    out = np.empty(alpha.shape[:-2] + (n_steps, alpha.shape[-2]))
    for k in range(n_steps):
        alpha = predict(alpha, params.transition_matrix, params.duration_pmf)
        out[..., k, :] = alpha.sum(-1)
    return out


def stepwise_reference(states: np.ndarray, means: np.ndarray,
                       covs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (15): the reference ``N(mu_hat_t, Sigma_hat_t)`` along a state sequence ``(n,)``."""
    return means[states], covs[states]


# --------------------------------------------------------------------------------------------
# Learning
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class HSMMFit:
    """Result of :func:`fit_hsmm` for a batch of M models."""

    params: HSMMParams
    durations: DurationModel
    hmm: HMMParams
    history: list[list[float]]
    n_iter: np.ndarray
    converged: np.ndarray


def fit_hsmm(x: np.ndarray, n_states: int, weights: np.ndarray | None = None, reg: float = 1e-3,
             max_iter: int = 50, tol: float = 1e-4, duration_kind: str = "gaussian",
             max_duration: int | None = None, duration_margin: float = 2.0,
             min_duration_sigma: float = 1.0, min_duration_cv: float = 0.1,
             callback=None) -> HSMMFit:
    """Learn left-to-right HSMMs for M models at once.

    1. Time-sliced initialisation, then Baum–Welch of a left-to-right HMM (emissions and the
       order of states).
    2. Viterbi state sequences of the training sequences; the run length of each state in each
       sequence is a duration sample; a parametric duration model per state is fitted to them.
    3. Self-loops are removed from the transitions (the durations now say how long a state lasts).

    Parameters
    ----------
    x : array, shape (M, N, T, D)
    n_states : int
    weights : array, shape (M, N), 1 for real sequences, 0 for padding
    max_duration : int, optional
        ``Dmax``; default ``ceil(duration_margin * longest observed run)`` over all M models, so
        that a batch shares one ``Dmax`` (the Remote filters all letters in one array).
    """
    x = np.asarray(x, dtype=float)
    M, N, T, D = x.shape
    w = np.ones((M, N)) if weights is None else np.asarray(weights, dtype=float)
    prior = CovariancePrior.from_data(x, w, n_states, reg)
    p0 = initial_params(x, w, n_states, "left-to-right", prior)
    hmm_params, trace = baum_welch(x, p0, w, prior, max_iter=max_iter, tol=tol,
                                   callback=callback)
    states = viterbi(hmm_params.initial_probs[:, None], hmm_params.transition_matrix[:, None],
                     log_mvn(x, hmm_params.means[:, None], hmm_params.covs[:, None]))
    runs = []
    for m in range(M):
        real = states[m][w[m] > 0]
        r = run_lengths(real, n_states)
        for k in range(n_states):
            if not r[k]:  # a state Viterbi skipped: give it the shortest plausible stay
                r[k] = [1]
        runs.append(r)
    longest = max(max(max(rk) for rk in r) for r in runs)
    dmax = int(max_duration or np.ceil(duration_margin * longest))
    models = [fit_durations(r, duration_kind, dmax, min_duration_sigma, min_duration_cv)
              for r in runs]
    dur = DurationModel(duration_kind, np.stack([d.mu for d in models]),
                        np.stack([d.sigma for d in models]), dmax)
    params = HSMMParams(np.array(hmm_params.initial_probs),
                        semi_markov_transitions(hmm_params.transition_matrix),
                        hmm_params.means, hmm_params.covs, dur.pmf())
    return HSMMFit(params, dur, hmm_params, trace.history, trace.n_iter, trace.converged)
