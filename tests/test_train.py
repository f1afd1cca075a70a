"""Training the bank: structure of what is learnt, and that it separates letters."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.cloud.train import TrainConfig, train_bank
from teleseg.data.dataset import DataError, Dataset, Demos
from teleseg.data.features import features
from teleseg.models import hsmm


def test_bank_structure(small_bank, small_data):
    b = small_bank
    L, K = len(small_data), 6
    assert b.labels == tuple(small_data.labels)
    assert b.hsmm.means.shape == (L, K, 4) and b.hsmm.covs.shape == (L, K, 4, 4)
    A = b.hsmm.transition_matrix
    # left-to-right semi-Markov: i -> i+1 only, the last state re-enters itself
    for m in range(L):
        np.testing.assert_allclose(A[m], np.eye(K, k=1) + np.diag([0] * (K - 1) + [1]))
    np.testing.assert_allclose(b.hsmm.initial_probs[:, 0], 1.0)
    np.testing.assert_allclose(b.hsmm.duration_pmf.sum(-1), 1.0)
    # durations cover the demonstrations: the expected letter length is close to theirs
    total = b.durations.mean()[:, :-1].sum(-1)
    assert np.all(total < small_data[b.labels[0]].n_samples)
    assert b.training["config"]["n_states"] == K
    for lab in b.labels:
        h = b.training["history"][lab]
        assert len(h) == b.training["n_iter"][lab] + 1
        assert np.all(np.diff(h) > -1e-6 * abs(h[0]))
        assert b.segments[lab].waypoints.shape[1] == 2
    assert b.data["fingerprint"] == small_data.fingerprint()


def test_states_follow_the_drawing(small_bank, small_data):
    """Viterbi-like check: smoothed states of a training demo advance monotonically."""
    p = small_bank.letter_hsmm("A")
    x = features(small_data["A"].pos[0], small_data.dt)
    post = hsmm.forward_backward(p, p.log_likelihoods(x))
    z = post.smoothed_probs.argmax(-1)
    assert z[0] == 0 and z[-1] == p.n_states - 1
    assert np.all(np.diff(z) >= 0)


def test_full_letters_are_recognized_on_held_out_generated_data(small_bank):
    from teleseg.data.generator import generate_dataset

    test = generate_dataset(letters="ABCOPR", n_demos=4, n_samples=120, seed=99)
    b = small_bank
    correct = 0
    for lab in test:
        x = features(test[lab].pos, test.dt)  # (n, T, D)
        ll = hsmm.log_mvn(x[:, None], b.hsmm.means, b.hsmm.covs)  # (n, L, T, K)
        scores = hsmm.forward_filter(b.hsmm, ll).marginal_loglik  # (n, L)
        correct += int(np.sum(np.array(b.labels)[scores.argmax(1)] == lab))
    assert correct / (4 * len(test)) >= 0.95


def test_real_letters_held_out_full_length_recognition(letters2d):
    """The paper's setup on 2Dletters trains and recognizes its held-out full letters."""
    train, test = Dataset("2D", {k: letters2d[k] for k in "ABCDEGOPRS"}).split(8)
    b = train_bank(train, TrainConfig(max_iter=20))
    correct = n = 0
    for lab in test:
        x = features(test[lab].pos, test.dt)
        ll = hsmm.log_mvn(x[:, None], b.hsmm.means, b.hsmm.covs)
        scores = hsmm.forward_filter(b.hsmm, ll).marginal_loglik
        correct += int(np.sum(np.array(b.labels)[scores.argmax(1)] == lab))
        n += len(x)
    assert correct / n >= 0.95


def test_too_few_demonstrations_is_a_clear_error():
    d = Dataset("tiny", {"A": Demos("A", np.random.default_rng(0).normal(size=(1, 50, 2)), 0.01,
                                    ("a.csv",))})
    with pytest.raises(DataError, match=r"'A'.*1 demonstration.*a.csv"):
        train_bank(d)


def test_mixed_lengths_and_too_short_are_clear_errors():
    rng = np.random.default_rng(0)
    d = Dataset("mixed", {"A": Demos("A", rng.normal(size=(3, 50, 2)), 0.01, ("1", "2", "3")),
                          "B": Demos("B", rng.normal(size=(3, 60, 2)), 0.01, ("1", "2", "3"))})
    with pytest.raises(DataError, match="different numbers of samples"):
        train_bank(d)
    short = Dataset("s", {"A": Demos("A", rng.normal(size=(3, 4, 2)), 0.01, ("1", "2", "3"))})
    with pytest.raises(DataError, match="fewer than"):
        train_bank(short)


def test_segmentation_k_means_runs_on_one_openmp_thread_in_a_fresh_process():
    """train_bank limits scikit-learn's OpenMP pool to one thread around the k-means of the
    segmentation, also in a process that has not imported scikit-learn yet (a limit holds
    only for a runtime already loaded): on a machine with several cores the pool's wake-ups
    and spin-waits cost many times the few dozen events' clustering."""
    import os
    import subprocess
    import sys

    if os.cpu_count() == 1:
        pytest.skip("one CPU: the pool has one thread anyway")
    code = """
import threadpoolctl
from teleseg.cloud.train import TrainConfig, train_bank
from teleseg.data.generator import generate_dataset
from teleseg.models import segments

seen = []
fit = segments.fit_segments
def spy(*a, **k):
    seen.append(max(p["num_threads"] for p in threadpoolctl.threadpool_info()
                    if p["user_api"] == "openmp"))  # no OpenMP runtime: a ValueError
    return fit(*a, **k)
segments.fit_segments = spy
assert "sklearn" not in __import__("sys").modules
train_bank(generate_dataset(letters="AB", n_demos=4, n_samples=60, seed=1),
           TrainConfig(n_states=4, max_iter=2))
print(max(seen))
"""
    env = {k: v for k, v in os.environ.items() if k != "OMP_NUM_THREADS"}  # the default pool
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True).stdout
    assert out.split()[-1] == "1"
