"""What every plant shares: the per-tick setpoint it is asked to track, the state it reports,
and a batch run over a :class:`~teleseg.synthesis.Trajectory`.

A plant is a block with a periodic update (STYLE 6-7): ``reset(...) -> PlantState`` puts it at
rest (or in a given state), ``step(setpoint) -> PlantState`` advances it by one control period
``dt``, and ``run(trajectory)`` is the batch convenience on top. All positions are task
coordinates (cm), the letter plane.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np

from ..synthesis.trajectory import Trajectory
from .limits import Intervention, RobotLimits

__all__ = ["Plant", "PlantRun", "PlantState", "Setpoint", "TrackingError", "run_plant",
           "setpoints", "tracking_error"]


class Setpoint(NamedTuple):
    """What to track during one control tick, in task coordinates.

    pos : array, shape (n_dims,)
        Desired position at the tick (cm).
    vel : array, shape (n_dims,), or None
        Desired velocity (cm/s); None for zero.
    acc : array, shape (n_dims,), or None
        Feed-forward acceleration held over the tick (cm/s^2); None for zero. For a
        :class:`~teleseg.synthesis.Trajectory`, ``controls[k]``.
    """

    pos: np.ndarray
    vel: np.ndarray | None = None
    acc: np.ndarray | None = None


class PlantState(NamedTuple):
    """The plant after a step (or a reset).

    t : float
        Time (s) since the reset.
    pos, vel : array, shape (n_dims,)
        Pen position (cm) and velocity (cm/s), task coordinates, as measured.
    acc : array, shape (n_dims,)
        Task acceleration command applied over the step just taken, after the safety filter
        (cm/s^2); zeros after a reset.
    flags : Intervention
        What the safety filter changed in this step's command.
    torque : array, shape (n_joints,), or None
        Joint torques applied over the step (N m), after clipping; None for the integrator.
    """

    t: float
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    flags: Intervention = Intervention.NONE
    torque: np.ndarray | None = None


class Plant(Protocol):
    limits: RobotLimits
    dt: float

    def reset(self, state) -> PlantState: ...

    def step(self, ref: Setpoint | None) -> PlantState: ...


class PlantRun(NamedTuple):
    """A batch run: ``T`` control steps from a reset.

    t : array, shape (T + 1,)
    pos, vel : array, shape (T + 1, n_dims)
    acc : array, shape (T, n_dims)
        Filtered task acceleration commands.
    flags : int array, shape (T,)
        :class:`Intervention` bits per step.
    torque : array, shape (T, n_joints), or None
    n_interventions : int
        Steps whose command the safety filter changed.
    n_torque_clipped : int
        Steps at which at least one joint torque was clipped to its limit (0 for the integrator).
    """

    t: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    flags: np.ndarray
    torque: np.ndarray | None
    n_interventions: int
    n_torque_clipped: int


class TrackingError(NamedTuple):
    """rms, max : float, position error norms over the samples (cm)."""

    rms: float
    max: float


def setpoints(traj: Trajectory):
    """One :class:`Setpoint` per control step of ``traj``: ``(positions[k], velocities[k],
    controls[k])``, ``k = 0 .. N-1``."""
    for k in range(traj.n_steps):
        yield Setpoint(traj.positions[k], traj.velocities[k], traj.controls[k])


def run_plant(plant, traj: Trajectory, start=None) -> PlantRun:
    """Reset ``plant`` at ``start`` (default ``traj.positions[0]``, at rest) and track ``traj``.

    ``traj.dt`` must equal the plant's control period. The counters in the result cover this run
    only (``reset`` zeroes them).
    """
    if not np.isclose(traj.dt, plant.dt, rtol=1e-9, atol=0):
        raise ValueError(f"trajectory dt {traj.dt} differs from the plant's control period "
                         f"{plant.dt}; resample the trajectory or build the plant with "
                         f"dt={traj.dt}")
    first = plant.reset(traj.positions[0] if start is None else start)
    states = [first]
    for sp in setpoints(traj):
        states.append(plant.step(sp))
    steps = states[1:]
    torque = (np.array([s.torque for s in steps]) if steps and steps[0].torque is not None
              else None)
    n_dims = first.pos.shape[0]
    return PlantRun(
        t=np.array([s.t for s in states]),
        pos=np.array([s.pos for s in states]),
        vel=np.array([s.vel for s in states]),
        acc=np.array([s.acc for s in steps]).reshape(-1, n_dims),
        flags=np.array([int(s.flags) for s in steps], dtype=int),
        torque=torque,
        n_interventions=plant.filter.n_interventions,  # reset() zeroes the counters
        n_torque_clipped=getattr(plant, "n_torque_clipped", 0),
    )


def tracking_error(run: PlantRun, traj: Trajectory) -> TrackingError:
    """Position error of ``run`` against ``traj`` sample by sample (cm)."""
    if run.pos.shape != traj.positions.shape:
        raise ValueError(f"run has {run.pos.shape} positions, trajectory {traj.positions.shape}")
    e = np.linalg.norm(run.pos - traj.positions, axis=1)
    return TrackingError(float(np.sqrt(np.mean(e * e))), float(e.max()))
