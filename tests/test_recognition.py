"""The Remote's online recognizer against the HSMM oracle, and the commit rule."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.data.features import features
from teleseg.models import hsmm
from teleseg.recognition import CommitRule, LetterFilter, SensorNoise, recognize_batch


def _stack(params_list):
    return hsmm.HSMMParams(*(np.stack([getattr(p, f) for p in params_list]) for f in
                             ("initial_probs", "transition_matrix", "means", "covs",
                              "duration_pmf")))


def test_equals_the_pure_hsmm_filter_on_real_letters(small_bank, small_data):
    p = small_bank.hsmm
    for lab in ("A", "O", "R"):
        x = features(small_data[lab].pos[-1], small_data.dt)
        f = LetterFilter(p)
        st = hsmm.online_init(p)
        for t in range(len(x)):
            r = f.update(x[t])
            st = hsmm.online_step(p, st, f.log_likelihoods(x[t]))
            near = st.loglik > st.loglik.max() - 50  # letters that can still matter
            np.testing.assert_allclose(r.log_likelihood[near], st.loglik[near], rtol=1e-10)
            np.testing.assert_allclose(f.alpha()[near], st.alpha[near], atol=1e-10)
            lp = st.loglik - st.loglik.max()
            np.testing.assert_allclose(r.posterior, np.exp(lp) / np.exp(lp).sum(), atol=1e-10)
            np.testing.assert_allclose(f.state_probs()[near], st.alpha.sum(-1)[near],
                                       atol=1e-10)
        assert small_bank.labels[r.top] == lab


def test_sharp_durations_and_noise_still_equal_the_pure_hsmm_filter(small_bank, small_data):
    """Sharpened durations empty states' columns quickly and wide noisy emissions let far
    states decay: the fold and restart paths of the ring, against the oracle on every letter
    that can still matter. A state whose entries are all zero restarts at scale 1 (a new
    inflow divided by an old extreme scale could underflow)."""
    p = small_bank.with_calibration({"duration_scale": 0.125}).recognition_hsmm()
    noise = SensorNoise.uniform(small_bank.kinds, small_bank.n_dims, pos=2, vel=20)
    covs = p.covs + np.diag(noise.variances)
    rng = np.random.default_rng(5)
    emptied_scaled = 0
    for lab in ("B", "O", "R"):
        x = features(small_data[lab].pos[-1], small_data.dt)
        x = x + rng.uniform(-1, 1, x.shape) * noise.half_widths
        f = LetterFilter(p, noise=noise)
        st = hsmm.online_init(p)
        for t in range(len(x)):
            before = f._scale.copy()
            r = f.update(x[t])
            st = hsmm.online_step(p, st, hsmm.log_mvn(x[t][None], p.means, covs)[..., 0, :])
            near = st.loglik > st.loglik.max() - 50
            np.testing.assert_allclose(r.log_likelihood[near], st.loglik[near], rtol=1e-10)
            np.testing.assert_allclose(f.alpha()[near], st.alpha[near], atol=1e-10)
            empty = ~f._ring.any(1).reshape(f._scale.shape)
            assert np.all(f._scale[empty] == 1.0)
            emptied_scaled += int(np.sum(empty & (before != 1.0)))
        assert small_bank.labels[r.top] == lab
    assert emptied_scaled > 0  # states did empty with a scale to forget


def test_a_letter_that_cannot_start_changes_nothing_for_the_others(small_bank, small_data):
    """A letter with no initial probability is dead from the first sample: the step's
    per-letter handling of it must not replace the per-state one of the living letters
    (their empty states restart at scale 1, their numbers are those without it)."""
    import dataclasses

    p0 = small_bank.recognition_hsmm(0.125)
    pi = p0.initial_probs.copy()
    pi[0] = 0.0
    p = dataclasses.replace(p0, initial_probs=pi)
    noise = SensorNoise.uniform(small_bank.kinds, small_bank.n_dims, pos=2, vel=20)
    rng = np.random.default_rng(5)
    for lab in ("B", "O", "R"):
        x = features(small_data[lab].pos[-1], small_data.dt)
        x = x + rng.uniform(-1, 1, x.shape) * noise.half_widths
        f, g = LetterFilter(p, noise=noise), LetterFilter(p0, noise=noise)
        for t in range(len(x)):
            r, q = f.update(x[t]), g.update(x[t])
            assert r.log_likelihood[0] == -np.inf
            np.testing.assert_allclose(r.log_likelihood[1:], q.log_likelihood[1:], rtol=1e-12)
            empty = ~f._ring.any(1).reshape(f._scale.shape)
            assert np.all(f._scale[empty] == 1.0)


def test_one_state_letters_equal_the_pure_hsmm_filter():
    """With one state the chain's only state is also its last: it re-enters itself."""
    rng = np.random.default_rng(8)
    L, D, dmax = 3, 2, 10
    pmf = rng.uniform(0.1, 1.0, size=(L, 1, dmax))
    p = hsmm.HSMMParams(np.ones((L, 1)), np.ones((L, 1, 1)), rng.normal(size=(L, 1, D)),
                        np.tile(np.eye(D), (L, 1, 1, 1)), pmf / pmf.sum(-1, keepdims=True))
    f = LetterFilter(p)
    st = hsmm.online_init(p)
    for x in rng.normal(size=(40, D)):
        r = f.update(x)
        st = hsmm.online_step(p, st, hsmm.log_mvn(x[None], p.means, p.covs)[..., 0, :])
    np.testing.assert_allclose(r.log_likelihood, st.loglik, rtol=1e-10)


