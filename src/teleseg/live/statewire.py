"""The robot's 60 Hz state on the wire without building a :class:`~teleseg.protocols.Message`
for each: the bytes ``Message("state", ...).to_bytes()`` writes, from a template made once per
session out of the schema itself (every field in sorted order, the defaults as the schema
has them), with only the seven fields that change filled in.

An Edge publishes a state every fourth control tick; the message's construction (its schema
checks) and encoding cost about 27 µs of the tick's budget on this machine, the template about
a fifth of that. ``tests/test_liveperf2.py`` checks that the bytes are those of the schema's
encoding and that the Remote decodes them to the same message. Values the schema would refuse
(a non-finite position, velocity or time) take the schema's path, which raises as before.
"""

from __future__ import annotations

import json
import math

import numpy as np

from ..protocols.messages import _SORTED_FIELDS, PHASES, Message

__all__ = ["StateEncoder"]

_VARIABLE = ("phase", "position", "send_time", "seq", "stroke", "t_op", "velocity")
_PHASE_JSON = {p: json.dumps(p) for p in PHASES}
_repr = float.__repr__  # what json writes for a float


class StateEncoder:
    """``encode(seq, send_time, t_op, position, velocity, stroke, phase) -> bytes`` for the
    states of ``session`` (``position``, ``velocity``: sequences of floats)."""

    def __init__(self, session: str):
        self.session = session
        base = Message("state", 0, 0.0, session=session, t_op=0.0, position=(0.0,),
                       velocity=(0.0,), phase="idle")
        fields = {name: getattr(base, name) for name in _SORTED_FIELDS}
        for name in _VARIABLE:
            fields[name] = f"\x00{name}\x00"
        text = json.JSONEncoder(separators=(",", ":")).encode(fields).replace("%", "%%")
        for name in _VARIABLE:
            text = text.replace(f'"\\u0000{name}\\u0000"', f"%({name})s")
        self._template = text

    def encode(self, seq: int, send_time: float, t_op: float, position, velocity,
               stroke: int | None, phase: str) -> bytes:
        pos = position.tolist() if type(position) is np.ndarray else list(map(float, position))
        vel = velocity.tolist() if type(velocity) is np.ndarray else list(map(float, velocity))
        phase_json = _PHASE_JSON.get(phase)
        if (phase_json is None or type(seq) is not int or seq < 0
                or not (math.isfinite(send_time) and math.isfinite(t_op)
                        and all(map(math.isfinite, pos)) and all(map(math.isfinite, vel)))
                or (stroke is not None and (type(stroke) is not int or stroke < 0))):
            return self.message(seq, send_time, t_op, pos, vel, stroke, phase).to_bytes()
        return (self._template % {
            "phase": phase_json, "position": "[" + ",".join(map(_repr, pos)) + "]",
            "send_time": _repr(float(send_time)), "seq": int.__repr__(seq),
            "stroke": "null" if stroke is None else int.__repr__(stroke),
            "t_op": _repr(float(t_op)), "velocity": "[" + ",".join(map(_repr, vel)) + "]",
        }).encode()

    def message(self, seq, send_time, t_op, position, velocity, stroke, phase) -> Message:
        """The same state as a :class:`Message` (the schema's checks: raises where they do)."""
        return Message("state", seq, float(send_time), session=self.session,
                       t_op=float(t_op), position=tuple(map(float, position)),
                       velocity=tuple(map(float, velocity)), stroke=stroke, phase=phase)
