"""Issue 10, load, third round: the hop's decomposition in ``teleseg bench live``, and the
changes that shortened it."""

from __future__ import annotations

import os
import threading
import time

import numpy as np
import pytest

from teleseg.bench.live import hop_parts, summarize_level


def _level(recs, hosts):
    return summarize_level(1, recs, hosts, 1.0, 1, "none", len(recs), 1.0)["level"]


def test_the_hop_parts_add_up_to_the_hop_message_by_message():
    rng = np.random.default_rng(3)
    n = 200
    send = np.cumsum(rng.uniform(0.01, 0.02, n))
    put = send + rng.uniform(0.0002, 0.002, n)
    recv = put + rng.uniform(0.0001, 0.003, n)
    offset = rng.uniform(-2e-4, 2e-4, n)
    received = [["sample", i + 1, send[i], recv[i], offset[i], 1e-4] for i in range(n)]
    recs = [{"session": "s", "ticks": 10, "deadlines": 10, "missed_deadlines": 0,
             "how": "done", "received": received}]
    # the Remote host's send times, a command the Edge never got among them
    sent = [[i + 1, send[i], put[i]] for i in range(n)] + [[n + 7, 99.0, 99.1]]
    hosts = [{"role": "remote", "cpu_s": 1.0, "wall_s": 1.0,
              "per_session": {"s": {"back_hop_ms": None, "sent": sent}}}]
    parts = hop_parts(recs, hosts)
    assert parts["n"] == n
    for k, v in (("remote", put - send), ("transport", recv - put), ("offset", offset)):
        assert np.isclose(parts[k]["median"], 1e3 * np.median(v), rtol=0, atol=1e-9)
        assert np.isclose(parts[k]["p99"], 1e3 * np.quantile(v, 0.99), rtol=0, atol=1e-9)
    lv = _level(recs, hosts + [{"role": "edge", "cpu_s": 1.0, "wall_s": 1.0, "ticks": 250,
                                "period_s": 0.004, "priority": "fifo 20",
                                "per_session": {}}])
    assert lv["hop_parts_ms"] == parts and lv["edge_priority"] == ["fifo 20"]
    hop = 1e3 * (recv + offset - send)
    assert np.isclose(lv["hop_delay_ms_median"], np.median(hop), rtol=0, atol=1e-9)
    # another session's numbers are not this one's
    other = [{"role": "remote", "cpu_s": 1.0, "wall_s": 1.0,
              "per_session": {"t": {"back_hop_ms": None, "sent": sent}}}]
    assert hop_parts(recs, other) is None and _level(recs, other)["hop_parts_ms"] is None


# ------------------------------------------------------------------ the sample, sent first
def _old_on_sample(remote, t_op, position, velocity):
    """``on_sample`` of every protocol as it was written before it was split in
    ``sample_first`` and ``sample_rest`` (the oracle)."""
    from teleseg.protocols.remote import (
        CommitRemote,
        OracleRemote,
        WaypointRemote,
    )

    if isinstance(remote, CommitRemote):  # II, III, the tree
        r = remote.observe(t_op, position, velocity)
        if remote.committed is not None:
            return remote._watch(t_op, r)
        out = [remote.sample_message(t_op, position, velocity)]
        return out + (remote._watch(t_op, r) or remote._release(t_op, r))
    if isinstance(remote, WaypointRemote):  # I
        r = remote.observe(t_op, position, velocity)
        out = [remote.sample_message(t_op, position, velocity)]
        v = np.asarray(velocity, float)
        acc = np.zeros_like(v) if remote._prev_vel is None else \
            (v - remote._prev_vel) / remote.bank.dt
        remote._prev_vel = v
        seg = remote.bank.segments[remote.bank.labels[int(r.top)]]
        h = float(v @ v / seg.scale[0] + acc @ acc / seg.scale[1])
        below = h < seg.threshold
        if below and not remote._below:
            d = np.linalg.norm(seg.waypoints - np.asarray(position, float), axis=-1)
            i = int(d.argmin())
            if remote.last_waypoint < i < seg.n_clusters - 1:
                remote.last_waypoint = i
                wp = (tuple(map(float, seg.waypoints[i])),
                      tuple(map(float, seg.waypoints[i + 1])))
                out.append(remote.command("segment", t_op, int(r.top), segment=i,
                                          waypoints=wp))
        remote._below = below
        return out
    if isinstance(remote, OracleRemote):
        first = not remote._times
        remote.observe(t_op, position, velocity)
        if first:
            remote.committed = remote.true_letter
            return [remote.command("letter", t_op, remote.true_letter)]
        return []
    remote.observe(t_op, position, velocity)  # direct
    return [remote.sample_message(t_op, position, velocity)]


def _protocol(name, bank):
    from teleseg.protocols import PROTOCOLS
    from teleseg.recognition import CommitRule

    kw = {"letter": "C"} if name == "oracle" else {}
    if name == "II":
        kw["rule"] = CommitRule(window=5)  # III and the tree: their defaults (segments first)
    return PROTOCOLS[name](bank, speedup=2.0, ttl=2.5, session="s", **kw)


