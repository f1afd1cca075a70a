"""Session logs: every live node writes one MCAP file (the ``mcap`` package, extra ``live``) of
what it sent and received and what it decided, readable by Foxglove and by
``teleseg log summary`` (:func:`read_log`, :func:`summary_records`).

Messages are JSON (``message_encoding: json``) under JSON schemas (``jsonschema``); where one of
Foxglove's well-known schemas fits, its name and fields are used, so Foxglove's panels show it
as such. Each MCAP message's ``log_time`` is the writing node's own clock (ns; the Remote's is
the session's time base, the Edge's differs by the offset that every wire record carries),
``publish_time`` the same moment in the session's clock where the node knows it.

================================  ======================  ======================================
topic                             schema                  what
================================  ======================  ======================================
``/wire/<in|out>/<stream>``       ``teleseg.Wire``        every message sent or received on the
                                                          session's keys (stream cmd, state,
                                                          ack): the whole message, this node's
                                                          clock (``local``), the session's
                                                          (``session``), and the offset
                                                          estimate then (``offset``, ``error``)
``/robot/pose``                   ``foxglove.PoseInFrame``  the robot's position (m, frame
                                                          ``workspace``) as the Edge publishes
                                                          it (60 Hz); the full state is in
                                                          ``/wire/out/state``
``/operator/pose``                ``foxglove.PoseInFrame``  the operator's sample (Remote)
``/recognizer/posterior``         ``teleseg.Posterior``   the recognizer's posterior over letters
                                                          after every sample (Remote)
``/recognizer/commit``            ``teleseg.Commit``      every command of the recognizer: a
                                                          letter (commit), revision or segment
``/clock``                        ``teleseg.Clock``       the Edge's offset estimate when it
                                                          changed (offset, error, round trip)
``/report``                       ``teleseg.Report``      the Edge's report of each letter (sent
                                                          by the Edge, received by the Remote):
                                                          its 250 Hz trace and counters
                                                          (:mod:`.report`)
``/session/stroke``               ``teleseg.Stroke``      what the Remote knows of each letter
                                                          (:func:`.records.stroke_inputs`: the
                                                          operator's path, the commit, ...)
``/log``                          ``foxglove.Log``        the node's log lines (refused payloads,
                                                          missed deadlines, brakes, ...)
================================  ======================  ======================================

Writing never blocks a node's loop: records are queued and a writer thread encodes and writes
them (zstd chunks of 256 KiB; a node killed with SIGKILL loses at most its last chunk, and
:func:`read_log` reads a file without its footer).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import queue
import threading
from pathlib import Path

import numpy as np

__all__ = ["SCHEMAS", "SessionLog", "log_path", "read_log", "summary_records"]

_TIME = {"type": "object", "title": "time",
         "properties": {"sec": {"type": "integer", "minimum": 0},
                        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}}
_VEC3 = {"type": "object", "title": "foxglove.Vector3",
         "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "title": "foxglove.Quaternion",
         "properties": {k: {"type": "number"} for k in "xyzw"}}
_POSE = {"type": "object", "title": "foxglove.Pose",
         "properties": {"position": _VEC3, "orientation": _QUAT}}
_NUM_OR_NULL = {"type": ["number", "null"]}

SCHEMAS: dict[str, dict] = {
    "foxglove.PoseInFrame": {
        "type": "object", "title": "foxglove.PoseInFrame",
        "description": "A timestamped pose for an object or reference frame in 3D space",
        "properties": {"timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE}},
    "foxglove.Log": {
        "type": "object", "title": "foxglove.Log", "description": "A log message",
        "properties": {
            "timestamp": _TIME,
            "level": {"title": "foxglove.LogLevel", "oneOf": [
                {"title": t, "const": i} for i, t in
                enumerate(("UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"))]},
            "message": {"type": "string"}, "name": {"type": "string"},
            "file": {"type": "string"}, "line": {"type": "integer", "minimum": 0}}},
    "teleseg.Wire": {
        "type": "object", "title": "teleseg.Wire",
        "description": "One message sent or received, with both clocks and the offset estimate",
        "properties": {
            "direction": {"enum": ["in", "out"]}, "stream": {"type": "string"},
            "local": {"type": "number", "description": "this node's clock, s"},
            "session": {"type": "number", "description": "the session's clock, s"},
            "offset": {"type": "number", "description": "session - local, estimated, s"},
            "error": {"type": "number", "description": "the estimate's error bound, s"},
            "message": {"type": "object", "description": "teleseg.protocols.Message"}}},
    "teleseg.Posterior": {
        "type": "object", "title": "teleseg.Posterior",
        "properties": {
            "stroke": {"type": "integer"}, "protocol": {"type": "string"},
            "t": {"type": "number", "description": "the sample's time, session clock, s"},
            "k": {"type": "integer", "description": "sample index in the letter"},
            "top": {"type": "string"},
            "p": {"type": "object", "additionalProperties": {"type": "number"},
                  "description": "P(letter | samples so far) per letter"}}},
    "teleseg.Commit": {
        "type": "object", "title": "teleseg.Commit",
        "properties": {
            "stroke": {"type": ["integer", "null"]}, "kind": {"type": "string"},
            "seq": {"type": "integer"}, "t": {"type": "number"},
            "letter": {"type": ["string", "null"]}, "segment": {"type": ["integer", "null"]},
            "entries": {"type": ["array", "null"], "items": {"type": "number"}}}},
    "teleseg.Clock": {
        "type": "object", "title": "teleseg.Clock",
        "properties": {"local": {"type": "number"}, "offset": _NUM_OR_NULL,
                       "error": _NUM_OR_NULL, "rtt": _NUM_OR_NULL,
                       "n_probes": {"type": "integer"}}},
    "teleseg.Report": {
        "type": "object", "title": "teleseg.Report",
        "description": "The Edge's report of a letter (teleseg.live.report)",
        "properties": {"report_version": {"type": "integer"}, "session": {"type": "string"},
                       "stroke": {"type": "integer"}, "how": {"type": "string"},
                       "why": {"type": "string"}, "trace": {"type": "object"},
                       "missed_deadlines": {"type": "integer"}, "lost": {"type": "integer"}}},
    "teleseg.Stroke": {
        "type": "object", "title": "teleseg.Stroke",
        "description": "What the Remote knows of a letter (teleseg.live.records.stroke_inputs)",
        "properties": {"session": {"type": "string"}, "stroke": {"type": "integer"},
                       "protocol": {"type": "string"}, "letter": {"type": ["string", "null"]},
                       "t0": {"type": "number"}, "dt": {"type": "number"},
                       "positions": {"type": "array"}, "commit_s": _NUM_OR_NULL}},
}

TOPICS = {"/robot/pose": "foxglove.PoseInFrame", "/operator/pose": "foxglove.PoseInFrame",
          "/recognizer/posterior": "teleseg.Posterior",
          "/recognizer/commit": "teleseg.Commit", "/clock": "teleseg.Clock",
          "/report": "teleseg.Report", "/session/stroke": "teleseg.Stroke",
          "/log": "foxglove.Log"}
_COMMANDS = ("letter", "revision", "segment")
_LEVELS = {logging.DEBUG: 1, logging.INFO: 2, logging.WARNING: 3, logging.ERROR: 4,
           logging.CRITICAL: 5}


def _stamp(t: float) -> dict:
    ns = max(0, int(round(t * 1e9)))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _pose(t: float, position) -> dict:
    p = [float(v) / 100.0 for v in position] + [0.0] * (3 - len(position))  # cm -> m
    return {"timestamp": _stamp(t), "frame_id": "workspace",
            "pose": {"position": dict(zip("xyz", p, strict=True)),
                     "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}}


def _plain(v):
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(f"not JSON: {type(v).__name__}")


def log_path(log_dir: str | Path, node: str, session: str | None = None) -> Path:
    """``DIR/<node>-<session>.mcap`` (``DIR/<node>.mcap`` without a session); a node started
    again on the same session gets ``...-1.mcap``, ``-2``, ...: nothing is overwritten."""
    d = Path(log_dir)
    d.mkdir(parents=True, exist_ok=True)
    stem = node if session is None else f"{node}-{session}"
    p, k = d / f"{stem}.mcap", 0
    while p.exists():
        k += 1
        p = d / f"{stem}-{k}.mcap"
    return p


class _Handler(logging.Handler):
    def __init__(self, slog: SessionLog):
        super().__init__(logging.INFO)
        self.slog = slog

    def emit(self, record: logging.LogRecord) -> None:
        try:
            msg = record.getMessage()
        except Exception:  # a bad format string must not break the node
            msg = str(record.msg)
        self.slog.put("/log", {"timestamp": _stamp(record.created),
                               "level": _LEVELS.get(record.levelno, 0), "message": msg,
                               "name": record.name, "file": record.pathname,
                               "line": record.lineno})


class SessionLog:
    """The MCAP file of one node. ``clock``: the node's clock (``now()``, s).

    :meth:`attach_edge` / :meth:`attach_remote` hook it into a node (its wire log's sink,
    its report and stroke hooks); :meth:`capture_logging` forwards the ``teleseg`` loggers;
    :meth:`close` writes the file's summary."""

    def __init__(self, path: str | Path, node: str, session: str | None, clock):
        from mcap.writer import CompressionType, Writer

        from .. import __version__

        self.path = Path(path)
        self.clock = clock
        self.node = node
        self._f = open(self.path, "wb")
        self._w = Writer(self._f, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
        self._w.start(profile="", library=f"teleseg {__version__}")
        self._w.add_metadata("teleseg", {"node": node, "session": session or ""})
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq = 0
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._handler = None
        self._estimator = None
        self._clock_seen = -1
        self.dropped = 0  # records that could not be encoded (logged once each)
        self._thread = threading.Thread(target=self._run, name="sessionlog", daemon=True)
        self._thread.start()

    # ---------------------------------------------------------------- any thread
    def put(self, topic: str, obj, t: float | None = None, session_t: float | None = None):
        """Queue ``obj`` (a JSON-able dict, bytes of JSON, or a callable returning a dict,
        called on the writer thread) on ``topic`` at this node's time ``t`` (default now)."""
        self._q.put((topic, obj, self.clock.now() if t is None else t, session_t))

    def wire(self, entry, msg) -> None:
        """The sink of a :class:`~.wirelog.WireLog`: the message, and what it shows."""
        self.put(f"/wire/{entry.direction}/{entry.stream}",
                 lambda: {**entry._asdict(), "message": dataclasses.asdict(msg)},
                 entry.local, entry.session)
        if entry.direction == "out" and msg.kind == "state" and self.node == "edge":
            self.put("/robot/pose", lambda: _pose(msg.send_time, msg.position), entry.local,
                     entry.session)
        elif entry.direction == "out" and msg.kind in _COMMANDS:
            self.put("/recognizer/commit", lambda: {
                "stroke": msg.stroke, "kind": msg.kind, "seq": msg.seq, "t": msg.send_time,
                "letter": msg.letter, "segment": msg.segment,
                "entries": None if msg.entries is None else list(msg.entries)},
                entry.local, entry.session)

    def posterior(self, stroke: int, protocol: str, remote, t: float, position) -> None:
        """After the Remote block took a sample at session time ``t``: the step it acted on
        (not recomputed from the filter, which would skip the novelty gate)."""
        r = remote.last_step
        labels = remote.bank.labels
        k = len(remote._times) - 1
        post = np.asarray(r.posterior, float)
        self.put("/recognizer/posterior", lambda: {
            "stroke": stroke, "protocol": protocol, "t": t, "k": k,
            "top": labels[int(r.top)], "p": dict(zip(labels, post.tolist(), strict=True))}, t, t)
        pos = tuple(map(float, position))
        self.put("/operator/pose", lambda: _pose(t, pos), t, t)

    def report(self, blob: bytes | dict) -> None:
        """The Edge's report of a letter, as sent (bytes) or as received (a dict)."""
        self.put("/report", blob)

    def stroke(self, inputs: dict) -> None:
        self.put("/session/stroke", inputs)

    def attach_edge(self, edge) -> SessionLog:
        edge.wire.sink = self.wire
        edge.slog = self
        self._estimator = edge.estimator
        return self

    def attach_remote(self, remote) -> SessionLog:
        remote.wire.sink = self.wire
        remote.slog = self
        return self

    def capture_logging(self, logger: str = "teleseg") -> SessionLog:
        self._handler = _Handler(self)
        logging.getLogger(logger).addHandler(self._handler)
        return self

    def close(self) -> None:
        if self._handler is not None:
            logging.getLogger("teleseg").removeHandler(self._handler)
            self._handler = None
        self._q.put(None)
        self._thread.join(timeout=10.0)
        self._w.finish()
        self._f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ---------------------------------------------------------------- writer thread
    def _channel(self, topic: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            name = TOPICS.get(topic, "teleseg.Wire" if topic.startswith("/wire/") else None)
            if name is None:
                raise ValueError(f"no schema for topic {topic}")
            sid = self._schemas.get(name)
            if sid is None:
                sid = self._w.register_schema(name=name, encoding="jsonschema",
                                              data=json.dumps(SCHEMAS[name]).encode())
                self._schemas[name] = sid
            cid = self._w.register_channel(topic=topic, message_encoding="json",
                                           schema_id=sid)
            self._channels[topic] = cid
        return cid

    def _write(self, topic, obj, t, session_t) -> None:
        if callable(obj):
            obj = obj()
        data = obj if isinstance(obj, bytes) else json.dumps(obj, default=_plain).encode()
        self._seq += 1
        ns = max(0, int(round(t * 1e9)))
        pub = ns if session_t is None else max(0, int(round(session_t * 1e9)))
        self._w.add_message(channel_id=self._channel(topic), log_time=ns, data=data,
                            publish_time=pub, sequence=self._seq)

    def _clock(self) -> None:
        est = self._estimator
        if est is None or not est.ready or est.n_probes == self._clock_seen:
            return
        self._clock_seen = est.n_probes
        rec = {"local": self.clock.now(), "n_probes": int(est.n_probes)}
        for name in ("offset", "error", "rtt"):
            v = getattr(est, name, None)
            rec[name] = None if v is None or not np.isfinite(v) else float(v)
        self._write("/clock", rec, rec["local"], None)

    def _run(self) -> None:
        while True:
            try:
                item = self._q.get(timeout=0.25)
            except queue.Empty:
                item = ()
            if item is None:
                self._clock()
                return
            try:
                if item:
                    self._write(*item)
                self._clock()
            except Exception as exc:  # never take the node down for its log
                self.dropped += 1
                if self.dropped <= 3:
                    logging.getLogger("teleseg.sessionlog").warning(
                        "a %s record was not logged: %s", item[0] if item else "clock", exc)


# -------------------------------------------------------------------------------- reading
def read_log(path: str | Path):
    """``(topic, log_time_ns, payload)`` of every message of an MCAP file, in file order,
    the payload decoded from JSON; a file cut short (its node was killed) is read up to
    where it ends. Raises ValueError for a file that is not MCAP."""
    import struct

    from mcap.exceptions import InvalidMagic, McapError
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    channels: dict[int, str] = {}
    out = []
    try:
        with open(path, "rb") as f:
            try:
                for rec in StreamReader(f).records:
                    if isinstance(rec, Channel):
                        channels[rec.id] = rec.topic
                    elif isinstance(rec, Message):
                        out.append((channels.get(rec.channel_id, "?"), rec.log_time,
                                    json.loads(rec.data)))
            except InvalidMagic as exc:
                raise ValueError(f"{path}: not an MCAP session log ({exc})") from None
            except (McapError, EOFError, struct.error) as exc:
                logging.getLogger("teleseg.sessionlog").warning(
                    "%s ends early (%s: its node was killed?): read up to there", path,
                    type(exc).__name__)
    except OSError as exc:
        raise ValueError(f"{path}: {exc.strerror}") from None
    return out


def summary_records(paths) -> list[dict]:
    """The session records of every letter in the Remote logs among ``paths``, recomputed
    from what each holds (its ``/session/stroke`` records and the Edge's reports it received
    on ``/report``), in the order they were written. Files without ``/session/stroke`` (the
    Edge's, the Cloud's) add nothing: the row needs the operator's side."""
    from .records import stroke_record

    out = []
    for p in paths:
        reports: dict[tuple, dict] = {}
        for topic, _, obj in read_log(p):
            if topic == "/report":
                reports[(obj.get("session"), obj.get("stroke"))] = obj
            elif topic == "/session/stroke":
                rep = reports.get((obj["session"], obj["stroke"])) if obj["had_report"] \
                    else None
                if obj["had_report"] and rep is None:
                    raise ValueError(f"{p}: the report of letter {obj['stroke']} of session "
                                     f"{obj['session']} is missing")
                out.append(stroke_record(rep, obj))
    return out
