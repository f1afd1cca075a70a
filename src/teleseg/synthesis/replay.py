"""Protocol I replay (paper section 5.1, eq. 7): pre-stored segments executed faster.

The Edge holds each letter's :class:`~teleseg.models.segments.SegmentModel`. When told (or
when it finds, eq. 7: the waypoint nearest the robot, :func:`nearest_waypoint`) which segment
comes next, it replays that segment's template ``s`` times faster from wherever the robot
actually is:

* **Time law.** The template has ``d + 1`` samples (``d = durations[i]`` steps at ``dt``). It is
  executed in ``N = ceil(d / s)`` steps (so the speed-up used is ``d / N``, at most ``s``), at
  template times ``tau(k) = d * sigma(k / N)``. ``time_law="uniform"`` (default):
  ``sigma(u) = u``, the demonstration's own timing compressed by ``s`` (a segment between two
  stationary points already starts and ends nearly at rest); ``"minjerk"``:
  ``sigma(u) = 10u^3 - 15u^4 + 6u^5``, which also starts and ends exactly at rest. The path
  between template samples is a cubic spline (C2: smooth velocities and accelerations, given
  analytically by the chain rule).
* **Offset.** ``delta = x_robot - template[0]`` is blended out with the min-jerk weight
  ``1 - beta(k / N)``: the motion starts exactly at the robot, ends exactly at the segment's end
  waypoint, and the blend adds no velocity at either end.
* **Limits.** Peak speed and acceleration of the result are checked against :class:`Limits`;
  if they are exceeded, the largest feasible speed-up is found by bisection on ``s`` and either
  reported (:class:`InfeasibleSpeedup`, ``on_infeasible="raise"``) or used (``"fastest"``).
  Positions are not clipped: that would bend the pre-stored path.
"""

from __future__ import annotations

import numpy as np

from teleseg.models.segments import SegmentModel

from .trajectory import InfeasibleSpeedup, Limits, Trajectory

TIME_LAWS = ("uniform", "minjerk")
ON_INFEASIBLE = ("raise", "fastest")


def nearest_waypoint(model: SegmentModel, x) -> int:
    """Eq. (7): index of the cluster centroid nearest to position ``x`` (n_dims,)."""
    x = np.asarray(x, dtype=float)
    if x.shape != (model.n_dims,):
        raise ValueError(f"x must have shape ({model.n_dims},), got {x.shape}")
    return int(np.argmin(((model.waypoints - x) ** 2).sum(-1)))


