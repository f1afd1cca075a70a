"""The thin adapter between teleseg's bytes and Eclipse Zenoh (extra ``live``).

Everything above it speaks :class:`~teleseg.protocols.Message` (``to_bytes``/``from_bytes``)
and the keys of :mod:`teleseg.net.keys`; this module turns them into Zenoh puts, subscribers,
queryables and liveliness tokens, and is the only one that imports ``zenoh``.

Configuration (:func:`make_config`): a JSON5 file (``--zenoh-config``, any of Zenoh's router,
peer or client settings), or defaults that work on one machine with no file at all: the Cloud
process embeds a router (``mode: "router"``) listening on :data:`DEFAULT_ENDPOINT`, the other
nodes are clients that connect to it; multicast scouting is off, and the link lease is
:data:`LEASE_MS` (a hung peer's liveliness token disappears within about that long; Zenoh's
default is 10 s).

Off the wire, a payload larger than :data:`teleseg.protocols.messages.MAX_BYTES`, not JSON,
or of another schema version is refused with a logged reason, counted, and the node goes on
(:meth:`Node.subscribe_messages`).

A secure node (``--pki DIR``, :mod:`teleseg.security`) opens a generated configuration
(:func:`config_from_dict`: TLS, mutual authentication, access control) and passes an
``envelope`` to :class:`Node`: what it puts on the session's signed keys is signed and numbered,
what it receives there is checked (a bad signature or a replay is refused like a bad payload).
"""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Callable
from pathlib import Path

from ..protocols.messages import MAX_BYTES, Message

try:
    import zenoh
except ImportError:  # pragma: no cover - the extra is missing
    zenoh = None

__all__ = ["DEFAULT_ENDPOINT", "LEASE_MS", "Node", "config_from_dict", "make_config",
           "require_zenoh", "zenoh_log"]

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
LEASE_MS = 1000
log = logging.getLogger("teleseg.net")
_io = threading.local()  # per thread: whether its priority was raised (the callbacks')


def require_zenoh():
    if zenoh is None:
        raise RuntimeError("the live nodes need Eclipse Zenoh: pip install 'teleseg[live]'")
    return zenoh


def make_config(mode: str = "client", endpoint: str = DEFAULT_ENDPOINT,
                file: str | Path | None = None, lease_ms: int | None = LEASE_MS):
    """A Zenoh configuration: from ``file`` (JSON5) if given, else ``mode`` (router: listen
    on ``endpoint``; client or peer: connect to it), multicast scouting off."""
    z = require_zenoh()
    if file is not None:
        try:
            return z.Config.from_file(str(file))
        except Exception as exc:  # zenoh raises its own ZError
            raise ValueError(f"Zenoh config {file}: {exc}") from None
    if mode not in ("router", "peer", "client"):
        raise ValueError(f"Zenoh mode must be router, peer or client, got {mode!r}")
    c = z.Config()
    c.insert_json5("mode", json.dumps(mode))
    where = "listen/endpoints" if mode == "router" else "connect/endpoints"
    c.insert_json5(where, json.dumps([endpoint]))
    c.insert_json5("scouting/multicast/enabled", "false")
    if mode == "router":
        # a client that lost its router keeps retrying; the router itself listens only
        c.insert_json5("listen/exit_on_failure", "true")
    else:
        c.insert_json5("connect/timeout_ms", "-1")  # wait for a router that is not up yet
        c.insert_json5("connect/exit_on_failure", "false")
        # retry every 0.1 s at first, at most every second (Zenoh: 1 s, doubling up to 4 s):
        # a node started beside its router, or whose router restarted, is back within ~1 s
        c.insert_json5("connect/retry", json.dumps({"period_init_ms": 100,
                                                    "period_max_ms": 1000,
                                                    "period_increase_factor": 1.5}))
    if lease_ms is not None:
        c.insert_json5("transport/link/tx/lease", str(int(lease_ms)))
    return c


ZENOH_LOG = "warn,zenoh::net::routing::interceptor::access_control=info"
"""What a secure router logs of Zenoh's own (``RUST_LOG`` overrides it): refused TLS
handshakes and authentications (warnings), and clients that match no access-control subject."""


