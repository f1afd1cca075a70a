"""Spatial adaptation (shared affine map, start-relative models), MAP adaptation from recorded
letters, and the novelty gate (teleseg.recognition.adapt / novelty), also inside the Remote."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.data.dataset import Dataset, Demos
from teleseg.data.features import features
from teleseg.protocols.remote import PROTOCOLS
from teleseg.recognition import adapt
from teleseg.recognition.novelty import NoveltyGate, batch_filler, calibrate_novelty, known_mask
from teleseg.recognition.online import recognize_batch


def _transform(pos, A, shift):
    return pos @ np.asarray(A).T + shift


def test_relative_bank_starts_every_letter_at_the_origin(small_bank, small_data):
    rb = adapt.relative_bank(small_bank)
    starts = adapt.letter_starts(small_bank)
    for m, L in enumerate(small_bank.labels):
        np.testing.assert_allclose(starts[m], small_data[L].pos[:, 0].mean(0))
    np.testing.assert_allclose(rb.hsmm.means[:, :, :2], small_bank.hsmm.means[:, :, :2]
                               - starts[:, None])
    np.testing.assert_array_equal(rb.hsmm.means[:, :, 2:], small_bank.hsmm.means[:, :, 2:])
    assert rb.data["relative"] and adapt.relative_bank(rb) is rb


def test_estimate_affine_recovers_a_writers_map(small_bank, small_data):
    """Letters drawn through a known map (and shifted: the start does not matter) give that
    map back from three of them, far closer than the identity."""
    A = np.array([[1.2, 0.25], [0.0, 0.85]])
    rb = adapt.relative_bank(small_bank)
    letters = []
    for L in ("B", "O", "R"):
        pos = _transform(small_data[L].pos[0], A, (2.5, -1.0))
        letters.append((small_bank.index(L), features(adapt.to_relative(pos), small_bank.dt,
                                                      small_bank.kinds)))
    est = adapt.estimate_affine(rb.recognition_hsmm(1.0), letters, small_bank.kinds,
                                prior_samples=20.0)
    assert np.abs(est - A).max() < 0.1 < np.abs(np.eye(2) - A).max()
    assert np.array_equal(adapt.estimate_affine(rb.hsmm, [], small_bank.kinds), np.eye(2))


def test_remote_adapts_in_space_and_does_not_care_where_a_letter_starts(small_bank,
                                                                        small_data):
    dt = small_bank.dt
    A = np.array([[1.25, 0.2], [0.0, 0.8]])
    r = PROTOCOLS["II"](small_bank, adapt_space=True, adapt_tempo=False)
    for j, L in enumerate(("B", "C", "O")):
        pos = _transform(small_data[L].pos[1], A, (3.0 * (-1) ** j, 2.0))
        vel = np.gradient(pos, dt, axis=0)
        r.reset()
        for t in range(len(pos)):
            r.on_sample(t * dt, pos[t], vel[t])
        r.on_end((len(pos) - 1) * dt, pos[-1])
    # well on the way from the identity (the prior is worth one letter)
    assert r.space.n_letters == 3
    assert np.abs(r.space.A - A).max() < 0.7 * np.abs(np.eye(2) - A).max()
    # the next letter, drawn at two places: the same recognition
    lls = []
    for shift in ((-3.0, 3.0), (3.0, -2.0)):
        pos = _transform(small_data["P"].pos[2], A, shift)
        vel = np.gradient(pos, dt, axis=0)
        r.reset()
        for t in range(len(pos)):
            step = r.observe(t * dt, pos[t], vel[t])
        lls.append(step.log_likelihood)
        assert small_bank.labels[int(step.top)] == "P"
    np.testing.assert_allclose(lls[0], lls[1], rtol=1e-9, atol=1e-6)
    assert PROTOCOLS["II"](small_bank).space is None  # off by default


def test_map_adapt_moves_the_bank_toward_the_operator_quickly(small_bank, small_data):
    """Recorded letters of a new hand (a map and a slower middle): the adapted bank explains
    the operator's other letters far better, and more recordings move it further."""
    A = np.array([[0.8, -0.2], [0.1, 1.2]])
    dt = small_bank.dt
    rb = adapt.relative_bank(small_bank)
    rec = {L: Demos(L, _transform(small_data[L].pos[:3], A, (1.0, 1.0)), dt, ("a", "b", "c"))
           for L in small_bank.labels}
    test = np.stack([_transform(small_data[L].pos[4], A, (0.0, 0.0)) for L in small_bank.labels])
    x = features(adapt.to_relative(test), dt, small_bank.kinds)
    diag = np.arange(len(small_bank.labels))

    def fit(b):
        r = recognize_batch(b.recognition_hsmm(), x, dof=3.0)
        return r.log_likelihood[diag, -1, diag].mean()

    b1 = adapt.map_adapt(rb, Dataset("r", {L: d.subset([0]) for L, d in rec.items()}))
    b3 = adapt.map_adapt(rb, Dataset("r", rec))
    assert fit(b3) > fit(b1) > fit(rb) + 50.0
    # the HMM alignment (the default, as the Cloud's Baum-Welch) and the full HSMM smoother
    # move the bank alike
    b3s = adapt.map_adapt(rb, Dataset("r", rec), alignment="hsmm")
    assert fit(b3s) > fit(b1)
    assert abs(fit(b3) - fit(b3s)) < 0.25 * (fit(b3) - fit(rb))
    info = b3.training["map_adaptation"]
    assert info["recorded_per_label"] == {L: 3 for L in rec}
    assert info["alignment"] == "hmm" and b3s.training["map_adaptation"]["alignment"] == "hsmm"
    b3.to_bytes()  # still a valid bank (covariances positive definite, pmfs normalized)
    with pytest.raises(ValueError, match="not in the bank"):
        adapt.map_adapt(rb, Dataset("r", {"Z": rec["A"]}))
    with pytest.raises(ValueError, match="alignment"):
        adapt.map_adapt(rb, Dataset("r", rec), alignment="viterbi")


