"""The pure pieces of the live system, without processes: clock estimate, link models on
receipt, keys, the planner thread, the homing move, traces on the wire, the new messages."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from teleseg.live.clocksync import OffsetEstimator, SessionClock
from teleseg.net import keys
from teleseg.net.delayline import DelayLine
from teleseg.net.links import Link, UniformJitter
from teleseg.protocols.messages import MAX_BYTES, SCHEMA_VERSION, Message, MessageError
from teleseg.sim.clock import ManualClock


@given(offset=st.floats(-10, 10), legs=st.lists(st.tuples(st.floats(1e-4, 0.05),
                                                          st.floats(1e-4, 0.05)),
                                                min_size=1, max_size=40))
def test_the_offset_is_within_its_reported_error_whatever_the_legs(offset, legs):
    """Each probe's two legs take any times: the estimate is off by at most its error."""
    est = OffsetEstimator(window=16)
    t = 100.0
    for up, down in legs:
        t_remote = t + up + offset
        est.add(t, t_remote, t + up + down)
        t += 0.25
    assert abs(est.offset - offset) <= est.error + 1e-9
    best = min((u + d) for u, d in legs[-16:])
    assert est.error == pytest.approx(best / 2)


def test_the_min_round_trip_probe_wins_and_the_session_clock_never_goes_back():
    est = OffsetEstimator()
    est.add(0.0, 5.010, 0.020)  # symmetric 10 ms legs: offset 5.0
    est.add(1.0, 6.090, 1.100)  # a slow reply leg: ignored
    assert est.offset == pytest.approx(5.0) and est.error == pytest.approx(0.010)
    clock = ManualClock(2.0)
    sc = SessionClock(clock, est)
    assert sc.now() == pytest.approx(7.0)
    est.add(2.0, 6.999, 2.002)  # a better probe moves the offset back by 2 ms
    assert sc.now() == pytest.approx(7.0)  # held, not rewound
    clock.advance(0.01)
    assert sc.now() == pytest.approx(7.008)
    with pytest.raises(ValueError):
        est.add(3.0, 1.0, 2.9)


def test_the_delay_line_applies_the_link_on_receipt():
    link = Link(UniformJitter(0.1, 0.05), mode="stream", seed=3)
    ref = Link(UniformJitter(0.1, 0.05), mode="stream", seed=3)
    line = DelayLine(link)
    sends = np.arange(20) * 0.02
    for i, t in enumerate(sends):
        recv = t + (0.3 if i == 7 else 0.001)  # message 7 really came late
        line.push(i, t, recv)
    out = line.pop_due(10.0)
    want = np.maximum.accumulate([max(ref.send(t, i)[0][0], t + (0.3 if i == 7 else 0.001))
                                  for i, t in enumerate(sends)])  # in order: 7 holds up 8..
    assert [m for _, m in out] == list(range(20))  # in order, as a stream
    np.testing.assert_allclose([t for t, _ in out], want)
    assert line.pop_due(20.0) == [] and len(line) == 0
    bare = DelayLine(None)
    bare.push("a", 0.0, 0.004)
    assert bare.pop_due(0.003) == [] and bare.pop_due(0.004) == [(0.004, "a")]
    line.push("late", 0.1, 0.2)  # a send time before the last one is clamped
    assert line.n_clamped == 1


def test_keys_are_one_chunk_per_session_and_hash():
    assert keys.session_key("s1", "cmd") == "teleseg/s1/cmd"
    assert keys.alive("s1", "edge") == "teleseg/s1/alive/edge"
    sha = "ab" * 32
    assert keys.sha_of_cloud_key(keys.cloud_alive(sha)) == sha
    for bad in ("a/b", "*", "", "x" * 65, "s$"):
        with pytest.raises(ValueError, match="session name"):
            keys.session_key(bad, "cmd")
    with pytest.raises(ValueError, match="SHA-256"):
        keys.bank("abc")


def _on_planner_thread(bank, lim, job):
    """``job`` computed on a live Edge's planner thread: its one result and the planner's
    compute times."""
    from teleseg.live.planner import ThreadPlanner

    p = ThreadPlanner(bank, lim)
    try:
        p.submit(job)
        end = time.monotonic() + 10
        got = []
        while not got and time.monotonic() < end:
            got = p.collect()
            time.sleep(0.005)
    finally:
        p.close()
    (result,) = got
    return result, p.times


def test_the_planner_thread_computes_what_the_edge_would(small_bank):
    from teleseg.protocols.edge import PlanJob
    from teleseg.synthesis.trajectory import Limits

    lim = Limits(300.0, 1e4)
    msg = Message("letter", 1, 0.0, t_op=0.2, letter="B", entries=(0.0, 0.1), speedup=2.0)
    job = PlanJob(1, msg, 0.2, 0.2, np.array([0.0, 0.0, 1.0, 0.0]), True, None, True)
    (j, traj), times = _on_planner_thread(small_bank, lim, job)
    assert j is job and job.compute_s is not None and job.compute_s > 0
    np.testing.assert_array_equal(traj.positions, job.compute(small_bank, lim).positions)
    assert times["letter"] == [job.compute_s]


