"""GMM EM (eq. 8) and component decoding (eq. 9)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import multivariate_normal

from teleseg.models import gmm


def blobs(rng, n=3, per=60, d=2, spread=4.0):
    centres = rng.normal(scale=spread, size=(n, d))
    x = np.concatenate([c + rng.normal(scale=0.4, size=(per, d)) for c in centres])
    return x, centres


@pytest.mark.parametrize("init", gmm.INITS)
def test_recovers_separated_clusters(init):
    rng = np.random.default_rng(0)
    x, centres = blobs(rng)
    seqs = x.reshape(3, 60, 2)  # each "sequence" one cluster -> time slices work too
    seqs = np.stack([np.concatenate([s[i * 20:(i + 1) * 20] for s in seqs]) for i in range(3)])
    g = gmm.GMM(3, init=init).fit(seqs)
    found = g.means_[np.argsort(g.means_[:, 0])]
    want = centres[np.argsort(centres[:, 0])]
    np.testing.assert_allclose(found, want, atol=0.2)
    np.testing.assert_allclose(g.weights_, 1 / 3, atol=0.02)


def test_loglik_and_decode_equal_direct_formulas():
    rng = np.random.default_rng(1)
    x, _ = blobs(rng)
    g = gmm.GMM(3, init="kmeans").fit(x)
    p = g.params_
    dens = np.stack([p.weights[k] * multivariate_normal(p.means[k], p.covs[k]).pdf(x)
                     for k in range(3)], axis=1)
    np.testing.assert_allclose(g.score_samples(x), np.log(dens.sum(1)), rtol=1e-9)
    np.testing.assert_array_equal(g.predict(x), dens.argmax(1))  # eq. 9
    np.testing.assert_allclose(gmm.responsibilities(p, x).sum(1), 1.0)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), K=st.integers(1, 4), reg=st.sampled_from([1e-4, 1e-1]),
       init=st.sampled_from(gmm.INITS))
def test_em_never_decreases_objective(seed, K, reg, init):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(3, 30, 2)).cumsum(1)
    g = gmm.GMM(K, init=init, reg=reg, max_iter=20, tol=0.0).fit(x)
    h = np.asarray(g.history_)
    assert np.all(np.diff(h) >= -1e-8 * np.abs(h[:-1])), h


def test_batched_fit_equals_single_fits():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(3, 4, 40, 2)).cumsum(2)
    batch, hist, _ = gmm.fit_gmm(x, 3, max_iter=10)
    for m in range(3):
        one = gmm.GMM(3, max_iter=10).fit(x[m])
        np.testing.assert_allclose(batch.means[m], one.means_, rtol=1e-8)
        assert hist[m] == pytest.approx(one.history_)


def test_padding_sequences_have_no_weight():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(1, 3, 40, 2)).cumsum(2)
    padded = np.concatenate([x, np.full((1, 2, 40, 2), 100.0)], axis=1)
    w = np.array([[1, 1, 1, 0, 0]])
    a, _, _ = gmm.fit_gmm(x, 2, max_iter=5)
    b, _, _ = gmm.fit_gmm(padded, 2, w, max_iter=5)
    np.testing.assert_allclose(a.means, b.means, rtol=1e-9)


def test_bad_input():
    with pytest.raises(ValueError, match="init"):
        gmm.GMM(2, init="random").fit(np.zeros((2, 10, 2)))
    with pytest.raises(ValueError, match="NaN"):
        gmm.GMM(2).fit(np.full((2, 10, 2), np.nan))
    with pytest.raises(ValueError, match="needs sequences"):
        gmm.GMM(2, init="time").fit(np.zeros((10, 2)))
    with pytest.raises(ValueError, match="cannot fit"):
        gmm.GMM(30, init="kmeans").fit(np.zeros((10, 2)))
