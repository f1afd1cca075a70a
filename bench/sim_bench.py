#!/usr/bin/env python
"""Simulator benchmark: how much faster than real time a teleoperation loop simulates.

Usage::

    python bench/sim_bench.py [--quick] [--duration S] [--scenario NAME] [--mode MODE]
                              [--seed N] [--repeats N] [--json PATH]

The simulated system (all on :class:`teleseg.sim.Simulator`'s virtual clock):

* **Remote** (operator side): a 60 Hz operator stream, one time-stamped 2-D sample of a circle
  per tick, sent over the scenario's remote->edge link (a :class:`teleseg.sim.Channel`).
* **Edge** (robot side): keeps the newest command (by sequence number; late, out-of-order ones
  are ignored), and a 500 Hz control loop moves a first-order "robot" towards it; commands
  older than their time-to-live (0.5 s, STYLE item 13) are dropped and the robot holds still.
  At 60 Hz the Edge sends its state back over the edge->remote link.
* **Remote** receives the state and records the staleness of what it sees.

Default scenario ``jittery-300`` (300 ± 100 ms one way), stream mode, 60 s simulated (5 s with
``--quick``). It prints the wall time of ``sim.run`` (best of ``--repeats``), the number of
events, the speed-up factor (simulated seconds per wall second) and the link statistics.
Target: speed-up >= 100 (PASS/FAIL line; exit 1 on FAIL unless ``--quick``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from teleseg.bench.targets import SIM_SPEEDUP
from teleseg.net import LinkStats, make_scenario
from teleseg.sim import Channel, Clock, Simulator

TARGET_SPEEDUP = SIM_SPEEDUP.bound
OPERATOR_HZ = 60.0
CONTROL_HZ = 500.0
STATE_HZ = 60.0
COMMAND_TTL = 0.5


class Remote:
    """Operator side: emits circle samples, receives Edge state."""

    def __init__(self, clock: Clock, uplink: Channel, radius: float = 0.1, period: float = 4.0):
        self.clock, self.uplink = clock, uplink
        self.radius, self.omega = radius, 2.0 * math.pi / period
        self.seq = 0
        self.n_states = 0
        self.staleness_sum = 0.0

    def tick(self) -> None:
        t = self.clock.now()
        a = self.omega * t
        self.uplink.send((self.seq, t, self.radius * math.cos(a), self.radius * math.sin(a)))
        self.seq += 1

    def on_state(self, msg) -> None:
        t_sent = msg[0]
        self.n_states += 1
        self.staleness_sum += self.clock.now() - t_sent


class Edge:
    """Robot side: newest fresh command, 500 Hz first-order tracking, state back at 60 Hz."""

    def __init__(self, clock: Clock, downlink: Channel, ttl: float = COMMAND_TTL,
                 gain: float = 20.0):
        self.clock, self.downlink = clock, downlink
        self.ttl, self.gain = ttl, gain
        self.cmd: tuple | None = None
        self.x = self.y = 0.0
        self.n_stale = 0
        self.n_ignored = 0
        self.dt = 1.0 / CONTROL_HZ

    def on_command(self, msg) -> None:
        if self.cmd is not None and msg[0] <= self.cmd[0]:
            self.n_ignored += 1  # older than what we have: out of order or duplicate
            return
        self.cmd = msg

    def control(self) -> None:
        cmd = self.cmd
        if cmd is None:
            return
        if self.clock.now() - cmd[1] > self.ttl:
            self.n_stale += 1  # stale: hold the current position (safe state)
            return
        k = self.gain * self.dt
        self.x += k * (cmd[2] - self.x)
        self.y += k * (cmd[3] - self.y)

    def report(self) -> None:
        self.downlink.send((self.clock.now(), self.x, self.y))


def simulate(duration: float, scenario: str = "jittery-300", mode: str = "stream",
             seed: int = 0) -> dict:
    """Build and run the system for ``duration`` simulated seconds; return the measurements."""
    sim = Simulator()
    up_link, down_link = make_scenario(scenario, seed=seed, mode=mode, record=True)
    up, down = Channel(sim, up_link), Channel(sim, down_link)
    remote = Remote(sim.clock, up)
    edge = Edge(sim.clock, down)
    up.connect(edge.on_command)
    down.connect(remote.on_state)
    # priorities: deliveries (0) before control (1) before reports (2) at equal times
    sim.every(1.0 / OPERATOR_HZ, remote.tick, until=duration)
    sim.every(1.0 / CONTROL_HZ, edge.control, until=duration, priority=1)
    sim.every(1.0 / STATE_HZ, edge.report, until=duration, priority=2)
    w0 = time.perf_counter()
    sim.run(until=duration)
    wall = time.perf_counter() - w0
    up_stats = LinkStats.from_records(up_link.records)
    down_stats = LinkStats.from_records(down_link.records)
    return {
        "duration_s": duration, "wall_s": wall, "speedup": duration / wall if wall > 0 else
        math.inf, "events": sim.n_events, "commands_sent": remote.seq,
        "commands_delivered": up.n_delivered, "commands_ignored": edge.n_ignored,
        "control_cycles_stale": edge.n_stale, "states_received": remote.n_states,
        "mean_state_staleness_s": (remote.staleness_sum / remote.n_states
                                   if remote.n_states else math.nan),
        "uplink": up_stats.__dict__, "downlink": down_stats.__dict__,
        "_up_stats": up_stats, "_down_stats": down_stats,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="5 s simulated, exit 0 regardless")
    ap.add_argument("--duration", type=float, default=None, help="simulated seconds (60)")
    ap.add_argument("--scenario", default="jittery-300")
    ap.add_argument("--mode", choices=["stream", "datagram"], default="stream")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=None, help="runs, best is reported (3)")
    ap.add_argument("--json", type=Path, default=None, help="write the result as JSON here")
    args = ap.parse_args(argv)
    duration = args.duration if args.duration is not None else (5.0 if args.quick else 60.0)
    repeats = args.repeats if args.repeats is not None else (1 if args.quick else 3)
    runs = [simulate(duration, args.scenario, args.mode, args.seed) for _ in range(max(1,
                                                                                      repeats))]
    best = min(runs, key=lambda r: r["wall_s"])
    ok = best["speedup"] >= TARGET_SPEEDUP
    print(f"scenario {args.scenario} ({args.mode}), {duration:g} s simulated: "
          f"{OPERATOR_HZ:g} Hz operator stream, {CONTROL_HZ:g} Hz control loop, "
          f"{STATE_HZ:g} Hz state back")
    print(f"  events: {best['events']}, wall: {best['wall_s'] * 1e3:.1f} ms "
          f"(best of {len(runs)})")
    print(f"  uplink:   {best['_up_stats']}")
    print(f"  downlink: {best['_down_stats']}")
    print(f"  edge: {best['commands_ignored']} late commands ignored, "
          f"{best['control_cycles_stale']} control cycles holding on a stale command")
    print(f"speed-up vs real time: {best['speedup']:.0f}x")
    print(SIM_SPEEDUP.line(best["speedup"]))
    if args.json is not None:
        rec = {k: v for k, v in best.items() if not k.startswith("_")}
        rec.update(schema="teleseg.sim_bench/1", quick=args.quick, scenario=args.scenario,
                   mode=args.mode, seed=args.seed, repeats=len(runs),
                   target_speedup=TARGET_SPEEDUP, ok=ok,
                   python=sys.version.split()[0])
        args.json.write_text(json.dumps(rec, indent=2, default=float))
    return 0 if (ok or args.quick) else 1


if __name__ == "__main__":
    sys.exit(main())