def _x(bank, pos):
    return features(adapt.to_relative(pos), bank.dt, bank.kinds)


def test_novelty_gate_knows_the_bank_and_not_a_scribble(small_bank, small_data):
    from teleseg.bench.writers import pauses, scribbles

    rb = adapt.relative_bank(small_bank).with_calibration(
        {"temperature": 20.0, "dof": 3.0, "duration_scale": 0.5})
    labels = rb.labels
    pos = np.concatenate([small_data[L].pos for L in labels])
    y = np.concatenate([np.full(small_data[L].n_demos, i) for i, L in enumerate(labels)])
    cal = calibrate_novelty(rb, _x(rb, pos), y)
    rng = np.random.default_rng(0)
    T = pos.shape[1]
    odd = np.concatenate([scribbles(10, rng, T), pauses(10, rng, T)])
    params = rb.recognition_hsmm()
    known = {}
    for name, p in (("bank", pos), ("odd", odd)):
        x = _x(rb, p)
        r = recognize_batch(params, x, temperature=rb.temperature, dof=rb.dof)
        top = r.log_likelihood.argmax(-1)
        known[name] = known_mask(r.log_likelihood, batch_filler(params, x, rb.dof), top, cal)
        if name == "bank":  # the online gate steps to the same answers
            gate = NoveltyGate(cal)
            f = PROTOCOLS["direct"](rb, adapt_tempo=False).filter
            f.reset()
            for t in range(T):
                step = f.update(x[0, t])
                gate.update(f, x[0, t], step)
                assert gate.known == known["bank"][0, t]
                post = gate.apply(step).posterior
                assert np.isclose(post.sum(), 1.0 if gate.known else 0.0)
    assert known["bank"].mean() >= 0.6 and known["odd"].mean() <= 0.2
    # the open-set wait: the same gate, and nothing known before the top letter is half through
    from teleseg.recognition.novelty import progress_mask, with_min_progress

    gate = NoveltyGate(with_min_progress(cal, rb, 0.5))
    f = PROTOCOLS["direct"](rb, adapt_tempo=False).filter
    f.reset()
    x = _x(rb, pos[:1])
    r = recognize_batch(params, x, temperature=rb.temperature, dof=rb.dof)
    top = r.log_likelihood.argmax(-1)
    want = known["bank"][:1] & progress_mask(top, rb.expected_lengths, 0.5)
    seen = []
    for t in range(T):
        step = f.update(x[0, t])
        seen.append(gate.update(f, x[0, t], step))
    assert seen == want[0].tolist() and any(seen) and not any(seen[:int(0.4 * T)])
    with pytest.raises(ValueError, match="expected_lengths"):
        NoveltyGate(dict(cal, min_progress=0.5))


