"""The one message schema for everything that crosses the network between Remote and Edge.

Version :data:`SCHEMA_VERSION`. A message is a flat record; its ``kind`` says which optional
fields it carries. The same bytes go over the simulated links now and over Eclipse Zenoh later
(:meth:`Message.to_bytes` / :meth:`Message.from_bytes`: UTF-8 JSON, keys sorted, with the
schema version; no pickle).

========== =================================================================================
kind       meaning and fields
========== =================================================================================
sample     one operator sample for direct following: ``position`` (cm), ``velocity`` (cm/s),
           ``t_op`` (operator time, s)
segment    execute a letter autonomously up to the end of a segment: ``letter``, ``segment``
           (last HSMM state, or stationary-point segment, to execute), ``entries`` (operator
           times at which the letter's segments began so far), ``speedup``, ``t_op``;
           ``waypoints`` for stationary-point segments (Protocol I); ``letter`` may name a
           super-node of the bank's motion tree (``{B,P}``: its meta-segment, the tree
           protocol); ``tempo``: the operator's measured tempo relative to the
           demonstrations (optional, 1 if absent): the Edge synthesizes the models of that
           tempo, so ``speedup`` is relative to this operator; ``origin``, ``scale``,
           ``linear``: where and how the operator draws the letter (optional, all absent:
           the bank's letter at the bank's place and size; below)
letter     the Remote commits: finish the whole letter autonomously; same fields as segment
revision   the Remote changed its mind after a commit: the corrected letter and timeline;
           the Edge blends from its actual state onto the new plan
end        the operator lifted the pen: the letter is over (``t_op``); ``position``: where the
           pen was lifted (optional). Idempotent: the Remote repeats it, fresh, until the
           robot's progress shows it arrived
state      Edge to Remote: the robot's ``position``, ``velocity`` and progress ``t_op``
           (for the operator's display); live also ``stroke`` (the letter it is on) and
           ``phase`` (one of :data:`PHASES`)
start      Remote to Edge, live: a new letter (``stroke``) begins at ``position``; the Edge
           brings the robot there, at rest, and reports ``phase`` "ready"
beat       Remote to Edge, live: the Remote is alive (keeps an autonomous plan valid)
ack        Edge to Remote: ``acked``, the ``seq`` of every command and end it accepted since
           its last ack (a dropped or refused command is never acknowledged)
clock      a node's reply to a clock query: its clock at ``send_time``
========== =================================================================================

Common fields: ``seq`` (per sender, strictly increasing), ``send_time`` (s; in the session's
time base, the Remote's clock: an Edge stamps with its estimate of that clock), ``ttl`` (s;
the Edge drops a message older than this on arrival and never executes it late),
``session``; live, ``stroke`` on everything the Remote sends for one letter.

Placement (commands only): the Remote recognizes a letter at any place, and with a scale grid
at any size (``Remote(..., scales=..., adapt_space=...)``); the Edge then synthesizes the
letter where and as big as the operator draws it. ``origin`` is the letter's pen-down position
(cm, the operator's first sample); ``scale`` the top letter's size relative to the bank's (the
recognizer's grid, within :data:`SCALE_BOUNDS`; absent: 1); ``linear`` the operator's shared
2x2 map (row-major, from ``adapt_space``: singular values within :data:`LINEAR_BOUNDS`, no
mirror; absent: the identity). The bank's letter, relative to its mean start, is mapped by
``scale * linear`` (positions and velocities alike) and moved to ``origin``
(:func:`teleseg.synthesis.placement.place_letter`). ``scale`` and ``linear`` need ``origin``.

Version 2 added ``start``, ``beat``, ``ack``, ``clock`` and the fields ``stroke``, ``phase``,
``acked``; version 3 the field ``tempo``, and later the placement fields ``origin``, ``scale``
and ``linear`` without a new version: they are written only when present
(:data:`OMITTED_WHEN_ABSENT`), so every message without them has the bytes it had, and a node
that does not know them refuses a placed command as having unknown fields (it never executes
it at the wrong place). :data:`MAX_BYTES` is the largest message a node accepts off the wire.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

SCHEMA_VERSION = 3
KINDS = ("sample", "segment", "letter", "revision", "end", "state", "start", "beat", "ack",
         "clock")
_COMMAND_KINDS = ("segment", "letter", "revision")
PHASES = ("idle", "homing", "ready", "drawing", "done", "stopped")
MAX_BYTES = 64 * 1024
"""Largest message (bytes) a node accepts; a waypoint segment is about 0.5 KiB."""
SCALE_BOUNDS = (0.25, 4.0)
"""Sizes a command's ``scale`` may have, relative to the bank's letter; a recognizer's scale
grid must lie within them (:func:`teleseg.recognition.adapt.scaled_params`)."""
LINEAR_BOUNDS = (0.6, 1.7)
"""Singular values a command's ``linear`` map may have: those the operator's estimated map is
clipped to (:data:`teleseg.recognition.adapt.SCALE_BOUNDS` is this)."""
OMITTED_WHEN_ABSENT = ("linear", "origin", "scale")
"""Fields :meth:`Message.to_bytes` writes only when they are not None (added to version 3)."""


class MessageError(ValueError):
    """A message that does not follow the schema; the text names the field."""


@dataclass(frozen=True)
class Message:
    kind: str
    seq: int
    send_time: float
    ttl: float = 1.0
    session: str = "default"
    t_op: float | None = None
    position: tuple[float, ...] | None = None
    velocity: tuple[float, ...] | None = None
    letter: str | None = None
    segment: int | None = None
    entries: tuple[float, ...] | None = None
    waypoints: tuple[tuple[float, ...], ...] | None = None
    speedup: float | None = None
    stroke: int | None = None
    phase: str | None = None
    acked: tuple[int, ...] | None = None
    tempo: float | None = None
    origin: tuple[float, ...] | None = None
    scale: float | None = None
    linear: tuple[float, ...] | None = None
    version: int = field(default=SCHEMA_VERSION)

    def __post_init__(self):
        if self.kind not in KINDS:
            raise MessageError(f"kind must be one of {KINDS}, got {self.kind!r}")
        if self.version != SCHEMA_VERSION:
            raise MessageError(f"schema version {self.version}; this teleseg speaks "
                               f"{SCHEMA_VERSION}")
        if not isinstance(self.seq, int) or self.seq < 0:
            raise MessageError(f"seq must be a non-negative integer, got {self.seq!r}")
        for name in ("send_time", "ttl"):
            if not _finite(getattr(self, name)):
                raise MessageError(f"{name} must be finite")
        if self.ttl <= 0:
            raise MessageError(f"ttl must be positive, got {self.ttl}")
        if self.kind in ("sample", "state"):
            for name in ("t_op", "position", "velocity"):
                if getattr(self, name) is None:
                    raise MessageError(f"a {self.kind} message needs {name}")
            if not (_all_finite(self.position) and _all_finite(self.velocity)):
                raise MessageError(f"{self.kind} position/velocity must be finite")
        if self.kind == "end":
            if self.t_op is None:
                raise MessageError("an end message needs t_op")
            if self.position is not None and not _all_finite(self.position):
                raise MessageError("end position must be finite")
        if self.kind in _COMMAND_KINDS:
            if self.letter is None or self.entries is None or self.t_op is None:
                raise MessageError(f"a {self.kind} message needs letter, entries and t_op")
            if self.speedup is None or not (_finite(self.speedup) and self.speedup > 0):
                raise MessageError(f"a {self.kind} message needs a positive speedup")
            e = self.entries
            if not _all_finite(e) or any(b < a for a, b in zip(e, e[1:], strict=False)):
                raise MessageError("entries must be finite and non-decreasing")
        if self.tempo is not None and not (_finite(self.tempo) and self.tempo > 0):
            raise MessageError(f"tempo must be a positive number, got {self.tempo!r}")
        if self.origin is not None or self.scale is not None or self.linear is not None:
            self._check_placement()
        if self.kind == "segment" and self.segment is None:
            raise MessageError("a segment message needs segment")
        if self.stroke is not None and (not isinstance(self.stroke, int) or self.stroke < 0):
            raise MessageError(f"stroke must be a non-negative integer, got {self.stroke!r}")
        if self.kind == "start":
            if self.stroke is None or self.position is None:
                raise MessageError("a start message needs stroke and position")
            if not _all_finite(self.position):
                raise MessageError("start position must be finite")
        if self.phase is not None and self.phase not in PHASES:
            raise MessageError(f"phase must be one of {PHASES}, got {self.phase!r}")
        if self.kind == "ack":
            if not self.acked or not all(isinstance(a, int) and a >= 0 for a in self.acked):
                raise MessageError("an ack message needs acked, non-negative integer seqs")

    def _check_placement(self) -> None:
        if self.kind not in _COMMAND_KINDS:
            raise MessageError(f"origin, scale and linear are for commands only (segment, "
                               f"letter, revision; got a {self.kind} message)")
        if self.origin is None:
            raise MessageError("a placed command needs origin (scale and linear map the "
                               "letter about it)")
        if not self.origin or not _all_finite(self.origin):
            raise MessageError("origin must be finite coordinates")
        if self.scale is not None:
            lo, hi = SCALE_BOUNDS
            if not (_finite(self.scale) and lo <= self.scale <= hi):
                raise MessageError(f"scale must be a number within {lo:g}-{hi:g}, got "
                                   f"{self.scale!r}")
        if self.linear is not None:
            if len(self.linear) != 4 or len(self.origin) != 2 or not _all_finite(self.linear):
                raise MessageError("linear must be 4 finite numbers (a 2x2 map, row-major) "
                                   "with a 2-d origin")
            a, b, c, d = self.linear
            sv = _singular_values_2x2(a, b, c, d)
            lo, hi = LINEAR_BOUNDS
            if not a * d - b * c > 0 or not (lo * (1 - 1e-9) <= sv[1] and
                                             sv[0] <= hi * (1 + 1e-9)):
                raise MessageError(f"linear must keep the letter's orientation (det > 0) with "
                                   f"singular values within {lo:g}-{hi:g}, got "
                                   f"{_short(self.linear)}")

    def placed(self) -> bool:
        """Whether the command says where the letter is drawn (``origin``)."""
        return self.origin is not None

    def is_command(self) -> bool:
        return self.kind in _COMMAND_KINDS

    def to_bytes(self) -> bytes:
        # the fields in sorted order, as json.dumps(asdict(self), sort_keys=True) wrote them,
        # without asdict's deep copy (the fields are numbers, text and tuples of them); the
        # placement fields only when present (the bytes of a message without them unchanged)
        d = {name: getattr(self, name) for name in _SORTED_FIELDS}
        if self.origin is not None:
            d = {name: getattr(self, name) for name in _ALL_SORTED
                 if name in d or getattr(self, name) is not None}
        return _ENCODE(d).encode()

    @classmethod
    def from_bytes(cls, blob: bytes) -> Message:
        if len(blob) > MAX_BYTES:
            raise MessageError(f"message of {len(blob)} bytes, more than the {MAX_BYTES} "
                               f"accepted")
        try:
            d = json.loads(blob.decode())
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise MessageError(f"not a JSON message ({exc})") from None
        if not isinstance(d, dict):
            raise MessageError("a message is a JSON object")
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise MessageError(f"unknown fields {sorted(unknown)}")
        _wire_types(d)
        if d.get("version") != SCHEMA_VERSION:
            raise MessageError(f"schema version {d.get('version')!r}; this teleseg speaks "
                               f"{SCHEMA_VERSION}")
        try:
            for name in ("position", "velocity", "entries", "origin", "linear"):
                if d.get(name) is not None:
                    d[name] = tuple(float(v) for v in d[name])
            if d.get("waypoints") is not None:
                d["waypoints"] = tuple(tuple(float(v) for v in w) for w in d["waypoints"])
            if d.get("acked") is not None:
                d["acked"] = tuple(d["acked"])
            return cls(**d)
        except (TypeError, ValueError) as exc:
            if isinstance(exc, MessageError):
                raise
            raise MessageError(f"malformed field ({exc})") from None

    def age(self, now: float) -> float:
        return now - self.send_time

    def expired(self, now: float) -> bool:
        return self.age(now) > self.ttl


_ALL_SORTED = tuple(sorted(Message.__dataclass_fields__))
_SORTED_FIELDS = tuple(n for n in _ALL_SORTED if n not in OMITTED_WHEN_ABSENT)
"""The fields every message's bytes carry, in order (:data:`OMITTED_WHEN_ABSENT` only when
present)."""
_ENCODE = json.JSONEncoder(separators=(",", ":")).encode


def _finite(v) -> bool:
    """A finite number (a number too large for a float is not)."""
    try:
        return math.isfinite(v)
    except (OverflowError, TypeError):
        return False


def _all_finite(vs) -> bool:
    return all(map(_finite, vs))


def _singular_values_2x2(a, b, c, d) -> tuple[float, float]:
    """The singular values (largest first) of ``[[a, b], [c, d]]``, closed form."""
    t = a * a + b * b + c * c + d * d
    det = abs(a * d - b * c)
    r = math.sqrt(max(t * t - 4 * det * det, 0.0))
    big = math.sqrt((t + r) / 2)
    return big, (det / big if big > 0 else 0.0)


_NUMBERS = ("send_time", "ttl", "t_op", "speedup", "tempo", "scale")
_INTEGERS = ("seq", "segment", "stroke")
_TEXTS = ("kind", "session", "letter", "phase")
_VECTORS = ("position", "velocity", "entries", "origin", "linear")


def _short(v) -> str:
    r = repr(v)
    return r if len(r) <= 40 else r[:37] + "..."


def _number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _wire_types(d: dict) -> None:
    """Off the wire every field has its JSON type (a number where a number is meant, not text
    or a boolean; a list where a list is meant): MessageError naming the field otherwise."""
    for name in _NUMBERS:
        if d.get(name) is not None and not _number(d[name]):
            raise MessageError(f"{name} must be a number, got {_short(d[name])}")
    for name in _INTEGERS:
        v = d.get(name)
        if v is not None and (not isinstance(v, int) or isinstance(v, bool)):
            raise MessageError(f"{name} must be an integer, got {_short(v)}")
    for name in _TEXTS:
        if d.get(name) is not None and not isinstance(d[name], str):
            raise MessageError(f"{name} must be text, got {_short(d[name])}")
    for name in _VECTORS:
        v = d.get(name)
        if v is not None and not (isinstance(v, list) and all(map(_number, v))):
            raise MessageError(f"{name} must be a list of numbers, got {_short(v)}")
    w = d.get("waypoints")
    if w is not None and not (isinstance(w, list) and all(
            isinstance(p, list) and all(map(_number, p)) for p in w)):
        raise MessageError(f"waypoints must be a list of lists of numbers, got {_short(w)}")
    a = d.get("acked")
    if a is not None and not (isinstance(a, list) and all(
            isinstance(x, int) and not isinstance(x, bool) for x in a)):
        raise MessageError(f"acked must be a list of integers, got {_short(a)}")
