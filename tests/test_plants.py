"""Plants: safety filter (property tests), double integrator tracking, MuJoCo arm."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from teleseg.plants import (
    IntegratorPlant,
    Intervention,
    RealtimeLoop,
    RobotLimits,
    SafetyFilter,
    Setpoint,
    TrackingGains,
    brake_command,
    circle,
    figure_eight,
    in_safe_set,
    safe_acceleration,
    tracking_error,
)
from teleseg.synthesis import Trajectory, double_integrator

DT = 1 / 500
LIM = RobotLimits()
RTOL = 1e-9


def check_limits(run, limits=LIM, tol=1e-7):
    speed = np.linalg.norm(run.vel, axis=1)
    acc = np.linalg.norm(run.acc, axis=1)
    assert acc.max() <= limits.a_max * (1 + RTOL)
    assert speed.max() <= limits.v_max * (1 + RTOL)
    assert np.all(run.pos >= limits.lo - tol) and np.all(run.pos <= limits.hi + tol)


# ------------------------------------------------------------------------------------------
# RobotLimits
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kw", [dict(v_max=0), dict(a_max=-1), dict(v_max=np.inf),
                                dict(a_max=np.nan), dict(workspace=((1, -1), (0, 1))),
                                dict(workspace=((0, np.inf),)), dict(workspace="box"),
                                dict(joint_torque=(1.0, 0.0))])
def test_limits_reject_bad_values(kw):
    with pytest.raises(ValueError):
        RobotLimits(**kw)


def test_limits_are_data():
    lim = RobotLimits(v_max=60, a_max=800, joint_torque=(15, 8))
    assert lim == RobotLimits(v_max=60.0, a_max=800.0, joint_torque=(15.0, 8.0))
    assert lim.workspace == ((-12.0, 12.0), (-12.0, 12.0))
    assert lim.motion.v_max == 60 and lim.motion.a_max == 800  # synthesis.Limits
    assert hash(lim) == hash(RobotLimits(v_max=60, a_max=800, joint_torque=(15, 8)))


# ------------------------------------------------------------------------------------------
# Safety filter: property tests
# ------------------------------------------------------------------------------------------
garbage = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-1e6, 1e6),
    st.sampled_from([0.0, 1e308, -1e308, 5e-324, np.nan, np.inf, -np.inf]),
)
commands = st.one_of(st.none(), st.tuples(garbage, garbage), st.just("stop"),
                     st.just((1.0, 2.0, 3.0)))


@st.composite
def safe_states(draw):
    """(pos, vel) in the filter's invariant set, within the speed limit."""
    p = np.array([draw(st.floats(-12, 12)), draw(st.floats(-12, 12))])
    ang = draw(st.floats(0, 2 * np.pi))
    frac = draw(st.sampled_from([0.0, 1.0, 0.999, 0.5, 0.01, 1e-4]))
    frac = draw(st.floats(0, 1)) if frac == 0.5 else frac
    v = frac * LIM.v_max * np.array([np.cos(ang), np.sin(ang)])
    # pull the speed down until the state can stop inside the box
    for _ in range(200):
        if in_safe_set(p, v, LIM, DT, tol=0):
            return p, v
        v = 0.9 * v
    return p, np.zeros(2)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(state=safe_states(), cmd=commands)
def test_filter_never_passes_a_command_outside_the_limits(state, cmd):
    p, v = state
    out = safe_acceleration(p, v, cmd, LIM, DT)
    a = out.acc
    assert a.shape == (2,) and np.all(np.isfinite(a))
    assert np.linalg.norm(a) <= LIM.a_max * (1 + RTOL)
    A, B = double_integrator(DT, 2)
    x = A @ np.concatenate([p, v]) + B @ a
    assert np.linalg.norm(x[2:]) <= LIM.v_max * (1 + RTOL)
    assert in_safe_set(x[:2], x[2:], LIM, DT, tol=1e-9)  # can still stop inside the box
    if cmd is None:
        assert out.flags == Intervention.HOLD
        np.testing.assert_array_equal(a, brake_command(v, LIM, DT))
    else:
        c = np.asarray(cmd, dtype=object)
        bad = c.shape != (2,) or not all(isinstance(z, float) and np.isfinite(z) for z in c)
        if bad:
            assert Intervention.NONFINITE in out.flags  # never passed through: brake
            np.testing.assert_array_equal(a, brake_command(v, LIM, DT))
        elif not out.flags.modified:
            np.testing.assert_array_equal(a, np.array(cmd, dtype=float))


