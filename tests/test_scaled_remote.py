"""The scale-marginalized recognizer in the Remote (teleseg.recognition.scaled,
``Remote(..., scales=...)``): the batch recognizer's numbers online, and nothing changed with
the option off."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.data.features import features
from teleseg.protocols.remote import PROTOCOLS
from teleseg.recognition import LetterFilter, adapt
from teleseg.recognition.novelty import batch_filler, calibrate_novelty, known_mask
from teleseg.recognition.online import recognize_batch
from teleseg.recognition.scaled import ScaledLetterFilter


@pytest.fixture(scope="module")
def cal_bank(small_bank):
    return small_bank.with_calibration({"temperature": 20.0, "dof": 3.0,
                                        "duration_scale": 0.5})


def _drawn(pos, scale, shift):
    """A letter drawn ``scale`` times as big (about its start) and elsewhere."""
    return pos[0] + scale * (pos - pos[0]) + np.asarray(shift)


def _feed(remote, pos, x):
    """Every sample to the Remote, its velocity the batch features' (the same inputs)."""
    remote.reset()
    dt = remote.bank.dt
    steps = [remote.observe(t * dt, pos[t], x[t, 2:4]) for t in range(len(pos))]
    return steps


def test_remote_with_scales_gives_the_batch_recognizers_posteriors(cal_bank, small_data):
    rb = adapt.relative_bank(cal_bank)
    r = PROTOCOLS["II"](cal_bank, scales=adapt.SCALES, adapt_tempo=False)
    assert isinstance(r.filter, ScaledLetterFilter)
    for L, scale, shift in (("B", 1.3, (2.0, -1.5)), ("O", 0.78, (-3.0, 1.0))):
        pos = _drawn(small_data[L].pos[5], scale, shift)
        x = features(adapt.to_relative(pos), cal_bank.dt, cal_bank.kinds)
        steps = _feed(r, pos, x)
        ref = adapt.recognize_scale_invariant(rb, x)
        np.testing.assert_allclose([s.log_likelihood for s in steps], ref.log_likelihood,
                                   rtol=1e-9, atol=1e-7)
        np.testing.assert_allclose([s.posterior for s in steps], ref.posterior, atol=1e-9)
        np.testing.assert_array_equal([s.state for s in steps], ref.state)
        np.testing.assert_array_equal([s.top for s in steps], ref.posterior.argmax(-1))
        assert cal_bank.labels[int(steps[-1].top)] == L
    assert np.array_equal(r.filter.result().posterior, steps[-1].posterior)
    # size invariance: an O drawn at the bank's size and at the grid's 1.33x keeps its lead
    # over the other letters (the plain relative filter loses a fifth of it)
    pos = small_data["O"].pos[5]
    m = cal_bank.index("O")

    def lead(ll):
        return ll[m] - np.delete(ll, m).max()

    scaled, plain = [], []
    for s in (1.0, adapt.SCALES[-1]):
        p = _drawn(pos, s, (0.0, 0.0))
        x = features(adapt.to_relative(p), cal_bank.dt, cal_bank.kinds)
        scaled.append(lead(_feed(r, p, x)[-1].log_likelihood))
        plain.append(lead(recognize_batch(rb.recognition_hsmm(), x, dof=3.0).log_likelihood[-1]))
    assert abs(scaled[1] - scaled[0]) < 0.05 * abs(plain[1] - plain[0])
    assert plain[1] < 0.9 * plain[0]


def test_remote_without_scales_is_the_plain_filter(cal_bank, small_data):
    """The option off: the bank's own filter, absolute positions, the batch numbers (what the
    simulated demo and every protocol ran before)."""
    r = PROTOCOLS["II"](cal_bank, adapt_tempo=False)
    assert type(r.filter) is LetterFilter and r.scales is None and not r._relative
    pos = small_data["C"].pos[4]
    x = features(pos, cal_bank.dt, cal_bank.kinds)
    steps = _feed(r, pos, x)
    ref = recognize_batch(cal_bank.recognition_hsmm(), x, temperature=cal_bank.temperature,
                          dof=cal_bank.dof)
    np.testing.assert_array_equal([s.log_likelihood for s in steps], ref.log_likelihood)
    np.testing.assert_array_equal([s.posterior for s in steps], ref.posterior)


def test_the_gate_and_the_tempo_work_with_scales(cal_bank, small_data):
    """The novelty gate of a scaled Remote uses the filler over every scaled state, as
    calibrate_novelty(scales=...) does: online it says what known_mask says offline; and a new
    tempo rebuilds the scaled filter at that tempo."""
    rb = adapt.relative_bank(cal_bank)
    labels = cal_bank.labels
    tr = np.concatenate([small_data[L].pos[:4] for L in labels])
    y = np.repeat(np.arange(len(labels)), 4)
    xt = features(adapt.to_relative(tr), cal_bank.dt, cal_bank.kinds)
    nov = calibrate_novelty(rb, xt, y, scales=adapt.SCALES)
    r = PROTOCOLS["II"](cal_bank, scales=adapt.SCALES, novelty=nov, adapt_tempo=False)
    pos = _drawn(small_data["R"].pos[5], 1.2, (1.0, 1.0))
    x = features(adapt.to_relative(pos), cal_bank.dt, cal_bank.kinds)
    known = []
    r.reset()
    for t in range(len(pos)):
        s = r.observe(t * cal_bank.dt, pos[t], x[t, 2:4])
        known.append(r.gate.known)
        assert (s.posterior.sum() > 0) == r.gate.known, t
    ref = adapt.recognize_scale_invariant(rb, x)
    fill = batch_filler(adapt.scaled_params(rb.recognition_hsmm(), adapt.SCALES), x, rb.dof)
    expect = known_mask(ref.log_likelihood, fill, ref.log_likelihood.argmax(-1), nov)
    np.testing.assert_array_equal(known, expect)
    assert any(known)
    # the tempo: after a letter drawn fast, the next is recognized with models at that tempo
    rt = PROTOCOLS["II"](cal_bank, scales=adapt.SCALES)
    fast = small_data["B"].pos[5][::2]
    xf = features(adapt.to_relative(fast), cal_bank.dt, cal_bank.kinds)
    _feed(rt, fast, xf)
    rt.on_end((len(fast) - 1) * cal_bank.dt, fast[-1])
    rt.reset()
    assert isinstance(rt.filter, ScaledLetterFilter) and rt.filter.tempo == rt.tempo.tempo > 1.0
    f = ScaledLetterFilter(rb, adapt.SCALES, tempo=rt.filter.tempo)
    np.testing.assert_array_equal(rt.filter.inner.params.duration_pmf,
                                  f.inner.params.duration_pmf)
