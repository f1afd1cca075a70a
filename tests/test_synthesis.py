"""Motion synthesis (eqs. 14-16), speed-up within limits, and Protocol I replay.

The bank is trained on the first 8 demonstrations of a few letters of 2Dletters (or of the
generated data set where 2Dletters is not on this machine).
"""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.cloud.train import train_bank
from teleseg.data.dataset import Dataset
from teleseg.data.features import features
from teleseg.data.generator import generate_dataset
from teleseg.models import hsmm
from teleseg.synthesis import (
    InfeasibleSpeedup,
    Limits,
    LQTError,
    compress_states,
    expected_remaining_steps,
    nearest_waypoint,
    predict_state_marginals,
    predict_state_sequence,
    replay_segment,
    rollout_limited,
    state_targets,
    synthesize,
    synthesize_fast,
    synthesize_letter,
    time_normalized_distance,
)
from teleseg.synthesis.lqt import double_integrator, lqt_backward

from .conftest import cached_bank, letters_root

LETTERS = "ACGS"
N_TRAIN = 8


@pytest.fixture(scope="module")
def data():
    from teleseg.data.letters2d import available, load_2dletters

    root = letters_root()
    if available(root):
        full = load_2dletters(root, letters=LETTERS)
        ds = Dataset("2Dletters", {L: full[L].subset(slice(0, N_TRAIN)) for L in LETTERS})
    else:
        ds = generate_dataset(LETTERS, n_demos=N_TRAIN)
    return ds, cached_bank("synthesis_bank", lambda: train_bank(ds))


def start_alpha(p):
    return hsmm.initial_alpha(p.initial_probs, p.duration_pmf)


def demo_states(ds, bank, L):
    return features(ds[L].pos, bank.dt, bank.kinds)  # (n_demos, T, 4): [x, y, vx, vy]


# --------------------------------------------------------------------------------------------
# Eq. (14): prediction
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("L", LETTERS)
def test_fast_marginals_equal_predict_states(data, L, kernel):
    ds, bank = data
    p = bank.letter_hsmm(L)
    x = demo_states(ds, bank, L)[0]
    mid = hsmm.forward_filter(p, p.log_likelihoods(x[:70])).alpha
    for alpha in (start_alpha(p), mid):
        for n in (1, 50, 260):
            ref = hsmm.predict_states(p, alpha, n)
            got = predict_state_marginals(p, alpha, n)
            assert got.shape == (n, p.n_states)
            np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)
            np.testing.assert_array_equal(predict_state_sequence(p, alpha, n),
                                          np.argmax(ref, axis=-1))


def test_marginals_fall_back_for_cyclic_models(data):
    _, bank = data
    p = bank.letter_hsmm("A")
    K = p.n_states
    A = np.roll(np.eye(K), 1, axis=1)  # a cycle: no longer left-to-right
    q = hsmm.HSMMParams(p.initial_probs, A, p.means, p.covs, p.duration_pmf)
    alpha = start_alpha(q)
    np.testing.assert_allclose(predict_state_marginals(q, alpha, 300),
                               hsmm.predict_states(q, alpha, 300), atol=1e-12)
    with pytest.raises(ValueError, match="absorbing"):
        expected_remaining_steps(q, alpha)


def test_state_sequence_and_expected_duration(data):
    ds, bank = data
    p = bank.letter_hsmm("G")
    alpha = start_alpha(p)
    seq = predict_state_sequence(p, alpha, 199)
    assert seq.shape == (199,)
    assert np.all(np.diff(seq) >= 0) and seq[-1] == p.n_states - 1  # left to right, to the end
    mean_durations = p.duration_pmf @ np.arange(1, p.max_duration + 1)
    # from the start: all mean durations, minus the current sample
    assert expected_remaining_steps(p, alpha) == pytest.approx(mean_durations.sum() - 1)
    # the default horizon is that duration
    traj = synthesize(p, alpha, None, demo_states(ds, bank, "G")[0, 0], bank.dt,
                      kinds=bank.kinds)
    assert traj.n_steps == round(mean_durations.sum() - 1)
    # later in the letter, less remains
    x = demo_states(ds, bank, "G")[0]
    mid = hsmm.forward_filter(p, p.log_likelihoods(x[:100])).alpha
    assert 60 < expected_remaining_steps(p, mid) < 140


