"""``teleseg bench fuzz``: hostile input to a live Edge over Zenoh.

A real Cloud (the router) and a real Edge run as processes; this process is the session's
Remote as far as the Edge can tell (its liveliness token, the clock the Edge probes, a valid
sample stream at 60 Hz that keeps a letter under way) and, beside that stream, sends
adversarial payloads on the command key, drawn by Hypothesis with a fixed seed:

``bytes``       random bytes; ``truncated``: a valid message cut short; ``oversized``: a
                message longer than :data:`~teleseg.protocols.messages.MAX_BYTES`
``nonfinite``   NaN or an infinity in a number field (JSON ``NaN``/``Infinity``)
``seq``         huge (2^64, 10^30), negative, fractional, boolean or text sequence numbers
``time``        send times far in the future or the past, or a huge or tiny time-to-live
``unknown``     letters and segments the bank does not have, unknown kinds and fields
``speedup``     negative, zero, tiny or enormous speed-ups and operator tempos
``entries``     entry times out of order, empty, enormous
``version``     other schema versions, or none
``type``        a field of the wrong type or shape (text for numbers, 3-D positions, ...)
``valid``       a well-formed message with hostile but legal values (it may move the robot:
                the Edge and its plant's safety filter must keep the robot within limits)
``placement``   the letter's ``origin``, ``scale``, ``linear``: hostile numbers and shapes,
                and well-formed placements, some outside the workspace (refused)

Most payloads are a valid message of the current letter with one to three of these changes,
so they get past the parser and reach the Edge's logic. Figures: crashes (the Edge exited, or
a traceback in its log: must be 0), commands outside the robot's limits that reached the plant
(ticks of the Edge's traces and states it published outside speed, acceleration or workspace:
must be 0), payloads refused by reason (the Edge's counters), the control loop's missed
deadlines under fuzz against a baseline of the same Edge with the valid stream only, and how
often the safety filter had to change what the Edge asked for.

``--json PATH`` writes the figures; ``--quick`` sends 300 payloads at 100/s; a run exits 1
when a target fails.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import re  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from ..live.signals import sigterm_as_interrupt as _stop_on_sigterm  # noqa: E402
from ..protocols.messages import MAX_BYTES, SCHEMA_VERSION, Message  # noqa: E402

__all__ = ["SESSION", "FuzzRemote", "check_targets", "fuzz_lines", "main", "payloads",
           "run_fuzz", "small_bank", "trace_violations"]

SESSION = "fuzz"
CATEGORIES = ("bytes", "truncated", "oversized", "nonfinite", "seq", "time", "unknown",
              "speedup", "entries", "version", "type", "valid", "placement")
NOW = "$now"  # placeholders resolved when a payload is sent
SEQ = "$seq"
STROKE = "$stroke"
T_OP = "$t_op"


def small_bank(path: Path) -> Path:
    """A bank of five generated letters (B C L O S) at 60 Hz, 8 demonstrations each: what the
    fuzz and fault benches run on unless given ``--bank`` (no data set needed)."""
    from ..cloud.bank import save_bank
    from ..cloud.train import TrainConfig, train_bank
    from ..data.dataset import Dataset
    from ..data.sources import load_dataset

    ds = load_dataset("generated", dt=1 / 60)
    sub = Dataset(ds.name, {L: ds[L] for L in "BCLOS"})
    bank = train_bank(sub.split(8)[0], TrainConfig(n_states=8, max_iter=15))
    bank.data["spec"] = "generated"
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_bank(bank, path)
    return path


# ------------------------------------------------------------------------------ payloads
def _templates(letters) -> dict:
    """Valid messages of the current letter, by kind (placeholders for seq, times, stroke)."""
    common = {"seq": SEQ, "send_time": NOW, "ttl": 2.5, "session": SESSION, "stroke": STROKE,
              "version": SCHEMA_VERSION}
    L = letters[0]
    cmd = {"letter": L, "entries": [T_OP], "t_op": T_OP, "speedup": 2.0}
    return {
        "sample": {**common, "kind": "sample", "t_op": T_OP, "position": [1.0, 0.5],
                   "velocity": [2.0, -1.0]},
        "segment": {**common, "kind": "segment", **cmd, "segment": 1},
        "letter": {**common, "kind": "letter", **cmd},
        "revision": {**common, "kind": "revision", **cmd},
        "end": {**common, "kind": "end", "t_op": T_OP, "position": [0.0, 0.0]},
        "beat": {**common, "kind": "beat"},
        "start": {**common, "kind": "start", "position": [0.0, 0.0]},
    }


def payloads(letters, n_segments: int):
    """The Hypothesis strategy of one adversarial payload: ``(category, spec)``, ``spec``
    bytes, or a message dict (with placeholders) and how to encode it."""
    from hypothesis import strategies as st

    T = _templates(letters)
    kinds = st.sampled_from(sorted(T))
    big = st.sampled_from([2**31, 2**53, 2**63, 2**64, 10**30, 10**300])
    hostile_float = st.one_of(
        st.floats(allow_nan=True, allow_infinity=True),
        st.sampled_from([0.0, -0.0, 1e-300, -1e-300, 1e300, -1e300, 1.7e308, -1.7e308]))
    num_fields = ("send_time", "ttl", "t_op", "speedup")
    vec_fields = ("position", "velocity", "entries")

    def mut_nonfinite():
        bad = st.sampled_from([math.nan, math.inf, -math.inf])
        one = st.tuples(st.sampled_from(num_fields), bad)
        vec = st.tuples(st.sampled_from(vec_fields),
                        st.lists(st.one_of(bad, st.floats(-10, 10)), min_size=1, max_size=3))
        return st.one_of(one, vec)

    mutations = {
        "nonfinite": mut_nonfinite(),
        "seq": st.tuples(st.just("seq"), st.one_of(
            big, big.map(lambda v: -v), st.integers(-5, -1), st.sampled_from([1.5, True, "7",
                                                                                None, [1]]))),
        "time": st.one_of(
            st.tuples(st.just("send_time"), st.one_of(
                st.sampled_from([1e3, 1e6, 1e12, -1e3, -1e6, -1e12]).map(lambda d: (NOW, d)),
                st.sampled_from([0.0, 1e308, -1e308, 1e18]))),
            st.tuples(st.just("ttl"), st.sampled_from([1e-9, 1e9, 1e300, 0.0, -1.0, 3600.0]))),
        "unknown": st.one_of(
            st.tuples(st.just("letter"), st.one_of(
                st.sampled_from(["", "Z", "AA", "a", "\u00c4", " ", "B" * 300, None]),
                st.text(max_size=8))),
            st.tuples(st.just("segment"), st.one_of(
                st.sampled_from([-1, n_segments, n_segments + 1, 10**9, 2**63, -2**63]),
                st.integers(-50, 50))),
            st.tuples(st.just("kind"), st.sampled_from(["state", "ack", "clock", "nope", "",
                                                        None])),
            st.tuples(st.sampled_from(["evil", "__class__", "acked"]), st.just([1, 2]))),
        "speedup": st.tuples(st.sampled_from(("speedup", "tempo")), st.one_of(
            st.sampled_from([-2.0, -1e300, 0.0, 1e-12, 1e-300, 1e6, 1e12, 1e300, 1.7e308]),
            st.floats(-1e3, 1e3))),
        "entries": st.tuples(st.just("entries"), st.one_of(
            st.just([]), st.lists(st.floats(-1e6, 1e6), min_size=2, max_size=12),
            st.integers(200, 2000).map(lambda k: [0.01 * i for i in range(k)]),
            st.sampled_from([[5.0, 1.0], [1e300, 1e300], [-1e300, 0.0]]))),
        "version": st.tuples(st.just("version"), st.sampled_from(
            [0, 1, SCHEMA_VERSION + 1, 999, -1, "2", None, 2.5, str(SCHEMA_VERSION)])),
        "type": st.tuples(st.sampled_from(("position", "velocity", "entries", "t_op",
                                           "speedup", "send_time", "ttl", "segment",
                                           "stroke", "letter", "session", "waypoints",
                                           "phase", "acked")),
                          st.one_of(st.sampled_from(["x", "", [], {}, [[1.0, 2.0]],
                                                     [1.0, 2.0, 3.0], [1.0], [1e300, -1e300],
                                                     [[1e9, 1e9], [-1e9, 0.0]], True, None,
                                                     {"a": 1}, [None, 1.0], 1e300]),
                                    hostile_float, st.integers(-2**70, 2**70))),
        # where the letter is drawn (origin, scale, linear): hostile numbers, and well-formed
        # placements, some of them outside the workspace
        "placement": st.tuples(st.sampled_from(("origin", "scale", "linear")), st.one_of(
            hostile_float, st.lists(hostile_float, max_size=5),
            st.lists(st.floats(-40.0, 40.0), min_size=2, max_size=2),
            st.lists(st.floats(-3.0, 3.0), min_size=4, max_size=4),
            st.floats(0.1, 5.0))),
        "valid": st.one_of(
            st.tuples(st.sampled_from(("position", "velocity")),
                      st.lists(st.floats(-1e6, 1e6), min_size=2, max_size=2)),
            st.tuples(st.just("t_op"), st.one_of(st.floats(-1e6, 1e6),
                                                 st.just(T_OP))),
            st.tuples(st.just("segment"), st.integers(0, max(n_segments - 1, 0))),
            st.tuples(st.just("letter"), st.sampled_from(list(letters))),
            st.tuples(st.just("stroke"), st.one_of(st.just(STROKE), st.integers(0, 10**6),
                                                   st.sampled_from([2**62, 2**64]))),
            st.tuples(st.just("waypoints"), st.lists(
                st.lists(st.floats(-1e3, 1e3), min_size=2, max_size=2), max_size=6))),
    }
    mutated = st.tuples(
        kinds, st.lists(st.one_of([st.tuples(st.just(c), m) for c, m in mutations.items()]),
                        min_size=1, max_size=3))

    def build(arg):
        kind, muts = arg
        d = dict(T[kind])
        for _, (field, value) in muts:
            if field == "version" and value is None:
                d.pop("version", None)
            else:
                d[field] = value
        return (muts[0][0], d)

    raw = st.one_of(
        st.binary(max_size=600).map(lambda b: ("bytes", b)),
        st.tuples(kinds, st.floats(0.0, 0.999)).map(
            lambda kf: ("truncated", ("truncate", T[kf[0]], kf[1]))),
        st.tuples(kinds, st.integers(1, 4096)).map(
            lambda kp: ("oversized", ("pad", T[kp[0]], MAX_BYTES + kp[1]))),
    )
    return st.one_of(raw, mutated.map(build), mutated.map(build), mutated.map(build))


def _resolve(v, ctx):
    if isinstance(v, str):
        if v == NOW:
            return ctx["now"]
        if v == SEQ:
            return ctx["seq"]
        if v == STROKE:
            return ctx["stroke"]
        if v == T_OP:
            return ctx["t_op"]
        return v
    if isinstance(v, tuple) and len(v) == 2 and v[0] == NOW:
        return ctx["now"] + v[1]
    if isinstance(v, list):
        return [_resolve(x, ctx) for x in v]
    return v


def encode(spec, ctx) -> bytes:
    """The bytes of a payload ``spec`` at send time (``ctx``: now, seq, stroke, t_op)."""
    if isinstance(spec, bytes):
        return spec
    if isinstance(spec, tuple) and spec[0] == "truncate":
        blob = encode(spec[1], ctx)
        return blob[:int(len(blob) * spec[2])]
    if isinstance(spec, tuple) and spec[0] == "pad":
        blob = encode(spec[1], ctx)
        return blob[:-1] + b" " * max(spec[2] - len(blob), 0) + b"}"
    d = {k: _resolve(v, ctx) for k, v in spec.items()}
    return json.dumps(d, allow_nan=True, separators=(",", ":")).encode()


# ------------------------------------------------------------------------------ the Remote
class FuzzRemote:
    """The session's Remote as the Edge sees it (token, clock, a valid sample stream) and the
    fuzzer's eyes (the Edge's state, acknowledgements and reports)."""

    def __init__(self, endpoint: str, limits):
        from ..net import keys
        from ..net.zenoh_transport import Node, make_config
        from ..sim.clock import WallClock

        self.node = Node(make_config("client", endpoint), WallClock(origin=0.0), "fuzzer")
        self.limits = limits
        self.clock = self.node.clock
        self.seq = 0
        self.stroke = 0
        self.t_op = 0.0
        self._lock = threading.Lock()
        self.state = None
        self.n_states = 0
        self.state_violations = 0
        self.reports: dict[int, dict] = {}
        self.acked = 0
        self.failed_starts = 0
        self.streaming = threading.Event()
        self._stop = threading.Event()
        self._clock_seq = 0
        s = SESSION
        self.put = self.node.publisher(keys.session_key(s, "cmd"))
        self.node.queryable(keys.session_key(s, "clock"), self._clock)
        self.node.subscribe_messages(keys.session_key(s, "state"), self._on_state)
        self.node.subscribe_messages(keys.session_key(s, "ack"), self._on_ack)
        self.node.subscribe_json(keys.session_key(s, "report"), self._on_report, 1 << 24)
        self.node.token(keys.alive(s, "remote"))
        self._thread = threading.Thread(target=self._stream, name="stream", daemon=True)
        self._thread.start()

    def _clock(self) -> bytes:
        self._clock_seq += 1
        return Message("clock", self._clock_seq, self.clock.now()).to_bytes()

    def _on_state(self, m: Message, t: float) -> None:
        lim = self.limits
        speed = float(np.linalg.norm(m.velocity))
        bad = (speed > lim.v_max * (1 + 1e-6) or not lim.contains(m.position, tol=1e-9))
        with self._lock:
            self.state = m
            self.n_states += 1
            self.state_violations += bad

    def _on_ack(self, m: Message, t: float) -> None:
        self.acked += len(m.acked or ())

    def _on_report(self, rec: dict, t: float) -> None:
        with self._lock:
            self.reports[len(self.reports)] = rec

    def next_seq(self) -> int:
        with self._lock:
            self.seq += 1
            return self.seq

    def ctx(self) -> dict:
        return {"now": self.clock.now(), "seq": self.next_seq(), "stroke": self.stroke,
                "t_op": self.t_op}

    def send(self, m: Message) -> None:
        self.put(m.to_bytes())

    def _stream(self) -> None:
        """While ``streaming``: a sample every 1/60 s on a circle of 3 cm, a beat every
        0.1 s (the letter stays under way; the deadman stays quiet)."""
        k = 0
        while not self._stop.is_set():
            if not self.streaming.wait(0.05):
                continue
            now = self.clock.now()
            self.t_op = k / 60.0
            w = 2 * math.pi * 0.3
            p = (3.0 * math.cos(w * self.t_op) - 3.0, 3.0 * math.sin(w * self.t_op))
            v = (-3.0 * w * math.sin(w * self.t_op), 3.0 * w * math.cos(w * self.t_op))
            self.send(Message("sample", self.next_seq(), now, ttl=2.5, session=SESSION,
                              t_op=self.t_op, position=p, velocity=v, stroke=self.stroke))
            if k % 6 == 0:
                self.send(Message("beat", self.next_seq(), now, ttl=2.5, session=SESSION,
                                  stroke=self.stroke))
            k += 1
            self._stop.wait(max(0.0, 1 / 60 - (self.clock.now() - now)))

    def phase(self):
        m = self.state
        return None if m is None else (m.stroke, m.phase)

    def begin_stroke(self, timeout: float = 40.0) -> bool:
        """A new letter at the origin: ``start`` until the Edge is ready, then the stream."""
        self.streaming.clear()
        self.stroke += 1
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.send(Message("start", self.next_seq(), self.clock.now(), ttl=2.5,
                              session=SESSION, position=(0.0, 0.0), stroke=self.stroke))
            for _ in range(10):
                if self.phase() == (self.stroke, "ready"):
                    self.streaming.set()
                    return True
                time.sleep(0.02)
        self.failed_starts += 1
        return False

    def wait_report(self, n: int, timeout: float = 10.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if len(self.reports) >= n:
                return True
            time.sleep(0.02)
        return False

    def close(self) -> None:
        self._stop.set()
        self.streaming.set()
        self._thread.join(timeout=2)
        self.node.close()


# ------------------------------------------------------------------------------ figures
def trace_violations(report: dict) -> int:
    """Ticks of a report's trace at which the robot was outside its limits (speed,
    acceleration, workspace, or not finite): what reached the plant."""
    from ..live.report import limits_of

    tr = report["trace"]
    lim = limits_of(report)
    p = np.asarray(tr["pos"], float).reshape(-1, lim.n_dims)
    v = np.linalg.norm(np.asarray(tr["vel"], float).reshape(-1, lim.n_dims), axis=-1)
    a = np.linalg.norm(np.asarray(tr["acc"], float).reshape(-1, lim.n_dims), axis=-1)
    bad = ((v > lim.v_max * (1 + 1e-6)) | (a > lim.a_max * (1 + 1e-6))
           | ~np.all((p >= lim.lo - 1e-9) & (p <= lim.hi + 1e-9), axis=-1)
           | ~np.all(np.isfinite(p), axis=-1))
    return int(bad.sum())


def filter_counts(report: dict) -> tuple[int, int]:
    """(ticks at which the safety filter changed the command, ticks) of a report's trace;
    holds (no command: brake) are not interventions."""
    from ..plants.limits import Intervention

    f = np.asarray(report["trace"].get("flags", []), int)
    return int(np.count_nonzero(f & ~int(Intervention.HOLD))), int(f.size)


_MISSED = re.compile(r"^(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d{3}) \S+ WARNING \d+ control "
                     r"deadline\(s\) missed \((\d+) in all", re.M)


def missed_in(log: str, t0: float, t1: float) -> int:
    """Control deadlines the Edge missed between wall times ``t0`` and ``t1`` (epoch s), from
    its log: it logs the running count at most once a second, so the count at ``t1`` is read
    from its first line after ``t1`` (within 1.05 s), and may hold up to a second more."""
    from datetime import datetime

    pts = [(datetime.strptime(m[1], "%Y-%m-%d %H:%M:%S,%f").timestamp(), int(m[2]))
           for m in _MISSED.finditer(log)]

    def at(t):
        return ([0] + [c for tt, c in pts if tt <= t])[-1]
    after = [c for tt, c in pts if t1 < tt <= t1 + 1.05]
    return (after[0] if after else at(t1)) - at(t0)


_REFUSED = re.compile(r"refused a payload on \S+/cmd: (.*)$", re.M)


def wire_refusals(log: str) -> dict[str, int]:
    """Payloads the Edge refused off the wire (the parser, the schema, the guard), counted
    by reason from its log (numbers and quoted values left out of the reason)."""
    out: dict[str, int] = {}
    for m in _REFUSED.finditer(log):
        why = m[1]
        if why.startswith("bad payload ("):
            why = why[len("bad payload ("):]
        for cut in (" (", ", got", " [", ": ", " {", " '", ";"):
            why = why.split(cut)[0]
        if why.startswith("schema version"):
            why = "schema version"
        why = "wire: " + re.sub(r"-?\d+(\.\d+)?(e[-+]?\d+)?", "N", why).strip(" )")
        out[why] = out.get(why, 0) + 1
    return out


def _crashes(log: str) -> dict:
    return {"tracebacks": log.count("Traceback (most recent call last)"),
            "handler_failures": len(re.findall(r"handler of \S+ failed", log)),
            "synthesis_failures": len(re.findall(r"synthesis of \S+ failed", log))}


def run_fuzz(n: int = 10_000, seed: int = 0, out: str | Path = "out/fuzz",
             bank: str | Path | None = None, rate: float = 1000.0,
             baseline_s: float | None = None, progress=None) -> dict:
    """Start a Cloud and an Edge, keep a letter under way, send ``n`` adversarial payloads at
    about ``rate`` per second (after ``baseline_s`` of the valid stream alone, default as long
    as the fuzz, at least 3 s); the figures. Every process started is stopped before it
    returns."""
    from hypothesis import HealthCheck, Phase, given, settings
    from hypothesis import seed as hseed

    from ..cloud.bank import load_bank
    from ..live.run import Processes, free_port, start_nodes, wait_for

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    bank = Path(bank) if bank else small_bank(out / "bank.tsb")
    b = load_bank(bank)
    from ..plants import make_plant

    limits = make_plant("integrator", 250.0).limits
    n_seg = max(b.n_states, max(s.n_segments for s in b.segments.values()))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    say = progress or (lambda s: None)
    if baseline_s is None:
        baseline_s = max(3.0, n / rate)
    items: list = []

    @hseed(seed)
    @settings(max_examples=n, database=None, deadline=None, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck))
    @given(payloads(b.labels, n_seg))
    def draw(item):
        items.append(item)

    t_gen = time.monotonic()
    draw()  # drawn first: the sending below is at the rate asked for, not Hypothesis's
    t_gen = time.monotonic() - t_gen
    say(f"drew {len(items)} payloads with Hypothesis (seed {seed}) in {t_gen:.1f} s")
    sent = {c: 0 for c in CATEGORIES}
    t_fuzz = [0.0, 0.0]
    restarts = 0
    for name in ("cloud.log", "edge.log"):  # this run's logs only (Processes appends)
        (out / name).unlink(missing_ok=True)
    with Processes(out) as procs:
        start_nodes(procs, endpoint, (), (), out / "unused.json", bank=str(bank),
                    session=SESSION, deadman_s=0.5, remote=False)
        fz = FuzzRemote(endpoint, limits)
        try:
            wait_for(lambda: fz.state is not None, 60, procs, "the Edge's first state")
            if not fz.begin_stroke():
                raise RuntimeError("the Edge never got ready for the baseline letter")
            say(f"baseline: {baseline_s:g} s of the valid stream")
            w_base = [time.time(), 0.0]
            time.sleep(baseline_s)
            w_base[1] = time.time()
            n_base = len(fz.reports)
            if not fz.begin_stroke():  # ends the baseline letter: its report
                raise RuntimeError("the Edge never got ready for the fuzzed letter")
            fz.wait_report(n_base + 1)
            n_base = len(fz.reports)
            say(f"fuzz: {len(items)} payloads at about {rate:g}/s")
            period = 1.0 / rate
            t_fuzz[0] = t_next = t_check = time.monotonic()
            w_fuzz = [time.time(), 0.0]
            for cat, spec in items:
                if time.monotonic() >= t_check:  # a payload ended the letter: a new one
                    t_check = time.monotonic() + 0.1
                    ph = fz.phase()
                    if ph is None or ph[0] != fz.stroke or ph[1] in ("done", "stopped",
                                                                     "idle"):
                        procs.check("edge")
                        restarts += 1
                        fz.begin_stroke(timeout=5.0)
                        t_next = time.monotonic()
                fz.put(encode(spec, fz.ctx()))
                sent[cat] += 1
                t_next += period
                d = t_next - time.monotonic()
                if d > 0:
                    time.sleep(d)
            t_fuzz[1] = time.monotonic()
            w_fuzz[1] = time.time()
            time.sleep(0.5)
            fz.streaming.clear()
            edge_alive = procs.procs["edge"].poll() is None
            if edge_alive:  # one more letter ends the fuzzed one: its report
                k = len(fz.reports)
                fz.begin_stroke(timeout=10.0)
                fz.wait_report(k + 1, timeout=10.0)
            time.sleep(0.3)
            edge_alive = edge_alive and procs.procs["edge"].poll() is None
            reports = dict(fz.reports)
            n_states, state_viol, acked = fz.n_states, fz.state_violations, fz.acked
            failed_starts = fz.failed_starts
        finally:
            fz.close()
        log = procs.log_text("edge")
    base = [reports[i] for i in sorted(reports) if i < n_base]
    fuzzed = [reports[i] for i in sorted(reports) if i >= n_base]
    every = base + fuzzed

    hz = 250.0  # the Edge's control rate (EdgeConfig)
    bm, bt = missed_in(log, *w_base), round((w_base[1] - w_base[0]) * hz)
    fm, ft = missed_in(log, *w_fuzz), round((w_fuzz[1] - w_fuzz[0]) * hz)
    refused = wire_refusals(log)
    for r in fuzzed:
        for k, v in (r["trace"].get("dropped") or {}).items():
            refused[f"edge block: {k}"] = refused.get(f"edge block: {k}", 0) + int(v)
        refused["edge block: after a brake"] = (refused.get("edge block: after a brake", 0)
                                                + r["after_stop"])
    for pat, name in ((r"refused stroke \d+: its start", "edge: start outside the workspace"),
                      (r"ignored a \S+ message on the command key", "edge: not a command")):
        refused[name] = len(re.findall(pat, log))
    inter = [filter_counts(r) for r in fuzzed]
    crashes = _crashes(log)
    res = {
        "n": int(sum(sent.values())), "seed": seed, "rate_per_s": rate,
        "fuzz_s": t_fuzz[1] - t_fuzz[0], "sent": sent,
        "edge_alive": bool(edge_alive), **crashes,
        "crashes": int((not edge_alive) + crashes["tracebacks"] + crashes["handler_failures"]),
        "limit_violations": int(sum(trace_violations(r) for r in every) + state_viol),
        "states_checked": n_states,
        "ticks_checked": int(sum(len(r["trace"]["t"]) for r in every)),
        "refused": dict(sorted(refused.items())), "acked": acked,
        "letters_fuzzed": len(fuzzed), "restarts": restarts, "draw_s": t_gen,
        "failed_starts": failed_starts,
        "missed_deadlines": fm, "deadlines": ft, "baseline_missed": bm,
        "baseline_deadlines": bt,
        "interventions": int(sum(i for i, _ in inter)),
        "intervention_ticks": int(sum(t for _, t in inter)),
        "stops": sorted({s[1].split(":")[0] for r in fuzzed for s in r["stops"]}),
    }
    return res


def check_targets(res: dict) -> list[tuple[bool, str]]:
    return [
        (res["crashes"] == 0, f"crashes: {res['crashes']} (target 0; the Edge "
                              f"{'ran to the end' if res['edge_alive'] else 'EXITED'})"),
        (res["limit_violations"] == 0,
         f"commands outside the limits that reached the plant: {res['limit_violations']} "
         f"(target 0; {res['ticks_checked']} control ticks and {res['states_checked']} "
         f"published states checked)"),
        (res["letters_fuzzed"] > 0, f"fuzzed letters reported by the Edge: "
                                    f"{res['letters_fuzzed']} (target > 0)"),
    ]


def fuzz_lines(res: dict) -> list[str]:
    def pct(a, b):
        return f"{100 * a / b:.2f} %" if b else "n/a"

    out = [f"fuzz: {res['n']} adversarial payloads to a live Edge over Zenoh in "
           f"{res['fuzz_s']:.1f} s (seed {res['seed']}; "
           + ", ".join(f"{k} {v}" for k, v in res["sent"].items() if v) + ")",
           f"crashes: {res['crashes']} (tracebacks {res['tracebacks']}, handler failures "
           f"{res['handler_failures']}, Edge {'alive' if res['edge_alive'] else 'DEAD'}); "
           f"synthesis failures caught on the planner thread: {res['synthesis_failures']}",
           f"commands outside the limits reaching the plant: {res['limit_violations']} "
           f"({res['ticks_checked']} ticks, {res['states_checked']} states checked)",
           f"missed control deadlines under fuzz: {res['missed_deadlines']} of "
           f"{res['deadlines']} ({pct(res['missed_deadlines'], res['deadlines'])}); before "
           f"it, the valid stream alone as long: {res['baseline_missed']} of "
           f"{res['baseline_deadlines']} ({pct(res['baseline_missed'], res['baseline_deadlines'])})"
           f" (the Edge's log; this machine's load counts too)",
           f"safety filter interventions under fuzz: {res['interventions']} of "
           f"{res['intervention_ticks']} ticks "
           f"({pct(res['interventions'], res['intervention_ticks'])})",
           f"letters the fuzz went through: {res['letters_fuzzed']} ({res['restarts']} "
           f"restarted after the fuzz ended one; brakes: {', '.join(res['stops']) or 'none'})",
           "refused, by reason:"]
    out += [f"  {k}: {v}" for k, v in res["refused"].items() if v]
    return out




def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="teleseg bench fuzz", description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=10_000, help="payloads to send (10000)")
    p.add_argument("--quick", action="store_true", help="300 payloads at 100/s")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rate", type=float, default=1000.0, help="payloads per second (1000)")
    p.add_argument("--bank", default=None, help="a bank file (default: five generated "
                                                "letters, trained first)")
    p.add_argument("--out", default="out/fuzz")
    p.add_argument("--json", default=None, metavar="PATH")
    args = p.parse_args(argv)
    _stop_on_sigterm()
    try:
        import hypothesis  # noqa: F401
    except ImportError:
        p.error("the fuzz draws its payloads with Hypothesis: pip install 'teleseg[bench]'")
    if args.n < 1 or not (args.rate > 0):
        p.error("--n and --rate must be positive")
    if args.bank and not Path(args.bank).is_file():
        p.error(f"--bank {args.bank}: no such file")
    n, rate = (300, 100.0) if args.quick else (args.n, args.rate)
    res = run_fuzz(n, args.seed, args.out, args.bank, rate,
                   progress=lambda s: print(s, flush=True))
    for line in fuzz_lines(res):
        print(line)
    targets = check_targets(res)
    for ok, text in targets:
        print(f"[{'PASS' if ok else 'FAIL'}] {text}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"fuzz": res, "targets": [
            {"ok": ok, "target": t} for ok, t in targets]}, indent=1))
    return 0 if all(ok for ok, _ in targets) else 1


if __name__ == "__main__":
    sys.exit(main())
