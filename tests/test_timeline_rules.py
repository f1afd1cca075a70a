"""The timeline's rules (protocols/timeline.py) on hand-made models, where every case is
visible: the furthest state is capped at the model's last, the forward variable before the
first entry is the prior, the elapsed time is counted in samples of ``dt``, and a state that
has lasted longer than any duration it allows ends at the next sample."""

from __future__ import annotations

import numpy as np

from teleseg.models.hsmm import HSMMParams, initial_alpha
from teleseg.protocols.timeline import alpha_at, entries_from_states, state_at


def _params(initial=(0.5, 0.5), pmf=((0.1, 0.2, 0.3, 0.4), (0.4, 0.3, 0.2, 0.1))):
    """Two states, four durations, a prior that is not a point mass on the first state."""
    pmf = np.asarray(pmf, float)
    K = pmf.shape[0]
    return HSMMParams(np.asarray(initial, float), np.array([[0.0, 1.0], [0.0, 1.0]]),
                      np.zeros((K, 2)), np.tile(np.eye(2), (K, 1, 1)), pmf)


def test_the_timeline_never_names_a_state_past_the_models_last():
    times = np.arange(5) * 0.1
    e = entries_from_states([0, 1, 2, 5, 5], times, n_states=3)
    assert len(e) == 3  # states 0, 1, 2: a state index the model does not have is capped
    np.testing.assert_allclose(e, [0.0, 0.1, 0.2])
    e = entries_from_states([0, 0, 1, 1, 1], times, n_states=3)
    np.testing.assert_allclose(e, [0.0, 0.2])  # the cap does not bind below the last state


def test_the_forward_variable_before_the_first_entry_is_the_prior_and_at_it_the_first_state():
    p = _params()
    prior = initial_alpha(p.initial_probs, p.duration_pmf)
    np.testing.assert_allclose(alpha_at(p, None, 0.3, 0.1), prior)
    np.testing.assert_allclose(alpha_at(p, [], 0.3, 0.1), prior)
    np.testing.assert_allclose(alpha_at(p, [0.5, 1.0], 0.4, 0.1), prior)
    at = alpha_at(p, [0.5, 1.0], 0.5, 0.1)  # at the entry: state 0 just began, for sure
    np.testing.assert_allclose(at[0], p.duration_pmf[0])
    assert at[1].sum() == 0


def test_the_elapsed_time_is_counted_in_samples_of_dt():
    p = _params()
    # one entry, 0.2 s (2 samples) in: p(r | e = 3) ∝ p(d = 3 + r - 1) = pmf[0, 2:]
    a = alpha_at(p, [0.0], 0.2, 0.1)
    np.testing.assert_allclose(a[0, :2], np.array([0.3, 0.4]) / 0.7)
    assert a[0, 2:].sum() == 0 and a[1].sum() == 0
    b = alpha_at(p, [0.0, 0.3], 0.4, 0.1)  # state 1 since 0.3, one sample in: e = 2
    np.testing.assert_allclose(b[1, :3], np.array([0.3, 0.2, 0.1]) / 0.6)
    assert b[0].sum() == 0
    assert state_at([0.0, 0.3], 0.4) == (1, 0.3)


def test_a_state_lasting_longer_than_its_durations_ends_at_the_next_sample():
    p = _params(pmf=((0.5, 0.5, 0.0, 0.0), (0.25, 0.25, 0.25, 0.25)))
    for t in (0.25, 0.3, 2.0):  # past the support of state 0 (e >= 3), and past Dmax
        a = alpha_at(p, [0.0], t, 0.1)
        expected = np.zeros((2, 4))
        expected[0, 0] = 1.0  # a point mass at r = 1, a probability distribution
        np.testing.assert_allclose(a, expected)
        assert a.sum() == 1.0


def test_no_samples_is_the_empty_timeline_whose_forward_variable_is_the_prior():
    # before the first sample no state has been reached: no entries (it used to index the
    # empty times and raise IndexError), and the forward variable of that is the prior
    e = entries_from_states([], [], n_states=3)
    assert e.shape == (0,)
    p = _params()
    np.testing.assert_allclose(alpha_at(p, e, 0.0, 0.1),
                               initial_alpha(p.initial_probs, p.duration_pmf))
