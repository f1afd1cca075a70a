"""The Remote's online recognizer against the HSMM oracles (log space, brute force, the pure
reference step), its two engines against each other, and the commit rule."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from teleseg.data.features import features
from teleseg.models import hsmm
from teleseg.models.gaussian import log_student_t
from teleseg.recognition import CommitRule, LetterFilter, SensorNoise, recognize_batch
from teleseg.recognition.engine import numba_available

from .test_hsmm import brute_force


def _stack(params_list):
    return hsmm.HSMMParams(*(np.stack([getattr(p, f) for p in params_list]) for f in
                             ("initial_probs", "transition_matrix", "means", "covs",
                              "duration_pmf")))


ENGINES = ["numpy", pytest.param("numba", marks=pytest.mark.skipif(
    not numba_available(), reason="numba not installed (the fast extra)"))]


def _oracle(p, x, noise=None, dof=np.inf):
    """Prefix log-likelihoods (T, L), filtered state probabilities (T, L, K) and the last
    alpha of the log-space oracle, with the emissions the filter uses."""
    covs = p.covs if noise is None else p.covs + np.diag(noise.variances)
    ll = log_student_t(x[None], p.means, covs, dof)  # (L, T, K); dof inf: the Gaussian
    r = hsmm.log_forward_filter(p, ll)
    return r.prefix_loglik.T, np.swapaxes(r.filtered_probs, 0, 1), np.exp(r.log_alpha)


def _check_against_oracle(f, x, p, noise=None, dof=np.inf, rtol=1e-9):
    want_ll, want_probs, want_alpha = _oracle(p, x, noise, dof)
    f.reset()
    for t in range(len(x)):
        r = f.update(x[t])
        np.testing.assert_allclose(r.log_likelihood, want_ll[t], rtol=rtol, atol=0)
        assert r.top == want_ll[t].argmax()
        np.testing.assert_allclose(f.state_probs(), want_probs[t], atol=1e-9)
    np.testing.assert_allclose(f.alpha(), want_alpha, atol=1e-9)
    return r


@pytest.mark.parametrize("engine", ENGINES)
def test_equals_the_oracles_on_real_letters(small_bank, small_data, engine):
    """Every letter, every prefix: the log-space oracle; and the pure reference step (the
    speed baseline) for the letters near the top (it works in linear space: for letters far
    below, thousands of nats off; the engine is not)."""
    p = small_bank.hsmm
    for lab in ("A", "O", "R"):
        x = features(small_data[lab].pos[-1], small_data.dt)
        f = LetterFilter(p, engine=engine)
        r = _check_against_oracle(f, x, p)
        assert small_bank.labels[r.top] == lab
        f.reset()
        st = hsmm.online_init(p)
        for t in range(len(x)):
            r = f.update(x[t])
            st = hsmm.online_step(p, st, f.log_likelihoods(x[t]))
        near = st.loglik > st.loglik.max() - 50  # the others' terms underflow in it
        np.testing.assert_allclose(r.log_likelihood[near], st.loglik[near], rtol=1e-10)
        np.testing.assert_allclose(f.alpha()[near], st.alpha[near], atol=1e-10)


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("tempo", [0.5, 0.8, 1.25, 2.0])
def test_any_operator_tempo_and_duration_sharpness_gets_the_exact_filter(
        small_bank, small_data, engine, tempo):
    """An operator at 0.5x..2x of the demonstrations, the models at the demonstrations'
    tempo (before the tempo adaptation has seen a letter) or at the operator's, durations
    from the fitted ones down to x1/16, a clean sensor (Student-t) and the noisy one
    (Gaussian): every letter's log-likelihood equals the log-space oracle's."""
    from teleseg.data.features import retimed

    noise = SensorNoise.uniform(small_bank.kinds, small_bank.n_dims, pos=2, vel=20)
    rng = np.random.default_rng(5)
    for scale in (1.0, 1 / 16):
        for model_tempo in sorted({1.0, tempo}):
            p = small_bank.recognition_hsmm(scale, tempo=model_tempo)
            for lab, nz, dof in (("B", None, 3.0), ("R", noise, np.inf)):
                x = features(retimed(small_data[lab].pos[1], tempo), small_data.dt)
                if nz is not None:
                    x = x + rng.uniform(-1, 1, x.shape) * nz.half_widths
                _check_against_oracle(LetterFilter(p, noise=nz, dof=dof, engine=engine), x, p,
                                      nz, dof)


def test_real_letters_at_the_extreme_tempi_equal_the_log_space_oracle(letters2d):
    """2Dletters, the regime the old filter was 100+ nats off in (operators at 0.5x and 2x,
    durations x1/16, the noisy sensor's Gaussian emissions): every letter's log-likelihood
    at every prefix equals the log-space oracle's, with both engines."""
    from teleseg.bench.recognition import paper_sensor
    from teleseg.cloud.train import TrainConfig, train_bank
    from teleseg.data.dataset import Dataset
    from teleseg.data.features import retimed

    train, test = Dataset("2D", {k: letters2d[k] for k in "BMOWZ"}).split(8)
    bank = train_bank(train, TrainConfig(max_iter=10))
    sensor = paper_sensor(bank.kinds, bank.n_dims)
    rng = np.random.default_rng(0)
    engines = ["numpy"] + (["numba"] if numba_available() else [])
    for tempo in (0.5, 2.0):
        p = bank.recognition_hsmm(1 / 16)
        for lab in "MW":
            x = features(retimed(test[lab].pos[1], tempo), test.dt, bank.kinds)
            xn = x + rng.uniform(-1, 1, x.shape) * sensor.half_widths
            for engine in engines:
                _check_against_oracle(LetterFilter(p, noise=sensor, engine=engine), xn, p,
                                      sensor)
                _check_against_oracle(LetterFilter(p, dof=3.0, engine=engine), x, p, None, 3.0)


def _random_letters(rng, L, K, dmax, D=1, chain=True, spread=1.0):
    """L random HSMMs: chains (the last state re-enters itself) or any transitions, pmfs
    with zeros, initial probabilities with zeros, emissions ``spread`` apart."""
    pmf = rng.dirichlet(np.ones(dmax), size=(L, K)) * (rng.random((L, K, dmax)) < 0.7)
    pmf[..., rng.integers(dmax)] += 1e-3  # every state has some duration
    pmf /= pmf.sum(-1, keepdims=True)
    if chain:
        A = np.tile(np.eye(K, k=1), (L, 1, 1))
        A[:, -1, -1] = 1.0
        pi = np.zeros((L, K))
        pi[:, 0] = 1.0
    else:
        A = rng.dirichlet(np.ones(K), size=(L, K)) * (rng.random((L, K, K)) < 0.8)
        A[..., 0] += 1e-3
        A /= A.sum(-1, keepdims=True)
        pi = rng.dirichlet(np.ones(K), size=L) * (rng.random((L, K)) < 0.7)
        pi[:, -1] += 1e-3
        pi /= pi.sum(-1, keepdims=True)
    means = rng.normal(size=(L, K, D)) * spread
    covs = np.tile(np.eye(D), (L, K, 1, 1)) * rng.uniform(0.05, 1.0, (L, K, 1, 1))
    return hsmm.HSMMParams(pi, A, means, covs, pmf)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 100_000), K=st.integers(1, 3), dmax=st.integers(1, 4),
       T=st.integers(1, 5), chain=st.booleans())