@settings(max_examples=40, deadline=None)
@given(cmds=st.lists(commands, min_size=50, max_size=300), seed=st.integers(0, 2**16))
def test_plant_stays_within_limits_whatever_the_remote_sends(cmds, seed):
    """Whole episodes of garbage setpoints (positions, velocities, accelerations)."""
    rng = np.random.default_rng(seed)
    plant = IntegratorPlant(LIM, DT)
    plant.reset(rng.uniform(-12, 12, 2))
    for c in cmds:
        if c is None or isinstance(c, str) or len(c) != 2:
            ref = c
        else:
            kind = rng.integers(3)
            z = np.zeros(2)
            c = np.array(c, dtype=float)
            ref = (Setpoint(c, None, None), Setpoint(plant.state.pos, c, z),
                   Setpoint(plant.state.pos, z, c))[kind]
        s = plant.step(ref)
        assert np.linalg.norm(s.acc) <= LIM.a_max * (1 + RTOL)
        assert np.linalg.norm(s.vel) <= LIM.v_max * (1 + RTOL)
        assert LIM.contains(s.pos, tol=1e-9)
        assert in_safe_set(s.pos, s.vel, LIM, DT)
    f = plant.filter
    assert f.n_steps == len(cmds)
    assert f.n_interventions + f.n_holds <= len(cmds)


def test_nonfinite_command_brakes_then_holds():
    f = SafetyFilter(LIM, DT)
    p, v = np.zeros(2), np.array([100.0, -50.0])
    A, B = double_integrator(DT, 2)
    x = np.concatenate([p, v])
    for _ in range(200):
        out = f(x[:2], x[2:], [np.nan, 1.0])
        x = A @ x + B @ out.acc
    np.testing.assert_allclose(x[2:], 0, atol=1e-12)  # stopped, and stays
    assert f.counts["NONFINITE"] == 200 and f.n_interventions == 200
    out = f(x[:2], x[2:], [np.inf, -np.inf])
    np.testing.assert_array_equal(out.acc, 0.0)


def test_huge_finite_command_keeps_its_direction():
    out = safe_acceleration(np.zeros(2), np.zeros(2), [1.5e308, 1.5e308], LIM, DT)
    np.testing.assert_allclose(out.acc, LIM.a_max / np.sqrt(2) * np.ones(2), rtol=1e-12)
    assert out.flags == Intervention.ACCELERATION


def test_speed_above_the_limit_only_decreases():
    plant = IntegratorPlant(LIM, DT)
    plant.reset([0, 0, 3 * LIM.v_max, 0])  # e.g. a reset there; the filter must bring it down
    speeds = [3 * LIM.v_max]
    for _ in range(150):  # the per-axis brake takes off a_max / sqrt(2) * dt per tick
        s = plant.step(Setpoint([50.0, 0.0], [500.0, 0.0], [1e4, 0.0]))
        speeds.append(np.linalg.norm(s.vel))
        assert np.linalg.norm(s.acc) <= LIM.a_max * (1 + RTOL)
    d = np.diff(speeds)
    assert np.all(d <= 1e-9) and speeds[-1] <= LIM.v_max * (1 + RTOL)
    assert plant.filter.n_interventions == 150


