"""The Edge's plan bookkeeping (protocols.edge.Plan): progress along a plan, its inverse and
the release limits, on a hand-made trajectory (rules mutation testing found unguarded)."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.protocols.edge import Plan
from teleseg.synthesis.trajectory import Trajectory


def _plan(n=10, states=None, progress0=1.0, progress_end=3.0):
    x = np.linspace(0.0, float(n), n + 1)
    pos = np.column_stack([x, np.zeros(n + 1)])
    st = np.asarray(states if states is not None else np.zeros(n + 1, int))
    traj = Trajectory(0.01 * np.arange(n + 1), pos, np.zeros_like(pos), np.zeros((n, 2)), st,
                      0.01)
    return Plan(traj, 0.0, progress0, progress_end, "letter", "O")


def test_progress_runs_linearly_from_start_to_end_of_the_plan():
    """``progress0 + (progress_end - progress0) * u / n``, with ``n`` at least 1."""
    p = _plan()
    assert p.progress_of(0) == 1.0 and p.progress_of(10) == 3.0
    assert p.progress_of(5) == pytest.approx(2.0) and p.progress_of(2.5) == pytest.approx(1.5)
    empty = _plan(n=0, progress0=1.0, progress_end=1.5)  # no steps: n counts as 1
    assert empty.progress_of(1) == pytest.approx(1.5)


def test_u_of_inverts_progress_and_clips_to_the_plan():
    """``u_of``: the plan sample at a progress, within ``[0, n]``; inf is the end; a plan of
    no span is at its start."""
    p = _plan()
    for u in (0.0, 2.5, 7.0, 10.0):
        assert p.u_of(p.progress_of(u)) == pytest.approx(u)
    assert p.u_of(0.0) == 0.0 and p.u_of(5.0) == 10.0  # before the start, past the end
    assert p.u_of(np.inf) == 10.0
    assert _plan(progress0=2.0, progress_end=2.0).u_of(2.5) == 0.0


def test_state_limit_is_the_progress_where_the_last_released_state_ends():
    """``state_limit(k)``: progress at the first sample past state ``k``; inf once ``k`` is
    the plan's last state (the whole plan is released)."""
    states = [0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2]  # state 0 ends after sample 2
    p = _plan(states=states)
    assert p.state_limit(0) == pytest.approx(p.progress_of(3))
    assert p.state_limit(1) == pytest.approx(p.progress_of(7))
    assert p.state_limit(2) == np.inf and p.state_limit(5) == np.inf