# --------------------------------------------------------------------------------------------
# Eq. (15): the reference in LQT coordinates
# --------------------------------------------------------------------------------------------
def test_state_targets_layouts():
    rng = np.random.default_rng(0)
    K = 3
    W = rng.normal(size=(K, 6, 6))
    covs = W @ np.swapaxes(W, -1, -2) + np.eye(6)
    means = rng.normal(size=(K, 6))
    # (pos, vel): Q = Sigma^-1, mu unchanged
    t = state_targets(means[:, :4], covs[:, :4, :4], ("pos", "vel"))
    np.testing.assert_allclose(t.means, means[:, :4])
    np.testing.assert_allclose(t.precisions @ covs[:, :4, :4], np.broadcast_to(np.eye(4),
                                                                               (K, 4, 4)),
                               atol=1e-10)
    # (pos, vel, acc): acc marginalised out = the same as a (pos, vel) model of the sub-block
    t3 = state_targets(means, covs, ("pos", "vel", "acc"))
    np.testing.assert_allclose(t3.precisions, t.precisions, atol=1e-12)
    # (vel, pos): columns re-ordered into [pos, vel]
    perm = [2, 3, 0, 1]
    tv = state_targets(means[:, perm], covs[:, perm][:, :, perm], ("vel", "pos"))
    np.testing.assert_allclose(tv.means, t.means, atol=1e-12)
    np.testing.assert_allclose(tv.precisions, t.precisions, atol=1e-10)
    # (pos,): no weight on velocity
    tp = state_targets(means[:, :2], covs[:, :2, :2], ("pos",))
    assert np.all(tp.precisions[:, 2:, :] == 0) and np.all(tp.precisions[:, :, 2:] == 0)
    # speed-up s: velocities x s, Sigma -> S Sigma S
    ts = state_targets(means[:, :4], covs[:, :4, :4], ("pos", "vel"), speedup=2.0)
    S = np.diag([1.0, 1.0, 2.0, 2.0])
    np.testing.assert_allclose(ts.means, means[:, :4] @ S)
    np.testing.assert_allclose(np.linalg.inv(ts.precisions), S @ covs[:, :4, :4] @ S,
                               rtol=1e-9)
    bad = covs[:, :4, :4].copy()
    bad[1] = np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(LQTError, match="not positive definite"):
        state_targets(means[:, :4], bad, ("pos", "vel"))


def test_compress_states_shortens_every_run():
    states = np.repeat([0, 1, 2, 3], [20, 31, 9, 40])
    fast = compress_states(states, 2.0)
    assert fast.size == 50
    runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[-1], fast, [-2]]))))
    assert list(np.unique(fast)) == [0, 1, 2, 3]
    assert np.all(np.abs(runs - np.array([20, 31, 9, 40]) / 2) <= 1)
    np.testing.assert_array_equal(compress_states(states, 1.0), states)


# --------------------------------------------------------------------------------------------
# Eq. (16): synthesis reproduces the demonstrations (Fig. 5 III)
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("L", LETTERS)
def test_synthesis_from_a_demo_start_reproduces_it(data, L):
    """Mean position error (time-aligned, cm) of the motion synthesized from each training
    demo's start state over its length.

    Tolerances: the synthesis follows the model's *average* timing and shape, so its error on
    one demo cannot be expected below that demo's own distance to the mean of the other demos
    (its spread). We assert error <= spread + 0.5 cm per demo, <= 2 cm averaged over the demos
    ("a couple of cm at most"), and <= 0.75 cm against the mean demonstration. Measured on
    2Dletters A/C/G/S: 1.15 / 1.36 / 1.40 / 0.94 cm averaged, at most 3.1 cm for one demo
    (A #0, spread 3.6 cm); 0.2-0.4 cm against the mean demo.
    """
    ds, bank = data
    p = bank.letter_hsmm(L)
    alpha = start_alpha(p)
    pos = ds[L].pos
    x = demo_states(ds, bank, L)
    T = pos.shape[1] - 1
    errors, spreads = [], []
    for i in range(len(pos)):
        traj = synthesize(p, alpha, T, x[i, 0], bank.dt, kinds=bank.kinds)
        assert traj.positions.shape == pos[i].shape
        np.testing.assert_allclose(traj.positions[0], pos[i, 0])
        errors.append(np.linalg.norm(traj.positions - pos[i], axis=-1).mean())
        others = np.delete(pos, i, axis=0).mean(0)
        spreads.append(np.linalg.norm(pos[i] - others, axis=-1).mean())
    errors, spreads = np.array(errors), np.array(spreads)
    print(f"{L}: mean position error per demo {np.round(errors, 2)} cm, "
          f"average {errors.mean():.2f} cm; spreads {np.round(spreads, 2)}")
    assert np.all(errors <= spreads + 0.5)
    assert errors.mean() <= 2.0
    mean_traj = synthesize(p, alpha, T, x[:, 0].mean(0), bank.dt, kinds=bank.kinds)
    assert np.linalg.norm(mean_traj.positions - pos.mean(0), axis=-1).mean() <= 0.75


