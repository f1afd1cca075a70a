"""Discrete-event simulator: ordering, drift-free periodic tasks, clocks, channels, the
benchmark script in quick mode."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import pytest

from teleseg.net import Duplication, Link, UniformJitter, make_scenario
from teleseg.sim import Channel, Clock, ManualClock, Simulator, VirtualClock, WallClock

ROOT = Path(__file__).resolve().parents[1]


def test_events_run_in_time_order_with_deterministic_ties():
    sim = Simulator()
    log = []
    sim.schedule(2.0, log.append, "c")
    sim.schedule(1.0, log.append, "b1")
    sim.schedule(1.0, log.append, "a", priority=-1)  # same time, lower priority value first
    sim.schedule(1.0, log.append, "b2")              # same time and priority: insertion order
    sim.schedule(0.5, log.append, "first")
    assert sim.run() == 5
    assert log == ["first", "a", "b1", "b2", "c"]
    assert sim.now == 2.0


def test_run_until_is_inclusive_and_advances_now():
    sim = Simulator()
    log = []
    for t in (1.0, 2.0, 3.0):
        sim.schedule(t, lambda t=t: log.append((t, sim.now)))
    assert sim.run(until=2.0) == 2
    assert log == [(1.0, 1.0), (2.0, 2.0)]
    assert sim.now == 2.0 and sim.peek() == 3.0
    sim.run(until=2.5)
    assert sim.now == 2.5
    sim.run()
    assert log[-1] == (3.0, 3.0)


def test_callbacks_schedule_more_events_and_cancel():
    sim = Simulator()
    log = []

    def ping(n):
        log.append((sim.now, n))
        if n < 3:
            sim.after(0.5, ping, n + 1)
            sim.schedule(sim.now, log.append, f"same-time-{n}")  # runs now, after this one

    sim.schedule(0.0, ping, 0)
    ev = sim.schedule(0.7, log.append, "cancelled")
    ev.cancel()
    sim.run(until=10)
    assert log == [(0.0, 0), "same-time-0", (0.5, 1), "same-time-1", (1.0, 2), "same-time-2",
                   (1.5, 3)]


def test_schedule_in_the_past_and_bad_arguments():
    sim = Simulator(start=5.0)
    with pytest.raises(ValueError, match="t must be >= now"):
        sim.schedule(4.0, print)
    with pytest.raises(ValueError, match="t must be"):
        sim.schedule(math.nan, print)
    with pytest.raises(ValueError, match="period"):
        sim.every(0.0, print, start=5.0)
    with pytest.raises(ValueError, match="start"):
        sim.every(1.0, print, start=1.0)
    with pytest.raises(ValueError, match="delay"):
        sim.after(-1.0, print)


def test_every_is_drift_free_after_1e5_periods():
    period, start = 1.0 / 60.0, 0.1
    sim = Simulator()
    times = []
    task = sim.every(period, lambda: times.append(sim.now), start=start)
    n = 100_000
    sim.run(until=start + n * period)
    assert len(times) >= n
    for k in (0, 1, 12_345, n - 1, n):
        if k < len(times):
            assert times[k] == start + k * period  # exact, not approx
    # accumulation would have drifted
    acc = start
    for _ in range(n):
        acc += period
    assert acc != start + n * period
    assert task.time_of(n) == start + n * period


def test_every_until_args_priority_and_cancel():
    sim = Simulator()
    log = []
    sim.every(0.25, log.append, "p", until=1.0)  # 0, .25, .5, .75, 1.0 (inclusive)
    control = sim.every(0.5, log.append, "c", priority=-1)
    sim.schedule(1.2, control.cancel)
    sim.run(until=5.0)
    assert log.count("p") == 5
    assert log.count("c") == 3  # 0, 0.5, 1.0; cancelled at 1.2
    assert log[:2] == ["c", "p"]  # priority -1 first at t = 0
    assert control.next_time is None


def test_periodic_callback_can_cancel_itself():
    sim = Simulator()
    box = {}

    def cb():
        if box["task"].count == 3:
            box["task"].cancel()

    box["task"] = sim.every(1.0, cb)
    sim.run(until=100)
    assert box["task"].count == 3


def test_clocks():
    sim = Simulator()
    vc = sim.clock
    assert isinstance(vc, VirtualClock) and isinstance(vc, Clock)
    seen = []
    sim.schedule(1.5, lambda: seen.append(vc.now()))
    sim.run()
    assert seen == [1.5]
    wc = WallClock()
    a = wc.now()
    assert isinstance(wc, Clock) and 0.0 <= a <= wc.now()
    mc = ManualClock()
    mc.advance(0.5)
    assert mc.now() == 0.5 and isinstance(mc, Clock)


class Counter:
    """A component that only knows a Clock: the same code under virtual and wall time."""

    def __init__(self, clock: Clock):
        self.clock = clock
        self.stamps = []

    def tick(self):
        self.stamps.append(self.clock.now())


def test_run_realtime_paces_and_resyncs():
    clock = ManualClock(100.0)
    sim = Simulator()
    comp = Counter(clock)
    sim.every(0.1, comp.tick, until=1.0)
    sim.run_realtime(until=1.0, clock=clock, sleep=clock.sleep)
    assert comp.stamps == pytest.approx([100.0 + 0.1 * k for k in range(11)])
    assert clock.now() == pytest.approx(101.0) and sim.resyncs == 0

    # a slow callback: the loop re-syncs rather than bursting to catch up
    clock = ManualClock(0.0)
    sim = Simulator()
    slow = Counter(clock)

    def work():
        slow.tick()
        if len(slow.stamps) == 3:
            clock.advance(0.5)  # this callback took 0.5 s of wall time

    sim.every(0.1, work, until=1.0)
    sim.run_realtime(until=1.0, clock=clock, sleep=clock.sleep, max_lag=0.05)
    assert sim.resyncs == 1
    gaps = [b - a for a, b in zip(slow.stamps, slow.stamps[1:], strict=False)]
    assert all(g >= 0.1 - 1e-9 for g in gaps)  # no burst after the stall


def test_run_realtime_with_wall_clock_is_short():
    sim = Simulator()
    comp = Counter(WallClock())
    sim.every(0.01, comp.tick, until=0.05)
    sim.run_realtime(until=0.05, speed=1.0)
    assert len(comp.stamps) == 6
    assert comp.stamps[-1] >= 0.05 - 0.01


def test_channel_delivers_at_arrival_times():
    sim = Simulator()
    got = []
    ch = Channel(sim, Link(0.3), lambda m: got.append((sim.now, m)))
    sim.schedule(1.0, ch.send, "a")
    sim.schedule(1.1, ch.send, "b")
    sim.run()
    assert got == [(pytest.approx(1.3), "a"), (pytest.approx(1.4), "b")]
    assert ch.n_sent == 2 and ch.n_delivered == 2


def test_channel_duplicates_loss_and_reorder():
    sim = Simulator()
    got = []
    link = Link(UniformJitter(0.2, 0.1), loss=0.1, duplication=Duplication(0.1, 0.01),
                mode="datagram", seed=1)
    ch = Channel(sim, link, got.append)
    sim.every(0.01, lambda: ch.send(round(sim.now * 100)), until=10.0)
    sim.run()
    assert len(got) == ch.n_delivered
    assert len(set(got)) < 1001 and len(got) != 1001  # some lost, some twice
    assert got != sorted(got)  # reordered


def test_channel_without_receiver():
    ch = Channel(Simulator(), Link(0.1))
    with pytest.raises(RuntimeError, match="receiver"):
        ch.send("x")


def test_simulation_is_deterministic_for_a_seed():
    def run(seed):
        sim = Simulator()
        up, down = make_scenario("jittery-300", seed=seed, loss=0.05)
        log = []
        ch_down = Channel(sim, down, lambda m: log.append(("remote", sim.now, m)))

        def at_edge(m):
            log.append(("edge", sim.now, m))
            ch_down.send(m)

        ch_up = Channel(sim, up, at_edge)
        sim.every(1 / 60, lambda: ch_up.send(sim.now), until=5.0)
        sim.run()
        return log

    assert run(1) == run(1)
    assert run(1) != run(2)


def load_bench():
    spec = importlib.util.spec_from_file_location("sim_bench", ROOT / "bench" / "sim_bench.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_bench_quick(capsys, tmp_path):
    bench = load_bench()
    out = tmp_path / "r.json"
    assert bench.main(["--quick", "--duration", "2", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "speed-up vs real time:" in text
    import json

    rec = json.loads(out.read_text())
    assert rec["schema"] == "teleseg.sim_bench/1" and rec["speedup"] > 0
    assert rec["commands_sent"] == 121 and rec["events"] > 1000


def test_pacer_ticks_keep_to_the_grid_and_count_missed_deadlines():
    from teleseg.sim.clock import Pacer

    clock = ManualClock(50.0)
    pacer = Pacer(clock, clock.sleep, tolerance=0.004)
    pacer.start(0.0)
    started = []
    for k, s in pacer.ticks(0.004, stop=lambda: len(started) >= 30):
        started.append((k, s, clock.now()))
        clock.advance(0.001 if k != 10 else 0.0145)  # tick 10 overruns into slot 13
    ks = [k for k, _, _ in started]
    assert ks[:11] == list(range(11)) and ks[11] == 13  # slots 11 and 12 were gone: skipped
    assert pacer.missed == 2
    for k, s, wall in started:
        assert s == pytest.approx(0.004 * k)
        if k != 13:  # (13 starts late, inside its own slot)
            # deadlines from the start, never from when a sleep returned: no drift
            assert wall == pytest.approx(50.0 + 0.004 * k, abs=1e-9)
    assert pacer.resyncs == 0


def test_pacer_resyncs_beyond_max_lag():
    from teleseg.sim.clock import Pacer

    clock = ManualClock(0.0)
    pacer = Pacer(clock, clock.sleep, max_lag=0.05, tolerance=0.01)
    pacer.start(0.0)
    assert pacer.wait(0.1) == 0.0 and clock.now() == pytest.approx(0.1)
    clock.advance(0.5)  # a stall
    assert pacer.wait(0.2) == pytest.approx(0.4)
    assert pacer.resyncs == 1 and pacer.missed == 1
    pacer.wait(0.3)  # now due 0.1 s after the stall ended
    assert clock.now() == pytest.approx(0.7)
