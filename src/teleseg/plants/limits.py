"""What the plant may be asked to do: robot limits (data) and the safety filter (a pure function
plus a small counting block) that every acceleration command passes before it reaches a plant.

The filter works on the task-space double integrator ``pos' = pos + dt vel + dt^2/2 a``,
``vel' = vel + dt a`` (the paper's eq. 16 model, exact zero-order hold). Given the current state
and a commanded acceleration it returns the command closest to the request, in the sense below,
that keeps the plant inside its limits:

* **acceleration**: ``||a|| <= a_max`` always, whatever was asked (hard bound);
* **speed**: ``||vel'|| <= v_max``; above the limit (e.g. a reset there) the speed only decreases;
* **workspace**: the plant can always stop inside the box ``workspace``. Each axis keeps a
  braking budget ``b = a_max / sqrt(n_dims)`` (so all axes can brake at once within the
  acceleration ball) and the state must satisfy, per axis, ``pos + D(vel) <= hi`` when moving up
  and ``pos - D(|vel|) >= lo`` when moving down, with the discrete-time stopping distance
  ``D(w) = w^2 / (2 b) + w dt / 2`` (the ``w dt / 2`` term makes braking to zero within one step
  always admissible). This *safe set* is invariant: from any state in it, the brake command
  ``clip(-vel / dt, -b, b)`` stays in it, and so does every filtered command;
* **garbage**: a command with NaN or inf is not passed on; the plant brakes (and, once stopped,
  holds). ``None`` (no fresh command, STYLE 13) brakes and holds as well.

How the output is chosen: the request is scaled onto the acceleration ball and clipped to the
per-axis workspace interval (closed form); if that violates the speed ball or the acceleration
ball, the command moves from the brake command (which satisfies every constraint) towards that
target as far as all constraints allow (the constraint sets are convex, so the admissible part of
the segment is an interval starting at the brake command).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntFlag
from operator import add, mul, sub
from typing import NamedTuple

import numpy as np

from ..synthesis.trajectory import Limits

__all__ = [
    "DEFAULT_WORKSPACE", "Intervention", "RobotLimits", "SafeCommand", "SafetyFilter",
    "brake_command", "in_safe_set", "safe_acceleration", "stopping_distance",
]

DEFAULT_WORKSPACE = ((-12.0, 12.0), (-12.0, 12.0))


def _positive(name: str, v) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        x = np.nan
    if not (np.isfinite(x) and x > 0):
        raise ValueError(f"RobotLimits.{name} must be a finite positive number, got {v!r}")
    return x


@dataclass(frozen=True)
class RobotLimits:
    """What the robot may do, as data.

    Attributes
    ----------
    v_max : float
        Largest pen speed (norm of the task-space velocity), cm/s.
    a_max : float
        Largest pen acceleration (norm), cm/s^2.
    workspace : tuple of (lo, hi) per axis
        Box the pen must stay in, cm (default ``[-12, 12]^2``, letters are drawn in
        ``[-10, 10]^2``).
    joint_torque : tuple of float, or None
        Symmetric torque limits ``|tau_j| <= joint_torque[j]`` (N m) for a jointed plant (the
        arm); None for the point-mass double integrator.
    """

    v_max: float = 150.0
    a_max: float = 2000.0
    workspace: tuple[tuple[float, float], ...] = DEFAULT_WORKSPACE
    joint_torque: tuple[float, ...] | None = None
    _box: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "v_max", _positive("v_max", self.v_max))
        object.__setattr__(self, "a_max", _positive("a_max", self.a_max))
        try:
            box = np.array(self.workspace, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"RobotLimits.workspace must be ((lo, hi), ...) per axis, got "
                             f"{self.workspace!r}") from None
        if box.ndim != 2 or box.shape[1] != 2 or box.shape[0] < 1:
            raise ValueError(f"RobotLimits.workspace must be ((lo, hi), ...) per axis, got shape "
                             f"{box.shape}")
        if not (np.all(np.isfinite(box)) and np.all(box[:, 0] < box[:, 1])):
            raise ValueError(f"RobotLimits.workspace needs finite lo < hi on every axis, got "
                             f"{box.tolist()}")
        object.__setattr__(self, "workspace", tuple(map(tuple, box.tolist())))
        object.__setattr__(self, "_box", box)
        box.flags.writeable = False
        if self.joint_torque is not None:
            tau = tuple(_positive("joint_torque", t) for t in np.atleast_1d(self.joint_torque))
            object.__setattr__(self, "joint_torque", tau)

    @property
    def n_dims(self) -> int:
        return self._box.shape[0]

    @property
    def lo(self) -> np.ndarray:
        return self._box[:, 0]

    @property
    def hi(self) -> np.ndarray:
        return self._box[:, 1]

    @property
    def brake(self) -> float:
        """Per-axis braking budget ``a_max / sqrt(n_dims)`` (cm/s^2)."""
        return self.a_max / np.sqrt(self.n_dims)

    @property
    def motion(self) -> Limits:
        """The speed/acceleration part as :class:`teleseg.synthesis.Limits`, for the synthesizer
        (plan within what the plant will execute)."""
        return Limits(v_max=self.v_max, a_max=self.a_max)

    def contains(self, pos, tol: float = 0.0) -> bool:
        p = np.asarray(pos, dtype=float)
        return bool(np.all(np.isfinite(p)) and np.all(p >= self.lo - tol)
                    and np.all(p <= self.hi + tol))


class Intervention(IntFlag):
    """Why the filter changed a command (bit flags, several may be set)."""

    NONE = 0
    NONFINITE = 1  #: the command had NaN/inf: replaced by the brake command
    ACCELERATION = 2  #: scaled back onto ``||a|| <= a_max``
    SPEED = 4  #: reduced so that ``||vel'|| <= v_max``
    WORKSPACE = 8  #: reduced so that the plant can still stop inside the workspace
    HOLD = 16  #: no command (None): brake, then hold; not counted as an intervention

    @property
    def modified(self) -> bool:
        return bool(self & ~Intervention.HOLD)


class SafeCommand(NamedTuple):
    """acc : array, shape (n_dims,), the acceleration to apply (cm/s^2); flags : Intervention."""

    acc: np.ndarray
    flags: Intervention


def stopping_distance(speed, limits: RobotLimits, dt: float):
    """Per-axis discrete-time stopping distance ``D(w) = w^2 / (2 b) + w dt / 2`` (cm) of an
    axis moving at ``|speed|`` under the braking budget ``b``."""
    w = np.abs(np.asarray(speed, dtype=float))
    return w * w / (2 * limits.brake) + w * dt / 2


def in_safe_set(pos, vel, limits: RobotLimits, dt: float, tol: float = 1e-9) -> bool:
    """Whether ``(pos, vel)`` is in the filter's invariant set: inside the box and able to stop
    in it on every axis (``tol`` in cm)."""
    p = np.asarray(pos, dtype=float)
    v = np.asarray(vel, dtype=float)
    d = stopping_distance(v, limits, dt)
    up = np.where(v > 0, p + d, p)
    down = np.where(v < 0, p - d, p)
    return bool(np.all(up <= limits.hi + tol) and np.all(down >= limits.lo - tol)
                and np.all(p >= limits.lo - tol) and np.all(p <= limits.hi + tol))


def brake_command(vel, limits: RobotLimits, dt: float) -> np.ndarray:
    """Per-axis braking towards zero velocity without overshoot: ``clip(-vel/dt, -b, b)``."""
    b = limits.brake
    return np.clip(-np.asarray(vel, dtype=float) / dt, -b, b)


def _upper_reach(p, v, a, b, dt):
    """``f(a)``: where an axis ends up if it applies ``a`` for one step then brakes."""
    pn = p + v * dt + a * dt * dt / 2
    w = np.maximum(v + a * dt, 0.0)
    return pn + w * w / (2 * b) + w * dt / 2


def _upper_bound(p, v, hi, b, dt):
    """Largest ``a`` with ``_upper_reach(p, v, a) <= hi`` (``_upper_reach`` is increasing)."""
    a1 = 2 * (hi - p - v * dt) / (dt * dt)  # if the axis stops or reverses within the step
    c = np.maximum(hi - p - v * dt / 2, 0.0)
    # otherwise w = v + a dt > 0 solves w^2/(2b) + w dt = c (stable form of the positive root)
    w = 2 * c / (dt + np.sqrt(dt * dt + 2 * c / b))
    a2 = (w - v) / dt
    return np.where(a1 <= -v / dt, a1, a2)


def _ball_step(w0: np.ndarray, d: np.ndarray, radius: float) -> float:
    """Largest ``s`` in [0, 1] with ``||w0 + s d|| <= radius``, given ``||w0|| <= radius``."""
    dd = float(d @ d)
    w1 = w0 + d
    if float(w1 @ w1) <= radius * radius or dd == 0.0:
        return 1.0
    wd = float(w0 @ d)
    c = float(w0 @ w0) - radius * radius
    disc = max(wd * wd - dd * c, 0.0)
    s = (-wd + np.sqrt(disc)) / dd
    return float(min(max(s, 0.0), 1.0))


def safe_acceleration(pos, vel, acc_cmd, limits: RobotLimits, dt: float) -> SafeCommand:
    """The acceleration actually sent to the plant for the request ``acc_cmd``.

    Parameters
    ----------
    pos, vel : array, shape (n_dims,)
        Current plant state (cm, cm/s); must be finite.
    acc_cmd : array, shape (n_dims,), or None
        Requested acceleration (cm/s^2); anything finite or not. None: no command, hold.
    limits : RobotLimits
    dt : float
        Control period (s); the command is held for ``dt``.

    Returns
    -------
    SafeCommand
        ``acc`` satisfies ``||acc|| <= a_max``; from a state in :func:`in_safe_set` with
        ``||vel|| <= v_max`` the next state is again in it and within ``v_max``.
    """
    n = limits.n_dims
    p = np.asarray(pos, dtype=float)
    v = np.asarray(vel, dtype=float)
    if p.shape != (n,) or v.shape != (n,):
        raise ValueError(f"pos and vel must have shape ({n},), got {p.shape} and {v.shape}")
    # the control loop calls this 250 times a second on a 2-vector: the arithmetic is done on
    # Python floats, axis by axis, the same operations in the same order as numpy would do
    # them (tests/test_liveperf.py checks it against the vectorized form)
    p, v = p.tolist(), v.tolist()
    if not (all(map(math.isfinite, p)) and all(map(math.isfinite, v))):
        raise ValueError(f"plant state must be finite, got pos {p}, vel {v}")
    dt = float(dt)
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number, got {dt}")
    a_max, b = limits.a_max, limits.a_max / math.sqrt(n)  # (limits.brake)
    c = [min(max(-x / dt, -b), b) for x in v]  # the brake command: meets every constraint
    if acc_cmd is None:
        return SafeCommand(np.array(c), Intervention.HOLD)
    try:
        a = np.array(acc_cmd, dtype=float).reshape(n).tolist()
    except (TypeError, ValueError):
        return SafeCommand(np.array(c), Intervention.NONFINITE)
    if not all(map(math.isfinite, a)):
        return SafeCommand(np.array(c), Intervention.NONFINITE)
    flags = 0
    m = max(map(abs, a))
    if m > b:  # the per-axis budget a_max / sqrt(n): no norm can exceed a_max below it
        u = [x / m for x in a]  # direction without overflow, for huge commands
        nu = _norm(u)
        if m * nu > a_max:
            a = [x * (a_max / nu) for x in u]
            flags |= _ACCELERATION
    # workspace: per-axis interval of admissible accelerations, widened to contain the brake
    # command when the state is already outside the safe set (then: do not get worse)
    t = []
    for pi, vi, ci, ai, (lo, hi) in zip(p, v, c, a, limits.workspace, strict=True):
        hi_eff = max(hi, _reach(pi, vi, ci, b, dt))
        lo_eff = min(lo, -_reach(-pi, -vi, -ci, b, dt))
        a_up = max(_bound(pi, vi, hi_eff, b, dt), ci)
        a_lo = min(-_bound(-pi, -vi, -lo_eff, b, dt), ci)
        t.append(min(max(ai, a_lo), a_up))
    if t != a:
        flags |= _WORKSPACE
    # speed and acceleration balls: move from c towards t as far as both allow
    d = list(map(sub, t, c))
    s_acc = _ball(c, d, a_max)
    w0 = [vi + ci * dt for vi, ci in zip(v, c, strict=True)]
    v_lim = max(limits.v_max, _norm(w0))
    s_vel = _ball(w0, [x * dt for x in d], v_lim)
    if s_acc < 1.0:
        flags |= _ACCELERATION
    if s_vel < 1.0:
        flags |= _SPEED
    s = min(s_acc, s_vel)
    out = t if s >= 1.0 else [ci + s * di for ci, di in zip(c, d, strict=True)]
    na = _norm(out)
    if na > a_max:  # rounding only
        out = [x * (a_max / na) for x in out]
    return SafeCommand(np.array(out), _FLAGS[flags])


def _dot(x, y) -> float:
    return sum(map(mul, x, y))  # summed in order, from 0, as numpy's dot of a short vector


def _norm(x) -> float:
    return math.sqrt(sum(map(mul, x, x)))  # as np.linalg.norm (not hypot: it rounds
    # differently, and a state over the speed limit sits exactly on the speed ball)


def _reach(p: float, v: float, a: float, b: float, dt: float) -> float:
    """:func:`_upper_reach` of one axis, on floats."""
    pn = p + v * dt + a * dt * dt / 2
    w = max(v + a * dt, 0.0)
    return pn + w * w / (2 * b) + w * dt / 2


def _bound(p: float, v: float, hi: float, b: float, dt: float) -> float:
    """:func:`_upper_bound` of one axis, on floats."""
    a1 = 2 * (hi - p - v * dt) / (dt * dt)
    if a1 <= -v / dt:
        return a1
    c = max(hi - p - v * dt / 2, 0.0)
    w = 2 * c / (dt + math.sqrt(dt * dt + 2 * c / b))
    return (w - v) / dt


def _ball(w0: list, d: list, radius: float) -> float:
    """:func:`_ball_step` on lists of floats."""
    dd = _dot(d, d)
    w1 = list(map(add, w0, d))
    if _dot(w1, w1) <= radius * radius or dd == 0.0:
        return 1.0
    wd = _dot(w0, d)
    c = _dot(w0, w0) - radius * radius
    disc = max(wd * wd - dd * c, 0.0)
    s = (-wd + math.sqrt(disc)) / dd
    return min(max(s, 0.0), 1.0)


_ACCELERATION, _WORKSPACE, _SPEED = (int(Intervention.ACCELERATION), int(Intervention.WORKSPACE),
                                     int(Intervention.SPEED))
_HOLD = int(Intervention.HOLD)
_FLAGS = tuple(Intervention(i) for i in range(2 * max(Intervention)))
_FLAG_NAMES = tuple((int(f), f.name) for f in Intervention if f)


class SafetyFilter:
    """:func:`safe_acceleration` as a block with counters.

    Parameters
    ----------
    limits : RobotLimits
    dt : float
        Control period (s).

    Attributes
    ----------
    n_steps : int
        Commands filtered (including holds).
    n_interventions : int
        Commands that had to be changed (any flag but HOLD).
    n_holds : int
        Steps without a command (None).
    counts : dict
        Per-flag counts, keyed by flag name (``"NONFINITE"``, ``"ACCELERATION"``, ...).
    """

    def __init__(self, limits: RobotLimits, dt: float) -> None:
        if not isinstance(limits, RobotLimits):
            raise TypeError(f"limits must be a RobotLimits, got {type(limits).__name__}")
        dt = float(dt)
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number, got {dt}")
        self.limits = limits
        self.dt = dt
        self.reset_counters()

    def reset_counters(self) -> None:
        self.n_steps = 0
        self.n_interventions = 0
        self.n_holds = 0
        self.counts = {f.name: 0 for f in Intervention if f}

    def __call__(self, pos, vel, acc_cmd) -> SafeCommand:
        out = safe_acceleration(pos, vel, acc_cmd, self.limits, self.dt)
        self.count(int(out.flags))
        return out

    def count(self, flags: int) -> None:
        """Count one filtered command with ``flags`` (what :meth:`__call__` does after the
        filter; :func:`teleseg.plants.batch.step_integrators` filters many at once)."""
        self.n_steps += 1
        if flags:
            self.n_interventions += bool(flags & ~_HOLD)
            self.n_holds += bool(flags & _HOLD)
            for bit, name in _FLAG_NAMES:
                if flags & bit:
                    self.counts[name] += 1