@pytest.mark.parametrize("L", LETTERS)
@pytest.mark.parametrize("offset", [(3.0, 0.0), (0.0, 3.0), (-2.1, 2.1)])
def test_synthesis_from_another_start_converges_onto_the_letter(data, L, offset):
    """Fig. 5 IV: started 3 cm away, the motion joins the one synthesized from the demo's start.
    Measured (2Dletters): second-half mean distance 0.002-0.3 cm, final <= 0.16 cm."""
    ds, bank = data
    p = bank.letter_hsmm(L)
    alpha = start_alpha(p)
    x0 = demo_states(ds, bank, L)[0, 0]
    nominal = synthesize(p, alpha, 199, x0, bank.dt, kinds=bank.kinds)
    moved = x0.copy()
    moved[:2] += offset
    traj = synthesize(p, alpha, 199, moved, bank.dt, kinds=bank.kinds)
    d = np.linalg.norm(traj.positions - nominal.positions, axis=-1)
    assert d[0] == pytest.approx(np.hypot(*offset))
    assert d[100:].mean() < 0.75
    assert d[-1] < 0.25
    assert d[100] < 0.5 * d[0]


def test_synthesis_from_the_middle_with_the_filter_state(data):
    ds, bank = data
    p = bank.letter_hsmm("S")
    x = demo_states(ds, bank, "S")[0]
    t = 80
    alpha = hsmm.forward_filter(p, p.log_likelihoods(x[:t + 1])).alpha
    traj = synthesize(p, alpha, len(x) - 1 - t, x[t], bank.dt, kinds=bank.kinds, t0=t * bank.dt)
    assert traj.t[0] == pytest.approx(t * bank.dt) and traj.n_steps == len(x) - 1 - t
    assert np.linalg.norm(traj.positions - ds["S"].pos[0, t:], axis=-1).mean() < 2.0


def test_synthesize_letter_and_trajectory_fields(data):
    ds, bank = data
    x0 = demo_states(ds, bank, "A")[0, 0]
    traj = synthesize_letter(bank, "A", x0[:2], n_steps=150)  # position only: at rest
    assert traj.positions.shape == (151, 2) and traj.velocities.shape == (151, 2)
    assert traj.controls.shape == (150, 2) and traj.states.shape == (151,)
    assert traj.dt == bank.dt and traj.speedup == 1.0 and traj.n_clipped == 0
    np.testing.assert_allclose(traj.velocities[0], 0.0)
    A, B = double_integrator(bank.dt, 2)
    np.testing.assert_allclose(traj.state[1:], traj.state[:-1] @ A.T + traj.controls @ B.T,
                               atol=1e-9)


def _composed(p, alpha, n_steps, x0, dt, kinds, speedup=1.0, limits=None):
    """The synthesis as its parts compose it (eqs. 14-16), step by step."""
    from teleseg.synthesis import reference as ref

    a = alpha / alpha.sum()
    future = predict_state_sequence(p, a, ref.horizon(p, a, n_steps))
    if speedup != 1:
        future = compress_states(future, speedup)
    states = np.concatenate([[ref.current_state(a)], future])
    targets = state_targets(p.means, p.covs, kinds, 2, speedup)
    return ref.track(ref.build_reference(targets, states), x0, dt, ref.DEFAULT_R / speedup ** 4,
                     0.0, speedup, limits)


