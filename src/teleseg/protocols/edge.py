"""The Edge's side of every protocol: messages in, a reference for the robot's controller out.

The Edge is a block with two inputs (``on_message(now, msg)``, ``observe(now, pos, vel)``:
the plant's actual state) and one output (``reference(now)``: position, velocity and
acceleration for the controller, and the robot's *progress*, the operator time it has
reached in the letter). It knows neither the clock nor the transport.

At any time the Edge does one of three things:

``follow``  track the operator's samples as they arrive (direct teleoperation; with an
            optional jitter buffer that plays them out at a steady delay);
``plan``    execute a motion it synthesized (LQT from the shared HSMM, Protocols II/III) or
            replayed (stored segment, Protocol I) from the robot's actual state, at speed-up;
``hold``    stay where it is: a plan ended and the samples have not caught up (Protocol I's
            *wait*), or nothing has arrived yet.

Commands that are older than their time-to-live, duplicated or out of order (by sequence
number) are dropped and counted, never executed late. A revision re-plans from the robot's
actual state, so the corrected motion starts where the robot is, with its velocity.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..synthesis.replay import replay_segment
from ..synthesis.retime import synthesize_fast
from ..synthesis.trajectory import Limits, Trajectory
from .messages import Message
from .timeline import alpha_at, state_end_steps


@dataclass(frozen=True)
class Reference:
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    progress: float
    """Operator time (s) the robot has reached in the letter."""
    mode: str


@dataclass
class Plan:
    """A motion the Edge executes on its own, in its own time."""

    traj: Trajectory
    t_start: float
    progress0: float
    rate: float  # operator seconds per Edge second (the speed-up actually used)
    kind: str  # "letter", "segment" or "replay"
    letter: str
    progress_end: float
    final: bool = False  # it ends the letter (a letter plan, or the last replayed segment)

    @property
    def t_end(self) -> float:
        return self.t_start + self.traj.duration

    def at(self, now: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        tr = self.traj
        u = min(max((now - self.t_start) / tr.dt, 0.0), tr.n_steps)
        j = min(int(u), tr.n_steps - 1) if tr.n_steps else 0
        w = u - j
        if tr.n_steps == 0:
            return tr.positions[0], tr.velocities[0], np.zeros_like(tr.positions[0]), \
                self.progress0
        pos = (1 - w) * tr.positions[j] + w * tr.positions[j + 1]
        vel = (1 - w) * tr.velocities[j] + w * tr.velocities[j + 1]
        acc = tr.controls[j]
        progress = self.progress0 + (self.progress_end - self.progress0) * u / tr.n_steps
        return pos, vel, acc, progress


@dataclass
class EdgeStats:
    received: int = 0
    expired: int = 0
    duplicate: int = 0
    stale: int = 0
    plans: int = 0
    revisions: int = 0
    speedups: list = field(default_factory=list)


class Edge:
    """One Edge for every protocol (the messages say what to do).

    Parameters
    ----------
    bank : the shared model bank
    limits : the robot's velocity and acceleration bounds (the plant enforces them too)
    jitter_buffer : seconds of extra play-out delay for followed samples (0: follow the
        newest sample at once)
    """

    def __init__(self, bank, limits: Limits | None = None, jitter_buffer: float = 0.0):
        self.bank = bank
        self.limits = limits
        self.jitter_buffer = float(jitter_buffer)
        self.reset(np.zeros(bank.n_dims))

    def reset(self, position) -> None:
        d = self.bank.n_dims
        self.pos = np.asarray(position, float).copy()
        self.vel = np.zeros(d)
        self.samples: list[tuple[float, np.ndarray, np.ndarray]] = []
        self._min_delay = np.inf
        self.plan: Plan | None = None
        self.pending: Message | None = None  # a Protocol I segment waiting for its start
        self.progress = -np.inf
        self.letter_done = False
        self.end_t_op: float | None = None
        self.finish_time: float | None = None
        self._last_cmd_seq = -1
        self._last_sample_seq = -1
        self._hold = (self.pos.copy(), self.vel.copy())
        self._follow = None  # (time it became the target, position, velocity)
        self.stats = EdgeStats()
        self.committed_letter: str | None = None

    # ---------------------------------------------------------------- inputs
    def observe(self, now: float, position, velocity) -> None:
        self.pos = np.asarray(position, float)
        self.vel = np.asarray(velocity, float)

    def on_message(self, now: float, msg: Message) -> None:
        self.stats.received += 1
        if msg.expired(now):
            self.stats.expired += 1
            return
        if msg.kind == "sample":
            if msg.seq <= self._last_sample_seq:
                self.stats.duplicate += 1
                return
            self._last_sample_seq = msg.seq
            self._min_delay = min(self._min_delay, now - msg.t_op)
            if self.samples and msg.t_op <= self.samples[-1][0]:
                self.stats.stale += 1
                return
            self.samples.append((msg.t_op, np.array(msg.position), np.array(msg.velocity)))
            return
        if msg.kind == "end":
            self.end_t_op = msg.t_op
            return
        if msg.seq <= self._last_cmd_seq:
            self.stats.duplicate += 1
            return
        self._last_cmd_seq = msg.seq
        if msg.kind == "segment" and msg.waypoints is not None:
            self.pending = msg  # replayed when the robot reaches the segment's start
            return
        if msg.kind == "revision":
            self.stats.revisions += 1
            self.letter_done = False
        if self.letter_done and msg.kind != "revision":
            return
        self._start_plan(now, msg)

    # ---------------------------------------------------------------- planning
    def _start_plan(self, now: float, msg: Message) -> None:
        bank = self.bank
        params = bank.letter_hsmm(msg.letter)
        start = self.current_progress(now)
        if not np.isfinite(start):
            start = msg.entries[0] if msg.entries else 0.0
        alpha = alpha_at(params, msg.entries, start, bank.dt)
        n_steps = None
        if msg.kind == "segment":
            n_steps = state_end_steps(params, alpha, int(msg.segment))
            if n_steps < 1:
                return
        x0 = np.concatenate([self.pos, self.vel])
        traj = synthesize_fast(params, alpha, x0, bank.dt, speedup=msg.speedup,
                               limits=self.limits, n_steps=n_steps, kinds=bank.kinds,
                               on_infeasible="fastest")
        nominal = traj.n_steps * traj.speedup * bank.dt
        kind = "letter" if msg.kind in ("letter", "revision") else "segment"
        self.plan = Plan(traj, now, start, traj.speedup, kind, msg.letter, start + nominal,
                         final=kind == "letter")
        if kind == "letter":
            self.committed_letter = msg.letter
        self.stats.plans += 1
        self.stats.speedups.append(traj.speedup)

    def _start_replay(self, now: float, msg: Message) -> None:
        seg = self.bank.segments[msg.letter]
        i = int(msg.segment)
        traj = replay_segment(seg, i, self.pos, speedup=msg.speedup, limits=self.limits,
                              on_infeasible="fastest")
        nominal = float(seg.durations[i]) * self.bank.dt
        start = msg.t_op
        self.plan = Plan(traj, now, start, traj.speedup, "replay", msg.letter, start + nominal,
                         final=i == seg.n_segments - 1)
        self.stats.plans += 1
        self.stats.speedups.append(traj.speedup)

    # ---------------------------------------------------------------- output
    def current_progress(self, now: float) -> float:
        if self.plan is not None:
            return self.plan.at(now)[3]
        return self.progress

    def _playout(self, now: float):
        """The followed sample for ``now``: the newest one, or with a jitter buffer the one
        due ``min_delay + jitter_buffer`` ago (interpolated)."""
        if not self.samples:
            return None
        if self.jitter_buffer <= 0:
            return self.samples[-1]
        due = now - self._min_delay - self.jitter_buffer
        ts = [s[0] for s in self.samples]
        j = int(np.searchsorted(ts, due, side="right")) - 1
        if j < 0:
            return None
        if j + 1 < len(ts):
            a, b = self.samples[j], self.samples[j + 1]
            w = (due - a[0]) / (b[0] - a[0])
            return (due, (1 - w) * a[1] + w * b[1], (1 - w) * a[2] + w * b[2])
        return self.samples[j]

    def reference(self, now: float) -> Reference:
        zero = np.zeros(self.bank.n_dims)
        if self.plan is not None:
            pos, vel, acc, prog = self.plan.at(now)
            if now >= self.plan.t_end:
                self.progress = self.plan.progress_end
                if self.plan.final:
                    self.letter_done = True
                    if self.finish_time is None:
                        self.finish_time = self.plan.t_end
                self._hold = (self.plan.traj.positions[-1], zero)
                self._follow = None
                self.plan = None
                return Reference(self._hold[0], zero, zero, self.progress, "hold")
            return Reference(pos, vel, acc, prog, "plan")
        if self.letter_done:
            return Reference(self._hold[0], zero, zero, self.progress, "hold")
        if self.pending is not None and self.progress >= self.pending.t_op - 1e-9:
            msg, self.pending = self.pending, None
            self._start_replay(now, msg)
            return self.reference(now)
        s = self._playout(now)
        if s is not None and s[0] > self.progress:
            self.progress = s[0]
            self._follow = (now, s[1], s[2])
            if self.end_t_op is not None and s[0] >= self.end_t_op - 1e-9 \
                    and self.finish_time is None:
                self.finish_time = now
        if self._follow is not None:
            # between samples, dead-reckon the last one for at most one sample period
            t0, p, v = self._follow
            dt = min(now - t0, self.bank.dt)
            if self.end_t_op is not None and self.progress >= self.end_t_op - 1e-9:
                v = zero
            self._hold = (p + v * dt, zero)
            return Reference(p + v * dt, v, zero, self.progress, "follow")
        return Reference(self._hold[0], zero, zero, self.progress, "hold")
