"""One process of ``teleseg bench live`` that hosts several live sessions' Edges, or their
Remotes: ``python -m teleseg.bench.livehost edge|remote --sessions s0,s1 ...``.

Each session's node is the real one (:class:`~teleseg.live.edge.EdgeNode`,
:class:`~teleseg.live.remote.RemoteNode`). The Edges of one process share one control
loop at 250 Hz (:func:`~teleseg.live.edge.run_edges`: one thread ticks them all), each with
its own clock prober and planner thread; each Remote runs its operator at 60 Hz on its own
thread; the sessions of one process share its Zenoh client session. Running 50 Remote-Edge
pairs as 100 Python processes would cost about 100 x 100 MB of memory and 100 interpreters'
start-up on two cores; a few sessions per process measure the same nodes with less overhead
(the GIL is shared by a process's sessions: see :data:`teleseg.bench.live.PER_HOST`).

The process writes JSON lines to ``--json``: one ``{"type": "record", ...}`` per letter (a
Remote host: the session's record, as ``teleseg remote`` writes it), and at the end one
``{"type": "host", ...}``: its CPU time and wall time from when its nodes were up (an Edge
host: also the control ticks its loop ran, ``ticks``, and the period, ``period_s``), and per
session the one-way delays of the Edge's messages as the Remote received them and, per
command it sent, ``[seq, send_time, local time after the put]`` (a Remote host), or the
control loop's missed deadlines over the whole run (an Edge host).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import threading
import time

import numpy as np

from ..live.signals import stop_on_signals as _stop_on_signals


def _quantiles_ms(v) -> dict | None:
    if not len(v):
        return None
    a = 1e3 * np.asarray(v, float)
    return {"median": float(np.median(a)), "p99": float(np.quantile(a, 0.99)),
            "n": int(a.size)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m teleseg.bench.livehost")
    ap.add_argument("role", choices=("edge", "remote"))
    ap.add_argument("--connect", required=True)
    ap.add_argument("--sessions", required=True, help="session names, comma-separated")
    ap.add_argument("--protocols", default="II",
                    help="one per session (comma-separated; a Remote host)")
    ap.add_argument("--letters", nargs="+", default=["C"])
    ap.add_argument("--n-letters", type=int, default=1,
                    help="letters per session, from its own rotation of --letters")
    ap.add_argument("--scenario", default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--deadman", type=float, default=0.1)
    ap.add_argument("--stagger", type=float, default=0.1,
                    help="seconds between the starts of this host's sessions (a Remote host)")
    ap.add_argument("--json", required=True)
    ap.add_argument("--profile", action="store_true",
                    help="CPU time per component in the host record (teleseg.bench.liveprof)")
    args = ap.parse_args(argv)
    if args.profile:
        from . import liveprof

        liveprof.install(args.role)
    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    from ..live.cloud import fetch_bank
    from ..live.edge import wall_clock
    from ..net.zenoh_transport import Node, make_config

    stop = _stop_on_signals()
    sessions = args.sessions.split(",")
    out = open(args.json, "w")
    lock = threading.Lock()

    def write(rec: dict) -> None:
        with lock:
            out.write(json.dumps(rec) + "\n")
            out.flush()

    with Node(make_config("client", args.connect), wall_clock(), f"bench-{args.role}") as node:
        bank = fetch_bank(node, stop=stop)
        if args.role == "edge":
            nodes, threads = _edges(node, bank, sessions, args, stop)
        else:
            nodes, threads = _remotes(node, bank, sessions, args, write, stop)
        cpu0, wall0 = time.process_time(), time.monotonic()
        print(f"{args.role} host: {len(sessions)} sessions up", file=sys.stderr, flush=True)
        for t in threads:
            t.start()
            if args.role == "remote":
                time.sleep(args.stagger)
        if args.role == "edge":
            # (the host record first: stopping starved loops takes a while). Waiting in
            # slices: a signal that came while the main thread sat in one long wait was
            # sometimes handled only when the grace period was over (the record lost)
            while not stop.wait(0.2):
                pass
        else:
            for t in threads:
                t.join()
        host = {"type": "host", "role": args.role, "sessions": sessions,
                "cpu_s": time.process_time() - cpu0, "wall_s": time.monotonic() - wall0,
                "per_session": {}}
        if args.profile:
            host["profile"] = liveprof.snapshot()
        if args.role == "edge":  # the loop the host's Edges share: control ticks it ran
            host["ticks"], host["period_s"] = nodes[0].pacer.n_waits, nodes[0].plant.dt
            host["priority"] = nodes[0].priority  # what its thread got (live.priority)
        for s, n in zip(sessions, nodes, strict=True):
            if args.role == "edge":
                host["per_session"][s] = {"missed": n.pacer.missed,
                                          "worst_lateness_s": n.pacer.worst_lateness}
            else:
                back = [e.session - e.send_time for e in list(n.wire.entries)
                        if e.direction == "in" and e.stream == "state"]
                # when each command went out (after its put returned): the bench splits the
                # hop into the Remote's part (stamp -> put) and the transport's
                sent = [(e.seq, e.send_time, e.local) for e in list(n.wire.entries)
                        if e.direction == "out" and e.stream == "cmd"]
                host["per_session"][s] = {"back_hop_ms": _quantiles_ms(back), "sent": sent}
        write(host)
        for t in threads:
            t.join(timeout=5.0)
    out.close()
    return 0


def _edges(node, bank, sessions, args, stop):
    from ..live.edge import EdgeConfig, EdgeNode, run_edges

    edges = [EdgeNode(node, bank, EdgeConfig(session=s, scenario=args.scenario,
                                             seed=args.seed, deadman_s=args.deadman))
             for s in sessions]
    # one control loop for all (teleseg.live.edge.run_edges) and one stop: the process's (a
    # loop that fails sets it too: the host ends)
    return edges, [threading.Thread(target=run_edges, args=(edges, stop), name="edges",
                                    daemon=True)]


def _remotes(node, bank, sessions, args, write, stop):
    from ..live.remote import Operator, RemoteConfig, RemoteNode, ReplayOperator
    from ..protocols import PROTOCOLS

    class Strokes(Operator):
        def __init__(self, strokes):
            self.strokes_ = strokes

        def strokes(self):
            return iter(self.strokes_)

    protos = args.protocols.split(",")
    # the recognizer's compiled kernel is loaded once per process, before the host's CPU is
    # measured (about 0.7 s here): a start-up cost, not a session's
    PROTOCOLS["II"](bank)
    base = ReplayOperator(bank, bank.data.get("spec") or "generated", args.letters).strokes_
    remotes, threads = [], []
    for i, s in enumerate(sessions):
        k = i % len(base)  # each session its own order of the letters (replays: stateless)
        op = Strokes((base[k:] + base[:k])[:args.n_letters])
        r = RemoteNode(node, bank, RemoteConfig(session=s, protocols=(protos[i],),
                                                scenario=args.scenario, seed=args.seed))

        def run(r=r, op=op, s=s):
            def emit(rec):
                write({"type": "record", "session": s, **rec})
            r.run(op, stop, emit)
        remotes.append(r)
        threads.append(threading.Thread(target=run, name=f"remote-{s}", daemon=True))
    return remotes, threads


if __name__ == "__main__":
    sys.exit(main())
