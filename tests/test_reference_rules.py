"""The synthesis pipeline's rules (synthesis/reference.py) on hand-made models: the fast
marginals equal the reference ``predict_states`` for short horizons too and only for
left-to-right models (a self-transition or a step back falls back), the filter state is
normalised and checked, the remaining duration, the compression of state runs, the
reference in LQT coordinates, and every argument check."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.models.hsmm import HSMMParams, initial_alpha, predict_states
from teleseg.synthesis import reference as ref


def _chain(K=3, D=4, A=None, seed=0):
    rng = np.random.default_rng(seed)
    pmf = rng.random((K, D)) + 0.1
    pmf /= pmf.sum(-1, keepdims=True)
    if A is None:
        A = np.eye(K, k=1)
        A[-1, -1] = 1.0
    means = rng.normal(size=(K, 4)) * 5
    W = rng.normal(size=(K, 4, 4))
    covs = W @ np.swapaxes(W, -1, -2) + np.eye(4)
    return HSMMParams(np.eye(K)[0], np.asarray(A, float), means, covs, pmf)


def test_the_fast_marginals_equal_predict_states_for_horizons_shorter_than_dmax(kernel):
    p = _chain(D=6)
    a = initial_alpha(p.initial_probs, p.duration_pmf)
    for n in (1, 3, 6, 20):
        np.testing.assert_allclose(ref.predict_state_marginals(p, a, n),
                                   predict_states(p, a, n), atol=1e-12)


@pytest.mark.parametrize("A", [
    [[0.5, 0.5, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]],  # a self-transition (not an HSMM's)
    [[0.0, 1.0, 0.0], [0.3, 0.0, 0.7], [0.0, 0.0, 1.0]],  # a step back
    [[0.0, 0.6, 0.4], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]],  # a skip forward: left to right
])
def test_models_that_are_not_left_to_right_fall_back_to_the_reference(A, kernel):
    p = _chain(A=A)
    a = initial_alpha(p.initial_probs, p.duration_pmf)
    np.testing.assert_allclose(ref.predict_state_marginals(p, a, 15), predict_states(p, a, 15),
                               atol=1e-12)


def test_the_left_to_right_test_allows_round_off_only():
    A = np.eye(3, k=1)
    A[-1, -1] = 1.0
    assert list(ref._left_to_right(A)) == [False, False, True]
    B = A.copy()
    B[1, 0] = 1e-13  # round-off below the diagonal
    B[0, 0] = 1e-13
    assert ref._left_to_right(B) is not None
    for i, j in ((1, 0), (0, 0)):
        C = A.copy()
        C[i, j] = 1e-6
        assert ref._left_to_right(C) is None
    D = A.copy()
    D[-1, -1] = 1.0 - 1e-6  # an almost absorbing last state is not absorbing
    assert ref._left_to_right(D) is None


def test_round_off_is_up_to_the_tolerance_inclusive():
    # an entry of exactly 1e-12 below the diagonal, or on the diagonal of a state that is
    # not absorbing, is round-off: the model is still left to right
    A = np.eye(3, k=1)
    A[-1, -1] = 1.0
    for i, j in ((1, 0), (0, 0)):
        B = A.copy()
        B[i, j] = 1e-12
        assert list(ref._left_to_right(B)) == [False, False, True]


def test_the_lqt_precisions_are_exactly_symmetric():
    # solve(Sigma, I) is symmetric only to round-off; the targets are symmetrised so that
    # every Q_t the LQT gets is symmetric to the last bit, at any speed-up
    p = _chain(K=4, seed=5)
    for s in (1.0, 1.7):
        Q = ref.state_targets(p.means, p.covs, speedup=s).precisions
        assert np.array_equal(Q, np.swapaxes(Q, -1, -2))


def test_the_filter_state_is_normalised_and_checked():
    p = _chain()
    a = initial_alpha(p.initial_probs, p.duration_pmf)
    np.testing.assert_allclose(ref.predict_state_marginals(p, 5 * a, 8),
                               ref.predict_state_marginals(p, a, 8))
    assert ref.expected_remaining_steps(p, 3 * a) == pytest.approx(
        ref.expected_remaining_steps(p, a))
    for bad in (-a, np.zeros_like(a), np.where(a > 0, np.nan, 0.0), a[:, :2]):
        with pytest.raises(ValueError, match="alpha must"):
            ref.predict_state_marginals(p, bad, 8)
    neg = a.copy()
    neg[0, 0] = -1e-9
    with pytest.raises(ValueError, match="non-negative"):
        ref.predict_state_marginals(p, neg, 8)
    for n in (0, 2.5, -1):
        with pytest.raises(ValueError, match="n_steps"):
            ref.predict_state_marginals(p, a, n)
    assert ref.current_state(np.array([[0.1, 0.1], [0.3, 0.0], [0.05, 0.2]])) == 1


def test_the_remaining_duration_counts_the_current_segment_and_the_states_to_come():
    p = _chain()
    d = p.duration_pmf @ np.arange(1, 5)
    a = np.zeros((3, 4))
    a[0, 2] = 1.0  # state 0, 2 more samples, then states 1 and 2
    assert ref.expected_remaining_steps(p, a) == pytest.approx(2 + d[1] + d[2])
    a = np.zeros((3, 4))
    a[2, 1] = 1.0  # in the last state: only what is left of it
    assert ref.expected_remaining_steps(p, a) == pytest.approx(1.0)
    a = np.zeros((3, 4))
    a[1, 0] = a[0, 3] = 0.5
    assert ref.expected_remaining_steps(p, a) == pytest.approx(
        0.5 * (0 + d[2]) + 0.5 * (3 + d[1] + d[2]))
    assert ref.horizon(p, a) == round(0.5 * d[2] + 0.5 * (3 + d[1] + d[2]))
    assert ref.horizon(p, 4.0 * a) == ref.horizon(p, a)  # the filter state is normalised
    assert ref.horizon(p, -a, 5) == 5  # and, for a given horizon, not read
    done = np.zeros((3, 4))
    done[2, 0] = 1.0  # the last sample of the letter: still one step to plan
    assert ref.expected_remaining_steps(p, done) == 0.0 and ref.horizon(p, done) == 1
    assert ref.horizon(p, done, 7) == 7 and ref.horizon(p, done, 7.0) == 7
    assert ref.horizon(p, a, 1) == 1  # one step is a horizon
    for n in (0, 2.5):
        with pytest.raises(ValueError, match="n_steps"):
            ref.horizon(p, done, n)


def test_a_model_without_a_reachable_end_has_no_remaining_duration():
    A = [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]]  # 1 -> 2 -> 1 forever
    p = _chain(A=A)
    a = initial_alpha(p.initial_probs, p.duration_pmf)
    with pytest.raises(ValueError, match="absorbing"):
        ref.expected_remaining_steps(p, a)


def test_compressing_state_runs():
    s = np.array([0, 0, 0, 1, 1, 2, 2, 2, 2])
    np.testing.assert_array_equal(ref.compress_states(s, 3.0), [0, 1, 2])
    np.testing.assert_array_equal(ref.compress_states(np.repeat([0, 1, 2], [3, 3, 4]), 2.0),
                                  [0, 0, 1, 2, 2])  # run ends 3, 6, 10 -> 2, 3, 5
    np.testing.assert_array_equal(ref.compress_states(s, 0.5), np.repeat([0, 1, 2], [6, 4, 8]))
    np.testing.assert_array_equal(ref.compress_states(s, 100.0), [2])  # at least one sample
    one = ref.compress_states(s, 1.0)
    np.testing.assert_array_equal(one, s)
    one[0] = 9
    assert s[0] == 0  # a copy
    # each run keeps its own state, a run of one sample too
    np.testing.assert_array_equal(ref.compress_states(np.array([0, 0, 1, 2, 2]), 0.5),
                                  [0, 0, 0, 0, 1, 1, 2, 2, 2, 2])
    # a short run that rounds to nothing disappears; the others keep their order
    np.testing.assert_array_equal(ref.compress_states(np.array([0, 0, 0, 1, 2, 2, 2]), 3.0),
                                  [0, 2])
    for bad, match in ((np.array([]), "non-empty"), (np.zeros((2, 2)), "1-d"),
                       (s, "speedup")):
        with pytest.raises(ValueError, match=match):
            ref.compress_states(bad, 0.0 if bad is s else 2.0)
    with pytest.raises(ValueError, match="speedup"):
        ref.compress_states(s, float("inf"))


def test_the_reference_in_lqt_coordinates_checks_its_kinds():
    p = _chain()
    for kinds, match in (((), "kinds must be distinct"), (("pos", "jerk"), "kinds must be"),
                         (("pos", "pos"), "kinds must be"), (("pos", "vel", "acc"),
                                                             "cannot be split")):
        with pytest.raises(ValueError, match=match):
            ref.state_targets(p.means, p.covs, kinds)
    with pytest.raises(ValueError, match="share nothing"):
        ref.state_targets(p.means[:, :2], p.covs[:, :2, :2], ("acc",))
    with pytest.raises(ValueError, match="means \\(K, D\\) and covs"):
        ref.state_targets(p.means, p.covs[:, :3, :3])
    for s in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="speedup"):
            ref.state_targets(p.means, p.covs, speedup=s)
    t = ref.state_targets(p.means, p.covs, order=1)  # a position-only LQT state
    np.testing.assert_allclose(t.means, p.means[:, :2])
    np.testing.assert_allclose(t.precisions, np.linalg.inv(p.covs[:, :2, :2]), rtol=1e-9)
    t3 = ref.state_targets(p.means, p.covs, speedup=3.0)
    np.testing.assert_allclose(t3.means[:, 2:], 3.0 * p.means[:, 2:])
    np.testing.assert_allclose(t3.means[:, :2], p.means[:, :2])
    S = np.diag([1.0, 1.0, 3.0, 3.0])
    np.testing.assert_allclose(np.linalg.inv(t3.precisions), S @ p.covs @ S, rtol=1e-9)
    np.testing.assert_allclose(t3.precisions, np.swapaxes(t3.precisions, -1, -2))


def test_the_synthesis_checks_its_arguments_and_starts_a_position_at_rest():
    p = _chain()
    a = initial_alpha(p.initial_probs, p.duration_pmf)
    tr = ref.synthesize(p, a, 10, np.array([1.0, 2.0]), 0.1, t0=3.0)
    np.testing.assert_allclose(tr.velocities[0], 0.0)
    np.testing.assert_allclose(tr.positions[0], [1.0, 2.0])
    np.testing.assert_allclose(tr.t, 3.0 + 0.1 * np.arange(11))
    assert tr.states[0] == ref.current_state(a) and len(tr.states) == 11
    with pytest.raises(ValueError, match=r"x0 must be a position \(2,\) or a state "
                                         r"\[pos, vel\] \(4,\), got shape \(3,\)"):
        ref.synthesize(p, a, 10, np.zeros(3), 0.1)
    for x0 in (np.array([np.nan, 0.0]), np.array([0.0, 0.0, np.inf, 0.0])):
        with pytest.raises(ValueError, match="x0 contains NaN"):
            ref.synthesize(p, a, 10, x0, 0.1)
    for name, kw in (("dt", {"dt": 0.0}), ("dt", {"dt": "fast"}), ("r", {"r": 0.0}),
                     ("speedup", {"speedup": -2.0})):
        args = dict(dt=0.1)
        args.update(kw)
        with pytest.raises(ValueError, match=f"{name} must be a positive number"):
            ref.synthesize(p, a, 10, np.zeros(2), args.pop("dt"), **args)
    three = ref.Reference(np.zeros(3, int), np.zeros((3, 3)), np.tile(np.eye(3), (3, 1, 1)))
    with pytest.raises(ValueError, match="\\[pos, vel\\] LQT state"):
        ref.track(three, np.zeros(3), 0.1)


def test_a_cycle_that_round_off_makes_solvable_still_has_no_remaining_duration():
    """``not all finite or any L < 0``: a two-state cycle whose row sums exceed 1 by
    round-off is solvable, but its expected rest is negative: no final state."""
    p = _chain(K=2, A=[[0.0, 1.0 + 1e-9], [1.0, 0.0]])
    a = initial_alpha(p.initial_probs, p.duration_pmf)
    with pytest.raises(ValueError, match="absorbing"):
        ref.expected_remaining_steps(p, a)


def test_the_defaults_start_at_t_0_at_the_demonstrations_speed():
    p = _chain()
    a = initial_alpha(p.initial_probs, p.duration_pmf)
    x0 = np.zeros(4)
    for tr in (ref.synthesize(p, a, 6, x0, 0.1),
               ref.synthesize_predicted(p, a, ref.predict_state_sequence(p, a, 6), x0, 0.1)):
        assert tr.t[0] == 0.0 and tr.speedup == 1.0 and tr.n_steps == 6
    targets = ref.state_targets(p.means, p.covs)
    tr = ref.track(ref.build_reference(targets, np.zeros(5, int)), x0, 0.1)
    assert tr.t[0] == 0.0 and tr.speedup == 1.0 and tr.n_steps == 4
    np.testing.assert_allclose(tr.t, 0.1 * np.arange(5))
