"""``teleseg cloud``: serves the model bank by its content hash, and (by default) is the Zenoh
router the other nodes of this machine connect to.

The bank's bytes are the bank file (:mod:`teleseg.cloud.bank`), answered on
``teleseg/bank/<sha256>``; a liveliness token ``teleseg/alive/cloud/<sha256>`` announces it.
Another node fetches a bank by hash (:func:`fetch_bank`): it refuses anything whose content
hash is not the one it asked for, or that does not load (the bank's own checks: magic,
version, SHA-256 of header and arrays, shapes, positive definite covariances). A secure node
also refuses a bank whose Ed25519 signature (``teleseg/bank/<sha256>/sig``) does not verify
against the key it pins (``verify``: :func:`teleseg.security.banksig.verify_bank`).
"""

from __future__ import annotations

import logging
import threading
import time

from ..cloud.bank import Bank, BankError
from ..net import keys

__all__ = ["fetch_bank", "serve_bank"]

log = logging.getLogger("teleseg.cloud")


def serve_bank(node, bank: Bank, signature: bytes | None = None) -> str:
    """Answer queries for ``bank`` (and its ``signature`` record; default: signed by the
    node's ``bank_signer``, a secure Cloud's) and announce it; returns its hash."""
    blob = bank.to_bytes()
    sha = bank.content_hash
    signer = getattr(node, "bank_signer", None)  # a secure Cloud signs every bank it serves
    if signature is None and signer is not None:
        signature = signer(blob)
    node.queryable(keys.bank(sha), lambda: blob)
    if signature is not None:
        node.queryable(keys.bank_sig(sha), lambda: signature)
    node.token(keys.cloud_alive(sha))
    log.info("serving bank %s (%d bytes)", sha, len(blob))
    return sha


def fetch_bank(node, sha: str | None = None, timeout: float = 60.0,
               stop: threading.Event | None = None, verify=None) -> Bank:
    """The bank with content hash ``sha`` (None: the one the Cloud announces), verified.

    Waits up to ``timeout`` seconds for a Cloud; BankError if none answers with a bank that
    is exactly the one asked for. ``verify(blob, signature record or None)`` (default: the
    node's ``bank_verify``, set on secure nodes) raises ValueError for a bank that is not
    signed by the pinned key: refused."""
    if verify is None:  # a secure node checks every bank it fetches, whoever asks
        verify = getattr(node, "bank_verify", None)
    deadline = time.monotonic() + timeout
    while True:
        if stop is not None and stop.is_set():
            raise BankError("stopped while waiting for the Cloud")
        want = sha
        if want is None:
            hashes = sorted({keys.sha_of_cloud_key(k) for k in
                             node.alive(keys.cloud_alive_any(), timeout=1.0)})
            if len(hashes) > 1:
                short = ", ".join(h[:12] for h in hashes)
                raise BankError(f"several Clouds announce banks ({short}): say which with "
                                f"--bank-hash")
            want = hashes[0] if hashes else None
        if want is not None:
            blobs = node.get(keys.bank(want), timeout=5.0)
            sigs = node.get(keys.bank_sig(want), timeout=5.0) if verify and blobs else []
            for blob in blobs:
                if verify is not None:
                    try:
                        verify(blob, sigs[0] if sigs else None)
                    except ValueError as exc:
                        log.warning("refused a bank: %s", exc)
                        continue
                try:
                    bank = Bank.from_bytes(blob, f"bank {want[:12]} from the Cloud")
                except BankError as exc:
                    log.warning("refused a bank: %s", exc)
                    continue
                if bank.content_hash != want:
                    log.warning("refused a bank: asked for %s, got %s", want, bank.content_hash)
                    continue
                return bank
            if blobs:
                raise BankError(f"the Cloud's answers for bank {want} were refused (see the "
                                f"log)")
        if time.monotonic() > deadline:
            raise BankError(f"no Cloud served {'bank ' + want if want else 'a bank'} within "
                            f"{timeout:g} s")
        time.sleep(0.2)
