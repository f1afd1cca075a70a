"""The Edge's control tick (protocols.edge.Edge.update / output) at its boundaries: the
deadman and the plans' time-to-live, the end of a plan and the pause at its limit, following
and dead reckoning, a brake and what resumes after it, the replay that waits for its start.
Each test names the rule it guards; times are binary fractions so that the boundaries are
exact."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.protocols import Edge, Message
from teleseg.protocols.edge import Liveness
from teleseg.synthesis.trajectory import Limits


def _sample(seq, t_op, pos, vel=(0.0, 0.0), arrive_ttl=100.0):
    return Message("sample", seq, t_op, ttl=arrive_ttl, t_op=t_op, position=tuple(pos),
                   velocity=tuple(vel))


def _letter(seq, t=0.0, letter="O", ttl=100.0, **kw):
    kw.setdefault("entries", (0.0,))
    return Message(kw.pop("kind", "letter"), seq, t, ttl=ttl, t_op=t, letter=letter,
                   speedup=2.0, **kw)


def _o_edge(bank, **kw):
    e = Edge(bank, Limits(300.0, 1e4), **kw)
    e.reset(bank.hsmm[bank.index("O")].means[0, :2])
    return e


def _tick(e, t):
    r = e.step(t)
    e.observe(t, r.position, r.velocity)
    return r


def test_liveness_needs_a_positive_finite_deadman():
    assert Liveness(deadman_s=1e-3).deadman_s == 1e-3
    for bad in (0.0, -0.1, float("inf"), float("nan")):
        with pytest.raises(ValueError, match="deadman_s"):
            Liveness(deadman_s=bad)


def test_the_deadman_trips_after_more_than_its_time_without_a_sample_beats_do_not_count(
        small_bank):
    """``now - heard > deadman_s`` while following a letter under way; a heartbeat keeps
    plans valid but is not the stream."""
    e = Edge(small_bank, liveness=Liveness(deadman_s=0.125, plans_expire=False))
    e.reset(np.zeros(2))
    e.on_message(0.5, _sample(0, 0.0, (1.0, 0.0)))
    assert _tick(e, 0.5).mode == "follow"
    e.on_message(0.5625, Message("beat", 1, 0.5625))
    assert _tick(e, 0.625).mode == "follow"  # exactly the deadman time: not yet
    r = _tick(e, 0.625 + 1e-6)
    assert r.mode == "brake" and e.stopped == "deadman: no message for 0.125 s while following"
    np.testing.assert_allclose(r.velocity, 0.0)


def test_no_deadman_before_the_first_sample_nor_after_the_end(small_bank):
    """``following``: samples of a letter under way (none yet, or an end received: nothing
    to brake for)."""
    e = Edge(small_bank, liveness=Liveness(deadman_s=0.125))
    e.reset(np.zeros(2))
    e.on_message(0.0, Message("beat", 0, 0.0))
    assert _tick(e, 1.0).mode == "hold" and e.stopped is None  # no sample yet
    e.on_message(1.0, _sample(1, 1.0, (1.0, 0.0)))
    e.on_message(1.0, Message("end", 2, 1.0, t_op=1.0))
    _tick(e, 1.0)
    assert _tick(e, 2.0).mode == "follow" and e.stopped is None


def test_a_plan_runs_while_what_the_remote_said_is_within_its_ttl(small_bank):
    """``plans_expire and now > valid_until``: an autonomous plan brakes once the newest
    fresh message is older than its ttl, not at the ttl itself, and never with
    ``plans_expire=False``."""
    e = _o_edge(small_bank, liveness=Liveness(deadman_s=0.125))
    e.on_message(0.0, _letter(1, ttl=0.25))
    assert _tick(e, 0.125).mode == "plan"
    assert _tick(e, 0.25).mode == "plan"
    r = _tick(e, 0.25 + 1e-6)
    assert r.mode == "brake" and e.stopped.startswith("plan outlived")
    e = _o_edge(small_bank, liveness=Liveness(deadman_s=0.125, plans_expire=False))
    e.on_message(0.0, _letter(1, ttl=0.25))
    assert _tick(e, 0.5).mode == "plan" and e.stopped is None


def test_a_final_plan_ends_at_its_last_sample_and_finishes_the_letter_then(small_bank):
    """At ``u >= n``: hold the plan's last position at rest, progress at the plan's end,
    ``finish_time = t_start + n dt`` (when the plan ended, not the tick that saw it)."""
    e = _o_edge(small_bank)
    e.on_message(0.0, _letter(1))
    plan = e.plan
    n, dt = plan.traj.n_steps, plan.traj.dt
    end = plan.t_start + n * dt
    t = 0.0
    while t + 0.004 < end:
        t += 0.004
        assert _tick(e, t).mode == "plan"
    r = _tick(e, end + 0.003)
    assert e.letter_done and e.plan is None and r.mode == "hold"
    assert e.finish_time == end and r.progress == plan.progress_end
    np.testing.assert_allclose(r.position, plan.traj.positions[-1])
    assert not r.velocity.any() and not r.acceleration.any()
    r = _tick(e, end + 1.0)  # done: holds there
    assert r.mode == "hold" and e.finish_time == end
    np.testing.assert_allclose(r.position, plan.traj.positions[-1])


def test_a_plan_waits_at_its_limit_holding_the_limits_point(small_bank):
    """``u >= u_lim``: the plan pauses at the end of the last released state; the reference
    is the plan's point there, at rest, and the plan's clock waits with the robot."""
    e = _o_edge(small_bank)
    e.on_message(0.0, _letter(1, kind="segment", segment=1))
    plan = e.plan
    u_lim = plan.u_of(plan.limit)
    assert 0 < u_lim < plan.traj.n_steps
    t = 0.0
    while e.mode != "pause":
        t += 0.004
        r = _tick(e, t)
        assert t < 5.0
    point = plan.sample(u_lim)[0]
    for dt_wait in (0.0, 0.004, 0.008):
        r = e.step(t + dt_wait)
        assert r.mode == "hold" and e.mode == "pause"
        np.testing.assert_allclose(r.position, point)
        assert not r.velocity.any() and not r.acceleration.any()
        assert r.progress == pytest.approx(plan.progress_of(u_lim))
        assert plan.t_start == pytest.approx(t + dt_wait - u_lim * plan.traj.dt)


def test_a_late_tick_at_the_limit_still_waits_there_never_runs_unreleased_motion(small_bank):
    """A tick that comes later than the rest of the plan (a stalled control loop) while the
    plan waits at its release limit: still the limit (``u`` clipped to ``u_lim``), not the
    plan's end, which would draw the segments the Remote has not released."""
    e = _o_edge(small_bank)
    e.on_message(0.0, _letter(1, kind="segment", segment=1))
    plan = e.plan
    u_lim = plan.u_of(plan.limit)
    t = 0.0
    while e.mode != "pause":
        t += 0.004
        _tick(e, t)
        assert t < 5.0
    late = t + 2.0 * plan.traj.n_steps * plan.traj.dt  # past the plan's end
    r = e.step(late)
    assert e.mode == "pause" and e.plan is plan and not e.letter_done
    np.testing.assert_allclose(r.position, plan.sample(u_lim)[0])
    assert r.progress == pytest.approx(plan.progress_of(u_lim))
    # and a late tick before the plan pauses: it pauses at the limit as well
    e = _o_edge(small_bank)
    e.on_message(0.0, _letter(1, kind="segment", segment=1))
    r = e.step(2.0 * e.plan.traj.n_steps * e.plan.traj.dt)
    assert e.mode == "pause" and not e.letter_done


def test_a_followed_sample_is_dead_reckoned_for_one_sample_period_at_most(small_bank):
    """Between samples the newest one moves on with its velocity for ``min(now - t0, dt)``;
    once the operator's last sample is followed it stays put."""
    dt = small_bank.dt
    e = Edge(small_bank)
    e.reset(np.zeros(2))
    e.on_message(1.0, _sample(0, 0.5, (1.0, 2.0), (10.0, -4.0)))
    r = e.step(1.0)
    assert r.mode == "follow" and r.progress == 0.5
    np.testing.assert_allclose(r.position, (1.0, 2.0))
    np.testing.assert_allclose(r.velocity, (10.0, -4.0))
    r = e.step(1.0 + 0.25 * dt)
    np.testing.assert_allclose(r.position, (1.0 + 2.5 * dt, 2.0 - dt))
    r = e.step(1.0 + 5 * dt)
    np.testing.assert_allclose(r.position, (1.0 + 10 * dt, 2.0 - 4 * dt))
    # an end later than the sample (its pose unknown): the sample still moves on
    e.on_message(1.0 + 6 * dt, Message("end", 1, 1.0, t_op=0.75))
    r = e.step(1.0 + 6 * dt)
    np.testing.assert_allclose(r.velocity, (10.0, -4.0))
    assert e.finish_time is None
    e = Edge(small_bank)
    e.reset(np.zeros(2))
    e.on_message(1.0, _sample(0, 0.5, (1.0, 2.0), (10.0, -4.0)))
    e.step(1.0)
    e.on_message(1.0 + 6 * dt, Message("end", 1, 1.0, t_op=0.5))  # no newer pose: ends here
    r = e.step(1.0 + 6 * dt)
    assert e.finish_time == 1.0 + 6 * dt  # the last sample is followed: the letter is done
    np.testing.assert_allclose(r.position, (1.0, 2.0))
    assert not r.velocity.any()


def test_a_brake_holds_the_robot_where_it_is_and_only_a_fresh_command_resumes(small_bank):
    """``stop``: once (the first reason stays), at the robot's position with no setpoint
    motion; later samples of the letter are not followed; a fresh command plans again from
    the robot's actual state."""
    e = Edge(small_bank)
    start = small_bank.hsmm[small_bank.index("O")].means[0, :2]
    e.reset(start)
    e.on_message(0.0, _sample(0, 0.0, start))
    _tick(e, 0.0)
    e.observe(0.0, start + 0.5, np.zeros(2))
    e.stop(0.01, "lost the Remote")
    e.stop(0.02, "again")
    assert e.stopped == "lost the Remote" and e.stats.stops == [(0.01, "lost the Remote")]
    r = e.step(0.03)
    assert r.mode == "brake"
    np.testing.assert_allclose(r.position, start + 0.5)
    assert not r.velocity.any() and not r.acceleration.any()
    e.on_message(0.04, _sample(1, 0.04, start + 3.0))
    assert e.stats.after_stop == 1 and e.step(0.05).mode == "brake"
    e.on_message(0.06, _letter(2, t=0.06))
    assert e.stopped is None and e.plan is not None
    np.testing.assert_allclose(e.plan.traj.positions[0], start + 0.5)
    assert _tick(e, 0.07).mode == "plan"
    e.on_message(0.08, _sample(3, 0.08, start + 3.0))  # still not followed after the plan
    assert e.stats.after_stop == 2


def test_a_replay_starts_when_the_robot_reaches_its_start_within_a_nanosecond(small_bank):
    """``progress >= pending[0].t_op - 1e-9``: a Protocol I segment waits until the followed
    samples reach its start time, then replays from the robot."""
    seg = small_bank.segments["O"]
    wp = tuple(tuple(map(float, w)) for w in seg.waypoints[:2])
    e = Edge(small_bank, Limits(300.0, 1e4))
    e.reset(seg.waypoints[0])
    e.on_message(0.0, _sample(0, 0.0, seg.waypoints[0]))
    t_seg = 0.25
    e.on_message(0.0, Message("segment", 1, 0.0, ttl=100.0, t_op=t_seg, letter="O",
                              entries=(0.0,), speedup=2.0, segment=0, waypoints=wp))
    assert _tick(e, 0.0).mode == "follow" and e.pending
    e.on_message(0.1, _sample(2, t_seg - 1e-10, seg.waypoints[0]))
    assert _tick(e, 0.1).mode == "follow"  # this tick follows the sample to the start ...
    r = _tick(e, 0.104)  # ... the next starts the replay
    assert r.mode == "plan" and not e.pending and e.plan.kind == "replay"
    assert e.plan.final == (seg.n_segments == 1)
    # the replay covers the segment's stored duration of the operator's letter
    assert e.plan.progress0 == t_seg
    assert e.plan.progress_end == pytest.approx(t_seg + seg.durations[0] * small_bank.dt)


def test_a_plan_with_nothing_followed_yet_starts_at_the_timelines_first_entry(small_bank):
    """``start = entries[0] if entries else 0.0``: before any sample the robot's progress is
    unknown; the plan starts where the timeline does (its start, or 0 without one)."""
    for entries, start in (((0.375, 0.5), 0.375), ((), 0.0)):
        e = _o_edge(small_bank)
        e.on_message(0.0, _letter(1, entries=entries))
        assert e.plan is not None and e.plan.progress0 == start


def test_the_jitter_buffer_follows_nothing_before_the_first_sample_is_due_then_interpolates(
        small_bank):
    """``due = now - min_delay - buffer``: before the first sample is due nothing is followed;
    between two samples the reference is interpolated, from the first one on; past the
    newest it is the newest."""
    e = Edge(small_bank, jitter_buffer=0.05)
    e.reset(np.zeros(2))
    e.on_message(0.2, _sample(0, 0.0, (0.0, 0.0)))
    e.on_message(0.3, _sample(1, 0.1, (10.0, 0.0)))
    r = e.step(0.24)  # due -0.01: not yet
    assert r.mode == "hold" and e.progress == -np.inf
    r = e.step(0.3)  # due 0.05: halfway between the two samples
    assert r.mode == "follow" and r.progress == pytest.approx(0.05)
    np.testing.assert_allclose(r.position, (5.0, 0.0), atol=1e-9)
    e.on_message(0.4, _sample(2, 0.2, (20.0, 10.0)))
    r = e.step(0.4)  # due 0.15: between the second and the third
    assert r.progress == pytest.approx(0.15)
    np.testing.assert_allclose(r.position, (15.0, 5.0), atol=1e-9)
    r = e.step(1.0)  # due 0.75: the newest sample
    assert r.progress == pytest.approx(0.2)
    np.testing.assert_allclose(r.position, (20.0, 10.0), atol=1e-9)


def test_the_robots_progress_on_a_plan_is_that_of_its_nearest_point(small_bank):
    """``actual_progress``: the progress of the plan's sample nearest the pen, looked for
    around the plan's clock (40 samples back, 8 ahead): a pen that lags its reference has
    not got as far as the clock says."""
    e = _o_edge(small_bank)
    e.on_message(0.25, _letter(1, t=0.25))
    plan = e.plan
    n, dt = plan.traj.n_steps, plan.traj.dt
    assert n >= 50
    for at, clock in ((6, 6), (10, 12), (14, 10)):
        e.observe(0.25 + clock * dt, plan.traj.positions[at], np.zeros(2))
        assert e.actual_progress(0.25 + clock * dt) == pytest.approx(plan.progress_of(at))
    e.plan = None
    assert e.actual_progress(1.0) == e.progress  # no plan: the progress it has


def test_the_output_reads_what_the_last_update_decided(small_bank):
    """``output`` changes nothing and follows ``update``'s mode: a plan computed inside
    ``on_message`` is not executed before the next update."""
    e = _o_edge(small_bank)
    start = e.pos.copy()
    e.on_message(0.0, _letter(1, kind="segment", segment=1))
    assert e.plan is not None and e.mode == "hold"
    r = e.output(0.1)
    assert r.mode == "hold"
    np.testing.assert_allclose(r.position, start)
    assert e.step(0.1).mode == "plan"


def test_the_nanosecond_allowances_of_the_tick_are_inclusive(small_bank):
    """``progress >= t - 1e-9`` three times: a robot exactly 1e-9 s short of a Protocol I
    segment's start replays it, and exactly 1e-9 s short of the letter's end it is done and
    its last sample is no longer dead-reckoned."""
    seg = small_bank.segments["O"]
    wp = tuple(tuple(map(float, w)) for w in seg.waypoints[:2])
    e = Edge(small_bank, Limits(300.0, 1e4))
    e.reset(seg.waypoints[0])
    e.on_message(0.0, _sample(0, 0.0, seg.waypoints[0]))
    e.on_message(0.0, Message("segment", 1, 0.0, ttl=100.0, t_op=1e-9, letter="O",
                              entries=(0.0,), speedup=2.0, segment=0, waypoints=wp))
    assert _tick(e, 0.0).mode == "follow" and e.progress == 0.0
    r = _tick(e, 0.01)
    assert r.mode == "plan" and e.plan.kind == "replay" and not e.pending
    e = Edge(small_bank)
    e.reset(np.zeros(2))
    e.on_message(0.0, _sample(0, 0.0, (0.0, 0.0), vel=(5.0, 0.0)))
    e.on_message(0.0, Message("end", 1, 0.0, ttl=100.0, t_op=1e-9))
    e.step(0.01)
    assert e.progress == 0.0 and e.finish_time == 0.01
    r = e.output(0.015)  # at the end: the last sample is not dead-reckoned on
    assert r.mode == "follow"
    np.testing.assert_array_equal(r.position, (0.0, 0.0))
    np.testing.assert_array_equal(r.velocity, (0.0, 0.0))