def test_property_equals_brute_force(seed, K, dmax, T, chain):
    """Tiny random letter banks (one-state letters, letters that cannot start, any
    transitions): every prefix's log-likelihood equals the enumeration of every path."""
    rng = np.random.default_rng(seed)
    p = _random_letters(rng, 3, K, dmax, chain=chain)
    if rng.random() < 0.3:  # a letter that cannot start
        p = dataclasses.replace(p, initial_probs=np.where(np.arange(3)[:, None] == 0, 0.0,
                                                          p.initial_probs))
    x = rng.normal(size=(T, 1)) * 2
    ll = log_student_t(x[None], p.means, p.covs, np.inf)  # (L, T, K)
    for engine in ["numpy"] + (["numba"] if numba_available() else []):
        f = LetterFilter(p, engine=engine)
        for t in range(T):
            r = f.update(x[t])
            for i in range(3):
                want = brute_force(p[i], ll[i, :t + 1])[0] if p.initial_probs[i].sum() else -np.inf
                if np.isfinite(want):
                    np.testing.assert_allclose(r.log_likelihood[i], want, rtol=1e-9)
                else:
                    assert r.log_likelihood[i] == -np.inf


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 100_000), K=st.integers(1, 4), dmax=st.integers(2, 30),
       T=st.integers(20, 80), spread=st.sampled_from([1.0, 10.0, 60.0]),
       chain=st.booleans())
