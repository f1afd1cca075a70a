"""The Edge's control tick over all sessions of a process (issue 10, load): the batched plant
step equals the plants stepped one by one, and never sends a command outside the limits."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from teleseg.plants import IntegratorPlant, RobotLimits, Setpoint, in_safe_set
from teleseg.plants.batch import batchable, step_integrators, step_plants

DT = 1.0 / 250.0


def _refs(rng, n_dims, N, k):
    """Setpoints of every kind: normal, far off (the filter clips), huge, NaN, malformed,
    partial (None velocity or acceleration), and none (hold)."""
    out = []
    for i in range(N):
        kind = (i + k) % 9
        p = rng.uniform(-14, 14, n_dims)
        v = rng.normal(0, rng.choice([1.0, 60.0, 300.0]), n_dims)
        a = rng.normal(0, rng.choice([10.0, 1000.0, 5000.0]), n_dims)
        if kind == 0:
            out.append(None)
        elif kind == 1:
            out.append(Setpoint(np.array([np.nan] + [0.0] * (n_dims - 1)), v, a))
        elif kind == 2:
            out.append(Setpoint(p, v, rng.normal(0, 1e300, n_dims)))
        elif kind == 3:
            out.append(Setpoint("not a position", v, a))
        elif kind == 4:
            out.append(Setpoint(p, np.zeros(n_dims + 1), None))
        elif kind == 5:
            out.append(Setpoint(p, None, None))
        elif kind == 6:
            out.append("not a setpoint")
        else:
            out.append(Setpoint(p, v, a))
    return out


@pytest.mark.parametrize("n_dims", [2, 3])
def test_batched_step_equals_the_plants_stepped_one_by_one(n_dims):
    """Seeded states (inside and outside the safe set, over the speed limit, outside the
    box) and setpoints of every kind, 40 ticks: the same accelerations (to 1e-12), flags,
    states and filter counters as each plant's own step."""
    lim = RobotLimits(workspace=((-12.0, 12.0),) * n_dims)
    rng = np.random.default_rng(20261222)
    N = 11
    one = [IntegratorPlant(lim, dt=DT) for _ in range(N)]
    for p in one:
        scale = rng.choice([1.0, 11.9, 13.0])
        p._x = np.concatenate([rng.uniform(-scale, scale, n_dims),
                               rng.normal(0, rng.choice([1.0, 60.0, 200.0]), n_dims)])
    many = copy.deepcopy(one)
    assert batchable(many)
    seen = 0
    for k in range(40):
        refs = _refs(rng, n_dims, N, k)
        a = [p.step(r) for p, r in zip(one, refs, strict=True)]
        b = step_integrators(many, refs)
        for sa, sb in zip(a, b, strict=True):
            assert sb.flags == sa.flags
            assert sb.t == sa.t
            for f in ("pos", "vel", "acc"):
                np.testing.assert_allclose(getattr(sb, f), getattr(sa, f), rtol=1e-12,
                                           atol=1e-9)
            seen |= int(sa.flags)
        for pa, pb in zip(one, many, strict=True):  # keep them on the same states
            pb._x = pa._x.copy()
    for pa, pb in zip(one, many, strict=True):
        fa, fb = pa.filter, pb.filter
        assert (fb.n_steps, fb.n_interventions, fb.n_holds, fb.counts) == \
            (fa.n_steps, fa.n_interventions, fa.n_holds, fa.counts)
    assert seen == 31  # every flag: NONFINITE, ACCELERATION, SPEED, WORKSPACE, HOLD


def test_batched_commands_stay_within_the_limits():
    """From states in the safe set, whatever the setpoints: every command within the
    acceleration bound, every next state within the speed bound and in the safe set."""
    lim = RobotLimits()
    rng = np.random.default_rng(7)
    plants = [IntegratorPlant(lim, dt=DT) for _ in range(9)]
    for p in plants:
        p.reset(rng.uniform(-11, 11, 2))
    for k in range(500):
        for st in step_integrators(plants, _refs(rng, 2, len(plants), k)):
            assert np.linalg.norm(st.acc) <= lim.a_max * (1 + 1e-12)
            assert np.linalg.norm(st.vel) <= lim.v_max * (1 + 1e-9)
            assert in_safe_set(st.pos, st.vel, lim, DT, tol=1e-6)


