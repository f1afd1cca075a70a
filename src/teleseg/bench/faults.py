"""``teleseg bench faults``: real network faults between the Remote and the router, mid-letter,
for every protocol; and the fuzz figures (:mod:`teleseg.bench.fuzz`).

A real Cloud (the router), a real Edge and a real Remote run as processes; a Toxiproxy server
(:mod:`teleseg.net.toxiproxy`) sits between the Remote and the router (the Edge and this
process's probe connect to the router directly). The Remote draws letters with one protocol;
every other letter gets a fault, ``FAULT_AT_S`` after the Edge began drawing it, and the letter
after it is drawn with the link healed (each Remote draws a warm-up letter first, then the
faulted letter without a fault, the baseline of ``letter_ok``):

``down``       the proxy disabled for ``FAULT_S`` (connections closed, new ones refused)
``blackhole``  a ``timeout`` toxic with timeout 0 both ways: bytes vanish, nothing is closed
``stall``      SIGSTOP of the proxy for ``STALL_S`` (below Zenoh's lease), then SIGCONT: the
               backlog arrives late, in order, in a burst
``latency``    toxiproxy's latency toxic, ``LATENCY_MS`` ± ``JITTER_MS`` both ways
``bandwidth``  toxiproxy's bandwidth toxic, ``RATE_KBS`` KB/s both ways (below what the
               Remote sends: a backlog builds up)

Measured per fault and protocol (the probe sees the Edge's state, reports, acks and the
Remote's commands at the router):

``stop_s``            fault onset → the robot at rest (braked, or its plan ran out, or the
                      letter done); None if it never came to rest in that letter
``how``, ``why``      how the Edge ended the letter (done, stopped) and why
``stale_executed``    commands acknowledged (executed) although older than their ttl when the
                      Edge got them, plus control ticks that followed a sample older than its
                      ttl or after the robot had braked (must be 0)
``limit_violations``  ticks of the faulted and the next letter, and published states, outside
                      the robot's limits (must be 0)
``resume_s``          heal → the first message the Remote sent after the heal reaches the
                      router (what the Edge hears)
``letter_ok``         the faulted letter finished (the robot got to its end, the letter drawn,
                      no wrong commit; ``spatial_error_cm`` beside it); where the link
                      degraded but carried (latency, bandwidth) required wherever the same
                      letter drawn clean first by the same Remote finished (``baseline_ok``)
``next_ok``           the letter after the fault finished correctly (required everywhere)

``--json PATH`` writes ``{"faults": [...], "fuzz": {...}, "targets": [...]}``; ``--quick``: one
fault (stall), one protocol (II), a 300-payload fuzz. A run exits 1 when a target fails.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from ..live.signals import sigterm_as_interrupt as _stop_on_sigterm  # noqa: E402

__all__ = ["FAULTS", "Probe", "check_targets", "main", "run_faults", "stale_executed",
           "table"]

FAULTS = ("down", "blackhole", "stall", "latency", "bandwidth")
PROTOCOLS = ("direct", "I", "II", "III")
FAULT_AT_S = 0.6
FAULT_S = 1.5
STALL_S = 0.8
LATENCY_MS, JITTER_MS = 200, 50
RATE_KBS = 8
DEADMAN_S = 0.3
RESUME_MAX_S = 3.0
CARRIES = ("latency", "bandwidth")  # the link degrades but carries: the letter must finish
LETTERS = ("C", "C")  # the faulted letter (also drawn clean first), the next letter
"""C: a letter every protocol finishes clean with the benches' bank (the held-out B is first
taken for an L by Protocols II and III, then revised), so what the faults do shows."""
SESSION = "faults"


class Probe:
    """This process's Zenoh client of the router: the Edge's state, reports and acks, and the
    Remote's commands as the router passes them on (each with its arrival time)."""

    def __init__(self, endpoint: str):
        from ..net import keys
        from ..net.zenoh_transport import Node, make_config
        from ..sim.clock import WallClock

        self.node = Node(make_config("client", endpoint), WallClock(origin=0.0), "probe")
        self._lock = threading.Lock()
        self.reset()
        s = SESSION
        self.node.subscribe_messages(keys.session_key(s, "state"), self._state)
        self.node.subscribe_messages(keys.session_key(s, "ack"), self._ack)
        self.node.subscribe_messages(keys.session_key(s, "cmd"), self._cmd)
        self.node.subscribe_json(keys.session_key(s, "report"), self._report, 1 << 24)

    def reset(self) -> None:
        with self._lock:
            self.states: list = []
            self.cmds: list = []
            self.acked: set[int] = set()
            self.reports: dict[int, dict] = {}

    def _state(self, m, t):
        with self._lock:
            self.states.append((t, m))

    def _ack(self, m, t):
        with self._lock:
            self.acked.update(m.acked)

    def _cmd(self, m, t):
        with self._lock:
            self.cmds.append((t, m))

    def _report(self, rec, t):
        with self._lock:
            self.reports[int(rec["stroke"])] = rec

    def latest(self):
        with self._lock:
            return self.states[-1][1] if self.states else None

    def close(self) -> None:
        self.node.close()


