"""Protocol rules that mutation testing found untested (issue 12, section 4): each test fails
when its rule is changed (the mutant named in its docstring)."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.protocols import PROTOCOLS, Edge, Message
from teleseg.recognition.online import RecognitionStep
from teleseg.synthesis.trajectory import Limits


# ------------------------------------------------------------------ Protocol III: min, not max
def _step(bank, top: int, posterior: dict) -> RecognitionStep:
    L = len(bank.labels)
    p = np.zeros(L)
    for i, v in posterior.items():
        p[i] = v
    return RecognitionStep(p, np.zeros(L), np.int64(top), np.zeros(L, dtype=int))


def test_protocol_iii_releases_only_what_every_likely_letter_shares(small_bank):
    """With two other likely letters, sharing the top letter's first ~1.5 and ~4.5 states,
    the segment released is the one the *shorter* shared beginning covers (``min`` over the
    candidates; ``max`` would release motion that one likely letter does not draw)."""
    remote = PROTOCOLS["III"](small_bank, window=1, candidate_p=0.05)
    ends = remote._ends[0]  # expected end of each state of letter 0, s from its start
    shared = np.zeros_like(remote.shared)
    shared[0, 1] = shared[1, 0] = 0.5 * (ends[1] + ends[2])  # letter 1 shares states 0-1
    shared[0, 2] = shared[2, 0] = ends[4] + 1e-6  # letter 2 shares states 0-4
    remote.shared = shared
    start = small_bank.hsmm[0].means[0, :2]
    remote.observe(0.0, start, (0.0, 0.0))  # one sample: the letter's timeline begins
    msgs = remote._release(0.5, _step(small_bank, 0, {0: 0.6, 1: 0.2, 2: 0.2}))
    assert [(m.kind, m.letter, m.segment) for m in msgs] == [("segment", small_bank.labels[0],
                                                              1)]
    # once letter 1 is no longer likely, letter 2's longer shared beginning is released
    msgs = remote._release(0.6, _step(small_bank, 0, {0: 0.75, 1: 0.01, 2: 0.24}))
    assert [m.segment for m in msgs] == [4]
    # a candidate that shares less than the first state: nothing is released
    remote.reset()
    remote.observe(0.0, start, (0.0, 0.0))
    shared[0, 1] = shared[1, 0] = 0.5 * ends[0]
    msgs = remote._release(0.1, _step(small_bank, 0, {0: 0.6, 1: 0.2, 2: 0.2}))
    assert msgs == []


# ------------------------------------------------------------- Protocol I: the way-point guard
@pytest.fixture(scope="module")
def one_letter_bank():
    """A bank of one letter (W: five way-points), so the top letter never changes."""
    from teleseg.cloud.train import TrainConfig, train_bank
    from teleseg.data.generator import generate_dataset

    from .conftest import cached_bank

    return cached_bank("one_letter_bank", lambda: train_bank(
        generate_dataset(letters="W", n_demos=5, n_samples=120, seed=2),
        TrainConfig(n_states=6, max_iter=10)))


def test_protocol_i_sends_each_new_way_point_once_never_the_last(one_letter_bank):
    """A segment goes out when the pen comes to rest at a way-point beyond the last one sent
    and before the letter's end: not again at the same way-point (``<=`` would), not for an
    earlier one, not at the final way-point (no segment starts there)."""
    bank = one_letter_bank
    seg = bank.segments["W"]
    n = seg.n_clusters
    assert n >= 4
    remote = PROTOCOLS["I"](bank)
    dt = bank.dt
    t = 0.0
    sent = []
    moving = np.full(2, 30.0)
    for i in (1, 1, 0, 2, 1, n - 1, n - 2):
        wp = seg.waypoints[i]
        # moving, then stopping (still accelerating), then at rest at way-point i
        for vel in (moving, np.zeros(2), np.zeros(2)):
            for m in remote.on_sample(t, wp, vel):
                if m.kind == "segment":
                    sent.append(m.segment)
                    assert m.waypoints == (tuple(seg.waypoints[m.segment]),
                                           tuple(seg.waypoints[m.segment + 1]))
            t += dt
    want = [1, 2] + ([n - 2] if n - 2 > 2 else [])
    assert sent == want


# --------------------------------------------------- the Edge after the letter is done
def _run_to_done(edge, t0=0.0, steps=2000):
    t = t0
    for k in range(1, steps):
        t = t0 + k / 250
        r = edge.step(t)
        edge.observe(t, r.position, r.velocity)
        if edge.letter_done:
            return t
    raise AssertionError("the plan never finished")


def test_the_edge_ignores_commands_once_the_letter_is_done(small_bank):
    """After the final plan ran to its end, later letter and segment commands of that letter
    (a late duplicate path, a Remote still sending) start nothing; a revision still does."""
    edge = Edge(small_bank, Limits(300.0, 1e4))
    start = small_bank.hsmm[small_bank.index("O")].means[0, :2]
    edge.reset(start)
    edge.on_message(0.0, Message("letter", 1, 0.0, ttl=100.0, t_op=0.0, letter="O",
                                 entries=(0.0,), speedup=2.0))
    t = _run_to_done(edge)
    done_at, executed, finish = edge.pos.copy(), list(edge.executed), edge.finish_time
    for seq, kind in ((2, "letter"), (3, "segment")):
        edge.on_message(t, Message(kind, seq, t, ttl=100.0, t_op=t, letter="O",
                                   entries=(0.0,), speedup=2.0,
                                   segment=2 if kind == "segment" else None))
        t += 0.004
        r = edge.step(t)
        assert edge.plan is None and edge.job is None and r.mode == "hold"
        np.testing.assert_allclose(r.position, done_at)
    assert edge.executed == executed and edge.finish_time == finish
    edge.on_message(t, Message("revision", 4, t, ttl=100.0, t_op=t, letter="C",
                               entries=(0.0,), speedup=2.0))
    assert not edge.letter_done and edge.executed[-1] == "C"


# ----------------------------------------------- the control weight scales with the speed-up
@pytest.mark.parametrize("s", [1.5, 2.0, 3.0])
def test_a_faster_synthesis_draws_the_same_path(small_bank, s):
    """``r / s**4``: a motion ``s`` times faster has ``s**2`` times the accelerations, so the
    control weight falls by ``s**4`` and the LQT trades tracking against effort as at 1x: the
    robot draws the same path in ``1/s`` of the time. Any other power (or none) bends it."""
    from teleseg.models.hsmm import initial_alpha
    from teleseg.synthesis import reference as ref_mod
    from teleseg.synthesis.reference import DEFAULT_R, synthesize

    i = small_bank.index("B")
    p = small_bank.hsmm[i]
    alpha = initial_alpha(p.initial_probs, p.duration_pmf)
    x0 = np.concatenate([p.means[0, :2], [0.0, 0.0]])
    dt = small_bank.dt
    slow = synthesize(p, alpha, None, x0, dt, kinds=small_bank.kinds)
    fast = synthesize(p, alpha, None, x0, dt, kinds=small_bank.kinds, speedup=s)

    def gap(traj):
        """Mean distance of ``traj``'s path from the 1x path at equal progress (cm)."""
        u = np.linspace(0.0, 1.0, 200)
        a = np.column_stack([np.interp(u, np.linspace(0, 1, len(slow.positions)), c)
                             for c in slow.positions.T])
        b = np.column_stack([np.interp(u, np.linspace(0, 1, len(traj.positions)), c)
                             for c in traj.positions.T])
        return float(np.linalg.norm(a - b, axis=1).mean())

    ok = gap(fast)
    # the same prediction and reference, tracked with other control weights
    future = ref_mod.compress_states(
        ref_mod.predict_state_sequence(p, alpha, ref_mod.horizon(p, alpha, None)), s)
    states = np.concatenate([[ref_mod.current_state(alpha)], future])
    reference = ref_mod.build_reference(
        ref_mod.state_targets(p.means, p.covs, small_bank.kinds, 2, s), states)
    for r in (DEFAULT_R, DEFAULT_R / s ** 2, DEFAULT_R / s ** 6, DEFAULT_R * s ** 4):
        other = ref_mod.track(reference, x0, dt, r, 0.0, s, None)
        assert gap(other) > 1.8 * ok, (r, gap(other), ok)  # deterministic: no noise
    assert ok < 0.3


# ------------------------------------------------------------------ the commit rule's edges
def test_commit_rule_thresholds_at_the_ends_and_counts_after_reset():
    """Thresholds 0 and 1 are valid (1: only a certain posterior commits); after ``reset``
    the samples are counted from the new letter's first (``min_samples``, ``commit_t``)."""
    from teleseg.recognition import CommitRule, calibrated_rule

    assert CommitRule(window=1, threshold=0.0).update(3, 0.0) == 3
    sure = CommitRule(window=1, threshold=1.0)
    assert sure.update(2, 0.999) is None and sure.update(2, 1.0) == 2
    rule = CommitRule(window=1, min_samples=3)
    assert [rule.update(0) for _ in range(3)] == [None, None, 0] and rule.commit_t == 3
    rule.reset()
    assert [rule.update(1) for _ in range(3)] == [None, None, 1] and rule.commit_t == 3
    cal = calibrated_rule()  # the rule the README and the benches state: 0.99 for 10 samples
    assert [cal.update(4, 0.99) for _ in range(10)][-2:] == [None, 4]
    assert CommitRule(window=10, threshold=0.99).update(4, 0.98) is None
