"""``teleseg remote``: the Remote node, the operator's side, on the wall clock.

The operator is a pluggable source of strokes (:class:`Operator`): ``replay:SPEC`` replays
held-out demonstrations of a data set in real time at their sample rate (the browser console
plugs in here next, with strokes whose samples come as they are drawn). For every stroke and
protocol the node

1. sends ``start`` (where the letter begins) until the Edge's state says it is ``ready`` there;
2. feeds each sample to a Remote block of the protocol when it is due (a
   :class:`~teleseg.sim.clock.Pacer` at the sample rate: the k-th sample at ``t0 + k dt``,
   never later than it is drawn), then ticks it as the simulator does after the pen-up
   (repeated ends), and sends a heartbeat every :data:`BEAT_S`;
3. passes the robot's state through the return link model (keyed on its send time) to the
   Remote block, counts the Edge's acknowledgements;
4. evaluates the Edge's report of the stroke with the simulator's
   :func:`~teleseg.sim.teleop.evaluate`: the live row is computed by the same code.

The Remote's clock is the session's time base: it answers the Edge's clock probes.
"""

from __future__ import annotations

import dataclasses
import logging
import queue
import sys
import threading
from dataclasses import dataclass

import numpy as np  # noqa: F401  (the module used it; other branches may still)

from ..net import keys
from ..net.delayline import DelayLine
from ..protocols import PROTOCOLS
from ..protocols.messages import Message
from ..sim.clock import Pacer
from ..sim.teleop import ReplayStroke
from .priority import normal_thread, raised
from .records import stroke_inputs, stroke_record
from .report import MAX_REPORT_BYTES, check_report
from .wirelog import WireLog, seq_gaps

__all__ = ["BEAT_S", "Operator", "RemoteConfig", "RemoteNode", "ReplayOperator",
           "parse_operator"]

log = logging.getLogger("teleseg.remote")
BEAT_S = 0.1
BEHIND_S = 0.25
"""A Remote further behind its operator than this (s) gives up its real-time priority."""


class Operator:
    """A source of strokes: ``strokes()`` yields objects with ``label`` (or None), ``start``,
    ``dt``, ``samples()`` -> ``(t, position, velocity)`` in stroke time, and, once the stroke
    is drawn, ``positions`` (T, n_dims) at ``dt`` (what the evaluation compares the robot
    with), like :class:`~teleseg.sim.teleop.ReplayStroke`. A live source yields samples as
    they come, the last one at the pen-up; the node sends each when its time is due (at once,
    for one already late)."""

    def strokes(self):  # pragma: no cover - interface
        raise NotImplementedError


class ReplayOperator(Operator):
    """Held-out demonstrations of ``spec``, one per letter (the ``demo``-th after those the
    bank was trained on), replayed at the bank's sample rate."""

    def __init__(self, bank, spec: str, letters, demo: int = 0):
        from ..data.generator import LETTERS
        from ..data.sources import load_dataset

        # generated data: only the bank's letters (a second of CPU at every Remote's start
        # for all 26; each letter is seeded on its own, so they are the same)
        ds = load_dataset(spec, dt=bank.dt,
                          letters=[L for L in bank.labels if L in LETTERS] or None)
        self.strokes_ = []
        for L in letters:
            if L not in bank.labels or L not in ds.labels:
                raise ValueError(f"letter {L!r} is not in both the bank and {spec}")
            n = int(bank.data["n_demos"][L])
            d = ds[L]
            if n + demo >= d.n_demos:
                raise ValueError(f"{spec} has {d.n_demos} demonstrations of {L}: none held "
                                 f"out at index {demo} beyond the {n} the bank was trained on")
            self.strokes_.append(ReplayStroke(d.pos[n + demo], bank.dt, L))
        from ..data.dataset import Dataset

        n_train = set(int(v) for v in bank.data["n_demos"].values())
        mine = Dataset(ds.name, {L: ds[L] for L in bank.labels if L in ds.labels})
        if len(n_train) == 1 and mine.split(n_train.pop())[0].fingerprint() != \
                bank.data["fingerprint"]:
            log.warning("%s is not the bank's training data (fingerprint differs): the "
                        "replayed letters may not be held out", spec)

    def strokes(self):
        return iter(self.strokes_)