def stale_executed(report: dict, acked: set, ttl_of: dict, default_ttl: float = 2.5) -> int:
    """What the Edge executed stale in one letter (its report): acknowledged commands and ends
    older than their ttl on receipt, and control ticks that followed a sample older than its
    ttl, or followed one after the robot had braked."""
    n = 0
    for kind, seq, send, recv, offset, _ in report["received"]:
        if kind in ("segment", "letter", "revision", "end") and seq in acked:
            n += (recv + offset - send) > ttl_of.get(seq, default_ttl)
    tr = report["trace"]
    t = np.asarray(tr["t"], float)
    prog = np.array([-np.inf if p is None else p for p in tr["progress"]], float)
    follow = np.asarray(tr["mode"]) == "follow"
    n += int(np.count_nonzero(follow & (t - prog > default_ttl)))
    if report["stops"]:
        n += int(np.count_nonzero(follow & (t > report["stops"][0][0])))
    return n


def _letter_ok(rec: dict | None, label: str) -> bool:
    """The letter finished: the robot got to its end (done) and the letter it finished is
    the one drawn. (Its spatial error is in the records: on a loaded machine it varies.)"""
    if not rec or rec.get("how") != "done" or rec.get("robot_finish_s") is None:
        return False
    return rec.get("final_letter") in (None, label) and not rec.get("wrong_commit")


class Injector:
    """Applies and heals one fault on the proxy (and the server, for a stall)."""

    def __init__(self, server, proxy):
        self.server, self.proxy = server, proxy

    def apply(self, fault: str) -> float:
        """Starts ``fault``; returns how long it lasts."""
        px = self.proxy
        if fault == "down":
            px.disable()
            return FAULT_S
        if fault == "blackhole":
            for s in ("upstream", "downstream"):
                px.add_toxic("timeout", s, timeout=0)
            return FAULT_S
        if fault == "stall":
            self.server.pause()
            return STALL_S
        if fault == "latency":
            for s in ("upstream", "downstream"):
                px.add_toxic("latency", s, latency=LATENCY_MS, jitter=JITTER_MS)
            return FAULT_S
        if fault == "bandwidth":
            for s in ("upstream", "downstream"):
                px.add_toxic("bandwidth", s, rate=RATE_KBS)
            return FAULT_S
        raise ValueError(f"unknown fault {fault!r}; known: {', '.join(FAULTS)}")

    def heal(self, fault: str) -> None:
        if fault == "stall":
            self.server.resume()
        else:
            self.proxy.clear()


def _wait(pred, timeout: float, procs=None, poll: float = 0.01):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        if procs is not None:
            procs.check("cloud", "edge")
        time.sleep(poll)
    return None


