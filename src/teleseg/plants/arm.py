"""A dynamic planar 2-link arm in MuJoCo, drawing the letters with a pen at its tip.

Needs the optional dependency ``mujoco`` (``pip install teleseg[arm]``), imported lazily: this
module imports without it and raises :class:`MuJoCoMissing` when an arm is built.

Model (MJCF built in code, :func:`arm_mjcf`): two revolute joints about ``-y``, so the arm moves
in the vertical ``x-z`` plane with gravity acting in it (``vertical=False`` switches gravity off:
the same arm lying on a table, gravity carried by the bearings). Shoulder at the world origin.
Default (:class:`ArmConfig`): upper arm 30 cm, 1.2 kg capsule plus a 0.4 kg elbow motor;
forearm 25 cm, 0.6 kg, plus a 0.1 kg pen holder; inertias from the geoms; joint damping
0.1 / 0.05 N m s/rad; reflected rotor inertia (armature) 0.02 / 0.01 kg m^2; torque motors with
``ctrlrange`` +-15 / +-8 N m (the arm's :attr:`RobotLimits.joint_torque`); no contacts.
The pen tip is the site ``pen`` at the end of the forearm.

Task mapping (a parameter, :attr:`ArmConfig.center` and :attr:`ArmConfig.scale`): task
coordinates ``(u, v)`` in cm (letters in ``[-10, 10]^2``) map to the arm plane as
``x = center[0] + scale u``, ``z = center[1] + scale v`` (m); default ``center = (0.35, 0.0)``
(35 cm in front of the shoulder, at shoulder height), ``scale = 0.01`` (1 cm -> 1 cm). The
workspace box of the limits (default ``[-12, 12]^2`` cm, so ``x`` in [23, 47] cm, ``z`` in
[-12, 12] cm) must lie inside the reachable annulus ``|L1 - L2| .. L1 + L2`` (5 .. 55 cm) with
the elbow well away from straight or folded (:attr:`ArmConfig.min_sin_elbow`, default
``|sin q2| >= 0.3``; the default box gives ``|sin q2| >= 0.74``). The constructor checks this and
raises ValueError otherwise.

Control, every control tick (default 500 Hz, physics at 1 ms, two ``mj_step`` per tick with the
torque held):

1. The task-space part is the integrator plant's: PD + feed-forward on the setpoint behind the
   :class:`~teleseg.plants.limits.SafetyFilter`, integrated exactly as a double integrator.
   That gives a *governed* pen reference ``(p_s, v_s, a_s)`` that respects speed, acceleration
   and the workspace by construction (setpoints outside the workspace are therefore clamped:
   the reference stops at the wall). The pen follows that reference within the joint loop's
   tracking error (measured: ~0.003 cm RMS on a 2 s circle, ~0.01 cm at 2x), so the pen itself
   can exceed the task limits by that much; the joint torques never exceed theirs.
2. Analytic inverse kinematics of the governed reference, elbow on the branch
   :attr:`ArmConfig.elbow`: ``q_r``, ``qd_r = J^-1 v_s``, ``qdd_r = J^-1 (a_s - Jdot qd_r)``.
3. Computed torque with MuJoCo's own dynamics: ``tau = M(q) (qdd_r + Kp (q_r - q) + Kd (qd_r -
   qd)) + qfrc_bias - qfrc_passive`` (``M`` from ``mj_fullM``; bias = gravity + Coriolis;
   passive = joint damping), joint gains ``Kp = w^2, Kd = 2 w`` with ``w = 50 rad/s``.
4. Torques clipped to the limits (``n_torque_clipped`` counts the ticks where any joint hit its
   limit) and written to ``ctrl``; MuJoCo's ``ctrlrange`` clamps again as a backstop.

Starts: :meth:`ArmPlant.reset` puts the arm at rest with the pen at a given task position and
raises ValueError when that position is outside the workspace box (which is inside the reachable
set); setpoints are never refused, they are clamped as above.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..synthesis.trajectory import Trajectory
from .base import PlantRun, PlantState, Setpoint, run_plant
from .integrator import DEFAULT_CONTROL_DT, IntegratorPlant, TrackingGains
from .limits import Intervention, RobotLimits

__all__ = ["ARM_TORQUE_LIMITS", "ArmConfig", "ArmPlant", "MuJoCoMissing", "arm_mjcf",
           "forward_kinematics", "import_mujoco", "inverse_kinematics", "jacobian"]

ARM_TORQUE_LIMITS = (15.0, 8.0)


class MuJoCoMissing(ImportError):
    """The optional dependency for the arm is not installed."""


def import_mujoco():
    """``mujoco``, or :class:`MuJoCoMissing` naming the extra that installs it."""
    try:
        import mujoco
    except ImportError as e:
        raise MuJoCoMissing("the MuJoCo arm needs the optional dependency 'mujoco': "
                            "pip install teleseg[arm]  (or: pip install 'mujoco>=3')") from e
    return mujoco


@dataclass(frozen=True)
class ArmConfig:
    """Geometry, inertia and control settings of the arm (SI units unless said otherwise).

    Attributes
    ----------
    link_lengths : (L1, L2), m
    link_masses : (m1, m2), kg, uniform capsules
    link_radii : (r1, r2), m
    motor_mass : float, kg, the elbow motor (on the upper arm, at the elbow)
    pen_mass : float, kg, at the forearm tip
    damping : (d1, d2), N m s/rad, viscous joint damping
    armature : (I1, I2), kg m^2, reflected rotor inertia
    center : (x, z), m, where task (0, 0) lies in the arm plane (shoulder at the origin)
    scale : float, m per task cm
    elbow : +1 or -1, IK branch (+1: ``q2 > 0``, the elbow below the pen line for the default
        placement with this joint axis; -1 the mirror)
    vertical : bool, gravity in the plane of motion (True) or across it (False)
    timestep : float, s, physics step
    control_dt : float, s, control period (a whole multiple of ``timestep``)
    joint_omega : float, rad/s, joint-space error bandwidth of the computed-torque loop
    joint_zeta : float, its damping ratio
    min_sin_elbow : float, smallest ``|sin q2|`` allowed over the workspace box
    """

    link_lengths: tuple[float, float] = (0.30, 0.25)
    link_masses: tuple[float, float] = (1.2, 0.6)
    link_radii: tuple[float, float] = (0.02, 0.015)
    motor_mass: float = 0.4
    pen_mass: float = 0.1
    damping: tuple[float, float] = (0.1, 0.05)
    armature: tuple[float, float] = (0.02, 0.01)
    center: tuple[float, float] = (0.35, 0.0)
    scale: float = 0.01
    elbow: int = 1
    vertical: bool = True
    timestep: float = 0.001
    control_dt: float = DEFAULT_CONTROL_DT
    joint_omega: float = 50.0
    joint_zeta: float = 1.0
    min_sin_elbow: float = 0.3

    def __post_init__(self) -> None:
        for name in ("link_lengths", "link_masses", "link_radii", "damping", "armature",
                     "center"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (2,) or not np.all(np.isfinite(v)):
                raise ValueError(f"ArmConfig.{name} must be two finite numbers, got "
                                 f"{getattr(self, name)!r}")
            strict = name in ("link_lengths", "link_masses")
            if name != "center" and (np.any(v <= 0) if strict else np.any(v < 0)):
                raise ValueError(f"ArmConfig.{name} must be {'positive' if strict else '>= 0'}, "
                                 f"got {v.tolist()}")
        for name in ("motor_mass", "pen_mass"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"ArmConfig.{name} must be >= 0")
        for name in ("scale", "timestep", "control_dt", "joint_omega", "joint_zeta",
                     "min_sin_elbow"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"ArmConfig.{name} must be a positive number, got {v!r}")
        if self.elbow not in (1, -1):
            raise ValueError(f"ArmConfig.elbow must be +1 or -1, got {self.elbow!r}")
        ratio = self.control_dt / self.timestep
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(f"control_dt {self.control_dt} must be a whole multiple of the "
                             f"physics timestep {self.timestep}")

    @property
    def n_substeps(self) -> int:
        return int(round(self.control_dt / self.timestep))

    def to_plane(self, pos_cm) -> np.ndarray:
        """Task (cm) -> arm plane ``(x, z)`` (m)."""
        return np.asarray(self.center) + self.scale * np.asarray(pos_cm, dtype=float)

    def to_task(self, xz) -> np.ndarray:
        """Arm plane ``(x, z)`` (m) -> task (cm)."""
        return (np.asarray(xz, dtype=float) - np.asarray(self.center)) / self.scale


def arm_mjcf(config: ArmConfig, torque_limits=ARM_TORQUE_LIMITS) -> str:
    """The MJCF model of the arm as a string."""
    (L1, L2), (m1, m2), (r1, r2) = config.link_lengths, config.link_masses, config.link_radii
    (d1, d2), (a1, a2) = config.damping, config.armature
    t1, t2 = (float(t) for t in torque_limits)
    g = -9.81 if config.vertical else 0.0
    return f"""