@pytest.mark.parametrize("tempo", [0.8, 1.25])
def test_an_operator_off_the_demonstrations_speed_still_gets_the_exact_filter(
        small_bank, small_data, tempo):
    """The sharpest durations and a letter drawn at another speed (no tempo adaptation):
    the filter's floors drop nothing that a letter near the top needs."""
    from teleseg.data.features import retimed

    p = small_bank.recognition_hsmm(0.125)
    for lab in ("B", "O", "R"):
        x = features(retimed(small_data[lab].pos[1], tempo), small_data.dt)
        f = LetterFilter(p)
        st = hsmm.online_init(p)
        for t in range(len(x)):
            r = f.update(x[t])
            st = hsmm.online_step(p, st, hsmm.log_mvn(x[t][None], p.means, p.covs)[..., 0, :])
            near = st.loglik > st.loglik.max() - 50
            np.testing.assert_allclose(r.log_likelihood[near], st.loglik[near], rtol=1e-10)
            assert r.top == st.loglik.argmax()


def test_the_ring_never_holds_subnormal_numbers(small_bank, small_data):
    """Arithmetic on subnormal numbers (below 2.2e-308) is slow on x86 (the ring sum took 2.7
    times as long on 2Dletters); the filter's floors keep them out of its ring (before them,
    nearly every step had some)."""
    tiny = np.finfo(float).tiny
    noise = SensorNoise.uniform(small_bank.kinds, small_bank.n_dims, pos=2, vel=20)
    rng = np.random.default_rng(6)
    for scale, nz in ((0.125, None), (0.5, noise), (1.0, noise)):
        p = small_bank.recognition_hsmm(scale)
        f = LetterFilter(p, noise=nz, dof=3.0 if nz is None else np.inf)
        for lab in ("A", "C", "P"):
            x = features(small_data[lab].pos[0], small_data.dt)
            if nz is not None:
                x = x + rng.uniform(-1, 1, x.shape) * nz.half_widths
            f.reset()
            for t in range(len(x)):
                f.update(x[t])
                r = np.abs(f._ring)
                assert not np.any((r > 0) & (r < tiny)), (scale, lab, t)


def test_general_transitions_path_equals_oracle():
    """Random ergodic HSMMs (not left-to-right chains) use the general transition path."""
    rng = np.random.default_rng(0)
    ps = []
    for _ in range(3):
        K, D = 3, 2
        A = rng.dirichlet(np.ones(K), size=K) * (1 - np.eye(K))
        A /= A.sum(1, keepdims=True)
        a = rng.normal(size=(K, D, D))
        ps.append(hsmm.HSMMParams(rng.dirichlet(np.ones(K)), A, rng.normal(size=(K, D)),
                                  a @ a.transpose(0, 2, 1) + np.eye(D),
                                  rng.dirichlet(np.ones(6), size=K)))
    p = _stack(ps)
    f = LetterFilter(p)
    assert not f._chain
    x = rng.normal(size=(40, 2))
    want = hsmm.forward_filter(p, hsmm.log_mvn(x, p.means, p.covs))
    for t in range(40):
        r = f.update(x[t])
    np.testing.assert_allclose(r.log_likelihood, want.marginal_loglik, rtol=1e-10)
    np.testing.assert_allclose(f.alpha(), want.alpha, atol=1e-12)


def test_batch_api_gives_the_online_numbers(small_bank, small_data):
    p = small_bank.hsmm
    x = features(small_data["P"].pos[:3], small_data.dt)  # (3, T, D)
    batch = recognize_batch(p, x)
    for n in range(3):
        f = LetterFilter(p)
        for t in range(x.shape[1]):
            r = f.update(x[n, t])
            np.testing.assert_allclose(batch.posterior[n, t], r.posterior, atol=1e-12)
            np.testing.assert_array_equal(batch.state[n, t], r.state)
        np.testing.assert_allclose(batch.log_likelihood[n, -1], r.log_likelihood, rtol=1e-12)