def parse_operator(text: str, bank, letters, demo: int = 0) -> Operator:
    """``replay:SPEC`` (SPEC a data spec, default the bank's own)."""
    kind, _, rest = text.partition(":")
    if kind != "replay":
        raise ValueError(f"operator {text!r}: only replay:SPEC is available (the browser "
                         f"console will be another)")
    spec = rest or bank.data.get("spec")
    if not spec:
        raise ValueError("the bank does not say which data it was trained on: replay:SPEC")
    return ReplayOperator(bank, spec, letters, demo)


@dataclass
class RemoteConfig:
    session: str = "default"
    protocols: tuple = ("direct", "I", "II", "III")
    scenario: str | None = None  # the return link's model on receipt
    seed: int = 0
    speedup: float = 2.0
    ttl: float = 2.5
    tail_s: float = 4.0
    ready_timeout_s: float = 20.0
    keep_paths: bool = False


class RemoteNode:
    def __init__(self, node, bank, config: RemoteConfig):
        from ..net.scenarios import make_scenario

        self.node = node
        self.bank = bank
        self.cfg = config
        self.clock = node.clock
        self._back = None
        if config.scenario:
            _, self._back = make_scenario(config.scenario, seed=config.seed)
        self.delay = DelayLine(self._back)
        self.states: queue.SimpleQueue = queue.SimpleQueue()
        self.reports: dict[int, dict] = {}
        self._report_ready = threading.Condition()
        self.edge_alive = threading.Event()
        self.edge_lost = threading.Event()
        self.latest_state: Message | None = None
        self._state_delays: list = []
        self._acked: set[int] = set()
        self._ack_lock = threading.Lock()
        self._clock_seq = 0
        self._seq = 0
        self._stroke_n = 0
        self._stroke_t0 = (0, float("inf"))
        self.wire = WireLog()  # the session's clock is this node's: offset 0
        self._back_seqs: list[int] = []  # seq of every state and ack of the Edge, this letter
        self.slog = None  # the session log (.sessionlog.SessionLog), if one is written
        self.observer = None  # observer(stroke, t0, now, remote block, messages): the console
        self.priority = "unchanged"  # what run()'s thread got (teleseg.live.priority)
        s = config.session
        self.send = node.sender(keys.session_key(s, "cmd"))
        node.queryable(keys.session_key(s, "clock"), self._clock_reply)
        node.subscribe_messages(keys.session_key(s, "state"), self._on_state)
        node.subscribe_messages(keys.session_key(s, "ack"), self._on_ack)
        node.subscribe_json(keys.session_key(s, "report"), self._on_report, MAX_REPORT_BYTES)
        node.watch(keys.alive(s, "edge"), self._on_edge)
        node.token(keys.alive(s, "remote"))

    # ---------------------------------------------------------------- zenoh threads
    def _clock_reply(self) -> bytes:
        self._clock_seq += 1
        return Message("clock", self._clock_seq, self.clock.now()).to_bytes()

    def _on_state(self, msg: Message, t_recv: float) -> None:
        self.wire.add("in", "state", msg, t_recv)
        self._back_seqs.append(msg.seq)
        if msg.kind == "state":
            self.states.put((msg, t_recv))
            self.latest_state = msg

    def _on_ack(self, msg: Message, t_recv: float) -> None:
        self.wire.add("in", "ack", msg, t_recv)
        self._back_seqs.append(msg.seq)
        if msg.kind == "ack":
            with self._ack_lock:
                self._acked.update(msg.acked)

    def _on_report(self, rec: dict, t_recv: float) -> None:
        try:
            stroke = int(check_report(rec)["stroke"])
        except ValueError as exc:
            log.warning("refused a report: %s", exc)
            return
        with self._report_ready:
            self.reports[stroke] = rec
            self._report_ready.notify_all()
        if self.slog is not None:
            self.slog.report(rec)

    def _on_edge(self, key: str, alive: bool) -> None:
        if alive:
            self.edge_lost.clear()
            self.edge_alive.set()
        else:
            self.edge_alive.clear()
            self.edge_lost.set()
        log.info("the Edge's liveliness token %s", "appeared" if alive else "disappeared")

    # ---------------------------------------------------------------- one stroke
    def _wire(self, m: Message, stroke: int) -> Message:
        self._seq += 1
        return dataclasses.replace(m, seq=self._seq, stroke=stroke, session=self.cfg.session)

    def _send(self, m: Message) -> None:
        self.send(m)
        self.wire.add("out", "cmd", m, self.clock.now())

    def _ready(self, stroke: int, start, stop: threading.Event) -> bool:
        """Send ``start`` until the Edge reports it is ready at the stroke's start."""
        deadline = self.clock.now() + self.cfg.ready_timeout_s
        while not stop.is_set() and self.clock.now() < deadline:
            if not self.edge_alive.wait(timeout=0.5):
                continue
            self._send(self._wire(Message("start", 0, self.clock.now(), ttl=self.cfg.ttl,
                                          position=tuple(map(float, start)), stroke=stroke),
                                  stroke))
            for _ in range(25):
                st = self.latest_state
                if st is not None and st.stroke == stroke and st.phase == "ready":
                    return True
                if stop.wait(0.02):
                    return False
        return False

    def run_stroke(self, stroke_obj, protocol: str, stop: threading.Event) -> dict | None:
        """Draw one stroke with ``protocol``; its record (None: stopped before it began)."""
        from ..recognition import calibrated_rule

        cfg = self.cfg
        self._stroke_n += 1
        n = self._stroke_n
        kw = {"rule": calibrated_rule()} if protocol in ("II", "III") else {}
        if protocol == "oracle":
            kw["letter"] = stroke_obj.label
        remote = PROTOCOLS[protocol](self.bank, speedup=cfg.speedup, ttl=cfg.ttl,
                                     session=cfg.session, **kw)
        if not self._ready(n, stroke_obj.start, stop):
            log.warning("stroke %d: the Edge never got ready", n)
            return None
        dt = stroke_obj.dt
        pacer = Pacer(self.clock)
        t0 = self.clock.now() + 0.02
        pacer.start(0.0, origin=t0)
        if self._back is not None:  # every letter meets the link as a fresh session does
            self._back.reset()
        self.delay = DelayLine(self._back)
        self._stroke_t0 = (n, t0)
        self._back_seqs = []
        samples = iter(stroke_obj.samples())
        nxt = next(samples, None)
        end_s = k_end = None  # stroke time and loop count of the pen-up, once it came
        commands: dict[int, str] = {}
        self._state_delays = []
        beat_every = max(1, round(BEAT_S / dt))
        k = 0
        how = None

        def send(ms) -> None:
            for m in ms:
                w = self._wire(m, n)
                if m.is_command() or m.kind == "end":
                    commands[w.seq] = m.kind
                self._send(w)

        # the letter's samples at the io priority where permitted (teleseg.live.priority:
        # each send is part of the hop); what comes before and after (the block, the
        # report's evaluation: tens of milliseconds) at the helpers' (a thread at the normal
        # policy holding the GIL would keep the real-time ones of the process waiting)
        with raised("io") as self.priority:
            while not stop.is_set():
                first, msgs = [], []
                if nxt is not None:  # drawing: each sample when it is due
                    ts, p, v = nxt
                    lag = pacer.wait(ts)
                    if lag > BEHIND_S and self.priority.startswith("fifo"):
                        # this far behind the operator the machine cannot keep up: at
                        # a real-time priority the thread would starve it (.priority)
                        normal_thread()
                        self.priority = "normal (overloaded)"
                        log.warning("the Remote is %.2f s behind its operator: back at the "
                                    "normal priority", lag)
                    now = t0 + ts
                    # the sample itself (when the protocol streams it) goes out before
                    # the recognizer's update and the states' work; what it decides, after
                    first = remote.sample_first(now, p, v)
                    send(first)
                    self._drain_states(now, remote)
                    msgs = remote.sample_rest(now, p, v)
                    if self.slog is not None:
                        self.slog.posterior(n, protocol, remote, now, p)
                    nxt = next(samples, None)
                    if nxt is None:  # the last sample: the pen goes up with it
                        msgs = msgs + remote.on_end(now, p)
                        end_s, k_end = ts, k
                else:  # after the pen-up, ticks at the sample rate as the simulator's
                    s = end_s + (k - k_end) * dt
                    pacer.wait(s)
                    now = t0 + s
                    self._drain_states(now, remote)
                    if s >= end_s + dt - 1e-9:
                        msgs = remote.on_tick(now)
                if k % beat_every == 0:
                    msgs = msgs + [Message("beat", 0, now, ttl=cfg.ttl)]
                send(msgs)
                if self.observer is not None:
                    self.observer(n, t0, now, remote, first + msgs)
                if n in self.reports and nxt is None:  # the robot and the operator are done
                    how = "report"
                    break
                if self.edge_lost.is_set():
                    how = "the Edge was lost"
                    break
                if end_s is not None and now > t0 + end_s + cfg.tail_s + 2.5 + 3.0:
                    how = "no report from the Edge"
                    break
                k += 1
        end = self.clock.now() + 1.0  # acknowledgements still on their way
        while True:
            with self._ack_lock:
                unacked = sorted(s for s in commands if s not in self._acked)
            if not unacked or self.clock.now() > end or stop.wait(0.01):
                break
        if unacked:  # Zenoh drops what access control denies silently: say it here
            log.warning("stroke %d (%s, %s): %d command(s) never acknowledged by the Edge "
                        "(seq %s): lost, refused by the Edge, or dropped by the router's "
                        "access control", n, stroke_obj.label, protocol, len(unacked),
                        ", ".join(map(str, unacked[:12])) + (" ..." if len(unacked) > 12
                                                             else ""))
        rec = self.reports.get(n)
        inputs = stroke_inputs(cfg, n, protocol, stroke_obj, remote, t0, how, len(unacked),
                               pacer.missed, self._state_delays, seq_gaps(self._back_seqs),
                               rec is not None)
        if self.slog is not None:
            self.slog.stroke(inputs)
        if rec is None:
            log.warning("stroke %d (%s, %s): %s", n, stroke_obj.label, protocol, how)
        return stroke_record(rec, inputs)

    def _drain_states(self, now: float, remote) -> None:
        while True:
            try:
                msg, t_recv = self.states.get_nowait()
            except queue.Empty:
                break
            n, t0 = self._stroke_t0
            if msg.stroke == n and msg.send_time >= t0:  # this letter's, once it began
                self.delay.push(msg, msg.send_time, t_recv)
        for t_due, msg in self.delay.pop_due(now):
            self._state_delays.append(t_due - msg.send_time)
            remote.on_state(msg)

    def run(self, operator: Operator, stop: threading.Event, on_record=None) -> list[dict]:
        """Every stroke of ``operator`` with every protocol (letter by letter), on the calling
        thread at the helpers' priority (:mod:`.priority`), each letter's samples at the io
        priority."""
        # the process's threads hand the GIL on every 0.5 ms (Python: 5 ms), as the Edge's:
        # a sample due must not wait behind another session's evaluation
        sys.setswitchinterval(min(sys.getswitchinterval(), 5e-4))
        with raised("helper"):
            return self._run(operator, stop, on_record)

    def _run(self, operator: Operator, stop: threading.Event, on_record=None) -> list[dict]:
        out = []
        for st in operator.strokes():
            for proto in self.cfg.protocols:
                if stop.is_set():
                    return out
                rec = self.run_stroke(st, proto, stop)
                if rec is None:
                    continue
                out.append(rec)
                if on_record is not None:
                    on_record(rec)
                if self.edge_lost.is_set():
                    self.edge_alive.wait(timeout=self.cfg.ready_timeout_s)
        return out