@pytest.mark.parametrize("name", ["direct", "I", "II", "III", "tree", "oracle"])
def test_the_two_parts_of_a_sample_are_what_on_sample_was(small_bank, small_data, name):
    """Three letters drawn in a row (demonstrations of the generated data: the protocols
    commit, Protocols I and III release segments): the messages of ``sample_first`` and then
    ``sample_rest`` are those the unsplit ``on_sample`` made, in the same order, numbered
    alike; the recognizer ends in the same state. (The oracle pins the unplaced configuration:
    the test's Remotes have no placement.)"""
    split, whole = (_protocol(name, small_bank) for _ in range(2))
    kinds = set()
    for letter in ("C", "O", "B"):
        pos = small_data[letter].pos[-1]
        vel = np.gradient(pos, small_bank.dt, axis=0)
        a, b = [], []
        for i in range(len(pos)):
            t = i * small_bank.dt
            first = split.sample_first(t, pos[i], vel[i])
            assert all(m.kind == "sample" for m in first)
            a += first + split.sample_rest(t, pos[i], vel[i])
            b += _old_on_sample(whole, t, pos[i], vel[i])
        np.testing.assert_array_equal(split.filter.result().posterior,
                                      whole.filter.result().posterior)
        for x, out in ((split, a), (whole, b)):
            out += x.on_end(len(pos) * small_bank.dt, pos[-1])
            x.reset()
        assert a == b and a
        kinds |= {m.kind for m in a}
    assert (name in ("direct", "I", "II", "III", "tree")) == ("sample" in kinds)
    assert (name in ("II", "III", "tree", "oracle")) == ("letter" in kinds)
    assert (name in ("I", "III")) == ("segment" in kinds)


# ------------------------------------------------------------------ thread priorities
def _in_thread(fn):
    out = {}

    def run():
        try:
            out["v"] = fn()
        except BaseException as exc:  # pragma: no cover - reported below
            out["e"] = exc
    t = threading.Thread(target=run)
    t.start()
    t.join(10.0)
    if "e" in out:
        raise out["e"]
    return out["v"]


def _policy():
    tid = threading.get_native_id()
    return (os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority,
            os.getpriority(os.PRIO_PROCESS, tid))


@pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="Linux thread priorities")
def test_a_raised_thread_has_what_it_says_and_its_helpers_are_below_it(monkeypatch):
    """``raise_thread`` reports what the thread got, and it is so (a real-time policy where
    this process may, else a lower nice value, else nothing); the planner's worker and the
    reporter, started by such a thread, run at the helpers' level (the lowest real-time
    priority, or the normal policy and the process's nice value), not the control loop's;
    ``TELESEG_PRIORITY=off`` leaves the thread alone."""
    from teleseg.live.edge import Reporter
    from teleseg.live.planner import ThreadPlanner
    from teleseg.live.priority import _BASE_NICE, FIFO, NICE, raise_thread

    base = _in_thread(_policy)

    def raised():
        got = raise_thread("control")
        pol = _policy()
        seen = {}

        class Probe:  # a plan job that notes the worker thread's policy
            msg = type("M", (), {"kind": "letter", "letter": "C"})()

            def compute(self, bank, limits):
                seen["planner"] = _policy()

        planner = ThreadPlanner(None, None)
        planner.submit(Probe())
        rep = Reporter()
        rep.submit(lambda: seen.setdefault("reporter", _policy()))
        assert rep.flush(5.0)
        for _ in range(500):
            if planner.collect():
                break
            time.sleep(0.01)
        planner.close()
        return got, pol, seen

    got, pol, seen = _in_thread(raised)
    if got.startswith("fifo"):
        assert got == f"fifo {FIFO['control']}" and pol[:2] == (os.SCHED_FIFO, FIFO["control"])
        helper = (os.SCHED_FIFO, FIFO["helper"])  # the lowest real-time priority
    elif got.startswith("nice"):
        assert pol[:2] == base[:2] and pol[2] == int(got.split()[1]) <= NICE["control"]
        helper = (os.SCHED_OTHER, 0)
    else:
        assert got.startswith("unchanged") and pol == base
        helper = (os.SCHED_OTHER, 0)
    # not the control loop's priority, which they inherit: the helpers'
    assert seen["planner"] == seen["reporter"] and seen["planner"][:2] == helper
    if helper[0] == os.SCHED_OTHER:
        assert seen["planner"][2] == _BASE_NICE
    monkeypatch.setenv("TELESEG_PRIORITY", "off")
    got, pol = _in_thread(lambda: (raise_thread("io"), _policy()))
    assert got == "unchanged (TELESEG_PRIORITY=off)" and pol == base
    with pytest.raises(ValueError, match="role"):
        raise_thread("planner")


