"""``teleseg edge``: the Edge node, the robot's side, on the wall clock.

One control loop (a :class:`~teleseg.sim.clock.Pacer` at the plant's rate, 250 Hz; deadlines
``start + k * period``, missed ones counted) runs everything that touches the robot, in this
order each tick:

1. the tick's time in the session's time base (:class:`~.clocksync.SessionClock`);
2. messages that came in (Zenoh callbacks only queue them) go through the forward link model
   (:class:`~teleseg.net.delayline.DelayLine`, keyed on their send time) and, once due, to the
   Edge block (``on_message`` at their due time, as the simulator delivers them);
3. ``Edge.step(now)``, the plant's step through its safety filter, ``Edge.observe``, and the
   session :class:`~teleseg.sim.teleop.Recorder`: the simulator's code, unchanged;
4. acknowledgements of accepted commands, and the robot's state at 60 Hz.

Synthesis runs on a worker thread (:class:`~.planner.ThreadPlanner`); the loop keeps following
or holding until the plan is in. Several Edge nodes of one process (``teleseg bench live``'s
hosts) share one loop, :func:`run_edges`: one thread ticks them all.

A letter (a *stroke*) goes: ``start`` (the Remote says where it begins) → ``homing`` (a
minimum-jerk move there, within the limits) → ``ready`` (at rest; reported in the state) →
``drawing`` (the protocol) → ``done`` or ``stopped``, and then the Edge publishes the stroke's
report (:mod:`.report`) and holds. The robot brakes to a stop (the plant's safety filter) when
the Remote's liveliness token goes, when the sample stream stays silent longer than the
deadman time, and when an autonomous plan outlives the time-to-live of everything the Remote
said (:class:`~teleseg.protocols.edge.Liveness`; the Remote sends a heartbeat).
"""

from __future__ import annotations

import logging
import math
import queue
import sys
import threading
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..net import keys
from ..net.delayline import DelayLine
from ..plants import make_plant
from ..plants.base import Setpoint
from ..plants.batch import step_plants
from ..plants.batch import warm as warm_kernel
from ..protocols.edge import Edge, Liveness
from ..protocols.messages import Message
from ..sim.clock import Pacer, WallClock
from ..sim.teleop import Recorder, setpoint_of
from ..synthesis._fast import warm as warm_synthesis
from .bankswitch import BankSwitch
from .clocksync import OffsetEstimator, SessionClock
from .guard import screen
from .planner import ThreadPlanner
from .priority import Overload, normal_thread, raise_thread, raised
from .report import encode_report, report_record
from .statewire import StateEncoder
from .wirelog import WireLog

__all__ = ["REPORTER", "EdgeConfig", "EdgeNode", "Reporter", "min_jerk", "run_edges", "tick_all",
           "wall_clock"]

log = logging.getLogger("teleseg.edge")

FORWARD_KINDS = ("sample", "segment", "letter", "revision", "end")
"""What goes through the forward link model and counts as a forward one-way delay (what the
simulator sends); start and beat are the live nodes' own and are not delayed."""


@dataclass
class EdgeConfig:
    session: str = "default"
    plant: str = "integrator"
    control_hz: float = 250.0
    state_hz: float = 60.0
    scenario: str | None = None  # link model on receipt (None: the real transport only)
    seed: int = 0
    deadman_s: float = 0.1
    settle_cm: float = 0.5
    tail_s: float = 4.0  # as SessionConfig: how long after the operator's end a letter may go
    stop_settle_s: float = 0.25  # a braked robot at rest this long ends the stroke
    max_stroke_s: float = 60.0
    probe_period_s: float = 0.25
    speedup_mode: str = "fixed"  # or "fit": the least speed-up that hides the measured delay


