"""``teleseg live``: Cloud, Edge and Remote as separate processes on this machine, over Zenoh.

:class:`Processes` starts the nodes (``python -m teleseg.cli.main cloud|edge|remote ...``, each
in its own process group, its log in ``OUT/<node>.log``) and stops every one it started: at the
end, on Ctrl-C, and when one of them dies (:meth:`Processes.check` raises
:class:`NodeDied`). :func:`run_live` draws the letters with every protocol and returns the
Remote's records (the simulator's metrics on the live traces, plus what only a live run has:
missed control deadlines, plan compute times, the clock estimate, hop delays).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

__all__ = ["NodeDied", "Processes", "free_port", "run_live"]


class NodeDied(RuntimeError):
    """A node process exited while the others needed it."""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Processes:
    """The node processes of one live run; a context manager that stops them all."""

    def __init__(self, out: Path, env: dict | None = None):
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.procs: dict[str, subprocess.Popen] = {}
        self._logs = {}
        self.env = dict(os.environ if env is None else env)
        self.env.setdefault("OPENBLAS_NUM_THREADS", "1")
        self.env.setdefault("MPLBACKEND", "Agg")

    def start(self, name: str, *args: str) -> subprocess.Popen:
        """``teleseg <args>`` as the process ``name`` (its stdout and stderr in the log)."""
        if name in self.procs and self.procs[name].poll() is None:
            raise RuntimeError(f"{name} is already running")
        log = open(self.out / f"{name}.log", "ab")
        self._logs[name] = log
        p = subprocess.Popen([sys.executable, "-m", "teleseg.cli.main", *args], stdout=log,
                             stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=self.env,
                             start_new_session=True)
        self.procs[name] = p
        return p

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        p = self.procs[name]
        if p.poll() is None:
            os.killpg(p.pid, sig)
            p.wait(timeout=10)

    def check(self, *names: str) -> None:
        """NodeDied if any of ``names`` (default all) has exited."""
        for name in names or tuple(self.procs):
            p = self.procs.get(name)
            if p is not None and p.poll() is not None:
                raise NodeDied(f"the {name} exited with status {p.returncode}; its log: "
                               f"{self.out / (name + '.log')}")

    def log_text(self, name: str) -> str:
        try:
            return (self.out / f"{name}.log").read_text(errors="replace")
        except OSError:
            return ""

    def stop_all(self, grace: float = 3.0) -> None:
        """SIGTERM to every process group still running, SIGKILL after ``grace`` seconds."""
        alive = [p for p in self.procs.values() if p.poll() is None]
        for p in alive:
            try:
                os.killpg(p.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        end = time.monotonic() + grace
        for p in alive:
            try:
                p.wait(timeout=max(0.05, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait(timeout=5)
        for f in self._logs.values():
            f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop_all()


def wait_for(predicate, timeout: float, procs: Processes | None = None, what: str = "",
             poll: float = 0.1):
    """Poll ``predicate()`` until it is truthy (returned); TimeoutError after ``timeout``;
    NodeDied as soon as a node exits."""
    end = time.monotonic() + timeout
    while True:
        v = predicate()
        if v:
            return v
        if procs is not None:
            procs.check()
        if time.monotonic() > end:
            raise TimeoutError(f"waited {timeout:g} s for {what}")
        time.sleep(poll)


def start_nodes(procs: Processes, endpoint: str, letters, protocols, records: Path, *,
                bank: str | None = None, data: str | None = None, session: str = "live",
                plant: str = "integrator", deadman_s: float = 0.1,
                scenario: str | None = None, seed: int = 0, keep_paths: bool = False,
                edge_args=(), remote_args=(), cloud: bool = True, edge: bool = True,
                remote: bool = True, pki: str | Path | None = None,
                auth: str = "mtls", log_dir: str | Path | None = None) -> None:
    """Start the Cloud (the router, on ``endpoint``), the Edge and the Remote at once (the
    clients wait for the router; they learn the bank's hash from the Cloud's token); ``cloud``,
    ``edge``, ``remote``: which of them. ``pki``: every node runs secure from that folder
    (``endpoint`` is then ``tls/...``), ``auth`` its client authentication; ``log_dir``: where
    each writes its session log."""
    sec = ["--pki", str(pki), "--auth", auth] if pki is not None else []
    logs = ["--log-dir", str(log_dir)] if log_dir else []
    if cloud:
        procs.start("cloud", *cloud_args(endpoint, bank, data, procs.out), *sec, *logs)
    common = ["--connect", endpoint, "--session", session, *sec, *logs]
    link = ["--scenario", scenario, "--seed", str(seed)] if scenario else []
    if edge:
        procs.start("edge", "edge", *common, "--plant", plant, "--deadman", str(deadman_s),
                    *link, *edge_args)
    if remote:
        procs.start("remote", "remote", *common, "--letters", *letters, "--protocols",
                    ",".join(protocols), "--json", str(records), *link,
                    *(["--keep-paths"] if keep_paths else []), *remote_args)


def cloud_args(endpoint: str, bank: str | None = None, data: str | None = None,
               out: Path | None = None) -> list[str]:
    """The Cloud's command line: serve ``bank``, or train on ``data`` (the bank goes to
    ``out``)."""
    args = ["cloud", "--listen", endpoint]
    if bank:
        return args + ["--bank", str(bank)]
    return args + (["--data", data] if data else []) + (["--out", str(out)] if out else [])


def read_records(path: Path) -> list[dict]:
    if not Path(path).exists():
        return []
    return [json.loads(line) for line in Path(path).read_text().splitlines() if line]


def run_live(letters, protocols=("direct", "I", "II", "III"), scenario: str | None = None,
             plant: str = "integrator", bank: str | None = None, data: str | None = None,
             out: str | Path = "out/live", seed: int = 0, deadman_s: float | None = None,
             session: str = "live", timeout: float = 900.0, keep_paths: bool = False,
             edge_args: tuple = (), remote_args: tuple = (),
             pki: str | Path | None = None,
             log_dir: str | Path | None = None) -> list[dict]:
    """Start Cloud, Edge and Remote, draw ``letters`` with each of ``protocols``, return the
    Remote's records; every process is stopped before it returns or raises (NodeDied when a
    node dies on the way).

    ``bank``: a bank file for the Cloud to serve; else it trains on ``data`` (default: the
    demo's). ``scenario``: the link models on both receipts (None: the transport only).
    ``deadman_s``: default a few sample periods plus the link's jitter spread (a jittery link
    must not trip it). ``pki``: run secure from that PKI folder (TLS with mutual
    authentication, access control, signed messages and bank). ``log_dir``: every node writes
    its session log (MCAP) there.
    """
    from ..net.scenarios import get_scenario

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    endpoint = f"{'tls' if pki is not None else 'tcp'}/127.0.0.1:{free_port()}"
    if deadman_s is None:
        jitter = get_scenario(scenario).default_jitter if scenario else 0.0
        deadman_s = 0.1 + 2.0 * jitter
    records = out / "sessions.json"
    if records.exists():
        records.unlink()
    if log_dir:  # the previous run's session logs (a node started again adds -1, -2, ...)
        for old in Path(log_dir).glob("*.mcap"):
            if old.name.split("-")[0].removesuffix(".mcap") in ("cloud", "edge", "remote"):
                old.unlink()
    with Processes(out) as procs:
        start_nodes(procs, endpoint, letters, protocols, records, bank=bank, data=data,
                    session=session, plant=plant, deadman_s=deadman_s, scenario=scenario,
                    seed=seed, keep_paths=keep_paths, edge_args=edge_args,
                    remote_args=remote_args, pki=pki, log_dir=log_dir)
        wait_for(lambda: procs.procs["remote"].poll() is not None, timeout, procs,
                 "the Remote to draw every letter", poll=0.2)
        if procs.procs["remote"].returncode != 0:
            raise NodeDied(f"the remote exited with status {procs.procs['remote'].returncode}"
                           f"; its log: {out / 'remote.log'}")
        return read_records(records)
