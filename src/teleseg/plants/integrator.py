"""The paper's plant (eq. 16): a 2D double integrator, state ``[x, y, vx, vy]``, input the
acceleration, discretised exactly (zero-order hold) at the control period ``dt``; driven by a
PD + feed-forward tracking law behind the :class:`~teleseg.plants.limits.SafetyFilter`.

Tracking law (per axis)::

    a_cmd = acc_ref + kp (pos_ref - pos) + kd (vel_ref - vel),   kp = omega^2, kd = 2 zeta omega

With a consistent reference (``pos_ref``, ``vel_ref`` the samples of a motion whose
acceleration over the tick is ``acc_ref``, e.g. a synthesized
:class:`~teleseg.synthesis.Trajectory`) the feed-forward alone reproduces it exactly; the PD part
only removes initial and disturbance errors, with the error dynamics ``e'' + 2 zeta omega e' +
omega^2 e = 0``. Default ``omega = 30 rad/s`` (about 5 Hz, time constant 33 ms, 17 ticks at
500 Hz, so the discrete loop behaves like the continuous one: closed-loop poles near
``exp(-omega dt) ~ 0.94``) and ``zeta = 1`` (critically damped: no overshoot on a step,
which matters next to a workspace wall). Faster gains track a sloppy (inconsistent) reference
more tightly but make the filter clip more often on steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..synthesis.lqt import double_integrator
from ..synthesis.trajectory import Trajectory
from .base import PlantRun, PlantState, Setpoint, run_plant
from .limits import Intervention, RobotLimits, SafetyFilter

__all__ = ["DEFAULT_CONTROL_DT", "IntegratorPlant", "TrackingGains", "tracking_acceleration"]

DEFAULT_CONTROL_DT = 1.0 / 500.0


@dataclass(frozen=True)
class TrackingGains:
    """Natural frequency ``omega`` (rad/s) and damping ratio ``zeta`` of the tracking error."""

    omega: float = 30.0
    zeta: float = 1.0

    def __post_init__(self) -> None:
        for name in ("omega", "zeta"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"TrackingGains.{name} must be a positive number, got {v!r}")

    @property
    def kp(self) -> float:
        return self.omega ** 2

    @property
    def kd(self) -> float:
        return 2 * self.zeta * self.omega


def _vec(x, n: int) -> np.ndarray:
    """``x`` as a float vector of shape (n,); zeros for None; NaN when malformed."""
    if x is None:
        return np.zeros(n)
    try:
        v = np.array(x, dtype=float)
    except (TypeError, ValueError):
        return np.full(n, np.nan)
    return v if v.shape == (n,) else np.full(n, np.nan)


def tracking_acceleration(pos, vel, ref: Setpoint, gains: TrackingGains) -> np.ndarray:
    """PD + feed-forward acceleration request (cm/s^2) towards ``ref``, shape (n_dims,).

    Malformed or non-finite setpoint fields give a non-finite request, which the safety filter
    replaces by braking.
    """
    pos = np.asarray(pos, dtype=float)
    n = pos.shape[0]
    if not isinstance(ref, tuple) or len(ref) != 3:
        return np.full(n, np.nan)
    p, v, a = (_vec(f, n) for f in ref)
    if ref[0] is None:
        return np.full(n, np.nan)
    with np.errstate(over="ignore", invalid="ignore"):
        return a + gains.kp * (p - pos) + gains.kd * (v - np.asarray(vel, dtype=float))


class IntegratorPlant:
    """Point-mass pen: the exact-ZOH double integrator behind the safety filter.

    Parameters
    ----------
    limits : RobotLimits, optional
        Default ``RobotLimits()`` (150 cm/s, 2000 cm/s^2, ``[-12, 12]^2`` cm).
    dt : float
        Control period (s), default 1/500.
    gains : TrackingGains, optional

    Attributes
    ----------
    filter : SafetyFilter
        Its counters cover the steps since the last :meth:`reset`.
    A, B : arrays
        The discrete double integrator (:func:`teleseg.synthesis.double_integrator`).
    """

    n_torque_clipped = 0  # no joints

    def __init__(self, limits: RobotLimits | None = None, dt: float = DEFAULT_CONTROL_DT,
                 gains: TrackingGains | None = None) -> None:
        self.limits = RobotLimits() if limits is None else limits
        self.gains = TrackingGains() if gains is None else gains
        self.filter = SafetyFilter(self.limits, dt)
        self.dt = self.filter.dt
        self.n_dims = self.limits.n_dims
        self.A, self.B = double_integrator(self.dt, self.n_dims, order=2)
        self.reset()

    # ---------------------------------------------------------------------------------------
    def reset(self, state=None) -> PlantState:
        """Start at ``state``: a position (n_dims,) at rest, or ``[pos, vel]`` (2 n_dims,);
        default the centre of the workspace at rest. Raises ValueError outside the workspace."""
        n = self.n_dims
        if state is None:
            x = np.concatenate([(self.limits.lo + self.limits.hi) / 2, np.zeros(n)])
        else:
            s = np.asarray(state, dtype=float).ravel()
            if s.shape == (n,):
                x = np.concatenate([s, np.zeros(n)])
            elif s.shape == (2 * n,):
                x = s.copy()
            else:
                raise ValueError(f"state must be a position ({n},) or [pos, vel] ({2 * n},), "
                                 f"got shape {s.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError(f"state must be finite, got {x}")
        if not self.limits.contains(x[:n]):
            raise ValueError(f"start position {x[:n]} cm is outside the workspace "
                             f"{self.limits.workspace}")
        self._x = x
        self._k = 0
        self._acc = np.zeros(n)
        self._flags = Intervention.NONE
        self.filter.reset_counters()
        return self.state

    @property
    def time(self) -> float:
        return self._k * self.dt

    @property
    def state(self) -> PlantState:
        n = self.n_dims
        return PlantState(self.time, self._x[:n].copy(), self._x[n:].copy(), self._acc.copy(),
                          self._flags, None)

    def step(self, ref: Setpoint | None) -> PlantState:
        """Advance one control period tracking ``ref`` (None: no fresh command, brake and
        hold)."""
        n = self.n_dims
        pos, vel = self._x[:n], self._x[n:]
        request = None if ref is None else tracking_acceleration(pos, vel, ref, self.gains)
        cmd = self.filter(pos, vel, request)
        self._x = self.A @ self._x + self.B @ cmd.acc
        self._k += 1
        self._acc = cmd.acc
        self._flags = cmd.flags
        return self.state

    def run(self, traj: Trajectory, start=None) -> PlantRun:
        """Reset at ``start`` (default the trajectory's first position, at rest) and track
        ``traj`` (its ``dt`` must be this plant's)."""
        return run_plant(self, traj, start)