def _one_protocol(procs, probe, inj, endpoint_proxy, bank, protocol, faults, out, say):
    """One Remote drawing ``2 len(faults)`` letters with ``protocol``; a fault on every other
    letter. Its records."""
    from ..live.run import read_records
    from ..plants import make_plant

    limits = make_plant("integrator", 250.0).limits
    records = out / f"remote-{protocol}.json"
    records.unlink(missing_ok=True)
    probe.reset()
    # a warm-up letter (a fresh process's first one is late), the faulted letter clean, then
    # each fault's letter and the one after it
    letters = [LETTERS[1], LETTERS[0]] + [L for _ in faults for L in LETTERS]
    name = f"remote-{protocol}"
    procs.start(name, "remote", "--connect", endpoint_proxy, "--session", SESSION,
                "--letters", *letters, "--protocols", protocol, "--json", str(records))
    rows = []
    try:
        # the Edge still shows the last letter of the previous Remote: first this one's
        _wait(lambda: (m := probe.latest()) is not None and m.stroke == 1
              and m.phase in ("homing", "ready", "drawing"), 90, procs)
        for i, fault in enumerate(faults):
            n = 3 + 2 * i  # the Remote numbers every letter it tries: its list's order
            row = {"fault": fault, "protocol": protocol, "stroke": n}
            rows.append(row)

            def drawing(k=n):
                m = probe.latest()
                return m is not None and m.stroke is not None and (
                    m.stroke > k or (m.stroke == k and m.phase == "drawing")) and m
            st = _wait(drawing, 90, procs)
            if not st or st.stroke != n:
                row["error"] = f"letter {n} was never drawn"
                continue
            time.sleep(FAULT_AT_S)
            t_fault = time.monotonic()
            dur = inj.apply(fault)
            try:
                time.sleep(dur)
            finally:
                inj.heal(fault)
            t_heal = time.monotonic()
            say(f"  {protocol}, letter {n}: {fault} for {dur:g} s")
            # the faulted letter's report, and the next letter's
            rep = _wait(lambda k=n: probe.reports.get(k), 60, procs)
            nxt = _wait(lambda k=n + 1: probe.reports.get(k), 90, procs)
            with probe._lock:
                states = [m for _, m in probe.states if m.stroke in (n, n + 1)]
                cmds = list(probe.cmds)
                acked = set(probe.acked)
            ttl_of = {m.seq: m.ttl for _, m in cmds}
            rest = [m.send_time - t_fault for m in states if m.stroke == n
                    and m.send_time >= t_fault and np.linalg.norm(m.velocity) < 0.05]
            fresh = [t - t_heal for t, m in cmds if m.send_time >= t_heal]
            from .fuzz import trace_violations

            viol = sum(trace_violations(r) for r in (rep, nxt) if r)
            viol += sum(1 for m in states if np.linalg.norm(m.velocity)
                        > limits.v_max * (1 + 1e-6) or not limits.contains(m.position, 1e-9))
            row.update(
                stop_s=rest[0] if rest else None,
                how=rep["how"] if rep else None, why=rep["why"] if rep else None,
                stale_executed=sum(stale_executed(r, acked, ttl_of) for r in (rep, nxt) if r),
                limit_violations=int(viol), resume_s=fresh[0] if fresh else None,
                fault_s=t_heal - t_fault)
        _wait(lambda: procs.procs[name].poll() is not None, 120, procs, poll=0.1)
    finally:
        if procs.procs[name].poll() is None:
            procs.kill(name, 15)
    recs = {r["stroke"]: r for r in read_records(records)}
    base_ok = _letter_ok(recs.get(2), LETTERS[0])
    for row in rows:
        row["baseline_ok"] = base_ok
        if "error" in row:
            continue
        row["letter_ok"] = _letter_ok(recs.get(row["stroke"]), LETTERS[0])
        row["next_ok"] = _letter_ok(recs.get(row["stroke"] + 1), LETTERS[1])
        rec = recs.get(row["stroke"]) or {}
        row["remote_how"] = rec.get("how")
        row["spatial_error_cm"] = rec.get("spatial_error_cm")
        row["next_error_cm"] = (recs.get(row["stroke"] + 1) or {}).get("spatial_error_cm")
    return rows


