"""One teleoperation session on the virtual clock: operator → Remote → link → Edge → plant,
and the robot's state back over the return link.

The operator is a demonstration replayed at the bank's sample rate (60 Hz for the paper's
timing). The Edge runs at the plant's control rate. Everything is deterministic for a seed.

Metrics of a session (:class:`SessionResult`):

``completion_lag_s``    robot finish − operator finish (negative: the robot was done first);
                        the robot has finished when the Edge's progress reached the end of the
                        letter and the pen is within ``settle_cm`` of the final point
``hidden_latency_s``    mean one-way delay of this session's forward messages
                        − max(completion lag, 0)
``path_lag_s``          mean and max of (time − progress) while drawing: how far behind the
                        operator the robot is along the letter
``spatial_error_cm``    mean distance between the pen and the operator's position at the
                        progress of the Edge's reference (eq. 18 with progress as the time
                        alignment), per control tick; also the largest (``peak_error_cm``);
                        ``path_error_cm`` the same mean per unit of progress (a part drawn
                        twice as fast counts as much as a part drawn at the operator's speed)
``wait_s``              time the Edge held still between its first motion and its finish
``peak_speed``, ``peak_acc``, ``peak_jerk``  of the pen (cm/s, cm/s², cm/s³)
``limit_violations``    control ticks at which the pen's speed, acceleration or position left
                        the robot's limits (must be 0)
``interventions``       control ticks at which the plant's safety filter changed the Edge's
                        command (``filter_counts``: per reason; a hold is none), of ``ticks``
``extra_path_cm``       pen path length − operator path length while drawing
``recovery_s``          after a wrong autonomous motion: from its start until the pen is back
                        within ``recovered_cm`` of the operator's letter (None: no wrong motion,
                        or never back)
``wrong_commit``        some autonomous motion (a finished letter, a released segment, a
                        replayed segment, a super-node's meta-segment) was of a letter (a
                        node without the letter) the operator is not drawing; None when
                        the Edge only followed samples (``executed_letter`` is the first such
                        letter, ``final_letter`` the one finished after any revision)

The pieces are small blocks that the live nodes (:mod:`teleseg.live`) reuse, so a live session
is measured by the same code as a simulated one: :class:`ReplayStroke` (the operator replaying
a demonstration), :class:`Recorder` (what the Edge records per control tick, and when the robot
finished), :class:`SessionTrace` (everything a session leaves behind; JSON on the wire) and
:func:`evaluate` (the metrics, a pure function of a trace).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace

import numpy as np

from ..cloud.tree import covers
from ..net.scenarios import make_scenario
from ..plants.base import Setpoint
from ..plants.limits import Intervention
from ..protocols import PROTOCOLS, Edge
from ..protocols.messages import Message
from .channel import Channel
from .core import Simulator


@dataclass
class SessionConfig:
    protocol: str = "II"
    scenario: str = "paper-0.5"
    seed: int = 0
    speedup: float = 2.0
    speedup_mode: str = "fixed"  # or "fit": the least speed-up that hides the delay
    jitter_buffer: float = 0.0
    ttl: float = 2.5
    settle_cm: float = 0.5
    recovered_cm: float = 1.5
    tail_s: float = 4.0  # how long after the operator's end the run may go on
    remote_kw: dict = field(default_factory=dict)
    scenario_kw: dict = field(default_factory=dict)


@dataclass
class SessionResult:
    protocol: str
    letter: str
    scenario: str
    mean_delay_s: float
    operator_finish_s: float
    robot_finish_s: float | None
    completion_lag_s: float | None
    hidden_latency_s: float | None
    path_lag_mean_s: float
    path_lag_max_s: float
    spatial_error_cm: float
    peak_error_cm: float
    wait_s: float
    peak_speed: float
    peak_acc: float
    peak_jerk: float
    limit_violations: int
    interventions: int
    """control ticks at which the safety filter changed the Edge's command (holds excluded)"""
    extra_path_cm: float
    recovery_s: float | None
    wrong_commit: bool | None
    executed_letter: str | None
    final_letter: str | None
    revisions: int
    speedups: list
    """speed-up actually used by each autonomous motion (limits may lower the requested one)"""
    commit_time_s: float | None
    messages: dict
    """messages the Remote sent, per kind"""
    dropped: Dropped
    ticks: int = 0
    """control ticks of the trace"""
    filter_counts: dict = field(default_factory=dict)
    """ticks per reason the filter changed the command (NONFINITE, ACCELERATION, SPEED,
    WORKSPACE; one tick may have several)"""
    trace: dict = field(default_factory=dict, repr=False)
    executed: list = field(default_factory=list)
    """the letter (or super-node, ``{B,P}``) of every autonomous motion, in order"""
    path_error_cm: float = float("nan")
    """the spatial error weighted by progress instead of time: each stretch of the letter
    counts alike however fast the robot drew it (eq. 18 divides by the samples generated)"""

    def record(self) -> dict:
        d = asdict(self)
        d.pop("trace")
        return d