def test_batch_api_in_chunks_keeps_every_sequence_in_its_place(small_bank, small_data):
    """More sequences than one chunk, in a 2-d batch: each row equals its own filter."""
    from teleseg.recognition import online

    p = small_bank.hsmm
    x = np.concatenate([features(small_data[L].pos, small_data.dt) for L in small_bank.labels])
    assert len(x) > online.BATCH_CHUNK
    x = x[:2 * (len(x) // 2)].reshape((2, -1) + x.shape[1:])
    batch = recognize_batch(p, x, dof=3.0)
    assert batch.log_likelihood.shape == x.shape[:-1] + (len(small_bank.labels),)
    for i, n in ((0, 0), (1, x.shape[1] - 1), (1, 5)):
        f = LetterFilter(p, dof=3.0)
        for t in range(x.shape[2]):
            r = f.update(x[i, n, t])
        np.testing.assert_allclose(batch.log_likelihood[i, n, -1], r.log_likelihood, rtol=1e-12)
        np.testing.assert_array_equal(batch.state[i, n, -1], r.state)


def test_reset_starts_a_new_letter(small_bank, small_data):
    p = small_bank.hsmm
    xa = features(small_data["A"].pos[0], small_data.dt)
    xo = features(small_data["O"].pos[0], small_data.dt)
    fresh = LetterFilter(p)
    for t in range(len(xo)):
        want = fresh.update(xo[t])
    f = LetterFilter(p)
    for t in range(len(xa)):
        f.update(xa[t])
    f.reset()
    for t in range(len(xo)):
        got = f.update(xo[t])
    np.testing.assert_allclose(got.log_likelihood, want.log_likelihood, rtol=1e-12)


def test_sensor_noise_model_keeps_recognition_under_noise(small_bank, small_data):
    """Noise like the paper's (U(-2,2) cm, U(-20,20) cm/s): the noise-aware filter
    recognizes full letters that the noise-blind one can miss."""
    rng = np.random.default_rng(5)
    p = small_bank.hsmm
    noise = SensorNoise.uniform(small_bank.kinds, pos=2.0, vel=20.0)
    np.testing.assert_allclose(noise.variances, [4 / 3, 4 / 3, 400 / 3, 400 / 3])
    ok_aware = ok_blind = n = 0
    for i, lab in enumerate(small_bank.labels):
        x = features(small_data[lab].pos, small_data.dt)
        x = x + np.concatenate([rng.uniform(-2, 2, x.shape[:-1] + (2,)),
                                rng.uniform(-20, 20, x.shape[:-1] + (2,))], -1)
        aware = recognize_batch(p, x, noise=noise).posterior[:, -1].argmax(-1)
        blind = recognize_batch(p, x).posterior[:, -1].argmax(-1)
        ok_aware += int(np.sum(aware == i))
        ok_blind += int(np.sum(blind == i))
        n += len(x)
    assert ok_aware / n >= 0.95
    assert ok_aware >= ok_blind


def test_prior_shifts_the_posterior(small_bank, small_data):
    p = small_bank.hsmm
    L = len(small_bank.labels)
    x = features(small_data["O"].pos[0], small_data.dt)[:5]
    flat = LetterFilter(p)
    prior = np.full(L, 0.1 / (L - 1))
    prior[small_bank.index("C")] = 0.9
    biased = LetterFilter(p, prior=prior)
    for t in range(5):
        a, b = flat.update(x[t]), biased.update(x[t])
    c = small_bank.index("C")
    assert b.posterior[c] > a.posterior[c]
    np.testing.assert_allclose(a.log_likelihood, b.log_likelihood)


def test_bad_input(small_bank):
    f = LetterFilter(small_bank.hsmm)
    with pytest.raises(ValueError, match="shape"):
        f.update(np.zeros(3))
    with pytest.raises(ValueError, match="NaN"):
        f.update(np.array([0, np.nan, 0, 0]))
    with pytest.raises(ValueError, match="prior"):
        LetterFilter(small_bank.hsmm, prior=np.ones(3))
    with pytest.raises(ValueError, match="sensor noise"):
        LetterFilter(small_bank.hsmm, noise=SensorNoise(np.ones(2)))
    assert f.t == 0  # nothing was consumed by the refused samples


def test_commit_rule_window_threshold_and_reset():
    rule = CommitRule(window=3)
    seq = [1, 1, 2, 2, 2, 2, 1]
    fired = [rule.update(s) for s in seq]
    assert fired == [None, None, None, None, 2, None, None]
    assert rule.committed == 2 and rule.commit_t == 5
    rule.reset()
    assert rule.committed is None
    strict = CommitRule(window=2, threshold=0.9)
    assert [strict.update(0, p) for p in (0.5, 0.6, 0.95)] == [None, None, 0]
    late = CommitRule(window=1, min_samples=3)
    assert [late.update(4) for _ in range(3)] == [None, None, 4]
    with pytest.raises(ValueError, match="window"):
        CommitRule(window=0)
    with pytest.raises(ValueError, match="threshold"):
        CommitRule(threshold=1.5)


def test_a_sample_beyond_every_model_is_refused_and_loses_nothing(small_bank, small_data):
    f = LetterFilter(small_bank.hsmm)
    x = features(small_data["A"].pos[0], small_data.dt)
    for t in range(10):
        before = f.update(x[t])
    with pytest.raises(ValueError, match="refused"):
        f.update(np.array([1e160, 0.0, 0.0, 0.0]))
    assert f.t == 10
    np.testing.assert_array_equal(f.result().log_likelihood, before.log_likelihood)
    after = f.update(x[10])
    assert np.all(np.isfinite(after.posterior))
    with pytest.raises(ValueError, match="finite"):
        CommitRule().update(0, float("nan"))
