"""Plants the Edge drives at its control rate, behind one safety filter.

* :mod:`.limits`: :class:`RobotLimits` (data) and the :class:`SafetyFilter` every command
  passes: acceleration norm, speed, stop-before-the-wall workspace, NaN/inf -> brake.
* :mod:`.integrator`: the paper's 2D double integrator (exact ZOH) with PD + feed-forward
  tracking.
* :mod:`.arm`: a 2-link MuJoCo arm (extra ``teleseg[arm]``, imported lazily) with analytic IK
  and computed-torque control, same stepwise API in task coordinates.
* :mod:`.loop`: keep a plant's simulated time in step with a wall (or virtual) clock.
* :mod:`.references`: analytic test motions (circle, figure-eight).

Every plant: ``reset(pos) -> PlantState``, ``step(Setpoint | None) -> PlantState``,
``run(trajectory) -> PlantRun``.
"""

from .base import (
    PlantRun,
    PlantState,
    Setpoint,
    TrackingError,
    run_plant,
    setpoints,
    tracking_error,
)
from .integrator import DEFAULT_CONTROL_DT, IntegratorPlant, TrackingGains, tracking_acceleration
from .limits import (
    DEFAULT_WORKSPACE,
    Intervention,
    RobotLimits,
    SafeCommand,
    SafetyFilter,
    brake_command,
    in_safe_set,
    safe_acceleration,
    stopping_distance,
)
from .loop import RealtimeLoop
from .references import circle, figure_eight

__all__ = [
    "DEFAULT_CONTROL_DT", "DEFAULT_WORKSPACE", "Intervention", "IntegratorPlant", "PlantRun",
    "PlantState", "RealtimeLoop", "RobotLimits", "SafeCommand", "SafetyFilter", "Setpoint",
    "TrackingError", "TrackingGains", "brake_command", "circle", "figure_eight", "in_safe_set",
    "make_plant",
    "run_plant", "safe_acceleration", "setpoints", "stopping_distance", "tracking_acceleration",
    "tracking_error",
]


def make_plant(kind: str, control_hz: float = 250.0):
    """A plant by name: ``integrator`` (the double integrator) or ``arm`` (the MuJoCo arm,
    extra ``arm``), stepped at ``control_hz``."""
    if kind == "integrator":
        return IntegratorPlant(dt=1.0 / control_hz)
    if kind == "arm":
        from .arm import ArmConfig, ArmPlant

        return ArmPlant(config=ArmConfig(control_dt=1.0 / control_hz))
    raise ValueError(f"plant must be 'integrator' or 'arm', got {kind!r}")


def __getattr__(name: str):
    # the MuJoCo arm is optional: `from teleseg.plants import ArmPlant` imports it on demand
    if name in ("ArmPlant", "ArmConfig"):
        from . import arm

        return getattr(arm, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
