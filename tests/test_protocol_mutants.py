"""Remote and Edge behaviour that mutation testing (bench/mutation.py, issue 12 section 4)
found no test for: each test fails when the rule named in its docstring is changed."""

from __future__ import annotations

import numpy as np

from teleseg.protocols import PROTOCOLS, Message
from teleseg.recognition import CommitRule


def _draw(remote, bank, letter="O", n=None):
    """Feed ``remote`` the mean path of ``letter`` (its states' means), sample by sample."""
    p = bank.hsmm[bank.index(letter)].means[:, :2]
    path = np.concatenate([np.linspace(p[k], p[k + 1], 8, endpoint=False)
                           for k in range(len(p) - 1)] + [p[-1:]])
    vel = np.gradient(path, bank.dt, axis=0)
    out = []
    for i in range(len(path) if n is None else n):
        out += remote.on_sample(i * bank.dt, path[i], vel[i])
    return out, path


def test_the_remote_sends_at_2x_with_a_one_second_ttl_by_default(small_bank):
    """Defaults (the paper's speed-up 2, a time-to-live of 1 s): ``speedup=2.0`` and
    ``ttl=1.0`` in ``Remote.__init__``."""
    remote = PROTOCOLS["oracle"](small_bank, letter="O")
    msgs, _ = _draw(remote, small_bank, n=1)
    (cmd,) = [m for m in msgs if m.kind == "letter"]
    assert cmd.speedup == 2.0 and cmd.ttl == 1.0
    assert PROTOCOLS["II"](small_bank).speedup == 2.0


def test_messages_are_numbered_one_by_one_and_counted_per_kind(small_bank):
    """Every message gets the next sequence number (a receiver counts a gap as a loss: ``+= 1``,
    from 0), and ``sent`` counts what went out per kind (each count starts at 0)."""
    remote = PROTOCOLS["II"](small_bank, rule=CommitRule(window=5))
    msgs, path = _draw(remote, small_bank)
    msgs += remote.on_end(len(path) * small_bank.dt, path[-1])
    assert [m.seq for m in msgs] == list(range(len(msgs)))
    kinds = ("sample", "segment", "letter", "revision", "end")
    assert remote.sent == {k: sum(m.kind == k for m in msgs) for k in kinds}
    assert remote.sent["letter"] == 1 and remote.sent["sample"] > 0
    remote.reset()
    assert remote.sent == dict.fromkeys(kinds, 0)


def test_commands_carry_the_tempo_only_when_it_is_not_the_demonstrations(small_bank):
    """``tempo = None if filter.tempo == 1.0``: at the demonstrations' tempo the command says
    nothing (schema 2 readers), at another it names the tempo its models were drawn at."""
    remote = PROTOCOLS["oracle"](small_bank, letter="O")
    msgs, _ = _draw(remote, small_bank, n=1)
    assert [m.tempo for m in msgs if m.kind == "letter"] == [None]
    remote.tempo.tempo = 0.8  # as if the operator's letters so far were drawn at 0.8x
    remote.reset()
    assert remote.filter.tempo == 0.8  # the next letter is recognized at that tempo
    msgs, _ = _draw(remote, small_bank, n=1)
    assert [m.tempo for m in msgs if m.kind == "letter"] == [0.8]


def test_a_remote_without_tempo_adaptation_resets_its_filter_in_place(small_bank):
    """``if self.tempo is not None and ...`` in ``reset``: without a tracker the filter stays
    the demonstrations' (and reset does not touch the missing tracker)."""
    remote = PROTOCOLS["II"](small_bank, adapt_tempo=False)
    f = remote.filter
    _draw(remote, small_bank, n=5)
    remote.reset()
    assert remote.filter is f and remote.filter.tempo == 1.0 and remote.tempo is None


def test_the_remote_keeps_the_newest_robot_state_by_seq(small_bank):
    """``kind == "state" and (none yet or seq > the kept one's)``: an older state arriving
    late does not turn the robot back, and nothing but a state is taken for one."""
    remote = PROTOCOLS["II"](small_bank)
    z = (0.0, 0.0)
    new = Message("state", 5, 1.0, t_op=0.8, position=(1.0, 1.0), velocity=z)
    remote.on_state(new)
    remote.on_state(Message("state", 3, 0.9, t_op=0.5, position=(0.0, 0.0), velocity=z))
    assert remote.robot_state is new
    remote.on_state(Message("end", 9, 1.1, t_op=1.0))
    assert remote.robot_state is new


def test_protocol_ii_commits_by_the_papers_rule_by_default(small_bank):
    """``CommitRule(window=40)``: the same letter on top for 40 samples, not 41."""
    remote = PROTOCOLS["II"](small_bank)
    rule = remote.rule
    assert [rule.update(2) for _ in range(40)][-2:] == [None, 2]


def _rstep(bank, top, posterior, state=0):
    from teleseg.recognition.online import RecognitionStep

    L = len(bank.labels)
    p = np.zeros(L)
    for i, v in posterior.items():
        p[i] = v
    return RecognitionStep(p, np.zeros(L), np.int64(top), np.full(L, state, dtype=int))