def test_the_live_edges_planner_synthesizes_a_placed_letter_as_the_simulators(small_bank):
    """A placed command off the wire (its bytes), computed on the live Edge's planner thread:
    the simulator's Edge plan of the same command, moved and scaled where the operator drew."""
    from teleseg.protocols import Edge
    from teleseg.protocols.edge import PlanJob
    from teleseg.synthesis.trajectory import Limits

    lim = Limits(300.0, 1e4)
    sent = Message("letter", 1, 0.0, t_op=0.0, letter="B", entries=(0.0,), speedup=2.0,
                   origin=(3.0, -1.0), scale=1.15)
    msg = Message.from_bytes(sent.to_bytes())
    assert msg == sent
    x0 = np.array([3.0, -1.0, 0.0, 0.0])
    job = PlanJob(1, msg, 0.0, 0.0, x0, True, None, True)
    (_, traj), _ = _on_planner_thread(small_bank, lim, job)
    e = Edge(small_bank, lim)
    e.reset(x0[:2])
    e.on_message(0.0, msg)
    np.testing.assert_array_equal(traj.positions, e.plan.traj.positions)
    unplaced = Edge(small_bank, lim)
    unplaced.reset(x0[:2])
    unplaced.on_message(0.0, Message("letter", 1, 0.0, t_op=0.0, letter="B", entries=(0.0,),
                                     speedup=2.0))
    assert np.abs(unplaced.plan.traj.positions[-1] - traj.positions[-1]).max() > 1.0


def test_homing_is_a_minimum_jerk_move_within_half_the_limits():
    from teleseg.live.edge import min_jerk
    from teleseg.plants import RobotLimits

    lim = RobotLimits()
    p0, p1 = np.array([-9.0, 8.0]), np.array([7.0, -6.0])
    T = min_jerk(p0, p1, lim, 0.0)[3]
    ts = np.linspace(0, T, 400)
    pv = [min_jerk(p0, p1, lim, t) for t in ts]
    v = np.array([np.linalg.norm(x[1]) for x in pv])
    a = np.array([np.linalg.norm(x[2]) for x in pv])
    assert v.max() <= 0.5 * lim.v_max * 1.001 and a.max() <= 0.5 * lim.a_max * 1.001
    np.testing.assert_allclose(pv[0][0], p0)
    np.testing.assert_allclose(pv[-1][0], p1, atol=1e-9)
    assert v[-1] < 1e-9 and np.allclose(min_jerk(p0, p1, lim, T + 1)[0], p1)


def test_a_trace_survives_json_and_evaluates_the_same(small_bank, small_data):
    """The live Remote evaluates the trace it got as JSON: the same numbers as in memory."""
    from teleseg.plants import IntegratorPlant
    from teleseg.sim.teleop import SessionConfig, SessionTrace, evaluate, run_session

    pos = small_data["B"].pos[-1]
    cfg = SessionConfig(protocol="II", scenario="paper-0.3")
    plant = IntegratorPlant(dt=1 / 250)
    res = run_session(small_bank, pos, "B", plant, cfg, keep_trace=True)
    # rebuild the trace the session recorded, through its JSON form
    import teleseg.sim.teleop as teleop

    kept = {}
    orig = teleop.evaluate

    def spy(trace, *a, **k):
        kept["trace"] = trace
        return orig(trace, *a, **k)

    teleop.evaluate = spy
    try:
        run_session(small_bank, pos, "B", IntegratorPlant(dt=1 / 250), cfg)
    finally:
        teleop.evaluate = orig
    back = SessionTrace.from_json(json.loads(json.dumps(kept["trace"].to_json())))
    again = evaluate(back, pos, small_bank.dt, "B", cfg, plant.limits, plant.dt,
                     dict(res.messages), res.commit_time_s)
    assert again.record() == res.record()
    shifted = back.shifted(100.0)
    assert shifted.robot_finish == pytest.approx(back.robot_finish + 100.0)
    assert np.isneginf(shifted.progress[0]) == np.isneginf(back.progress[0])


def test_the_messages_of_the_live_nodes():
    s = Message("start", 3, 1.0, stroke=2, position=(1.0, 2.0))
    assert Message.from_bytes(s.to_bytes()) == s
    a = Message("ack", 4, 1.0, acked=(5, 6))
    assert Message.from_bytes(a.to_bytes()) == a
    st_ = Message("state", 5, 1.0, t_op=0.0, position=(0.0, 0.0), velocity=(0.0, 0.0),
                  stroke=1, phase="ready")
    assert Message.from_bytes(st_.to_bytes()) == st_
    with pytest.raises(MessageError, match="start message needs"):
        Message("start", 1, 0.0, position=(0.0, 0.0))
    with pytest.raises(MessageError, match="ack message needs"):
        Message("ack", 1, 0.0, acked=())
    with pytest.raises(MessageError, match="phase"):
        Message("beat", 1, 0.0, phase="dancing")
    with pytest.raises(MessageError, match="more than"):
        Message.from_bytes(b" " * (MAX_BYTES + 1))
    with pytest.raises(MessageError, match="position must be a list of numbers"):
        Message.from_bytes(b'{"kind":"sample","seq":1,"send_time":0,"position":"ab",'
                           b'"velocity":[0,0],"t_op":0,"version":%d}' % SCHEMA_VERSION)
    with pytest.raises(MessageError, match="schema version"):
        Message.from_bytes(b'{"kind":"beat","seq":1,"send_time":0}')


