"""The message schema's rules at their boundaries (protocols/messages.py): each valid edge
case is accepted and the invalid one next to it is refused with a MessageError naming the
field, both built directly and off the wire. Pure, no bank."""

from __future__ import annotations

import json

import pytest

from teleseg.protocols.messages import MAX_BYTES, SCHEMA_VERSION, Message, MessageError

CMD = dict(t_op=0.5, letter="B", entries=(0.0, 0.2), speedup=2.0)


def _bad(match, kind, **kw):
    with pytest.raises(MessageError, match=match):
        Message(kind, kw.pop("seq", 1), kw.pop("send_time", 0.0), **kw)


def test_common_fields_seq_ttl_send_time():
    assert Message("beat", 0, 0.0).seq == 0  # seq 0 is the first
    _bad("seq must be a non-negative integer", "beat", seq=-1)
    _bad("seq must be a non-negative integer", "beat", seq=1.0)
    _bad("send_time must be finite", "beat", send_time=float("inf"))
    _bad("ttl must be finite", "beat", ttl=float("nan"))
    _bad("ttl must be positive", "beat", ttl=0.0)
    assert Message("beat", 1, 0.0, ttl=1e-9).ttl == 1e-9
    _bad("schema version", "beat", version=SCHEMA_VERSION - 1)


def test_a_message_expires_only_when_older_than_its_ttl():
    m = Message("beat", 1, 10.0, ttl=0.5)
    assert m.age(10.25) == 0.25
    assert not m.expired(10.5)  # exactly ttl old: still fresh
    assert m.expired(10.5000001)
    assert not m.expired(9.0)  # from the future (clock offset): not expired


@pytest.mark.parametrize("kind", ["sample", "state"])
def test_samples_and_states_need_a_finite_pose(kind):
    ok = dict(t_op=0.0, position=(1.0, 2.0), velocity=(0.0, 0.0))
    assert Message(kind, 1, 0.0, **ok).kind == kind
    for name in ("t_op", "position", "velocity"):
        _bad(f"a {kind} message needs {name}", kind, **dict(ok, **{name: None}))
    _bad("position/velocity must be finite", kind, **dict(ok, position=(1.0, float("nan"))))
    _bad("position/velocity must be finite", kind, **dict(ok, velocity=(float("inf"), 0.0)))


def test_an_end_needs_t_op_and_a_finite_pen_up_pose_if_any():
    assert Message("end", 1, 0.0, t_op=1.0).position is None
    assert Message("end", 1, 0.0, t_op=1.0, position=(1.0, 2.0)).position == (1.0, 2.0)
    _bad("an end message needs t_op", "end")
    _bad("end position must be finite", "end", t_op=1.0, position=(float("nan"), 0.0))


@pytest.mark.parametrize("kind", ["segment", "letter", "revision"])
def test_commands_need_letter_entries_t_op_and_a_positive_speedup(kind):
    seg = {"segment": 1} if kind == "segment" else {}
    assert Message(kind, 1, 0.0, **CMD, **seg).is_command()
    for name in ("letter", "entries", "t_op"):
        _bad("needs letter, entries and t_op", kind, **dict(CMD, **{name: None}), **seg)
    for s in (None, 0.0, -1.0, float("inf")):
        _bad("needs a positive speedup", kind, **dict(CMD, speedup=s), **seg)
    assert Message(kind, 1, 0.0, **dict(CMD, speedup=1e-6), **seg).speedup == 1e-6
    # entries may repeat (a state skipped in one sample), never go back, never be NaN
    assert Message(kind, 1, 0.0, **dict(CMD, entries=(0.0, 0.2, 0.2)), **seg)
    _bad("non-decreasing", kind, **dict(CMD, entries=(0.0, 0.2, 0.1)), **seg)
    _bad("non-decreasing", kind, **dict(CMD, entries=(0.0, float("nan"))), **seg)
    assert not Message("end", 1, 0.0, t_op=0.0).is_command()