def _iii(bank, **kw):
    remote = PROTOCOLS["III"](bank, **kw)
    remote.observe(0.0, bank.hsmm[0].means[0, :2], (0.0, 0.0))
    return remote


def test_protocol_iii_defaults_and_the_expected_ends_in_seconds(small_bank):
    """Defaults ``candidate_p=0.01``, ``lookahead=1``, ``window=10``; ``_ends``: each state's
    expected end from the letter's start in seconds (mean durations x dt), so the last is
    about the letter's expected length."""
    remote = PROTOCOLS["III"](small_bank)
    assert (remote.candidate_p, remote.lookahead, remote.window) == (0.01, 1, 10)
    np.testing.assert_allclose(remote._ends[:, -1], small_bank.expected_lengths
                               * small_bank.dt, rtol=0.05)


def test_protocol_iii_counts_a_letter_at_exactly_candidate_p_as_likely(small_bank):
    """``posterior >= candidate_p``: a letter at the threshold is still a candidate, so only
    the shared beginning is released."""
    K = small_bank.n_states
    remote = _iii(small_bank, window=1, candidate_p=0.05)
    remote.shared = np.zeros_like(remote.shared)
    msgs = remote._release(0.1, _rstep(small_bank, 0, {0: 0.95, 1: 0.05}))
    assert msgs == []  # letter 1 (at 0.05) shares nothing: nothing goes out
    remote = _iii(small_bank, window=1, candidate_p=0.05)
    msgs = remote._release(0.1, _rstep(small_bank, 0, {0: 0.96, 1: 0.04}))
    assert [m.segment for m in msgs] == [min(1, K - 1)]  # alone: the next state (lookahead)


def test_protocol_iii_releases_the_current_and_the_last_state_once_each(small_bank):
    """``k < k_now`` refuses only what the operator is past (the current state may go out);
    the last state can be released, never beyond (``min(k, K - 1)``); the same segment of the
    same letter goes out once, the same index of another letter again."""
    K = small_bank.n_states
    remote = _iii(small_bank, window=1, lookahead=0)
    msgs = remote._release(0.1, _rstep(small_bank, 0, {0: 1.0}, state=2))
    assert [m.segment for m in msgs] == [2]  # k == k_now: the operator's own state
    assert remote._release(0.2, _rstep(small_bank, 0, {0: 1.0}, state=2)) == []  # once
    msgs = remote._release(0.3, _rstep(small_bank, 1, {1: 1.0}, state=2))
    assert [(m.letter, m.segment) for m in msgs] == [(small_bank.labels[1], 2)]
    remote = _iii(small_bank, window=1, lookahead=3)
    msgs = remote._release(0.1, _rstep(small_bank, 0, {0: 1.0}, state=K - 2))
    assert [m.segment for m in msgs] == [K - 1]  # capped at the letter's last state
    # the operator is in the last state, a likely letter shares less: nothing behind him
    remote = _iii(small_bank, window=1)
    remote.shared = np.zeros_like(remote.shared)
    remote.shared[0, 1] = remote.shared[1, 0] = remote._ends[0, K - 2] + 1e-6
    assert remote._release(0.1, _rstep(small_bank, 0, {0: 0.9, 1: 0.1}, state=K - 1)) == []


def test_protocol_i_rest_is_eq5_on_the_letters_scales(small_bank):
    """``H = v.v / scale[0] + a.a / scale[1]`` with ``a = (v - v_prev) / dt`` (eq. 5): a pen
    creeping at a quarter of the threshold (the speed's share), slowing by a hair, has come to
    rest, on the sample its acceleration died down (not before); a pen moving steadily at four
    times the threshold has not."""
    from teleseg.cloud.train import TrainConfig, train_bank
    from teleseg.data.generator import generate_dataset

    bank = train_bank(generate_dataset(letters="W", n_demos=5, n_samples=120, seed=2),
                      TrainConfig(n_states=6, max_iter=10))
    seg = bank.segments["W"]
    remote = PROTOCOLS["I"](bank)
    creep = np.array([1.0, 0.0]) * np.sqrt(0.25 * seg.threshold * seg.scale[0])
    steady = np.array([1.0, 0.0]) * np.sqrt(4.0 * seg.threshold * seg.scale[0])
    assert seg.scale[1] > 10 * seg.scale[0]  # (so scale[1] in place of scale[0] would rest)
    sent = []
    steps = [(1, np.full(2, 30.0)), (1, creep), (1, 0.999 * creep),
             (2, np.full(2, 30.0)), (2, steady), (2, steady)]
    for k, (wp, vel) in enumerate(steps):
        for m in remote.on_sample(k * bank.dt, seg.waypoints[wp], vel):
            if m.kind == "segment":
                sent.append((k, m.segment))
    assert sent == [(2, 1)]


