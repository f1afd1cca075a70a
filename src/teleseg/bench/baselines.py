"""The hmmlearn baseline the benchmarks compare with, set up one way for all of them."""

from __future__ import annotations

import numpy as np


def fit_hmmlearn(xm: np.ndarray, n_states: int, reg: float, n_iter: int, tol_per_sample: float,
                 implementation: str = "log", init: str = "teleseg"):
    """One left-to-right ``hmmlearn.hmm.GaussianHMM`` (full covariances) on demonstrations
    ``xm`` (N, T, D), with teleseg's covariance prior as ``covars_prior`` (``covars_weight=1``)
    and, for ``init="teleseg"``, teleseg's time-sliced start (``"mc"``: hmmlearn's own k-means
    start of means and covariances). ``tol_per_sample`` is in nats per sample, as teleseg's."""
    import hmmlearn.hmm

    from ..models import hmm as hmm_mod

    N, T, D = xm.shape
    w = np.ones((1, N))
    prior = hmm_mod.CovariancePrior.from_data(xm[None], w, n_states, reg)
    model = hmmlearn.hmm.GaussianHMM(
        n_components=n_states, covariance_type="full", n_iter=n_iter,
        tol=tol_per_sample * N * T, params="stmc",
        init_params="" if init == "teleseg" else "mc", covars_prior=prior.psi[0],
        covars_weight=1, implementation=implementation, random_state=0)
    model.startprob_ = hmm_mod.initial_probs_for(n_states, "left-to-right")
    model.transmat_ = hmm_mod.topology_matrix(n_states, "left-to-right")
    if init == "teleseg":
        mu, cov = hmm_mod.time_sliced_init(xm[None], w, n_states, prior)
        model.means_ = mu[0]
        model.covars_ = cov[0]
    model.fit(xm.reshape(N * T, D), lengths=[T] * N)
    return model


def hmmlearn_models(params, noise_var=None) -> list:
    """``hmmlearn.hmm.GaussianHMM`` scorers with given parameters: ``params`` an iterable of
    ``(startprob, transmat, means, covs, ...)``; ``noise_var`` (D,) added to every covariance
    (a noise-aware scorer)."""
    import hmmlearn.hmm

    models = []
    for pi, A, mu, cov, *_ in params:
        K, D = mu.shape
        model = hmmlearn.hmm.GaussianHMM(n_components=K, covariance_type="full")
        model.n_features = D
        model.startprob_ = pi
        model.transmat_ = A
        model.means_ = mu
        model.covars_ = cov if noise_var is None else cov + np.diag(noise_var)
        models.append(model)
    return models