<mujoco model="teleseg_arm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{config.timestep}" integrator="implicitfast" gravity="0 0 {g}"/>
  <default>
    <geom contype="0" conaffinity="0"/>
    <joint type="hinge" axis="0 -1 0" limited="false"/>
  </default>
  <worldbody>
    <geom name="base" type="cylinder" size="0.04 0.03" zaxis="0 1 0" pos="0 0.05 0"/>
    <body name="upper_arm" pos="0 0 0">
      <joint name="shoulder" damping="{d1}" armature="{a1}"/>
      <geom name="upper_arm" type="capsule" fromto="0 0 0 {L1} 0 0" size="{r1}" mass="{m1}"/>
      <geom name="elbow_motor" type="cylinder" pos="{L1} 0.03 0" zaxis="0 1 0"
            size="0.03 0.02" mass="{config.motor_mass}"/>
      <body name="forearm" pos="{L1} 0 0">
        <joint name="elbow" damping="{d2}" armature="{a2}"/>
        <geom name="forearm" type="capsule" fromto="0 0 0 {L2} 0 0" size="{r2}" mass="{m2}"/>
        <geom name="pen_holder" type="sphere" pos="{L2} 0 0" size="0.012"
              mass="{config.pen_mass}"/>
        <site name="pen" pos="{L2} 0 0" size="0.004"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="shoulder" joint="shoulder" gear="1" ctrlrange="{-t1} {t1}"/>
    <motor name="elbow" joint="elbow" gear="1" ctrlrange="{-t2} {t2}"/>
  </actuator>
