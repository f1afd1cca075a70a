"""The per-tick code paths made cheaper for the live Edge (issue 10, load) give the same
results as the straightforward forms they replaced, kept here as the oracles."""

from __future__ import annotations

import json
from dataclasses import asdict

import numpy as np
import pytest

from teleseg.plants.limits import (
    Intervention,
    RobotLimits,
    SafeCommand,
    SafetyFilter,
    _ball_step,
    _upper_bound,
    _upper_reach,
    brake_command,
    safe_acceleration,
)
from teleseg.protocols.messages import Message

DT = 1.0 / 250.0


def reference_safe_acceleration(pos, vel, acc_cmd, limits, dt) -> SafeCommand:
    """The safety filter as it was written on numpy arrays (before the float fast path)."""
    n = limits.n_dims
    p = np.asarray(pos, dtype=float)
    v = np.asarray(vel, dtype=float)
    a_max, b = limits.a_max, limits.brake
    c = brake_command(v, limits, dt)
    if acc_cmd is None:
        return SafeCommand(c, Intervention.HOLD)
    try:
        a = np.array(acc_cmd, dtype=float).reshape(n)
    except (TypeError, ValueError):
        return SafeCommand(c, Intervention.NONFINITE)
    if not np.all(np.isfinite(a)):
        return SafeCommand(c, Intervention.NONFINITE)
    flags = Intervention.NONE
    m = float(np.abs(a).max())
    if m > b:
        u = a / m
        nu = float(np.linalg.norm(u))
        if m * nu > a_max:
            a = u * (a_max / nu)
            flags |= Intervention.ACCELERATION
    hi_eff = np.maximum(limits.hi, _upper_reach(p, v, c, b, dt))
    lo_eff = np.minimum(limits.lo, -_upper_reach(-p, -v, -c, b, dt))
    a_up = np.maximum(_upper_bound(p, v, hi_eff, b, dt), c)
    a_lo = np.minimum(-_upper_bound(-p, -v, -lo_eff, b, dt), c)
    t = np.clip(a, a_lo, a_up)
    if np.any(t != a):
        flags |= Intervention.WORKSPACE
    d = t - c
    s_acc = _ball_step(c, d, a_max)
    w0 = v + c * dt
    v_lim = max(limits.v_max, float(np.linalg.norm(w0)))
    s_vel = _ball_step(w0, d * dt, v_lim)
    if s_acc < 1.0:
        flags |= Intervention.ACCELERATION
    if s_vel < 1.0:
        flags |= Intervention.SPEED
    s = min(s_acc, s_vel)
    out = t if s >= 1.0 else c + s * d
    na = float(np.linalg.norm(out))
    if na > a_max:
        out = out * (a_max / na)
    return SafeCommand(out, flags)


@pytest.mark.parametrize("n_dims", [2, 3])
def test_safety_filter_equals_its_vectorized_form(n_dims):
    """Seeded random states (inside and outside the safe set, near the walls, over the speed
    limit) and commands (small, large, huge, non-finite, None, malformed): same flags, same
    acceleration to rounding."""
    lim = RobotLimits(workspace=((-12.0, 12.0),) * n_dims)
    rng = np.random.default_rng(1234)
    n_flags = {}
    for i in range(2000):
        scale = rng.choice([1.0, 12.0, 14.0])
        p = rng.uniform(-scale, scale, n_dims)
        v = rng.normal(0, rng.choice([1.0, 60.0, 200.0]), n_dims)
        kind = i % 10
        if kind == 0:
            cmd = None
        elif kind == 1:
            cmd = [np.nan] + [1.0] * (n_dims - 1)
        elif kind == 2:
            cmd = rng.normal(0, 1e300, n_dims)
        elif kind == 3:
            cmd = "not a command"
        elif kind == 4:
            cmd = np.zeros(n_dims + 1)
        else:
            cmd = rng.normal(0, rng.choice([10.0, 1000.0, 5000.0]), n_dims)
        ref = reference_safe_acceleration(p, v, cmd, lim, DT)
        out = safe_acceleration(p, v, cmd, lim, DT)
        assert out.flags == ref.flags, (p, v, cmd)
        assert out.acc.shape == (n_dims,) and out.acc.dtype == float
        np.testing.assert_allclose(out.acc, ref.acc, rtol=1e-12, atol=1e-9)
        n_flags[int(out.flags)] = n_flags.get(int(out.flags), 0) + 1
    # every branch was exercised: holds, garbage, each kind of clipping, untouched commands
    seen = 0
    for f in n_flags:
        seen |= f
    assert seen == int(Intervention.NONFINITE | Intervention.ACCELERATION | Intervention.SPEED
                       | Intervention.WORKSPACE | Intervention.HOLD)
    assert n_flags.get(0, 0) > 100


