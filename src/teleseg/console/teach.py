"""Record mode: teach the system a new motion from the console.

The operator names a label and draws it several times. Each drawing (*take*) is checked as it
comes (:func:`check_take`); on *send* the takes are checked as a set (:func:`check_takes`),
saved in the documented folder format (``ROOT/<label>/<stamp>-<i>.csv`` with columns
``t,x,y,pen``; :mod:`teleseg.data.folder`) and sent to the Cloud, which retrains the bank on
its training data plus every label taught so far and serves the new bank by its hash
(:class:`CloudTeacher`). The console and its Edge switch to it between letters
(:mod:`teleseg.live.bankswitch`; hash checked by both).

Keys:

=============================  ===============  ============================================
``teleseg/teach/request``      Remote → Cloud   ``{"id", "label", "files": {name: csv}}``
``teleseg/teach/result``       Cloud → Remote   ``{"id", "sha256"}`` or ``{"id", "error"}``
=============================  ===============  ============================================

The new bank keeps the old one's calibration (temperature, emission tails, duration
sharpness: cross-validating them again takes minutes on a small machine); the taught label's
models are trained with the bank's own training settings, its takes resampled by time to the
bank's number of samples per demonstration (so draw them at about the pace of the bank's
motions: takes far off it are refused).
"""

from __future__ import annotations

import io
import json
import logging
import re
import threading
import time
from pathlib import Path

import numpy as np

__all__ = ["MIN_TAKES", "CloudTeacher", "TakeError", "TeachClient", "check_take",
           "check_takes", "save_takes", "take_csv"]

log = logging.getLogger("teleseg.teach")
MIN_TAKES = 4
"""Fewest takes of a label the Cloud trains on (its models need a spread to learn)."""
MIN_PATH_CM = 2.0
PACE = (0.5, 2.0)
"""A take lasts between these multiples of the bank's demonstrations."""
LABEL_RE = re.compile(r"^[A-Za-z0-9_-]{1,16}$")
REQUEST_KEY = "teleseg/teach/request"
RESULT_KEY = "teleseg/teach/result"
MAX_REQUEST_BYTES = 4 << 20


class TakeError(ValueError):
    """A recording that is not saved, and why (one line, for the page)."""


def check_label(label, bank) -> str:
    if not isinstance(label, str) or not LABEL_RE.match(label):
        raise TakeError(f"label {label!r}: 1-16 letters, digits, '-' or '_'")
    if label in bank.labels:
        raise TakeError(f"label {label!r} is in the bank already: name a new motion")
    return label


def check_take(points, bank) -> np.ndarray:
    """``points``: rows ``(t, x, y)`` (s since the pen-down, cm). Returns them as an array
    (times strictly increasing); TakeError naming what is wrong."""
    try:
        a = np.asarray(points, float)
    except (TypeError, ValueError):
        raise TakeError("a take must be rows of (t, x, y) numbers") from None
    if a.ndim != 2 or a.shape[1] < 3 or not np.all(np.isfinite(a)):
        raise TakeError("a take must be rows of finite (t, x, y) numbers")
    a = a[:, :3]
    keep = np.concatenate([[True], np.diff(a[:, 0]) > 0])
    a = a[keep]
    moved = np.linalg.norm(np.diff(a[:, 1:], axis=0), axis=-1) if len(a) > 1 else np.zeros(0)
    if len(a) < 2 or not np.any(moved > 1e-9):
        raise TakeError("a single point: draw the whole motion in one stroke")
    expected = (bank.data.get("n_samples", int(np.median(bank.expected_lengths))) - 1) * bank.dt
    dur = a[-1, 0] - a[0, 0]
    if dur < PACE[0] * expected:
        raise TakeError(f"too short: {dur:.2f} s; the bank's motions take about "
                        f"{expected:.1f} s, draw at about that pace")
    if dur > PACE[1] * expected:
        raise TakeError(f"too slow: {dur:.2f} s; the bank's motions take about "
                        f"{expected:.1f} s, draw at about that pace")
    if moved.sum() < MIN_PATH_CM:
        raise TakeError(f"too short: a path of {moved.sum():.1f} cm; draw the whole motion")
    return a


def check_takes(takes, bank) -> None:
    if len(takes) < MIN_TAKES:
        raise TakeError(f"too few takes: {len(takes)} of at least {MIN_TAKES}; draw it again")


def take_csv(a: np.ndarray) -> str:
    """The folder format: ``t,x,y,pen`` (pen 1: down throughout a one-stroke take)."""
    out = io.StringIO()
    out.write("t,x,y,pen\n")
    t0 = a[0, 0]
    for t, x, y in a:
        out.write(f"{t - t0:.4f},{x:.4f},{y:.4f},1\n")
    return out.getvalue()


def save_takes(root: Path, label: str, takes) -> dict[str, str]:
    """Write each take to ``root/label/<stamp>-<i>.csv``; returns ``{relative name: text}``."""
    folder = Path(root) / label
    folder.mkdir(parents=True, exist_ok=True)
    stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime())
    files = {}
    for i, a in enumerate(takes):
        name = f"{stamp}-{i:02d}.csv"
        text = take_csv(a)
        (folder / name).write_text(text)
        files[name] = text
    return files