def test_property_equals_the_log_space_oracle_where_doubles_underflow(seed, K, dmax, T,
                                                                       spread, chain):
    """Emissions hundreds of nats apart and long sequences on sharp and ragged durations:
    every path's probability is far below the smallest double, and nothing may be lost."""
    rng = np.random.default_rng(seed)
    p = _random_letters(rng, 3, K, dmax, chain=chain, spread=spread)
    x = rng.normal(size=(T, 1)) * spread
    want, _, want_alpha = _oracle(p, x)
    fs = [LetterFilter(p, engine=e) for e in ["numpy"] + (["numba"] if numba_available()
                                                          else [])]
    for t in range(T):
        for f in fs:
            r = f.update(x[t])
            np.testing.assert_allclose(r.log_likelihood, want[t], rtol=1e-9)
    for f in fs:
        np.testing.assert_allclose(f.alpha(), want_alpha, atol=1e-9)


@pytest.mark.skipif(not numba_available(), reason="numba not installed (the fast extra)")
def test_the_two_engines_give_the_same_numbers(small_bank, small_data):
    p = small_bank.recognition_hsmm(0.125)
    noise = SensorNoise.uniform(small_bank.kinds, small_bank.n_dims, pos=2, vel=20)
    x = features(small_data["P"].pos[:4], small_data.dt)
    x = x + np.random.default_rng(1).uniform(-1, 1, x.shape) * noise.half_widths
    a = recognize_batch(p, x, noise=noise, engine="numba")
    b = recognize_batch(p, x, noise=noise, engine="numpy")
    np.testing.assert_allclose(a.log_likelihood, b.log_likelihood, rtol=1e-12)
    np.testing.assert_allclose(a.posterior, b.posterior, atol=1e-12)
    np.testing.assert_array_equal(a.state, b.state)


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("tempo", [0.8, 1.25])
def test_the_filter_hands_the_synthesizer_an_alpha_of_its_own_model(small_bank, small_data,
                                                                     engine, tempo):
    """At any tempo the filter's alpha fits ``bank.letter_hsmm(label, tempo=...)`` (the same
    model as ``f.params[i]``), the synthesizer takes it, and it means what the oracle's
    alpha means: the same predicted states."""
    from teleseg.data.features import retimed
    from teleseg.synthesis.reference import predict_state_marginals, synthesize

    bank = small_bank.with_calibration({"duration_scale": 0.25, "dof": 3.0})
    f = LetterFilter.from_bank(bank, tempo=tempo, engine=engine)
    lab = "P"
    i = bank.index(lab)
    model = bank.letter_hsmm(lab, tempo=tempo, duration_scale=bank.duration_scale)
    for name in ("initial_probs", "transition_matrix", "means", "covs", "duration_pmf"):
        np.testing.assert_array_equal(getattr(model, name), getattr(f.params[i], name))
    assert bank.letter_hsmm(lab).max_duration == small_bank.hsmm.max_duration
    if tempo < 1:
        assert model.max_duration > small_bank.hsmm.max_duration  # what did not fit before
    x = features(retimed(small_data[lab].pos[0], tempo), small_data.dt)
    n = len(x) // 2
    for t in range(n):
        f.update(x[t])
    alpha = f.alpha()[i]
    ll = log_student_t(x[None, :n], model.means, model.covs, 3.0)
    want = np.exp(hsmm.log_forward_filter(model, ll[0]).log_alpha)
    np.testing.assert_allclose(alpha, want, atol=1e-10)
    np.testing.assert_allclose(predict_state_marginals(model, alpha, 60),
                               hsmm.predict_states(model, want, 60), atol=1e-9)
    tr = synthesize(model, alpha, 60, small_data[lab].pos[0, n - 1], small_data.dt)
    assert np.all(np.isfinite(tr.positions))


