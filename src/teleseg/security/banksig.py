"""The bank's signature: Ed25519, by the Cloud's key (``bank.key`` of the PKI folder); Edge and
Remote verify it against the public key they pin (``bank.pub``) before they use the bank, so a
router (or anyone who can answer the bank's query) cannot serve a bank of its own.

What is signed is ``b"teleseg-bank-v1:" + <the SHA-256 of the bank's bytes, in hex>`` (the
whole file; its key ``teleseg/bank/<hash>`` names the bank's own content hash, which the bank
checks when it loads). The signature travels as a small
JSON record (``teleseg bank sign`` writes it next to the bank as ``BANK.sig``; the Cloud serves
it on ``teleseg/bank/<sha256>/sig``)::

    {"sha256": "<hex>", "signature": "<base64, 64 bytes>", "key": "<SHA-256 of the public key>"}
"""

from __future__ import annotations

import base64
import hashlib
import json
from pathlib import Path

__all__ = ["BankSignatureError", "key_id", "load_private", "load_public", "sign_bank",
           "verify_bank"]

DOMAIN = b"teleseg-bank-v1:"


class BankSignatureError(ValueError):
    """A bank whose signature is missing, malformed or does not verify."""


def _serialization():
    from cryptography.hazmat.primitives import serialization
    from cryptography.hazmat.primitives.asymmetric import ed25519
    return serialization, ed25519


def load_private(path: str | Path):
    serialization, ed25519 = _serialization()
    try:
        key = serialization.load_pem_private_key(Path(path).read_bytes(), password=None)
    except OSError as exc:
        raise BankSignatureError(f"{path}: {exc.strerror or exc}") from None
    except (ValueError, TypeError) as exc:
        raise BankSignatureError(f"{path}: not a PEM private key ({exc})") from None
    if not isinstance(key, ed25519.Ed25519PrivateKey):
        raise BankSignatureError(f"{path}: not an Ed25519 private key")
    return key


def load_public(path: str | Path):
    serialization, ed25519 = _serialization()
    try:
        key = serialization.load_pem_public_key(Path(path).read_bytes())
    except OSError as exc:
        raise BankSignatureError(f"{path}: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise BankSignatureError(f"{path}: not a PEM public key ({exc})") from None
    if not isinstance(key, ed25519.Ed25519PublicKey):
        raise BankSignatureError(f"{path}: not an Ed25519 public key")
    return key


def key_id(public_key) -> str:
    serialization, _ = _serialization()
    raw = public_key.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)
    return hashlib.sha256(raw).hexdigest()


def sign_bank(blob: bytes, private_key) -> bytes:
    """The signature record (JSON bytes) of the bank ``blob``."""
    sha = hashlib.sha256(blob).hexdigest()
    sig = private_key.sign(DOMAIN + sha.encode())
    return json.dumps({"sha256": sha, "signature": base64.b64encode(sig).decode(),
                       "key": key_id(private_key.public_key())}).encode()


def verify_bank(blob: bytes, record: bytes | None, public_key) -> str:
    """The bank's SHA-256 if ``record`` is a valid signature of ``blob`` by ``public_key``;
    BankSignatureError saying what is wrong otherwise."""
    if record is None:
        raise BankSignatureError("the bank is not signed (no signature came with it)")
    try:
        rec = json.loads(record.decode())
        sha, sig = rec["sha256"], base64.b64decode(rec["signature"], validate=True)
    except (UnicodeDecodeError, ValueError, KeyError, TypeError):
        raise BankSignatureError("the bank's signature record is malformed") from None
    real = hashlib.sha256(blob).hexdigest()
    if sha != real:
        raise BankSignatureError(f"the signature is for bank {sha[:12]}, not this bank "
                                 f"({real[:12]})")
    from cryptography.exceptions import InvalidSignature

    try:
        public_key.verify(sig, DOMAIN + sha.encode())
    except (InvalidSignature, ValueError):
        who = rec.get("key", "?")
        raise BankSignatureError(f"bad signature: bank {sha[:12]} is not signed by the pinned "
                                 f"key {key_id(public_key)[:12]} (signed by key "
                                 f"{str(who)[:12]})") from None
    return sha
