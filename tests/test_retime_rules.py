"""The re-timed synthesis (synthesis/retime.py) at its limits, on a hand-made model: a
speed-up exactly at the largest feasible one runs, a hair above it raises or runs at it, the
arguments are checked; the time-normalised distance of two paths."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.models.hsmm import initial_alpha
from teleseg.synthesis import InfeasibleSpeedup, Limits, synthesize_fast, time_normalized_distance
from teleseg.synthesis.reference import horizon, predict_state_sequence, synthesize_predicted
from teleseg.synthesis.retime import feasible_speedup
from tests.test_reference_rules import _chain


def _setup():
    p = _chain(D=30, seed=3)
    a = initial_alpha(p.initial_probs, p.duration_pmf)
    x0 = np.concatenate([p.means[0, :2], [0.0, 0.0]])
    nominal = synthesize_predicted(p, a, predict_state_sequence(p, a, horizon(p, a, None)),
                                   x0, 0.05)
    return p, a, x0, nominal


def test_a_speedup_at_the_largest_feasible_runs_a_hair_above_does_not():
    p, a, x0, nominal = _setup()
    lim = Limits(v_max=0.6 * nominal.peak_speed * 2.5, a_max=np.inf)
    s_max = feasible_speedup(nominal, lim)
    assert s_max == pytest.approx(1.5)
    assert synthesize_fast(p, a, x0, 0.05, speedup=s_max, limits=lim).speedup == s_max
    with pytest.raises(InfeasibleSpeedup) as err:
        synthesize_fast(p, a, x0, 0.05, speedup=s_max * (1 + 1e-6), limits=lim)
    assert err.value.feasible == pytest.approx(1.5) and "nominal peak speed" in str(err.value)
    fast = synthesize_fast(p, a, x0, 0.05, speedup=3.0, limits=lim, on_infeasible="fastest")
    assert fast.speedup == pytest.approx(1.5)
    free = synthesize_fast(p, a, x0, 0.05, speedup=3.0)  # no limits: no check
    assert free.speedup == 3.0
    default = synthesize_fast(p, a, x0, 0.05)  # the paper's catch-up, from t = 0
    assert default.speedup == 2.0 and default.t[0] == 0.0


def test_a_speedup_within_the_round_off_allowance_runs_as_asked():
    # the feasibility check allows 1e-9 relative round-off (s_max is estimated from the
    # nominal motion's peaks): a request exactly at s_max * (1 + 1e-9) runs, at what was
    # asked, neither raised nor lowered to s_max ("fastest")
    p, a, x0, nominal = _setup()
    lim = Limits(v_max=0.6 * nominal.peak_speed * 2.5, a_max=np.inf)
    edge = feasible_speedup(nominal, lim) * (1 + 1e-9)
    assert synthesize_fast(p, a, x0, 0.05, speedup=edge, limits=lim).speedup == edge
    assert synthesize_fast(p, a, x0, 0.05, speedup=edge, limits=lim,
                           on_infeasible="fastest").speedup == edge


def test_synthesize_fast_checks_its_arguments():
    p, a, x0, _ = _setup()
    with pytest.raises(ValueError, match="on_infeasible must be one of"):
        synthesize_fast(p, a, x0, 0.05, on_infeasible="slowest")
    for s in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="speedup must be a positive number"):
            synthesize_fast(p, a, x0, 0.05, speedup=s)
    with pytest.raises(ValueError, match="alpha must"):
        synthesize_fast(p, np.zeros_like(a), x0, 0.05)


def test_the_time_normalised_distance_compares_paths_of_any_lengths():
    a = np.column_stack([np.linspace(0, 10, 11), np.zeros(11)])
    b = np.column_stack([np.linspace(0, 10, 101), np.full(101, 3.0)])
    assert time_normalized_distance(a, b) == pytest.approx(3.0)
    assert time_normalized_distance(a, a[::2]) == pytest.approx(0.0, abs=1e-12)
    c = np.column_stack([np.linspace(0, 20, 11), np.zeros(11)])  # twice as far, in time
    assert time_normalized_distance(a, c) == pytest.approx(5.0, rel=1e-9)
    assert time_normalized_distance(a, c, n=3) == pytest.approx(5.0, rel=1e-9)


def test_the_time_normalised_distance_is_a_mean_over_200_samples():
    u = np.linspace(0.0, 1.0, 200)
    f = np.sin(7 * u)  # crosses zero: resampled at another n, the mean of |f| moves
    a = np.column_stack([f, np.zeros(200)])
    zero = np.zeros((200, 2))
    assert time_normalized_distance(a, zero) == pytest.approx(float(np.mean(np.abs(f))),
                                                              rel=1e-9)
