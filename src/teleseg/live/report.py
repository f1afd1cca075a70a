"""What the Edge sends back after each letter (key ``teleseg/<s>/report``), and how the Remote
turns it into the session's row: the simulator's :func:`~teleseg.sim.teleop.evaluate` on the
trace, so a live table is computed by the same code as a simulated one.

A report is one JSON object, :data:`REPORT_VERSION`, at most :data:`MAX_REPORT_BYTES`:

``stroke``, ``how`` (done, stopped, superseded), ``why``
``trace``             :class:`~teleseg.sim.teleop.SessionTrace` in the session's clock
``limits``            the plant's RobotLimits; ``control_dt``, ``plant``
``missed_deadlines``  control ticks of this letter that started more than a period late or
                      were skipped; ``ticks``; ``worst_lateness_s`` (since the Edge started);
                      ``tick_work_s``: median, p99, max wall time of a tick's work (the Edge
                      block, replays of Protocol I included, the plant, the puts)
``plan_compute_s``    wall time of every synthesis of this letter (worker thread)
``stops``             (time, reason) of every brake; ``replans``, ``after_stop``
``clock``             the offset estimate when the letter ended: ``offset``, ``error``, ``rtt``
``received``          per forward message: kind, seq, send_time (session clock), receipt
                      (Edge's own clock), offset and error of the estimate then; the wire
                      record a session logger writes out
``delay_line``        counters of the link model on receipt; ``refused``: payloads refused
``lost``              messages of the Remote lost on the way here in this letter: the gaps in
                      the sequence numbers received on the command key (before the link
                      model, whose own losses are in ``delay_line``)
"""

from __future__ import annotations

import copy
import json
from types import SimpleNamespace

import numpy as np

from ..plants.limits import RobotLimits
from ..sim.teleop import SessionTrace
from .wirelog import seq_gaps

__all__ = ["MAX_REPORT_BYTES", "REPORT_VERSION", "check_report", "encode_report",
           "limits_of", "report_record", "stroke_trace"]

REPORT_VERSION = 1
MAX_REPORT_BYTES = 16 * 1024 * 1024


def report_record(node, how: str, why: str) -> dict:
    """The report's fields, read from ``node`` now (the control loop calls it when a letter
    ends): what the next letter changes is copied, and what takes time (the trace's arrays,
    the tick times' quantiles) is made by :func:`encode_report`, which may run later, on
    another thread (the trace: an object with ``trace()`` and ``to_json()``)."""
    edge, plant, lim = node.edge, node.plant, node.limits
    trace = _Trace(node._rec, edge, node._delays)
    est = node.estimator
    rec = {
        "report_version": REPORT_VERSION, "session": node.cfg.session, "stroke": node.stroke,
        "how": how, "why": why, "trace": trace,
        "limits": {"v_max": lim.v_max, "a_max": lim.a_max,
                   "workspace": [list(map(float, w)) for w in lim.workspace],
                   "joint_torque": None if lim.joint_torque is None
                   else list(map(float, lim.joint_torque))},
        "control_dt": plant.dt, "plant": node.cfg.plant,
        "missed_deadlines": node.pacer.missed - node._stroke_missed0,
        "ticks": len(node._rec.t), "worst_lateness_s": node.pacer.worst_lateness,
        "tick_work_s": _Quantiles(node._tick_s),
        "plan_compute_s": list(edge.stats.plan_compute_s),
        "stops": [list(s) for s in edge.stats.stops], "replans": edge.stats.replans,
        "after_stop": edge.stats.after_stop,
        "clock": {"offset": est.offset, "error": est.error, "rtt": est.rtt,
                  "n_probes": est.n_probes},
        "received": [list(r) for r in node._received],
        "delay_line": {"n_in": node.delay.n_in, "n_out": node.delay.n_out,
                       "n_lost": node.delay.n_lost, "n_clamped": node.delay.n_clamped},
        "refused": dict(node.node.refused),
        "lost": seq_gaps(node._seqs),
    }
    return rec


