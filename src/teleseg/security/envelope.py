"""Signed, numbered envelopes around the messages of one session (replay protection).

TLS protects each hop, not the path: the router sees every message in clear and could
re-send a captured one later. So the sender of every message on a session's ``cmd``,
``state``, ``ack`` and ``report`` keys signs it with its certificate's private key
(ECDSA P-256, SHA-256), over the Zenoh key, its name (the certificate's CN), an *epoch* (the
sender's start, ``time.time_ns()``, so that a restarted sender is told from a replay) and a
sequence number that grows by one per message and key::

    b"TSE1" | u16 header length | u16 signature length | header (JSON: cn, key, ep, n) |
    signature (DER) | body (the message's bytes)

The receiver (:class:`Opener`) accepts a message only if

* it is signed by a certificate of the PKI folder (issued by its CA) whose CN the policy lets
  send on that key (``cmd``: a ``remote`` of that session; the others: an ``edge``);
* its epoch is newer than the newest it has seen from that sender on that key (a restarted
  sender), or the same epoch and a larger sequence number.

Anything else is refused with its reason (``unsigned``, ``unknown signer``, ``not allowed``,
``bad signature``, ``replayed``), logged and counted by the node
(:meth:`teleseg.net.zenoh_transport.Node._subscribe`). The body itself is unchanged: the
message schema and its checks (time-to-live, duplicates) apply after this.
"""

from __future__ import annotations

import json
import struct
import threading
import time

from .pki import PKI

__all__ = ["MAGIC", "Envelope", "EnvelopeError", "Opener", "Sealer", "SIGNED_STREAMS"]

MAGIC = b"TSE1"
SIGNED_STREAMS = {"cmd": "remote", "state": "edge", "ack": "edge", "report": "edge"}
"""The session streams that are signed, and the role that may send on each."""


class EnvelopeError(ValueError):
    """A refused envelope; the text starts with the reason."""


def _stream(key: str) -> tuple[str, str] | None:
    """(session, stream) of a signed session key ``teleseg/<s>/<stream>``, else None."""
    parts = key.split("/")
    if len(parts) == 3 and parts[0] == "teleseg" and parts[2] in SIGNED_STREAMS:
        return parts[1], parts[2]
    return None


def _primitives():
    from cryptography.exceptions import InvalidSignature
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.asymmetric import ec
    return InvalidSignature, hashes, ec


class Sealer:
    """Signs what node ``pki.name`` sends: one sequence per key, one epoch per process."""

    def __init__(self, pki: PKI, epoch: int | None = None):
        self.name = pki.name
        self._key = pki.private_key()
        self.epoch = time.time_ns() if epoch is None else int(epoch)
        self._n: dict[str, int] = {}
        self._lock = threading.Lock()

    def seal(self, key: str, body: bytes) -> bytes:
        _, hashes, ec = _primitives()
        with self._lock:
            n = self._n.get(key, 0) + 1
            self._n[key] = n
        hdr = json.dumps({"cn": self.name, "key": key, "ep": self.epoch, "n": n},
                         separators=(",", ":")).encode()
        sig = self._key.sign(hdr + body, ec.ECDSA(hashes.SHA256()))
        return MAGIC + struct.pack(">HH", len(hdr), len(sig)) + hdr + sig + body


class Opener:
    """Checks envelopes against the PKI folder's certificates and policy, and refuses
    replays; ``refused_log`` keeps the last refusals' reasons (the node logs each)."""

    def __init__(self, pki: PKI):
        self.policy = pki.policy
        self.certs = pki.peer_certificates()
        self._pub = {cn: c.public_key() for cn, c in self.certs.items()}
        self._seen: dict[tuple[str, str], tuple[int, int]] = {}
        self._lock = threading.Lock()

    def open(self, key: str, blob: bytes) -> bytes:
        InvalidSignature, hashes, ec = _primitives()
        if not blob.startswith(MAGIC) or len(blob) < 8:
            raise EnvelopeError("unsigned (no teleseg envelope: every message on this key "
                                "must be signed by its sender)")
        hlen, slen = struct.unpack(">HH", blob[4:8])
        hdr_b = blob[8:8 + hlen]
        sig = blob[8 + hlen:8 + hlen + slen]
        body = blob[8 + hlen + slen:]
        try:
            hdr = json.loads(hdr_b.decode())
            cn, k, ep, n = hdr["cn"], hdr["key"], int(hdr["ep"]), int(hdr["n"])
        except (UnicodeDecodeError, ValueError, KeyError, TypeError):
            raise EnvelopeError("bad envelope (its header is not cn, key, ep, n)") from None
        if k != key:
            raise EnvelopeError(f"bad envelope (signed for {k!r}, received on {key!r})")
        where = _stream(key)
        if where is None:
            raise EnvelopeError(f"not allowed ({key!r} is not a signed session key)")
        session, stream = where
        pub = self._pub.get(cn)
        if pub is None:
            raise EnvelopeError(f"unknown signer ({cn!r} has no certificate from the CA here)")
        role = SIGNED_STREAMS[stream]
        if not self.policy.may(cn, role, session):
            raise EnvelopeError(f"not allowed ({cn!r} is not a {role} of session "
                                f"{session!r} in the policy)")
        try:
            pub.verify(sig, hdr_b + body, ec.ECDSA(hashes.SHA256()))
        except (InvalidSignature, ValueError):
            raise EnvelopeError(f"bad signature (not signed by {cn!r}'s key)") from None
        with self._lock:
            last = self._seen.get((cn, key))
            if last is not None:
                lep, ln = last
                if ep < lep:
                    raise EnvelopeError(f"replayed ({cn} message {n} of an older epoch on "
                                        f"{key})")
                if ep == lep and n <= ln:
                    raise EnvelopeError(f"replayed ({cn} message {n} on {key}, already at "
                                        f"{ln})")
            self._seen[(cn, key)] = (ep, n)
        return body


class Envelope:
    """What a :class:`~teleseg.net.zenoh_transport.Node` uses: ``seal`` what it sends and
    ``open`` what it receives, on the signed session keys only (``covers``)."""

    def __init__(self, pki: PKI):
        self.sealer = Sealer(pki)
        self.opener = Opener(pki)

    @staticmethod
    def covers(key: str) -> bool:
        return _stream(key) is not None

    def seal(self, key: str, body: bytes) -> bytes:
        return self.sealer.seal(key, body)

    def open(self, key: str, blob: bytes) -> bytes:
        return self.opener.open(key, blob)