def run_faults(faults=FAULTS, protocols=PROTOCOLS, out: str | Path = "out/faults",
               bank: str | Path | None = None, progress=None) -> list[dict]:
    """Every fault with every protocol on one Cloud, Edge and toxiproxy (a Remote per
    protocol); the records. Every process started is stopped before it returns."""
    from ..live.run import Processes, free_port, start_nodes, wait_for
    from ..net.toxiproxy import ToxiproxyServer
    from .fuzz import small_bank

    say = progress or (lambda s: None)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for f in out.glob("*.log"):
        f.unlink()
    bank = Path(bank) if bank else small_bank(out / "bank.tsb")
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    rows: list[dict] = []
    with ToxiproxyServer(log=out / "toxiproxy.log") as srv, Processes(out) as procs:
        pport = free_port()
        proxy = srv.api.create("remote", f"127.0.0.1:{pport}", f"127.0.0.1:{port}")
        start_nodes(procs, endpoint, (), (), out / "unused.json", bank=str(bank),
                    session=SESSION, deadman_s=DEADMAN_S, remote=False)
        probe = Probe(endpoint)
        try:
            from ..net import keys

            wait_for(lambda: probe.node.alive(keys.alive(SESSION, "edge"), timeout=0.5), 60,
                     procs, "the Edge")
            inj = Injector(srv, proxy)
            for proto in protocols:
                say(f"protocol {proto}: {', '.join(faults)}")
                rows += _one_protocol(procs, probe, inj, f"tcp/127.0.0.1:{pport}", bank,
                                      proto, faults, out, say)
        finally:
            probe.close()
    return rows


def _f(v, fmt="{:.2f}"):
    return "-" if v is None else fmt.format(v)


def _short_why(why: str) -> str:
    for key, short in (("liveliness", "the Remote's token went"), ("deadman", "deadman"),
                       ("outlived", "the plan outlived its ttl"),
                       ("time ran out", "the letter's time ran out")):
        if key in why:
            return short
    return why[:40]


def table(rows: list[dict]) -> list[str]:
    out = ["| fault | protocol | stop_s | Edge: how (why) | stale_executed | limit_violations "
           "| resume_s | letter_ok (clean) | next_ok | error cm (next) |", "|" + "---|" * 10]
    for r in rows:
        if "error" in r:
            out.append(f"| {r['fault']} | {r['protocol']} | {r['error']} |||||||")
            continue
        why = _short_why(r.get("why") or "")
        out.append(f"| {r['fault']} | {r['protocol']} | {_f(r['stop_s'])} | {r['how']} ({why}) "
                   f"| {r['stale_executed']} | {r['limit_violations']} | {_f(r['resume_s'])} | "
                   f"{'yes' if r['letter_ok'] else 'no'} ({'yes' if r['baseline_ok'] else 'no'}) | "
                   f"{'yes' if r['next_ok'] else 'no'} | {_f(r.get('spatial_error_cm'))} "
                   f"({_f(r.get('next_error_cm'))}) |")
    return out


def check_targets(rows: list[dict]) -> list[tuple[bool, str]]:
    done = [r for r in rows if "error" not in r]
    bad = [f"{r['fault']}/{r['protocol']}: {r['error']}" for r in rows if "error" in r]
    t = [(not bad, "every fault injected mid-letter" + (f" (not: {'; '.join(bad)})"
                                                        if bad else ""))]
    stale = sum(r["stale_executed"] for r in done)
    t.append((stale == 0, f"stale commands executed: {stale} (target: never)"))
    v = sum(r["limit_violations"] for r in done)
    t.append((v == 0, f"limit violations: {v} (target 0)"))
    slow = [f"{r['fault']}/{r['protocol']}" for r in done
            if r["resume_s"] is None or r["resume_s"] > RESUME_MAX_S]
    t.append((not slow, f"resumed within {RESUME_MAX_S:g} s after the fault healed"
                        + (f" (not: {', '.join(slow)})" if slow else "")))
    nok = [f"{r['fault']}/{r['protocol']}" for r in done if not r["next_ok"]]
    t.append((not nok, "the letter after each fault finished correctly"
                       + (f" (not: {', '.join(nok)})" if nok else "")))
    lok = [f"{r['fault']}/{r['protocol']}" for r in done
           if r["fault"] in CARRIES and r["baseline_ok"] and not r["letter_ok"]]
    t.append((not lok, f"letters under {' and '.join(CARRIES)} faults finished correctly "
                       f"where the same letter did clean"
                       + (f" (not: {', '.join(lok)})" if lok else "")))
    return t