def test_scale_grid_makes_a_bigger_or_smaller_letter_as_likely_as_the_bank_size(small_bank,
                                                                                small_data):
    """Within a letter, its size: a letter drawn 1.33x (or 0.77x) about its start is explained
    by the scale-invariant recognizer about as well as the same letter at the bank's size (up
    to the scaling's Jacobian), far better than by the plain relative models, and recognized;
    scale 1 alone is the plain filter."""
    rb = adapt.relative_bank(small_bank)
    p = rb.recognition_hsmm()
    one = adapt.scaled_params(p, (1.0,))
    assert np.array_equal(one.means, p.means) and np.array_equal(one.covs, p.covs)
    grid = adapt.scaled_params(p, adapt.SCALES)
    S = len(adapt.SCALES)
    assert grid.means.shape[0] == len(rb.labels) * S
    j = int(np.argmin(np.abs(np.log(adapt.SCALES) - np.log(1.33))))
    assert np.allclose(grid.means[S + j], p.means[1] * adapt.SCALES[j])
    pos = np.stack([small_data[L].pos[5] for L in rb.labels])
    diag = np.arange(len(rb.labels))
    plain = recognize_batch(p, _x(rb, pos), dof=3.0).log_likelihood[diag, -1, diag]
    base = adapt.recognize_scale_invariant(rb, _x(rb, pos)).log_likelihood[diag, -1, diag]
    for s in (1.33, 0.77):
        big = pos[:, :1] + s * (pos - pos[:, :1])
        inv = adapt.recognize_scale_invariant(rb, _x(rb, big))
        ll = inv.log_likelihood[diag, -1, diag]
        ll_plain = recognize_batch(p, _x(rb, big), dof=3.0).log_likelihood[diag, -1, diag]
        assert np.all(ll > ll_plain + 20.0)
        # as well as at the bank's size, up to the Jacobian of the scaling (shared by letters)
        jac = pos.shape[1] * rb.n_features * np.log(s)
        assert np.mean(ll) + jac > np.mean(base) - 0.1 * abs(np.mean(base) - np.mean(ll_plain))
        assert np.mean(inv.posterior[diag, -1, diag]) > 0.9
    assert np.mean(base) >= np.mean(plain) - np.log(S) - 1.0
    with pytest.raises(ValueError, match="scales"):
        adapt.scaled_params(p, (1.0, -1.0))


def test_progress_mask_waits_until_the_top_letter_is_that_far_through():
    from teleseg.recognition.novelty import progress_mask

    top = np.array([[0, 0, 0, 0, 1, 1, 1, 1]])
    m = progress_mask(top, np.array([4.0, 16.0]), 0.5)
    assert m.tolist() == [[False, True, True, True, False, False, False, True]]
    assert progress_mask(top, np.array([4.0, 16.0]), 0.0).all()


def test_map_components_read_a_writers_hand_back():
    import dataclasses

    from teleseg.data.writers import writer_style

    for w in range(6):
        st = dataclasses.replace(writer_style(w, seed=7), slant=0.1 * w - 0.25)
        c = adapt.map_components(st.linear())
        assert c["slant"] == pytest.approx(st.slant, abs=1e-12)
        assert c["size"] == pytest.approx(st.size, rel=1e-12)
        assert c["aspect"] == pytest.approx(st.aspect, rel=1e-12)
        assert c["rotation"] == pytest.approx(st.rotation, abs=1e-9)
    with pytest.raises(ValueError, match="mirrors"):
        adapt.map_components(np.diag([1.0, -1.0]))


def test_the_remote_learns_a_writers_slant_from_finished_letters(small_bank):
    """Generated writers (development seed 7) who differ only in slant (-0.3, 0, 0.3; the
    same hand, shapes and random draws otherwise): after six finished letters, the slant of
    the Remote's shared map is each one's within 0.1, and it orders them."""
    import dataclasses

    from teleseg.data.writers import writer_letter, writer_style

    dt = small_bank.dt
    style = writer_style(5, seed=7)
    slants = (-0.3, 0.0, 0.3)
    got = []
    for slant in slants:
        hand = dataclasses.replace(style, slant=slant)
        r = PROTOCOLS["II"](small_bank, adapt_space=True, adapt_tempo=False)
        for L in ("B", "O", "R", "C", "P", "A"):
            pos = writer_letter(L, 5, 1, 120, dt, seed=7, style=hand).pos[0]
            vel = np.gradient(pos, dt, axis=0)
            r.reset()
            for t in range(len(pos)):
                r.on_sample(t * dt, pos[t], vel[t])
            r.on_end((len(pos) - 1) * dt, pos[-1])
        assert r.space.n_letters >= 5  # (a letter recognized below 0.9 at pen-up is not used)
        got.append(adapt.map_components(r.space.A)["slant"])
    assert np.abs(np.array(got) - slants).max() < 0.1, got
    assert got[0] < got[1] < got[2] and got[2] - got[0] > 0.4
    # the identity's slant is 0: without the map, every hand would read as upright
    assert adapt.map_components(np.eye(2))["slant"] == 0.0
