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

import bisect
from dataclasses import dataclass, field

import numpy as np

from ..synthesis.replay import replay_segment
from ..synthesis.retime import synthesize_fast
from ..synthesis.trajectory import Limits, Trajectory
from .messages import Message
from .timeline import alpha_at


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
    """A motion the Edge executes on its own, in its own time.

    ``limit`` is the progress (operator time) up to which the Edge may execute it: a
    Protocol III plan covers the rest of the letter, but only the segments the Remote has
    released; at the limit the Edge waits until the limit moves on.
    """

    traj: Trajectory
    t_start: float
    progress0: float
    progress_end: float
    kind: str  # "letter" or "replay"
    letter: str
    final: bool = False  # reaching its end finishes the letter
    limit: float = np.inf

    def progress_of(self, u: float) -> float:
        n = max(self.traj.n_steps, 1)
        return self.progress0 + (self.progress_end - self.progress0) * u / n

    def u_of(self, progress: float) -> float:
        if not np.isfinite(progress):
            return float(self.traj.n_steps)
        span = self.progress_end - self.progress0
        u = (progress - self.progress0) / span * self.traj.n_steps if span > 0 else 0.0
        return float(min(max(u, 0.0), self.traj.n_steps))

    def state_limit(self, last_state: int) -> float:
        """Progress at the end of the reference's ``last_state`` (inf: the whole plan)."""
        st = self.traj.states
        if last_state >= st.max():
            return np.inf
        j = int(np.searchsorted(st, last_state, side="right"))  # first sample past it
        return self.progress_of(j)

    def sample(self, u: float):
        tr = self.traj
        if tr.n_steps == 0:
            z = np.zeros_like(tr.positions[0])
            return tr.positions[0], z, z
        j = min(int(u), tr.n_steps - 1)
        w = u - j
        pos = (1 - w) * tr.positions[j] + w * tr.positions[j + 1]
        vel = (1 - w) * tr.velocities[j] + w * tr.velocities[j + 1]
        return pos, vel, tr.controls[j]

    def nearest_u(self, position, u_guess: float, back: float = 40, ahead: float = 8) -> float:
        """Where on the plan the robot actually is: the nearest sample near ``u_guess``."""
        lo = int(max(u_guess - back, 0))
        hi = int(min(u_guess + ahead, self.traj.n_steps)) + 1
        d = np.linalg.norm(self.traj.positions[lo:hi] - position, axis=-1)
        return float(lo + int(d.argmin()))