def test_stops_at_the_workspace_wall():
    plant = IntegratorPlant(LIM, DT)
    plant.reset([0.0, 0.0])
    target = Setpoint(np.array([1e3, -40.0]))  # far outside the box
    run = [plant.step(target) for _ in range(1500)]
    pos = np.array([s.pos for s in run])
    assert pos[:, 0].max() <= 12 + 1e-9 and pos[:, 1].min() >= -12 - 1e-9
    np.testing.assert_allclose(pos[-1], [12.0, -12.0], atol=1e-3)  # parked at the corner
    assert plant.filter.counts["WORKSPACE"] > 0


def test_no_fresh_command_brakes_and_holds():
    plant = IntegratorPlant(LIM, DT)
    plant.run(circle(duration=2.0))
    plant.reset([0, 0, 40.0, 30.0])
    for _ in range(100):
        s = plant.step(None)
    np.testing.assert_allclose(s.vel, 0, atol=1e-12)
    held = s.pos.copy()
    for _ in range(10):
        s = plant.step(None)
    np.testing.assert_array_equal(s.pos, held)
    assert s.flags == Intervention.HOLD
    assert plant.filter.n_holds == 110 and plant.filter.n_interventions == 0


@pytest.mark.parametrize("bad", [Setpoint([1.0, 2.0, 3.0]), Setpoint(None), Setpoint("xy"),
                                 Setpoint([0.0, 0.0], [np.nan, 0.0]), (1.0, 2.0), "go"])
def test_malformed_setpoints_brake(bad):
    plant = IntegratorPlant(LIM, DT)
    plant.reset([0, 0, 10.0, 0])
    s = plant.step(bad)
    assert Intervention.NONFINITE in s.flags
    np.testing.assert_allclose(s.acc, [-LIM.brake, 0.0])


# ------------------------------------------------------------------------------------------
# Double integrator
# ------------------------------------------------------------------------------------------
def test_gains_give_a_well_damped_discrete_loop():
    g = TrackingGains()
    A, B = double_integrator(DT, 1)
    K = np.array([[g.kp, g.kd]])
    eig = np.linalg.eigvals(A - B @ K)
    assert np.all(np.abs(eig) < 1)
    # critically damped: real positive poles (no ringing) near exp(-omega dt) ~ 0.94
    assert np.all(np.abs(eig.imag) < 1e-12) and np.all(eig.real > 0)
    np.testing.assert_allclose(eig.real, np.exp(-g.omega * DT), rtol=0.02)


def test_integrator_tracks_a_circle():
    """Radius 8 cm in 2 s (rest to rest) at 500 Hz: measured RMS ~0.001 cm."""
    traj = circle(radius=8.0, duration=2.0, dt=DT)
    plant = IntegratorPlant(LIM, DT)
    run = plant.run(traj)
    err = tracking_error(run, traj)
    assert err.rms < 0.01 and err.max < 0.02  # brief: < 0.2 cm RMS
    assert run.n_interventions == 0
    check_limits(run)
    assert run.t[-1] == pytest.approx(2.0)


def test_integrator_reproduces_a_consistent_trajectory_exactly():
    """Oracle: a trajectory rolled out on the same exact-ZOH model is tracked to round-off."""
    A, B = double_integrator(DT, 2)
    n = 600
    amp, w = np.array([6.0, 4.0]), np.array([3.0, 5.0])
    u = -amp * w * w * np.sin(np.outer(np.arange(n) * DT, w))  # ~ amp sin(w t), ZOH controls
    x = np.zeros((n + 1, 4))
    x[0] = [0.0, 0.0, *(amp * w)]
    for k in range(n):
        x[k + 1] = A @ x[k] + B @ u[k]
    traj = Trajectory(t=np.arange(n + 1) * DT, positions=x[:, :2], velocities=x[:, 2:],
                      controls=u, states=np.zeros(n + 1, int), dt=DT)
    assert RobotLimits().motion.satisfied_by(traj) and np.abs(x[:, :2]).max() < 10
    run = IntegratorPlant(LIM, DT).run(traj, start=x[0])
    assert tracking_error(run, traj).max < 1e-9


