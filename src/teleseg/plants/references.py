"""Analytic letter-like test motions as :class:`~teleseg.synthesis.Trajectory`: a circle and a
figure-eight, each drawn once from rest to rest (quintic time scaling of the path parameter, like
a pen stroke), sampled every ``dt``. ``controls[k]`` is the exact acceleration at ``t_k``."""

from __future__ import annotations

import numpy as np

from ..synthesis.replay import min_jerk
from ..synthesis.trajectory import Trajectory

__all__ = ["circle", "figure_eight"]


def _phase(duration: float, dt: float):
    """Quintic rest-to-rest scaling ``s(t)`` from 0 to 1 and its first two derivatives."""
    if not (np.isfinite(duration) and duration > 0 and np.isfinite(dt) and dt > 0):
        raise ValueError(f"duration and dt must be positive, got {duration}, {dt}")
    n = int(round(duration / dt))
    if n < 2:
        raise ValueError(f"duration {duration} s is shorter than two steps of {dt} s")
    t = np.arange(n + 1) * dt
    T = n * dt
    s, ds, dds = min_jerk(t / T)
    return t, s, ds / T, dds / T ** 2


def _trajectory(t, pos, vel, acc, dt, speed) -> Trajectory:
    return Trajectory(t=t, positions=pos, velocities=vel, controls=acc[:-1],
                      states=np.zeros(len(t), dtype=int), dt=dt, speedup=speed)


def circle(radius: float = 8.0, duration: float = 2.0, dt: float = 1 / 500, speed: float = 1.0,
           center=(0.0, 0.0)) -> Trajectory:
    """One counter-clockwise revolution starting and ending at rest at ``center + (radius, 0)``,
    in ``duration / speed`` seconds (cm, s)."""
    t, s, ds, dds = _phase(duration / speed, dt)
    th, w, al = 2 * np.pi * s, 2 * np.pi * ds, 2 * np.pi * dds
    c, sn = np.cos(th), np.sin(th)
    pos = np.asarray(center, float) + radius * np.stack([c, sn], -1)
    vel = radius * np.stack([-sn * w, c * w], -1)
    acc = radius * np.stack([-c * w * w - sn * al, -sn * w * w + c * al], -1)
    return _trajectory(t, pos, vel, acc, dt, speed)


def figure_eight(size: float = 8.0, duration: float = 3.0, dt: float = 1 / 500,
                 speed: float = 1.0, center=(0.0, 0.0)) -> Trajectory:
    """Lemniscate of Gerono ``(size sin th, size sin th cos th)``, ``th`` from 0 to 2 pi, from
    rest at ``center`` back to rest there, in ``duration / speed`` seconds (cm, s)."""
    t, s, ds, dds = _phase(duration / speed, dt)
    th, w, al = 2 * np.pi * s, 2 * np.pi * ds, 2 * np.pi * dds
    sn, c = np.sin(th), np.cos(th)
    s2, c2 = np.sin(2 * th), np.cos(2 * th)
    pos = np.asarray(center, float) + size * np.stack([sn, s2 / 2], -1)
    vel = size * np.stack([c * w, c2 * w], -1)
    acc = size * np.stack([-sn * w * w + c * al, -2 * s2 * w * w + c2 * al], -1)
    return _trajectory(t, pos, vel, acc, dt, speed)