def test_a_segment_needs_its_segment_and_tempo_must_be_positive():
    _bad("a segment message needs segment", "segment", **CMD)
    assert Message("letter", 1, 0.0, **CMD).segment is None  # a letter needs none
    assert Message("letter", 1, 0.0, **CMD, tempo=0.5).tempo == 0.5
    for t in (0.0, -1.0, float("inf")):
        _bad("tempo must be a positive number", "letter", **CMD, tempo=t)
    _bad("tempo must be a positive number", "beat", tempo=0.0)  # whatever the kind


def test_stroke_phase_start_and_ack():
    assert Message("beat", 1, 0.0, stroke=0).stroke == 0
    _bad("stroke must be a non-negative integer", "beat", stroke=-1)
    _bad("stroke must be a non-negative integer", "beat", stroke=1.5)
    assert Message("start", 1, 0.0, stroke=0, position=(0.0, 0.0)).kind == "start"
    _bad("a start message needs stroke and position", "start", position=(0.0, 0.0))
    _bad("a start message needs stroke and position", "start", stroke=0)
    _bad("start position must be finite", "start", stroke=0, position=(float("nan"), 0.0))
    assert Message("beat", 1, 0.0, phase="ready").phase == "ready"
    _bad("phase must be one of", "beat", phase="dancing")
    assert Message("ack", 1, 0.0, acked=(0, 3)).acked == (0, 3)
    for acked in (None, (), (-1,), (1.0,)):
        _bad("an ack message needs acked", "ack", acked=acked)


def _wire(**fields):
    d = dict(kind="letter", seq=1, send_time=0.0, ttl=1.0, t_op=0.5, letter="B",
             entries=[0.0, 0.2], speedup=2.0, version=SCHEMA_VERSION)
    d.update(fields)
    return json.dumps({k: v for k, v in d.items() if v is not None}).encode()


def test_off_the_wire_every_field_has_its_json_type():
    m = Message.from_bytes(_wire())
    assert m.entries == (0.0, 0.2) and isinstance(m.entries, tuple)
    for name, bad, what in (
            ("ttl", "1", "ttl must be a number"), ("ttl", True, "ttl must be a number"),
            ("t_op", [0.5], "t_op must be a number"), ("speedup", "2", "speedup must be a number"),
            ("tempo", "1", "tempo must be a number"),
            ("seq", 1.0, "seq must be an integer"), ("seq", True, "seq must be an integer"),
            ("segment", "1", "segment must be an integer"), ("stroke", 2.0, "stroke must be an"),
            ("letter", 7, "letter must be text"), ("session", ["a"], "session must be text"),
            ("phase", 1, "phase must be text"), ("kind", None, "malformed field"),
            ("entries", [0, "1"], "entries must be a list of numbers"),
            ("entries", [0, True], "entries must be a list of numbers"),
            ("position", 3.0, "position must be a list of numbers"),
            ("velocity", {"x": 1}, "velocity must be a list of numbers"),
            ("waypoints", [[0, 1], [2, "3"]], "waypoints must be a list of lists"),
            ("waypoints", [0, 1], "waypoints must be a list of lists"),
            ("waypoints", "ab", "waypoints must be a list of lists"),
            ("acked", [1, True], "acked must be a list of integers"),
            ("acked", [1.0], "acked must be a list of integers"),
            ("acked", 3, "acked must be a list of integers"),
            ("version", None, "schema version None"),
            ("version", SCHEMA_VERSION + 1, "schema version")):
        with pytest.raises(MessageError, match=what):
            Message.from_bytes(_wire(**{name: bad}))
    # the schema's own rule, not 'malformed field', when the types are right
    with pytest.raises(MessageError, match="ttl must be positive"):
        Message.from_bytes(_wire(ttl=0))
    with pytest.raises(MessageError, match="ttl must be finite"):
        Message.from_bytes(_wire(ttl=10 ** 400))  # a JSON number too large for a float
    m = Message.from_bytes(_wire(kind="segment", segment=1, waypoints=[[0, 1], [2, 3]]))
    assert m.waypoints == ((0.0, 1.0), (2.0, 3.0)) and isinstance(m.waypoints[0], tuple)
    a = Message.from_bytes(_wire(kind="ack", acked=[2, 5]))
    assert a.acked == (2, 5) and isinstance(a.acked, tuple)


