"""HSMM inference against brute-force enumeration and against the HMM it generalizes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teleseg.models import hmm, hsmm

from .conftest import random_spd


def tiny_model(rng, K=2, dmax=3, D=1, self_loops=False):
    A = rng.dirichlet(np.ones(K), size=K)
    if not self_loops:
        A = A * (1 - np.eye(K))
        A /= A.sum(1, keepdims=True)
    pmf = rng.dirichlet(np.ones(dmax), size=K)
    return hsmm.HSMMParams(rng.dirichlet(np.ones(K)), A, rng.normal(size=(K, D)),
                           random_spd(rng, K, D), pmf)


def brute_force(p: hsmm.HSMMParams, ll: np.ndarray):
    """log p(x_1..T) and p(z_t | x_1..T) by enumerating every (state, duration) path.

    A path is a list of segments; the last one may run past T (right-censored), so we sum over
    its full duration as the model draws it.
    """
    T, K = ll.shape
    dmax = p.max_duration
    total = 0.0
    marg = np.zeros((T, K))

    def segments(t, prev, weight, z):
        nonlocal total
        if t >= T:
            lik = weight * np.exp(sum(ll[s, z[s]] for s in range(T)))
            total += lik
            for s in range(T):
                marg[s, z[s]] += lik
            return
        for j in range(K):
            w_enter = p.initial_probs[j] if prev is None else p.transition_matrix[prev, j]
            if w_enter == 0:
                continue
            for d in range(1, dmax + 1):
                segments(t + d, j, weight * w_enter * p.duration_pmf[j, d - 1],
                         z + [j] * min(d, T - t))

    segments(0, None, 1.0, [])
    return np.log(total), marg / total


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("self_loops", [False, True])
def test_forward_equals_brute_force(seed, self_loops):
    rng = np.random.default_rng(seed)
    p = tiny_model(rng, K=2 + seed % 2, dmax=3, self_loops=self_loops)
    x = rng.normal(size=(5, 1))
    ll = p.log_likelihoods(x)
    want_ll, want_marg = brute_force(p, ll)
    f = hsmm.forward_filter(p, ll)
    np.testing.assert_allclose(f.marginal_loglik, want_ll, rtol=1e-10)
    post = hsmm.forward_backward(p, ll)
    np.testing.assert_allclose(post.marginal_loglik, want_ll, rtol=1e-10)
    np.testing.assert_allclose(post.smoothed_probs, want_marg, atol=1e-10)
    # every prefix too: the filter's running likelihood is the prefix likelihood
    for t in range(1, 5):
        np.testing.assert_allclose(np.cumsum(f.log_norms)[t - 1], brute_force(p, ll[:t])[0],
                                   rtol=1e-10)
    # filtered marginal at T equals the smoothed one at T
    np.testing.assert_allclose(f.filtered_probs[-1], post.smoothed_probs[-1], atol=1e-12)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 100_000), K=st.integers(2, 3), T=st.integers(1, 5),
       dmax=st.integers(1, 3))
def test_forward_equals_brute_force_property(seed, K, T, dmax):
    rng = np.random.default_rng(seed)
    p = tiny_model(rng, K=K, dmax=dmax, self_loops=dmax == 1)
    ll = p.log_likelihoods(rng.normal(size=(T, 1)))
    np.testing.assert_allclose(hsmm.forward_filter(p, ll).marginal_loglik,
                               brute_force(p, ll)[0], rtol=1e-9)


def test_geometric_durations_behave_like_the_hmm():
    rng = np.random.default_rng(11)
    K, D = 3, 2
    A = rng.dirichlet(np.ones(K), size=K) * 0.3 + np.eye(K) * 0.7
    A /= A.sum(1, keepdims=True)
    pi = rng.dirichlet(np.ones(K))
    means, covs = rng.normal(size=(K, D)) * 2, random_spd(rng, K, D)
    a = np.diag(A)
    dmax = 400  # truncation error a^400 is negligible
    d = np.arange(1, dmax + 1)
    pmf = (1 - a)[:, None] * a[:, None] ** (d - 1)
    pmf /= pmf.sum(1, keepdims=True)
    p = hsmm.HSMMParams(pi, hsmm.semi_markov_transitions(A), means, covs, pmf)
    x = rng.normal(size=(80, D)) * 2
    ll = p.log_likelihoods(x)
    h = hmm.forward_filter(pi, A, ll)
    s = hsmm.forward_filter(p, ll)
    np.testing.assert_allclose(s.marginal_loglik, h.marginal_loglik, rtol=1e-9)
    np.testing.assert_allclose(s.filtered_probs, h.filtered_probs, atol=1e-9)
    np.testing.assert_allclose(hsmm.forward_backward(p, ll).smoothed_probs,
                               hmm.forward_backward(pi, A, ll).smoothed_probs, atol=1e-9)


def test_online_filter_equals_batch_and_costs_no_more_with_t():
    rng = np.random.default_rng(12)
    p = tiny_model(rng, K=3, dmax=6, D=2)
    x = rng.normal(size=(30, 2))
    ll = p.log_likelihoods(x)
    batch = hsmm.forward_filter(p, ll)
    state = hsmm.online_init(p)
    for t in range(30):
        state = hsmm.online_step(p, state, ll[t])
        np.testing.assert_allclose(state.alpha.sum(-1), batch.filtered_probs[t], atol=1e-12)
        np.testing.assert_allclose(state.loglik, np.cumsum(batch.log_norms)[t], rtol=1e-12)
        assert state.alpha.shape == (3, 6)  # what is kept does not grow with t
    assert state.t == 30


def test_batched_over_models():
    rng = np.random.default_rng(13)
    ps = [tiny_model(rng, K=3, dmax=4, D=2) for _ in range(4)]
    stack = hsmm.HSMMParams(*(np.stack([getattr(p, f) for p in ps]) for f in
                              ("initial_probs", "transition_matrix", "means", "covs",
                               "duration_pmf")))
    x = rng.normal(size=(20, 2))
    ll = hsmm.log_mvn(x, stack.means, stack.covs)  # (4, T, K)
    got = hsmm.forward_filter(stack, ll)
    for m, p in enumerate(ps):
        np.testing.assert_allclose(got.marginal_loglik[m],
                                   hsmm.forward_filter(p, p.log_likelihoods(x)).marginal_loglik)


def test_unreachable_far_state_stays_finite():
    p = hsmm.HSMMParams(np.array([1.0, 0.0]), np.array([[0.0, 1.0], [0.0, 1.0]]),
                        np.array([[0.0], [1e4]]), np.ones((2, 1, 1)),
                        np.array([[0.0, 1.0], [1.0, 0.0]]))
    ll = p.log_likelihoods(np.array([[1e4], [1e4], [1e4]]))
    f = hsmm.forward_filter(p, ll)
    assert np.isfinite(f.marginal_loglik) and np.all(np.isfinite(f.filtered_probs))


def test_predict_states_follows_durations():
    # deterministic durations 2, 3 in a left-to-right chain with an absorbing last state
    pmf = np.array([[0, 1, 0], [0, 0, 1], [1, 0, 0]], dtype=float)
    A = np.array([[0, 1, 0], [0, 0, 1], [0, 0, 1]], dtype=float)
    p = hsmm.HSMMParams(np.array([1.0, 0, 0]), A, np.zeros((3, 1)), np.ones((3, 1, 1)), pmf)
    alpha = hsmm.initial_alpha(p.initial_probs, pmf)
    pred = hsmm.predict_states(p, alpha, 6)
    np.testing.assert_allclose(pred.sum(-1), 1.0)
    assert list(pred.argmax(-1)) == [0, 1, 1, 1, 2, 2]
    mu, cov = hsmm.stepwise_reference(pred.argmax(-1), np.arange(3.0)[:, None], p.covs)
    assert mu[:, 0].tolist() == [0, 1, 1, 1, 2, 2] and cov.shape == (6, 1, 1)


@pytest.mark.parametrize("kind", hsmm.DURATION_KINDS)
def test_duration_fit_recovers_mean(kind):
    rng = np.random.default_rng(14)
    samples = [rng.normal(20, 3, size=500).round().clip(1), rng.normal(50, 5, 500).round()]
    m = hsmm.fit_durations(samples, kind, max_duration=120)
    np.testing.assert_allclose(m.mean(), [20, 50], rtol=0.03)
    pmf = m.pmf()
    assert pmf.shape == (2, 120) and np.allclose(pmf.sum(-1), 1)
    with pytest.raises(ValueError, match="no duration samples"):
        hsmm.fit_durations([[]], kind)
    with pytest.raises(ValueError, match="duration kind"):
        hsmm.DurationModel("poisson", np.ones(1), np.ones(1), 5)


@pytest.mark.parametrize("kind", hsmm.DURATION_KINDS)
def test_sharpened_durations_keep_their_centre_and_shrink_their_spread(kind):
    rng = np.random.default_rng(3)
    samples = [rng.normal(20, 4, size=400).round().clip(1), rng.normal(45, 8, 400).round()]
    m = hsmm.fit_durations(samples, kind, max_duration=120)
    d = np.arange(1, 121)

    def spread(model):
        p = model.pmf()
        mean = p @ d
        return mean, np.sqrt(p @ d**2 - mean**2)

    mean, sd = spread(m)
    np.testing.assert_array_equal(m.sharpened(1.0).pmf(), m.pmf())
    half = m.sharpened(0.5)
    mean2, sd2 = spread(half)
    np.testing.assert_allclose(sd2 / sd, 0.5, rtol=0.05)  # log-normal: to first order
    np.testing.assert_allclose(mean2, mean, rtol=0.02)
    # the floor: a spread of half a sample, whatever the scale
    tiny = m.sharpened(1e-6)
    if kind == "gaussian":
        np.testing.assert_array_equal(tiny.sigma, 0.5)
    assert np.all((spread(tiny)[1] > 0.35) & (spread(tiny)[1] < 0.75))  # no delta
    for bad in (0.0, -1.0, np.inf, np.nan):
        with pytest.raises(ValueError, match="duration scale must be a positive number"):
            m.sharpened(bad)


@pytest.mark.parametrize("kind", hsmm.DURATION_KINDS)
@pytest.mark.parametrize("tempo", [0.8, 1.25])
def test_retimed_durations_match_durations_fitted_on_a_faster_or_slower_motion(kind, tempo):
    """The oracle: the model fitted on the same run lengths divided by the tempo."""
    rng = np.random.default_rng(4)
    samples = [rng.normal(20, 4, size=2000).clip(2), rng.normal(45, 8, 2000).clip(2)]
    m = hsmm.fit_durations(samples, kind, max_duration=120)
    fast = m.retimed(tempo)
    oracle = hsmm.fit_durations([s / tempo for s in samples], kind,
                                max_duration=fast.max_duration)
    assert fast.max_duration == max(120, int(np.ceil(120 / tempo)))
    np.testing.assert_allclose(fast.mu, oracle.mu, rtol=1e-9)
    np.testing.assert_allclose(fast.sigma, oracle.sigma, rtol=1e-9)
    np.testing.assert_allclose(fast.mean(), m.mean() / tempo, rtol=0.02)
    assert m.retimed(1.0) is m
    for bad in (0.0, -1.0, np.inf, np.nan):
        with pytest.raises(ValueError, match="tempo must be a positive number"):
            m.retimed(bad)


def test_retimed_durations_keep_the_sharpening_floor():
    m = hsmm.DurationModel("gaussian", np.array([10.0, 3.0]), np.array([2.0, 0.5]), 30)
    np.testing.assert_array_equal(m.retimed(2.0).sigma, [1.0, 0.5])
    # log-normal: the floor is half a sample at the new, shorter mean
    ln = hsmm.DurationModel("lognormal", np.log([10.0, 3.0]), np.array([0.3, 0.01]), 30)
    fast = ln.retimed(2.0)
    np.testing.assert_allclose(fast.sigma, [0.3, np.log1p(0.5 / 1.5)])
    assert fast.sigma[1] == ln.sharpened(1e-6).retimed(2.0).sigma[1]


def test_fit_hsmm_on_synthetic_blocks_recovers_durations():
    rng = np.random.default_rng(15)
    durs = [30, 15, 45]
    seqs = []
    for _ in range(6):
        d = [max(3, int(rng.normal(m, 2))) for m in durs]
        seg = [rng.normal(loc=3.0 * k, scale=0.3, size=(n, 2)) for k, n in enumerate(d)]
        seqs.append(np.concatenate(seg)[:80] if sum(d) >= 80 else
                    np.concatenate(seg + [rng.normal(6.0, 0.3, (80 - sum(d), 2))]))
    x = np.stack(seqs)[None]
    fit = hsmm.fit_hsmm(x, 3, max_iter=20)
    mean = fit.durations.mean()[0]
    np.testing.assert_allclose(mean[:2], durs[:2], atol=3)
    assert np.all(fit.params.transition_matrix[0][np.eye(3, dtype=bool)][:2] == 0)
    assert fit.params.transition_matrix[0][2, 2] == 1.0
