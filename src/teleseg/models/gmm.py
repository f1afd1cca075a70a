"""Gaussian mixture models by EM (eq. 8) and component decoding (eq. 9).

Initialisation by k-means (scikit-learn) or by time slices (component k takes the k-th of K
equal time slices of every demonstration, which gives components in drawing order). The
covariance regularization is the same fixed prior as the HMM's
(:class:`teleseg.models.hmm.CovariancePrior`), so EM increases its objective at every step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .gaussian import log_mvn
from .hmm import (
    CovariancePrior,
    _gaussian_m_step,
    _logsumexp,
    _max_last,
    record_and_stop,
    sample_moments,
    time_sliced_init,
)

INITS = ("kmeans", "time")


@dataclass(frozen=True)
class GMMParams:
    """weights (..., K), means (..., K, D), covs (..., K, D, D)."""

    weights: np.ndarray
    means: np.ndarray
    covs: np.ndarray

    @property
    def n_components(self) -> int:
        return self.means.shape[-2]

    def __getitem__(self, i) -> GMMParams:
        return GMMParams(self.weights[i], self.means[i], self.covs[i])

    def log_joint(self, x: np.ndarray) -> np.ndarray:
        """``log(pi_k N(x | mu_k, Sigma_k))``, shape (..., n_samples, K)."""
        return np.log(self.weights)[..., None, :] + log_mvn(x, self.means, self.covs)


def log_likelihood(params: GMMParams, x: np.ndarray) -> np.ndarray:
    """Eq. (8) per sample: ``log sum_k pi_k N(x | mu_k, Sigma_k)``, shape (..., n_samples)."""
    return _logsumexp(params.log_joint(x), -1)


def responsibilities(params: GMMParams, x: np.ndarray) -> np.ndarray:
    lj = params.log_joint(x)
    return np.exp(lj - _logsumexp(lj, -1)[..., None])


def decode(params: GMMParams, x: np.ndarray) -> np.ndarray:
    """Eq. (9): the component of each sample, ``argmax_k log(pi_k N(x | mu_k, Sigma_k))``."""
    return params.log_joint(x).argmax(-1)


def fit_gmm(x: np.ndarray, n_components: int, weights: np.ndarray | None = None,
            init: str = "time", reg: float = 1e-3, max_iter: int = 100, tol: float = 1e-5,
            seed: int = 0) -> tuple[GMMParams, list[list[float]], np.ndarray]:
    """EM for a batch of M mixtures, each fitted to its own N sequences.

    Parameters
    ----------
    x : array, shape (M, N, T, D)
    weights : array, shape (M, N); 0 marks padding sequences
    init : ``"time"`` (time slices) or ``"kmeans"``

    Returns
    -------
    params : GMMParams with arrays (M, K, ...)
    history : per model, the penalized log-likelihood at each iteration (non-decreasing)
    n_iter : array (M,)
    """
    if init not in INITS:
        raise ValueError(f"init must be one of {INITS}, got {init!r}")
    x = np.asarray(x, dtype=float)
    if x.ndim != 4:
        raise ValueError(f"x must have shape (M, N, T, D), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("x contains NaN or inf")
    M, N, T, D = x.shape
    K = n_components
    w = np.ones((M, N)) if weights is None else np.asarray(weights, dtype=float)
    if (w.sum(1) * T).min() < K:
        raise ValueError(f"{int((w.sum(1) * T).min())} samples cannot fit {K} components")
    prior = CovariancePrior.from_data(x, w, K, reg)
    sw = np.broadcast_to(w[:, :, None], (M, N, T))  # sample weights
    if init == "time":
        means, covs = time_sliced_init(x, w, K, prior)
    else:
        from sklearn.cluster import KMeans

        resp = np.zeros((M, N, T, K))
        for m in range(M):
            real = x[m][w[m] > 0].reshape(-1, D)
            km = KMeans(K, n_init=4, random_state=seed).fit(real)
            resp[m] = np.eye(K)[km.predict(x[m].reshape(-1, D))].reshape(N, T, K)
        means, covs = _gaussian_m_step(x, resp * sw[..., None], prior)
    w_all, mu_all, cov_all = np.full((M, K), 1.0 / K), np.array(means), np.array(covs)
    n_samples = sw.sum((1, 2))
    moments = sample_moments(x)
    active = np.ones(M, dtype=bool)
    n_iter = np.zeros(M, dtype=int)
    history: list[list[float]] = [[] for _ in range(M)]
    for it in range(max_iter + 1):
        idx = np.flatnonzero(active)  # only the models still improving pay for an E-step
        every = len(idx) == M
        sub = GMMParams(w_all[idx], mu_all[idx], cov_all[idx])
        xs, sws = (x, sw) if every else (x[idx], sw[idx])
        n = len(idx)
        lj = sub.log_joint(xs.reshape(n, N * T, D)).reshape(n, N, T, K)
        # the log-sum-exp over components once: its exponentials are the responsibilities'
        top = _max_last(lj)
        top = np.where(np.isfinite(top), top, 0.0)
        e = np.exp(lj - top)
        tot = e @ np.ones((K, 1))
        norm = (np.log(tot) + top)[..., 0]
        sub_prior = CovariancePrior(prior.psi[idx])
        obj = (sws * norm).sum((1, 2)) + sub_prior.log_prior(sub.covs)
        keep = record_and_stop(history, idx, obj, tol * n_samples, active)
        if it == max_iter or not active.any():
            break
        resp = e * (sws[..., None] / tot)
        nk = np.maximum(resp.sum((1, 2)), 1e-10)  # a component that lost every sample keeps
        new_means, new_covs = _gaussian_m_step(  # a tiny weight
            xs, resp, sub_prior, moments, None if every else idx)
        u = idx[keep]
        w_all[u] = (nk / nk.sum(-1, keepdims=True))[keep]
        mu_all[u], cov_all[u] = new_means[keep], new_covs[keep]
        n_iter[u] += 1
    return GMMParams(w_all, mu_all, cov_all), history, n_iter


class GMM:
    """Gaussian mixture with full covariances (estimator around :func:`fit_gmm`).

    Parameters
    ----------
    n_components : int
    init : ``"kmeans"`` or ``"time"`` (time slices; needs sequences of equal length)
    reg : float, covariance regularization relative to the data variance
    max_iter, tol : EM stopping rule (``tol`` in nats per sample)
    random_state : int, for k-means
    """

    def __init__(self, n_components: int = 8, init: str = "time", reg: float = 1e-3,
                 max_iter: int = 100, tol: float = 1e-5, random_state: int = 0):
        self.n_components = n_components
        self.init = init
        self.reg = reg
        self.max_iter = max_iter
        self.tol = tol
        self.random_state = random_state

    def fit(self, X: np.ndarray) -> GMM:
        """``X`` of shape (n_samples, D), or (n_seqs, T, D) (needed for ``init="time"``)."""
        X = np.asarray(X, dtype=float)
        if self.init == "time" and X.ndim != 3:
            raise ValueError("init='time' needs sequences: X of shape (n_seqs, T, D)")
        seqs = X if X.ndim == 3 else X[None]
        params, history, n_iter = fit_gmm(seqs[None], self.n_components, init=self.init,
                                          reg=self.reg, max_iter=self.max_iter, tol=self.tol,
                                          seed=self.random_state)
        self.params_ = params[0]
        self.history_ = history[0]
        self.n_iter_ = int(n_iter[0])
        return self

    @property
    def weights_(self):
        return self.params_.weights

    @property
    def means_(self):
        return self.params_.means

    @property
    def covariances_(self):
        return self.params_.covs

    def predict(self, X) -> np.ndarray:
        return decode(self.params_, np.asarray(X, float))

    def score_samples(self, X) -> np.ndarray:
        return log_likelihood(self.params_, np.asarray(X, float))
