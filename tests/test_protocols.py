"""Protocol blocks (Remote, Edge, messages, timelines) driven by a minimal constant-delay loop.

The full simulator with link models and plants is tested in test_teleop.py; here the blocks
are fed directly, which is what "they know neither the clock nor the transport" buys.
"""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.protocols import PROTOCOLS, SCHEMA_VERSION, Edge, Message, MessageError
from teleseg.protocols.timeline import alpha_at, entries_from_states, state_at
from teleseg.synthesis.trajectory import Limits


def drive(bank, proto, pos, delay, ctrl_hz=240.0, remote_kw=None, mangle=None):
    """Operator -> Remote -> constant delay -> Edge -> perfect plant; returns what happened."""
    dt = bank.dt
    vel = np.gradient(pos, dt, axis=0)
    remote = PROTOCOLS[proto](bank, **(remote_kw or {}))
    edge = Edge(bank, Limits(300.0, 1e4))
    edge.reset(pos[0])
    events, k = [], 0
    for t in range(len(pos)):
        msgs = remote.on_sample(t * dt, pos[t], vel[t])
        if t == len(pos) - 1:
            msgs += remote.on_end(t * dt, pos[t])
        for m in msgs:
            for arrive, mm in (mangle(t * dt + delay, m) if mangle else [(t * dt + delay, m)]):
                events.append((arrive, k, mm))
                k += 1
    events.sort(key=lambda e: (e[0], e[1]))
    now, i, path, modes = 0.0, 0, [], []
    end = (len(pos) - 1) * dt
    while now < end + delay + 3.0:
        while i < len(events) and events[i][0] <= now:
            edge.on_message(now, events[i][2])
            i += 1
        r = edge.step(now)
        edge.observe(now, r.position, r.velocity)
        path.append(r.position)
        modes.append(r.mode)
        if edge.finish_time is not None and now > edge.finish_time + 0.05:
            break
        now += 1.0 / ctrl_hz
    lag = None if edge.finish_time is None else edge.finish_time - end
    return remote, edge, np.array(path), lag, modes


def test_message_round_trip_and_schema_errors():
    m = Message("letter", 3, 1.25, ttl=0.5, t_op=1.2, letter="B", entries=(0.0, 0.3, 0.9),
                speedup=2.0)
    back = Message.from_bytes(m.to_bytes())
    assert back == m and back.is_command()
    assert m.expired(1.8) and not m.expired(1.7)
    s = Message("sample", 0, 0.0, t_op=0.0, position=(1.0, 2.0), velocity=(0.0, 0.0))
    assert Message.from_bytes(s.to_bytes()) == s
    with pytest.raises(MessageError, match="kind"):
        Message("teleport", 0, 0.0)
    with pytest.raises(MessageError, match="sample message needs position"):
        Message("sample", 0, 0.0, t_op=0.0)
    with pytest.raises(MessageError, match="speedup"):
        Message("letter", 1, 0.0, t_op=0.0, letter="A", entries=(0.0,), speedup=-1.0)
    with pytest.raises(MessageError, match="entries"):
        Message("letter", 1, 0.0, t_op=0.0, letter="A", entries=(0.5, 0.1), speedup=2.0)
    with pytest.raises(MessageError, match="version"):
        ours = f'"version":{SCHEMA_VERSION}'.encode()
        Message.from_bytes(m.to_bytes().replace(ours, b'"version":7'))
    with pytest.raises(MessageError, match="unknown fields"):
        Message.from_bytes(b'{"kind":"end","seq":1,"send_time":0,"teleport":1}')
    with pytest.raises(MessageError, match="not a JSON"):
        Message.from_bytes(b"\xff\x00")
    e = Message("end", 9, 3.0, t_op=2.0, position=(1.5, -2.0))
    assert Message.from_bytes(e.to_bytes()) == e
    with pytest.raises(MessageError, match="end message needs t_op"):
        Message("end", 9, 3.0)
    with pytest.raises(MessageError, match="end position must be finite"):
        Message("end", 9, 3.0, t_op=2.0, position=(float("nan"), 0.0))