def test_safety_filter_counts_as_before():
    lim = RobotLimits()
    f = SafetyFilter(lim, DT)
    rng = np.random.default_rng(5)
    want = {fl.name: 0 for fl in Intervention if fl}
    n_int = n_hold = 0
    for i in range(500):
        cmd = None if i % 7 == 0 else rng.normal(0, 3000.0, 2)
        out = f(rng.uniform(-11, 11, 2), rng.normal(0, 50, 2), cmd)
        n_int += out.flags.modified
        n_hold += bool(out.flags & Intervention.HOLD)
        for fl in Intervention:
            if fl and fl in out.flags:
                want[fl.name] += 1
    assert f.counts == want and f.n_interventions == n_int and f.n_holds == n_hold
    assert f.n_steps == 500 and n_int > 50 and n_hold > 50


def test_safety_filter_still_refuses_a_bad_state():
    with pytest.raises(ValueError, match="finite"):
        safe_acceleration([np.nan, 0.0], [0.0, 0.0], [1.0, 1.0], RobotLimits(), DT)
    with pytest.raises(ValueError, match="shape"):
        safe_acceleration([0.0, 0.0, 0.0], [0.0, 0.0], [1.0, 1.0], RobotLimits(), DT)


MESSAGES = [
    Message("sample", 1, 0.5, position=(1.0, 2.0), velocity=(0.0, -1.5), t_op=0.1,
            session="s", stroke=3),
    Message("segment", 2, 1.0, ttl=2.5, letter="B", segment=2, entries=(0.0, 0.1, 0.3),
            waypoints=((1.0, 2.0), (3.0, 4.5)), speedup=2.0, t_op=0.3, tempo=1.05),
    Message("letter", 3, 1.5, letter="G", entries=(0.0, 0.2), speedup=1.5, t_op=0.4),
    Message("revision", 4, 1.6, letter="K", entries=(0.0,), speedup=2.0, t_op=0.5),
    Message("ack", 5, 2.0, acked=(1, 2, 3)),
    Message("state", 7, np.float64(3.25), t_op=0.0, position=(np.float64(1.0), 2.0),
            velocity=(0.0, 0.0), phase="ready", stroke=1),
    Message("end", 9, 4.0, t_op=1.9, position=(0.5, 0.25)),
    Message("start", 10, 4.5, stroke=2, position=(-3.0, 1e-17)),
    Message("beat", 11, 5.0, stroke=2),
    Message("clock", 1, 1e-9),
    Message("letter", 12, 5.5, letter="O", entries=(0.0, 0.2), speedup=2.0, t_op=0.6,
            origin=(1.0, -2.0), scale=1.15, linear=(1.1, 0.1, 0.0, 0.9)),
]


@pytest.mark.parametrize("msg", MESSAGES, ids=lambda m: m.kind)
def test_message_bytes_are_those_of_the_schema(msg):
    """The same bytes as ``json.dumps(asdict(msg), sort_keys=True)`` (the wire format is
    unchanged) without the placement fields when absent (they are written only when
    present), and they read back as the message."""
    from teleseg.protocols.messages import OMITTED_WHEN_ABSENT

    d = {k: v for k, v in asdict(msg).items() if v is not None or k not in OMITTED_WHEN_ABSENT}
    want = json.dumps(d, sort_keys=True, separators=(",", ":")).encode()
    assert msg.to_bytes() == want
    assert Message.from_bytes(want) == msg