def test_reference_beyond_the_limits_is_clipped_and_counted():
    traj = circle(radius=8.0, duration=2.0, dt=DT, speed=4.0)  # ~190 cm/s, ~4400 cm/s^2
    assert traj.peak_acceleration > LIM.a_max and traj.peak_speed > LIM.v_max
    run = IntegratorPlant(LIM, DT).run(traj)
    check_limits(run)
    assert run.n_interventions > 0
    assert np.count_nonzero(run.flags & Intervention.ACCELERATION) > 0


def test_integrator_figure_eight_at_double_speed():
    traj = figure_eight(size=8.0, duration=3.0, dt=DT, speed=2.0)
    run = IntegratorPlant(LIM, DT).run(traj)
    assert tracking_error(run, traj).rms < 0.02 and run.n_interventions == 0


def test_reset_outside_the_workspace_is_refused():
    plant = IntegratorPlant(LIM, DT)
    with pytest.raises(ValueError, match="outside the workspace"):
        plant.reset([13.0, 0.0])
    with pytest.raises(ValueError):
        plant.reset([np.nan, 0.0])
    with pytest.raises(ValueError, match="control period"):
        plant.run(circle(dt=0.01))


def test_realtime_loop_follows_the_clock_and_resyncs():
    now = [100.0]
    plant = IntegratorPlant(LIM, DT)
    loop = RealtimeLoop(plant, clock=lambda: now[0], max_lag=0.05)
    hold = Setpoint(np.zeros(2))
    assert loop.advance(lambda t: hold) == []  # first call synchronises
    now[0] += 0.0101
    assert len(loop.advance(lambda t: hold)) == 5 and plant.time == pytest.approx(0.010)
    now[0] += 0.0005
    assert loop.advance(lambda t: hold) == []  # not yet a whole tick behind
    now[0] += 1.0  # a stall: the backlog is dropped, not replayed
    assert loop.advance(lambda t: hold) == [] and loop.n_resyncs == 1
    now[0] += 0.004
    assert len(loop.advance(lambda t: hold)) == 2


# ------------------------------------------------------------------------------------------
# MuJoCo arm
# ------------------------------------------------------------------------------------------
def test_missing_mujoco_names_the_extra(monkeypatch):
    from teleseg.plants import arm

    monkeypatch.setitem(sys.modules, "mujoco", None)
    with pytest.raises(arm.MuJoCoMissing, match=r"pip install teleseg\[arm\]"):
        arm.ArmPlant()


@pytest.fixture(scope="module")
def arm_plant():
    pytest.importorskip("mujoco")
    from teleseg.plants.arm import ArmPlant

    return ArmPlant()


def test_arm_kinematics_match_mujoco(arm_plant):
    import mujoco

    from teleseg.plants.arm import forward_kinematics, inverse_kinematics, jacobian

    m, d, L = arm_plant.model, arm_plant.data, arm_plant.config.link_lengths
    rng = np.random.default_rng(0)
    jac = np.zeros((3, 2))
    for _ in range(20):
        d.qpos[:] = rng.uniform(-np.pi, np.pi, 2)
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(forward_kinematics(d.qpos, L), d.site_xpos[0][[0, 2]],
                                   atol=1e-12)
        mujoco.mj_jacSite(m, d, jac, None, 0)
        np.testing.assert_allclose(jacobian(d.qpos, L), jac[[0, 2]], atol=1e-12)
        q = inverse_kinematics(forward_kinematics(d.qpos, L), L, np.sign(d.qpos[1]))
        np.testing.assert_allclose(forward_kinematics(q, L), forward_kinematics(d.qpos, L),
                                   atol=1e-12)
    arm_plant.reset([0.0, 0.0])