def test_a_letter_that_cannot_start_changes_nothing_for_the_others(small_bank, small_data):
    p0 = small_bank.recognition_hsmm(0.125)
    pi = p0.initial_probs.copy()
    pi[0] = 0.0
    p = dataclasses.replace(p0, initial_probs=pi)
    noise = SensorNoise.uniform(small_bank.kinds, small_bank.n_dims, pos=2, vel=20)
    rng = np.random.default_rng(5)
    for engine in ["numpy"] + (["numba"] if numba_available() else []):
        for lab in ("B", "R"):
            x = features(small_data[lab].pos[-1], small_data.dt)
            x = x + rng.uniform(-1, 1, x.shape) * noise.half_widths
            f = LetterFilter(p, noise=noise, engine=engine)
            g = LetterFilter(p0, noise=noise, engine=engine)
            for t in range(len(x)):
                r, q = f.update(x[t]), g.update(x[t])
                assert r.log_likelihood[0] == -np.inf and r.posterior[0] == 0.0
                np.testing.assert_allclose(r.log_likelihood[1:], q.log_likelihood[1:],
                                           rtol=1e-12)


@pytest.mark.parametrize("engine", ENGINES)
def test_sessions_reset_and_update_on_their_own(small_bank, small_data, engine):
    """A server's batch: sessions start letters at different times and get samples at
    different ticks; each session's numbers are those of its own filter."""
    p = small_bank.recognition_hsmm(0.25)
    xs = [features(small_data[lab].pos[0], small_data.dt) for lab in ("A", "O", "R")]
    f = LetterFilter(p, batch_shape=(3,), dof=3.0, engine=engine)
    alone = [LetterFilter(p, dof=3.0, engine=engine) for _ in range(3)]
    pos = [0, 0, 0]
    rng = np.random.default_rng(2)
    for tick in range(150):
        if tick == 40:  # session 1 starts a new letter
            f.reset([1])
            alone[1].reset()
            pos[1] = 0
        active = np.flatnonzero(rng.random(3) < 0.7)
        if not active.size:
            continue
        r = f.update(np.stack([xs[s][pos[s] % len(xs[s])] for s in active]), sessions=active)
        for row, s in enumerate(active):
            want = alone[s].update(xs[s][pos[s] % len(xs[s])])
            np.testing.assert_allclose(r.log_likelihood[row], want.log_likelihood, rtol=1e-12)
            np.testing.assert_allclose(r.posterior[row], want.posterior, atol=1e-12)
            pos[s] += 1
    np.testing.assert_array_equal(f.t, [a.t for a in alone])
    with pytest.raises(ValueError, match="once"):
        f.update(np.zeros((2, 4)), sessions=[0, 0])
    with pytest.raises(ValueError, match="below 3"):
        f.reset([3])
    with pytest.raises(ValueError, match="1-d batch"):
        LetterFilter(p, engine=engine).reset([0])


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


def test_batch_api_in_chunks_keeps_every_sequence_in_its_place(small_bank, small_data,
                                                                 monkeypatch):
    """More sequences than one chunk, in a 2-d batch: each row equals its own filter."""
    from teleseg.recognition import online

    monkeypatch.setattr(online, "BATCH_CHUNK", 16)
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
