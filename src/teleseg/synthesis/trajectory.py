"""What the Edge executes: a time-stamped trajectory, motion limits, and limit-aware rollout."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _fast, lqt
from .lqt import LQTError, LQTSolution, check_system


class InfeasibleSpeedup(ValueError):
    """A requested speed-up cannot be executed within the motion limits.

    Attributes
    ----------
    requested : float
    feasible : float
        The largest speed-up estimated to respect the limits.
    """

    def __init__(self, requested: float, feasible: float, detail: str = "") -> None:
        self.requested = float(requested)
        self.feasible = float(feasible)
        msg = (f"speed-up s = {self.requested:.4g} exceeds the limits; the largest feasible "
               f"speed-up is s = {self.feasible:.4g}")
        super().__init__(msg + (f" ({detail})" if detail else ""))


@dataclass(frozen=True)
class Limits:
    """Bounds on the Euclidean norms of the velocity (cm/s) and acceleration (cm/s^2)."""

    v_max: float = np.inf
    a_max: float = np.inf

    def __post_init__(self) -> None:
        for name in ("v_max", "a_max"):
            v = getattr(self, name)
            try:
                ok = float(v) > 0
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise ValueError(f"Limits.{name} must be a positive number (inf for none), "
                                 f"got {v!r}")

    def max_speedup(self, peak_speed: float, peak_acceleration: float) -> float:
        """Largest ``s`` with ``s * peak_speed <= v_max`` and ``s^2 * peak_acc <= a_max``
        (how velocity and acceleration scale when a motion is compressed in time by ``s``)."""
        s = np.inf
        if peak_speed > 0:
            s = min(s, self.v_max / peak_speed)
        if peak_acceleration > 0:
            s = min(s, np.sqrt(self.a_max / peak_acceleration))
        return float(s)

    def satisfied_by(self, traj: Trajectory, rtol: float = 1e-9) -> bool:
        return (traj.peak_speed <= self.v_max * (1 + rtol)
                and traj.peak_acceleration <= self.a_max * (1 + rtol))


@dataclass(frozen=True)
class Trajectory:
    """A synthesized or replayed motion, sampled every ``dt``.

    Attributes
    ----------
    t : array, shape (N + 1,)
        Time stamps (s); ``t[0]`` is the time of the initial state.
    positions : array, shape (N + 1, n_dims)
        cm.
    velocities : array, shape (N + 1, n_dims)
        cm/s.
    controls : array, shape (N, n_dims)
        Acceleration (cm/s^2) held over ``[t_k, t_k+1)`` (the double integrator's input).
    states : int array, shape (N + 1,)
        HSMM state of the reference at each sample (synthesis), or the segment index (replay).
    dt : float
        Seconds between samples.
    speedup : float
        Time compression relative to the nominal (demonstrated) motion; 1 for none.
    n_clipped : int
        Steps at which a control was modified to respect :class:`Limits` (0: none).
    """

    t: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    controls: np.ndarray
    states: np.ndarray
    dt: float
    speedup: float = 1.0
    n_clipped: int = 0

    @property
    def n_steps(self) -> int:
        return self.controls.shape[0]

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def peak_speed(self) -> float:
        """Largest speed after the initial sample (cm/s); the initial one is given, not made."""
        v = self.velocities[1:]
        return float(np.sqrt((v * v).sum(-1)).max()) if len(v) else 0.0

    @property
    def peak_acceleration(self) -> float:
        u = self.controls
        return float(np.sqrt((u * u).sum(-1)).max()) if len(u) else 0.0

    @property
    def state(self) -> np.ndarray:
        """(N + 1, 2 n_dims) ``[pos, vel]`` per sample, the double integrator's state."""
        return np.concatenate([self.positions, self.velocities], axis=-1)


def rollout_limited(sol: LQTSolution, A, B, x0, n_dims: int, limits: Limits
                    ) -> tuple[np.ndarray, np.ndarray, int]:
    """Run the law of ``sol`` on a double integrator (state ``[pos, vel]``, control the
    acceleration) so that ``||u_t|| <= a_max`` and ``||v_t|| <= v_max`` at every step.

    At each step the law's output is scaled back onto the acceleration ball; if the next
    velocity would leave the velocity ball it is projected onto it and the control recomputed
    (``u = (v_next - v) / dt``). Projection onto a convex set containing the current velocity is
    non-expansive, so the recomputed control is no larger than before and the acceleration bound
    still holds. An initial velocity above ``v_max`` is brought down at no more than ``a_max``.
    The feedback acts on the actual (modified) states: the loop stays closed. Compiled where
    numba imports (:func:`._fast.limited_loop`, :data:`.lqt.USE_KERNEL`).

    Returns
    -------
    x : array, shape (T + 1, 2 n_dims)
    u : array, shape (T, n_dims)
    n_clipped : int
        Number of steps whose control was modified.
    """
    A, B = check_system(A, B)
    n, m = B.shape
    if n != 2 * n_dims or m != n_dims:
        raise LQTError(f"rollout_limited needs a double integrator with state (2 n_dims,) and "
                       f"control (n_dims,), got B {B.shape} for n_dims {n_dims}")
    dt = float(B[n_dims, 0])  # vel' = vel + dt u
    expect = np.kron(np.array([[dt * dt / 2], [dt]]), np.eye(n_dims))
    if not (dt > 0 and np.allclose(B, expect, rtol=1e-12, atol=0)):
        raise LQTError("rollout_limited needs B of double_integrator(dt, n_dims, order=2)")
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (n,):
        raise LQTError(f"x0 must have shape ({n},), got {x0.shape}")
    return limited_loop(sol.K, sol.k, A, B, x0, n_dims, dt, limits)


def limited_loop(K: np.ndarray, k: np.ndarray, A: np.ndarray, B: np.ndarray, x0: np.ndarray,
                 n_dims: int, dt: float, limits: Limits) -> tuple[np.ndarray, np.ndarray, int]:
    """:func:`rollout_limited` of the law ``u_t = k_t - K_t x_t`` on checked input (``A``,
    ``B`` those of ``double_integrator(dt, n_dims)``)."""
    T, m, n = K.shape
    x = np.empty((T + 1, n))
    u = np.empty((T, m))
    x[0] = x0
    a_max, v_max = float(limits.a_max), float(limits.v_max)
    if lqt.USE_KERNEL:
        clipped = _fast.limited_loop(np.ascontiguousarray(A), np.ascontiguousarray(B),
                                     np.ascontiguousarray(K), np.ascontiguousarray(k), x, u,
                                     int(n_dims), dt, a_max, v_max)
        return x, u, int(clipped)
    clipped = 0
    xt = x[0]
    for t in range(T):
        ut = k[t] - K[t] @ xt
        changed = False
        na = np.sqrt(ut @ ut)
        if na > a_max:
            ut = ut * (a_max / na)
            changed = True
        v = xt[n_dims:]
        vn = v + dt * ut
        sv = np.sqrt(vn @ vn)
        if sv > v_max:
            ut = (vn * (v_max / sv) - v) / dt
            na = np.sqrt(ut @ ut)
            if na > a_max:  # only when the current velocity is itself above v_max
                ut = ut * (a_max / na)
            changed = True
        clipped += changed
        u[t] = ut
        xt = A @ xt + B @ ut
        x[t + 1] = xt
    return x, u, clipped