def test_the_oracle_sends_the_letter_once_with_the_first_sample(small_bank):
    """``first = not self._times`` before the sample is taken: one letter command, at t = 0,
    and nothing with the later samples."""
    remote = PROTOCOLS["oracle"](small_bank, letter="O")
    msgs, _ = _draw(remote, small_bank, n=20)
    assert [(m.kind, m.t_op) for m in msgs] == [("letter", 0.0)]


def test_the_remote_takes_its_scales_from_the_bank_unless_given(small_bank):
    """``scales=None``: the bank's setting (:func:`~teleseg.recognition.scaled.with_scales`;
    absent: off); scales of its own win over the bank's."""
    from teleseg.recognition.scaled import with_scales

    assert PROTOCOLS["direct"](small_bank).scales is None
    assert PROTOCOLS["direct"](small_bank, scales=(0.9, 1.1)).scales == (0.9, 1.1)
    scaled = with_scales(small_bank, (0.8, 1.0, 1.25))
    assert PROTOCOLS["direct"](scaled).scales == (0.8, 1.0, 1.25)
    assert PROTOCOLS["direct"](scaled, scales=(0.9, 1.1)).scales == (0.9, 1.1)


def test_a_robot_state_with_the_kept_seq_is_a_repeat_not_news(small_bank):
    """``seq > kept``, not ``>=``: a second state with the same sequence number (a duplicate
    delivery) does not replace the one kept, as duplicates are dropped everywhere else."""
    remote = PROTOCOLS["II"](small_bank)
    z = (0.0, 0.0)
    first = Message("state", 5, 1.0, t_op=0.8, position=(1.0, 1.0), velocity=z)
    remote.on_state(first)
    remote.on_state(Message("state", 5, 1.0, t_op=0.9, position=(2.0, 2.0), velocity=z))
    assert remote.robot_state is first


def test_a_two_sample_letter_teaches_the_space_tracker(small_bank):
    """``len(letter) >= 2``: the shortest letter the affine map can learn from (one sample
    has no shape, and SpaceTracker refuses it) is used at pen-up."""
    remote = PROTOCOLS["direct"](small_bank, adapt_space=True)
    _, path = _draw(remote, small_bank, letter="B", n=2)
    remote.on_end(2 * small_bank.dt, path[1])
    assert remote.space.n_letters == 1
    one = PROTOCOLS["direct"](small_bank, adapt_space=True)
    _, path = _draw(one, small_bank, letter="B", n=1)
    one.on_end(small_bank.dt, path[0])  # too short: not used, and nothing raises
    assert one.space.n_letters == 0


def test_the_end_and_its_repeats_allow_1e9_s_of_round_off(small_bank):
    """Three comparisons with a 1e-9 s allowance, each inclusive: an end 1e-9 s after the
    last sample sent still counts as streamed up to the end (it carries the pose); a repeat is
    due when the wait less 1e-9 s has passed; a robot 1e-9 s short of the end has arrived."""
    from teleseg.protocols import remote as remote_mod

    r = PROTOCOLS["direct"](small_bank)
    r.on_sample(0.0, (1.0, 2.0), (0.0, 0.0))
    (end,) = r.on_end(1e-9, (1.0, 2.0))
    assert end.position == (1.0, 2.0)
    assert len(r.on_tick(1e-9 + (remote_mod.END_REPEAT_S - 1e-9))) == 1
    r2 = PROTOCOLS["direct"](small_bank)
    r2.on_end(1e-9)
    r2.on_state(Message("state", 1, 0.0, t_op=0.0, position=(0.0, 0.0), velocity=(0.0, 0.0)))
    assert r2.on_tick(1.0) == []  # 0.0 >= 1e-9 - 1e-9: arrived


def test_protocol_i_rest_is_strictly_below_the_threshold():
    """``H < threshold``, not ``<=``: a pen whose H equals the threshold exactly (to the last
    bit) is still moving; a hair slower, it has come to rest."""
    from teleseg.cloud.train import TrainConfig, train_bank
    from teleseg.data.generator import generate_dataset

    bank = train_bank(generate_dataset(letters="W", n_demos=5, n_samples=120, seed=2),
                      TrainConfig(n_states=6, max_iter=10))
    seg = bank.segments["W"]
    s0, th = seg.scale[0], seg.threshold

    def exact():  # a velocity whose H (no acceleration) is the threshold to the last bit
        for b in np.linspace(0.0, 0.1, 500) * np.sqrt(th * s0):
            a = float(np.sqrt(th * s0 - b * b))
            for _ in range(8):
                v = np.array([a, b])
                h = float(v @ v / s0)
                if h == th:
                    return v
                a = float(np.nextafter(a, 0.0 if h > th else np.inf))
        raise AssertionError("no velocity with H exactly at the threshold")

    at = exact()
    remote = PROTOCOLS["I"](bank)
    sent = []
    for k, vel in enumerate([at, at, 0.999 * at]):  # the first sample has no acceleration
        for m in remote.on_sample(k * bank.dt, seg.waypoints[1], vel):
            if m.kind == "segment":
                sent.append((k, m.segment))
    assert sent == [(2, 1)]
