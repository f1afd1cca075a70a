"""The bare Zenoh hop on this machine, and what a busy receiver adds to it (issue 10, load).

Three processes: a router (as the Cloud embeds one), a publisher and a subscriber (clients).
The publisher puts ``--rate`` small payloads a second (express, congestion control BLOCK, as
the Remote's commands go), each carrying its ``time.monotonic()`` at the put; the subscriber's
callback notes its own at entry (one machine: one monotonic clock), so the one-way delay is
measured without any offset estimate. ``--busy`` gives the subscriber a Python thread that
works ``--busy-ms`` every 4 ms (as the Edge's control loop of five sessions does) with the
switch interval ``--switch`` (the Edge sets 5e-4; Python's default is 5e-3); ``--fifo`` runs
that thread at SCHED_FIFO (:mod:`teleseg.live.priority`).

    python bench/zenoh_hop.py [--n 3000 | --quick] [--busy] [--busy-ms 0.6] [--switch 5e-4]
                              [--fifo]

Prints the median, p90, p99 and max delay (ms) and the load (an experiment: no target).
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import subprocess
import sys
import threading
import time

import numpy as np


def _conf(mode: str, endpoint: str):
    from teleseg.net.zenoh_transport import make_config

    return make_config(mode, endpoint)


def router(endpoint: str) -> None:
    import zenoh

    with zenoh.open(_conf("router", endpoint)):
        sys.stdin.read()  # until the parent closes our stdin


def publisher(endpoint: str, n: int, rate: float) -> None:
    import zenoh

    with zenoh.open(_conf("client", endpoint)) as s:
        pub = s.declare_publisher("hop/x", congestion_control=zenoh.CongestionControl.BLOCK,
                                  express=True)
        time.sleep(1.0)  # the subscriber's declaration reached the router
        pad = b"x" * 200  # about a sample message's size
        t0 = time.monotonic()
        for k in range(n):
            due = t0 + k / rate
            d = due - time.monotonic()
            if d > 0:
                time.sleep(d)
            pub.put(struct.pack("<d", time.monotonic()) + pad)
        time.sleep(0.5)


def subscriber(endpoint: str, n: int, out: str, busy: bool, busy_ms: float, switch: float,
               fifo: bool) -> None:
    import zenoh

    sys.setswitchinterval(switch)
    delays: list[float] = []
    done = threading.Event()

    def cb(sample):
        t = time.monotonic()
        delays.append(t - struct.unpack("<d", sample.payload.to_bytes()[:8])[0])
        if len(delays) >= n:
            done.set()

    stop = threading.Event()

    def work():  # a control loop's shape: busy_ms of Python every 4 ms
        if fifo:
            from teleseg.live.priority import raise_thread

            print("busy thread:", raise_thread("control"), file=sys.stderr)
        nxt = time.monotonic()
        while not stop.is_set():
            end = time.monotonic() + busy_ms / 1e3
            x = 0
            while time.monotonic() < end:
                x += 1
            nxt += 0.004
            d = nxt - time.monotonic()
            if d > 0:
                time.sleep(d)

    with zenoh.open(_conf("client", endpoint)) as s:
        s.declare_subscriber("hop/x", cb)
        th = threading.Thread(target=work, daemon=True)
        if busy:
            th.start()
        print("ready", flush=True)
        done.wait(60 + n / 50)
        stop.set()
    with open(out, "w") as fh:
        json.dump(delays, fh)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python bench/zenoh_hop.py")
    ap.add_argument("--role", default="main", help=argparse.SUPPRESS)
    ap.add_argument("--endpoint", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--out", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--n", type=int, default=3000)
    ap.add_argument("--quick", action="store_true", help="200 puts (a test runs it)")
    ap.add_argument("--rate", type=float, default=250.0, help="puts per second")
    ap.add_argument("--busy", action="store_true")
    ap.add_argument("--busy-ms", type=float, default=0.6)
    ap.add_argument("--switch", type=float, default=5e-3)
    ap.add_argument("--fifo", action="store_true")
    a = ap.parse_args(argv)
    if a.quick:
        a.n = 200
    if a.n < 10 or a.rate <= 0 or a.busy_ms < 0 or a.switch <= 0:
        print("zenoh_hop: error: --n >= 10, --rate > 0, --busy-ms >= 0, --switch > 0",
              file=sys.stderr)
        return 2
    if a.role == "router":
        router(a.endpoint)
        return 0
    if a.role == "pub":
        publisher(a.endpoint, a.n, a.rate)
        return 0
    if a.role == "sub":
        subscriber(a.endpoint, a.n, a.out, a.busy, a.busy_ms, a.switch, a.fifo)
        return 0
    from teleseg.live.run import free_port

    ep = f"tcp/127.0.0.1:{free_port()}"
    out = f"/tmp/zenoh_hop_{os.getpid()}.json"
    me = [sys.executable, __file__, "--endpoint", ep, "--n", str(a.n), "--rate", str(a.rate)]
    r = subprocess.Popen(me + ["--role", "router"], stdin=subprocess.PIPE)
    time.sleep(1.0)
    sub = subprocess.Popen(me + ["--role", "sub", "--out", out, "--busy-ms", str(a.busy_ms),
                                 "--switch", str(a.switch)] + ["--busy"] * a.busy
                           + ["--fifo"] * a.fifo, stdout=subprocess.PIPE, text=True)
    sub.stdout.readline()
    pub = subprocess.Popen(me + ["--role", "pub"])
    pub.wait()
    sub.wait(timeout=120)
    r.stdin.close()
    r.wait(timeout=10)
    d = 1e3 * np.array(json.load(open(out)))
    os.unlink(out)
    print(f"{d.size} puts at {a.rate:g}/s, busy {a.busy} ({a.busy_ms} ms / 4 ms), switch "
          f"{a.switch:g}, fifo {a.fifo}: one-way ms median {np.median(d):.3f} p90 "
          f"{np.quantile(d, 0.9):.3f} p99 {np.quantile(d, 0.99):.3f} max {d.max():.3f}; "
          f"load {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