@pytest.mark.parametrize("fields, why", [
    ({"send_time": float("nan")}, "send_time must be finite"),
    ({"ttl": float("inf")}, "ttl must be finite"),
    ({"position": (1.0, float("inf"))}, "finite"),
    ({"velocity": (float("nan"), 0.0)}, "finite"),
])
def test_message_checks_stay(fields, why):
    base = {"kind": "sample", "seq": 1, "send_time": 0.0, "t_op": 0.0,
            "position": (0.0, 0.0), "velocity": (0.0, 0.0)}
    with pytest.raises(ValueError, match=why):
        Message(**{**base, **fields})
    with pytest.raises(ValueError, match="non-decreasing"):
        Message("letter", 1, 0.0, letter="B", entries=(0.0, 0.3, 0.2), speedup=2.0, t_op=0.1)
    with pytest.raises(ValueError, match="positive speedup"):
        Message("letter", 1, 0.0, letter="B", entries=(0.0,), speedup=float("nan"), t_op=0.1)
    with pytest.raises(ValueError):  # a number too large for a float is not finite
        Message.from_bytes(b'{"kind":"beat","seq":1,"send_time":1' + b"0" * 400 + b',"version":3}')


def test_a_stalled_edge_loop_publishes_one_state_not_a_burst(small_bank):
    """After a stall of the control loop (its ticks resume 1 s later), the robot's state goes
    out at the next 60 Hz slot, once: not one state per tick until the schedule caught up
    (a starved loop did 60 times the state work, on every tick, and starved further)."""
    pytest.importorskip("zenoh")
    from teleseg.live.edge import EdgeConfig, EdgeNode
    from teleseg.live.run import free_port
    from teleseg.net.zenoh_transport import Node, make_config
    from teleseg.sim.clock import ManualClock

    clock = ManualClock(0.0)
    conf = make_config("peer", f"tcp/127.0.0.1:{free_port()}")
    conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{free_port()}"]))
    conf.insert_json5("connect/endpoints", "[]")
    with Node(conf, clock, "edge") as node:
        edge = EdgeNode(node, small_bank, EdgeConfig(session="stall"))
        edge.estimator.add(0.0, 0.0, 0.0)  # the session's clock is this one
        edge.planner.close()

        def states():
            return sum(e.stream == "state" for e in edge.wire.entries)
        period = edge.plant.dt
        for k in range(50):  # 0.2 s on time: 12 or 13 states at 60 Hz
            clock.set(k * period)
            edge.tick(k * period)
        before = states()
        assert 12 <= before <= 13
        for k in range(300, 310):  # the loop is back after a stall: ten ticks, 40 ms
            clock.set(k * period)
            edge.tick(k * period)
        assert states() - before in (2, 3)  # 40 ms at 60 Hz, not one per tick


def test_generated_letters_on_their_own_are_those_of_the_whole_set():
    """A Remote replaying generated letters makes only the bank's (teleseg.live.remote): the
    same demonstrations as in the whole set, so the bank's fingerprint check still holds."""
    from teleseg.data.sources import load_dataset

    whole = load_dataset("generated:3", dt=1 / 60)
    some = load_dataset("generated:3", dt=1 / 60, letters=["O", "C"])
    assert sorted(some.labels) == ["C", "O"]
    for L in "CO":
        np.testing.assert_array_equal(some[L].pos, whole[L].pos)
        assert some[L].dt == whole[L].dt
    sub = type(whole)(whole.name, {L: whole[L] for L in "CO"})
    assert type(whole)(some.name, {L: some[L] for L in "CO"}).fingerprint() == sub.fingerprint()
