"""What the live Edge checks of a message that the schema cannot: the robot's dimensions, the
session's clock and the range of the counters. A message that fails is refused (counted by
reason with the payloads the parser refused, logged) before it reaches the Edge block.

Found by ``teleseg bench fuzz``: a send time far in the future made a message look fresh
forever (and kept an autonomous plan valid forever, ``send_time + ttl``); so did a huge
time-to-live; a start or sample with three coordinates for a planar robot failed inside the
control loop; a sequence number past 2^53 cannot be told from its neighbours by a JSON peer
that reads numbers as doubles, and would block every later message of the stream.
"""

from __future__ import annotations

from ..protocols.messages import Message

__all__ = ["FUTURE_SLACK_S", "MAX_COUNT", "MAX_TTL_S", "screen"]

MAX_TTL_S = 10.0
"""Longest time-to-live the Edge accepts (the Remote sends 2.5 s)."""
FUTURE_SLACK_S = 0.25
"""How far a send time may be ahead of its receipt, beyond the clock estimate's error."""
MAX_COUNT = 2**53
"""Sequence and stroke numbers must stay below this (exact in every JSON reader)."""


def screen(msg: Message, t_recv: float, clock_error: float, n_dims: int) -> str | None:
    """Why the Edge refuses ``msg`` received at ``t_recv`` (session time, with the clock
    estimate's ``clock_error``), or None. The reason's text up to `` (`` is its counter."""
    if msg.seq >= MAX_COUNT:
        return f"seq out of range ({msg.seq} >= 2^53)"
    if msg.stroke is not None and msg.stroke >= MAX_COUNT:
        return f"stroke out of range ({msg.stroke} >= 2^53)"
    if msg.ttl > MAX_TTL_S:
        return f"ttl too long ({msg.ttl:g} s > {MAX_TTL_S:g} s)"
    ahead = msg.send_time - t_recv
    if ahead > clock_error + FUTURE_SLACK_S:
        return f"sent in the future ({ahead:.3g} s ahead of its receipt)"
    for name in ("position", "velocity", "origin"):
        v = getattr(msg, name)
        if v is not None and len(v) != n_dims:
            return f"wrong number of coordinates ({name} has {len(v)}, the robot {n_dims})"
    if msg.waypoints is not None and any(len(w) != n_dims for w in msg.waypoints):
        return f"wrong number of coordinates (waypoints, the robot has {n_dims})"
    return None
