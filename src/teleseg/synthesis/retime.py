"""Executing a synthesized motion ``s`` times faster (the paper's catch-up, s = 2), within limits.

What is re-timed is the **reference**, not the output: the predicted HSMM state runs are
shortened by ``s`` (:func:`.reference.compress_states`), the reference velocities multiplied by
``s`` and the covariances transformed to match (:func:`.reference.state_targets`), and the LQT is
solved again on the shorter horizon; ``r`` is divided by ``s^4`` (accelerations are ``s^2``
larger). The result follows the same path in ``1/s`` of the time.

Limits (:class:`Limits`, norms of velocity in cm/s and acceleration in cm/s^2):

1. Feasibility first. The nominal (1x) motion from the same initial state is synthesized; a
   motion compressed by ``s`` has ``s`` times its velocities and ``s^2`` times its
   accelerations, so ``s_max = min(v_max / v_peak, sqrt(a_max / a_peak))``. A request
   ``s > s_max`` raises :class:`InfeasibleSpeedup` naming ``s_max`` (``on_infeasible="raise"``),
   or runs at ``s_max`` (``"fastest"``: the fastest feasible speed-up not above the request).
2. Then safety. The faster motion is rolled out with
   :func:`.trajectory.rollout_limited`, which scales back any control beyond ``a_max`` and any
   step that would exceed ``v_max``, so the output respects both bounds whatever the rounding of
   the compressed horizon does; ``Trajectory.n_clipped`` says how often that was needed
   (normally 0 or a few steps at the estimated ``s_max``).
"""

from __future__ import annotations

import numpy as np

from teleseg.data.features import time_normalize
from teleseg.models.hsmm import HSMMParams

from .reference import (
    DEFAULT_R,
    _check_alpha,
    _check_positive,
    _horizon,
    _sequence,
    _structure_of,
    synthesize_predicted,
)
from .trajectory import InfeasibleSpeedup, Limits, Trajectory

ON_INFEASIBLE = ("raise", "fastest")

__all__ = ["InfeasibleSpeedup", "Limits", "feasible_speedup", "synthesize_fast",
           "time_normalized_distance"]


def feasible_speedup(nominal: Trajectory, limits: Limits) -> float:
    """Largest speed-up of ``nominal`` within ``limits`` by the time-scaling law
    (velocity x s, acceleration x s^2), relative to ``nominal.speedup``."""
    return limits.max_speedup(nominal.peak_speed, nominal.peak_acceleration)


def synthesize_fast(params: HSMMParams, alpha, x0, dt: float, speedup: float = 2.0,
                    limits: Limits | None = None, n_steps: int | None = None,
                    r: float = DEFAULT_R, kinds=("pos", "vel"), t0: float = 0.0,
                    on_infeasible: str = "raise") -> Trajectory:
    """Synthesize the rest of a letter ``speedup`` times faster than demonstrated.

    Parameters
    ----------
    params, alpha, x0, dt, n_steps, r, kinds, t0
        As :func:`.reference.synthesize` (``n_steps`` is the nominal, 1x horizon).
    speedup : float
        Requested ``s`` (> 0).
    limits : Limits, optional
        Velocity and acceleration bounds; None: no check.
    on_infeasible : {"raise", "fastest"}
        What to do when ``s`` exceeds the largest feasible speed-up.

    Returns
    -------
    Trajectory
        ``round(n_steps / s) + 1`` samples, ``speedup`` the ``s`` actually used.

    Raises
    ------
    InfeasibleSpeedup
        ``s`` cannot be met within ``limits`` (``on_infeasible="raise"``); the message and
        ``.feasible`` give the largest feasible ``s``.
    """
    if on_infeasible not in ON_INFEASIBLE:
        raise ValueError(f"on_infeasible must be one of {ON_INFEASIBLE}, got {on_infeasible!r}")
    speedup = _check_positive("speedup", speedup)
    alpha = _check_alpha(params, alpha)
    st = _structure_of(params)  # once, for the horizon and the prediction
    future = _sequence(params, alpha, _horizon(params, alpha, n_steps, st), st)
    if limits is not None:
        nominal = synthesize_predicted(params, alpha, future, x0, dt, r, kinds, t0)
        s_max = feasible_speedup(nominal, limits)
        if speedup > s_max * (1 + 1e-9):
            if on_infeasible == "raise":
                raise InfeasibleSpeedup(
                    speedup, s_max,
                    f"nominal peak speed {nominal.peak_speed:.3g} cm/s and acceleration "
                    f"{nominal.peak_acceleration:.3g} cm/s^2; limits v_max {limits.v_max:.3g}"
                    f" cm/s, a_max {limits.a_max:.3g} cm/s^2")
            speedup = s_max
    return synthesize_predicted(params, alpha, future, x0, dt, r, kinds, t0, speedup, limits)


def time_normalized_distance(a: np.ndarray, b: np.ndarray, n: int = 200) -> float:
    """Mean distance between two paths ``(Na, d)`` and ``(Nb, d)`` after resampling both
    linearly in normalised time ``[0, 1]`` to ``n`` samples (compares a motion with its
    ``s``-times-faster version)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.linalg.norm(time_normalize(a, n) - time_normalize(b, n), axis=-1).mean())