def test_lost_tail_samples_the_end_still_brings_the_robot_to_the_pen_up_pose(small_bank,
                                                                           small_data):
    """Direct following whose last 12 samples are lost: the end carries where the pen was
    lifted, so the Edge follows to it and finishes there instead of waiting forever."""
    pos = small_data["C"].pos[-1]
    last = (len(pos) - 1) * small_bank.dt

    def mangle(arrive, m):
        if m.kind == "sample" and m.t_op > last - 12 * small_bank.dt:
            return []
        return [(arrive, m)]

    _, edge, path, lag, _ = drive(small_bank, "direct", pos, delay=0.2, mangle=mangle)
    assert lag is not None and lag < 0.5
    np.testing.assert_allclose(path[-1], pos[-1], atol=1e-6)


def test_the_remote_repeats_the_end_until_the_robot_gets_there(small_bank):
    from teleseg.protocols import remote as remote_mod

    r = PROTOCOLS["direct"](small_bank)
    r.on_sample(2.0, (1.0, 2.0), (0.0, 0.0))
    first = r.on_end(2.0, (1.0, 2.0))
    assert [m.kind for m in first] == ["end"] and first[0].position == (1.0, 2.0)
    assert r.on_tick(2.05) == []  # not yet: one repeat per END_REPEAT_S
    again = r.on_tick(2.0 + remote_mod.END_REPEAT_S)
    assert len(again) == 1 and again[0].send_time > first[0].send_time
    assert again[0].t_op == 2.0 and again[0].seq > first[0].seq  # fresh, same end
    r.on_state(Message("state", 1, 2.2, t_op=1.5, position=(0.0, 0.0), velocity=(0.0, 0.0)))
    assert r.on_tick(2.25) == []  # the next wait is twice as long
    assert len(r.on_tick(2.3)) == 1  # the robot is not there yet
    r.on_state(Message("state", 2, 2.4, t_op=2.0, position=(1.0, 2.0), velocity=(0.0, 0.0)))
    assert r.on_tick(2.8) == []  # arrived: no more repeats
    r2 = PROTOCOLS["direct"](small_bank)
    # no sample streamed up to the end (as after a commit): the end carries no pose to guess
    assert r2.on_end(0.0, (1.0, 2.0))[0].position is None
    times = [0.05 * k for k in range(1, 400)]
    sent = [t for t in times if r2.on_tick(t)]
    assert len(sent) == remote_mod.END_REPEATS  # never acknowledged: a bounded number
    gaps = np.diff([0.0] + sent)
    assert np.all(np.diff(gaps) >= -1e-9) and gaps.max() <= remote_mod.END_REPEAT_MAX_S + 0.05


def test_timeline_and_alpha():
    times = np.arange(10) * 0.1
    states = np.array([0, 0, 1, 0, 1, 2, 2, 2, 3, 3])  # a filter that steps back once
    e = entries_from_states(states, times, 5)
    np.testing.assert_allclose(e, [0.0, 0.2, 0.5, 0.8])
    assert state_at(e, 0.55) == (2, 0.5)


def test_alpha_at_conditions_the_duration_on_elapsed_time(small_bank):
    p = small_bank.letter_hsmm("A")
    a = alpha_at(p, (0.0, 0.2), 0.25, small_bank.dt)  # 6 samples into state 1
    assert a.shape == p.duration_pmf.shape and a[1].sum() == pytest.approx(1.0)
    want = p.duration_pmf[1, 5:] / p.duration_pmf[1, 5:].sum()
    np.testing.assert_allclose(a[1, :len(want)], want)