def main(argv=None) -> int:
    from ..net.toxiproxy import find_server
    from . import fuzz

    p = argparse.ArgumentParser(prog="teleseg bench faults",
                                description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true",
                   help="one fault (stall), one protocol (II), a 300-payload fuzz")
    p.add_argument("--faults", default=None, help=f"comma-separated, of {', '.join(FAULTS)}")
    p.add_argument("--protocols", default=None,
                   help=f"comma-separated, of {', '.join(PROTOCOLS)}")
    p.add_argument("--fuzz-n", type=int, default=None,
                   help="payloads of the fuzz (10000; --quick 300; 0: no fuzz)")
    p.add_argument("--bank", default=None, help="a bank file (default: five generated "
                                                "letters, trained first)")
    p.add_argument("--out", default="out/faults")
    p.add_argument("--json", default=None, metavar="PATH")
    args = p.parse_args(argv)
    _stop_on_sigterm()
    faults = tuple(args.faults.split(",")) if args.faults else (
        ("stall",) if args.quick else FAULTS)
    protocols = tuple(args.protocols.split(",")) if args.protocols else (
        ("II",) if args.quick else PROTOCOLS)
    bad = [f for f in faults if f not in FAULTS] + [x for x in protocols if x not in PROTOCOLS]
    if bad:
        p.error(f"unknown fault(s) or protocol(s): {', '.join(bad)}")
    if args.bank and not Path(args.bank).is_file():
        p.error(f"--bank {args.bank}: no such file")
    if find_server() is None:
        print("teleseg bench faults: no toxiproxy server; run .ci/install-toxiproxy (needs "
              "Go) or set TELESEG_TOXIPROXY", file=sys.stderr)
        return 2
    n_fuzz = args.fuzz_n if args.fuzz_n is not None else (300 if args.quick else 10_000)
    if n_fuzz > 0:
        try:
            import hypothesis  # noqa: F401
        except ImportError:
            p.error("the fuzz draws its payloads with Hypothesis: pip install "
                    "'teleseg[bench]' (or --fuzz-n 0)")
    out = Path(args.out)
    bank = args.bank or str(fuzz.small_bank(out / "bank.tsb"))

    def say(s):
        print(s, flush=True)

    say(f"faults between the Remote and the router (toxiproxy), {FAULT_AT_S:g} s into a "
        f"letter: {', '.join(faults)}; protocols {', '.join(protocols)}")
    rows = run_faults(faults, protocols, out, bank, say)
    lines = table(rows)
    targets = check_targets(rows)
    res = None
    if n_fuzz > 0:
        rate = 100.0 if args.quick else 1000.0
        res = fuzz.run_fuzz(n_fuzz, 0, out / "fuzz", bank, rate, progress=say)
        targets += [(ok, "fuzz: " + t) for ok, t in fuzz.check_targets(res)]
    print()
    for line in lines:
        print(line)
    if res is not None:
        print()
        for line in fuzz.fuzz_lines(res):
            print(line)
    print()
    for ok, text in targets:
        print(f"[{'PASS' if ok else 'FAIL'}] {text}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(
            {"faults": rows, "fuzz": res, "settings": {
                "fault_at_s": FAULT_AT_S, "fault_s": FAULT_S, "stall_s": STALL_S,
                "latency_ms": LATENCY_MS, "jitter_ms": JITTER_MS, "rate_kbs": RATE_KBS,
                "deadman_s": DEADMAN_S},
             "targets": [{"pass": ok, "target": t} for ok, t in targets]}, indent=1,
            default=float))
    return 0 if all(ok for ok, _ in targets) else 1


if __name__ == "__main__":
    sys.exit(main())
