"""HMM inference and Baum–Welch against hmmlearn and against their own guarantees."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teleseg.models import hmm
from teleseg.models.gaussian import log_mvn

from .conftest import random_spd

hmmlearn_hmm = pytest.importorskip("hmmlearn.hmm")
hmmc = pytest.importorskip("hmmlearn._hmmc")


def random_params(rng, K=4, D=3, topology="ergodic"):
    A = rng.dirichlet(np.ones(K), size=K)
    if topology == "left-to-right":
        A = np.triu(A) * (np.triu(np.ones((K, K))) - np.triu(np.ones((K, K)), 2))
        A[-1, -1] = 1.0
        A /= A.sum(1, keepdims=True)
        pi = hmm.initial_probs_for(K, topology)
    else:
        pi = rng.dirichlet(np.ones(K))
    means = rng.normal(scale=2.0, size=(K, D))
    return hmm.HMMParams(pi, A, means, random_spd(rng, K, D))


def oracle(p: hmm.HMMParams):
    ref = hmmlearn_hmm.GaussianHMM(p.n_states, covariance_type="full", init_params="", params="")
    ref.startprob_, ref.transmat_ = p.initial_probs, p.transition_matrix
    ref.means_, ref.covars_ = p.means, p.covs
    return ref


@pytest.mark.parametrize("topology", hmm.TOPOLOGIES)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_filter_and_smoother_equal_hmmlearn(topology, seed):
    rng = np.random.default_rng(seed)
    p = random_params(rng, topology=topology)
    ref = oracle(p)
    X, _ = ref.sample(60, random_state=seed)
    ll = p.log_likelihoods(X)
    f = hmm.forward_filter(p.initial_probs, p.transition_matrix, ll)
    np.testing.assert_allclose(f.marginal_loglik, ref.score(X), rtol=1e-6)
    # filtered posteriors p(z_t | x_1..t) from hmmlearn's own forward lattice
    _, fwd = hmmc.forward_log(p.initial_probs, p.transition_matrix, ll)
    ref_filtered = np.exp(fwd - np.logaddexp.reduce(fwd, axis=1, keepdims=True))
    np.testing.assert_allclose(f.filtered_probs, ref_filtered, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(np.cumsum(f.log_norms)[-1], f.marginal_loglik)
    post = hmm.forward_backward(p.initial_probs, p.transition_matrix, ll)
    np.testing.assert_allclose(post.marginal_loglik, ref.score(X), rtol=1e-6)
    np.testing.assert_allclose(post.smoothed_probs, ref.predict_proba(X), rtol=1e-6, atol=1e-10)
    np.testing.assert_array_equal(hmm.viterbi(p.initial_probs, p.transition_matrix, ll),
                                  ref.predict(X))


def test_log_mvn_equals_scipy():
    from scipy.stats import multivariate_normal

    rng = np.random.default_rng(3)
    covs = random_spd(rng, 3, 4)
    means = rng.normal(size=(3, 4))
    x = rng.normal(size=(10, 4))
    got = log_mvn(x, means, covs)
    for k in range(3):
        np.testing.assert_allclose(got[:, k], multivariate_normal(means[k], covs[k]).logpdf(x),
                                   rtol=1e-10)


@pytest.mark.parametrize("block", [None, 7, 1, "direct"])
def test_log_mvn_broadcasts_like_scipy_per_model(block, monkeypatch):
    """Leading axes broadcast (models x sequences against models x 1), as the trainers call it,
    and a sample far from a state keeps its exact log-density; one coordinate at a time, in
    blocks of samples too, and in one batched product (few outputs)."""
    from scipy.stats import multivariate_normal

    from teleseg.models import gaussian

    monkeypatch.setattr(gaussian, "LOG_MVN_DIRECT", 10**9 if block == "direct" else 0)
    if block not in (None, "direct"):
        monkeypatch.setattr(gaussian, "LOG_MVN_BLOCK", block)
    rng = np.random.default_rng(5)
    covs = np.stack([random_spd(rng, 3, 4) for _ in range(2)])  # (2 models, 3 states, 4, 4)
    means = rng.normal(size=(2, 3, 4))
    x = rng.normal(size=(2, 5, 7, 4)) * 3.0  # (2 models, 5 sequences, 7 samples, 4)
    x[1, 2, 3] += 40.0
    got = log_mvn(x, means[:, None], covs[:, None])
    assert got.shape == (2, 5, 7, 3)
    for m in range(2):
        for k in range(3):
            ref = multivariate_normal(means[m, k], covs[m, k]).logpdf(x[m].reshape(-1, 4))
            np.testing.assert_allclose(got[m, ..., k].ravel(), ref, rtol=1e-12)
    # the same samples broadcast against every model (no sequence axis shared with them)
    np.testing.assert_allclose(log_mvn(x[1], means[:, None], covs[:, None])[1], got[1],
                               rtol=1e-13)
    np.testing.assert_allclose(log_mvn(x[1, 2], means, covs)[1], got[1, 2], rtol=1e-13)
    # one batch of sequences (a leading axis of 1) broadcast against both models
    both = log_mvn(x[1:], means[:, None], covs[:, None])
    assert both.shape == (2, 5, 7, 3)
    np.testing.assert_allclose(both[1], got[1], rtol=1e-13)
    for k in range(3):
        ref = multivariate_normal(means[0, k], covs[0, k]).logpdf(x[1].reshape(-1, 4))
        np.testing.assert_allclose(both[0, ..., k].ravel(), ref, rtol=1e-12)


def test_batched_inference_equals_one_by_one():
    rng = np.random.default_rng(4)
    ps = [random_params(rng) for _ in range(3)]
    X = rng.normal(size=(3, 2, 30, 3))  # 3 models x 2 sequences
    stack = hmm.HMMParams(*(np.stack([getattr(p, f) for p in ps]) for f in
                            ("initial_probs", "transition_matrix", "means", "covs")))
    ll = log_mvn(X, stack.means[:, None], stack.covs[:, None])
    batch = hmm.forward_backward(stack.initial_probs[:, None], stack.transition_matrix[:, None],
                                 ll)
    for m, p in enumerate(ps):
        for n in range(2):
            one = hmm.forward_backward(p.initial_probs, p.transition_matrix,
                                       p.log_likelihoods(X[m, n]))
            np.testing.assert_allclose(batch.marginal_loglik[m, n], one.marginal_loglik)
            np.testing.assert_allclose(batch.smoothed_probs[m, n], one.smoothed_probs)
            np.testing.assert_allclose(batch.transition_counts[m, n], one.transition_counts)


@pytest.mark.parametrize("band", ["left-to-right", "tridiagonal", "cyclic", "one state"])
def test_banded_recursions_equal_matrix_product_and_log_space(band, monkeypatch):
    """Banded transition matrices (left-to-right: two diagonals; tridiagonal: three, one of
    them below the diagonal; cyclic: the last state back to the first, the diagonal K - 1
    below; one state: one) take the diagonal-by-diagonal recursions: the same posteriors,
    transition counts and likelihoods as the matrix-product recursion and the log-space one,
    batched as Baum-Welch calls them (models x sequences against models x 1)."""
    rng = np.random.default_rng(7)
    K, D = (1 if band == "one state" else 5), 2
    ps = [random_params(rng, K=K, D=D, topology="left-to-right") for _ in range(3)]
    A = np.stack([p.transition_matrix for p in ps])
    if band == "tridiagonal":
        A = A + np.eye(K, k=-1) * rng.uniform(0.1, 0.5, size=(3, K, K))
    if band == "cyclic":
        A = A + np.eye(K, k=-(K - 1)) * rng.uniform(0.1, 0.5, size=(3, K, K))
    A /= A.sum(-1, keepdims=True)
    n_diagonals = {"left-to-right": 2, "tridiagonal": 3, "cyclic": 3, "one state": 1}[band]
    assert len(hmm._banded_diagonals(A)) == n_diagonals
    pi = np.stack([rng.dirichlet(np.ones(K)) for _ in ps])
    means, covs = np.stack([p.means for p in ps]), np.stack([p.covs for p in ps])
    X = rng.normal(scale=2.0, size=(3, 4, 30, D))
    ll = log_mvn(X, means[:, None], covs[:, None])
    got = hmm.forward_backward(pi[:, None], A[:, None], ll)
    filt = hmm.forward_filter(pi[:, None], A[:, None], ll)
    logspace = hmm._forward_backward_log_space(pi[:, None], A[:, None], ll)
    monkeypatch.setattr(hmm, "BANDED_MAX_DIAGONALS", 0)
    assert hmm._banded_diagonals(A) is None
    dense = hmm.forward_backward(pi[:, None], A[:, None], ll)
    dense_filt = hmm.forward_filter(pi[:, None], A[:, None], ll)
    for ref in (dense, logspace):
        np.testing.assert_allclose(got.marginal_loglik, ref.marginal_loglik, rtol=1e-12)
        np.testing.assert_allclose(got.smoothed_probs, ref.smoothed_probs, rtol=1e-9,
                                   atol=1e-13)
        np.testing.assert_allclose(got.transition_counts, ref.transition_counts, rtol=1e-9,
                                   atol=1e-13)
    np.testing.assert_allclose(filt.filtered_probs, dense_filt.filtered_probs, rtol=1e-12,
                               atol=1e-15)
    np.testing.assert_allclose(filt.log_norms, dense_filt.log_norms, rtol=1e-12)
    assert np.all(np.where(A[:, None] == 0, got.transition_counts, 0.0) == 0)


def test_far_observation_gives_finite_tiny_likelihood():
    """A sample 1000 sigma from every reachable state must not give NaN (wrong letter)."""
    p = hmm.HMMParams(np.array([1.0, 0.0]), np.array([[0.9, 0.1], [0.0, 1.0]]),
                      np.array([[0.0], [1e4]]), np.ones((2, 1, 1)))
    x = np.array([[1e4], [1e4]])
    f = hmm.forward_filter(p.initial_probs, p.transition_matrix, p.log_likelihoods(x))
    assert np.isfinite(f.marginal_loglik) and f.marginal_loglik < -1e6
    assert np.all(np.isfinite(f.filtered_probs))


def test_transition_counts_sum_to_steps():
    rng = np.random.default_rng(5)
    p = random_params(rng)
    X = rng.normal(size=(40, 3))
    post = hmm.forward_backward(p.initial_probs, p.transition_matrix, p.log_likelihoods(X))
    assert post.transition_counts.sum() == pytest.approx(39)
    np.testing.assert_allclose(post.transition_counts.sum(1), post.smoothed_probs[:-1].sum(0))


def test_left_to_right_keeps_zero_transitions():
    """hmmlearn#77: a left-to-right model must stay left-to-right after EM."""
    rng = np.random.default_rng(6)
    X = np.concatenate([rng.normal(loc=k, scale=0.3, size=(20, 2)) for k in range(4)])
    X = np.stack([X + rng.normal(scale=0.1, size=X.shape) for _ in range(5)])
    m = hmm.GaussianHMM(4, "left-to-right", max_iter=20).fit(X)
    zero = hmm.topology_matrix(4, "left-to-right") == 0
    assert np.all(m.transmat_[zero] == 0.0)
    assert m.startprob_[0] == 1.0 and np.all(m.startprob_[1:] == 0.0)
    np.testing.assert_allclose(m.transmat_.sum(1), 1.0)
    # and it found the four blocks in order
    assert list(np.unique(m.predict(X[0]))) == [0, 1, 2, 3]


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), K=st.integers(2, 4), topology=st.sampled_from(hmm.TOPOLOGIES),
       reg=st.sampled_from([1e-4, 1e-2, 1.0]))
