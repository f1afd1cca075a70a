"""The safety filter's interventions as a session figure: ticks at which it changed what the
Edge asked for, by reason; a hold (no command: brake) is not an intervention."""

from __future__ import annotations

import numpy as np

from teleseg.plants.limits import Intervention as F
from teleseg.plants.limits import RobotLimits
from teleseg.sim.teleop import Dropped, SessionConfig, SessionTrace, evaluate


def test_interventions_count_changed_commands_not_holds():
    """Before: every nonzero flag counted, so a robot braking after a stop (HOLD on each tick)
    looked like a filter clipping every tick."""
    flags = [0, F.HOLD, F.HOLD, F.ACCELERATION, F.SPEED | F.ACCELERATION, F.WORKSPACE, 0,
             F.HOLD, F.NONFINITE, 0]
    n = len(flags)
    z = np.zeros((n, 2))
    tr = SessionTrace(t=np.arange(n) * 0.004, pos=z, vel=z, acc=z,
                      progress=np.arange(n) * 0.004, mode=np.array(["follow"] * n),
                      flags=np.array([int(f) for f in flags]), robot_finish=None,
                      delays=[0.0], executed=[], executed_at=[], committed_letter=None,
                      revisions=0, speedups=[], dropped=Dropped())
    r = evaluate(tr, np.zeros((5, 2)), 1 / 60, "A", SessionConfig("direct", "none"),
                 RobotLimits(), 0.004, {}, None)
    assert r.interventions == 4 and r.ticks == n
    assert r.filter_counts == {"NONFINITE": 1, "ACCELERATION": 2, "SPEED": 1, "WORKSPACE": 1}
    assert r.record()["filter_counts"]["ACCELERATION"] == 2
