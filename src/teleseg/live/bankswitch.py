"""A session's nodes switch to a new model bank between letters (the console's record mode:
the Cloud retrains and serves a new bank, the Remote asks its Edge to take it up).

Keys (besides those of :mod:`teleseg.net.keys`):

=================================  ===============  ============================================
``teleseg/<s>/bank/use``           Remote → Edge    ``{"sha256": ...}``: take up this bank
``teleseg/<s>/bank/edge``          Edge → Remote    ``{"sha256": ...}``: the bank the Edge uses
                                                    (after every request, and at start)
=================================  ===============  ============================================

The Edge fetches the bank by its hash from the Cloud (:func:`~teleseg.live.cloud.fetch_bank`:
anything whose content hash is not the one asked for, or that does not load, is refused), on
a thread of its own, and swaps it in only while no letter is under way.
"""

from __future__ import annotations

import json
import logging
import re
import threading

from ..net.keys import check_session

__all__ = ["BankSwitch", "bank_key"]

log = logging.getLogger("teleseg.bankswitch")
_SHA = re.compile(r"^[0-9a-f]{64}$")


def bank_key(session: str, what: str) -> str:
    """``teleseg/<session>/bank/<what>``, ``what`` ``use`` or ``edge``."""
    if what not in ("use", "edge"):
        raise ValueError(f"unknown bank key {what!r}")
    return f"teleseg/{check_session(session)}/bank/{what}"


class BankSwitch:
    """The Edge's side: requests on ``bank/use`` are fetched (verified) in the background;
    :meth:`take` hands over a fetched bank (None: nothing new); :meth:`announce` says which
    bank is in use."""

    def __init__(self, node, session: str, current_sha: str):
        self.node = node
        self.current = current_sha
        self._pending = None
        self._want = None
        self._lock = threading.Lock()
        self._announce_due = threading.Event()
        self._put = node.publisher(bank_key(session, "edge"))
        node.subscribe_json(bank_key(session, "use"), self._on_request, 4096)
        self.announce()

    def _on_request(self, rec: dict, t_recv: float) -> None:
        sha = rec.get("sha256")
        if not isinstance(sha, str) or not _SHA.match(sha):
            log.warning("refused a bank request without a SHA-256: %r", sha)
            return
        with self._lock:
            if sha == self.current or sha == self._want:
                self._announce_due.set()
                return
            self._want = sha
        threading.Thread(target=self._fetch, args=(sha,), name="bank-fetch",
                         daemon=True).start()

    def _fetch(self, sha: str) -> None:
        from .cloud import fetch_bank

        try:
            bank = fetch_bank(self.node, sha, timeout=60.0)
        except Exception as exc:  # refused or not served: the Edge keeps its bank
            log.warning("bank %s not taken up: %s", sha[:12], exc)
            with self._lock:
                self._want = None
            return
        with self._lock:
            if self._want == sha:
                self._pending = bank

    def take(self):
        """The fetched bank to swap in now (between letters), or None; announces what is in
        use when a request asked."""
        with self._lock:
            bank, self._pending = self._pending, None
            if bank is not None:
                self.current = bank.content_hash
                self._want = None
        if bank is not None or self._announce_due.is_set():
            self._announce_due.clear()
            self.announce()
        return bank

    def announce(self) -> None:
        self._put(json.dumps({"sha256": self.current}).encode())


class BankRequest:
    """The Remote's side: ask the Edge to use ``sha`` and wait until it says it does."""

    def __init__(self, node, session: str):
        self._put = node.publisher(bank_key(session, "use"))
        self.edge_sha = None
        self._cv = threading.Condition()
        node.subscribe_json(bank_key(session, "edge"), self._on_edge, 4096)

    def _on_edge(self, rec: dict, t_recv: float) -> None:
        with self._cv:
            self.edge_sha = rec.get("sha256")
            self._cv.notify_all()

    def switch(self, sha: str, timeout: float = 60.0, stop: threading.Event | None = None
               ) -> bool:
        """True once the Edge announced ``sha`` (the request repeated every 0.5 s)."""
        import time

        end = time.monotonic() + timeout
        body = json.dumps({"sha256": sha}).encode()
        while time.monotonic() < end and not (stop is not None and stop.is_set()):
            self._put(body)
            with self._cv:
                if self._cv.wait_for(lambda: self.edge_sha == sha, timeout=0.5):
                    return True
        return False