def test_em_never_decreases_objective(seed, K, topology, reg):
    rng = np.random.default_rng(seed)
    truth = random_params(rng, K=K, D=2, topology=topology)
    ref = oracle(truth)
    X = np.stack([ref.sample(40, random_state=seed + i)[0] for i in range(3)])
    m = hmm.GaussianHMM(K, topology, reg=reg, max_iter=15, tol=0.0).fit(X)
    h = np.asarray(m.history_)
    assert np.all(np.diff(h) >= -1e-7 * np.abs(h[:-1])), h


def test_fit_is_deterministic_and_reports_history():
    rng = np.random.default_rng(7)
    X = rng.normal(size=(4, 50, 2)).cumsum(1)
    a = hmm.GaussianHMM(3, max_iter=10).fit(X)
    b = hmm.GaussianHMM(3, max_iter=10).fit(X.reshape(-1, 2), lengths=[50] * 4)
    np.testing.assert_array_equal(a.means_, b.means_)
    assert a.history_ == b.history_ and len(a.history_) == a.n_iter_ + 1


def test_bad_input():
    with pytest.raises(ValueError, match="lengths"):
        hmm.GaussianHMM(2).fit(np.zeros((10, 2)), lengths=[3, 3])
    with pytest.raises(ValueError, match="equal lengths"):
        hmm.GaussianHMM(2).fit(np.zeros((10, 2)), lengths=[4, 6])
    with pytest.raises(ValueError, match="topology"):
        hmm.topology_matrix(3, "circular")
    with pytest.raises(ValueError, match="cannot be split"):
        hmm.GaussianHMM(20).fit(np.zeros((2, 10, 2)))