def test_plants_that_cannot_be_batched_are_stepped_on_their_own():
    """Other limits or periods in one process: each group by itself, the same result."""
    a = [IntegratorPlant(dt=DT), IntegratorPlant(dt=DT),
         IntegratorPlant(RobotLimits(v_max=50.0), dt=DT), IntegratorPlant(dt=1 / 500)]
    b = copy.deepcopy(a)
    assert not batchable(a)
    refs = [Setpoint(np.array([3.0, -2.0]), None, None)] * 4
    for _ in range(30):
        sa = [p.step(r) for p, r in zip(a, refs, strict=True)]
        sb = step_plants(b, refs)
        for x, y in zip(sa, sb, strict=True):
            np.testing.assert_allclose(y.pos, x.pos, rtol=1e-12, atol=1e-12)
            assert y.flags == x.flags


def test_the_loop_over_sessions_equals_each_session_ticked_alone(small_bank, small_data,
                                                                 monkeypatch):
    """Edge nodes ticked together (:func:`teleseg.live.edge.tick_all`: every plant in one
    step) and the same nodes ticked one by one (``EdgeNode.tick``), fed the same messages on
    the same clock: the same robot states (to 1e-12), phases and acknowledgements. Sessions:
    two letters followed to their end, one whose samples stop midway (the deadman brakes),
    one that never starts (holds). The reports (handed to the reporter thread, encoded field
    by field there) are the bytes one ``json.dumps`` of the whole report writes."""
    pytest.importorskip("zenoh")
    import dataclasses
    import json

    import teleseg.live.edge as le
    from teleseg.live.edge import EdgeConfig, EdgeNode, tick_all
    from teleseg.live.report import _plain, check_report, encode_report

    handed = []
    monkeypatch.setattr(le.REPORTER, "submit", lambda fn, *args: handed.append((fn, args)))
    from teleseg.live.run import free_port
    from teleseg.net.zenoh_transport import Node, make_config
    from teleseg.protocols.messages import Message
    from teleseg.protocols.remote import DirectRemote
    from teleseg.sim.clock import ManualClock

    clock = ManualClock(0.0)
    conf = make_config("peer", f"tcp/127.0.0.1:{free_port()}")
    conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{free_port()}"]))
    conf.insert_json5("connect/endpoints", "[]")
    letters = ["A", "C", "O", None]
    with Node(conf, clock, "edge") as node:
        groups = []
        for g in "ab":
            nodes = [EdgeNode(node, small_bank, EdgeConfig(session=f"{g}{i}"))
                     for i in range(len(letters))]
            for n in nodes:
                n.estimator.add(0.0, 0.0, 0.0)
                n.planner.close()
            groups.append(nodes)
        together, alone = groups
        period = together[0].plant.dt
        remotes = [DirectRemote(small_bank, session=f"s{i}") for i in range(len(letters))]
        demos = [None if L is None else small_data[L].pos[0] for L in letters]
        t0 = [None] * len(letters)  # when each letter's samples begin
        seq = [0] * len(letters)

        def send(i, m):
            seq[i] += 1
            for nodes in groups:
                w = dataclasses.replace(m, seq=seq[i], stroke=1, session=nodes[i].cfg.session)
                nodes[i]._on_wire(w, clock.now())
        for i, d in enumerate(demos):
            if d is not None:
                send(i, Message("start", 0, 0.0, ttl=1.0, position=tuple(map(float, d[0])),
                                stroke=1))
        dt = small_data["A"].dt
        k_samples = [0] * len(letters)
        n_cut = 50  # session 2's samples stop here
        for k in range(1500):
            s = k * period
            clock.set(s)
            for i, d in enumerate(demos):
                if d is None:
                    continue
                if t0[i] is None and alone[i].phase == "ready":
                    t0[i] = s + period
                if t0[i] is None:
                    continue
                j = k_samples[i]
                last = len(d) if i != 2 else n_cut
                if j < last and s >= t0[i] + j * dt:
                    v = (d[min(j + 1, len(d) - 1)] - d[max(j - 1, 0)]) / (2 * dt)
                    msgs = remotes[i].on_sample(s, d[j], v)
                    if j == len(d) - 1:
                        msgs = msgs + remotes[i].on_end(s, d[j])
                    for m in msgs:
                        send(i, m)
                    k_samples[i] += 1
            if all(n.phase in ("done", "stopped", "idle") for n in alone) and k > 500:
                break
            tick_all(together, s)
            for n in alone:
                n.tick(s)
            for a, b in zip(together, alone, strict=True):
                assert a.phase == b.phase
                np.testing.assert_allclose(a.state.pos, b.state.pos, rtol=1e-12, atol=1e-12)
                np.testing.assert_allclose(a.state.vel, b.state.vel, rtol=1e-12, atol=1e-12)
                np.testing.assert_allclose(a.state.acc, b.state.acc, rtol=1e-12, atol=1e-12)
                assert a.state.flags == b.state.flags
        phases = [n.phase for n in alone]
        assert phases[0] == phases[1] == "done" and phases[2] == "stopped"
        assert phases[3] == "idle"

        def sent(n):
            return [(e.stream, e.seq, e.send_time) for e in n.wire.entries
                    if e.direction == "out"]
        assert [sent(n) for n in together] == [sent(n) for n in alone]
        assert all(any(e[0] == "ack" for e in sent(n)) for n in alone[:2])  # the ends
        assert len(handed) == 6  # two letters done, one stopped, in each group
        for fn, (rec, slog) in handed:
            whole = json.dumps({**rec, "trace": rec["trace"].to_json()}, allow_nan=False,
                               default=_plain).encode()
            assert encode_report(rec) == whole
            assert check_report(json.loads(whole))["stroke"] == 1
            n = fn.__self__
            before = n.reports
            fn(rec, slog)  # encoded and put (the reporter thread's job)
            assert n.reports == before + 1


