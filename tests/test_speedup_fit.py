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