def min_jerk(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``beta(u) = 10u^3 - 15u^4 + 6u^5`` and its first two derivatives."""
    b = u ** 3 * (10 - 15 * u + 6 * u ** 2)
    db = 30 * u ** 2 * (1 - u) ** 2
    ddb = 60 * u * (1 - u) * (1 - 2 * u)
    return b, db, ddb


#: The most control steps one replay may take (about 28 minutes at 60 Hz): the search for a
#: feasible speed-up goes no slower, and limits that no replay within it meets are infeasible
MAX_REPLAY_STEPS = 100_000


def _n_steps(d: int, speedup: float) -> int:
    """Control steps of a replay of ``d`` template steps at ``speedup``: all that a replay
    depends on of the speed-up."""
    return max(1, int(np.ceil(d / speedup - 1e-9)))


def _spline(template: np.ndarray):
    """The template's cubic spline (None for a one-step segment, a straight line)."""
    if template.shape[0] - 1 < 2:
        return None
    # imported here: scipy.interpolate costs every process that imports the protocols
    # about a second at start (the Edge, which replays, imports it when it starts)
    from scipy.interpolate import CubicSpline

    return CubicSpline(np.arange(template.shape[0]), template, axis=0)


def _replay(template: np.ndarray, start: np.ndarray, dt: float, speedup: float,
            time_law: str, spline=None) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    d = template.shape[0] - 1
    N = _n_steps(d, speedup)
    u = np.arange(N + 1) / N
    T = N * dt  # duration of the replay
    if time_law == "uniform":
        sig, dsig, ddsig = u, np.ones_like(u), np.zeros_like(u)
    else:
        sig, dsig, ddsig = min_jerk(u)
    tau = d * sig
    dtau = d * dsig / T  # template samples per second
    ddtau = d * ddsig / T ** 2
    if d >= 2:
        spline = _spline(template) if spline is None else spline
        p, dp, ddp = spline(tau), spline(tau, 1), spline(tau, 2)
    else:  # a one-step segment: the straight line
        p = template[0] + np.outer(tau, template[-1] - template[0])
        dp = np.broadcast_to(template[-1] - template[0], p.shape)
        ddp = np.zeros_like(p)
    pos = p
    vel = dp * dtau[:, None]
    acc = ddp * dtau[:, None] ** 2 + dp * ddtau[:, None]
    delta = start - template[0]
    if np.any(delta):
        b, db, ddb = min_jerk(u)
        pos = pos + np.outer(1 - b, delta)
        vel = vel - np.outer(db / T, delta)
        acc = acc - np.outer(ddb / T ** 2, delta)
    return pos, vel, acc, d / N


def _peaks(vel: np.ndarray, acc: np.ndarray) -> tuple[float, float]:
    return (float(np.sqrt((vel[1:] ** 2).sum(-1)).max()),
            float(np.sqrt((acc ** 2).sum(-1)).max()))


def replay_segment(model: SegmentModel, i: int, x_robot, speedup: float = 2.0,
                   limits: Limits | None = None, t0: float = 0.0, time_law: str = "uniform",
                   on_infeasible: str = "raise") -> Trajectory:
    """Replay segment ``i``'s template ``speedup`` times faster, starting at the robot.

    Parameters
    ----------
    model : SegmentModel of the letter
    i : int
        Segment index, ``0 <= i < model.n_segments`` (from waypoint ``i`` to ``i + 1``).
    x_robot : array, shape (n_dims,)
        The robot's actual position (cm).
    speedup : float
        Requested ``s > 0``.
    limits : Limits, optional
    t0 : float
        Time stamp of the first sample.
    time_law : {"uniform", "minjerk"}
    on_infeasible : {"raise", "fastest"}

    Returns
    -------
    Trajectory
        ``N + 1`` samples at ``model.dt``; ``controls`` the accelerations at samples
        ``0..N-1``; ``states`` all ``i``; ``speedup`` the one used (``d / N``).

    Raises
    ------
    InfeasibleSpeedup
        With ``on_infeasible="raise"`` when the replay at ``speedup`` exceeds ``limits``.
    """
    if time_law not in TIME_LAWS:
        raise ValueError(f"time_law must be one of {TIME_LAWS}, got {time_law!r}")
    if on_infeasible not in ON_INFEASIBLE:
        raise ValueError(f"on_infeasible must be one of {ON_INFEASIBLE}, got {on_infeasible!r}")
    if int(i) != i or not 0 <= i < model.n_segments:
        raise ValueError(f"segment index must be in 0..{model.n_segments - 1}, got {i}")
    if not (np.isfinite(speedup) and speedup > 0):
        raise ValueError(f"speedup must be a positive number, got {speedup}")
    start = np.asarray(x_robot, dtype=float)
    if start.shape != (model.n_dims,) or not np.all(np.isfinite(start)):
        raise ValueError(f"x_robot must be a finite position of shape ({model.n_dims},), got "
                         f"{start.shape}")
    template = np.asarray(model.templates[int(i)], dtype=float)
    dt = float(model.dt)

    # the replay depends on the speed-up only through its number of steps, and the spline
    # not at all: the bisection below (40 rounds) computes each step count once, on one
    # spline (it built a spline and a replay per round: about 40 ms on the Edge's control
    # thread, 10 control periods)
    spline, done = _spline(template), {}
    d = template.shape[0] - 1

    def run(s):
        n = _n_steps(d, s)
        if n not in done:
            done[n] = _replay(template, start, dt, s, time_law, spline)
        return done[n]

    pos, vel, acc, used = run(speedup)
    if limits is not None:
        v, a = _peaks(vel, acc)
        if v > limits.v_max * (1 + 1e-9) or a > limits.a_max * (1 + 1e-9):
            s_max = _max_feasible(run, limits, speedup, lambda s: _n_steps(d, s))
            if on_infeasible == "raise":
                raise InfeasibleSpeedup(
                    speedup, s_max, f"replay of segment {i} reaches {v:.3g} cm/s and "
                    f"{a:.3g} cm/s^2; limits {limits.v_max:.3g} cm/s, {limits.a_max:.3g} cm/s^2")
            if s_max <= 0:
                raise InfeasibleSpeedup(speedup, 0.0, "no speed-up satisfies the limits")
            pos, vel, acc, used = run(s_max)
    N = pos.shape[0] - 1
    return Trajectory(t0 + dt * np.arange(N + 1), pos, vel, acc[:-1], np.full(N + 1, int(i)),
                      dt, float(used), 0)


def _max_feasible(run, limits: Limits, s_hi: float, steps=None, iters: int = 40) -> float:
    """Largest ``s <= s_hi`` (to bisection precision) whose replay is within ``limits``.

    ``s`` is first halved until feasible (a slower replay is gentler), then bisected; 0 if
    nothing is feasible down to ``s_hi / 2^60`` or to the speed-up of a replay of
    :data:`MAX_REPLAY_STEPS` steps (``steps(s)``: a replay's step count at ``s``), whichever
    comes first (each halving doubles the steps)."""
    def ok(s):
        _, vel, acc, _ = run(s)
        v, a = _peaks(vel, acc)
        return v <= limits.v_max * (1 + 1e-9) and a <= limits.a_max * (1 + 1e-9)

    lo, probe = 0.0, float(s_hi)
    for _ in range(60):  # find a feasible lower end
        probe /= 2
        if steps is not None and steps(probe) > MAX_REPLAY_STEPS:
            return 0.0
        if ok(probe):
            lo = probe
            break
    else:
        return 0.0
    hi = lo * 2
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo
