"""More Edge rules that mutation testing (bench/mutation.py) found unguarded: each test fails
when the rule named in its docstring is changed."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.protocols import Edge, Message


def test_every_message_is_counted_once_as_received(small_bank):
    """``stats.received += 1`` for every message handed to the Edge, dropped ones too."""
    e = Edge(small_bank)
    e.reset(np.zeros(2))
    z = (0.0, 0.0)
    msgs = [Message("sample", 0, 0.0, t_op=0.0, position=z, velocity=z),
            Message("sample", 0, 0.0, t_op=0.0, position=z, velocity=z),  # duplicate
            Message("beat", 1, 0.0), Message("end", 2, 0.0, t_op=0.0)]
    for m in msgs:
        e.on_message(0.01, m)
    assert e.stats.received == len(msgs)


def test_the_jitter_buffer_plays_out_at_the_least_delay_seen_plus_the_buffer(small_bank):
    """``_min_delay = min(_min_delay, now - t_op)``: samples are followed ``min delay +
    jitter_buffer`` after they were drawn, interpolated, whatever the later samples took."""
    e = Edge(small_bank, jitter_buffer=0.05)
    e.reset(np.zeros(2))
    z = (0.0, 0.0)
    for k, delay in enumerate((0.3, 0.2, 0.25, 0.4, 0.22)):
        t_op = 0.1 * k
        e.on_message(t_op + delay, Message("sample", k, t_op, t_op=t_op,
                                           position=(10.0 * k, 0.0), velocity=z))
    r = e.step(0.6)  # due: 0.6 - 0.2 - 0.05 = 0.35, between the samples at 0.3 and 0.4
    assert r.mode == "follow" and r.progress == pytest.approx(0.35)
    np.testing.assert_allclose(r.position, (35.0, 0.0), atol=1e-9)


class DeferredPlanner:
    """A planner that computes the jobs it was given when told to (``run``): the Edge's
    planner interface without a thread, so a test decides when a plan is ready."""

    def __init__(self, bank):
        self.bank, self.jobs, self._done = bank, [], []

    def submit(self, job):
        self.jobs.append(job)

    def run(self):
        self._done += [(j, j.compute(self.bank, None)) for j in self.jobs]
        self.jobs = []

    def collect(self):
        out, self._done = self._done, []
        return out


def _letter(seq, kind="letter", letter="O", t=0.0, **kw):
    return Message(kind, seq, t, ttl=100.0, t_op=t, letter=letter, entries=(0.0,),
                   speedup=2.0, **kw)


def test_commands_for_a_letter_being_planned_fold_into_its_job_but_a_revision_does_not(
        small_bank):
    """``job is not None and kind != "revision" and job.msg.letter == msg.letter``: while the
    plan of a letter is computed, its next segment or letter command is folded into the same
    job (no second synthesis); a revision starts a new one."""
    planner = DeferredPlanner(small_bank)
    e = Edge(small_bank, planner=planner)
    e.reset(small_bank.hsmm[small_bank.index("O")].means[0, :2])
    e.on_message(0.0, _letter(0, kind="segment", segment=1))
    assert len(planner.jobs) == 1 and not e.job.final
    e.on_message(0.01, _letter(1, kind="segment", segment=3))
    e.on_message(0.02, _letter(2))
    assert len(planner.jobs) == 1 and e.job.final and e.job.segment == 3
    e.on_message(0.03, _letter(3, kind="revision", letter="C"))
    assert len(planner.jobs) == 2 and e.job.msg.letter == "C"
    planner.run()
    e.step(0.04)
    assert e.plan is not None and e.plan.letter == "C" and e.job is None


def test_a_segment_that_does_not_move_the_limit_does_not_replan_a_paused_plan(small_bank):
    """``if limit <= plan.limit: return``: a plan waiting at its release limit re-plans only
    when a segment moves the limit on, not when the same limit comes again."""
    e = Edge(small_bank)
    e.reset(small_bank.hsmm[small_bank.index("O")].means[0, :2])
    e.on_message(0.0, _letter(0, kind="segment", segment=1))
    t = 0.0
    while e.mode != "pause":
        t += 0.004
        r = e.step(t)
        e.observe(t, r.position, r.velocity)
        assert t < 5.0
    plans = e.stats.plans
    e.on_message(t, _letter(1, kind="segment", segment=1, t=t))
    assert e.stats.plans == plans and e._paused
    e.on_message(t, _letter(2, kind="segment", segment=2, t=t))
    assert e.stats.plans == plans + 1  # the limit moved: re-planned from where it waits


def _o_edge(bank, **kw):
    e = Edge(bank, **kw)
    e.reset(bank.hsmm[bank.index("O")].means[0, :2])
    return e


def test_the_letter_after_its_segments_finishes_the_same_plan_without_replanning(small_bank):
    """``same`` (no job, a letter plan of that letter) and ``kind == "revision" or not same``:
    the commit of the letter whose segments the Edge executes lifts the plan's limit and
    makes it final (``if not plan.final``), with no new synthesis; a segment command alone
    commits nothing (``final and record``)."""
    e = _o_edge(small_bank)
    e.on_message(0.0, _letter(0, kind="segment", segment=1))
    assert e.stats.plans == 1 and not e.plan.final and e.committed_letter is None
    plan = e.plan
    e.on_message(0.01, _letter(1, t=0.01))
    assert e.stats.plans == 1 and e.plan is plan
    assert plan.final and plan.limit == np.inf and e.committed_letter == "O"


def test_a_plan_spans_its_nominal_duration_in_operator_time(small_bank):
    """``nominal = n_steps * speedup * dt``: a plan at speed-up 2 covers twice its own
    duration of the operator's letter (progress from its start to its end)."""
    e = _o_edge(small_bank)
    e.on_message(0.0, _letter(0))
    p = e.plan
    assert p.traj.speedup == 2.0
    span = p.traj.n_steps * p.traj.dt * 2.0
    assert p.progress_end - p.progress0 == pytest.approx(span)
    assert p.progress_end - p.progress0 == pytest.approx(2 * (p.traj.t[-1] - p.traj.t[0]))


class TimedPlanner(DeferredPlanner):
    """A deferred planner that times each job, as the live planner thread does."""

    def run(self):
        for j in self.jobs:
            j.compute_s = 0.001
        super().run()


def test_the_edge_keeps_the_compute_time_of_jobs_that_were_timed_only(small_bank):
    """``if job.compute_s is not None``: a planner's timing of a job is kept per plan, an
    untimed job (computed in place) adds nothing."""
    e = _o_edge(small_bank)
    e.on_message(0.0, _letter(0))
    assert e.stats.plan_compute_s == []
    planner = TimedPlanner(small_bank)
    e = _o_edge(small_bank, planner=planner)
    e.on_message(0.0, _letter(0))
    planner.run()
    e.step(0.0)
    assert e.plan is not None and e.stats.plan_compute_s == [0.001]


def test_without_a_jitter_buffer_the_pen_up_pose_is_followed_even_with_no_sample(small_bank):
    """``jitter_buffer <= 0``: the newest sample at once, with no play-out delay to wait for;
    when every sample of the letter was lost, that is the end's pen-up pose."""
    e = Edge(small_bank)  # jitter_buffer 0
    e.reset(np.zeros(2))
    e.on_message(0.6, Message("end", 0, 0.5, t_op=0.5, position=(1.0, 2.0)))
    r = e.step(0.6)
    assert r.mode == "follow" and r.progress == 0.5
    np.testing.assert_allclose(r.position, (1.0, 2.0))


def test_with_a_jitter_buffer_the_pen_up_pose_is_followed_when_every_sample_was_lost(small_bank):
    """``jitter_buffer > 0`` and no sample of the letter arrived: the end's pen-up pose is
    followed once the buffer's delay has passed (the end's own delay is the only one measured),
    not never (the play-out delay stayed infinite and the robot stood where it was)."""
    e = Edge(small_bank, jitter_buffer=0.05)
    e.reset(np.zeros(2))
    e.on_message(0.6, Message("end", 0, 0.5, t_op=0.5, position=(1.0, 2.0)))
    assert e.step(0.62).mode != "follow"  # due 0.62 - 0.1 - 0.05 = 0.47 < 0.5: not yet
    r = e.step(0.66)
    assert r.mode == "follow" and r.progress == 0.5
    np.testing.assert_allclose(r.position, (1.0, 2.0))


def test_the_jitter_buffer_interpolates_the_velocity_too(small_bank):
    """Between two samples the followed velocity is interpolated like the position."""
    e = Edge(small_bank, jitter_buffer=0.05)
    e.reset(np.zeros(2))
    e.on_message(0.2, Message("sample", 0, 0.0, t_op=0.0, position=(0.0, 0.0),
                              velocity=(1.0, 0.0)))
    e.on_message(0.3, Message("sample", 1, 0.1, t_op=0.1, position=(10.0, 0.0),
                              velocity=(3.0, 4.0)))
    r = e.step(0.3)  # due 0.05: halfway
    assert r.mode == "follow"
    np.testing.assert_allclose(r.position, (5.0, 0.0), atol=1e-9)
    np.testing.assert_allclose(r.velocity, (2.0, 2.0), atol=1e-9)
