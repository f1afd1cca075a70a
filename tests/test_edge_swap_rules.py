"""A plan computed off the control thread is swapped in where the robot is by then
(protocols.edge.Edge._swap): at the plan's point nearest to the robot, its clock moved to
that point, when that point is within ``swap_tolerance_cm`` (0.25 cm by default); else it
is planned again from the robot's actual state."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.protocols import Edge, Message
from tests.test_edge_rules import DeferredPlanner


def _letter(seq, t=0.0):
    return Message("letter", seq, t, ttl=100.0, t_op=t, letter="O", entries=(0.0,),
                   speedup=2.0)


def _edge(bank, **kw):
    planner = DeferredPlanner(bank)
    e = Edge(bank, planner=planner, **kw)
    start = bank.hsmm[bank.index("O")].means[0, :2]
    e.reset(start)
    return e, planner, start


def _normal(traj, u):
    """A unit vector across the plan's path at sample ``u``."""
    d = traj.positions[u + 1] - traj.positions[u]
    n = np.array([-d[1], d[0]])
    return n / np.linalg.norm(n)


def test_a_plan_computed_elsewhere_starts_at_its_point_nearest_the_robot(small_bank):
    """Its clock moved so that the plan goes on from where the robot is."""
    e, planner, start = _edge(small_bank)
    e.on_message(0.0, _letter(1))
    assert e.plan is None and e.job is not None  # the robot holds while it is computed
    planner.run()
    traj = planner._done[0][1]
    # meanwhile the robot moved on along the plan to its sample 12, then 0.1 cm across it;
    # it is looked for up to twice the plan's clock (+ 8 samples) ahead
    k = 12
    now = k * traj.dt
    pos = traj.positions[k] + 0.1 * _normal(traj, k)
    e.observe(now, pos, np.zeros(2))
    e.step(now)
    assert e.stats.replans == 0 and e.plan is not None and e.plan.traj is traj
    u = (now - e.plan.t_start) / traj.dt  # the plan's clock moved to the robot's point
    assert u == pytest.approx(k, abs=0.5)
    assert np.linalg.norm(e.plan.sample(u)[0] - pos) <= 0.25


def test_the_robot_may_be_ahead_of_the_plans_clock(small_bank):
    """The robot followed the operator while the plan was computed: at sample 12 when the
    plan's clock says 6, within ``2 x 6 + 8`` samples of the plan's start."""
    e, planner, start = _edge(small_bank)
    e.on_message(0.25, _letter(1, t=0.25))
    planner.run()
    traj = planner._done[0][1]
    now = 0.25 + 6 * traj.dt
    e.observe(now, traj.positions[12], np.zeros(2))
    e.step(now)
    assert e.stats.replans == 0 and e.plan is not None
    assert (now - e.plan.t_start) / traj.dt == pytest.approx(12, abs=0.5)


@pytest.mark.parametrize("tol, replanned", [(None, True), (1.0, False)])
def test_a_robot_further_from_the_plan_than_the_tolerance_is_planned_again(small_bank, tol,
                                                                           replanned):
    kw = {} if tol is None else {"swap_tolerance_cm": tol}
    e, planner, start = _edge(small_bank, **kw)
    e.on_message(0.0, _letter(1))
    planner.run()
    traj = planner._done[0][1]
    pos = traj.positions[3] + 0.5 * _normal(traj, 3)  # 0.5 cm off the path
    e.observe(0.05, pos, np.zeros(2))
    e.step(0.05)
    assert e.stats.replans == int(replanned)
    if replanned:  # a new job from the actual state, still the final letter
        assert e.plan is None and e.job is not None and e.job.final
        np.testing.assert_allclose(e.job.x0[:2], pos)
    else:
        assert e.plan is not None and e.job is None


def test_a_segment_folded_into_a_job_commits_nothing_the_letter_does(small_bank):
    """``kind == "letter" and job.record``: while a plan is computed, a later segment of the
    letter moves its limit only; the letter's own command commits it."""
    e, planner, _ = _edge(small_bank)
    e.on_message(0.0, Message("segment", 1, 0.0, ttl=100.0, t_op=0.0, letter="O",
                              entries=(0.0,), speedup=2.0, segment=1))
    e.on_message(0.01, Message("segment", 2, 0.01, ttl=100.0, t_op=0.01, letter="O",
                               entries=(0.0,), speedup=2.0, segment=3))
    assert e.job.segment == 3 and e.committed_letter is None
    e.on_message(0.02, _letter(3, t=0.02))
    assert e.job.final and e.committed_letter == "O" and len(planner.jobs) == 1


@pytest.mark.parametrize("t_req", [0.0, 0.5])
def test_the_robot_is_looked_for_up_to_twice_the_clock_plus_8_samples_ahead(small_bank, t_req):
    """``u_clock = (now - t_start) / dt`` (capped at the plan's limit), the nearest sample
    among ``0 .. 2 u_clock + 8`` and the piece after it: a robot at the furthest point of that
    reach is swapped in; one sample further it is planned again (a tight tolerance)."""
    outcomes = []
    for extra in (0, 1):
        e, planner, start = _edge(small_bank, swap_tolerance_cm=0.01)
        e.on_message(t_req, _letter(1, t=t_req))
        planner.run()
        traj = planner._done[0][1]
        now = t_req + 2 * traj.dt
        u_clock = (now - t_req) / traj.dt  # about 2
        far = int(2 * u_clock + 8) + 1
        assert far < traj.n_steps - 2
        e.observe(now, traj.positions[far + extra], np.zeros(2))
        e.step(now)
        outcomes.append(e.stats.replans)
    assert outcomes == [0, 1]


def test_a_robot_exactly_at_the_tolerance_is_swapped_in(small_bank):
    """``distance > swap_tolerance_cm`` plans again, so a robot exactly at the tolerance from
    the plan's nearest point is still swapped in."""
    from teleseg.protocols.edge import Plan

    e, planner, start = _edge(small_bank)
    e.on_message(0.0, _letter(1))
    planner.run()
    job, traj = planner._done[0]
    pos = traj.positions[3] + 0.2 * _normal(traj, 3)
    now = 0.05
    # the nearest point as the swap finds it, on the same plan
    plan = Plan(traj, job.request_time, job.start, job.start + 1.0, "letter", "O", final=True)
    u_clock = min((now - plan.t_start) / traj.dt, plan.u_of(plan.limit))
    u = plan.nearest_point(pos, plan.nearest_u(pos, u_clock, back=u_clock, ahead=u_clock + 8))
    e.swap_tolerance_cm = float(np.linalg.norm(plan.sample(u)[0] - pos))
    assert 0.1 < e.swap_tolerance_cm < 0.25
    e.observe(now, pos, np.zeros(2))
    e.step(now)
    assert e.stats.replans == 0 and e.plan is not None and e.plan.traj is traj