@dataclass
class EdgeStats:
    received: int = 0
    expired: int = 0
    duplicate: int = 0
    stale: int = 0
    plans: int = 0
    revisions: int = 0
    rejected: int = 0  # commands naming a letter or segment the bank does not have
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
        self._sample_t: list[float] = []  # their operator times, for bisection
        self._min_delay = np.inf
        self.plan: Plan | None = None
        self._paused = False
        self.pending: list[Message] = []  # Protocol I segments waiting for their start
        self.progress = -np.inf
        self.letter_done = False
        self.end_t_op: float | None = None
        self.finish_time: float | None = None
        self._last_cmd_seq = -1
        self._last_sample_seq = -1
        self._hold = (self.pos.copy(), self.vel.copy())
        self._follow = None  # (time it became the target, position, velocity)
        self.stats = EdgeStats()
        self.committed_letter: str | None = None  # the letter being finished now
        self.executed: list[str] = []  # the letter of every autonomous motion it started
        self.executed_at: list[float] = []  # and when it started it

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
                self.stats.stale += 1  # out of order: older than what was followed
                return
            self.samples.append((msg.t_op, np.array(msg.position), np.array(msg.velocity)))
            self._sample_t.append(msg.t_op)
            return
        if msg.kind == "end":
            self.end_t_op = msg.t_op
            last = self.samples[-1][0] if self.samples else -np.inf
            if msg.position is not None and msg.t_op > last:
                # the pen-up pose is the letter's last sample: followed like one, so a
                # letter whose last samples were lost still ends where the operator's did
                zero = np.zeros(len(msg.position))
                self.samples.append((msg.t_op, np.array(msg.position), zero))
                self._sample_t.append(msg.t_op)
            return
        if msg.seq <= self._last_cmd_seq:
            self.stats.duplicate += 1
            return
        self._last_cmd_seq = msg.seq
        if not self._valid(msg):
            self.stats.rejected += 1  # never guess what an unknown command meant
            return
        if msg.kind == "segment" and msg.waypoints is not None:
            self.pending.append(msg)  # replayed when the robot reaches the segment's start
            return
        if msg.kind == "revision":
            self.stats.revisions += 1
            self.letter_done = False
            self.finish_time = None  # the letter is not done until the corrected plan is
        if self.letter_done and msg.kind != "revision":
            return
        self._command(now, msg)

    def _valid(self, msg: Message) -> bool:
        if msg.letter not in self.bank.labels:
            return False
        if msg.segment is None:
            return True
        n = (self.bank.segments[msg.letter].n_segments if msg.waypoints is not None
             else self.bank.n_states)
        return 0 <= msg.segment < n

    # ---------------------------------------------------------------- planning
    def _command(self, now: float, msg: Message) -> None:
        plan = self.plan
        same = plan is not None and plan.kind == "letter" and plan.letter == msg.letter
        if msg.kind == "revision" or not same:
            self._start_plan(now, msg)
            return
        # the same letter: move the limit on, re-planning only if the robot waited at it
        if msg.kind == "letter":
            if not plan.final:
                plan.final = True
                self.committed_letter = msg.letter
            limit = np.inf
        else:
            limit = plan.state_limit(int(msg.segment))
        if limit <= plan.limit:
            return
        if self._paused:
            self._start_plan(now, msg, record=False)
        else:
            plan.limit = limit

    def _start_plan(self, now: float, msg: Message, record: bool = True) -> None:
        bank = self.bank
        params = bank.letter_hsmm(msg.letter)
        start = self.actual_progress(now)
        if not np.isfinite(start):
            start = msg.entries[0] if msg.entries else 0.0
        alpha = alpha_at(params, msg.entries, start, bank.dt)
        x0 = np.concatenate([self.pos, self.vel])
        traj = synthesize_fast(params, alpha, x0, bank.dt, speedup=msg.speedup,
                               limits=self.limits, kinds=bank.kinds, on_infeasible="fastest")
        nominal = traj.n_steps * traj.speedup * bank.dt
        final = msg.kind in ("letter", "revision")
        plan = Plan(traj, now, start, start + nominal, "letter", msg.letter, final=final)
        plan.limit = np.inf if final else plan.state_limit(int(msg.segment))
        if final and record:
            self.committed_letter = msg.letter
        self._begin(now, plan)

    def _start_replay(self, now: float, msg: Message) -> None:
        seg = self.bank.segments[msg.letter]
        i = int(msg.segment)
        traj = replay_segment(seg, i, self.pos, speedup=msg.speedup, limits=self.limits,
                              on_infeasible="fastest")
        nominal = float(seg.durations[i]) * self.bank.dt
        self._begin(now, Plan(traj, now, msg.t_op, msg.t_op + nominal, "replay", msg.letter,
                              final=i == seg.n_segments - 1))

    def _begin(self, now: float, plan: Plan) -> None:
        """Execute ``plan`` from now on, and account for it."""
        self.plan = plan
        self._paused = False
        self.executed.append(plan.letter)
        self.executed_at.append(now)
        self.stats.plans += 1
        self.stats.speedups.append(plan.traj.speedup)

    # ---------------------------------------------------------------- output
    def actual_progress(self, now: float) -> float:
        """The progress the robot has really reached: on a plan, that of the plan's point
        nearest to the pen (a pen that lags its reference has not got as far as the plan's
        clock says; re-planning from the clock would cut the letter short)."""
        plan = self.plan
        if plan is None:
            return self.progress
        u = min((now - plan.t_start) / plan.traj.dt, plan.u_of(plan.limit))
        return plan.progress_of(plan.nearest_u(self.pos, u))

    def _playout(self, now: float):
        """The followed sample for ``now``: the newest one, or with a jitter buffer the one
        due ``min_delay + jitter_buffer`` ago (interpolated)."""
        if not self.samples:
            return None
        if self.jitter_buffer <= 0:
            return self.samples[-1]
        due = now - self._min_delay - self.jitter_buffer
        j = bisect.bisect_right(self._sample_t, due) - 1  # samples arrive in t_op order
        if j < 0:
            return None
        if j + 1 < len(self.samples):
            a, b = self.samples[j], self.samples[j + 1]
            w = (due - a[0]) / (b[0] - a[0])
            return (due, (1 - w) * a[1] + w * b[1], (1 - w) * a[2] + w * b[2])
        return self.samples[j]

    def reference(self, now: float) -> Reference:
        zero = np.zeros(self.bank.n_dims)
        plan = self.plan
        if plan is not None:
            n = plan.traj.n_steps
            u = (now - plan.t_start) / plan.traj.dt
            u_lim = plan.u_of(plan.limit)
            if u >= n:
                self.progress = plan.progress_end
                if plan.final:
                    self.letter_done = True
                    if self.finish_time is None:
                        self.finish_time = plan.t_start + n * plan.traj.dt
                self._hold = (plan.traj.positions[-1], zero)
                self._follow = None
                self.plan = None
                return Reference(self._hold[0], zero, zero, self.progress, "hold")
            if u >= u_lim:  # wait at the limit for the next released segment
                self._paused = True
                self.progress = plan.progress_of(u_lim)
                pos, _, _ = plan.sample(u_lim)
                plan.t_start = now - u_lim * plan.traj.dt  # the plan waits with the robot
                return Reference(pos, zero, zero, self.progress, "hold")
            pos, vel, acc = plan.sample(u)
            self.progress = plan.progress_of(u)
            return Reference(pos, vel, acc, self.progress, "plan")
        if self.letter_done:
            return Reference(self._hold[0], zero, zero, self.progress, "hold")
        if self.pending and self.progress >= self.pending[0].t_op - 1e-9:
            self._start_replay(now, self.pending.pop(0))
            return self.reference(now)
        s = self._playout(now)
        if s is not None and s[0] > self.progress:
            self.progress = s[0]
            self._follow = (now, s[1], s[2])
        if self.end_t_op is not None and self.progress >= self.end_t_op - 1e-9 \
                and self.finish_time is None:
            self.finish_time = now  # followed the operator's last sample (end may come later)
        if self._follow is not None:
            # between samples, dead-reckon the last one for at most one sample period
            t0, p, v = self._follow
            dt = min(now - t0, self.bank.dt)
            if self.end_t_op is not None and self.progress >= self.end_t_op - 1e-9:
                v = zero
            self._hold = (p + v * dt, zero)
            return Reference(p + v * dt, v, zero, self.progress, "follow")
        return Reference(self._hold[0], zero, zero, self.progress, "hold")
