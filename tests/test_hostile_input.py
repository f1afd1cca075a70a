"""What the fuzzer (teleseg.bench.fuzz) found, each pinned by a test that failed before the
fix: payloads that passed the schema and then crashed the Edge's synthesis or control loop, or
kept a plan alive forever. No processes here; the live fuzz is in tests/test_faults.py."""

from __future__ import annotations

import json

import numpy as np
import pytest

from teleseg.live.guard import MAX_TTL_S, screen
from teleseg.protocols import SCHEMA_VERSION, Edge, Message, MessageError
from teleseg.synthesis.trajectory import Limits


def _blob(**fields) -> bytes:
    d = {"kind": "letter", "seq": 3, "send_time": 0.0, "ttl": 2.5, "session": "s",
         "letter": "A", "entries": [0.0], "t_op": 0.0, "speedup": 2.0, "stroke": 1,
         "version": SCHEMA_VERSION}
    d.update(fields)
    return json.dumps(d).encode()


@pytest.mark.parametrize("field,value", [
    ("segment", "1"), ("segment", 1.5), ("segment", True), ("letter", 5), ("letter", ["A"]),
    ("seq", True), ("seq", 3.0), ("stroke", 1.5), ("stroke", False), ("t_op", "x"),
    ("t_op", True), ("speedup", True), ("send_time", "0"), ("ttl", [1.0]),
    ("position", "12"), ("entries", "01"), ("entries", {"a": 1}), ("session", 7),
    ("waypoints", [1.0, 2.0]), ("phase", 3),
])
def test_a_field_of_the_wrong_type_is_refused_by_the_schema(field, value):
    """Before: a text segment passed the schema and the Edge's ``0 <= "1"`` raised in the
    control loop (the Edge died); a text position became one coordinate per character."""
    if field == "segment":
        blob = _blob(kind="segment", segment=value)
    elif field == "waypoints":
        blob = _blob(kind="segment", segment=0, waypoints=value)
    else:
        blob = _blob(**{field: value})
    with pytest.raises(MessageError, match=field):
        Message.from_bytes(blob)


def test_json_numbers_of_either_kind_are_still_taken():
    m = Message.from_bytes(_blob(send_time=1, ttl=2, t_op=0, speedup=2, entries=[0, 1]))
    assert m.send_time == 1.0 and m.entries == (0.0, 1.0) and m.speedup == 2.0


@pytest.mark.parametrize("fields", [
    {"speedup": 1e-300},  # before: ZeroDivisionError in the synthesis (r / s**4)
    {"speedup": 1e300},
    {"entries": [0.01 * i for i in range(245)]},  # before: IndexError (more entries than
                                                   # the letter has states)
    {"tempo": 1e-12},  # before: a duration model 6.5e13 steps long (MemoryError, 473 TiB)
    {"tempo": 1e6},
])
def test_a_command_the_synthesis_cannot_take_is_rejected_not_computed(small_bank, fields):
    edge = Edge(small_bank, Limits(300.0, 1e4))  # no planner: computed inside on_message
    edge.reset(np.zeros(2))
    msg = Message.from_bytes(_blob(**fields))
    edge.on_message(0.0, msg)
    assert edge.stats.rejected == 1 and edge.plan is None
    assert edge.reference(0.1).mode == "hold"


def test_the_edge_screens_what_the_schema_cannot_know():
    ok = Message("sample", 1, 10.0, ttl=2.5, t_op=0.1, position=(1.0, 2.0),
                 velocity=(0.0, 0.0))
    assert screen(ok, 10.05, 0.001, 2) is None
    # from the future (beyond the clock estimate's error): it would never expire
    why = screen(Message("beat", 2, 20.0, ttl=2.5), 10.0, 0.001, 2)
    assert why and "future" in why
    # a time-to-live longer than the Edge accepts: a captured message would stay fresh
    why = screen(Message("beat", 2, 10.0, ttl=MAX_TTL_S * 10), 10.0, 0.001, 2)
    assert why and "ttl" in why
    # coordinates the robot does not have
    why = screen(Message("start", 3, 10.0, stroke=1, position=(0.0, 0.0, 0.0)), 10.0, 0.001, 2)
    assert why and "coordinates" in why
    why = screen(Message("sample", 4, 10.0, t_op=0.0, position=(1.0,), velocity=(0.0, 0.0)),
                 10.0, 0.001, 2)
    assert why and "coordinates" in why
    # numbers past what JSON peers can count exactly
    why = screen(Message("beat", 2**64, 10.0), 10.0, 0.001, 2)
    assert why and "seq" in why
    why = screen(Message("start", 5, 10.0, stroke=10**30, position=(0.0, 0.0)), 10.0, 0.001, 2)
    assert why and "stroke" in why
    # a placed command whose origin has other coordinates than the robot
    placed = Message("letter", 6, 10.0, t_op=0.0, letter="A", entries=(0.0,), speedup=2.0,
                     origin=(0.0, 0.0, 0.0))
    why = screen(placed, 10.0, 0.001, 2)
    assert why and "coordinates" in why and "origin" in why