def test_overload_fires_once_after_a_second_with_most_deadlines_missed():
    """``Overload`` (rate 250 a second, more than half missed): silent within the first
    second and after a second of 125 misses (not more than half), fires at the end of the
    first second with 126, and only once."""
    from teleseg.live.priority import Overload

    o = Overload(10.0, 250.0)
    assert not o.update(10.5, 200)  # within the first second: not judged yet
    assert not o.update(11.0, 125) and o.last == 125
    assert not o.update(11.5, 400)
    assert o.update(12.0, 251) and o.last == 126 and o.fired
    assert not o.update(13.0, 1000) and o.last == 749  # once


def test_a_control_loop_that_cannot_keep_up_gives_up_its_priority(small_bank, monkeypatch):
    """The real loop (``run_edges``, one Edge node on a Zenoh peer session) whose ticks are
    made to take 12 ms (three periods; an injected delay after each real tick): where it
    got a real-time priority, it is back at the normal policy within about two seconds and
    says so (skipped where it may not get one)."""
    pytest.importorskip("zenoh")
    import json

    import teleseg.live.edge as le
    from teleseg.live.edge import EdgeConfig, EdgeNode, run_edges, wall_clock
    from teleseg.live.run import free_port
    from teleseg.net.zenoh_transport import Node, make_config

    real = le.tick_all
    seen = {}

    def slow(nodes, s):
        real(nodes, s)
        seen.setdefault("first", _policy())
        seen["last"] = (nodes[0].priority, _policy())  # what the loop said, what it had
        end = time.perf_counter() + 0.012
        while time.perf_counter() < end:
            pass
    monkeypatch.setattr(le, "tick_all", slow)
    conf = make_config("peer", f"tcp/127.0.0.1:{free_port()}")
    conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{free_port()}"]))
    conf.insert_json5("connect/endpoints", "[]")
    with Node(conf, wall_clock(), "edge") as node:
        e = EdgeNode(node, small_bank, EdgeConfig(session="ov"))
        stop = threading.Event()
        t = threading.Thread(target=run_edges, args=([e], stop))
        t.start()
        for _ in range(400):  # until a tick ran after the loop said it is not real-time
            said = seen.get("last", (None,))[0]  # (stopped sooner, the tick before the
            if said is not None and not said.startswith("fifo"):  # switch was the last)
                break
            time.sleep(0.01)
        stop.set()
        t.join(10.0)
    if seen["first"][0] != os.SCHED_FIFO:
        pytest.skip("SCHED_FIFO not permitted here: no priority to give up")
    said, policy = seen["last"]
    assert said == e.priority == "normal (overloaded)" and policy[0] == os.SCHED_OTHER



def test_the_control_loop_leaves_its_thread_at_the_priority_it_found(small_bank, monkeypatch):
    """``run_edges`` on a thread already at a real-time priority (one below the loop's):
    the loop raises it while it runs and gives it back as it was, not at the normal policy
    (a caller's own real-time thread). Skipped where the process may not use SCHED_FIFO."""
    pytest.importorskip("zenoh")
    import json

    from teleseg.live.edge import EdgeConfig, EdgeNode, run_edges, wall_clock
    from teleseg.live.run import free_port
    from teleseg.net.zenoh_transport import Node, make_config

    monkeypatch.setenv("TELESEG_PRIORITY", "fifo")
    conf = make_config("peer", f"tcp/127.0.0.1:{free_port()}")
    conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{free_port()}"]))
    conf.insert_json5("connect/endpoints", "[]")
    out = {}

    def caller(e, stop):
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(3))
        except PermissionError:
            out["skip"] = True
            return
        out["before"] = _policy()
        run_edges([e], stop)
        out["after"] = _policy()

    with Node(conf, wall_clock(), "edge") as node:
        e = EdgeNode(node, small_bank, EdgeConfig(session="pr"))
        stop = threading.Event()
        t = threading.Thread(target=caller, args=(e, stop))
        t.start()
        time.sleep(0.3)
        stop.set()
        t.join(10.0)
    if out.get("skip"):
        pytest.skip("SCHED_FIFO not permitted here")
    assert out["before"][:2] == (os.SCHED_FIFO, 3)
    assert e.priority.startswith("fifo")  # raised while it ran
    assert out["after"] == out["before"]

@pytest.mark.live
def test_the_bare_hop_experiment_runs_and_measures_every_put():
    """``bench/zenoh_hop.py --quick --busy --fifo``: router, publisher and subscriber as
    processes; every put arrives and its one-way delay is positive and below a second."""
    pytest.importorskip("zenoh")
    import re
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=str(root / "src"))
    out = subprocess.run([sys.executable, str(root / "bench" / "zenoh_hop.py"), "--quick",
                          "--busy", "--fifo"], capture_output=True, text=True, env=env,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    m = re.search(r"^(\d+) puts.*median ([\d.]+) p90 ([\d.]+) p99 ([\d.]+) max ([\d.]+)",
                  out.stdout, re.M)
    assert m and int(m.group(1)) == 200
    med, p90, p99, mx = map(float, m.groups()[1:])
    assert 0 < med <= p90 <= p99 <= mx < 1000
    bad = subprocess.run([sys.executable, str(root / "bench" / "zenoh_hop.py"), "--rate", "0"],
                         capture_output=True, text=True, env=env, timeout=60)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1
