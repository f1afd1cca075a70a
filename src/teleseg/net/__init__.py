"""Network models: seeded one-way links (delay, loss, duplication, reordering, outages) and
named scenarios. Pure: no sockets, no clocks."""

from .links import (
    BernoulliLoss,
    ConstantDelay,
    DelayModel,
    Duplication,
    GilbertElliott,
    Link,
    LinkStats,
    LogNormalDelay,
    LossModel,
    NoLoss,
    Outage,
    Reorder,
    SendRecord,
    ShiftedGamma,
    SumDelay,
    TraceDelay,
    TraceFormatError,
    UniformJitter,
    measure,
)
from .scenarios import SCENARIOS, Scenario, get_scenario, list_scenarios, make_scenario

__all__ = [
    "BernoulliLoss", "ConstantDelay", "DelayModel", "Duplication", "GilbertElliott", "Link",
    "LinkStats", "LogNormalDelay", "LossModel", "NoLoss", "Outage", "Reorder", "SendRecord",
    "ShiftedGamma", "SumDelay", "TraceDelay", "TraceFormatError", "UniformJitter", "measure",
    "SCENARIOS", "Scenario", "get_scenario", "list_scenarios", "make_scenario",
]
