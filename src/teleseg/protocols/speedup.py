"""The speed-up on demand: the least speed-up that hides the delay the Edge measures.

A fixed speed-up (the paper's 2x) runs every autonomous motion as fast as allowed, whatever
the delay: at 0.25 s one way, a letter's last two seconds at twice the operator's speed hide
a whole second where a quarter was needed, at four times the accelerations and eight times
the jerk of the operator's motion (a motion ``s`` times faster has ``s^2`` times the
accelerations and ``s^3`` the jerk). With ``speedup_mode="fit"`` the Edge asks, when it plans:

- the robot is at progress ``p`` (operator time along the letter) and the operator, by the
  command's operator time plus its age, at ``p + lag``: ``lag`` is the delay measured on this
  very command (and what the robot lost waiting or following);
- the rest of the letter lasts ``N`` at the operator's tempo: the 5 % quantile of the model's
  remaining duration from ``p`` (its mean less 1.645 standard deviations of the states'
  fitted durations: an operator who finishes early must not leave the robot behind); for a
  super-node's meta-segment, the shortest of its letters';
- at speed-up ``s`` the robot is done ``P / s`` from now (``P`` the plan's own length, the
  model's mean remaining duration), the operator ``N - lag`` from now; the least ``s`` with
  the robot done ``margin_s`` earlier is ``P / (N - lag - margin_s)``, clipped to
  ``[1, s_max]`` (``s_max``: the command's speed-up,
  the configured maximum; the synthesizer may still lower it to what the robot's limits
  allow). When the delay cannot be hidden (``N <= lag + margin_s``) it is ``s_max``.

The speed-up is relative to the operator's tempo: the plan is synthesized from the models of
that tempo (the command's ``tempo``), so 1 is the operator's own speed.
"""

from __future__ import annotations

import numpy as np

from ..synthesis.reference import expected_remaining_steps
from .timeline import alpha_at

SHORT_QUANTILE_Z = 1.645
"""The remaining duration ``N`` the fit plans for is its 5 % quantile, not its mean: ``N`` less
1.645 standard deviations of the states' fitted durations (training data). With the mean, an
operator who finishes the letter sooner than the model expects (on 2Dletters the states' mean
durations of "I" add up to 3.8 s, its demonstrations last 3.3 s) leaves the robot behind."""


def remaining_spread_steps(params, alpha) -> float:
    """Standard deviation (samples) of the remaining duration: the current segment's residual
    under ``alpha`` and the states still to come, each with its duration's variance (along the
    transitions, ``V_j = sum_k A_jk (var_k + V_k)``; the spread of which branch is taken is not
    counted)."""
    A = np.asarray(params.transition_matrix, dtype=float)
    pmf = np.asarray(params.duration_pmf, dtype=float)
    alpha = np.asarray(alpha, dtype=float)
    K, D = pmf.shape
    d = np.arange(1, D + 1)
    mean = pmf @ d
    var = np.clip(pmf @ d**2 - mean**2, 0.0, None)
    absorbing = np.abs(np.diag(A) - 1.0) <= 1e-12
    Ao = np.where(absorbing[:, None], 0.0, A)
    try:
        V = np.linalg.solve(np.eye(K) - Ao, Ao @ var)
    except np.linalg.LinAlgError:
        return 0.0
    a = alpha / max(alpha.sum(), 1e-300)
    r = np.arange(alpha.shape[1])
    rest_var = max(float((a.sum(0) @ r**2) - (a.sum(0) @ r) ** 2), 0.0)
    return float(np.sqrt(max(rest_var + float(a.sum(-1) @ V), 0.0)))


def least_speedup(remaining_s: float, lag_s: float, s_max: float,
                  margin_s: float = 0.2, operator_remaining_s: float | None = None) -> float:
    """``N / (M - lag - margin)`` clipped to ``[1, s_max]`` (``s_max`` when nothing smaller
    hides the lag): ``N`` (``remaining_s``) how long the robot's plan of the rest lasts at the
    operator's speed, ``M`` (``operator_remaining_s``, default ``N``) how long the operator may
    take for it."""
    if not (np.isfinite(s_max) and s_max > 0):
        raise ValueError(f"s_max must be a positive number, got {s_max!r}")
    hi = max(float(s_max), 1.0)
    m = remaining_s if operator_remaining_s is None else operator_remaining_s
    free = m - lag_s - margin_s
    if not np.isfinite(free) or free <= 0:
        return float(s_max)
    return float(min(max(remaining_s / free, 1.0), hi))


def fit_speedup(bank, msg, params, alpha, start: float, lag_s: float, s_max: float,
                margin_s: float = 0.2) -> float:
    """The speed-up of one plan in ``fit`` mode (module docstring): ``params``/``alpha`` the
    plan's model and state at progress ``start``; ``lag_s`` how far the operator is ahead."""
    from ..cloud.tree import node_members

    members = node_members(msg.letter)
    if members is None:
        plan, short = expected_remaining_steps(params, alpha), short_remaining_steps(params, alpha)
    else:  # a meta-segment: the rest of its shortest letter
        from .edge import plan_model

        ps = [(p, alpha_at(p, msg.entries, start, bank.dt))
              for p in (plan_model(bank, m, msg.tempo) for m in members)]
        plan = min(expected_remaining_steps(p, a) for p, a in ps)
        short = min(short_remaining_steps(p, a) for p, a in ps)
    # the plan lasts the model's mean remaining duration (the synthesizer's reference); the
    # operator may be done by its short quantile
    return least_speedup(float(plan) * bank.dt, float(lag_s), s_max, margin_s,
                         operator_remaining_s=float(short) * bank.dt)


def short_remaining_steps(params, alpha, z: float = SHORT_QUANTILE_Z) -> float:
    """The remaining duration's lower quantile (samples, at least one): the mean less ``z``
    standard deviations (:data:`SHORT_QUANTILE_Z`)."""
    n = expected_remaining_steps(params, alpha)
    return max(n - z * remaining_spread_steps(params, alpha), 1.0)