@pytest.mark.parametrize("proto", sorted(PROTOCOLS))
def test_every_protocol_draws_the_letter(small_bank, small_data, proto):
    pos = small_data["P"].pos[-1]
    kw = {"letter": "P"} if proto == "oracle" else None
    remote, edge, path, lag, modes = drive(small_bank, proto, pos, delay=0.3, remote_kw=kw)
    assert lag is not None, "the robot never finished the letter"
    # the robot drew the letter: every operator point is near the robot's path
    d = np.linalg.norm(pos[:, None] - path[None], axis=-1).min(1)
    assert np.median(d) < 1.0 and d.max() < 4.0
    if proto == "direct":
        assert lag == pytest.approx(0.3, abs=0.02)
        assert set(modes) <= {"follow", "hold"}
    if proto == "I":  # it replayed stored segments, not just followed the samples
        assert edge.stats.plans >= 1 and "plan" in modes
    if proto == "oracle":  # the bound: (1 - 1/s) T of the delay hidden
        T = (len(pos) - 1) * small_bank.dt
        s = edge.stats.speedups[0]
        assert lag == pytest.approx(0.3 - (1 - 1 / s) * T, abs=0.05)
    if proto in ("II", "III"):
        assert remote.committed == small_bank.index("P")
        assert lag < 0.3  # the delay was (partly) hidden inside the motion
        assert "plan" in modes


def test_protocol_ii_hides_half_the_second_phase(small_bank, small_data):
    """With a constant delay the robot is at the commit point when the letter arrives, so it
    finishes ``delay - (T - t_commit) / s`` after the operator (section 7.2)."""
    pos = small_data["O"].pos[-1]
    T = (len(pos) - 1) * small_bank.dt
    remote, edge, _, lag, _ = drive(small_bank, "II", pos, delay=0.4)
    s = edge.stats.speedups[0]
    predicted = 0.4 - (T - remote.commit_t) * (1 - 1 / s)
    assert lag == pytest.approx(predicted, abs=0.05)


def test_expired_duplicate_and_reordered_commands_are_not_executed(small_bank, small_data):
    pos = small_data["B"].pos[-1]

    def mangle(arrive, m):
        if m.kind == "letter":  # late beyond its ttl, plus an on-time duplicate of a sample
            return [(m.send_time + m.ttl + 0.2, m)]
        if m.kind == "sample" and m.seq == 5:
            return [(arrive, m), (arrive + 0.01, m)]
        return [(arrive, m)]

    remote, edge, _, lag, _ = drive(small_bank, "II", pos, delay=0.2, mangle=mangle)
    assert edge.stats.expired == 1 and edge.stats.duplicate == 1
    assert edge.stats.plans == 0  # the stale commit never ran
    # with the samples stopped after the commit, the Edge holds rather than guess
    assert edge.committed_letter is None


def test_a_wrong_commit_is_revised_from_the_actual_state(small_bank, small_data):
    """A commit rule that fires far too early commits wrongly; the revision re-plans."""
    from teleseg.recognition import CommitRule

    pos = small_data["R"].pos[-1]
    remote, edge, path, lag, _ = drive(small_bank, "II", pos, delay=0.2,
                                       remote_kw={"rule": CommitRule(window=2)})
    assert remote.revisions >= 1 and edge.stats.revisions == remote.revisions
    assert edge.committed_letter == "R"
    step = np.linalg.norm(np.diff(path, axis=0), axis=-1)
    assert step.max() < 300.0 / 240.0 * 1.5  # no jump beyond the speed limit


def test_unknown_letter_or_segment_is_rejected_not_executed(small_bank):
    edge = Edge(small_bank, Limits(300.0, 1e4))
    edge.reset(np.zeros(2))
    for seq, (letter, segment) in enumerate((("Q", None), ("A", 99))):
        kind = "letter" if segment is None else "segment"
        edge.on_message(0.0, Message(kind, seq, 0.0, t_op=0.0, letter=letter, segment=segment,
                                     entries=(0.0,), speedup=2.0))
    assert edge.stats.rejected == 2 and edge.plan is None
    assert edge.reference(0.1).mode == "hold"