def zenoh_log(spec: str = ZENOH_LOG) -> None:
    """Zenoh's own log to stderr (``RUST_LOG`` if set, else ``spec``)."""
    require_zenoh().init_log_from_env_or(spec)


def config_from_dict(conf: dict):
    """A Zenoh configuration from a dict of its JSON5 settings (a generated one)."""
    z = require_zenoh()
    try:
        return z.Config.from_json5(json.dumps(conf))
    except Exception as exc:  # zenoh raises its own ZError
        raise ValueError(f"Zenoh refused the generated configuration: {exc}") from None


class Node:
    """One Zenoh session of a teleseg node, with the clock it stamps receipts with.

    ``refused`` counts payloads refused off the wire, per reason; ``log`` has them too.
    ``envelope`` (secure nodes: :class:`teleseg.security.envelope.Envelope`): signs what is
    put, and checks what is received, on the keys it ``covers``.
    """

    def __init__(self, config, clock, name: str = "node", envelope=None):
        z = require_zenoh()
        self.name = name
        self.clock = clock
        self.envelope = envelope
        from ..live.priority import raised

        # Zenoh's threads (started by the first session a process opens; they read, route and
        # write every message, and call the subscribers) at the io priority where permitted
        with raised("io"):
            self.session = z.open(config)
        self._keep = []  # declared entities live as long as the node
        self._tokens: dict = {}  # liveliness tokens by key (untoken withdraws one)
        self.refused: dict[str, int] = {}
        self._lock = threading.Lock()
        self.log = logging.getLogger(f"teleseg.{name}")
        try:
            self._keep.append(self.session.info.declare_transport_events_listener(
                self._transport_event, history=False))
        except Exception:  # pragma: no cover - older zenoh without transport events
            pass

    def _transport_event(self, ev) -> None:
        self.log.info("zenoh transport %s: %s", getattr(ev, "kind", "?"),
                      getattr(getattr(ev, "transport", None), "zid", "?"))

    def close(self) -> None:
        for e in self._keep:
            try:
                e.undeclare()
            except Exception:
                pass
        self._keep.clear()
        try:
            self.session.close()
        except Exception:
            pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ---------------------------------------------------------------- publishing
    def publisher(self, key: str, latest_only: bool = False) -> Callable[[bytes], None]:
        """``put(payload)`` on ``key``: sent at once (express), and, unless ``latest_only``
        (a state stream where only the newest matters), never dropped by a full queue
        (congestion control ``BLOCK``: Zenoh's default would drop it silently)."""
        z = require_zenoh()
        cc = z.CongestionControl.DROP if latest_only else z.CongestionControl.BLOCK
        pub = self.session.declare_publisher(key, congestion_control=cc, express=True)
        self._keep.append(pub)
        env = self.envelope
        if env is not None and env.covers(key):
            return lambda payload: pub.put(env.seal(key, payload))
        return pub.put

    def sender(self, key: str, latest_only: bool = False) -> Callable[[Message], None]:
        """``send(message)``: puts the message's bytes on ``key``."""
        put = self.publisher(key, latest_only)

        def send(msg: Message) -> None:
            put(msg.to_bytes())
        return send

    def put(self, key: str, payload: bytes) -> None:
        """One put on ``key``, never dropped by a full queue (congestion control ``BLOCK``,
        as :meth:`publisher`; Zenoh's default for a put drops it on a busy link: a test's
        injected payload then never arrived to be refused)."""
        self.session.put(key, payload,
                         congestion_control=require_zenoh().CongestionControl.BLOCK)

    # ---------------------------------------------------------------- receiving
    def _refuse(self, key: str, reason: str) -> None:
        with self._lock:
            self.refused[reason.split(" (")[0]] = self.refused.get(reason.split(" (")[0], 0) + 1
        self.log.warning("refused a payload on %s: %s", key, reason)

    def refuse(self, key: str, reason: str) -> None:
        """Count (by ``reason`` up to `` (``) and log a payload on ``key`` that the node
        refused after decoding it."""
        self._refuse(key, reason)

    def _subscribe(self, key: str, decode, handler, max_bytes: int) -> None:
        """``handler(decode(payload), t_recv)`` for every payload on ``key`` that is at most
        ``max_bytes`` long and that ``decode`` accepts (ValueError: refused)."""
        env = self.envelope if self.envelope is not None and self.envelope.covers(key) \
            else None
        from ..live.priority import raise_thread

        def cb(sample):
            t = self.clock.now()
            if not getattr(_io, "raised", False):  # the thread that runs the callbacks
                _io.raised = True
                raise_thread("io")
            blob = sample.payload.to_bytes()
            if len(blob) > max_bytes + (1024 if env is not None else 0):
                self._refuse(key, f"too large ({len(blob)} bytes > {max_bytes})")
                return
            try:
                if env is not None:
                    blob = env.open(key, blob)
            except ValueError as exc:
                self._refuse(key, str(exc))
                return
            try:
                item = decode(blob)
            except ValueError as exc:
                self._refuse(key, f"bad payload ({exc})")
                return
            try:
                handler(item, t)
            except Exception:  # a handler bug must not kill the subscriber
                self.log.exception("handler of %s failed", key)

        self._keep.append(self.session.declare_subscriber(key, cb))

    def subscribe_messages(self, key: str, on_message: Callable[[Message, float], None],
                           max_bytes: int = MAX_BYTES) -> None:
        """``on_message(msg, t_recv)`` for every valid message on ``key`` (``t_recv``: this
        node's clock at receipt); anything else is refused, logged and counted."""
        self._subscribe(key, Message.from_bytes, on_message, max_bytes)

    def subscribe_json(self, key: str, on_record: Callable[[dict, float], None],
                       max_bytes: int) -> None:
        """Like :meth:`subscribe_messages` for JSON records (reports)."""
        self._subscribe(key, _json_object, on_record, max_bytes)

    # ---------------------------------------------------------------- queries
    def queryable(self, key: str, answer: Callable[[], bytes]) -> None:
        """Answer every query on ``key`` with ``answer()``."""
        def cb(query):
            try:
                query.reply(query.key_expr, answer())
            except Exception:
                self.log.exception("queryable %s failed", key)

        self._keep.append(self.session.declare_queryable(key, cb))

    def get(self, key: str, timeout: float = 2.0) -> list[bytes]:
        """Payloads of the replies to a query on ``key`` (empty: nobody answered)."""
        out = []
        for reply in self.session.get(key, timeout=timeout):
            if reply.ok is not None:
                out.append(reply.ok.payload.to_bytes())
        return out

    # ---------------------------------------------------------------- liveliness
    def token(self, key: str) -> None:
        tok = self.session.liveliness().declare_token(key)
        self._keep.append(tok)
        self._tokens[key] = tok

    def untoken(self, key: str) -> None:
        """Withdraw the liveliness token ``key`` that :meth:`token` declared (if any)."""
        tok = self._tokens.pop(key, None)
        if tok is not None:
            self._keep.remove(tok)
            tok.undeclare()

    def alive(self, key_expr: str, timeout: float = 1.0) -> list[str]:
        """Keys of the liveliness tokens alive now that match ``key_expr``."""
        keys = []
        for reply in self.session.liveliness().get(key_expr, timeout=timeout):
            if reply.ok is not None:
                keys.append(str(reply.ok.key_expr))
        return keys

    def watch(self, key_expr: str, on_change: Callable[[str, bool], None]) -> None:
        """``on_change(key, alive)`` whenever a matching token appears or disappears (those
        alive already are reported at once). A node that loses its router sees every token
        disappear: for a safety decision both mean the same, the peer cannot be heard."""
        z = require_zenoh()

        def cb(sample):
            on_change(str(sample.key_expr), sample.kind == z.SampleKind.PUT)

        self._keep.append(self.session.liveliness().declare_subscriber(key_expr, cb,
                                                                       history=True))


def _json_object(blob: bytes) -> dict:
    try:
        rec = json.loads(blob.decode())
    except UnicodeDecodeError as exc:
        raise ValueError(f"not UTF-8 ({exc})") from None
    if not isinstance(rec, dict):
        raise ValueError("not a JSON object")
    return rec