def test_arm_starts_at_rest_and_holds_against_gravity(arm_plant):
    s = arm_plant.reset([-5.0, 7.0])
    np.testing.assert_allclose(s.pos, [-5.0, 7.0], atol=1e-9)
    np.testing.assert_array_equal(s.vel, 0.0)
    hold = Setpoint(np.array([-5.0, 7.0]))
    for _ in range(250):  # 0.5 s
        s = arm_plant.step(hold)
    assert np.linalg.norm(s.pos - [-5.0, 7.0]) < 1e-3
    assert abs(s.torque[0]) > 1.0  # it is carrying the arm's weight
    assert s.t == pytest.approx(0.5) and arm_plant.data.time == pytest.approx(0.5)


def test_arm_tracks_a_circle_within_torque_limits(arm_plant):
    """Radius 8 cm in 2 s at 500 Hz (physics 1 ms): measured RMS ~0.003 cm."""
    traj = circle(radius=8.0, duration=2.0, dt=arm_plant.dt)
    run = arm_plant.run(traj)
    err = tracking_error(run, traj)
    assert err.rms < 0.05 and err.max < 0.1  # brief: < 0.5 cm RMS
    tau_max = np.array(arm_plant.limits.joint_torque)
    assert np.all(np.abs(run.torque) <= tau_max)
    assert run.n_torque_clipped == 0 and run.n_interventions == 0
    np.testing.assert_array_less(np.abs(arm_plant.data.actuator_force), tau_max + 1e-12)


def test_arm_clips_a_reference_beyond_its_limits(arm_plant):
    traj = circle(radius=8.0, duration=2.0, dt=arm_plant.dt, speed=3.0)
    arm_plant.reset(traj.positions[0])
    tau_max = np.array(arm_plant.limits.joint_torque)
    forces, torques = [], []
    for k in range(traj.n_steps):
        s = arm_plant.step(Setpoint(traj.positions[k], traj.velocities[k], traj.controls[k]))
        forces.append(arm_plant.data.actuator_force.copy())
        torques.append(s.torque)
    assert np.all(np.abs(forces) <= tau_max + 1e-12)
    # MuJoCo's ctrlrange would clamp the applied force anyway: the plant's own command must
    # already be within the limits, and reach them
    assert np.all(np.abs(torques) <= tau_max + 1e-12)
    assert np.any(np.isclose(np.abs(torques), tau_max))
    assert arm_plant.n_torque_clipped > 0 and arm_plant.filter.n_interventions > 0


def test_arm_clamps_setpoints_and_refuses_starts_outside_the_workspace(arm_plant):
    with pytest.raises(ValueError, match="workspace"):
        arm_plant.reset([0.0, 30.0])
    arm_plant.reset([0.0, 0.0])
    far = Setpoint(np.array([0.0, 500.0]))  # out of reach: the governed reference stops
    for _ in range(750):
        s = arm_plant.step(far)
        assert s.pos[1] <= 12.0 + 0.05
    assert s.pos[1] == pytest.approx(12.0, abs=0.01)
    assert arm_plant.filter.counts["WORKSPACE"] > 0
    bad = Setpoint(np.array([np.nan, 0.0]))
    s = arm_plant.step(bad)
    assert Intervention.NONFINITE in s.flags


def test_arm_refuses_an_unreachable_workspace():
    pytest.importorskip("mujoco")
    from teleseg.plants.arm import ArmConfig, ArmPlant

    with pytest.raises(ValueError, match="reaches"):
        ArmPlant(config=ArmConfig(center=(0.50, 0.0)))
    with pytest.raises(ValueError, match="multiple"):
        ArmConfig(timestep=0.0015)


def test_horizontal_arm_tracks_a_figure_eight():
    pytest.importorskip("mujoco")
    from teleseg.plants.arm import ArmConfig, ArmPlant

    plant = ArmPlant(config=ArmConfig(vertical=False, elbow=-1))
    traj = figure_eight(size=8.0, duration=3.0, dt=plant.dt, speed=2.0)
    run = plant.run(traj)
    assert tracking_error(run, traj).rms < 0.05 and run.n_torque_clipped == 0