@pytest.mark.parametrize("K", [1, 2, 10])
def test_max_last_equals_reduction(K):
    a = np.random.default_rng(K).normal(size=(3, 4, K))
    a[0, 0] = -np.inf
    a[1, 2, -1] = np.nan
    got = hmm._max_last(a)
    np.testing.assert_array_equal(got, a.max(-1, keepdims=True))
    assert not np.shares_memory(got, a)


def test_batched_baum_welch_equals_single_fits_when_models_stop_apart():
    """Models that converge at different iterations leave the batch (the M-step then runs on
    a subset of the batch's models): each model learns what it learns alone."""
    rng = np.random.default_rng(8)
    x = np.stack([rng.normal(size=(3, 40, 2)).cumsum(1) * s for s in (1.0, 3.0, 0.3)])
    w = np.ones(x.shape[:2])
    prior = hmm.CovariancePrior.from_data(x, w, 4, 1e-2)
    p0 = hmm.initial_params(x, w, 4, "left-to-right", prior)
    batch, trace = hmm.baum_welch(x, p0, w, prior, max_iter=40, tol=1e-3)
    assert len(set(trace.n_iter.tolist())) > 1  # they did stop apart
    for m in range(3):
        one, t1 = hmm.baum_welch(x[m:m + 1], p0[m:m + 1], w[m:m + 1],
                                 hmm.CovariancePrior(prior.psi[m:m + 1]), max_iter=40,
                                 tol=1e-3)
        assert t1.n_iter[0] == trace.n_iter[m]
        for name in ("initial_probs", "transition_matrix", "means", "covs"):
            np.testing.assert_allclose(getattr(batch, name)[m], getattr(one, name)[0],
                                       rtol=1e-10, atol=1e-13)