class ReplayStroke:
    """The operator drawing one letter: a demonstration replayed at its sample rate.

    An operator is a source of strokes; what the Remote needs of one is its ``label`` (the
    letter drawn, when known: for the wrong-commit check), where it starts (``start``), and
    ``samples()``: ``(t, position, velocity)`` in stroke time (0 at the first sample). A replay
    knows them all in advance; a live source (the browser console) yields them as they come,
    with their own times.

    Parameters
    ----------
    positions : array (T, n_dims), cm, at ``dt``
    dt : sample period (s)
    label : the letter drawn, or None
    """

    def __init__(self, positions, dt: float, label: str | None = None):
        self.positions = np.asarray(positions, float)
        if self.positions.ndim != 2 or len(self.positions) < 2:
            raise ValueError(f"ReplayStroke: positions must be (T >= 2, n_dims), got "
                             f"{self.positions.shape}")
        self.dt = float(dt)
        self.label = label
        self.velocities = np.gradient(self.positions, self.dt, axis=0)

    @property
    def start(self) -> np.ndarray:
        return self.positions[0]

    @property
    def n_samples(self) -> int:
        return len(self.positions)

    @property
    def end_time(self) -> float:
        """Stroke time of the last sample (the operator's finish)."""
        return (self.n_samples - 1) * self.dt

    def sample(self, i: int):
        return i * self.dt, self.positions[i], self.velocities[i]

    def samples(self):
        for i in range(self.n_samples):
            yield self.sample(i)


def setpoint_of(ref) -> Setpoint | None:
    """The plant's setpoint for an Edge reference (None: brake)."""
    if ref.mode == "brake":
        return None
    return Setpoint(ref.position, ref.velocity, ref.acceleration)


class Recorder:
    """What the Edge records per control tick of one letter, and when the robot finished.

    The robot has finished when the Edge's progress reached the end of the letter (its last
    plan ended, or it followed the operator's last sample) and the pen settled within
    ``settle_cm`` of where the Edge holds (a done Edge) or of ``goal`` (the operator's last
    point; None: the last sample the Edge followed, which is that point when the Edge knows
    no more, as live); a revision re-opens the letter. ``finished(now)``: ``linger`` seconds
    after that.
    """

    def __init__(self, goal=None, settle_cm: float = 0.5, linger: float = 0.25):
        self.goal = None if goal is None else np.asarray(goal, float)
        self.settle_cm = float(settle_cm)
        self.linger = float(linger)
        self.finish: float | None = None
        self._revisions = 0
        self.t: list[float] = []
        self.pos: list[np.ndarray] = []
        self.vel: list[np.ndarray] = []
        self.acc: list[np.ndarray] = []
        self.progress: list[float] = []
        self.mode: list[str] = []
        self.flags: list[int] = []

    def record(self, now: float, ref, st, edge) -> None:
        if edge.stats.revisions != self._revisions:  # a revision re-opens the letter
            self.finish, self._revisions = None, edge.stats.revisions
        if self.finish is None and edge.finish_time is not None and now >= edge.finish_time:
            goal = ref.position if edge.letter_done else self.goal  # a done Edge holds there
            if goal is None:
                goal = edge.samples[-1][1] if edge.samples else ref.position
            if np.linalg.norm(st.pos - goal) <= self.settle_cm:
                self.finish = now
        self.t.append(now)
        self.pos.append(st.pos)
        self.vel.append(st.vel)
        self.acc.append(st.acc)
        self.progress.append(ref.progress)
        self.mode.append(ref.mode)
        self.flags.append(int(st.flags))

    def finished(self, now: float) -> bool:
        return self.finish is not None and now > self.finish + self.linger

    def trace(self, edge, delays) -> SessionTrace:
        """The session's trace with what ``edge`` did and the forward one-way ``delays``."""
        d = edge.bank.n_dims
        return SessionTrace(
            t=np.array(self.t), pos=np.array(self.pos).reshape(-1, d),
            vel=np.array(self.vel).reshape(-1, d), acc=np.array(self.acc).reshape(-1, d),
            progress=np.array(self.progress, dtype=float), mode=np.array(self.mode),
            flags=np.array(self.flags, dtype=int), robot_finish=self.finish,
            delays=[float(x) for x in delays], executed=list(edge.executed),
            executed_at=[float(x) for x in edge.executed_at],
            committed_letter=edge.committed_letter, revisions=edge.stats.revisions,
            speedups=[float(v) for v in edge.stats.speedups],
            dropped=Dropped.of(edge.stats))