def test_protocol_iii_releases_segments_only_after_the_top_letter_held_its_window(small_bank,
                                                                                  small_data):
    """A segment goes out only once the same letter has been on top for ``window`` samples
    in a row (the run is the SegmentRemote's own, whatever else the Remote records)."""
    dt = small_bank.dt
    seen = 0
    for lab in ("B", "P", "R"):
        pos = small_data[lab].pos[0]
        vel = np.gradient(pos, dt, axis=0)
        remote = PROTOCOLS["III"](small_bank, window=10)
        tops = []
        for t in range(len(pos)):
            msgs = remote.on_sample(t * dt, pos[t], vel[t])
            tops.append(int(remote.filter.result().top))
            for m in msgs:
                if m.kind == "segment":
                    seen += 1
                    run = tops[::-1]
                    held = next((i for i, v in enumerate(run) if v != run[0]), len(run))
                    assert held >= 10, (lab, t, held)
                    assert m.letter == small_bank.labels[tops[-1]]
    assert seen > 0


# ------------------------------------------------------------------------------------------
# the Edge's control tick: one declared update, an output that only reads the state
# ------------------------------------------------------------------------------------------
class DeferredPlanner:
    """Computes each job for real, but hands it over only ``ticks`` collects after it was
    submitted: a planner off the control thread that takes that many control ticks."""

    def __init__(self, bank, limits, ticks=1):
        self.bank, self.limits, self.ticks, self.jobs = bank, limits, ticks, []

    def submit(self, job):
        self.jobs.append([job, self.ticks])

    def collect(self):
        out = []
        for entry in self.jobs:
            entry[1] -= 1
            if entry[1] <= 0:
                out.append((entry[0], entry[0].compute(self.bank, self.limits)))
        self.jobs = [e for e in self.jobs if e[1] > 0]
        return out


def _sample_msgs(bank, pos, upto=None):
    dt = bank.dt
    vel = np.gradient(pos, dt, axis=0)
    return [Message("sample", i, i * dt, ttl=2.5, t_op=i * dt, position=tuple(pos[i]),
                    velocity=tuple(vel[i])) for i in range(len(pos) if upto is None else upto)]


def test_output_only_reads_the_state(small_bank, small_data):
    pos = small_data["B"].pos[0]
    remote = PROTOCOLS["II"](small_bank)
    edge = Edge(small_bank, Limits(300.0, 1e4))
    edge.reset(pos[0])
    dt = small_bank.dt
    vel = np.gradient(pos, dt, axis=0)
    for t in range(60):
        for m in remote.on_sample(t * dt, pos[t], vel[t]):
            edge.on_message(t * dt + 0.1, m)
    assert remote.committed is not None and edge.plan is not None
    now = edge.plan.t_start + 0.05
    edge.update(now)
    before = (edge.progress, edge.mode, edge.plan.t_start, edge.letter_done)
    a, b = edge.output(now), edge.output(now)
    assert (edge.progress, edge.mode, edge.plan.t_start, edge.letter_done) == before
    np.testing.assert_array_equal(a.position, b.position)
    assert a.mode == "plan"


@pytest.mark.parametrize("ticks", [1, 12])
def test_a_plan_computed_off_the_control_tick_swaps_in_where_the_robot_is(small_bank,
                                                                         small_data, ticks):
    """With a planner that delivers 1 or 12 control ticks (50 ms) later, the Edge keeps
    following until the plan is in, takes it up at the point nearest to the robot, and the
    letter ends as with the synthesis inside on_message."""
    pos = small_data["P"].pos[-1]
    _, inline, p_inline, lag_inline, _ = drive(small_bank, "II", pos, delay=0.3)
    import teleseg.protocols.edge as edge_mod

    made = []

    class Deferring(edge_mod.Edge):
        def __init__(self, bank, limits, **kw):
            super().__init__(bank, limits, planner=DeferredPlanner(bank, limits, ticks), **kw)
            made.append(self)

    orig = edge_mod.Edge
    try:
        globals()["Edge"] = Deferring
        _, deferred, p_def, lag_def, modes = drive(small_bank, "II", pos, delay=0.3)
    finally:
        globals()["Edge"] = orig
    assert made and deferred.stats.plans == inline.stats.plans == 1
    assert deferred.stats.replans == 0
    assert "follow" in modes[:modes.index("plan")]  # it followed while the plan was computed
    assert lag_def == pytest.approx(lag_inline, abs=(ticks + 2) / 240)
    assert np.abs(p_def[-1] - p_inline[-1]).max() < 0.05
    step = np.linalg.norm(np.diff(p_def, axis=0), axis=-1)
    assert step.max() < 300.0 / 240.0  # no jump at the swap


