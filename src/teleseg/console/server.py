"""The operator's console: the Remote node and a local web server in one process.

One package, ``websockets``, serves both the page (its ``process_request`` hook answers plain
HTTP GETs with the files of ``static/`` and a ``/status`` JSON) and the page's WebSocket
(``/ws``). Starlette + uvicorn would need ``websockets`` as well (uvicorn has no WebSocket
support of its own) and two packages more; aiohttp pulls ten. The server is websockets'
threaded one (``websockets.sync``): the Remote, the Zenoh callbacks and the page's connections
are threads that share a few queues, no event loop to bridge.

Threads:

* one per page connection: its messages (pen down, points, pen up, settings, recordings);
* the Remote's (:meth:`Console.run_remote`): one stroke after another through
  :meth:`teleseg.live.remote.RemoteNode.run_stroke`, the protocol and network scenario that
  the page chose for the next letter; its ``observer`` hook sends the page, at up to 30 Hz,
  the robot's state as it came back (through the return link), the letter posterior, the
  commit and revisions, the measured one-way delay; after the letter, its row (the
  simulator's ``evaluate`` on the Edge's trace);
* the forward link (:class:`ForwardLink`): the page's scenario applies to both directions in
  this process, the commands held before they are put on Zenoh (their send time unchanged,
  so the Edge measures the delay), the robot's state on receipt (the Remote's own return link
  model). The Edge is therefore started without ``--scenario`` (``teleseg console
  --with-robot`` does so).

Only pages of this server's own origin may open the WebSocket (a page of another site in the
same browser must not drive the robot).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import queue
import socket
import threading
from importlib import resources
from pathlib import Path

import numpy as np

from ..live.bankswitch import BankRequest
from ..live.remote import RemoteConfig, RemoteNode
from ..net.delayline import DelayLine
from .operator import BrowserOperator, OperatorGone, StrokeRefused, bank_frame
from .teach import (
    MIN_TAKES,
    TakeError,
    TeachClient,
    check_label,
    check_take,
    check_takes,
    save_takes,
)

__all__ = ["PAGE_PROTOCOLS", "PAGE_SCENARIOS", "Console", "ForwardLink", "max_jitter"]

log = logging.getLogger("teleseg.console")

PAGE_PROTOCOLS = ("direct", "I", "II", "III")
PAGE_SCENARIOS = ("none", "same-region", "5g-uplink", "washington-london", "dallas-tokyo",
                  "frankfurt-tokyo", "sydney-sao-paulo", "jittery-300", "paper-0.5", "paper-1")
FORWARD_KINDS = ("sample", "segment", "letter", "revision", "end")  # as the Edge's
TICK_S = 1.0 / 30.0
STATIC = {"/": ("index.html", "text/html; charset=utf-8"),
          "/console.js": ("console.js", "text/javascript; charset=utf-8"),
          "/console.css": ("console.css", "text/css; charset=utf-8")}


def max_jitter(names=PAGE_SCENARIOS) -> float:
    """The largest default jitter of the page's scenarios (the Edge's deadman must allow it)."""
    from ..net.scenarios import get_scenario

    return max(get_scenario(n).default_jitter for n in names if n != "none")


class ForwardLink:
    """The Remote's sender with the forward link model in front: commands of
    :data:`FORWARD_KINDS` are put when the link says they arrive (``use(link)``: from the
    next message on; None: at once); ``start`` and heartbeats at once (the Edge does not
    delay those either)."""

    def __init__(self, send, clock):
        self._send = send
        self.clock = clock
        self._lines: list[DelayLine] = [DelayLine(None)]
        self._cv = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="forward-link", daemon=True)
        self._thread.start()

    def use(self, link) -> None:
        with self._cv:
            self._lines = [x for x in self._lines if len(x)] + [DelayLine(link)]
            self._cv.notify()

    def __call__(self, msg) -> None:
        line = self._lines[-1]
        if line.link is None or msg.kind not in FORWARD_KINDS:
            self._send(msg)
            return
        with self._cv:
            line.push(msg, msg.send_time, self.clock.now())
            self._cv.notify()

    def _run(self) -> None:
        with self._cv:
            while not self._closed:
                now = self.clock.now()
                due = [x for line in self._lines for x in line.pop_due(now)]
                for _, m in sorted(due, key=lambda d: d[0]):
                    self._send(m)
                heads = [line._heap[0][0] for line in self._lines if len(line)]
                wait = min(heads) - now if heads else 0.5
                self._cv.wait(timeout=max(1e-4, min(wait, 0.5)))

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify()
        self._thread.join(timeout=2.0)


class Hub:
    """The open pages; ``send`` a JSON record to all of them (from any thread, never
    blocking: each page has its own sender thread and queue, so a slow page cannot hold up
    the Remote's loop; a page whose queue is full loses the record)."""

    QUEUE = 512

    def __init__(self):
        self._conns: dict = {}
        self._lock = threading.Lock()
        self.dropped = 0

    def add(self, conn) -> None:
        q: queue.Queue = queue.Queue(self.QUEUE)
        with self._lock:
            self._conns[conn] = q
        threading.Thread(target=self._pump, args=(conn, q), name="page-send",
                         daemon=True).start()

    def _pump(self, conn, q) -> None:
        while True:
            text = q.get()
            if text is None:
                return
            try:
                conn.send(text)
            except Exception:  # the page went away: its own thread removes it
                return

    def remove(self, conn) -> None:
        with self._lock:
            q = self._conns.pop(conn, None)
        if q is not None:
            try:
                q.put_nowait(None)
            except queue.Full:
                pass

    def __len__(self) -> int:
        return len(self._conns)

    def send(self, rec: dict, to=None) -> None:
        text = json.dumps(rec, allow_nan=False, default=_jsonable)
        with self._lock:
            qs = [self._conns[to]] if to is not None and to in self._conns else \
                ([] if to is not None else list(self._conns.values()))
        for q in qs:
            try:
                q.put_nowait(text)
            except queue.Full:
                self.dropped += 1


def _jsonable(v):
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(f"not JSON: {type(v).__name__}")


def _finite(v):
    """JSON has no NaN: None instead."""
    if isinstance(v, float) and not np.isfinite(v):
        return None
    return v


ROW_KEYS = ("stroke", "protocol", "scenario", "letter", "completion_lag_s", "hidden_latency_s",
            "spatial_error_cm", "executed_letter", "final_letter", "wrong_commit",
            "commit_time_s", "revisions", "mean_delay_s", "operator_finish_s", "how",
            "limit_violations", "state_delay_s_mean")


class Console:
    """The console's state: the Remote node on ``node`` (a Zenoh client), the verified
    ``bank``, the page's settings, the web server.

    ``protocol`` and ``scenario`` (a name of :data:`PAGE_SCENARIOS`): the settings the first
    letter is drawn with."""

    def __init__(self, node, bank, session: str = "default", protocol: str = "II",
                 scenario: str = "none", seed: int = 0, record_root: Path | None = None,
                 verify=None):
        self.node = node
        self.bank = bank
        self.session = session
        self.seed = seed
        self.record_root = Path(record_root) if record_root else None
        if record_root and getattr(node, "envelope", None) is not None:
            # the secure setup's access control grants no node the teaching keys yet
            log.warning("record mode is off in the secure setup (docs/console.md)")
            self.record_root = None
        self.verify = verify  # a secure console checks a new bank's signature as the first's
        self.stop = threading.Event()
        self.remote = RemoteNode(node, bank, RemoteConfig(session=session))
        self.forward = ForwardLink(self.remote.send, node.clock)
        self.remote.send = self.forward
        self.remote.observer = self._observe
        self.frame = bank_frame(bank)
        self.operator = BrowserOperator(bank.dt, self.frame)
        self.settings = {"protocol": "II", "scenario": "none"}
        self._set(protocol, scenario)
        self.hub = Hub()
        self.records: list[dict] = []
        self.busy = False  # a letter is under way (drawn or being finished by the robot)
        self._drawing = None  # the stroke whose pen is down, and its page
        self._owner = None
        self._lock = threading.Lock()
        self._tick = {"n": None, "last": -1.0, "state_seq": -1}
        self._server = None
        self.url = None
        self._threads: list[threading.Thread] = []
        # record mode: takes per label, the Cloud's teaching, the bank switch between letters
        self.takes: dict[str, list] = {}
        self.teacher = TeachClient(node)
        self.bank_request = BankRequest(node, session)
        self._new_bank = None
        self._wake = threading.Event()  # set on stop and when a new bank is to be taken up

    # ------------------------------------------------------------------ settings
    def _set(self, protocol: str, scenario: str) -> None:
        if protocol not in PAGE_PROTOCOLS:
            raise ValueError(f"protocol {protocol!r}: one of {', '.join(PAGE_PROTOCOLS)}")
        if scenario not in PAGE_SCENARIOS:
            raise ValueError(f"scenario {scenario!r}: one of {', '.join(PAGE_SCENARIOS)}")
        self.settings = {"protocol": protocol, "scenario": scenario}

    def _apply_scenario(self, name: str) -> None:
        """Both links of ``name`` from this letter on (fresh, as every letter meets them)."""
        from ..net.scenarios import make_scenario

        fwd = back = None
        if name != "none":
            self.seed += 1
            fwd, back = make_scenario(name, seed=self.seed)
        self.forward.use(fwd)
        self.remote._back = back  # the Remote's return link model (reset at each letter)
        self.remote.cfg = dataclasses.replace(self.remote.cfg,
                                              scenario=None if name == "none" else name)

    # ------------------------------------------------------------------ the Remote's thread
    def run_remote(self) -> None:
        while not self.stop.is_set():
            if self._new_bank is not None:
                self._switch_bank()
            with self._lock:
                self.busy = False
            self.hub.send({"type": "idle"})
            st = self.operator.next_stroke(self._wake)
            if st is None:
                self._wake.clear()
                continue
            proto, scen = self.settings["protocol"], self.settings["scenario"]
            self._apply_scenario(scen)
            n = self.remote._stroke_n + 1
            self._tick = {"n": n, "last": -1.0, "state_seq": -1, "stroke": st}
            self.hub.send({"type": "stroke", "n": n, "protocol": proto, "scenario": scen,
                           "label": st.label})
            try:
                rec = self.remote.run_stroke(st, proto, self.stop)
            except OperatorGone as exc:
                log.warning("stroke %d: %s; nothing more is sent (the Edge's deadman brakes "
                            "the robot)", n, exc)
                self.hub.send({"type": "stopped", "n": n, "text": f"{exc}: the robot brakes "
                               f"(deadman)"})
                continue
            except StrokeRefused as exc:
                self.hub.send({"type": "refused", "n": n, "text": str(exc)})
                continue
            if rec is None:
                self.hub.send({"type": "stopped", "n": n, "text": "the robot never got ready "
                               "at the letter's start: is the Edge running?"})
                continue
            rec["scenario"] = scen
            self.records.append(rec)
            row = {k: _finite(rec.get(k)) for k in ROW_KEYS}
            row["letter"] = st.label
            self.hub.send({"type": "record", "row": row})

    def _switch_bank(self) -> None:
        """Between letters: the Edge takes up the new bank (it says so), then this Remote."""
        bank, self._new_bank = self._new_bank, None
        with self._lock:
            self.busy = True
        sha = bank.content_hash
        self.hub.send({"type": "teach", "state": "switching",
                       "text": f"the Edge takes up bank {sha[:12]}"})
        if not self.bank_request.switch(sha, timeout=60.0, stop=self.stop):
            self.hub.send({"type": "teach", "state": "error", "text": "the Edge did not take "
                           f"up bank {sha[:12]}: the console keeps bank "
                           f"{self.bank.content_hash[:12]}"})
            return
        self.bank = self.remote.bank = bank
        self.frame = self.operator.frame = bank_frame(bank)
        log.info("now using bank %s (%d labels)", sha[:16], len(bank.labels))
        self.hub.send(self.hello())
        self.hub.send({"type": "teach", "state": "done", "text": f"bank {sha[:12]} in use on "
                       f"both sides: {len(bank.labels)} labels ({' '.join(bank.labels)})"})

    def _observe(self, n, t0, now, remote, msgs) -> None:
        """The Remote's hook, once per sample period of a letter."""
        tk = self._tick
        for m in msgs:
            if m.kind in ("letter", "revision"):
                self.hub.send({"type": "event", "n": n, "kind": m.kind, "letter": m.letter,
                               "t": now - t0})
        if tk.get("t0") != t0:
            tk["t0"] = t0
            st = tk.get("stroke")
            wait = None if st is None or st.t_down is None else t0 - st.t_down
            self.hub.send({"type": "clock", "n": n, "wait": wait})
        if now - tk["last"] < TICK_S:
            return
        tk["last"] = now
        r = remote.filter.result()
        post = np.asarray(r.posterior, float)
        top = np.argsort(-post)[:5]
        rec = {"type": "tick", "n": n, "t": now - t0,
               "post": [[self.bank.labels[i], float(post[i])] for i in top],
               "committed": None, "revisions": int(getattr(remote, "revisions", 0))}
        c = getattr(remote, "committed", None)
        if c is not None:
            rec["committed"] = self.bank.labels[int(c)]
        s = remote.robot_state
        if s is not None and s.position is not None:
            rec["robot"] = list(s.position)
            rec["robot_t"] = s.send_time - t0
            rec["phase"] = s.phase
        d = self.remote._state_delays[-30:]
        if d:
            rec["delay"] = float(np.median(d))
        self.hub.send(rec)

    def _robot_loop(self) -> None:
        """Between the Remote's ticks (homing, between letters): the robot's latest state."""
        while not self.stop.wait(0.1):
            s = self.remote.latest_state
            if s is None or s.position is None:
                continue
            if self.node.clock.now() - self._tick["last"] > 0.15:
                self.hub.send({"type": "robot", "position": list(s.position),
                               "phase": s.phase, "edge": self.remote.edge_alive.is_set()})

    # ------------------------------------------------------------------ the page's threads
    def hello(self) -> dict:
        return {"type": "hello", "labels": list(self.bank.labels), "frame": self.frame,
                "dt": self.bank.dt, "protocols": list(PAGE_PROTOCOLS),
                "scenarios": list(PAGE_SCENARIOS), "settings": self.settings,
                "bank": self.bank.content_hash, "session": self.session,
                "letter_s": float(np.median(self.bank.expected_lengths) * self.bank.dt),
                "busy": self.busy, "record": self.record_root is not None,
                "min_takes": MIN_TAKES,
                "taught": list(self.bank.data.get("taught", []))}

    def on_page(self, conn, text: str) -> None:
        try:
            m = json.loads(text)
            kind = m["type"]
        except (ValueError, KeyError, TypeError):
            self.hub.send({"type": "error", "text": "a message that is not JSON with a type"},
                          to=conn)
            return
        try:
            if kind == "down":
                self._down(conn, m)
            elif kind == "pts":
                if self._drawing is not None and self._owner is conn:
                    self._drawing.feed([tuple(map(float, p[:3])) for p in m["pts"]])
            elif kind == "up":
                if self._drawing is not None and self._owner is conn:
                    self._drawing.pen_up(float(m["t"]), float(m["x"]), float(m["y"]))
                    self._drawing = None
            elif kind in ("take", "discard", "teach"):
                self._record(conn, kind, m)
            elif kind == "settings":
                self._set(str(m["protocol"]), str(m["scenario"]))
                self.hub.send({"type": "settings", "settings": self.settings})
            else:
                raise ValueError(f"unknown message type {kind!r}")
        except (ValueError, KeyError, TypeError, IndexError) as exc:
            self.hub.send({"type": "error", "text": f"{kind}: {exc}"}, to=conn)

    def _record(self, conn, kind: str, m: dict) -> None:
        """Record mode: a take of a label, discard a label's takes, teach the Cloud."""
        if self.record_root is None:
            raise ValueError("record mode is off in this console")
        label = m.get("label")
        try:
            label = check_label(label, self.bank)
            if kind == "take":
                a = check_take(m.get("pts"), self.bank)
                self.takes.setdefault(label, []).append(a)
                n = len(self.takes[label])
                self.hub.send({"type": "take", "ok": True, "label": label, "n": n,
                               "dur": float(a[-1, 0] - a[0, 0])}, to=conn)
            elif kind == "discard":
                self.takes.pop(label, None)
                self.hub.send({"type": "take", "ok": True, "label": label, "n": 0,
                               "text": "takes discarded"}, to=conn)
            else:
                takes = self.takes.get(label, [])
                check_takes(takes, self.bank)
                files = save_takes(self.record_root, label, takes)
                del self.takes[label]
                threading.Thread(target=self._teach, args=(label, files), name="teach",
                                 daemon=True).start()
        except TakeError as exc:
            self.hub.send({"type": "take", "ok": False, "label": label, "text": str(exc),
                           "n": len(self.takes.get(label, [])) if isinstance(label, str)
                           else 0}, to=conn)

    def _teach(self, label: str, files: dict) -> None:
        from ..live.cloud import fetch_bank

        where = self.record_root / label
        self.hub.send({"type": "teach", "state": "training", "label": label,
                       "text": f"{len(files)} takes of {label} saved in {where}; the Cloud "
                               f"retrains the bank"})
        try:
            sha = self.teacher.teach(label, files)
            bank = fetch_bank(self.node, sha, timeout=60.0, verify=self.verify)
        except Exception as exc:  # TakeError, BankError: the page says why
            self.hub.send({"type": "teach", "state": "error", "label": label,
                           "text": str(exc)})
            return
        self.hub.send({"type": "teach", "state": "fetched", "label": label,
                       "text": f"new bank {sha[:12]} ({len(bank.labels)} labels): taken up "
                               f"after the letter under way"})
        self._new_bank = bank
        self._wake.set()

    def _down(self, conn, m) -> None:
        with self._lock:
            if self.busy:
                self.hub.send({"type": "busy", "text": "the robot is still on the last letter: "
                               "wait for it"}, to=conn)
                return
            self.busy = True
            x, y = float(m["x"]), float(m["y"])
            label = m.get("label") or None
            if label is not None:
                label = str(label)[:32]
            self._owner = conn
            self._drawing = self.operator.begin(x, y, label, t_down=self.node.clock.now())

    def page_closed(self, conn) -> None:
        self.hub.remove(conn)
        if self._owner is conn and self._drawing is not None:
            self._drawing.abandon()
            self._drawing = None

    # ------------------------------------------------------------------ the web server
    def status(self) -> dict:
        s = self.remote.latest_state
        robot = None
        if s is not None:
            robot = {"position": list(s.position), "velocity": list(s.velocity),
                     "phase": s.phase, "stroke": s.stroke}
        return {"bank": self.bank.content_hash, "session": self.session, "busy": self.busy,
                "edge": self.remote.edge_alive.is_set(), "robot": robot,
                "settings": self.settings, "pages": len(self.hub),
                "records": [{k: _finite(r.get(k)) for k in ROW_KEYS} for r in self.records]}

    def _http(self, conn, request):
        from websockets.datastructures import Headers
        from websockets.http11 import Response

        path = request.path.split("?", 1)[0]
        if path == "/ws":
            return None
        if path == "/status":
            body = json.dumps(self.status(), default=_jsonable).encode()
            ctype = "application/json"
        elif path in STATIC:
            name, ctype = STATIC[path]
            body = resources.files("teleseg.console").joinpath("static", name).read_bytes()
        else:
            return conn.respond(404, "not found\n")
        return Response(200, "OK", Headers([("Content-Type", ctype),
                                            ("Content-Length", str(len(body))),
                                            ("Cache-Control", "no-store")]), body)

    def _handler(self, conn) -> None:
        self.hub.add(conn)
        self.hub.send(self.hello(), to=conn)
        try:
            for text in conn:
                if isinstance(text, str):
                    self.on_page(conn, text)
        except Exception as exc:  # the connection broke
            log.info("a page's connection ended: %s", exc)
        finally:
            self.page_closed(conn)

    def serve(self, host: str = "127.0.0.1", port: int = 8765) -> str:
        """Start the web server and the Remote's thread; returns the page's address."""
        from websockets.sync.server import serve

        sock = socket.create_server((host, port))
        port = sock.getsockname()[1]
        names = {host, "127.0.0.1", "localhost"} if host in ("127.0.0.1", "localhost") \
            else {host}
        origins = [f"http://{h}:{port}" for h in sorted(names)]
        logging.getLogger("websockets").setLevel(logging.WARNING)
        self._server = serve(self._handler, sock=sock, origins=origins,
                             process_request=self._http, compression=None)
        self.url = f"http://{host}:{port}/"
        for target, name in ((self._server.serve_forever, "web"),
                             (self.run_remote, "remote"), (self._robot_loop, "robot")):
            t = threading.Thread(target=target, name=name, daemon=True)
            t.start()
            self._threads.append(t)
        return self.url

    def close(self) -> None:
        self.stop.set()
        self._wake.set()
        if self._drawing is not None:
            self._drawing.abandon()
        if self._server is not None:
            self._server.shutdown()
        for t in self._threads:
            t.join(timeout=5.0)
        self.forward.close()

