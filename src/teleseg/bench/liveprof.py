"""Where a live session's CPU goes: thread CPU time (``time.thread_time``) per component of
the Edge's control tick, the Remote's per-sample path and the Zenoh callbacks, accumulated in
one process (``teleseg bench live --profile``: each host process installs it and writes the
totals into its host record).

Each component is a function wrapped in place (``install(role)``): the wrapper adds the
calling thread's CPU time spent inside it, and one call, to the component's total. The times
are inclusive (a component's callees are in it too); the table (:func:`table`) lists which
component is inside which. The wrappers cost about a microsecond per call of their own, so
the profile is a breakdown, not the figure a run without it measures.
"""

from __future__ import annotations

import functools
import threading
import time

__all__ = ["COMPONENTS", "install", "snapshot", "table"]

_lock = threading.Lock()
_totals: dict[str, list] = {}  # name -> [calls, cpu_s]
_installed: list = []

# (name, module, attribute path, inside): the component, where it is, and the component it is
# part of (for the table's indentation); None: a top-level figure
COMPONENTS = {
    "edge": [
        ("tick (one session, as before tick_all)", "teleseg.live.edge", "EdgeNode._tick",
         "thread edges"),
        ("tick (all sessions)", "teleseg.live.edge", "tick_all", "thread edges"),
        ("tick, up to the plant", "teleseg.live.edge", "EdgeNode._tick_begin",
         "tick (all sessions)"),
        ("inbox (screen, wire log, delay push)", "teleseg.live.edge", "EdgeNode._drain",
         "tick, up to the plant"),
        ("delay line pop", "teleseg.net.delayline", "DelayLine.pop_due",
         "tick, up to the plant"),
        ("deliver to the block", "teleseg.live.edge", "EdgeNode._deliver",
         "tick, up to the plant"),
        ("protocol block update", "teleseg.protocols.edge", "Edge.update",
         "tick, up to the plant"),
        ("protocol block output (reference)", "teleseg.protocols.edge", "Edge.output",
         "tick, up to the plant"),
        ("setpoint", "teleseg.sim.teleop", "setpoint_of", "tick, up to the plant"),
        ("plant steps (all sessions)", "teleseg.live.edge", "step_plants",
         "tick (all sessions)"),
        ("plant step (one)", "teleseg.plants.integrator", "IntegratorPlant.step",
         "plant steps (all sessions)"),
        ("controller (PD + feed-forward)", "teleseg.plants.integrator",
         "tracking_acceleration", "plant step (one)"),
        ("safety filter", "teleseg.plants.limits", "SafetyFilter.__call__",
         "plant step (one)"),
        ("tick, after the plant", "teleseg.live.edge", "EdgeNode._tick_end",
         "tick (all sessions)"),
        ("block observe", "teleseg.protocols.edge", "Edge.observe", "tick, after the plant"),
        ("recorder", "teleseg.sim.teleop", "Recorder.record", "tick, after the plant"),
        ("state publish (60 Hz)", "teleseg.live.edge", "EdgeNode._publish_state",
         "tick (all sessions)"),
        ("send (state, ack)", "teleseg.live.edge", "EdgeNode._out", None),
        ("Message.to_bytes", "teleseg.protocols.messages", "Message.to_bytes", None),
        ("Message.from_bytes", "teleseg.protocols.messages", "Message.from_bytes", None),
        ("planner job (worker thread)", "teleseg.protocols.edge", "PlanJob.compute", None),
    ],
    "remote": [
        ("thread remote", "teleseg.live.remote", "RemoteNode.run", None),
        ("protocol sample_first (the sample, sent first)", "teleseg.protocols.remote",
         "Remote.sample_first", "thread remote"),
        ("protocol sample_first (commit)", "teleseg.protocols.remote",
         "CommitRemote.sample_first", "thread remote"),
        ("protocol sample_rest", "teleseg.protocols.remote", "Remote.sample_rest",
         "thread remote"),
        ("protocol sample_rest (commit)", "teleseg.protocols.remote",
         "CommitRemote.sample_rest", "thread remote"),
        ("protocol sample_rest (segment)", "teleseg.protocols.remote",
         "WaypointRemote.sample_rest", "thread remote"),
        ("recognizer update", "teleseg.recognition.online", "LetterFilter.update",
         "protocol sample_rest"),
        ("protocol on_tick", "teleseg.protocols.remote", "Remote.on_tick", "thread remote"),
        ("states in (delay line, on_state)", "teleseg.live.remote",
         "RemoteNode._drain_states", "thread remote"),
        ("wire copy (dataclasses.replace)", "teleseg.live.remote", "RemoteNode._wire",
         "thread remote"),
        ("send (serialize + put + wire log)", "teleseg.live.remote", "RemoteNode._send",
         "thread remote"),
        ("Message.to_bytes", "teleseg.protocols.messages", "Message.to_bytes", None),
        ("Message.from_bytes", "teleseg.protocols.messages", "Message.from_bytes", None),
        ("clock queryable", "teleseg.live.remote", "RemoteNode._clock_reply", None),
    ],
}


def _add(name: str, dt: float) -> None:
    with _lock:
        t = _totals.setdefault(name, [0, 0.0])
        t[0] += 1
        t[1] += dt


def _timed(name, fn):
    @functools.wraps(fn)
    def wrapper(*a, **kw):
        t0 = time.thread_time()
        try:
            return fn(*a, **kw)
        finally:
            _add(name, time.thread_time() - t0)
    return wrapper