def test_the_wire_rejects_what_is_not_one_json_object_and_shows_a_short_value():
    with pytest.raises(MessageError, match="a message is a JSON object"):
        Message.from_bytes(b"[1, 2]")
    with pytest.raises(MessageError, match="not a JSON message"):
        Message.from_bytes(b'{"kind": ')
    long = "x" * 100
    with pytest.raises(MessageError) as err:
        Message.from_bytes(_wire(ttl=long))
    shown = str(err.value).split("got ", 1)[1]
    assert shown == repr(long)[:37] + "..." and len(shown) == 40
    with pytest.raises(MessageError) as err:
        Message.from_bytes(_wire(ttl="x" * 38))  # repr 40 characters: shown whole
    assert str(err.value).endswith("got " + repr("x" * 38))
    with pytest.raises(MessageError) as err:
        Message.from_bytes(_wire(ttl="x" * 39))  # repr 41 characters: cut to 40
    assert str(err.value).endswith("got " + repr("x" * 39)[:37] + "...")


def test_the_largest_accepted_message_is_max_bytes():
    blob = _wire()
    padded = b" " * (MAX_BYTES - len(blob)) + blob  # JSON allows the leading blanks
    assert len(padded) == MAX_BYTES
    assert Message.from_bytes(padded) == Message.from_bytes(blob)
    with pytest.raises(MessageError, match="more than"):
        Message.from_bytes(b" " + padded)


# ------------------------------------------------------------------------------ placement
PLACED = dict(CMD, origin=(1.0, -2.0), scale=1.15, linear=(1.1, 0.2, 0.0, 0.9))


def test_a_placed_command_needs_a_finite_origin_and_bounded_scale_and_map():
    from teleseg.protocols.messages import LINEAR_BOUNDS, SCALE_BOUNDS

    m = Message("letter", 1, 0.0, **PLACED)
    assert m.placed() and not Message("letter", 1, 0.0, **CMD).placed()
    assert Message("letter", 1, 0.0, **dict(CMD, origin=(0.0, 0.0))).scale is None
    for kind in ("sample", "end", "beat", "state"):  # placement is for commands only
        _bad("for commands", kind, t_op=0.0, position=(0.0, 0.0), velocity=(0.0, 0.0),
             origin=(0.0, 0.0))
    _bad("needs origin", "letter", **dict(PLACED, origin=None))
    _bad("needs origin", "letter", **dict(CMD, scale=1.0))
    _bad("origin must be finite", "letter", **dict(PLACED, origin=(float("nan"), 0.0)))
    _bad("origin must be finite", "letter", **dict(PLACED, origin=()))
    lo, hi = SCALE_BOUNDS
    for s in (lo, hi, 1.0):
        assert Message("letter", 1, 0.0, **dict(PLACED, scale=s)).scale == s
    for s in (lo * 0.999, hi * 1.001, 0.0, -1.0, float("inf"), float("nan")):
        _bad("scale must be a number within", "letter", **dict(PLACED, scale=s))
    # the map: 2x2, finite, no mirror, singular values within LINEAR_BOUNDS (the ends too)
    a, b = LINEAR_BOUNDS
    for ok in ((a, 0.0, 0.0, b), (b, 0.0, 0.0, a), (0.0, -1.0, 1.0, 0.0)):  # a rotation
        assert Message("letter", 1, 0.0, **dict(PLACED, linear=ok)).linear == ok
    _bad("linear must be 4 finite numbers", "letter", **dict(PLACED, linear=(1.0, 0.0, 1.0)))
    _bad("linear must be 4 finite numbers", "letter",
         **dict(PLACED, linear=(1.0, 0.0, 0.0, float("inf"))))
    _bad("with a 2-d origin", "letter", **dict(PLACED, origin=(0.0, 0.0, 0.0)))
    for bad in ((-1.0, 0.0, 0.0, 1.0),  # a mirror
                (1.0, 1.0, 1.0, 1.0),  # flat
                (a * 0.99, 0.0, 0.0, 1.0), (1.0, 0.0, 0.0, b * 1.01),
                (1.0, 1.5, 0.0, 1.0)):  # a shear whose singular values leave the bounds
        _bad("linear must keep the letter's orientation", "letter", **dict(PLACED, linear=bad))