class _Trace:
    """A letter's trace, made when it is encoded: the recorder of the letter that ended is
    no longer written to, and what the trace reads of the Edge block is copied now (the next
    letter's reset replaces those fields; it does not change them)."""

    def __init__(self, rec, edge, delays):
        self._rec, self._delays = rec, delays
        self._edge = SimpleNamespace(bank=edge.bank, executed=list(edge.executed),
                                     executed_at=list(edge.executed_at),
                                     committed_letter=edge.committed_letter,
                                     stats=copy.copy(edge.stats))

    def trace(self) -> SessionTrace:
        return self._rec.trace(self._edge, self._delays)

    def to_json(self) -> dict:
        return self.trace().to_json()


class _Quantiles:
    """:func:`_quantiles` of the values now, computed when encoded."""

    def __init__(self, v):
        self.v = list(v)

    def value(self):
        return _quantiles(self.v)


def encode_report(rec: dict) -> bytes:
    """``json.dumps`` of the report ``rec`` (its trace as ``trace.to_json()``), the same
    bytes, written field by field (the trace's too): one ``json.dumps`` of a whole letter's
    250 Hz trace is one C call of several milliseconds that holds the GIL throughout, so a
    thread encoding it would stall the control loop just as well; between the pieces the
    loop gets its turn."""
    def obj(d: dict) -> str:
        return "{" + ", ".join(json.dumps(k) + ": " + json.dumps(v, allow_nan=False,
                                                                  default=_plain)
                               for k, v in d.items()) + "}"
    parts = []
    for k, v in rec.items():
        enc = obj(v.to_json()) if k == "trace" else json.dumps(v, allow_nan=False,
                                                               default=_plain)
        parts.append(json.dumps(k) + ": " + enc)
    return ("{" + ", ".join(parts) + "}").encode()


REQUIRED = ("session", "stroke", "how", "why", "trace", "limits", "control_dt", "plant",
            "missed_deadlines", "ticks", "tick_work_s", "plan_compute_s", "stops", "replans",
            "clock", "received", "refused")


def check_report(rec: dict) -> dict:
    """``rec`` if it is a report of this version with every field the Remote reads, else
    ValueError naming what is wrong (a report off the wire is input like any other)."""
    if rec.get("report_version") != REPORT_VERSION:
        raise ValueError(f"report version {rec.get('report_version')!r}; this teleseg speaks "
                         f"{REPORT_VERSION}")
    missing = [k for k in REQUIRED if k not in rec]
    if missing:
        raise ValueError(f"a report without {', '.join(missing)}")
    if not isinstance(rec["stroke"], int) or not isinstance(rec["trace"], dict):
        raise ValueError("a report's stroke is an integer and its trace an object")
    return rec


def _quantiles(v) -> dict | None:
    if not v:
        return None
    a = np.asarray(v)
    return {"median": float(np.median(a)), "p99": float(np.quantile(a, 0.99)),
            "max": float(a.max())}


def _plain(v):
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, _Quantiles):
        return v.value()
    raise TypeError(f"not JSON: {type(v).__name__}")


def limits_of(report: dict) -> RobotLimits:
    lim = report["limits"]
    jt = lim.get("joint_torque")
    return RobotLimits(v_max=lim["v_max"], a_max=lim["a_max"],
                       workspace=tuple(tuple(w) for w in lim["workspace"]),
                       joint_torque=None if jt is None else tuple(jt))


def stroke_trace(report: dict, t0: float) -> SessionTrace:
    """The report's trace in stroke time (``t0``: the session-clock time of the operator's
    first sample), from the operator's first sample on, as the simulator records it."""
    tr = SessionTrace.from_json(report["trace"]).shifted(-t0)
    keep = tr.t >= -1e-9
    for name in ("t", "pos", "vel", "acc", "progress", "mode", "flags"):
        setattr(tr, name, getattr(tr, name)[keep])
    return tr
