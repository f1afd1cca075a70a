"""The Edge's side of every protocol: messages in, a reference for the robot's controller out.

The Edge is a block with inputs (``on_message(now, msg)``; ``observe(now, pos, vel)``: the
plant's actual state; ``stop(now, reason)``: the node lost the Remote), one declared update
(``update(now)``, once per control tick: it ends plans, pauses them at their limit, starts
replays, takes the next followed sample, swaps in plans that were computed elsewhere, trips the
deadman) and one output that only reads the state (``output(now)``: position, velocity and
acceleration for the controller, and the robot's *progress*, the operator time it has reached
in the letter). ``step(now)`` is the control tick: ``update(now)`` then ``output(now)``; the
simulator and the live Edge call exactly that. It knows neither the clock nor the transport.

Synthesis may run off the control thread: with a ``planner`` (see :class:`PlanJob`), a command
that needs a new plan submits a job and the Edge keeps doing what it did (following, holding,
waiting at a limit) until :meth:`update` collects the finished trajectory; the plan then starts
from the robot's state when it was requested and is swapped in at its point nearest to where
the robot actually is by then (its clock moved to that point), if that is within
``swap_tolerance_cm``; else it is planned again from the actual state. Without a planner (the
simulator) the job is computed at once, inside ``on_message``.

At any time the Edge does one of four things:

``follow``  track the operator's samples as they arrive (direct teleoperation; with an
            optional jitter buffer that plays them out at a steady delay);
``plan``    execute a motion it synthesized (LQT from the shared HSMM, Protocols II/III) or
            replayed (stored segment, Protocol I) from the robot's actual state, at speed-up;
``hold``    stay where it is: a plan ended and the samples have not caught up (Protocol I's
            *wait*), or nothing has arrived yet.

``brake``   stop within the robot's limits (the controller gets no setpoint: the plant's
            safety filter brakes): the sample stream went silent longer than the deadman
            time, the node lost the Remote (:meth:`Edge.stop`), or an autonomous plan
            outlived the time-to-live of everything the Remote said (:class:`Liveness`).

Commands that are older than their time-to-live, duplicated or out of order (by sequence
number) are dropped and counted, never executed late. A revision re-plans from the robot's
actual state, so the corrected motion starts where the robot is, with its velocity. After a
brake nothing resumes where it left off: samples are no longer followed in this letter (the
newest one may be far from where the robot stopped), and a fresh command is planned from the
robot's actual state. Every accepted command and end is acknowledged by its ``seq``
(:meth:`Edge.drain_acks`).

A command that says where the operator draws the letter (``origin``, ``scale``, ``linear``:
:mod:`teleseg.protocols.messages`) is synthesized from the letter's model placed there
(:func:`command_model`, :func:`teleseg.synthesis.placement.place_letter`). With a
``workspace``, a placed letter any of whose states' position means lies outside it is shrunk
about its origin to the largest size that fits, by at most :data:`MIN_FIT` (the note in
``stats.shrunk``: a scale estimated too large early in a letter must not leave the robot
standing), and refused beyond that or when its origin is outside the box (not acknowledged,
the reason in ``stats.refusals``; the robot stays where it is, or goes on following). A
command of the letter being executed with another placement (Protocol III's segments, the
commit, a revision at a new scale) is planned anew from the robot's actual state.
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

SPEEDUP_RANGE = (0.1, 10.0)
"""Speed-ups an Edge executes; a command asking for another is rejected, never clipped."""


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
    placement: tuple | None = None  # (origin, scale, linear) of the command it was made for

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

    def nearest_point(self, position, u0: float) -> float:
        """The continuous ``u`` nearest to ``position`` on the two pieces of the plan around
        sample ``u0`` (the plan interpolates linearly between samples)."""
        P = self.traj.positions
        j = int(u0)
        best, best_d = float(j), np.linalg.norm(P[j] - position)
        for a in (j - 1, j):
            if a < 0 or a + 1 >= len(P):
                continue
            seg = P[a + 1] - P[a]
            n2 = float(seg @ seg)
            w = 0.0 if n2 == 0 else min(max(float((position - P[a]) @ seg) / n2, 0.0), 1.0)
            d = np.linalg.norm(P[a] + w * seg - position)
            if d < best_d:
                best, best_d = a + w, d
        return best


@dataclass(frozen=True)
class Liveness:
    """When the Edge stops on its own (off in the simulator's latency studies: ``None``).

    ``deadman_s``: while following samples of a letter under way (not yet ended), no sample
    or command from the Remote for this long brakes the robot (heartbeats do not count: the
    stream itself must flow). ``plans_expire``: an autonomous plan
    continues only while something the Remote sent is still within its time-to-live
    (``send_time + ttl`` of the newest fresh message, heartbeats included)."""

    deadman_s: float = 0.1
    plans_expire: bool = True

    def __post_init__(self):
        if not (np.isfinite(self.deadman_s) and self.deadman_s > 0):
            raise ValueError(f"Liveness.deadman_s must be a positive number of seconds, got "
                             f"{self.deadman_s!r}")


@dataclass
class PlanJob:
    """One synthesis the Edge asked for: everything :meth:`compute` needs, and what the Edge
    does with the result. ``request_time`` is when the robot was at ``x0``; the plan starts
    then. Later commands of the same letter while the job runs are folded in (``final``,
    ``segment``)."""

    id: int
    msg: Message
    request_time: float
    start: float  # progress (operator time) at x0
    x0: np.ndarray
    final: bool
    segment: int | None
    record: bool
    compute_s: float | None = None  # filled by a planner that times it
    speedup_mode: str = "fixed"
    fit_margin_s: float = 0.2
    shrink: float = 1.0  # a placed letter shrunk to fit the workspace (placement_fit)

    def compute(self, bank, limits) -> Trajectory:
        """The synthesis itself: pure, may run in any thread."""
        from .speedup import fit_speedup

        params = command_model(bank, self.msg, self.shrink)
        alpha = alpha_at(params, self.msg.entries, self.start, bank.dt)
        s = self.msg.speedup
        if self.speedup_mode == "fit":
            # the operator's time now: the command's operator time plus its age
            op_now = self.msg.t_op + (self.request_time - self.msg.send_time)
            s = fit_speedup(bank, self.msg, params, alpha, self.start, op_now - self.start,
                            s_max=s, margin_s=self.fit_margin_s)
        return synthesize_fast(params, alpha, self.x0, bank.dt, speedup=s,
                               limits=limits, kinds=bank.kinds, on_infeasible="fastest")


def plan_model(bank, name: str, tempo: float | None = None):
    """The HSMM a plan of ``name`` is synthesized from: a letter's (at the operator's
    ``tempo``; None: the demonstrations'), or a super-node's meta-segment
    (:mod:`teleseg.cloud.tree`)."""
    from ..cloud.tree import meta_segment, node_members, tree_of

    tempo = 1.0 if tempo is None else float(tempo)
    if node_members(name) is None:
        return bank.letter_hsmm(name, tempo=tempo)
    node = tree_of(bank).node(name)
    if tempo == 1.0:
        return node.model
    return meta_segment(bank.letter_hsmm(bank.labels[node.medoid], tempo=tempo),
                        node.last_state)


def placement_start(bank, name: str) -> np.ndarray:
    """Where the bank's ``name`` begins (the mean start of its training letters,
    :func:`teleseg.recognition.adapt.letter_starts`); a super-node's is its medoid letter's
    (its meta-segment is the medoid's first states)."""
    from ..cloud.tree import node_members, tree_of
    from ..recognition.adapt import letter_starts

    i = bank.index(name) if node_members(name) is None else tree_of(bank).node(name).medoid
    return letter_starts(bank)[i]


def command_model(bank, msg: Message, shrink: float = 1.0):
    """The HSMM a command ``msg`` is synthesized from: :func:`plan_model`, placed where the
    command says the operator draws it (:func:`teleseg.synthesis.placement.place_letter`) when
    it carries ``origin``, shrunk about it by ``shrink`` (:func:`placement_fit`)."""
    params = plan_model(bank, msg.letter, msg.tempo)
    if not msg.placed():
        return params
    from ..synthesis.placement import place_letter

    return place_letter(params, placement_start(bank, msg.letter), msg.origin,
                        (1.0 if msg.scale is None else msg.scale) * shrink, msg.linear,
                        bank.kinds)


def placement_of(msg: Message) -> tuple | None:
    """``(origin, scale, linear)`` of a placed command, None for one without placement: a
    command of the plan's letter with another placement is planned anew."""
    return (msg.origin, msg.scale, msg.linear) if msg.placed() else None


MIN_FIT = 0.5
"""The most a placed letter is shrunk (about its origin) to fit the Edge's workspace; one that
would need more is refused."""


def placement_fit(bank, msg: Message, workspace) -> tuple[float, str | None]:
    """How the Edge takes the placement of command ``msg``: ``(shrink, note)``. ``shrink`` 1:
    as placed; in ``[MIN_FIT, 1)``: every state's position mean of the placed letter lies in
    ``workspace`` (((lo, hi), ...) per axis) only with the letter shrunk about its origin by
    that factor (the largest that fits; ``note`` says so); 0: refused (``note`` says why: an
    origin of other coordinates than the robot's or outside the workspace, or a letter that
    would need shrinking by more than :data:`MIN_FIT`)."""
    if len(msg.origin) != bank.n_dims:
        return 0.0, (f"wrong number of coordinates (origin has {len(msg.origin)}, the robot "
                     f"{bank.n_dims})")
    if workspace is None or "pos" not in bank.kinds:
        return 1.0, None
    from ..synthesis.placement import placed_position_means

    o = np.asarray(msg.origin, float)
    v = placed_position_means(plan_model(bank, msg.letter), placement_start(bank, msg.letter),
                              o, msg.scale, msg.linear, bank.kinds) - o  # (K, d) about o
    lo, hi = np.asarray(workspace, float).T

    def what():  # (only where a note is given: the control thread's usual case has none)
        return (f"{msg.letter} at origin {[round(x, 2) for x in msg.origin]}, scale "
                f"{msg.scale or 1.0:g}, workspace {np.asarray(workspace).tolist()}")
    if np.any(o < lo) or np.any(o > hi):
        return 0.0, f"placed letter outside the workspace (its origin: {what()})"
    with np.errstate(divide="ignore", invalid="ignore"):
        room = np.where(v > 0, (hi - o) / v, np.where(v < 0, (lo - o) / v, np.inf))
    fit = float(min(room.min(), 1.0))
    if fit >= 1.0:
        return 1.0, None
    k = int(np.unravel_index(np.argmin(room), room.shape)[0])
    if fit < MIN_FIT:
        return 0.0, (f"placed letter outside the workspace (fits only shrunk x{fit:.2f}, less "
                     f"than x{MIN_FIT:g}: its state {k} at "
                     f"{np.round(o + v[k], 2).tolist()} cm; {what()})")
    return fit, (f"placed letter shrunk to fit the workspace (x{fit:.3f}: its state {k} at "
                 f"{np.round(o + v[k], 2).tolist()} cm; {what()})")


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
    stops: list = field(default_factory=list)  # (time, reason) of every brake
    after_stop: int = 0  # samples not followed because the Edge had braked
    replans: int = 0  # finished plans discarded because the robot was elsewhere by then
    plan_compute_s: list = field(default_factory=list)  # per job, when the planner timed it
    refusals: list = field(default_factory=list)  # (time, seq, reason) of refused placements
    shrunk: list = field(default_factory=list)  # (time, seq, note): placed letters shrunk to fit


class Edge:
    """One Edge for every protocol (the messages say what to do).

    Parameters
    ----------
    bank : the shared model bank
    limits : the robot's velocity and acceleration bounds (the plant enforces them too)
    jitter_buffer : seconds of extra play-out delay for followed samples (0: follow the
        newest sample at once)
    liveness : when to brake on silence (:class:`Liveness`); None: never on its own
    planner : None (synthesize inside ``on_message``), or an object with ``submit(job)`` and
        ``collect() -> [(job, trajectory)]`` that computes :class:`PlanJob` elsewhere
    swap_tolerance_cm : how far the robot may be from where a plan computed elsewhere says it
        would be by the swap, before the plan is computed again from the actual state
    speedup_mode : ``"fixed"`` (every plan at the command's speed-up) or ``"fit"`` (the least
        speed-up, never above the command's, that finishes ``fit_margin_s`` before the
        operator: :func:`teleseg.protocols.speedup.fit_speedup`)
    workspace : ((lo, hi), ...) per axis (cm), the robot's box: a placed letter outside it is
        refused (module docstring); None: not checked
    """

    def __init__(self, bank, limits: Limits | None = None, jitter_buffer: float = 0.0,
                 liveness: Liveness | None = None, planner=None,
                 swap_tolerance_cm: float = 0.25, speedup_mode: str = "fixed",
                 fit_margin_s: float = 0.2, workspace=None):
        if speedup_mode not in ("fixed", "fit"):
            raise ValueError(f"speedup_mode must be fixed or fit, got {speedup_mode!r}")
        if not (np.isfinite(fit_margin_s) and fit_margin_s >= 0):
            raise ValueError(f"fit_margin_s must be a non-negative number of seconds, got "
                             f"{fit_margin_s!r}")
        self.speedup_mode = speedup_mode
        self.fit_margin_s = float(fit_margin_s)
        self.bank = bank
        self.limits = limits
        self.jitter_buffer = float(jitter_buffer)
        self.liveness = liveness
        self.planner = planner
        self.swap_tolerance_cm = float(swap_tolerance_cm)
        if workspace is not None:
            box = np.asarray(workspace, float)
            if box.shape != (bank.n_dims, 2) or not np.all(box[:, 0] < box[:, 1]):
                raise ValueError(f"workspace must be (lo, hi) with lo < hi on each of the "
                                 f"bank's {bank.n_dims} axes, got {workspace!r}")
            workspace = tuple(map(tuple, box.tolist()))
        self.workspace = workspace
        self._job_id = 0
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
        self._shrinks: dict[int, float] = {}  # accepted placed commands: seq -> shrink
        self._hold = (self.pos.copy(), self.vel.copy())
        self._follow = None  # (time it became the target, position, velocity)
        self.stats = EdgeStats()
        self.committed_letter: str | None = None  # the letter being finished now
        self.executed: list[str] = []  # the letter of every autonomous motion it started
        self.executed_at: list[float] = []  # and when it started it
        self.job: PlanJob | None = None  # a plan being computed by the planner
        self.stopped: str | None = None  # why the Edge braked, while it is stopped
        self._braked = False  # it braked in this letter: samples are not followed again
        self.mode = "hold"  # what output() does, set by update()
        self._heard: float | None = None  # arrival time of the newest fresh message
        self._valid_until = -np.inf  # newest send_time + ttl of a fresh message
        self._acks: list[int] = []

    # ---------------------------------------------------------------- inputs
    def observe(self, now: float, position, velocity) -> None:
        self.pos = np.asarray(position, float)
        self.vel = np.asarray(velocity, float)

    def stop(self, now: float, reason: str) -> None:
        """Brake to a stop now (the node lost the Remote, or the deadman tripped): the plan,
        any plan being computed and any waiting replay are dropped; see the module docstring
        for what may resume."""
        if self.stopped is not None:
            return
        self.progress = self.actual_progress(now)
        self.plan = None
        self.job = None
        self.pending = []
        self._follow = None
        self._hold = (self.pos.copy(), np.zeros(self.bank.n_dims))
        self.stopped = reason
        self._braked = True
        self.mode = "brake"
        self.stats.stops.append((float(now), reason))

    def drain_acks(self) -> list[int]:
        """The ``seq`` of every command and end accepted since the last call."""
        out, self._acks = self._acks, []
        return out

    def on_message(self, now: float, msg: Message) -> None:
        self.stats.received += 1
        if msg.expired(now):
            self.stats.expired += 1
            return
        self._valid_until = max(self._valid_until, msg.send_time + msg.ttl)
        if msg.kind == "beat":  # keeps a plan valid; the deadman listens to the stream only
            return
        self._heard = now
        if msg.kind == "sample":
            if msg.seq <= self._last_sample_seq:
                self.stats.duplicate += 1
                return
            self._last_sample_seq = msg.seq
            if self._braked:
                self.stats.after_stop += 1
                return
            self._min_delay = min(self._min_delay, now - msg.t_op)
            if self.samples and msg.t_op <= self.samples[-1][0]:
                self.stats.stale += 1  # out of order: older than what was followed
                return
            self.samples.append((msg.t_op, np.array(msg.position), np.array(msg.velocity)))
            self._sample_t.append(msg.t_op)
            return
        if msg.kind == "end":
            self._acks.append(msg.seq)
            self.end_t_op = msg.t_op
            if self.stopped is not None:
                return
            last = self.samples[-1][0] if self.samples else -np.inf
            if msg.position is not None and msg.t_op > last:
                # the pen-up pose is the letter's last sample: followed like one, so a
                # letter whose last samples were lost still ends where the operator's did
                zero = np.zeros(len(msg.position))
                self._min_delay = min(self._min_delay, now - msg.t_op)  # timed like one too
                self.samples.append((msg.t_op, np.array(msg.position), zero))
                self._sample_t.append(msg.t_op)
            return
        if msg.seq <= self._last_cmd_seq:
            self.stats.duplicate += 1
            return
        self._last_cmd_seq = msg.seq
        if msg.placed() and msg.waypoints is not None:  # a stored segment: replayed as stored
            self._refuse(now, msg, "a stored segment's replay is never placed (Protocol I): "
                                   "origin or scale given")
            return
        if not self._valid(msg):
            self.stats.rejected += 1  # never guess what an unknown command meant
            return
        if msg.placed():
            fit, why = placement_fit(self.bank, msg, self.workspace)
            if fit == 0.0:
                self._refuse(now, msg, why)
                return
            if why is not None:
                self.stats.shrunk.append((float(now), msg.seq, why))
            self._shrinks[msg.seq] = fit  # decided once, on receipt; its plans take it
        self._acks.append(msg.seq)
        if self.stopped is not None:
            self.stopped = None  # a fresh command: planned from the actual state
            self.mode = "hold"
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

    def _refuse(self, now: float, msg: Message, why: str) -> None:
        """A command rejected with its reason (the live Edge tells the Remote)."""
        self.stats.rejected += 1
        self.stats.refusals.append((float(now), msg.seq, why))

    def _valid(self, msg: Message) -> bool:
        lo, hi = SPEEDUP_RANGE
        if not lo <= msg.speedup <= hi or len(msg.entries) > self.bank.n_states:
            return False  # the synthesis could not take it (found by teleseg bench fuzz)
        if msg.tempo is not None:
            from ..recognition.tempo import TEMPO_BOUNDS

            if not TEMPO_BOUNDS[0] <= msg.tempo <= TEMPO_BOUNDS[1]:
                return False  # a tempo the Remote never estimates (1e-12: a 473 TiB model)
        if msg.letter not in self.bank.labels:
            # a super-node of the motion tree: its meta-segment, never a stored replay
            from ..cloud.tree import node_members, tree_of

            if node_members(msg.letter) is None or msg.waypoints is not None \
                    or msg.kind != "segment" or msg.segment is None:
                return False
            model = tree_of(self.bank).model(msg.letter)
            return model is not None and 0 <= msg.segment < model.n_states
        if msg.segment is None:
            return True
        n = (self.bank.segments[msg.letter].n_segments if msg.waypoints is not None
             else self.bank.n_states)
        return 0 <= msg.segment < n

    # ---------------------------------------------------------------- planning
    def _command(self, now: float, msg: Message) -> None:
        job = self.job
        if job is not None and msg.kind != "revision" and job.msg.letter == msg.letter \
                and placement_of(job.msg) == placement_of(msg):
            # the plan of this letter is being computed: fold the command into its job
            job.final = job.final or msg.kind == "letter"
            if not job.final:
                job.segment = max(job.segment, int(msg.segment))
            if msg.kind == "letter" and job.record:
                self.committed_letter = msg.letter
            return
        plan = self.plan
        same = (job is None and plan is not None and plan.kind == "letter"
                and plan.letter == msg.letter and plan.placement == placement_of(msg))
        if not same and msg.letter not in self.bank.labels \
                and self.actual_progress(now) >= self._node_end(msg) - self.bank.dt:
            return  # a meta-segment the robot is already past: nothing to execute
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

    def _node_end(self, msg: Message) -> float:
        """Operator time at which a super-node's meta-segment ends (expected)."""
        model = plan_model(self.bank, msg.letter, msg.tempo)
        e = list(msg.entries)
        mean = model.duration_pmf @ np.arange(1, model.max_duration + 1)
        k = min(len(e), model.n_states) - 1
        return float(e[k] + mean[k:].sum() * self.bank.dt) if k >= 0 else \
            float(mean.sum() * self.bank.dt)

    def _start_plan(self, now: float, msg: Message, record: bool = True) -> None:
        start = self.actual_progress(now)
        if not np.isfinite(start):
            start = msg.entries[0] if msg.entries else 0.0
        final = msg.kind in ("letter", "revision")
        self._job_id += 1
        shrink = self._shrinks.get(msg.seq, 1.0)
        job = PlanJob(self._job_id, msg, now, start, np.concatenate([self.pos, self.vel]),
                      final, None if final else int(msg.segment), record,
                      speedup_mode=self.speedup_mode, fit_margin_s=self.fit_margin_s,
                      shrink=shrink)
        if final and record:
            self.committed_letter = msg.letter
        if self.planner is None:
            self._swap(now, job, job.compute(self.bank, self.limits))
        else:
            self.job = job  # the Edge goes on as it was until update() collects the plan
            self.planner.submit(job)

    def _swap(self, now: float, job: PlanJob, traj: Trajectory) -> None:
        """Execute the synthesized ``traj`` of ``job`` from the time it was requested."""
        nominal = traj.n_steps * traj.speedup * self.bank.dt
        plan = Plan(traj, job.request_time, job.start, job.start + nominal, "letter",
                    job.msg.letter, final=job.final, placement=placement_of(job.msg))
        plan.limit = np.inf if job.final else plan.state_limit(job.segment)
        if job.compute_s is not None:
            self.stats.plan_compute_s.append(job.compute_s)
        if job.request_time < now:
            # computed elsewhere: the robot kept following or holding meanwhile. The plan is
            # taken from its point nearest to the robot (its clock moved to that point), if
            # that is within the tolerance; else it is planned again from the actual state
            u_clock = min((now - plan.t_start) / traj.dt, plan.u_of(plan.limit))
            u = plan.nearest_point(self.pos, plan.nearest_u(self.pos, u_clock, back=u_clock,
                                                            ahead=u_clock + 8))
            if np.linalg.norm(plan.sample(u)[0] - self.pos) > self.swap_tolerance_cm:
                self.stats.replans += 1
                self._start_plan(now, job.msg, record=False)
                self.job.final, self.job.segment = job.final, job.segment
                return
            plan.t_start = now - u * traj.dt
        self._begin(now, plan)

    def _collect(self, now: float) -> None:
        for job, traj in self.planner.collect():
            if self.job is not None and job.id == self.job.id:
                self.job = None
                if traj is not None:  # (a failed synthesis: the Edge goes on as it was)
                    self._swap(now, job, traj)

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
        self.executed_at.append(plan.t_start)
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

    # ---------------------------------------------------------------- the control tick
    def update(self, now: float) -> None:
        """The Edge's one periodic update, once per control tick before :meth:`output`:
        collect plans computed elsewhere, trip the deadman, end or pause the plan, start a
        waiting replay, take the newest followed sample."""
        if self.planner is not None:
            self._collect(now)
        if self.liveness is not None and self.stopped is None:
            self._check_liveness(now)
        if self.stopped is not None:
            self.mode = "brake"
            return
        plan = self.plan
        if plan is not None:
            n = plan.traj.n_steps
            u_lim = plan.u_of(plan.limit)
            u = min((now - plan.t_start) / plan.traj.dt, u_lim)  # a late tick waits too
            if u >= n:
                self.progress = plan.progress_end
                if plan.final:
                    self.letter_done = True
                    if self.finish_time is None:
                        self.finish_time = plan.t_start + n * plan.traj.dt
                self._hold = (plan.traj.positions[-1], np.zeros(self.bank.n_dims))
                self._follow = None
                self.plan = None
                self.mode = "hold"
                return
            if u >= u_lim:  # wait at the limit for the next released segment
                self._paused = True
                self.progress = plan.progress_of(u_lim)
                plan.t_start = now - u_lim * plan.traj.dt  # the plan waits with the robot
                self.mode = "pause"
                return
            self.progress = plan.progress_of(u)
            self.mode = "plan"
            return
        if self.letter_done:
            self.mode = "hold"
            return
        if self.pending and self.progress >= self.pending[0].t_op - 1e-9:
            self._start_replay(now, self.pending.pop(0))
            self.update(now)
            return
        s = self._playout(now)
        if s is not None and s[0] > self.progress:
            self.progress = s[0]
            self._follow = (now, s[1], s[2])
        if self.end_t_op is not None and self.progress >= self.end_t_op - 1e-9 \
                and self.finish_time is None:
            self.finish_time = now  # followed the operator's last sample (end may come later)
        if self._follow is not None:
            self._hold = (self._dead_reckoned(now)[0], np.zeros(self.bank.n_dims))
            self.mode = "follow"
        else:
            self.mode = "hold"

    def _check_liveness(self, now: float) -> None:
        lv = self.liveness
        if self.plan is not None:
            if lv.plans_expire and now > self._valid_until:
                self.stop(now, "plan outlived the time-to-live of the Remote's messages")
            return
        following = (self.job is None and not self.letter_done and self.end_t_op is None
                     and self.samples)
        if following and self._heard is not None and now - self._heard > lv.deadman_s:
            self.stop(now, f"deadman: no message for {now - self._heard:.3f} s while "
                           f"following")

    def _dead_reckoned(self, now: float):
        """Between samples, the last one dead-reckoned for at most one sample period."""
        t0, p, v = self._follow
        dt = min(now - t0, self.bank.dt)
        if self.end_t_op is not None and self.progress >= self.end_t_op - 1e-9:
            v = np.zeros(self.bank.n_dims)
        return p + v * dt, v

    def output(self, now: float) -> Reference:
        """The reference for the controller at ``now``: reads the state, changes nothing."""
        zero = np.zeros(self.bank.n_dims)
        plan, mode = self.plan, self.mode
        if mode == "plan" and plan is not None:
            pos, vel, acc = plan.sample((now - plan.t_start) / plan.traj.dt)
            return Reference(pos, vel, acc, self.progress, "plan")
        if mode == "pause" and plan is not None:
            pos, _, _ = plan.sample(plan.u_of(plan.limit))
            return Reference(pos, zero, zero, self.progress, "hold")
        if mode == "follow" and self._follow is not None:
            pos, vel = self._dead_reckoned(now)
            return Reference(pos, vel, zero, self.progress, "follow")
        if mode == "brake":
            return Reference(self.pos, zero, zero, self.progress, "brake")
        return Reference(self._hold[0], zero, zero, self.progress, "hold")

    def step(self, now: float) -> Reference:
        """One control tick: :meth:`update`, then :meth:`output`."""
        self.update(now)
        return self.output(now)

    def reference(self, now: float) -> Reference:
        """The reference at ``now`` as :meth:`output` gives it: a pure output, it changes
        nothing (it used to be the whole tick: it started replays and moved a paused plan's
        start time); the control tick is :meth:`step`."""
        return self.output(now)