@pytest.mark.parametrize("session", ["s1", 'b"10\\\\-%s-3', "ünï-сессия"])
def test_state_bytes_are_those_of_the_schema(session):
    """The Edge's states from the template (teleseg.live.statewire): byte for byte what
    ``Message.to_bytes`` writes, decoded by the Remote to the same message; a value the
    schema refuses is refused as before."""
    from teleseg.live.statewire import StateEncoder
    from teleseg.protocols.messages import PHASES, Message, MessageError

    enc = StateEncoder(session)
    rng = np.random.default_rng(5)
    for k in range(300):
        pos = rng.normal(0, 10.0 ** rng.integers(-12, 12), 2)
        vel = rng.normal(0, 10.0 ** rng.integers(-300, 300), 2)
        if k % 7 == 0:
            pos[0], vel[1] = -0.0, 0.0
        t, t_op = float(rng.uniform(-1e6, 1e6)), float(rng.choice([0.0, rng.uniform(0, 30)]))
        stroke = None if k % 5 == 0 else int(rng.integers(0, 10**6))
        phase = PHASES[k % len(PHASES)]
        blob = enc.encode(k, t, t_op, pos, vel, stroke, phase)
        m = Message("state", k, t, session=session, t_op=t_op,
                    position=tuple(map(float, pos)), velocity=tuple(map(float, vel)),
                    stroke=stroke, phase=phase)
        assert blob == m.to_bytes()
        assert Message.from_bytes(blob) == m
    for bad in ([np.nan, 0.0], [0.0, np.inf]):
        with pytest.raises(MessageError):
            enc.encode(1, 0.0, 0.0, bad, [0.0, 0.0], 1, "ready")
    with pytest.raises(MessageError):
        enc.encode(1, 0.0, 0.0, [0.0, 0.0], [0.0, 0.0], 1, "flying")


def _snap(x):
    """Everything a value holds, as nested tuples (arrays by their bytes)."""
    import dataclasses

    if isinstance(x, np.ndarray):
        return ("array", x.shape, x.tobytes())
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return (type(x).__name__, tuple((f.name, _snap(getattr(x, f.name)))
                                        for f in dataclasses.fields(x)))
    if isinstance(x, dict):
        return tuple((k, _snap(v)) for k, v in x.items())
    if isinstance(x, list | tuple):
        return (type(x).__name__, tuple(_snap(v) for v in x))
    return x


def _state(edge) -> dict:
    """What an Edge block holds (not its bank, limits and planner, which it never changes)."""
    return {k: v for k, v in vars(edge).items()
            if k not in ("bank", "limits", "planner", "liveness")}


@pytest.mark.parametrize("protocol", ["I", "III", "direct"])
def test_the_edge_reference_is_a_pure_output(small_bank, small_data, protocol):
    """``Edge.reference(now)`` changes nothing (issue 12: it used to be the whole tick, which
    starts Protocol I's replays and moves a paused plan's start time): at every control tick
    of a letter, over a 0.3 s link, the Edge's whole state is the same after it as before,
    and it is ``output(now)``; the tick itself is ``step``."""
    from teleseg.protocols import PROTOCOLS
    from teleseg.protocols.edge import Edge
    from teleseg.synthesis.trajectory import Limits

    remote = PROTOCOLS[protocol](small_bank)
    edge = Edge(small_bank, Limits(300.0, 1e4))
    pos = small_data["B"].pos[5]
    dt, delay, period = small_bank.dt, 0.3, 1 / 250
    edge.reset(pos[0])
    vel = np.gradient(pos, dt, axis=0)
    events = []
    for j in range(len(pos)):
        msgs = remote.on_sample(j * dt, pos[j], vel[j])
        if j == len(pos) - 1:
            msgs = msgs + remote.on_end(j * dt, pos[j])
        events += [(j * dt + delay, m) for m in msgs]
    modes = set()
    now, i, k = 0.0, 0, 0
    while now < len(pos) * dt + delay + 2.0:
        while i < len(events) and events[i][0] <= now:
            edge.on_message(now, events[i][1])
            i += 1
        if k % 3 == 0:  # (a snapshot of everything costs: every third tick)
            before = _snap(_state(edge))
            edge.reference(now)
            assert _snap(_state(edge)) == before
        k += 1
        r = edge.step(now)
        edge.observe(now, r.position, r.velocity)
        modes.add(r.mode)
        now += period
    assert edge.letter_done or edge.finish_time is not None
    if protocol == "I":
        assert edge.stats.plans >= 2 and "hold" in modes  # replays, waits at way-points
    if protocol == "III":
        assert edge.stats.plans >= 1


