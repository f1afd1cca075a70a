"""Discrete-event simulation on a virtual clock: simulator, clocks, link channels."""

from .channel import Channel
from .clock import Clock, ManualClock, VirtualClock, WallClock
from .core import Event, PeriodicTask, Simulator

__all__ = ["Channel", "Clock", "Event", "ManualClock", "PeriodicTask", "Simulator",
           "VirtualClock", "WallClock"]