def test_a_zenoh_json5_file_configures_a_node(tmp_path):
    """--zenoh-config: a JSON5 file (comments, trailing commas) instead of the defaults; a
    client and a router from files talk; a broken file is refused naming it."""
    pytest.importorskip("zenoh")
    from teleseg.live.run import free_port
    from teleseg.net.zenoh_transport import Node, make_config
    from teleseg.sim.clock import WallClock

    port = free_port()
    router = tmp_path / "router.json5"
    router.write_text('{ mode: "router", // the Cloud\n listen: { endpoints: '
                      f'["tcp/127.0.0.1:{port}"], }}, scouting: {{ multicast: '
                      '{ enabled: false } } }')
    client = tmp_path / "client.json5"
    client.write_text(f'{{ mode: "client", connect: {{ endpoints: ["tcp/127.0.0.1:{port}"] }},'
                      ' scouting: { multicast: { enabled: false } } }')
    got = []
    with Node(make_config(file=router), WallClock(), "r") as r, \
            Node(make_config(file=client), WallClock(), "c") as c:
        c.subscribe_messages("teleseg/x/cmd", lambda m, t: got.append(m))
        time.sleep(0.3)
        send = r.sender("teleseg/x/cmd")
        for i in range(50):
            send(Message("beat", i, 0.0))
            if got:
                break
            time.sleep(0.05)
    assert got and got[0].kind == "beat"
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(ValueError, match="bad.json5"):
        make_config(file=bad)


def test_the_bank_is_fetched_by_its_hash_and_anything_else_refused(small_bank):
    """A Cloud serves the bank by hash; a node fetches and verifies it, and refuses a bank
    answered under another bank's hash, or bytes that are not a bank."""
    pytest.importorskip("zenoh")
    from teleseg.cloud.bank import BankError
    from teleseg.live.cloud import fetch_bank, serve_bank
    from teleseg.live.run import free_port
    from teleseg.net.zenoh_transport import Node, make_config
    from teleseg.sim.clock import WallClock

    ep = f"tcp/127.0.0.1:{free_port()}"
    with Node(make_config("router", ep), WallClock(), "cloud") as cloud, \
            Node(make_config("client", ep), WallClock(), "edge") as edge:
        sha = serve_bank(cloud, small_bank)
        got = fetch_bank(edge, timeout=10)  # the hash from the Cloud's token
        assert got.content_hash == sha and got.labels == small_bank.labels
        assert fetch_bank(edge, sha, timeout=10).content_hash == sha
        other = small_bank.with_calibration({"temperature": 3.0})
        liar = "0" * 64
        cloud.queryable(keys.bank(liar), lambda: other.to_bytes())  # another bank
        with pytest.raises(BankError, match="refused"):
            fetch_bank(edge, liar, timeout=2)
        junk = "1" * 64
        cloud.queryable(keys.bank(junk), lambda: b"not a bank")
        with pytest.raises(BankError, match="refused"):
            fetch_bank(edge, junk, timeout=2)
        with pytest.raises(BankError, match="no Cloud served"):
            fetch_bank(edge, "2" * 64, timeout=0.5)


def test_an_edge_keeps_its_settings_across_a_bank_switch(small_bank):
    """A bank switch (between letters, ``EdgeNode._use_bank``) rebuilds the Edge block with the
    node's settings: a ``speedup_mode="fit"`` Edge stayed "fit" only until the first switch."""
    pytest.importorskip("zenoh")
    from teleseg.live.edge import EdgeConfig, EdgeNode
    from teleseg.live.run import free_port
    from teleseg.net.zenoh_transport import Node, make_config
    from teleseg.sim.clock import ManualClock

    conf = make_config("peer", f"tcp/127.0.0.1:{free_port()}")
    conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{free_port()}"]))
    conf.insert_json5("connect/endpoints", "[]")
    with Node(conf, ManualClock(0.0), "edge") as node:
        edge = EdgeNode(node, small_bank, EdgeConfig(session="switch", speedup_mode="fit"))
        try:
            before = edge.edge
            assert before.speedup_mode == "fit"
            edge._use_bank(small_bank)
            assert edge.edge is not before and edge.planner is edge.edge.planner
            assert edge.edge.speedup_mode == "fit"
            assert edge.edge.workspace == before.workspace
        finally:
            edge.planner.close()