def test_a_replay_is_what_it_was_with_a_spline_per_bisection_round(small_bank):
    """Protocol I's replay (synthesis.replay) runs on the Edge's control thread: it now
    builds its template's spline once and each step count once, not once per bisection
    round (40 ms, ten control periods, when the limits cut the speed-up). The result is
    bit for bit the old computation's, re-done here as it was, for every segment, at speed-ups
    that fit and that do not, from starts off the template."""
    from teleseg.synthesis.replay import _max_feasible, _peaks, _replay, replay_segment
    from teleseg.synthesis.trajectory import Limits

    rng = np.random.default_rng(3)
    lim = Limits(v_max=150.0, a_max=2000.0)
    cut = 0
    for L in small_bank.labels:
        seg = small_bank.segments[L]
        for i in range(seg.n_segments):
            for s in (2.0, 9.0):
                start = seg.waypoints[i] + rng.normal(0, 0.5, seg.n_dims)
                template = np.asarray(seg.templates[i], float)

                def run(x, template=template, start=start, dt=float(seg.dt)):
                    return _replay(template, start, dt, x, "uniform")
                pos, vel, acc, used = run(s)
                v, a = _peaks(vel, acc)
                if v > lim.v_max * (1 + 1e-9) or a > lim.a_max * (1 + 1e-9):
                    pos, vel, acc, used = run(_max_feasible(run, lim, s))
                    cut += 1
                tr = replay_segment(seg, i, start, speedup=s, limits=lim,
                                    on_infeasible="fastest")
                np.testing.assert_array_equal(tr.positions, pos)
                np.testing.assert_array_equal(tr.velocities, vel)
                np.testing.assert_array_equal(tr.controls, acc[:-1])
                assert tr.speedup == used
    assert cut > 5  # the bisection ran


def test_the_reporter_runs_its_jobs_in_order_and_flushes():
    """The Edge's reporter thread: jobs in the order handed in, one that fails does not stop
    the next, and flush waits for all of them."""
    import threading
    import time

    from teleseg.live.edge import Reporter

    rep, out, gate = Reporter(), [], threading.Event()

    def job(k):
        gate.wait(5.0)
        time.sleep(0.001)
        if k == 3:
            raise RuntimeError("a put that failed")
        out.append(k)
    for k in range(8):
        rep.submit(job, k)
    assert not rep.flush(timeout=0.05)  # held at the gate
    gate.set()
    assert rep.flush(timeout=5.0)
    assert out == [0, 1, 2, 4, 5, 6, 7]


def test_an_arm_among_integrators_steps_on_its_own():
    """The MuJoCo arm's step stays per session: in a host with double integrators, the arm
    steps as it would alone and the integrators as a batch."""
    pytest.importorskip("mujoco")
    from teleseg.plants import make_plant

    def host():
        plants = [make_plant("integrator"), make_plant("arm"), make_plant("integrator")]
        for p in plants:
            p.reset(np.array([1.0, -2.0]))
        return plants
    a, b = host(), host()
    refs = [Setpoint(np.array([2.0, -1.0]), None, None), Setpoint(np.array([1.5, -1.5])),
            None]
    for _ in range(40):
        sa = [p.step(r) for p, r in zip(a, refs, strict=True)]
        sb = step_plants(b, refs)
        for x, y in zip(sa, sb, strict=True):
            np.testing.assert_allclose(y.pos, x.pos, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(y.vel, x.vel, rtol=1e-12, atol=1e-12)
            assert y.flags == x.flags
    assert np.linalg.norm(sb[1].pos - np.array([1.0, -2.0])) > 0.01  # the arm moved
