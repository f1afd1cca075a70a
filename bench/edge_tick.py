"""CPU time of the live Edge's control tick per session, on the same inputs in one process:
``python bench/edge_tick.py BANK [--sessions 5] [--repeat 3]``.

``--sessions`` real :class:`~teleseg.live.edge.EdgeNode` s (one Zenoh peer session, states
really put; no router) are ticked offline on a manual clock through two held-out letters
each (direct teleoperation and Protocol I in turn: the Edge follows samples and replays
segments on the control thread; every message decoded from its bytes, as off the wire), as
one Edge host's loop ticks them: with :func:`teleseg.live.edge.tick_all` where the code has
it, else node by node. Prints the thread CPU time of the ticks (message generation and
delivery excluded) per session and tick, in µs. Run it on two versions of the code
alternately (``PYTHONPATH=.../src``) for a ratio on this machine's current load.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time


def run(bank_path: str, n_sessions: int) -> tuple[float, int, dict]:
    import teleseg.live.edge as le
    from teleseg.cloud.bank import load_bank
    from teleseg.data.sources import load_dataset
    from teleseg.live.run import free_port
    from teleseg.net.zenoh_transport import Node, make_config
    from teleseg.protocols import PROTOCOLS
    from teleseg.protocols.messages import Message
    from teleseg.sim.clock import ManualClock

    bank = load_bank(bank_path)
    spec = bank.data.get("spec") or "generated"
    ds = load_dataset(spec, dt=bank.dt)
    letters = [L for L in ("B", "G", "K", "P") if L in bank.labels] or list(bank.labels[:4])
    clock = ManualClock(0.0)
    conf = make_config("peer", f"tcp/127.0.0.1:{free_port()}")
    conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{free_port()}"]))
    conf.insert_json5("connect/endpoints", "[]")
    tick_all = getattr(le, "tick_all", None)
    with Node(conf, clock, "edge") as node:
        nodes = [le.EdgeNode(node, bank, le.EdgeConfig(session=f"t{i}"))
                 for i in range(n_sessions)]
        for n in nodes:
            n.estimator.add(0.0, 0.0, 0.0)
            n.planner.close()
        period = nodes[0].plant.dt
        protos = ["direct" if i % 2 == 0 else "I" for i in range(n_sessions)]
        # per session: its strokes (two letters), and where it is
        plan = [[ds[letters[(i + k) % len(letters)]].pos[-1] for k in range(2)]
                for i in range(n_sessions)]
        st = [{"k": 0, "j": 0, "t0": None, "seq": 0, "remote": None, "started": False}
              for _ in range(n_sessions)]
        dt = bank.dt
        cpu, ticks, done = 0.0, 0, {}
        for k in range(60_000):
            s = k * period
            clock.set(s)
            live = False
            for i, n in enumerate(nodes):
                x = st[i]
                if x["k"] >= len(plan[i]):
                    continue
                live = True
                pos = plan[i][x["k"]]

                def send(m, i=i, x=x):
                    x["seq"] += 1
                    w = dataclasses.replace(m, seq=x["seq"], stroke=x["k"] + 1,
                                            session=nodes[i].cfg.session)
                    nodes[i]._on_wire(Message.from_bytes(w.to_bytes()), clock.now())
                if not x["started"]:
                    x["remote"] = PROTOCOLS[protos[i]](bank)
                    send(Message("start", 0, s, ttl=1.0, position=tuple(map(float, pos[0])),
                                 stroke=x["k"] + 1))
                    x["started"] = True
                if x["t0"] is None and n.phase == "ready":
                    x["t0"] = s + period
                if x["t0"] is not None:
                    j = x["j"]
                    if j < len(pos) and s >= x["t0"] + j * dt:
                        v = (pos[min(j + 1, len(pos) - 1)] - pos[max(j - 1, 0)]) / (2 * dt)
                        msgs = x["remote"].on_sample(s, pos[j], v)
                        if j == len(pos) - 1:
                            msgs = msgs + x["remote"].on_end(s, pos[j])
                        for m in msgs:
                            send(m)
                        x["j"] += 1
                    if n.phase in ("done", "stopped"):
                        done[n.phase] = done.get(n.phase, 0) + 1
                        x.update(k=x["k"] + 1, j=0, t0=None, started=False)
            if not live:
                break
            t = time.thread_time()
            if tick_all is not None:
                tick_all(nodes, s)
            else:
                for n in nodes:
                    n.tick(s)
            cpu += time.thread_time() - t
            ticks += 1
        reporter = getattr(le, "REPORTER", None)
        if reporter is not None:  # the reports: sent before the session closes
            reporter.flush()
        return cpu, ticks, done


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("bank")
    ap.add_argument("--sessions", type=int, default=5)
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    for _ in range(args.repeat):
        cpu, ticks, done = run(args.bank, args.sessions)
        print(f"{args.sessions} sessions, {ticks} ticks, letters {done}: "
              f"{1e6 * cpu / ticks / args.sessions:.1f} µs CPU per session and tick "
              f"({100 * cpu / ticks / args.sessions * 250:.2f} % of a core per session at "
              f"250 Hz)", flush=True)


if __name__ == "__main__":
    main()