def test_deadman_brakes_and_nothing_resumes_with_a_jump(small_bank, small_data):
    from teleseg.protocols.edge import Liveness

    pos = small_data["C"].pos[0]
    edge = Edge(small_bank, Limits(300.0, 1e4), liveness=Liveness(deadman_s=0.1))
    edge.reset(pos[0])
    msgs = _sample_msgs(small_bank, pos)
    for m in msgs[:40]:
        edge.on_message(m.send_time + 0.05, m)
        r = edge.step(m.send_time + 0.05)
        edge.observe(m.send_time + 0.05, r.position, r.velocity)
    assert r.mode == "follow"
    t = msgs[39].send_time + 0.05
    assert edge.step(t + 0.09).mode != "brake"  # within the deadman time
    assert edge.step(t + 0.11).mode == "brake" and "deadman" in edge.stats.stops[0][1]
    for m in msgs[40:60]:  # the stream comes back: not followed (it would jump)
        edge.on_message(m.send_time + 0.5, m)
    assert edge.step(msgs[59].send_time + 0.5).mode == "brake"
    assert edge.stats.after_stop == 20
    # a fresh command is planned from where the robot actually is
    here = edge.pos.copy()
    cmd = Message("letter", 100, msgs[59].send_time, ttl=2.5, t_op=msgs[59].t_op, letter="C",
                  entries=(0.0, 0.3), speedup=2.0)
    edge.on_message(msgs[59].send_time + 0.5, cmd)
    assert edge.stopped is None and edge.plan is not None
    np.testing.assert_allclose(edge.plan.traj.positions[0], here)
    assert 100 in edge.drain_acks() and edge.drain_acks() == []
    for m in msgs[60:70]:  # nor, after that command, are the samples followed again
        edge.on_message(m.send_time + 0.5, m)
    assert edge.stats.after_stop == 30 and len(edge.samples) == 40


def test_a_plan_goes_on_only_while_the_remote_is_heard_within_its_ttl(small_bank, small_data):
    from teleseg.protocols.edge import Liveness

    pos = small_data["O"].pos[0]
    for beats in (False, True):
        edge = Edge(small_bank, Limits(300.0, 1e4), liveness=Liveness(deadman_s=0.1))
        edge.reset(pos[0])
        cmd = Message("letter", 1, 0.0, ttl=0.3, t_op=0.0, letter="O", entries=(0.0,),
                      speedup=0.5)  # a slow plan, longer than the ttl
        edge.on_message(0.01, cmd)
        assert edge.plan is not None and edge.drain_acks() == [1]
        modes = []
        for k in range(1, 200):
            t = k / 250
            if beats and k % 25 == 0:
                edge.on_message(t, Message("beat", 1 + k, t, ttl=0.3))
            r = edge.step(t)
            edge.observe(t, r.position, r.velocity)
            modes.append(r.mode)
        if beats:
            assert "brake" not in modes
        else:
            assert modes[-1] == "brake" and "time-to-live" in edge.stats.stops[0][1]
            # the first tick past send_time + ttl of the newest message (0 + 0.3 s)
            assert (modes.index("brake") + 1) / 250 == pytest.approx(0.3, abs=0.005)