def _resolve(module: str, path: str):
    import importlib

    obj = importlib.import_module(module)
    parts = path.split(".")
    for p in parts[:-1]:
        obj = getattr(obj, p)
    return obj, parts[-1]


def install(role: str) -> None:
    """Wrap every component of ``role`` (``edge`` or ``remote``), and the Zenoh callbacks of
    every :class:`~teleseg.net.zenoh_transport.Node` opened from now on."""
    for name, module, path, _ in COMPONENTS[role]:
        try:
            owner, attr = _resolve(module, path)
        except (ImportError, AttributeError):
            continue
        raw = owner.__dict__.get(attr) if isinstance(owner, type) else \
            getattr(owner, attr, None)
        if raw is None:
            continue  # inherited, not defined here, or not in this version of the code
        if isinstance(raw, property):
            new = property(_timed(name, raw.fget))
        elif isinstance(raw, (staticmethod, classmethod)):
            new = type(raw)(_timed(name, raw.__func__))
        else:
            new = _timed(name, raw)
        setattr(owner, attr, new)
        _installed.append((owner, attr, raw))
        if not isinstance(owner, type):  # a module function: callers imported it by name
            _rebind(module, attr, raw, new)
    from ..net import zenoh_transport as zt

    init = zt.Node.__init__

    def node_init(self, *a, **kw):
        init(self, *a, **kw)
        declare = self.session.declare_subscriber

        def declare_subscriber(key, cb, *a2, **kw2):
            return declare(key, _timed(f"zenoh callback {key.rsplit('/', 1)[-1]}", cb),
                           *a2, **kw2)
        self.session = _SessionProxy(self.session, declare_subscriber)
    zt.Node.__init__ = node_init


def _rebind(module: str, attr: str, old, new) -> None:
    """``from module import attr`` elsewhere in teleseg: point those names at ``new`` too."""
    import sys

    for m in list(sys.modules.values()):
        if m is None or not getattr(m, "__name__", "").startswith("teleseg"):
            continue
        if getattr(m, attr, None) is old:
            setattr(m, attr, new)


class _SessionProxy:
    """A Zenoh session whose subscribers' callbacks are timed."""

    def __init__(self, session, declare_subscriber):
        self._s = session
        self.declare_subscriber = declare_subscriber

    def __getattr__(self, name):
        return getattr(self._s, name)


def snapshot() -> dict:
    """``{component: {"calls": n, "cpu_s": s}}`` so far, and per kind of Python thread
    (``thread <name>``, the name up to its first ``-``: ``edges``, ``remote``, ``planner``,
    ``clock``, ...) its CPU time so far; ``native threads`` is the rest of the process's CPU
    time (Zenoh's runtime, which calls the callbacks from threads of its own, and the rest)."""
    with _lock:
        out = {k: {"calls": v[0], "cpu_s": v[1]} for k, v in _totals.items()}
    threads: dict[str, list] = {}
    for t in threading.enumerate():
        if isinstance(t, threading._DummyThread):
            continue  # a native thread that called into Python: counted with those
        try:
            cpu = time.clock_gettime(time.pthread_getcpuclockid(t.ident))
        except (OSError, TypeError, AttributeError):
            continue
        v = threads.setdefault(f"thread {t.name.split('-')[0]}", [0, 0.0])
        v[0] += 1
        v[1] += cpu
    for k, (n, cpu) in threads.items():
        if k in out:  # a thread's whole run, wrapped (it may have ended: not listed then)
            n, cpu = n + out[k]["calls"], cpu + out[k]["cpu_s"]
            threads[k] = [n, cpu]
        out[k] = {"calls": n, "cpu_s": cpu}
    for k in out:
        if k.startswith("thread ") and k not in threads:
            threads[k] = [out[k]["calls"], out[k]["cpu_s"]]
    out["native threads"] = {"calls": 1, "cpu_s": time.process_time()
                             - sum(v[1] for v in threads.values())}
    return out


def table(profiles: dict, role: str, n_sessions: int, wall_s: float) -> str:
    """A markdown table of one host's profile: per component its calls, CPU per call (µs)
    and CPU per session in % of one core (over the host's wall time); components indented
    under the one they are part of, then the process's threads."""
    lines = [f"| {role} component | calls | µs per call | % of a core per session |",
             "|---|---:|---:|---:|"]
    depth: dict[str, int] = {}
    names = []
    for name, _, _, inside in COMPONENTS.get(role, []):
        depth[name] = 0 if inside is None or inside.startswith("thread") \
            else depth.get(inside, 0) + 1
        if name not in names:
            names.append(name)
    names += sorted(k for k in profiles if k not in names and k.startswith("zenoh"))
    names += sorted(k for k in profiles if k.startswith("thread")) + ["native threads"]
    for name in names:
        v = profiles.get(name)
        if not v or not v["calls"]:
            continue
        ind = "&nbsp;&nbsp;" * depth.get(name, 0)
        per = f"{1e6 * v['cpu_s'] / v['calls']:.1f}" if not name.startswith(
            ("thread", "native")) else "-"
        lines.append(f"| {ind}{name} | {v['calls']} | {per} "
                     f"| {100 * v['cpu_s'] / wall_s / n_sessions:.2f} |")
    return "\n".join(lines)