_ARRAYS = ("t", "pos", "vel", "acc", "progress", "mode", "flags")


@dataclass
class Dropped:
    """Commands the Edge dropped, per reason: older than their time-to-live, duplicated,
    out of order, naming what the bank does not have."""

    expired: int = 0
    duplicate: int = 0
    stale: int = 0
    rejected: int = 0

    @classmethod
    def of(cls, stats) -> Dropped:
        """From an Edge's :class:`~teleseg.protocols.edge.EdgeStats`."""
        return cls(stats.expired, stats.duplicate, stats.stale, stats.rejected)


@dataclass
class SessionTrace:
    """Everything :func:`evaluate` reads of a session's Edge side, in the stroke's time (the
    operator's first sample at 0): per control tick ``t``, the pen's ``pos``, ``vel``, ``acc``,
    the reference's ``progress`` and ``mode``, the safety filter's ``flags``; the robot's
    finish; the one-way delays of the forward messages; what the Edge executed and dropped."""

    t: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    progress: np.ndarray
    mode: np.ndarray
    flags: np.ndarray
    robot_finish: float | None
    delays: list
    executed: list
    executed_at: list
    committed_letter: str | None
    revisions: int
    speedups: list
    dropped: Dropped

    def shifted(self, dt: float) -> SessionTrace:
        """The same trace with every time moved by ``dt`` (a live Edge records in the
        session's clock; :func:`evaluate` wants the stroke's time)."""
        return SessionTrace(
            **{f.name: getattr(self, f.name) for f in fields(self)
               if f.name not in ("t", "progress", "robot_finish", "executed_at")},
            t=self.t + dt, progress=self.progress + dt,
            robot_finish=None if self.robot_finish is None else self.robot_finish + dt,
            executed_at=[x + dt for x in self.executed_at])

    def to_json(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["dropped"] = asdict(self.dropped)
        for name in _ARRAYS:
            a = d[name]
            d[name] = [None if isinstance(v, float) and not np.isfinite(v) else v
                       for v in a.tolist()] if name == "progress" else a.tolist()
        return d

    @classmethod
    def from_json(cls, d: dict) -> SessionTrace:
        d = dict(d)
        for name in _ARRAYS:
            if name == "progress":
                d[name] = np.array([-np.inf if v is None else v for v in d[name]], float)
            elif name == "mode":
                d[name] = np.array(d[name], dtype=str)
            elif name == "flags":
                d[name] = np.array(d[name], dtype=int)
            else:
                d[name] = np.array(d[name], float)
        n_dims = len(d["pos"][0]) if len(d["pos"]) else 2
        for name in ("pos", "vel", "acc"):
            d[name] = d[name].reshape(-1, n_dims)
        d["dropped"] = Dropped(**d["dropped"])
        return cls(**d)


def run_session(bank, demo_pos: np.ndarray, letter: str, plant, config: SessionConfig,
                links=None, keep_trace: bool = False, remote=None,
                liveness=None) -> SessionResult:
    """Simulate one letter drawn by the operator and executed by the robot.

    Parameters
    ----------
    bank : Bank shared by Remote and Edge
    demo_pos : array (T, 2), the operator's positions at the bank's dt (cm)
    letter : the label the operator draws (for the oracle protocol and the wrong-commit check)
    plant : IntegratorPlant or ArmPlant (its ``dt`` is the control period)
    config : SessionConfig
    links : (forward, backward) Link pair; default ``make_scenario(config.scenario, seed)``
    remote : a Remote of ``config.protocol``, with its ``ttl`` and ``speedup``, to draw this
        letter with (reset first), e.g. the same one for every letter of an operator, which
        keeps its tempo estimate (:mod:`teleseg.recognition.tempo`); default a new one
        (``config.remote_kw``)
    liveness : the Edge's :class:`~teleseg.protocols.edge.Liveness` (default None: the Edge
        never brakes on its own; the live Edge's setting for sim-to-live comparisons)
    """
    stroke = ReplayStroke(demo_pos, bank.dt, letter)
    fwd, back = links or make_scenario(config.scenario, seed=config.seed, **config.scenario_kw)
    remote = _session_remote(bank, letter, config, remote)
    edge = Edge(bank, plant.limits.motion, jitter_buffer=config.jitter_buffer,
                liveness=liveness, speedup_mode=config.speedup_mode,
                workspace=plant.limits.workspace)
    session = Session(stroke, remote, edge, plant, fwd, back, config.settle_cm)
    session.run(stroke.end_time + config.tail_s + 2.5)
    return evaluate(session.recorder.trace(edge, session.delays), stroke.positions, bank.dt,
                    letter, config, plant.limits, plant.dt, remote.sent,
                    getattr(remote, "commit_t", None), keep_trace)


class Session:
    """One simulated session: the operator's stroke, the Remote, the two links, the Edge, the
    plant and the Recorder on one virtual clock, moved on by four periodic tasks; at each
    instant, in this order: the operator's next sample (:meth:`operator`, at the bank's rate),
    the Remote's tick after the stroke (:meth:`remote_tick`), the control tick
    (:meth:`control`, at the plant's rate) and the robot's state back to the Remote
    (:meth:`report_back`, at the bank's rate, half a sample later). The tasks stop when the
    Recorder says the robot finished.

    Parameters
    ----------
    stroke : :class:`ReplayStroke`
    remote : the Remote block (reset), ``edge`` the Edge block, ``plant`` the robot
    forward, backward : the links of the two directions
    settle_cm : how near the end the pen must be to have finished (:class:`Recorder`)
    """

    def __init__(self, stroke: ReplayStroke, remote, edge: Edge, plant, forward, backward,
                 settle_cm: float):
        self.sim = Simulator()
        self.stroke = stroke
        self.remote = remote
        self.edge = edge
        self.plant = plant
        start = stroke.positions[0]
        edge.reset(start)
        plant.reset(start)
        self.to_edge = Channel(self.sim, forward, self.deliver)
        self.to_remote = Channel(self.sim, backward, remote.on_state)
        self.recorder = Recorder(stroke.positions[-1], settle_cm)
        self.delays: list[float] = []  # what this session's forward messages really took
        self._samples = stroke.samples()
        self._state_seq = 0  # of the last state sent back
        self._tasks: list = []  # the tasks the robot's finish cancels

    # ------------------------------------------------------------------ the links
    def deliver(self, msg: Message) -> None:
        """A forward message arrives at the Edge."""
        self.delays.append(self.sim.now - msg.send_time)
        self.edge.on_message(self.sim.now, msg)

    def send(self, msgs) -> None:
        for m in msgs:
            self.to_edge.send(m)

    # ------------------------------------------------------------------ the tasks
    def operator(self) -> None:
        """The operator's next sample (and, with the last one, the end) to the Remote."""
        t_op, p, v = next(self._samples)
        msgs = self.remote.on_sample(t_op, p, v)
        if t_op >= self.stroke.end_time - 1e-12:
            msgs = msgs + self.remote.on_end(t_op, p)
        self.send(msgs)

    def remote_tick(self) -> None:
        self.send(self.remote.on_tick(self.sim.now))

    def control(self) -> None:
        """One control tick: the Edge's reference, the plant's step, the record."""
        now = self.sim.now
        r = self.edge.step(now)
        st = self.plant.step(setpoint_of(r))
        self.edge.observe(now, st.pos, st.vel)
        self.recorder.record(now, r, st, self.edge)
        if self.recorder.finished(now):
            for task in self._tasks:
                task.cancel()

    def report_back(self) -> None:
        """The robot's state (progress, pen position and velocity) to the Remote."""
        rec = self.recorder
        p = rec.progress[-1] if rec.progress else 0.0
        at = rec.pos[-1] if rec.pos else self.stroke.positions[0]
        v = rec.vel[-1] if rec.vel else np.zeros(2)
        self._state_seq += 1
        self.to_remote.send(Message("state", self._state_seq, self.sim.now,
                                    t_op=float(max(p, 0.0)), position=tuple(map(float, at)),
                                    velocity=tuple(map(float, v))))

    def run(self, horizon: float) -> None:
        """Schedule the four tasks and run the clock up to ``horizon`` (s)."""
        dt, op_end = self.stroke.dt, self.stroke.end_time
        sim = self.sim
        sim.every(dt, self.operator, start=0.0, until=(self.stroke.n_samples - 1) * dt + 1e-9,
                  priority=0)
        self._tasks.append(sim.every(dt, self.remote_tick, start=op_end + dt, until=horizon,
                                     priority=1))
        self._tasks.append(sim.every(self.plant.dt, self.control, start=0.0, until=horizon,
                                     priority=2))
        self._tasks.append(sim.every(dt, self.report_back, start=dt / 2, until=horizon,
                                     priority=3))
        sim.run(until=horizon)


def _session_remote(bank, letter, config, remote):
    """The Remote that draws ``letter``: ``remote`` (checked against the session, reset) or a
    new one of ``config.protocol``."""
    cls = PROTOCOLS[config.protocol]
    kw = dict(config.remote_kw)
    if config.protocol == "oracle":
        kw["letter"] = letter
    if remote is None:
        return cls(bank, speedup=config.speedup, ttl=config.ttl, **kw)
    if remote.protocol != cls.protocol:
        raise ValueError(f"the remote runs protocol {remote.protocol}, the session "
                         f"{config.protocol}")
    if config.protocol == "oracle" and remote.true_letter != bank.index(letter):
        raise ValueError(f"the oracle remote was told {bank.labels[remote.true_letter]}, the "
                         f"operator draws {letter}")
    if (remote.ttl, remote.speedup) != (config.ttl, config.speedup):
        raise ValueError(f"the remote sends with time-to-live {remote.ttl:g} s and speed-up "
                         f"{remote.speedup:g}, the session is configured for {config.ttl:g} s "
                         f"and {config.speedup:g}")
    remote.reset()
    return remote


def evaluate(trace: SessionTrace, operator: np.ndarray, dt: float, letter: str,
             config: SessionConfig, limits, control_dt: float, sent: dict,
             commit_time: float | None, keep_trace: bool = False) -> SessionResult:
    """The metrics of one session (module docstring), from its trace alone.

    Parameters
    ----------
    trace : SessionTrace, in stroke time
    operator : array (T, n_dims), the operator's positions at ``dt`` (s)
    letter : what the operator drew
    config : the session's protocol, scenario and ``recovered_cm``
    limits : the plant's RobotLimits; ``control_dt``: its control period
    sent : messages the Remote sent, per kind; ``commit_time``: its commit (stroke time)
    """
    pos = np.asarray(operator, float)
    op_end = (len(pos) - 1) * dt
    t, p, v, a = trace.t, trace.pos, trace.vel, trace.acc
    prog = trace.progress
    modes = trace.mode
    robot_finish = trace.robot_finish
    mean_delay = float(np.mean(trace.delays)) if trace.delays else float("nan")
    # finish (found during the run): the Edge reached the end of the letter (its last plan
    # ended, or it followed the operator's last sample) and the pen settled there
    lag = None if robot_finish is None else robot_finish - op_end
    hidden = None if lag is None else mean_delay - max(lag, 0.0)
    # progress alignment: the operator's position at the pen's progress
    # while drawing: up to the finish, or (never finished) up to when a follower would be done
    end_t = robot_finish if robot_finish is not None else op_end + mean_delay
    seen = prog >= 0  # the Edge has reached the letter
    drawing = seen & (t <= end_t)
    ref = np.stack([np.interp(np.clip(prog[seen], 0, op_end), np.arange(len(pos)) * dt,
                              pos[:, j]) for j in range(pos.shape[1])], -1)
    err_seen = np.linalg.norm(p[seen] - ref, axis=-1)  # over the whole run, for recovery
    err = err_seen[drawing[seen]] if drawing.any() else np.zeros(1)
    # per unit of progress: a tick's error weighs how far along the letter the tick moved
    adv = np.diff(prog[seen], prepend=prog[seen][0] if seen.any() else 0.0)[drawing[seen]] \
        if drawing.any() else np.zeros(1)
    adv = np.clip(np.nan_to_num(adv, nan=0.0, posinf=0.0, neginf=0.0), 0.0, None)
    path_err = float((adv * err).sum() / adv.sum()) if adv.sum() > 0 else float(err.mean())
    started = np.flatnonzero(np.linalg.norm(v, axis=-1) > 1e-3)
    first_move = t[started[0]] if started.size else 0.0
    holding = (modes == "hold") & (t >= first_move) & drawing
    speed = np.linalg.norm(v, axis=-1)
    acc_n = np.linalg.norm(a, axis=-1)
    jerk = np.linalg.norm(np.diff(a, axis=0), axis=-1) / control_dt if len(a) > 1 else np.zeros(1)
    lim = limits
    viol = ((speed > lim.v_max * (1 + 1e-6)) | (acc_n > lim.a_max * (1 + 1e-6))
            | ~np.all((p >= lim.lo) & (p <= lim.hi), axis=-1) | ~np.all(np.isfinite(p), -1))
    flags = np.asarray(trace.flags, dtype=int)
    changed = flags & ~int(Intervention.HOLD)  # a hold (no command: brake) is no intervention
    counts = {f.name: int(np.count_nonzero(flags & int(f))) for f in Intervention
              if f and f != Intervention.HOLD}
    lag_path = (t - prog)[drawing & (t <= op_end + mean_delay + 5)]
    path = p[drawing]
    extra = float(np.linalg.norm(np.diff(path, axis=0), axis=-1).sum()
                  - np.linalg.norm(np.diff(pos, axis=0), axis=-1).sum()) if len(path) > 1 else 0.0
    recovery = None
    # an executed super-node's meta-segment ({B,P}) is right when it holds the letter
    wrong_at = [tw for e, tw in zip(trace.executed, trace.executed_at, strict=True)
                if not covers(e, letter)]
    if wrong_at:  # over the whole run: the pen may get back onto the letter at its end
        recovery = _recovery_time(t[seen], err_seen, wrong_at[0], config.recovered_cm,
                                  hold=0.2)
    executed = trace.executed[0] if trace.executed else None  # first autonomous motion's one
    # wrong: some autonomous motion was of another letter; None: the Edge only followed
    wrong = None if not trace.executed else any(not covers(e, letter) for e in trace.executed)
    res = SessionResult(
        protocol=config.protocol, letter=letter, scenario=config.scenario,
        mean_delay_s=mean_delay, operator_finish_s=op_end, robot_finish_s=robot_finish,
        completion_lag_s=lag, hidden_latency_s=hidden,
        path_lag_mean_s=float(lag_path.mean()) if lag_path.size else float("nan"),
        path_lag_max_s=float(lag_path.max()) if lag_path.size else float("nan"),
        spatial_error_cm=float(err.mean()), peak_error_cm=float(err.max()),
        wait_s=float(holding.sum() * control_dt), peak_speed=float(speed.max()),
        peak_acc=float(acc_n.max()), peak_jerk=float(jerk.max()),
        limit_violations=int(viol.sum()), interventions=int(np.count_nonzero(changed)),
        ticks=int(len(t)), filter_counts=counts,
        extra_path_cm=extra, recovery_s=recovery,
        wrong_commit=wrong, executed_letter=executed,
        final_letter=trace.committed_letter,
        revisions=trace.revisions, speedups=list(trace.speedups),
        commit_time_s=commit_time, messages=dict(sent), dropped=replace(trace.dropped),
        executed=list(trace.executed), path_error_cm=path_err,
    )
    if keep_trace:
        res.trace = {"t": t, "pos": p, "progress": prog, "mode": modes, "operator": pos}
    return res


def _recovery_time(t, err, t_wrong, tol, hold):
    """From ``t_wrong`` until the error is back within ``tol`` for ``hold`` seconds (0: it
    never left; None: never back)."""
    after = t >= t_wrong
    off = np.flatnonzero(after & (err > tol))
    if not off.size:
        return 0.0
    ok = err <= tol
    for j in range(off[0], len(t)):
        if not ok[j]:
            continue
        k = np.searchsorted(t, t[j] + hold)
        if k <= len(t) and ok[j:k].all() and (k < len(t) or t[-1] - t[j] >= hold):
            return float(t[j] - t_wrong)
    return None
