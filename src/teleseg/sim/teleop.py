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
                        alignment); also the largest (``peak_error_cm``)
``wait_s``              time the Edge held still between its first motion and its finish
``peak_speed``, ``peak_acc``, ``peak_jerk``  of the pen (cm/s, cm/s², cm/s³)
``limit_violations``    control ticks at which the pen's speed, acceleration or position left
                        the robot's limits (must be 0)
``extra_path_cm``       pen path length − operator path length while drawing
``recovery_s``          after a wrong autonomous motion: from its start until the pen is back
                        within ``recovered_cm`` of the operator's letter (None: no wrong motion,
                        or never back)
``wrong_commit``        some autonomous motion (a finished letter, a released segment, a
                        replayed segment) was of a letter the operator is not drawing; None when
                        the Edge only followed samples (``executed_letter`` is the first such
                        letter, ``final_letter`` the one finished after any revision)
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from ..net.scenarios import make_scenario
from ..plants.base import Setpoint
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
    dropped: dict
    trace: dict = field(default_factory=dict, repr=False)

    def record(self) -> dict:
        d = asdict(self)
        d.pop("trace")
        return d


def run_session(bank, demo_pos: np.ndarray, letter: str, plant, config: SessionConfig,
                links=None, keep_trace: bool = False, remote=None) -> SessionResult:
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
    """
    dt = bank.dt
    pos = np.asarray(demo_pos, float)
    vel = np.gradient(pos, dt, axis=0)
    T = len(pos)
    op_end = (T - 1) * dt
    sim = Simulator()
    fwd, back = links or make_scenario(config.scenario, seed=config.seed, **config.scenario_kw)
    cls = PROTOCOLS[config.protocol]
    kw = dict(config.remote_kw)
    if config.protocol == "oracle":
        kw["letter"] = letter
    if remote is None:
        remote = cls(bank, speedup=config.speedup, ttl=config.ttl, **kw)
    elif remote.protocol != cls.protocol:
        raise ValueError(f"the remote runs protocol {remote.protocol}, the session "
                         f"{config.protocol}")
    elif config.protocol == "oracle" and remote.true_letter != bank.index(letter):
        raise ValueError(f"the oracle remote was told {bank.labels[remote.true_letter]}, the "
                         f"operator draws {letter}")
    elif (remote.ttl, remote.speedup) != (config.ttl, config.speedup):
        raise ValueError(f"the remote sends with time-to-live {remote.ttl:g} s and speed-up "
                         f"{remote.speedup:g}, the session is configured for {config.ttl:g} s "
                         f"and {config.speedup:g}")
    else:
        remote.reset()
    edge = Edge(bank, plant.limits.motion, jitter_buffer=config.jitter_buffer)
    edge.reset(pos[0])
    plant.reset(pos[0])
    delays: list[float] = []  # what this session's forward messages really took

    def deliver(m):
        delays.append(sim.now - m.send_time)
        edge.on_message(sim.now, m)

    to_edge = Channel(sim, fwd, deliver)
    to_remote = Channel(sim, back, remote.on_state)

    def send(msgs):
        for m in msgs:
            to_edge.send(m)

    k = {"i": 0}

    def operator():
        i = k["i"]
        if i >= T:
            return
        msgs = remote.on_sample(i * dt, pos[i], vel[i])
        if i == T - 1:
            msgs = msgs + remote.on_end(i * dt, pos[i])
        send(msgs)
        k["i"] = i + 1

    def remote_tick():
        send(remote.on_tick(sim.now))

    rec = {"t": [], "pos": [], "vel": [], "acc": [], "progress": [], "mode": [], "flags": []}
    seq = {"n": 0}
    finish = {"t": None, "revisions": 0}
    tasks = []

    def control():
        now = sim.now
        r = edge.reference(now)
        st = plant.step(Setpoint(r.position, r.velocity, r.acceleration))
        edge.observe(now, st.pos, st.vel)
        if edge.stats.revisions != finish["revisions"]:  # a revision re-opens the letter
            finish.update(t=None, revisions=edge.stats.revisions)
        if finish["t"] is None and edge.finish_time is not None and now >= edge.finish_time:
            goal = r.position if edge.letter_done else pos[-1]  # a done Edge holds there
            if np.linalg.norm(st.pos - goal) <= config.settle_cm:
                finish["t"] = now
        if finish["t"] is not None and now > finish["t"] + 0.25:
            for task in tasks:
                task.cancel()
        rec["t"].append(now)
        rec["pos"].append(st.pos)
        rec["vel"].append(st.vel)
        rec["acc"].append(st.acc)
        rec["progress"].append(r.progress)
        rec["mode"].append(r.mode)
        rec["flags"].append(int(st.flags))

    def report_back():
        seq["n"] += 1
        p = rec["progress"][-1] if rec["progress"] else 0.0
        to_remote.send(Message("state", seq["n"], sim.now, t_op=float(max(p, 0.0)),
                               position=tuple(map(float, plant_pos())),
                               velocity=tuple(map(float, plant_vel()))))

    def plant_pos():
        return rec["pos"][-1] if rec["pos"] else pos[0]

    def plant_vel():
        return rec["vel"][-1] if rec["vel"] else np.zeros(2)

    horizon = op_end + config.tail_s + 2.5
    sim.every(dt, operator, start=0.0, until=op_end + 1e-9, priority=0)
    tasks.append(sim.every(dt, remote_tick, start=op_end + dt, until=horizon, priority=1))
    tasks.append(sim.every(plant.dt, control, start=0.0, until=horizon, priority=2))
    tasks.append(sim.every(dt, report_back, start=dt / 2, until=horizon, priority=3))
    sim.run(until=horizon)
    mean_delay = float(np.mean(delays)) if delays else float("nan")
    return _evaluate(bank, config, letter, pos, op_end, remote, edge, rec, mean_delay, plant,
                     finish["t"], keep_trace)


def _evaluate(bank, config, letter, pos, op_end, remote, edge, rec, mean_delay, plant,
              robot_finish, keep_trace) -> SessionResult:
    t = np.array(rec["t"])
    p = np.array(rec["pos"])
    v = np.array(rec["vel"])
    a = np.array(rec["acc"])
    prog = np.array(rec["progress"], dtype=float)
    modes = np.array(rec["mode"])
    dt = bank.dt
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
    started = np.flatnonzero(np.linalg.norm(v, axis=-1) > 1e-3)
    first_move = t[started[0]] if started.size else 0.0
    holding = (modes == "hold") & (t >= first_move) & drawing
    speed = np.linalg.norm(v, axis=-1)
    acc_n = np.linalg.norm(a, axis=-1)
    jerk = np.linalg.norm(np.diff(a, axis=0), axis=-1) / plant.dt if len(a) > 1 else np.zeros(1)
    lim = plant.limits
    viol = ((speed > lim.v_max * (1 + 1e-6)) | (acc_n > lim.a_max * (1 + 1e-6))
            | ~np.all((p >= lim.lo) & (p <= lim.hi), axis=-1) | ~np.all(np.isfinite(p), -1))
    lag_path = (t - prog)[drawing & (t <= op_end + mean_delay + 5)]
    path = p[drawing]
    extra = float(np.linalg.norm(np.diff(path, axis=0), axis=-1).sum()
                  - np.linalg.norm(np.diff(pos, axis=0), axis=-1).sum()) if len(path) > 1 else 0.0
    recovery = None
    wrong_at = [tw for e, tw in zip(edge.executed, edge.executed_at, strict=True) if e != letter]
    if wrong_at:  # over the whole run: the pen may get back onto the letter at its end
        recovery = _recovery_time(t[seen], err_seen, wrong_at[0], config.recovered_cm,
                                  hold=0.2)
    executed = edge.executed[0] if edge.executed else None  # first autonomous motion's letter
    # wrong: some autonomous motion was of another letter; None: the Edge only followed
    wrong = None if not edge.executed else any(e != letter for e in edge.executed)
    res = SessionResult(
        protocol=config.protocol, letter=letter, scenario=config.scenario,
        mean_delay_s=mean_delay, operator_finish_s=op_end, robot_finish_s=robot_finish,
        completion_lag_s=lag, hidden_latency_s=hidden,
        path_lag_mean_s=float(lag_path.mean()) if lag_path.size else float("nan"),
        path_lag_max_s=float(lag_path.max()) if lag_path.size else float("nan"),
        spatial_error_cm=float(err.mean()), peak_error_cm=float(err.max()),
        wait_s=float(holding.sum() * plant.dt), peak_speed=float(speed.max()),
        peak_acc=float(acc_n.max()), peak_jerk=float(jerk.max()),
        limit_violations=int(viol.sum()), interventions=int(np.count_nonzero(rec["flags"])),
        extra_path_cm=extra, recovery_s=recovery,
        wrong_commit=wrong, executed_letter=executed,
        final_letter=edge.committed_letter,
        revisions=edge.stats.revisions, speedups=[float(v) for v in edge.stats.speedups],
        commit_time_s=getattr(remote, "commit_t", None),
        messages=dict(remote.sent),
        dropped={"expired": edge.stats.expired, "duplicate": edge.stats.duplicate,
                 "stale": edge.stats.stale},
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