def test_synthesis_equals_its_parts_composed(data, kernel):
    """The cached, state-indexed synthesis path gives what predicting, building the
    reference and tracking it give (the prediction from mid-letter too, at speed-ups and
    with limits), within 1e-12 relative, with the compiled kernels and without."""
    ds, bank = data
    for L in LETTERS:
        p = bank.letter_hsmm(L)
        x = demo_states(ds, bank, L)[0]
        mid = hsmm.forward_filter(p, p.log_likelihoods(x[:60])).alpha
        for alpha, x0 in ((start_alpha(p), x[0]), (mid, x[59])):
            for n_steps, s, lim in ((200, 1.0, None), (None, 1.0, None), (None, 1.7, None),
                                    (150, 2.0, Limits(v_max=40.0, a_max=400.0))):
                got = synthesize(p, alpha, n_steps, x0, bank.dt, kinds=bank.kinds, speedup=s,
                                 limits=lim)
                want = _composed(p, alpha, n_steps, x0, bank.dt, bank.kinds, s, lim)
                np.testing.assert_array_equal(got.states, want.states)
                np.testing.assert_array_equal(got.t, want.t)
                assert got.n_clipped == want.n_clipped
                for a, b in ((got.positions, want.positions), (got.velocities, want.velocities),
                             (got.controls, want.controls)):
                    assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max()


def test_the_kept_preparation_follows_the_models_contents(data):
    """What is kept per model is keyed by its arrays' contents: a model changed in place
    synthesizes as a fresh one does, and the kept results are those of an empty cache."""
    from dataclasses import replace

    from teleseg.synthesis import reference as ref

    ds, bank = data
    p = bank.letter_hsmm("C")
    x0 = demo_states(ds, bank, "C")[0, 0]
    q = replace(p, means=p.means.copy(), duration_pmf=p.duration_pmf.copy())
    first = synthesize(q, start_alpha(q), 120, x0, bank.dt, kinds=bank.kinds)
    h_first = expected_remaining_steps(q, start_alpha(q))
    q.means[:, 0] += 3.0  # in place: every state 3 cm further along x
    moved = synthesize(q, start_alpha(q), 120, x0, bank.dt, kinds=bank.kinds)
    want = _composed(q, start_alpha(q), 120, x0, bank.dt, bank.kinds)
    np.testing.assert_allclose(moved.positions, want.positions, rtol=0, atol=1e-12)
    assert np.abs(moved.positions[-1] - first.positions[-1] - [3.0, 0.0]).max() < 0.1
    q.duration_pmf[:, 5:] = p.duration_pmf[:, :-5]  # in place: every state longer
    q.duration_pmf[:, :5] = 0.0
    h_longer = expected_remaining_steps(q, start_alpha(q))
    assert h_longer > h_first + 5
    slower = synthesize(q, start_alpha(q), 120, x0, bank.dt, kinds=bank.kinds)
    assert not np.array_equal(slower.states, moved.states)
    ref._structure.cache_clear()
    ref._prepared.cache_clear()
    assert expected_remaining_steps(q, start_alpha(q)) == h_longer
    again = synthesize(q, start_alpha(q), 120, x0, bank.dt, kinds=bank.kinds)
    np.testing.assert_array_equal(again.positions, slower.positions)


def test_synthesize_bad_inputs(data):
    _, bank = data
    p = bank.letter_hsmm("A")
    alpha = start_alpha(p)
    with pytest.raises(ValueError, match="alpha must have shape"):
        synthesize(p, alpha[:, :3], 10, np.zeros(4), bank.dt)
    with pytest.raises(ValueError, match="x0 must be"):
        synthesize(p, alpha, 10, np.zeros(3), bank.dt)
    with pytest.raises(ValueError, match="n_steps"):
        synthesize(p, alpha, 0, np.zeros(4), bank.dt)
    with pytest.raises(ValueError, match="one HSMM"):
        synthesize(bank.hsmm, alpha, 10, np.zeros(4), bank.dt)
    with pytest.raises(ValueError, match="r must be"):
        synthesize(p, alpha, 10, np.zeros(4), bank.dt, r=-1.0)