def min_jerk(p0, p1, limits, t: float):
    """Position, velocity and acceleration of a minimum-jerk move from ``p0`` to ``p1`` at
    time ``t``, and the move's duration: as short as half of ``limits`` (v_max, a_max) allow,
    at least 0.25 s (a straight line: inside the workspace box when both ends are)."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    d = float(np.linalg.norm(p1 - p0))
    T = max(0.25, 1.875 * d / (0.5 * limits.v_max), math.sqrt(5.7735 * d / (0.5 * limits.a_max)))
    tau = min(max(t / T, 0.0), 1.0)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    ds = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / T
    dds = (60 * tau - 180 * tau**2 + 120 * tau**3) / T**2
    u = p1 - p0
    return p0 + s * u, ds * u, dds * u, T


class EdgeNode:
    """The Edge process: Zenoh in and out, the control loop, the stroke's phases.

    ``node``: a :class:`~teleseg.net.zenoh_transport.Node` (its clock is this node's clock);
    ``bank``: the verified bank."""

    def __init__(self, node, bank, config: EdgeConfig):
        # Protocol I replays on the control thread: scipy.interpolate's import (a second)
        # now, not at the first replay
        from scipy.interpolate import CubicSpline  # noqa: F401

        from ..net.scenarios import make_scenario

        self.node = node
        self.bank = bank
        self.cfg = config
        self.local = node.clock
        self.plant = make_plant(config.plant, config.control_hz)
        warm_kernel(self.plant)  # the plants' compiled step (run_edges), before the loop
        warm_synthesis()  # and the synthesis' kernels, before the first plan
        self.limits = self.plant.limits
        self.planner, self.edge = self._edge_block(bank)
        self.estimator = OffsetEstimator()
        self.clock = SessionClock(self.local, self.estimator)
        self._fwd = None
        if config.scenario:
            self._fwd, _ = make_scenario(config.scenario, seed=config.seed)
        self.delay = DelayLine(self._fwd)
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.pacer = Pacer(self.local, tolerance=1.0 / config.control_hz)
        self._stop = threading.Event()
        self._seq = 0
        self.phase = "idle"
        self.stroke: int | None = None
        self.done_strokes: set[int] = set()
        self.remote_alive = False
        self.hold = self.plant.reset(np.zeros(bank.n_dims)).pos
        self.state = None
        self.progress = -np.inf
        self._home = None
        self._rec = None
        self._received: list = []
        self._seqs: list[int] = []  # seq of every message on the command key, this letter
        self.wire = WireLog()
        self.slog = None  # the session log (.sessionlog.SessionLog), if one is written
        self._delays: list = []
        self._stroke_missed0 = 0
        self._still_since = None
        self._braking = False
        self._acks: list[int] = []
        self._tick_s: list[float] = []  # wall time of each control tick's work, this letter
        self.reports = 0
        self._next_state = -math.inf
        self._now = None  # the tick under way (session time; None: not synchronised)
        self._after = None  # what the tick does after the plant's step
        self._ref = None  # the protocol block's reference of this tick, while drawing
        self._home_T = 0.0  # the homing move's duration
        self.priority = None  # what the control loop's thread got (teleseg.live.priority)
        s = config.session
        # the state stream never blocks the control loop: under congestion a state is dropped
        self.put_state = node.publisher(keys.session_key(s, "state"), latest_only=True)
        self._states = StateEncoder(s)
        self.send_ack = node.sender(keys.session_key(s, "ack"))
        self.put_report = node.publisher(keys.session_key(s, "report"))
        node.subscribe_messages(keys.session_key(s, "cmd"), self._on_wire)
        node.watch(keys.alive(s, "remote"), self._on_remote)
        node.token(keys.alive(s, "edge"))
        self.banks = BankSwitch(node, s, bank.content_hash)  # a new bank, between letters

    # ---------------------------------------------------------------- zenoh threads
    def _on_wire(self, msg: Message, t_recv: float) -> None:
        self.inbox.put(("msg", msg, t_recv))

    def _on_remote(self, key: str, alive: bool) -> None:
        self.inbox.put(("remote", alive, self.local.now()))

    def _probe_clock(self) -> None:
        """NTP-style probes of the Remote's clock: fast at first, then every probe period."""
        raise_thread("helper")
        key = keys.session_key(self.cfg.session, "clock")
        n = 0
        while not self._stop.is_set():
            t1 = self.local.now()
            try:
                replies = self.node.get(key, timeout=0.5)
            except Exception:  # the router is away: try again
                replies = []
            t4 = self.local.now()
            for blob in replies[:1]:
                try:
                    m = Message.from_bytes(blob)
                    if m.kind == "clock":
                        self.estimator.add(t1, m.send_time, t4)
                        n += 1
                except ValueError as exc:
                    log.warning("refused a clock reply: %s", exc)
            self._stop.wait(0.02 if n < 8 else self.cfg.probe_period_s)

    # ---------------------------------------------------------------- control loop
    def run(self, stop: threading.Event | None = None) -> None:
        """Run until ``stop`` (or :meth:`close`) is set."""
        run_edges([self], stop)

    def tick(self, s: float) -> None:
        """One control tick at schedule time ``s`` (this node's clock): the tick's work
        (timed), then the robot's state when it is due (60 Hz)."""
        t_work = time.perf_counter()
        self._tick(s)
        self._tick_s.append(time.perf_counter() - t_work)
        self._state_due(s)

    def _state_due(self, s: float) -> None:
        if s >= self._next_state:
            self._publish_state()
            self._next_state += 1.0 / self.cfg.state_hz
            if self._next_state <= s:  # a stalled loop: the next slot, not a burst of states
                self._next_state = s + 1.0 / self.cfg.state_hz

    def close(self) -> None:
        self._stop.set()

    def _tick(self, s_local: float) -> None:
        self._tick_end(self.plant.step(self._tick_begin(s_local)))

    def _tick_begin(self, s_local: float) -> Setpoint | None:
        """The tick up to the plant's step: messages in, the phase's work; returns what the
        plant is to track (None: brake and hold). :meth:`_tick_end` takes the plant's new
        state and does the rest; :func:`run_edges` steps the plants of all its nodes
        between the two, at once."""
        synced = self.estimator.ready
        now = self.clock.at(s_local) if synced else None
        self._now = now
        self._after = None
        self._drain(s_local, now)
        if now is None:
            return None
        for t_due, msg in self.delay.pop_due(now):
            self._deliver(t_due, msg)
        if self.phase == "homing":
            return self._homing_begin(now)
        if self.phase in ("ready", "drawing"):
            return self._drawing_begin(now)
        self._after = self._idle_end  # idle, done, stopped: brake and hold
        return None

    def _tick_end(self, state) -> None:
        self.state = state
        now = self._now
        if now is None:
            return
        if self._after is not None:
            self._after(now)
        acks = self._acks + self.edge.drain_acks()
        self._acks = []
        if acks:
            self._out("ack", self.send_ack, self._msg("ack", now, acked=tuple(acks)))

    def _idle_end(self, now: float) -> None:
        new = self.banks.take()
        if new is not None:
            self._use_bank(new)

    def _drain(self, s_local, now) -> None:
        while True:
            try:
                what, a, t = self.inbox.get_nowait()
            except queue.Empty:
                return
            if what == "remote":
                self._remote_changed(a, now)
                continue
            msg = a
            self._seqs.append(msg.seq)
            if now is None:  # not synchronised yet: nothing can be timed; refuse
                log.info("dropped %s %d: no clock estimate yet (the Remote repeats it)",
                         msg.kind, msg.seq)
                continue
            t_recv = min(t + self.estimator.offset, now)  # receipt, in the session's time
            why = screen(msg, t_recv, self.estimator.error, self.bank.n_dims)
            if why is not None:  # what the schema cannot know (teleseg.live.guard)
                self.node.refuse(keys.session_key(self.cfg.session, "cmd"), why)
                continue
            if self.estimator.ready:
                self.wire.add("in", "cmd", msg, t, self.estimator.offset, self.estimator.error)
            if msg.kind == "start":
                self._start(msg, now)
            elif msg.kind in FORWARD_KINDS:
                self._received.append((msg.kind, msg.seq, msg.send_time, t,
                                       self.estimator.offset, self.estimator.error))
                self.delay.push(msg, msg.send_time, t_recv)
            elif msg.kind == "beat":
                if msg.stroke == self.stroke and self.phase in ("ready", "drawing"):
                    self.edge.on_message(t_recv, msg)
            else:
                log.warning("ignored a %s message on the command key", msg.kind)

    def _remote_changed(self, alive: bool, now) -> None:
        self.remote_alive = alive
        log.info("the Remote's liveliness token %s", "appeared" if alive else "disappeared")
        if alive:
            # a Remote (back) on the session may number its letters afresh; it never starts
            # a letter again that it has seen through
            self.done_strokes.clear()
            return
        if now is None:
            return
        if self.phase == "drawing" or self.phase == "ready":
            self.edge.stop(now, "the Remote's liveliness token disappeared")
        elif self.phase == "homing":
            self._finish(now, "stopped", "the Remote's liveliness token disappeared")

    def _deliver(self, t_due: float, msg: Message) -> None:
        if msg.stroke == self.stroke and self.phase == "done" and msg.kind == "end" \
                and not msg.expired(t_due):
            self._acks.append(msg.seq)  # the letter is done already: its end changes nothing
            return
        if msg.stroke != self.stroke or self.phase not in ("ready", "drawing"):
            return  # another letter's, or no letter under way: never executed
        self._delays.append(t_due - msg.send_time)
        refused, shrunk = len(self.edge.stats.refusals), len(self.edge.stats.shrunk)
        self.edge.on_message(t_due, msg)
        for _, _, why in self.edge.stats.refusals[refused:]:  # a placement the Edge refused
            self.node.refuse(keys.session_key(self.cfg.session, "cmd"), why)
        for _, seq, note in self.edge.stats.shrunk[shrunk:]:
            log.info("command %d: %s", seq, note)
        if self.phase == "ready":
            self.phase = "drawing"

    # ---------------------------------------------------------------- strokes
    def _start(self, msg: Message, now: float) -> None:
        if msg.stroke == self.stroke and self.phase in ("homing", "ready", "drawing"):
            return  # a repeated start
        if msg.stroke in self.done_strokes:
            return
        if msg.expired(now):  # a start re-sent late (a replay after a restart): never moves
            log.warning("refused stroke %d: its start is stale (%.1f s old, ttl %.1f s)",
                        msg.stroke, msg.age(now), msg.ttl)
            return
        if self.phase in ("ready", "drawing", "homing"):
            self._finish(now, "superseded", f"stroke {msg.stroke} started")
        target = np.asarray(msg.position, float)
        lo, hi = self.limits.lo, self.limits.hi
        if not np.all((target >= lo) & (target <= hi)):
            log.warning("refused stroke %d: its start %s is outside the workspace",
                        msg.stroke, target.tolist())
            return
        self.stroke = msg.stroke
        st = self.state
        here = st.pos if st is not None else self.hold
        self._home = (np.asarray(here, float).copy(), target, now)
        self._braking = True  # a robot still moving first brakes; the move starts at rest
        self.phase = "homing"
        self._stroke_missed0 = self.pacer.missed
        log.info("stroke %d: homing to %s", msg.stroke, np.round(target, 2).tolist())

    def _homing_begin(self, now: float) -> Setpoint | None:
        p0, p1, t0 = self._home
        st = self.state
        if self._braking:
            if st is not None and np.linalg.norm(st.vel) > 0.05:
                return None
            self._braking = False
            p0 = st.pos.copy() if st is not None else p0
            self._home = (p0, p1, now)
            t0 = now
        pos, vel, acc, T = min_jerk(p0, p1, self.limits, now - t0)
        self._home_T = T
        self._after = self._homing_end
        return Setpoint(pos, vel, acc)

    def _homing_end(self, now: float) -> None:
        _, p1, t0 = self._home
        T = self._home_T
        if now - t0 >= T and np.linalg.norm(self.state.pos - p1) < 0.02 \
                and np.linalg.norm(self.state.vel) < 0.05:
            self.edge.reset(p1)
            self.edge.observe(now, self.state.pos, self.state.vel)
            self._rec = Recorder(None, self.cfg.settle_cm)
            self._received, self._delays, self._tick_s, self._seqs = [], [], [], []
            self._stroke_missed0 = self.pacer.missed  # the letter's deadlines: from ready
            if self._fwd is not None:  # every letter meets the link as a fresh session does
                self._fwd.reset()
                self.delay = DelayLine(self._fwd)
            self.phase = "ready"
            log.info("stroke %d: ready", self.stroke)
        elif now - t0 > T + 2.0:
            self._finish(now, "stopped", "the robot did not settle at the stroke's start")

    def _drawing_begin(self, now: float) -> Setpoint | None:
        self._ref = r = self.edge.step(now)
        self._after = self._drawing_end
        return setpoint_of(r)

    def _drawing_end(self, now: float) -> None:
        edge, r, st = self.edge, self._ref, self.state
        edge.observe(now, st.pos, st.vel)
        self.progress = r.progress
        self._rec.record(now, r, st, edge)
        end = edge.end_t_op
        if self._rec.finished(now):
            self._finish(now, "done", "finished")
        elif end is not None and now > end + self.cfg.tail_s + 2.5:
            self._finish(now, "done", "the letter's time ran out")
        elif edge.stopped is not None:
            if np.linalg.norm(st.vel) > 1e-3:
                self._still_since = None
            elif self._still_since is None:
                self._still_since = now
            elif now - self._still_since >= self.cfg.stop_settle_s:
                self._finish(now, "stopped", edge.stopped)
        elif now - self._home[2] > self.cfg.max_stroke_s:
            self._finish(now, "stopped", "the letter took too long")

    def _finish(self, now: float, how: str, why: str) -> None:
        stroke = self.stroke
        if self._rec is not None and self.phase in ("ready", "drawing"):
            # the report's fields now; its encoding (about 10 ms for a letter's 250 Hz
            # trace) and put on the process's reporter thread, not in the control loop
            REPORTER.submit(self._send_report, report_record(self, how, why), self.slog)
        log.info("stroke %s: %s (%s); %d control deadline(s) missed in it", stroke, how, why,
                 self.pacer.missed - self._stroke_missed0)
        self.done_strokes.add(stroke)
        self.phase = "done" if how == "done" else "stopped"
        self._rec = None
        self._still_since = None
        self.hold = self.state.pos if self.state is not None else self.hold

    def _send_report(self, rec: dict, slog) -> None:
        rep = encode_report(rec)
        self.put_report(rep)
        if slog is not None:
            slog.report(rep)
        self.reports += 1

    def _edge_block(self, bank) -> tuple[ThreadPlanner, Edge]:
        """The Edge block for ``bank`` with this node's settings, and its planner thread (at
        the start and after every bank switch: the same settings both times)."""
        planner = ThreadPlanner(bank, self.limits.motion)
        return planner, Edge(bank, self.limits.motion, liveness=Liveness(self.cfg.deadman_s),
                             planner=planner, speedup_mode=self.cfg.speedup_mode,
                             workspace=self.limits.workspace)

    def _use_bank(self, bank) -> None:
        """Between letters: ``bank`` (fetched by its hash and verified) from now on."""
        self.planner.close()
        self.bank = bank
        self.planner, self.edge = self._edge_block(bank)
        log.info("now using bank %s (%d labels)", bank.content_hash[:16], len(bank.labels))

    # ---------------------------------------------------------------- out
    def _msg(self, kind: str, now: float, **kw) -> Message:
        self._seq += 1
        return Message(kind, self._seq, float(now), session=self.cfg.session, **kw)

    def _out(self, stream: str, send, msg: Message) -> None:
        send(msg)
        est = self.estimator
        self.wire.add("out", stream, msg, self.local.now(), est.offset, est.error)

    def _publish_state(self) -> None:
        if not self.estimator.ready or self.state is None:
            return
        st = self.state
        p = self.progress if self.phase in ("ready", "drawing") else 0.0
        self._seq += 1
        now, t_op = self.clock.now(), float(max(p, 0.0))
        # the bytes the schema writes, from a template (.statewire): no Message per state
        blob = self._states.encode(self._seq, now, t_op, st.pos, st.vel, self.stroke,
                                   self.phase)
        self.put_state(blob)
        est = self.estimator
        sent = (self._states.message(self._seq, now, t_op, st.pos, st.vel, self.stroke,
                                     self.phase) if self.wire.sink is not None
                else _Sent("state", self._seq, float(now)))  # (a session log has it whole)
        self.wire.add("out", "state", sent, self.local.now(), est.offset, est.error)


class Reporter:
    """One thread per process that runs what the control loop hands it (the reports), in
    order; started at the first job. :meth:`flush` waits until every job handed in so far is
    done."""

    def __init__(self):
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._thread = None
        self._pending = 0
        self._idle = threading.Condition(self._lock)

    def submit(self, fn, *args) -> None:
        with self._lock:
            self._pending += 1
            if self._thread is None or not self._thread.is_alive():
                self._thread = threading.Thread(target=self._run, name="reporter",
                                                daemon=True)
                self._thread.start()
        self._q.put((fn, args))

    def _run(self) -> None:
        raise_thread("helper")  # not the control loop's priority, which it may inherit
        while True:
            fn, args = self._q.get()
            try:
                fn(*args)
            except Exception:  # a failed put must not end the thread
                log.exception("sending a report failed")
            finally:
                with self._lock:
                    self._pending -= 1
                    self._idle.notify_all()

    def flush(self, timeout: float = 5.0) -> bool:
        """Wait (at most ``timeout`` s) until every job so far has run; whether they have."""
        with self._lock:
            return self._idle.wait_for(lambda: self._pending == 0, timeout)


REPORTER = Reporter()
"""The process's reporter thread (every Edge node of the process hands its reports to it)."""


class _Sent(NamedTuple):
    """What the wire log keeps of a message sent (when no session log wants it whole)."""

    kind: str
    seq: int
    send_time: float


def run_edges(nodes: list[EdgeNode], stop: threading.Event | None = None) -> None:
    """The control loop of the Edge nodes of one process, until ``stop`` is set (default: the
    first node's; every node's :meth:`~EdgeNode.close` sets the one they share then).

    One :class:`~teleseg.sim.clock.Pacer` on the nodes' common clock, at their common control
    period (deadlines ``start + k * period``, missed ones counted for all), ticks every node in
    turn: one thread wakes up per period for all of them, not one per session, and their
    states go out on different ticks (node ``i``'s ``i`` periods later). Each node keeps its
    clock prober and its planner thread."""
    if not nodes:
        raise ValueError("run_edges: no Edge node")
    local, period = nodes[0].local, nodes[0].plant.dt
    for n in nodes[1:]:
        if n.local is not local or n.plant.dt != period:
            raise ValueError("run_edges: the nodes of one loop share a clock and a control "
                             "period")
    stop = nodes[0]._stop if stop is None else stop
    for n in nodes:
        n._stop = stop
    sys.setswitchinterval(5e-4)  # the planner thread must not hold the loop for 5 ms
    probers = [threading.Thread(target=n._probe_clock, name="clock", daemon=True)
               for n in nodes]
    for t in probers:
        t.start()
    try:
        # the loop's thread at a real-time priority where permitted (teleseg.live.priority): a
        # tick must not wait behind the machine's other work
        with raised("control") as got:
            _control_loop(nodes, local, period, stop, got)
    finally:  # (the thread at its own priority again)
        stop.set()
        REPORTER.flush(timeout=5.0)  # the reports of letters that ended: sent
        for n in nodes:
            n.planner.close()
        for t in probers:
            t.join(timeout=2.0)


def _control_loop(nodes: list[EdgeNode], local, period: float, stop: threading.Event,
                  got: str) -> None:
    """:func:`run_edges`' ticks until ``stop``, on a thread at the priority ``got``
    (:func:`teleseg.live.priority.raise_thread`); it gives a real-time one up when the loop
    cannot keep up."""
    for n in nodes:
        n.priority = got
    pacer = Pacer(local, tolerance=period)
    for n in nodes:
        n.pacer = pacer
    pacer.start(local.now())
    for i, n in enumerate(nodes):
        n._next_state = pacer.s0 + (i % max(1, round(1.0 / (n.cfg.state_hz * period)))) \
            * period
    missed, logged = 0, -math.inf
    overload = Overload(pacer.s0, 1.0 / period)
    for _, s in pacer.ticks(period, stop=stop.is_set):
        tick_all(nodes, s)
        if pacer.missed != missed and s - logged >= 1.0:  # at most once a second
            log.warning("%d control deadline(s) missed (%d in all; worst lateness "
                        "%.1f ms)", pacer.missed - missed, pacer.missed,
                        1e3 * pacer.worst_lateness)
            missed, logged = pacer.missed, s
        if overload.update(s, pacer.missed) and got.startswith("fifo"):
            # most of a second's deadlines missed: this loop cannot keep up, and at a
            # real-time priority it would starve the machine (teleseg.live.priority)
            normal_thread()
            got = "normal (overloaded)"
            for n in nodes:
                n.priority = got
            log.warning("the control loop cannot keep up (%d of %d deadlines missed in a "
                        "second): back at the normal priority", overload.last,
                        round(1.0 / period))


def tick_all(nodes: list[EdgeNode], s: float) -> None:
    """One control tick of every node at schedule time ``s``: each node's work up to its
    plant's step, then every plant's step at once (:func:`teleseg.plants.batch.step_plants`:
    the double integrators in one compiled call, other plants one by one), then each node's
    rest and its state when due. The same as ``for n in nodes: n.tick(s)`` (a node's own
    order is kept; nodes do not share state); each node's tick time counts its share of the
    plants' step."""
    perf = time.perf_counter
    refs, took = [], []
    for n in nodes:
        t = perf()
        refs.append(n._tick_begin(s))
        took.append(perf() - t)
    t = perf()
    states = step_plants([n.plant for n in nodes], refs)
    share = (perf() - t) / len(nodes)
    for n, st, dt in zip(nodes, states, took, strict=True):
        t = perf()
        n._tick_end(st)
        n._tick_s.append(dt + share + perf() - t)
        n._state_due(s)


def wall_clock(offset: float = 0.0):
    """This node's clock: the machine's monotonic clock (shared by the processes of one
    machine, so tests can tell true delays), skewed by ``offset`` (tests inject +-5 s)."""
    from ..sim.clock import OffsetClock

    base = WallClock(origin=0.0)
    return OffsetClock(base, offset) if offset else base