</mujoco>
"""


# ------------------------------------------------------------------------------------------
# Kinematics of the planar 2-link arm (angles in the x-z plane, counter-clockwise from +x)
# ------------------------------------------------------------------------------------------
def forward_kinematics(q, lengths) -> np.ndarray:
    """Pen position ``(x, z)`` (m) for joint angles ``q = (q1, q2)`` (rad)."""
    L1, L2 = lengths
    q1, q12 = q[0], q[0] + q[1]
    return np.array([L1 * np.cos(q1) + L2 * np.cos(q12), L1 * np.sin(q1) + L2 * np.sin(q12)])


def jacobian(q, lengths) -> np.ndarray:
    """``d(x, z) / dq``, shape (2, 2)."""
    L1, L2 = lengths
    s1, c1 = np.sin(q[0]), np.cos(q[0])
    s12, c12 = np.sin(q[0] + q[1]), np.cos(q[0] + q[1])
    return np.array([[-L1 * s1 - L2 * s12, -L2 * s12], [L1 * c1 + L2 * c12, L2 * c12]])


def _jdot_qd(q, qd, lengths) -> np.ndarray:
    L1, L2 = lengths
    w1, w12 = qd[0], qd[0] + qd[1]
    s1, c1 = np.sin(q[0]), np.cos(q[0])
    s12, c12 = np.sin(q[0] + q[1]), np.cos(q[0] + q[1])
    return np.array([-L1 * c1 * w1 * w1 - L2 * c12 * w12 * w12,
                     -L1 * s1 * w1 * w1 - L2 * s12 * w12 * w12])


def inverse_kinematics(xz, lengths, elbow: int = 1) -> np.ndarray:
    """Joint angles putting the pen at ``xz`` (m) on the given elbow branch.

    Raises ValueError when ``xz`` is outside the reachable annulus.
    """
    L1, L2 = lengths
    x, z = float(xz[0]), float(xz[1])
    r2 = x * x + z * z
    c2 = (r2 - L1 * L1 - L2 * L2) / (2 * L1 * L2)
    if not (np.isfinite(c2) and -1.0 <= c2 <= 1.0):
        raise ValueError(f"point ({x:.4g}, {z:.4g}) m is out of reach of the arm (distance "
                         f"{np.sqrt(r2):.4g} m, reach {abs(L1 - L2):.4g}..{L1 + L2:.4g} m)")
    q2 = elbow * np.arccos(c2)
    q1 = np.arctan2(z, x) - np.arctan2(L2 * np.sin(q2), L1 + L2 * np.cos(q2))
    return np.array([q1, q2])


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _full_inertia(mujoco, model, data, out: np.ndarray) -> np.ndarray:
    try:  # MuJoCo >= 4: mj_fullM(m, d, dst)
        mujoco.mj_fullM(model, data, out)
    except TypeError:  # MuJoCo 3: mj_fullM(m, dst, M)
        mujoco.mj_fullM(model, out, data.qM)
    return out


class ArmPlant:
    """The MuJoCo arm with the integrator plant's stepwise API, in task coordinates (cm).

    Parameters
    ----------
    limits : RobotLimits, optional
        Task-space limits and ``joint_torque`` (N m per joint); default
        ``RobotLimits(joint_torque=ARM_TORQUE_LIMITS)``. A ``joint_torque`` of None takes the
        default torques.
    config : ArmConfig, optional
    gains : TrackingGains, optional
        Task-space PD of the governed reference (as :class:`IntegratorPlant`).

    Attributes
    ----------
    model, data : mujoco.MjModel, mujoco.MjData
    filter : SafetyFilter
        Task-space command filter; counters since the last reset.
    n_torque_clipped : int
        Control ticks since the last reset at which some joint torque was clipped.
    governor : IntegratorPlant
        The governed task reference the joints track.
    """

    def __init__(self, limits: RobotLimits | None = None, config: ArmConfig | None = None,
                 gains: TrackingGains | None = None) -> None:
        mujoco = import_mujoco()
        self._mj = mujoco
        self.config = ArmConfig() if config is None else config
        if limits is None:
            limits = RobotLimits(joint_torque=ARM_TORQUE_LIMITS)
        elif limits.joint_torque is None:
            limits = RobotLimits(limits.v_max, limits.a_max, limits.workspace,
                                 ARM_TORQUE_LIMITS)
        if limits.n_dims != 2 or len(limits.joint_torque) != 2:
            raise ValueError(f"the arm needs a 2D workspace and two joint torque limits, got "
                             f"{limits.n_dims} axes and {limits.joint_torque}")
        self.limits = limits
        self._check_workspace()
        self.governor = IntegratorPlant(limits, self.config.control_dt, gains)
        self.filter = self.governor.filter
        self.dt = self.governor.dt
        self.model = mujoco.MjModel.from_xml_string(arm_mjcf(self.config, limits.joint_torque))
        self.data = mujoco.MjData(self.model)
        self._site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, "pen")
        self._tau_max = np.array(limits.joint_torque)
        w, z = self.config.joint_omega, self.config.joint_zeta
        self._kp, self._kd = w * w, 2 * z * w
        self._M = np.zeros((2, 2))
        self._jacp = np.zeros((3, 2))
        self.reset((limits.lo + limits.hi) / 2)

    # ---------------------------------------------------------------------------------------
    def _check_workspace(self) -> None:
        """The mapped workspace box must be reachable with a well-conditioned elbow."""
        cfg = self.config
        L1, L2 = cfg.link_lengths
        lo, hi = cfg.to_plane(self.limits.lo), cfg.to_plane(self.limits.hi)
        corners = np.array([[x, z] for x in (lo[0], hi[0]) for z in (lo[1], hi[1])])
        r_far = float(np.linalg.norm(corners, axis=1).max())
        r_near = float(np.linalg.norm(np.clip(0.0, lo, hi)))  # nearest box point to shoulder

        def sin_elbow(r):
            c2 = (r * r - L1 * L1 - L2 * L2) / (2 * L1 * L2)
            return np.sqrt(max(0.0, 1 - c2 * c2)) if abs(c2) <= 1 else -1.0

        worst = min(sin_elbow(r_far), sin_elbow(r_near))
        if r_far > L1 + L2 or r_near < abs(L1 - L2) or worst < cfg.min_sin_elbow:
            raise ValueError(
                f"workspace box {self.limits.workspace} cm mapped at center {cfg.center} m, "
                f"scale {cfg.scale} m/cm spans {r_near:.3f}..{r_far:.3f} m from the shoulder; "
                f"the arm reaches {abs(L1 - L2):.3f}..{L1 + L2:.3f} m and needs "
                f"|sin q2| >= {cfg.min_sin_elbow} (got {worst:.3f}): move ArmConfig.center or "
                f"shrink the workspace")

    @property
    def time(self) -> float:
        return self.governor.time

    @property
    def qpos(self) -> np.ndarray:
        return self.data.qpos.copy()

    def pen(self) -> tuple[np.ndarray, np.ndarray]:
        """Measured pen position (cm) and velocity (cm/s) in task coordinates (from MuJoCo's
        site kinematics, valid after ``mj_forward``)."""
        mj, m, d = self._mj, self.model, self.data
        xz = d.site_xpos[self._site][[0, 2]]
        mj.mj_jacSite(m, d, self._jacp, None, self._site)
        vxz = self._jacp[[0, 2]] @ d.qvel
        return self.config.to_task(xz), vxz / self.config.scale

    def _state(self, acc, flags, torque) -> PlantState:
        p, v = self.pen()
        return PlantState(self.time, p, v, np.array(acc, dtype=float), flags, torque)

    def reset(self, pos) -> PlantState:
        """Arm at rest with the pen at task position ``pos`` (cm). ValueError outside the
        workspace box (which the constructor checked to be reachable)."""
        p = np.asarray(pos, dtype=float).ravel()
        if p.shape != (2,) or not self.limits.contains(p):
            raise ValueError(f"start position {p} cm is not a point of the workspace "
                             f"{self.limits.workspace}")
        mj, d = self._mj, self.data
        mj.mj_resetData(self.model, d)
        d.qpos[:] = inverse_kinematics(self.config.to_plane(p), self.config.link_lengths,
                                       self.config.elbow)
        mj.mj_forward(self.model, d)
        self.governor.reset(p)
        self.n_torque_clipped = 0
        return self._state(np.zeros(2), Intervention.NONE, np.zeros(2))

    def _joint_reference(self, p, v, a):
        cfg = self.config
        L = cfg.link_lengths
        q = inverse_kinematics(cfg.to_plane(p), L, cfg.elbow)
        J = jacobian(q, L)
        qd = np.linalg.solve(J, cfg.scale * v)
        qdd = np.linalg.solve(J, cfg.scale * a - _jdot_qd(q, qd, L))
        return q, qd, qdd

    def step(self, ref: Setpoint | None) -> PlantState:
        """One control tick: governed reference, IK, computed torque, ``n_substeps`` x
        ``mj_step`` with the torque held. ``ref`` None: no fresh command, brake and hold."""
        mj, m, d = self._mj, self.model, self.data
        g = self.governor
        s = g.state  # a copy: built once
        p_s, v_s = s.pos, s.vel
        cmd = g.step(ref)  # the governed reference for this tick starts at (p_s, v_s, cmd.acc)
        q_r, qd_r, qdd_r = self._joint_reference(p_s, v_s, cmd.acc)
        q, qd = d.qpos, d.qvel
        qdd = qdd_r + self._kp * _wrap(q_r - q) + self._kd * (qd_r - qd)
        M = _full_inertia(mj, m, d, self._M)
        tau = M @ qdd + d.qfrc_bias - d.qfrc_passive
        tau_c = np.clip(tau, -self._tau_max, self._tau_max)
        if np.any(tau_c != tau) or not np.all(np.isfinite(tau)):
            self.n_torque_clipped += 1
            tau_c = np.where(np.isfinite(tau_c), tau_c, 0.0)
        d.ctrl[:] = tau_c
        for _ in range(self.config.n_substeps):  # fixed physics step, no wall-clock pacing
            mj.mj_step(m, d)
        mj.mj_forward(m, d)  # derived quantities (M, bias, site) for the new state
        return self._state(cmd.acc, cmd.flags, tau_c.copy())

    def run(self, traj: Trajectory, start=None) -> PlantRun:
        """Reset at rest at ``start`` (default the trajectory's first position) and track
        ``traj`` (its ``dt`` must be the control period)."""
        return run_plant(self, traj, start)