# --------------------------------------------------------------------------------------------
# Speed-up
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("L", LETTERS)
def test_speedup_2x_halves_duration_and_keeps_the_path(data, L):
    ds, bank = data
    p = bank.letter_hsmm(L)
    alpha = start_alpha(p)
    x0 = demo_states(ds, bank, L)[0, 0]
    slow = synthesize(p, alpha, 199, x0, bank.dt, kinds=bank.kinds)
    fast = synthesize_fast(p, alpha, x0, bank.dt, 2.0, n_steps=199, kinds=bank.kinds)
    assert fast.n_steps == 100 and fast.speedup == 2.0
    assert fast.duration == pytest.approx(slow.duration / 2, rel=0.01)
    # same path: mean distance after time normalisation (measured 0.06-0.17 cm)
    assert time_normalized_distance(slow.positions, fast.positions) < 0.3
    assert fast.peak_speed == pytest.approx(2 * slow.peak_speed, rel=0.1)
    # within limits that a 2x motion can meet: respected, nothing (or little) clipped
    limits = Limits(v_max=2.2 * slow.peak_speed, a_max=4.5 * slow.peak_acceleration)
    lim = synthesize_fast(p, alpha, x0, bank.dt, 2.0, limits, n_steps=199, kinds=bank.kinds)
    assert limits.satisfied_by(lim) and lim.speedup == 2.0
    assert time_normalized_distance(slow.positions, lim.positions) < 0.3


def test_speedup_beyond_limits_raises_or_runs_at_the_fastest_feasible(data):
    ds, bank = data
    p = bank.letter_hsmm("G")
    alpha = start_alpha(p)
    x0 = demo_states(ds, bank, "G")[0, 0]
    slow = synthesize(p, alpha, 199, x0, bank.dt, kinds=bank.kinds)
    limits = Limits(v_max=1.5 * slow.peak_speed)
    with pytest.raises(InfeasibleSpeedup, match=r"largest feasible speed-up is s = 1\.5\b") as e:
        synthesize_fast(p, alpha, x0, bank.dt, 2.0, limits, n_steps=199, kinds=bank.kinds)
    assert e.value.requested == 2.0 and e.value.feasible == pytest.approx(1.5)
    assert isinstance(e.value, ValueError)
    fastest = synthesize_fast(p, alpha, x0, bank.dt, 2.0, limits, n_steps=199,
                              kinds=bank.kinds, on_infeasible="fastest")
    assert fastest.speedup == pytest.approx(1.5) and limits.satisfied_by(fastest)
    assert fastest.n_steps == round(199 / 1.5)
    # an acceleration bound limits s by sqrt(a_max / a_peak)
    acc = Limits(a_max=2.25 * slow.peak_acceleration)
    with pytest.raises(InfeasibleSpeedup) as e:
        synthesize_fast(p, alpha, x0, bank.dt, 2.0, acc, n_steps=199, kinds=bank.kinds)
    assert e.value.feasible == pytest.approx(1.5)
    # a feasible request is served as asked
    ok = synthesize_fast(p, alpha, x0, bank.dt, 1.4, limits, n_steps=199, kinds=bank.kinds)
    assert ok.speedup == 1.4 and limits.satisfied_by(ok)


def test_limited_rollout_respects_both_bounds():
    A, B = double_integrator(0.01, 2)
    T = 150
    r = np.zeros((T + 1, 4))
    r[:, 0] = np.linspace(0, 20, T + 1)
    sol = lqt_backward(A, B, np.diag([1e3, 1e3, 1.0, 1.0]), 1e-6 * np.eye(2), r)
    limits = Limits(v_max=60.0, a_max=800.0)
    x, u, clipped = rollout_limited(sol, A, B, np.array([0.0, 3.0, 0.0, 0.0]), 2, limits)
    assert clipped > 0
    assert np.linalg.norm(u, axis=1).max() <= 800 * (1 + 1e-12)
    assert np.linalg.norm(x[:, 2:], axis=1).max() <= 60 * (1 + 1e-12)
    np.testing.assert_allclose(x[1:], x[:-1] @ A.T + u @ B.T, atol=1e-12)
    with pytest.raises(ValueError, match="v_max"):
        Limits(v_max=0.0)


# --------------------------------------------------------------------------------------------
# Protocol I replay
# --------------------------------------------------------------------------------------------
def test_replay_from_the_template_start_is_the_template_compressed(data):
    _, bank = data
    seg = bank.segments["A"]
    for i in range(seg.n_segments):
        tpl = seg.templates[i]
        d = len(tpl) - 1
        traj = replay_segment(seg, i, tpl[0], speedup=1.0)
        np.testing.assert_allclose(traj.positions, tpl, atol=1e-12)
        fast = replay_segment(seg, i, tpl[0], speedup=2.0)
        N = int(np.ceil(d / 2))
        assert fast.n_steps == N and fast.speedup == pytest.approx(d / N)
        assert fast.duration == pytest.approx(N * seg.dt)
        np.testing.assert_allclose(fast.positions[-1], tpl[-1], atol=1e-12)
        if d % 2 == 0:
            np.testing.assert_allclose(fast.positions, tpl[::2], atol=1e-12)
        assert time_normalized_distance(fast.positions, tpl) < 0.05
        np.testing.assert_array_equal(fast.states, i)


