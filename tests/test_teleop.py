"""Whole sessions on the virtual clock: operator -> Remote -> link -> Edge -> plant -> back."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.net.links import Link, UniformJitter
from teleseg.plants.integrator import IntegratorPlant
from teleseg.recognition import CommitRule
from teleseg.sim.teleop import SessionConfig, run_session


def const(d, seed=0):
    return Link(d, mode="stream", seed=seed), Link(d, mode="stream", seed=seed + 1)


def session(bank, data, letter, protocol, d=0.4, demo=-1, links=None, **kw):
    plant = IntegratorPlant(dt=1 / 250)
    cfg = SessionConfig(protocol=protocol, scenario=f"const-{d}", **kw)
    return run_session(bank, data[letter].pos[demo], letter, plant, cfg,
                       links=links or const(d), keep_trace=True)


def test_direct_teleoperation_lags_by_the_delay(small_bank, small_data):
    r = session(small_bank, small_data, "O", "direct", d=0.4)
    assert r.mean_delay_s == pytest.approx(0.4)
    assert r.completion_lag_s == pytest.approx(0.4, abs=0.03)
    assert abs(r.hidden_latency_s) < 0.03
    assert r.wrong_commit is None and r.executed_letter is None
    assert r.spatial_error_cm < 0.6 and r.limit_violations == 0
    assert r.path_lag_mean_s == pytest.approx(0.4, abs=0.05)
    op_length = np.linalg.norm(np.diff(small_data["O"].pos[-1], axis=0), axis=-1).sum()
    assert abs(r.extra_path_cm) < 0.1 * op_length and r.recovery_s is None


def test_protocol_ii_finishes_the_letter_early_and_hides_the_delay(small_bank, small_data):
    r = session(small_bank, small_data, "O", "II", d=0.4)
    T = r.operator_finish_s
    assert r.executed_letter == "O" and r.wrong_commit is False
    # the robot is at the commit point when the letter arrives: lag = d - (T - t_c)(1 - 1/s)
    s = r.speedups[0]  # the limits may have lowered the requested 2x
    predicted = 0.4 - (T - r.commit_time_s) * (1 - 1 / s)
    assert r.completion_lag_s == pytest.approx(predicted, abs=0.08)
    assert r.hidden_latency_s == pytest.approx(0.4 - max(r.completion_lag_s, 0.0))
    assert r.spatial_error_cm < 2.5 and r.limit_violations == 0


@pytest.mark.parametrize("letter", ["A", "B", "R"])
@pytest.mark.parametrize("demo", [-1, -2])
def test_protocol_iii_always_finishes_and_commits_once(small_bank, small_data, letter, demo):
    r = session(small_bank, small_data, letter, "III", d=0.3, demo=demo)
    assert r.robot_finish_s is not None, "the robot never finished"
    assert r.final_letter == letter
    assert r.limit_violations == 0


def test_revision_reopens_the_letter_and_the_robot_finishes_the_right_one(small_bank,
                                                                           small_data):
    r = session(small_bank, small_data, "R", "II", d=0.2,
                remote_kw={"rule": CommitRule(window=2)})
    assert r.revisions >= 1 and r.wrong_commit is True
    assert r.final_letter == "R" and r.robot_finish_s is not None
    # the finish is that of the corrected plan, after the revision
    assert r.robot_finish_s > r.commit_time_s
    assert r.limit_violations == 0
    # what it cost: the pen left the letter and came back, having drawn a detour
    assert r.recovery_s is not None and 0.0 < r.recovery_s < r.robot_finish_s
    assert r.peak_error_cm > 1.5


def test_a_session_is_deterministic_for_a_seed(small_bank, small_data):
    def jittery(seed):
        return (Link(UniformJitter(0.3, 0.1), mode="stream", seed=seed),
                Link(UniformJitter(0.3, 0.1), mode="stream", seed=seed + 1))

    a = session(small_bank, small_data, "C", "III", links=jittery(3))
    b = session(small_bank, small_data, "C", "III", links=jittery(3))
    c = session(small_bank, small_data, "C", "III", links=jittery(4))
    assert a.record() == b.record()
    np.testing.assert_array_equal(a.trace["pos"], b.trace["pos"])
    assert a.record() != c.record()


def test_the_robot_state_comes_back_to_the_remote(small_bank, small_data):
    from teleseg.protocols import DirectRemote

    seen = []
    orig = DirectRemote.on_state

    def spy(self, msg):
        seen.append(msg)
        orig(self, msg)

    DirectRemote.on_state = spy
    try:
        session(small_bank, small_data, "O", "direct", d=0.1)
    finally:
        DirectRemote.on_state = orig
    assert len(seen) > 20 and all(m.kind == "state" for m in seen)
    assert seen[-1].t_op > 0.5  # the robot's progress, reported back


def test_a_jitter_buffer_smooths_direct_teleoperation(small_bank, small_data):
    """Over a jittery stream samples arrive in bursts; playing them out at a steady delay
    trades a little lag for a much smoother path."""
    def jittery():
        return (Link(UniformJitter(0.3, 0.1), mode="stream", seed=11),
                Link(UniformJitter(0.3, 0.1), mode="stream", seed=12))

    raw = session(small_bank, small_data, "C", "direct", links=jittery())
    buffered = session(small_bank, small_data, "C", "direct", links=jittery(),
                       jitter_buffer=0.1)
    assert buffered.peak_error_cm < raw.peak_error_cm
    assert buffered.peak_jerk < raw.peak_jerk
    assert buffered.completion_lag_s > raw.completion_lag_s  # the price: a steadier delay


def test_one_remote_draws_an_operators_letters_one_after_the_other(small_bank, small_data):
    """The same Remote through several sessions: each letter starts afresh (reset), and the
    tempo it measured on the letters before carries over."""
    from teleseg.data.features import retimed
    from teleseg.protocols import PROTOCOLS

    cfg = SessionConfig(protocol="II", scenario="const-0.4")
    remote = PROTOCOLS["II"](small_bank, ttl=cfg.ttl, speedup=cfg.speedup)
    results = []
    for lab in ("B", "P", "O"):
        pos = retimed(small_data[lab].pos[0], 1.25)
        results.append(run_session(small_bank, pos, lab, IntegratorPlant(dt=1 / 250), cfg,
                                   links=const(0.4), remote=remote))
    assert all(r.robot_finish_s is not None and r.limit_violations == 0 for r in results)
    assert abs(remote.filter.tempo / 1.25 - 1) < 0.03 and len(remote.tempo.measurements) == 3
    # counted afresh for each letter: the last one's samples, not the three letters'
    last = len(retimed(small_data["O"].pos[0], 1.25))
    assert 0 < results[-1].messages["sample"] <= last
    with pytest.raises(ValueError, match="the remote runs protocol II, the session III"):
        run_session(small_bank, small_data["B"].pos[0], "B", IntegratorPlant(dt=1 / 250),
                    SessionConfig(protocol="III"), links=const(0.4), remote=remote)
    with pytest.raises(ValueError, match="the oracle remote was told P, the operator draws B"):
        run_session(small_bank, small_data["B"].pos[0], "B", IntegratorPlant(dt=1 / 250),
                    SessionConfig(protocol="oracle"), links=const(0.4),
                    remote=PROTOCOLS["oracle"](small_bank, "P", ttl=2.5))
    # a Remote whose messages would expire sooner than the session's is refused, not used
    with pytest.raises(ValueError, match="time-to-live 1 s"):
        run_session(small_bank, small_data["B"].pos[0], "B", IntegratorPlant(dt=1 / 250), cfg,
                    links=const(0.4), remote=PROTOCOLS["II"](small_bank, ttl=1.0))


def test_a_session_runs_from_its_pieces_and_its_trace_keeps_what_was_dropped(small_bank,
                                                                            small_data):
    """The runner is a Session of explicit pieces: run by hand, its trace evaluates to
    run_session's record, and the Edge's drop counts survive the trace's JSON as Dropped."""
    from teleseg.protocols import PROTOCOLS, Edge
    from teleseg.sim.teleop import Dropped, ReplayStroke, Session, SessionTrace, evaluate

    pos = small_data["P"].pos[-1]
    cfg = SessionConfig(protocol="II", scenario="const-0.3")
    ref = run_session(small_bank, pos, "P", IntegratorPlant(dt=1 / 250), cfg,
                      links=const(0.3)).record()
    plant = IntegratorPlant(dt=1 / 250)
    remote = PROTOCOLS["II"](small_bank, speedup=cfg.speedup, ttl=cfg.ttl)
    edge = Edge(small_bank, plant.limits.motion)
    stroke = ReplayStroke(pos, small_bank.dt, "P")
    s = Session(stroke, remote, edge, plant, *const(0.3), cfg.settle_cm)
    s.run(stroke.end_time + cfg.tail_s + 2.5)
    assert s.delays and all(d == pytest.approx(0.3) for d in s.delays)
    edge.stats.stale += 2  # as if two samples had come out of order
    tr = s.recorder.trace(edge, s.delays)
    assert tr.dropped == Dropped(stale=2)
    back = SessionTrace.from_json(tr.to_json())
    assert isinstance(back.dropped, Dropped) and back.dropped == tr.dropped
    edge.stats.stale -= 2
    res = evaluate(s.recorder.trace(edge, s.delays), pos, small_bank.dt, "P", cfg,
                   plant.limits, plant.dt, remote.sent, remote.commit_t).record()
    assert res == ref
