"""The speed-up on demand plans for the short end of the remaining duration
(teleseg.protocols.speedup): its spread, from the states' fitted durations."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.models.hsmm import HSMMParams
from teleseg.protocols.speedup import (
    SHORT_QUANTILE_Z,
    remaining_spread_steps,
    short_remaining_steps,
)
from teleseg.synthesis.reference import expected_remaining_steps


def _chain(pmfs):
    """A left-to-right HSMM through states with duration pmfs ``pmfs`` (the last absorbing)."""
    K = len(pmfs)
    D = max(len(p) for p in pmfs)
    pmf = np.zeros((K, D))
    for i, p in enumerate(pmfs):
        pmf[i, :len(p)] = p
    A = np.eye(K, k=1)
    A[-1, -1] = 1.0
    return HSMMParams(np.eye(K)[0], A, np.zeros((K, 2)), np.tile(np.eye(2), (K, 1, 1)), pmf)


def test_the_spread_adds_the_variances_of_the_states_to_come():
    # durations 1 or 3 samples (variance 1) for each of three states
    p = _chain([[0.5, 0, 0.5]] * 3)
    alpha = np.zeros((3, 3))
    alpha[0, 0] = 1.0  # in state 0, its segment ends now: two more states to come
    assert expected_remaining_steps(p, alpha) == pytest.approx(4.0)
    assert remaining_spread_steps(p, alpha) == pytest.approx(np.sqrt(2.0))
    # the current segment's residual adds its own spread
    alpha = np.zeros((3, 3))
    alpha[0, 0] = alpha[0, 2] = 0.5
    assert remaining_spread_steps(p, alpha) == pytest.approx(np.sqrt(2.0 + 1.0))
    assert short_remaining_steps(p, alpha) == pytest.approx(
        expected_remaining_steps(p, alpha) - SHORT_QUANTILE_Z * np.sqrt(3.0))
    # exact durations: no spread, the mean itself (and never below one sample)
    q = _chain([[0, 1.0]] * 3)
    a = np.zeros((3, 2))
    a[0, 0] = 1.0
    assert remaining_spread_steps(q, a) == 0.0
    assert short_remaining_steps(q, a) == expected_remaining_steps(q, a) == 4.0


def test_the_plan_lasts_its_mean_the_operator_may_be_done_by_the_short_end():
    from teleseg.protocols.speedup import least_speedup

    # a plan of 3 s, an operator who may be done in 2.5 s, 0.5 s ahead: 3 / (2.5 - 0.5 - 0.2)
    assert least_speedup(3.0, 0.5, 2.0, 0.2, operator_remaining_s=2.5) == pytest.approx(3 / 1.8)
    # no lag, the operator as long as the plan: no speed-up needed beyond the margin's
    assert least_speedup(3.0, 0.0, 2.0, 0.0, operator_remaining_s=3.0) == 1.0
    # an operator done before the robot could be, even at the maximum: the maximum
    assert least_speedup(3.0, 0.0, 2.0, 0.2, operator_remaining_s=1.0) == 2.0


def test_the_spread_does_not_depend_on_the_scale_of_the_filter_state():
    # a forward variable is a distribution up to its scale (expected_remaining_steps
    # normalises it too): half or three times the same alpha has the same spread
    p = _chain([[0.5, 0, 0.5], [0.2, 0.3, 0.5], [1.0]])
    alpha = np.zeros((3, 3))
    alpha[0, 0], alpha[0, 2], alpha[1, 1] = 0.3, 0.5, 0.2
    want = remaining_spread_steps(p, alpha)
    # by hand: the current segment ends in r = 0, 1, 2 more samples with 0.3, 0.2, 0.5
    # (variance 2.2 - 1.2^2 = 0.76); from state 0 (mass 0.8) state 1 is still to come,
    # durations 1, 2, 3 with 0.2, 0.3, 0.5 (variance 5.9 - 2.3^2 = 0.61); state 2 lasts 1
    assert want == pytest.approx(np.sqrt(0.76 + 0.8 * 0.61), rel=1e-12)
    for scale in (0.5, 3.0):
        assert remaining_spread_steps(p, scale * alpha) == pytest.approx(want, rel=1e-12)
        assert short_remaining_steps(p, scale * alpha) == pytest.approx(
            short_remaining_steps(p, alpha), rel=1e-12)


def test_the_fit_finishes_a_fifth_of_a_second_early_by_default():
    from teleseg.protocols.speedup import least_speedup

    assert least_speedup(3.0, 0.5, 2.0) == pytest.approx(3.0 / (3.0 - 0.5 - 0.2))
    assert least_speedup(3.0, 0.5, 2.0) == least_speedup(3.0, 0.5, 2.0, margin_s=0.2)


def test_the_delay_exactly_not_hideable_and_maxima_below_one():
    from teleseg.protocols.speedup import least_speedup

    # the operator is done exactly when the robot would have to be (1.0 = 0.5 lag + 0.5
    # margin): nothing hides it, the maximum (no division by a zero time left)
    assert least_speedup(3.0, 0.5, 2.0, 0.5, operator_remaining_s=1.0) == 2.0
    # a maximum below 1 (a slowed-down Edge) is a valid maximum
    assert least_speedup(3.0, 0.5, 0.5, 0.5, operator_remaining_s=1.0) == 0.5
    assert least_speedup(3.0, 0.0, 0.5, 0.0) == 1.0


def test_a_model_without_an_end_has_no_spread():
    # two states that alternate for ever: the states to come have no finite variance to add
    # (expected_remaining_steps refuses such a model); the spread is taken as 0
    p = HSMMParams(np.array([1.0, 0.0]), np.array([[0.0, 1.0], [1.0, 0.0]]), np.zeros((2, 2)),
                   np.tile(np.eye(2), (2, 1, 1)), np.array([[0.5, 0.5], [0.5, 0.5]]))
    alpha = np.array([[1.0, 0.0], [0.0, 0.0]])
    assert remaining_spread_steps(p, alpha) == 0.0


def test_the_short_end_is_at_least_one_sample():
    p = _chain([[0, 1.0]] * 3)
    alpha = np.zeros((3, 2))
    alpha[2, 0] = 1.0  # in the last state, its segment ends now: nothing remains
    assert expected_remaining_steps(p, alpha) == 0.0
    assert short_remaining_steps(p, alpha) == 1.0


def test_a_meta_segment_plans_for_the_shortest_of_its_letters(small_bank):
    from teleseg.models.hsmm import initial_alpha
    from teleseg.protocols import Message
    from teleseg.protocols.speedup import fit_speedup, least_speedup
    from teleseg.protocols.timeline import alpha_at

    bank = small_bank
    msg = Message("segment", 0, 0.0, letter="{B,O}", entries=(0.0,), t_op=0.0, speedup=3.0,
                  segment=1)
    start, lag = 0.1, 0.1
    plans, shorts = [], []
    for L in "BO":
        p = bank.letter_hsmm(L)
        a = alpha_at(p, msg.entries, start, bank.dt)
        plans.append(expected_remaining_steps(p, a))
        shorts.append(short_remaining_steps(p, a))
    assert plans[0] != plans[1] and shorts[0] != shorts[1]

    def least(plan, short):
        return least_speedup(plan * bank.dt, lag, 3.0, 0.2, operator_remaining_s=short * bank.dt)

    want = least(min(plans), min(shorts))
    assert 1.0 < want < 3.0 and want != least(max(plans), min(shorts))
    assert want != least(min(plans), max(shorts))
    p = bank.letter_hsmm("B")
    got = fit_speedup(bank, msg, p, initial_alpha(p.initial_probs, p.duration_pmf), start, lag,
                      s_max=3.0, margin_s=0.2)
    assert got == pytest.approx(want, rel=1e-12)
    # and a letter's own plan, with the default margin of 0.2 s
    letter = Message("letter", 1, 0.0, letter="B", entries=(0.0,), t_op=0.0, speedup=3.0)
    a = alpha_at(p, letter.entries, start, bank.dt)
    dflt = fit_speedup(bank, letter, p, a, start, lag, s_max=3.0)
    assert dflt == fit_speedup(bank, letter, p, a, start, lag, s_max=3.0, margin_s=0.2)
    assert dflt != fit_speedup(bank, letter, p, a, start, lag, s_max=3.0, margin_s=1.2)
