"""Toxiproxy (v2.11.0) for real network faults on a live path: the server as a process this
code starts and always stops, and a small client of its HTTP API (standard library only).

The server is built by ``.ci/install-toxiproxy`` into ``.tools/bin/toxiproxy-server``
(:func:`find_server` also looks at ``$TELESEG_TOXIPROXY`` and ``PATH``). A *proxy* listens on
a loopback port and forwards TCP to its upstream; *toxics* degrade one direction of it
(``upstream``: client to server, ``downstream``: back). What the fault bench uses:

* ``proxy.disable()``: the link is down (connections closed at once, new ones refused);
* ``timeout`` toxic with ``timeout=0``: a black hole (bytes discarded, nothing closed: only a
  lease expiry notices);
* :meth:`ToxiproxyServer.pause` / :meth:`~ToxiproxyServer.resume` (SIGSTOP / SIGCONT of the
  server): a stall whose backlog TCP then delivers late, in order, in a burst;
* ``latency`` toxic (``latency``, ``jitter`` in ms: per TCP chunk, in order);
* ``bandwidth`` toxic (``rate`` in KB/s).

The API refuses a float where it wants an integer (``"latency": 200.0`` is an error), so
:func:`toxic_attributes` turns whole floats into ints and refuses anything else by name.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import time
import urllib.error
import urllib.request
from pathlib import Path

__all__ = ["Proxy", "Toxiproxy", "ToxiproxyError", "ToxiproxyServer", "find_server",
           "free_port", "toxic_attributes"]

VERSION = "2.11.0"
TOXICS = ("latency", "bandwidth", "slow_close", "timeout", "reset_peer", "slicer",
          "limit_data", "down")


class ToxiproxyError(RuntimeError):
    """The Toxiproxy API answered with an error, or the server could not be started."""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def find_server() -> str | None:
    """The toxiproxy server binary: ``$TELESEG_TOXIPROXY``, the repository's
    ``.tools/bin/toxiproxy-server``, or ``toxiproxy-server`` on PATH; None if there is none."""
    env = os.environ.get("TELESEG_TOXIPROXY")
    if env:
        return env if os.access(env, os.X_OK) else None
    repo = Path(__file__).resolve().parents[3] / ".tools" / "bin" / "toxiproxy-server"
    if os.access(repo, os.X_OK):
        return str(repo)
    return shutil.which("toxiproxy-server")


def toxic_attributes(attributes: dict) -> dict:
    """Attributes as the API takes them: integers (a whole float becomes an int; a bool, a
    fraction or anything else is a ValueError naming the attribute)."""
    out = {}
    for k, v in attributes.items():
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise ValueError(f"toxic attribute {k}={v!r}: Toxiproxy takes integers")
        if isinstance(v, float):
            if not v.is_integer():
                raise ValueError(f"toxic attribute {k}={v!r}: Toxiproxy takes integers")
            v = int(v)
        out[k] = v
    return out


class Toxiproxy:
    """Client of a Toxiproxy server's HTTP API at ``http://host:port``."""

    def __init__(self, host: str = "127.0.0.1", port: int = 8474, timeout: float = 5.0):
        self.base = f"http://{host}:{port}"
        self.timeout = timeout

    def request(self, method: str, path: str, body: dict | None = None):
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.base + path, data=data, method=method,
                                     headers={"Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(req, timeout=self.timeout) as r:
                text = r.read()
        except urllib.error.HTTPError as exc:
            detail = exc.read().decode(errors="replace").strip()
            raise ToxiproxyError(f"{method} {path}: HTTP {exc.code}: {detail}") from None
        except (urllib.error.URLError, OSError) as exc:
            raise ToxiproxyError(f"{method} {path}: {exc}") from None
        return json.loads(text) if text.strip() else None

    def version(self) -> str:
        v = self.request("GET", "/version")
        return v["version"] if isinstance(v, dict) else str(v)

    def proxies(self) -> dict:
        return self.request("GET", "/proxies")

    def create(self, name: str, listen: str, upstream: str, enabled: bool = True) -> Proxy:
        """A proxy ``name`` listening on ``listen`` (host:port) forwarding to ``upstream``."""
        self.request("POST", "/proxies", {"name": name, "listen": listen,
                                          "upstream": upstream, "enabled": enabled})
        return Proxy(self, name)

    def reset(self) -> None:
        """Every proxy enabled, every toxic removed."""
        self.request("POST", "/reset")


class Proxy:
    """One proxy of a :class:`Toxiproxy` server."""

    def __init__(self, api: Toxiproxy, name: str):
        self.api = api
        self.name = name

    def info(self) -> dict:
        return self.api.request("GET", f"/proxies/{self.name}")

    def set_enabled(self, enabled: bool) -> None:
        self.api.request("POST", f"/proxies/{self.name}", {"enabled": bool(enabled)})

    def enable(self) -> None:
        self.set_enabled(True)

    def disable(self) -> None:
        """Link down: every connection through the proxy is closed, new ones refused."""
        self.set_enabled(False)

    def add_toxic(self, kind: str, stream: str = "downstream", name: str | None = None,
                  toxicity: float = 1.0, **attributes) -> str:
        """Add a toxic (``latency``, ``bandwidth``, ``timeout``, ...) on ``stream``
        (``upstream``: client to server; ``downstream``: server to client); its name."""
        if kind not in TOXICS:
            raise ValueError(f"unknown toxic {kind!r}; Toxiproxy has {', '.join(TOXICS)}")
        if stream not in ("upstream", "downstream"):
            raise ValueError(f"stream must be upstream or downstream, got {stream!r}")
        name = name or f"{kind}_{stream}"
        self.api.request("POST", f"/proxies/{self.name}/toxics", {
            "name": name, "type": kind, "stream": stream, "toxicity": float(toxicity),
            "attributes": toxic_attributes(attributes)})
        return name

    def remove_toxic(self, name: str) -> None:
        self.api.request("DELETE", f"/proxies/{self.name}/toxics/{name}")

    def toxics(self) -> list:
        return self.api.request("GET", f"/proxies/{self.name}/toxics")

    def clear(self) -> None:
        """Remove every toxic of this proxy and enable it."""
        for t in self.toxics():
            self.remove_toxic(t["name"])
        self.enable()


def _thread_states(pid: int) -> list[str] | None:
    """The scheduler state letter of every thread of ``pid`` from /proc (``T``: stopped by a
    signal), or None where there is no /proc. A thread that ends while read is left out."""
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except FileNotFoundError:
        return None
    states = []
    for tid in tids:
        try:
            with open(f"/proc/{pid}/task/{tid}/stat") as f:
                stat = f.read()
        except (FileNotFoundError, ProcessLookupError):
            continue
        states.append(stat[stat.rindex(")") + 2])  # (the name, in parentheses, may hold spaces)
    return states


class ToxiproxyServer:
    """A toxiproxy server process on a free loopback port; a context manager that always
    stops it (also when it was paused). ``log``: a file for its output (default: discarded).
    ``seed``: its random source (jitter, toxicity), for reproducible runs."""

    def __init__(self, binary: str | None = None, host: str = "127.0.0.1",
                 port: int | None = None, log: str | Path | None = None, seed: int = 1):
        self.binary = binary or find_server()
        if self.binary is None:
            raise ToxiproxyError("no toxiproxy server: run .ci/install-toxiproxy (needs Go) "
                                 "or set TELESEG_TOXIPROXY")
        self.host = host
        self.port = port or free_port()
        self.log = log
        self.seed = seed
        self.proc: subprocess.Popen | None = None
        self.api = Toxiproxy(host, self.port)
        self._paused = False

    def start(self, timeout: float = 15.0) -> ToxiproxyServer:
        out = open(self.log, "ab") if self.log else subprocess.DEVNULL
        try:
            self.proc = subprocess.Popen(
                [self.binary, "-host", self.host, "-port", str(self.port), "-seed",
                 str(self.seed)], stdout=out, stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL, start_new_session=True)
        finally:
            if out is not subprocess.DEVNULL:
                out.close()
        end = time.monotonic() + timeout
        while True:
            try:
                self.api.version()
                return self
            except ToxiproxyError:
                if self.proc.poll() is not None:
                    raise ToxiproxyError(f"toxiproxy exited with status "
                                         f"{self.proc.returncode}") from None
                if time.monotonic() > end:
                    self.stop()
                    raise ToxiproxyError(f"toxiproxy did not answer on port {self.port} "
                                         f"within {timeout:g} s") from None
                time.sleep(0.05)

    def pause(self, timeout: float = 2.0) -> None:
        """SIGSTOP: the proxy neither reads nor writes; TCP keeps the backlog. Returns once
        every thread of the proxy has stopped (kill returns before they have, and a thread
        still running would forward what is sent next)."""
        os.kill(self.proc.pid, signal.SIGSTOP)
        self._paused = True
        self._await_threads(stopped=True, timeout=timeout)

    def resume(self, timeout: float = 2.0) -> None:
        """SIGCONT: the backlog goes out, late, in order, in a burst. Returns once no thread
        of the proxy is stopped."""
        os.kill(self.proc.pid, signal.SIGCONT)
        self._paused = False
        self._await_threads(stopped=False, timeout=timeout)

    def _await_threads(self, stopped: bool, timeout: float) -> None:
        end = time.monotonic() + timeout
        while True:
            states = _thread_states(self.proc.pid)
            if states is None or all((s == "T") == stopped for s in states):
                return  # (None: no /proc here; the signal is all we can do)
            if time.monotonic() > end:
                raise ToxiproxyError(
                    f"toxiproxy's threads not {'stopped' if stopped else 'running'} within "
                    f"{timeout:g} s of the signal: states {''.join(sorted(states))}")
            time.sleep(0.001)

    def stop(self, grace: float = 3.0) -> None:
        p = self.proc
        if p is None or p.poll() is not None:
            return
        try:
            if self._paused:
                os.kill(p.pid, signal.SIGCONT)
            p.terminate()
            p.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=5)
        except ProcessLookupError:
            pass

    def __enter__(self):
        return self.start() if self.proc is None else self

    def __exit__(self, *exc):
        self.stop()