@pytest.mark.parametrize("time_law", ["uniform", "minjerk"])
def test_replay_from_the_robot_blends_the_offset_out(data, time_law):
    _, bank = data
    seg = bank.segments["G"]
    i = 0
    tpl = seg.templates[i]
    robot = tpl[0] + np.array([1.5, -1.0])
    traj = replay_segment(seg, i, robot, 2.0, time_law=time_law)
    np.testing.assert_allclose(traj.positions[0], robot, atol=1e-12)
    np.testing.assert_allclose(traj.positions[-1], tpl[-1], atol=1e-12)
    # velocities are the derivative of the positions (analytic vs finite differences)
    fd = np.gradient(traj.positions, traj.dt, axis=0)
    assert np.abs(fd[1:-1] - traj.velocities[1:-1]).max() < 0.05 * np.abs(traj.velocities).max()
    if time_law == "minjerk":
        np.testing.assert_allclose(traj.velocities[[0, -1]], 0.0, atol=1e-9)


def test_replay_limits(data):
    _, bank = data
    seg = bank.segments["A"]
    tpl = seg.templates[1]
    nominal = replay_segment(seg, 1, tpl[0], 1.0)
    limits = Limits(v_max=1.6 * nominal.peak_speed)
    with pytest.raises(InfeasibleSpeedup) as e:
        replay_segment(seg, 1, tpl[0], 2.0, limits)
    assert 1.4 < e.value.feasible < 2.0
    fastest = replay_segment(seg, 1, tpl[0], 2.0, limits, on_infeasible="fastest")
    assert limits.satisfied_by(fastest) and fastest.speedup <= e.value.feasible + 1e-9
    assert fastest.speedup > 1.4
    assert limits.satisfied_by(replay_segment(seg, 1, tpl[0], 1.4, limits))


def test_nearest_waypoint_is_eq7(data):
    _, bank = data
    seg = bank.segments["A"]
    for k, w in enumerate(seg.waypoints):
        assert nearest_waypoint(seg, w + 0.01) == k
    with pytest.raises(ValueError, match="segment index"):
        replay_segment(seg, seg.n_segments, seg.waypoints[0])


def test_the_kernels_warm_up_with_the_argument_types_of_the_real_calls(small_bank, tmp_path):
    """In a fresh process: after ``_fast.warm()`` a synthesis (free, and within limits)
    compiles no other version of any kernel (numba types read-only arrays apart, and the
    cached weights and tables are frozen: a warm-up with writable ones missed two kernels,
    so the Edge's first plan paid the compile it was meant to save)."""
    import ast
    import subprocess
    import sys

    from teleseg.cloud.bank import save_bank
    from teleseg.synthesis import _fast

    if not _fast.available():
        pytest.skip("the compiled kernels need numba")
    save_bank(small_bank, tmp_path / "bank.tsb")
    code = f"""
import numpy as np
from teleseg.cloud.bank import load_bank
from teleseg.models import hsmm
from teleseg.synthesis import _fast
from teleseg.synthesis.reference import synthesize
from teleseg.synthesis.retime import synthesize_fast
from teleseg.synthesis.trajectory import Limits
_fast.warm()
ks = ("riccati", "closed_loop", "limited_loop", "marginals")
before = [len(getattr(_fast, k).signatures) for k in ks]
bank = load_bank({str(tmp_path / "bank.tsb")!r})
p = bank.hsmm
alpha = hsmm.initial_alpha(p.initial_probs[0], p.duration_pmf[0])
synthesize(p[0], alpha, 50, np.zeros(2), bank.dt, kinds=bank.kinds)
synthesize_fast(p[0], alpha, np.zeros(2), bank.dt, 2.0, Limits(150.0, 2000.0),
                kinds=bank.kinds, on_infeasible="fastest")
print([before, [len(getattr(_fast, k).signatures) for k in ks]])
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=300).stdout
    before, after = ast.literal_eval(out.strip())
    assert after == before  # versions per kernel