def test_placement_off_the_wire_and_the_bytes_of_messages_without_it():
    m = Message.from_bytes(_wire(origin=[1, -2], scale=1.15, linear=[1.1, 0.2, 0, 0.9]))
    assert m.origin == (1.0, -2.0) and m.linear == (1.1, 0.2, 0.0, 0.9) and m.scale == 1.15
    assert Message.from_bytes(m.to_bytes()) == m
    for name, bad, what in (("origin", [0, "1"], "origin must be a list of numbers"),
                            ("origin", 3.0, "origin must be a list of numbers"),
                            ("linear", [1, 0, 0, True], "linear must be a list of numbers"),
                            ("scale", "1", "scale must be a number"),
                            ("scale", True, "scale must be a number")):
        with pytest.raises(MessageError, match=what):
            Message.from_bytes(_wire(**dict({"origin": [0.0, 0.0]}, **{name: bad})))
    with pytest.raises(MessageError, match="scale must be a number within"):
        Message.from_bytes(_wire(origin=[0.0, 0.0], scale=10 ** 400))
    # the placement fields are written only when present: a message without them has the
    # bytes it had before they existed (main's encoder, before this change, wrote these)
    gold = [(Message("letter", 7, 1.25, ttl=0.5, session="s", t_op=1.0, letter="B",
                     entries=(0.0, 0.5), speedup=2.0, tempo=1.2, stroke=3),
             b'{"acked":null,"entries":[0.0,0.5],"kind":"letter","letter":"B","phase":null,'
             b'"position":null,"segment":null,"send_time":1.25,"seq":7,"session":"s",'
             b'"speedup":2.0,"stroke":3,"t_op":1.0,"tempo":1.2,"ttl":0.5,"velocity":null,'
             b'"version":3,"waypoints":null}'),
            (Message("sample", 9, 1.5, t_op=1.5, position=(1.0, 2.0), velocity=(0.5, -0.5)),
             b'{"acked":null,"entries":null,"kind":"sample","letter":null,"phase":null,'
             b'"position":[1.0,2.0],"segment":null,"send_time":1.5,"seq":9,"session":"default",'
             b'"speedup":null,"stroke":null,"t_op":1.5,"tempo":null,"ttl":1.0,'
             b'"velocity":[0.5,-0.5],"version":3,"waypoints":null}')]
    for msg, blob in gold:
        assert msg.to_bytes() == blob
        assert Message.from_bytes(blob) == msg
    # a placed command: the same bytes with its fields in their sorted places
    placed = Message("letter", 7, 1.25, ttl=0.5, session="s", t_op=1.0, letter="B",
                     entries=(0.0, 0.5), speedup=2.0, tempo=1.2, stroke=3, origin=(1.0, 2.0),
                     scale=0.75)
    assert placed.to_bytes() == gold[0][1].replace(
        b'"letter":"B",', b'"letter":"B","origin":[1.0,2.0],').replace(
        b'"position":null,', b'"position":null,"scale":0.75,')
