"""Protocol I's replay (synthesis/replay.py) on hand-made segments whose motion is known in
closed form: a line at constant speed, a parabola, a one-step segment. The time law (uniform
and min-jerk) with its derivatives, the step count ``ceil(d / s)``, the blend of the robot's
offset, the limits and the largest feasible speed-up, and the checks of the inputs."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.models.segments import SegmentModel
from teleseg.synthesis import InfeasibleSpeedup, Limits, nearest_waypoint, replay_segment
from teleseg.synthesis.replay import min_jerk

DT = 0.1


def _model(*templates):
    templates = tuple(np.asarray(t, float) for t in templates)
    wps = np.array([templates[0][0]] + [t[-1] for t in templates])
    K = len(wps)
    durations = np.array([len(t) - 1 for t in templates])
    bounds = np.concatenate([[0], np.cumsum(durations)])
    return SegmentModel(wps, bounds[None, :], bounds, durations, templates, DT,
                        int(bounds[-1]) + 1, np.ones(2), 1.0, np.array([K]))


LINE = np.column_stack([np.arange(5.0), np.zeros(5)])  # 1 cm per sample: 10 cm/s at 1x
PARABOLA = np.column_stack([np.arange(5.0) ** 2, np.zeros(5)])  # x = tau^2
STEP = np.array([[4.0, 16.0], [4.0, 18.0]])  # one step of 2 cm


def test_min_jerk_is_the_quintic_with_its_derivatives():
    u = np.linspace(0.0, 1.0, 11)
    b, db, ddb = min_jerk(u)
    np.testing.assert_allclose(b, 10 * u ** 3 - 15 * u ** 4 + 6 * u ** 5, atol=1e-15)
    np.testing.assert_allclose(db, 30 * u ** 2 - 60 * u ** 3 + 30 * u ** 4, atol=1e-12)
    np.testing.assert_allclose(ddb, 60 * u - 180 * u ** 2 + 120 * u ** 3, atol=1e-12)
    assert (b[0], b[-1], db[0], db[-1], ddb[0], ddb[-1]) == (0, 1, 0, 0, 0, 0)


def test_a_uniform_replay_is_the_template_in_ceil_d_over_s_steps():
    m = _model(LINE)
    for s, N in ((1.0, 4), (2.0, 2), (3.0, 2), (4.0, 1), (100.0, 1), (0.5, 8)):
        tr = replay_segment(m, 0, LINE[0], speedup=s, t0=1.5)
        assert tr.n_steps == N and tr.speedup == 4 / N, s
        np.testing.assert_allclose(tr.positions[:, 0], np.linspace(0.0, 4.0, N + 1))
        np.testing.assert_allclose(tr.velocities[:, 0], 10.0 * 4 / N)  # constant speed
        np.testing.assert_allclose(tr.controls, 0.0, atol=1e-9)
        np.testing.assert_allclose(tr.t, 1.5 + DT * np.arange(N + 1))
        assert tr.controls.shape == (N, 2) and tr.dt == DT and tr.n_clipped == 0
        np.testing.assert_array_equal(tr.states, 0)


def test_the_replays_velocity_and_acceleration_follow_the_time_law():
    m = _model(PARABOLA)
    tr = replay_segment(m, 0, PARABOLA[0], speedup=2.0)  # N = 2, T = 0.2 s, tau = 20 t
    t = tr.t
    np.testing.assert_allclose(tr.positions[:, 0], (20 * t) ** 2, atol=1e-9)
    np.testing.assert_allclose(tr.velocities[:, 0], 2 * 20 * (20 * t), atol=1e-9)
    np.testing.assert_allclose(tr.controls[:, 0], 2 * 20 ** 2, atol=1e-9)
    mj = replay_segment(m, 0, PARABOLA[0], speedup=1.0, time_law="minjerk")  # T = 0.4 s
    u = np.arange(5) / 4
    b, db, ddb = min_jerk(u)
    tau, dtau, ddtau = 4 * b, 4 * db / 0.4, 4 * ddb / 0.4 ** 2
    np.testing.assert_allclose(mj.positions[:, 0], tau ** 2, atol=1e-9)
    np.testing.assert_allclose(mj.velocities[:, 0], 2 * tau * dtau, atol=1e-9)
    np.testing.assert_allclose(mj.controls[:, 0], (2 * dtau ** 2 + 2 * tau * ddtau)[:-1],
                               atol=1e-9)


def test_a_one_step_segment_is_the_straight_line():
    m = _model(LINE, STEP)
    tr = replay_segment(m, 1, STEP[0], speedup=0.5)  # two steps for the one
    np.testing.assert_allclose(tr.positions, [[4.0, 16.0], [4.0, 17.0], [4.0, 18.0]])
    np.testing.assert_allclose(tr.velocities, np.tile([0.0, 10.0], (3, 1)))
    np.testing.assert_allclose(tr.controls, 0.0)
    mj = replay_segment(m, 1, STEP[0], speedup=1.0, time_law="minjerk")
    np.testing.assert_allclose(mj.positions, STEP)
    np.testing.assert_allclose(mj.velocities, 0.0, atol=1e-12)  # min-jerk: at rest at both
    np.testing.assert_allclose(mj.controls[0], [0.0, 0.0], atol=1e-12)


def test_the_robots_offset_is_blended_out_with_the_min_jerk_weight():
    m = _model(LINE)
    delta = np.array([0.0, 2.0])
    tr = replay_segment(m, 0, LINE[0] + delta, speedup=1.0)  # N = 4, T = 0.4
    u = np.arange(5) / 4
    b, db, ddb = min_jerk(u)
    np.testing.assert_allclose(tr.positions, LINE + np.outer(1 - b, delta), atol=1e-12)
    np.testing.assert_allclose(tr.velocities[:, 1], -db / 0.4 * 2.0, atol=1e-9)
    np.testing.assert_allclose(tr.controls[:, 1], (-ddb / 0.4 ** 2 * 2.0)[:-1], atol=1e-9)
    np.testing.assert_allclose(tr.velocities[:, 0], 10.0)  # along the line: unchanged


def test_limits_give_the_largest_feasible_speedup_or_refuse():
    m = _model(LINE)
    lim = Limits(v_max=25.0)  # 10 cm/s at 1x: 2.5x at most, so N = 2 steps (2x) at least
    assert replay_segment(m, 0, LINE[0], 2.0, lim).speedup == 2.0
    with pytest.raises(InfeasibleSpeedup) as err:
        replay_segment(m, 0, LINE[0], 5.0, lim)
    # any s < 4 rounds to N = 2 (2x, 20 cm/s); at 4, one step: 40 cm/s
    assert 3.99 < err.value.feasible < 4.0
    assert "replay of segment 0 reaches 40 cm/s" in str(err.value)
    fastest = replay_segment(m, 0, LINE[0], 5.0, lim, on_infeasible="fastest")
    assert fastest.speedup == 2.0 and fastest.n_steps == 2
    # exactly at the limit is within it
    assert replay_segment(m, 0, LINE[0], 2.0, Limits(v_max=20.0)).speedup == 2.0
    exact = Limits(v_max=10.0)
    assert replay_segment(m, 0, LINE[0], 1.0, exact).speedup == 1.0
    # the acceleration limit too (the parabola: 2 tau'^2 = 2 (d/T)^2 = 200 cm/s^2 at 1x)
    p = _model(PARABOLA)
    with pytest.raises(InfeasibleSpeedup) as err:
        replay_segment(p, 0, PARABOLA[0], 2.0, Limits(a_max=400.0))
    # any s < 2 rounds to N = 3 steps (4/3 x, 356 cm/s^2); at 2, N = 2: 800 cm/s^2
    assert 1.99 < err.value.feasible < 2.0
    ok = replay_segment(p, 0, PARABOLA[0], 2.0, Limits(a_max=400.0), on_infeasible="fastest")
    assert Limits(a_max=400.0).satisfied_by(ok) and ok.speedup == 4 / 3


def test_the_initial_velocity_is_given_not_made():
    """Only velocities after the first sample count against the limit (the robot has its
    own at the start): a decelerating segment from 60 cm/s replays within 45 cm/s."""
    dec = np.column_stack([6 * np.arange(5.0) - 0.75 * np.arange(5.0) ** 2, np.zeros(5)])
    m = _model(dec)
    tr = replay_segment(m, 0, dec[0], 1.0)
    assert tr.velocities[0, 0] == pytest.approx(60.0) and tr.peak_speed == pytest.approx(45.0)
    assert replay_segment(m, 0, dec[0], 1.0, Limits(v_max=45.0)).speedup == 1.0


def test_replay_checks_its_inputs():
    m = _model(LINE, STEP)
    for kw, match in (({"time_law": "cubic"}, "time_law"),
                      ({"on_infeasible": "skip"}, "on_infeasible"),
                      ({"i": 2}, r"segment index must be in 0\.\.1"),
                      ({"i": -1}, "segment index"), ({"i": 0.5}, "segment index"),
                      ({"speedup": 0.0}, "speedup"), ({"speedup": float("nan")}, "speedup"),
                      ({"speedup": -2.0}, "speedup"),
                      ({"x_robot": np.zeros(3)}, "x_robot"),
                      ({"x_robot": np.array([np.nan, 0.0])}, "x_robot")):
        args = dict(i=0, x_robot=LINE[0])
        args.update(kw)
        with pytest.raises(ValueError, match=match):
            replay_segment(m, args.pop("i"), args.pop("x_robot"), **args)
    assert replay_segment(m, 1.0, STEP[0]).n_steps == 1  # an integral float index is fine
    assert nearest_waypoint(m, [3.4, 0.2]) == 1
    assert nearest_waypoint(m, [4.2, 17.5]) == 2
    with pytest.raises(ValueError, match=r"x must have shape \(2,\)"):
        nearest_waypoint(m, [1.0, 2.0, 3.0])


def test_a_two_step_segment_is_a_curve_through_its_middle_sample():
    bend = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 0.0]])  # the shortest curved segment
    m = _model(bend)
    tr = replay_segment(m, 0, bend[0], speedup=1.0)
    np.testing.assert_allclose(tr.positions, bend, atol=1e-12)
    half = replay_segment(m, 0, bend[0], speedup=0.5)  # 4 steps: the parabola between
    np.testing.assert_allclose(half.positions[:, 1], [0.0, 0.75, 1.0, 0.75, 0.0], atol=1e-12)


def _limit_at(peak):
    """The limit whose round-off allowance ``limit * (1 + 1e-9)`` is ``peak`` exactly."""
    lim = peak / (1 + 1e-9)
    for _ in range(50):
        if lim * (1 + 1e-9) == peak:
            return lim
        lim = float(np.nextafter(lim, np.inf if lim * (1 + 1e-9) < peak else 0.0))
    raise AssertionError(f"no limit with {peak} exactly at its allowance")


@pytest.mark.parametrize("template", [LINE, PARABOLA])
def test_a_replay_exactly_at_its_limits_allowance_runs_as_asked(template):
    """``peak > limit * (1 + 1e-9)`` is over the limit: a replay whose peak speed (or
    acceleration) is exactly the limit plus its 1e-9 allowance runs at the speed-up asked
    (``on_infeasible="raise"`` would raise otherwise)."""
    from teleseg.synthesis.replay import _peaks, _replay, _spline

    m = _model(template)
    v, a = _peaks(*_replay(template, template[0], DT, 2.0, "uniform", _spline(template))[1:3])
    for lim in (Limits(v_max=_limit_at(v)), Limits(a_max=_limit_at(a)) if a > 1 else None):
        if lim is None:
            continue
        tr = replay_segment(m, 0, template[0], speedup=2.0, limits=lim)
        assert tr.speedup == 2.0 and tr.n_steps == 2


def test_the_default_speedup_is_the_papers_2x_and_states_name_the_segment():
    six = np.column_stack([np.arange(7.0), np.zeros(7)])  # six steps: 3 at 2x, 2 at 3x
    m = _model(six, STEP)
    tr = replay_segment(m, 0, six[0], t0=1.0)
    assert tr.n_steps == 3 and tr.speedup == 2.0  # ceil(6 / 2)
    np.testing.assert_array_equal(tr.states, np.zeros(4, dtype=int))
    tr = replay_segment(m, 1, STEP[0])
    np.testing.assert_array_equal(tr.states, [1, 1])


def test_the_fastest_feasible_replay_may_be_slower_than_the_demonstration():
    """``on_infeasible="fastest"`` with limits only a slower replay meets: it runs below 1x
    (a feasible speed-up is any positive one, not only a speed-up above 1)."""
    m = _model(LINE)  # 10 cm/s at 1x
    tr = replay_segment(m, 0, LINE[0], speedup=2.0, limits=Limits(v_max=5.0),
                        on_infeasible="fastest")
    assert tr.speedup < 1.0 and tr.peak_speed <= 5.0 * (1 + 1e-9)


@pytest.mark.parametrize("template", [LINE, PARABOLA])
def test_the_fastest_feasible_replay_may_reach_its_limits_allowance(template):
    """The bisection's feasibility test is the same ``peak <= limit * (1 + 1e-9)``: asked
    for 4x (one step) with limits whose allowance is exactly the two-step replay's peak, the
    fastest feasible replay is the two-step one, not the three-step one."""
    from teleseg.synthesis.replay import _peaks, _replay, _spline

    m = _model(template)
    v, a = _peaks(*_replay(template, template[0], DT, 2.0, "uniform", _spline(template))[1:3])
    lims = [Limits(v_max=_limit_at(v))] + ([Limits(a_max=_limit_at(a))] if a > 1 else [])
    for lim in lims:
        tr = replay_segment(m, 0, template[0], speedup=4.0, limits=lim, on_infeasible="fastest")
        assert tr.n_steps == 2 and tr.speedup == 2.0


@pytest.mark.parametrize("on_infeasible", ["raise", "fastest"])
def test_limits_no_replay_can_meet_end_in_an_error_not_an_endless_slow_down(monkeypatch,
                                                                             on_infeasible):
    """Absurdly tight limits (1e-12 cm/s): the search for the largest feasible speed-up stops
    at MAX_REPLAY_STEPS control steps and reports none, instead of halving the speed-up 60
    times (2^60 steps: the memory ran out before the error came)."""
    import teleseg.synthesis.replay as rp

    real, most = rp._replay, []

    def counted(template, start, dt, speedup, *args):
        n = rp._n_steps(template.shape[0] - 1, speedup)
        most.append(n)
        if n > rp.MAX_REPLAY_STEPS:
            raise AssertionError(f"a replay of {n} steps was computed")
        return real(template, start, dt, speedup, *args)
    monkeypatch.setattr(rp, "_replay", counted)
    m = _model(LINE)
    with pytest.raises(InfeasibleSpeedup) as err:
        replay_segment(m, 0, LINE[0], speedup=2.0, limits=Limits(1e-12, 1e-12),
                       on_infeasible=on_infeasible)
    assert err.value.feasible == 0.0 and max(most) <= rp.MAX_REPLAY_STEPS
