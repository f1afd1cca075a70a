"""Every Zenoh key expression teleseg uses, in one place. Pure strings: no Zenoh import here.

A *session* is one operator/robot pair (a Remote and an Edge); its name is one key chunk
(letters, digits, ``-`` and ``_``). No key has a leading slash.

=================================  ===============  ============================================
key                                who → whom       what
=================================  ===============  ============================================
``teleseg/<s>/cmd``                Remote → Edge    every :class:`~teleseg.protocols.Message` the
                                                    Remote sends: sample, segment, letter,
                                                    revision, end; and start, beat
``teleseg/<s>/state``              Edge → Remote    the robot's state (60 Hz), its phase
``teleseg/<s>/ack``                Edge → Remote    the seq of every command and end accepted
``teleseg/<s>/report``             Edge → Remote    per letter, the Edge's trace and counters
                                                    (JSON, :mod:`teleseg.live.report`)
``teleseg/<s>/clock``              queryable,       the session's time base: the Remote answers
                                   on the Remote    a query with its clock (a ``clock`` message)
``teleseg/<s>/alive/<node>``       liveliness       one token per node of the session
                                                    (``remote``, ``edge``)
``teleseg/bank/<sha256>``          queryable,       the bank file whose content hash is
                                   on the Cloud     ``<sha256>`` (:mod:`teleseg.cloud.bank`)
``teleseg/bank/<sha256>/sig``      queryable,       the bank's Ed25519 signature (secure nodes,
                                   on the Cloud     :mod:`teleseg.security.banksig`)
``teleseg/alive/cloud/<sha256>``   liveliness       the Cloud is up and serves that bank: how the
                                                    other nodes learn the hash
=================================  ===============  ============================================
"""

from __future__ import annotations

import re

ROOT = "teleseg"
NODES = ("remote", "edge")
_SESSION = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
_SHA = re.compile(r"^[0-9a-f]{64}$")

__all__ = ["NODES", "ROOT", "alive", "alive_any", "bank", "bank_sig", "cloud_alive",
           "cloud_alive_any", "session_key", "check_session", "sha_of_cloud_key"]


def check_session(session: str) -> str:
    """``session`` if it is a valid session name, else ValueError naming the rule."""
    if not isinstance(session, str) or not _SESSION.match(session):
        raise ValueError(f"session name {session!r}: 1-64 letters, digits, '-' or '_' (it is "
                         f"one chunk of a Zenoh key)")
    return session


def session_key(session: str, stream: str) -> str:
    """``teleseg/<session>/<stream>`` for stream cmd, state, ack, report or clock."""
    if stream not in ("cmd", "state", "ack", "report", "clock"):
        raise ValueError(f"unknown stream {stream!r}")
    return f"{ROOT}/{check_session(session)}/{stream}"


def alive(session: str, node: str) -> str:
    if node not in NODES:
        raise ValueError(f"node must be one of {NODES}, got {node!r}")
    return f"{ROOT}/{check_session(session)}/alive/{node}"


def alive_any(session: str) -> str:
    return f"{ROOT}/{check_session(session)}/alive/*"


def _check_sha(sha256: str) -> str:
    if not isinstance(sha256, str) or not _SHA.match(sha256):
        raise ValueError(f"not a SHA-256 in hex: {sha256!r}")
    return sha256


def bank(sha256: str) -> str:
    return f"{ROOT}/bank/{_check_sha(sha256)}"


def bank_sig(sha256: str) -> str:
    return f"{ROOT}/bank/{_check_sha(sha256)}/sig"


def cloud_alive(sha256: str) -> str:
    return f"{ROOT}/alive/cloud/{_check_sha(sha256)}"


def cloud_alive_any() -> str:
    return f"{ROOT}/alive/cloud/*"


def sha_of_cloud_key(key: str) -> str:
    """The bank hash a Cloud's liveliness token announces."""
    prefix = f"{ROOT}/alive/cloud/"
    if not key.startswith(prefix):
        raise ValueError(f"not a Cloud token: {key!r}")
    return _check_sha(key[len(prefix):])
