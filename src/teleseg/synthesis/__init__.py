"""The Edge's motion synthesis, as pure numpy functions (no I/O, no clocks).

* :mod:`.lqt`: finite-horizon time-varying LQ tracking (Riccati backward pass, rollout from any
  state) and the exact discrete double integrator.
* :mod:`.reference`: eq. (14)-(16): predicted HSMM states -> step-wise reference -> LQT.
* :mod:`.retime`: the same motion ``s`` times faster, within velocity/acceleration limits.
* :mod:`.replay`: Protocol I, pre-stored segment templates replayed faster from the robot.
"""

from .lqt import LQTError, LQTSolution, double_integrator, lqt_backward, lqt_cost, rollout
from .reference import (
    DEFAULT_R,
    Reference,
    StateTargets,
    build_reference,
    compress_states,
    expected_remaining_steps,
    predict_state_marginals,
    predict_state_sequence,
    state_targets,
    synthesize,
    synthesize_letter,
    track,
)
from .replay import nearest_waypoint, replay_segment
from .retime import feasible_speedup, synthesize_fast, time_normalized_distance
from .trajectory import InfeasibleSpeedup, Limits, Trajectory, rollout_limited

__all__ = [
    "DEFAULT_R", "InfeasibleSpeedup", "LQTError", "LQTSolution", "Limits", "Reference",
    "StateTargets", "Trajectory", "build_reference", "compress_states", "double_integrator",
    "expected_remaining_steps", "feasible_speedup", "lqt_backward", "lqt_cost",
    "nearest_waypoint", "predict_state_marginals", "predict_state_sequence", "replay_segment",
    "rollout", "rollout_limited", "state_targets", "synthesize", "synthesize_fast",
    "synthesize_letter", "time_normalized_distance", "track",
]
