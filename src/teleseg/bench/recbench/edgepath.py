"""Fig. 7's synthesis error two ways: from the Remote's full belief (the paper's figure, as the
benchmark has always measured it) and on the path the Edge really takes.

The belief-based figure synthesizes the rest of the letter from the filter's whole forward
variable ``alpha`` (a distribution over state and remaining duration) over the demonstration's
true remaining length ``T - n``: two things the Edge never has. The Edge receives a *timeline*
(the operator times at which the letter's states began, :mod:`teleseg.protocols.timeline`),
rebuilds a point-mass ``alpha`` from it at its own progress, and plans over its own horizon,
the expected remaining duration (:class:`teleseg.protocols.edge.PlanJob`).
:func:`edge_plan` builds exactly that plan with the Edge's own code, at speed-up 1 (Fig. 7
compares paths at the operator's pace; a plan at speed-up ``s`` follows the same path in
``1 / s`` of the time).

Both figures are eq. 18, the mean per-sample distance between the plan and the operator's rest
of the letter. The Edge's horizon need not be the operator's: :func:`path_error` then holds the
shorter motion at its last point (the robot waits at the end of its plan; the operator's pen
is up) and averages over the longer, so a plan that stops early is not rewarded for it. Where
the horizons agree this is the plain per-sample mean, the belief-based figure's formula.
"""

from __future__ import annotations

import numpy as np

from ...protocols.edge import PlanJob
from ...protocols.messages import Message
from ...protocols.timeline import entries_from_states
from ...synthesis.reference import synthesize

EDGE_SPEEDUP = 1.0
"""Speed-up of the Edge's plan in the benchmark (the path, at the operator's pace)."""


def path_error(plan: np.ndarray, rest: np.ndarray) -> float:
    """Eq. 18 between a plan's samples after its start, ``plan`` (h, d), and the operator's
    rest of the letter, ``rest`` (R, d): the mean distance per sample over ``max(h, R)``
    samples, the shorter of the two held at its last point."""
    plan, rest = np.asarray(plan, float), np.asarray(rest, float)
    if plan.ndim != 2 or rest.ndim != 2 or plan.shape[1] != rest.shape[1]:
        raise ValueError(f"plan (h, d) and rest (R, d) expected, got {plan.shape} and "
                         f"{rest.shape}")
    if len(plan) == 0 or len(rest) == 0:
        raise ValueError("plan and rest need at least one sample each")
    n = max(len(plan), len(rest))
    a = np.concatenate([plan, np.repeat(plan[-1:], n - len(plan), axis=0)])
    b = np.concatenate([rest, np.repeat(rest[-1:], n - len(rest), axis=0)])
    return float(np.linalg.norm(a - b, axis=-1).mean())


def belief_error(params, alpha, x0, rest: np.ndarray, dt: float, kinds) -> float:
    """The belief-based figure: the rest of the letter synthesized from the filter's whole
    ``alpha`` over the operator's true remaining length ``len(rest)``."""
    tr = synthesize(params, alpha, len(rest), x0, dt, kinds=kinds)
    return path_error(tr.positions[1:], rest)


def timeline_message(bank, letter: str, states, times) -> Message:
    """The Remote's letter command after the samples at ``times`` (s): the timeline of
    ``letter`` from its filter's most likely state after each of them, ``states`` (n,)
    (:meth:`teleseg.protocols.remote.Remote.entries`)."""
    entries = entries_from_states(np.asarray(states), np.asarray(times, float), bank.n_states)
    t = float(times[-1])
    return Message("letter", 0, t, t_op=t, letter=letter,
                   entries=tuple(float(e) for e in entries), speedup=EDGE_SPEEDUP)


def edge_plan(bank, letter: str, states, times, x0):
    """The plan an Edge executes when that command arrives while its robot is at ``x0``
    ([pos, vel]) and has followed the samples up to ``times[-1]``: :meth:`PlanJob.compute`
    (the letter's model, ``alpha`` rebuilt from the timeline at the robot's progress, the
    expected remaining duration as horizon), without limits."""
    msg = timeline_message(bank, letter, states, times)
    job = PlanJob(0, msg, msg.t_op, msg.t_op, np.asarray(x0, float), True, None, True)
    return job.compute(bank, None)


def edge_error(bank, letter: str, states, times, x0, rest: np.ndarray) -> float:
    """Eq. 18 on the Edge's path (:func:`edge_plan`) against the operator's ``rest``."""
    tr = edge_plan(bank, letter, states, times, x0)
    return path_error(tr.positions[1:], rest)