# ---------------------------------------------------------------------------- the Cloud's side
class CloudTeacher:
    """In the Cloud's process: retrain on a teach request, serve the new bank, answer.

    ``bank``: the bank served at start (its training data are found again from
    ``bank.data["spec"]`` and its demonstrations per label, fingerprint checked);
    ``root``: where taught labels are kept (folder format)."""

    def __init__(self, node, bank, root: Path):
        self.node = node
        self.bank = bank
        self.root = Path(root)
        self._base = None
        self._lock = threading.Lock()
        self._reply = node.publisher(RESULT_KEY)
        node.subscribe_json(REQUEST_KEY, self._on_request, MAX_REQUEST_BYTES)

    def base_data(self):
        """The bank's own training demonstrations (loaded once)."""
        if self._base is None:
            from ..data.dataset import Dataset
            from ..data.sources import load_dataset

            spec = self.bank.data.get("spec")
            if not spec:
                raise TakeError("the Cloud's bank does not say which data it was trained on")
            ds = load_dataset(spec, dt=self.bank.dt)
            n = {int(v) for v in self.bank.data["n_demos"].values()}
            if len(n) != 1 or not set(self.bank.labels) <= set(ds.labels):
                raise TakeError(f"the bank's training data are not {spec} split evenly")
            mine = Dataset(ds.name, {L: ds[L] for L in self.bank.labels}).split(n.pop())[0]
            if mine.fingerprint() != self.bank.data.get("fingerprint"):
                raise TakeError(f"{spec} is not the bank's training data (fingerprint differs)")
            self._base = mine
        return self._base

    def _on_request(self, rec: dict, t_recv: float) -> None:
        self._reply(json.dumps({"id": rec.get("id"), "state": "training"}).encode())
        threading.Thread(target=self._serve, args=(rec,), name="teach", daemon=True).start()

    def _serve(self, rec: dict) -> None:
        rid = rec.get("id")
        try:
            with self._lock:
                sha = self.teach(rec.get("label"), rec.get("files"))
            out = {"id": rid, "sha256": sha}
        except (TakeError, ValueError) as exc:
            log.warning("teach request %s refused: %s", rid, exc)
            out = {"id": rid, "error": str(exc)}
        except Exception as exc:  # training failed: say so, keep serving
            log.exception("teach request %s failed", rid)
            out = {"id": rid, "error": f"training failed: {exc}"}
        self._reply(json.dumps(out).encode())

    def teach(self, label, files) -> str:
        """Save the takes of ``label``, retrain, serve the new bank; its hash."""
        from ..cloud.train import TrainConfig, train_bank
        from ..data.dataset import Dataset
        from ..data.folder import load_folder, read_csv_demo
        from ..live.cloud import serve_bank

        check_label(label, self.bank)
        if not isinstance(files, dict) or not files:
            raise TakeError("no takes")
        if len(files) < MIN_TAKES:
            raise TakeError(f"too few takes: {len(files)} of at least {MIN_TAKES}")
        base = self.base_data()
        folder = self.root / label
        folder.mkdir(parents=True, exist_ok=True)
        for name, text in files.items():
            if not re.match(r"^[\w.-]{1,64}\.csv$", str(name)):
                raise TakeError(f"take name {name!r}")
            path = folder / name
            path.write_text(str(text))
            read_csv_demo(path, f"{label}/{name}")  # the folder format's own checks
        t0 = time.perf_counter()
        T = base[base.labels[0]].n_samples
        taught = load_folder(self.root, n_samples=T, dt=self.bank.dt)
        letters = {L: base[L] for L in base.labels}
        letters.update({L: taught[L] for L in taught.labels if L not in letters})
        data = Dataset(base.name, letters)
        config = TrainConfig.from_json(self.bank.training["config"])
        new = train_bank(data, config)
        new.data["spec"] = self.bank.data.get("spec")
        new.data["taught"] = sorted(taught.labels)
        new = new.with_calibration(self.bank.calibration)
        sha = serve_bank(self.node, new)
        log.info("taught %s (%d takes): bank %s with %d labels in %.1f s", label, len(files),
                 sha[:16], len(new.labels), time.perf_counter() - t0)
        return sha


# ---------------------------------------------------------------------------- the console's side
class TeachClient:
    """Send takes to the Cloud and wait for the new bank's hash."""

    def __init__(self, node):
        self._put = node.publisher(REQUEST_KEY)
        self._results: dict = {}
        self._accepted: set = set()
        self._cv = threading.Condition()
        node.subscribe_json(RESULT_KEY, self._on_result, 4096)

    def _on_result(self, rec: dict, t_recv: float) -> None:
        with self._cv:
            if rec.get("state") == "training":
                self._accepted.add(rec.get("id"))
            else:
                self._results[rec.get("id")] = rec
            self._cv.notify_all()

    def teach(self, label: str, files: dict, accept_s: float = 10.0,
              timeout: float = 900.0) -> str:
        """The new bank's hash; TakeError when the Cloud refuses, does not take the request
        within ``accept_s`` (no teaching Cloud) or does not finish within ``timeout``."""
        rid = f"{time.time_ns():x}"
        self._put(json.dumps({"id": rid, "label": label, "files": files}).encode())
        with self._cv:
            if not self._cv.wait_for(lambda: rid in self._accepted or rid in self._results,
                                     timeout=accept_s):
                raise TakeError(f"no Cloud took the takes within {accept_s:g} s (a Cloud "
                                f"teaches when started with --teach)")
            if not self._cv.wait_for(lambda: rid in self._results, timeout=timeout):
                raise TakeError(f"the Cloud did not finish training within {timeout:g} s")
            rec = self._results.pop(rid)
        if "error" in rec:
            raise TakeError(f"the Cloud refused: {rec['error']}")
        return rec["sha256"]
