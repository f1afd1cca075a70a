"""End-to-end tests of the live system: Cloud, Edge and Remote as real processes over a real
Zenoh router (in the Cloud's process, on a free loopback port), killed in every case.

Marked ``live`` (``pytest -m live`` selects them; ``make test`` runs them). The machine is
shared: assertions are bounds with margin, never tight timings; each test states the bound it
checks and prints what it measured.
"""

from __future__ import annotations

import itertools
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("zenoh")

from teleseg.live.run import (  # noqa: E402
    Processes,
    cloud_args,
    free_port,
    read_records,
    start_nodes,
    wait_for,
)
from teleseg.net import keys  # noqa: E402
from teleseg.net.zenoh_transport import Node, make_config  # noqa: E402
from teleseg.protocols.messages import SCHEMA_VERSION, Message  # noqa: E402
from teleseg.sim.clock import WallClock  # noqa: E402

pytestmark = pytest.mark.live
_SESSIONS = itertools.count(1)  # every test's nodes on a session of their own


@pytest.fixture(scope="module")
def bank_file(live_bank_file):
    """A bank of five generated letters at 60 Hz, trained on 8 demonstrations each (one for
    every live test file: tests/conftest.py)."""
    return live_bank_file


@pytest.fixture(scope="module")
def router(tmp_path_factory, bank_file):
    """One Cloud process (the router, serving the bank) for the module's tests; every test's
    Edge and Remote use a session of their own on it. Stopped at the end, also on failure."""
    procs = Processes(tmp_path_factory.mktemp("router"))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    try:
        procs.start("cloud", *cloud_args(endpoint, str(bank_file)))
        wait_for(lambda: "cloud: serving bank" in procs.log_text("cloud"), 60, procs,
                 "the Cloud")
        yield endpoint, procs
    finally:
        procs.stop_all()
        assert all(p.poll() is not None for p in procs.procs.values())


class Cluster:
    """The processes of one test and a Zenoh client of the test's own (``probe``): Edge and
    Remote on the module's router, or, ``router=None``, a Cloud of the test's own too."""

    def __init__(self, tmp: Path, bank: Path, router=None):
        self.out = tmp
        self.bank = bank
        self.session = f"t{next(_SESSIONS)}"
        self.shared = router is not None
        self.endpoint = router[0] if router else f"tcp/127.0.0.1:{free_port()}"
        self._router = router[1] if router else None
        self.procs = Processes(tmp)
        self.records = tmp / "sessions.json"
        self.probe = None
        self.states: list[tuple[float, Message]] = []
        self.reports: dict[int, dict] = {}
        self.acked: set[int] = set()
        self._lock = threading.Lock()

    def key(self, stream: str) -> str:
        return keys.session_key(self.session, stream)

    def start(self, letters=("C",), protocols=("direct",), **kw):
        start_nodes(self.procs, self.endpoint, letters, protocols, self.records,
                    bank=str(self.bank), session=self.session, cloud=not self.shared, **kw)

    def connect(self):
        """The test's own client: sees the robot's state, the acks and the reports."""
        self.probe = Node(make_config("client", self.endpoint), WallClock(origin=0.0), "test")
        self.probe.subscribe_messages(self.key("state"), self._state)
        self.probe.subscribe_messages(self.key("ack"), self._ack)
        self.probe.subscribe_json(self.key("report"), self._report, 1 << 24)
        return self.probe

    def _state(self, msg, t):
        with self._lock:
            self.states.append((t, msg))

    def _ack(self, msg, t):
        self.acked.update(msg.acked)

    def _report(self, rec, t):
        self.reports[rec["stroke"]] = rec

    def latest(self):
        with self._lock:
            return self.states[-1] if self.states else (None, None)

    def check(self):
        """NodeDied if a node of this test, or the shared router, has exited."""
        self.procs.check()
        if self._router is not None:
            self._router.check()

    def wait_phase(self, phase, timeout=60.0, stroke=None):
        def ok():
            self.check()
            _, m = self.latest()
            return m is not None and m.phase == phase and (stroke is None or m.stroke == stroke)
        return wait_for(ok, timeout, None, f"the Edge's phase {phase}", poll=0.01)

    def wait_remote(self, timeout=120.0):
        wait_for(lambda: self.procs.procs["remote"].poll() is not None, timeout, None,
                 "the Remote to finish", poll=0.05)
        assert self.procs.procs["remote"].returncode == 0, self.procs.log_text("remote")[-3000:]
        return read_records(self.records)

    def close(self):
        if self.probe is not None:
            self.probe.close()
        self.procs.stop_all()


def _cluster(tmp_path, bank_file, router):
    c = Cluster(tmp_path, bank_file, router)
    try:
        yield c
    finally:
        c.close()
        for p in c.procs.procs.values():
            assert p.poll() is not None  # every process we started is gone


@pytest.fixture
def cluster(tmp_path, bank_file, router):
    """Edge and Remote of the test's own on the module's router."""
    yield from _cluster(tmp_path, bank_file, router)


@pytest.fixture
def own_cluster(tmp_path, bank_file):
    """Cloud (router), Edge and Remote of the test's own (a test that kills the router)."""
    yield from _cluster(tmp_path, bank_file, None)


def _speed(m):
    return float(np.linalg.norm(m.velocity))


def _check_limits(report):
    """The robot's trace in a report stayed inside the plant's limits."""
    tr = report["trace"]
    v = np.linalg.norm(np.array(tr["vel"]), axis=-1)
    a = np.linalg.norm(np.array(tr["acc"]), axis=-1)
    lim = report["limits"]
    assert v.max() <= lim["v_max"] * (1 + 1e-6) and a.max() <= lim["a_max"] * (1 + 1e-6)
    p = np.array(tr["pos"])
    (xlo, xhi), (ylo, yhi) = lim["workspace"]
    assert np.all((p[:, 0] >= xlo) & (p[:, 0] <= xhi) & (p[:, 1] >= ylo) & (p[:, 1] <= yhi))


# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("skew", [5.0, -5.0])
def test_clock_skew_of_the_edge_is_estimated_and_corrected(cluster, skew):
    """The Edge's clock is 5 s ahead, or 5 s behind: every command the Remote sends is
    executed (none looks stale), a command 3 s old (ttl 2.5 s) injected mid-letter is not, and
    each measured one-way delay is within the offset estimate's reported error of the true
    one (both processes read the machine's monotonic clock; the skew is injected)."""
    cluster.start(("C",), ("II",), edge_args=("--clock-offset", str(skew)), deadman_s=0.5)
    probe = cluster.connect()
    cluster.wait_phase("drawing", stroke=1)
    send = probe.sender(cluster.key("cmd"))
    stale = Message("letter", 10**6, time.monotonic() - 3.0, ttl=2.5, session=cluster.session,
                    t_op=time.monotonic() - 3.0, letter="O", entries=(0.0,), speedup=2.0,
                    stroke=1)
    send(stale)
    recs = cluster.wait_remote()
    assert len(recs) == 1 and recs[0]["how"] == "done", recs
    r = recs[0]
    assert r["unacked"] == 0  # every fresh command and end was accepted
    assert r["dropped"]["expired"] == 1  # the stale one, and only it
    assert stale.seq not in cluster.acked
    assert r["executed_letter"] != "O"
    est = np.array([[m[2], m[3], m[4], m[5]] for m in r["received"]])
    send_t, recv_local, offset, err = est.T
    measured = recv_local + offset - send_t
    true = (recv_local - skew) - send_t
    print(f"skew {skew:+g} s: offset estimate {r['clock_offset_s']:+.6f} s, error "
          f"{1e3 * r['clock_error_s']:.3f} ms; worst |measured - true| "
          f"{1e3 * np.abs(measured - true).max():.3f} ms")
    assert np.all(np.abs(measured - true) <= err + 1e-6)
    assert abs(r["clock_offset_s"] + skew) <= r["clock_error_s"] + 1e-6
    assert r["clock_error_s"] < 0.05


def test_kill_9_of_the_remote_mid_letter_stops_the_robot_within_limits(cluster):
    """The Remote dies mid-letter (SIGKILL): its liveliness token goes, the Edge brakes, and
    the robot is at rest within a bound, inside its limits. (The deadman is set long, so what
    stops the robot here is the token.)"""
    cluster.start(("C",), ("direct",), deadman_s=5.0)
    cluster.connect()
    cluster.wait_phase("drawing", stroke=1)
    wait_for(lambda: _speed(cluster.latest()[1]) > 5.0, 10, cluster.procs, "the pen moving",
             poll=0.005)
    t_kill = time.monotonic()
    cluster.procs.kill("remote")

    def at_rest():
        t, m = cluster.latest()
        return m.phase == "stopped" or (t > t_kill and _speed(m) < 0.05 and m.phase != "drawing")
    wait_for(at_rest, 5.0, None, "the robot to stop", poll=0.005)
    t_rest = next(t for t, m in cluster.states if t > t_kill and _speed(m) < 0.05)
    print(f"SIGKILL of the Remote -> robot at rest (< 0.05 cm/s): {t_rest - t_kill:.3f} s")
    assert t_rest - t_kill < 1.5
    rep = wait_for(lambda: cluster.reports.get(1), 5.0, None, "the stroke's report")
    assert rep["how"] == "stopped" and "liveliness" in rep["why"]
    _check_limits(rep)
    # a Remote started again numbers its letters from 1: the Edge takes them
    cluster.records.unlink(missing_ok=True)
    start_nodes(cluster.procs, cluster.endpoint, ("O",), ("direct",), cluster.records,
                session=cluster.session, cloud=False, edge=False)
    recs = cluster.wait_remote()
    assert [(r["stroke"], r["how"]) for r in recs] == [(1, "done")]


def test_a_hung_remote_trips_the_deadman_and_its_backlog_is_not_followed(cluster):
    """SIGSTOP of the Remote: no token goes (only a lease expiry would tell), the sample
    stream stops, the deadman (0.1 s) brakes the robot; on SIGCONT the backlog of samples
    arrives late, in a burst, and the Edge does not jump to it."""
    cluster.start(("C",), ("direct",), deadman_s=0.1)
    cluster.connect()
    cluster.wait_phase("drawing", stroke=1)
    wait_for(lambda: _speed(cluster.latest()[1]) > 5.0, 10, cluster.procs, "the pen moving",
             poll=0.005)
    os.killpg(cluster.procs.procs["remote"].pid, signal.SIGSTOP)
    t_stop = time.monotonic()
    try:
        wait_for(lambda: cluster.latest()[1].phase == "stopped", 5.0, None, "the brake",
                 poll=0.005)
        print(f"SIGSTOP -> Edge stopped: {time.monotonic() - t_stop:.3f} s")
    finally:
        os.killpg(cluster.procs.procs["remote"].pid, signal.SIGCONT)
    rep = wait_for(lambda: cluster.reports.get(1), 10.0, None, "the stroke's report")
    assert "deadman" in rep["why"]
    _check_limits(rep)
    pos = np.array(rep["trace"]["pos"])
    assert np.linalg.norm(np.diff(pos, axis=0), axis=-1).max() < rep["limits"]["v_max"] / 250


def test_edge_killed_and_restarted_comes_back_idle_and_takes_the_next_letter(cluster):
    cluster.start(("C", "O"), ("direct",), deadman_s=0.5)
    cluster.connect()
    cluster.wait_phase("drawing", stroke=1)
    cluster.procs.kill("edge")
    cluster.states.clear()
    cluster.procs.start("edge", "edge", "--connect", cluster.endpoint, "--session", cluster.session,
                        "--deadman", "0.5")
    t, m = wait_for(lambda: cluster.states and cluster.states[0], 30, cluster.procs,
                    "the new Edge's state")
    # it comes back idle: nothing of the letter it was drawing, at most the next one's start
    assert (m.phase, m.stroke) in (("idle", None), ("homing", 2)), m
    recs = cluster.wait_remote()
    assert all(m.stroke in (None, 2) for _, m in cluster.states)
    print([(r["stroke"], r["letter"], r["how"]) for r in recs])
    assert recs[0]["how"] == "the Edge was lost"
    assert recs[-1]["how"] == "done" and recs[-1]["letter"] == "O"
    assert recs[-1]["limit_violations"] == 0


def test_the_router_restarts_mid_session_and_the_nodes_reconnect(own_cluster):
    """The Cloud (and with it the router) is killed mid-letter and started again on the same
    port: the Edge brakes, the nodes reconnect by themselves, the next letter is drawn."""
    cluster = own_cluster
    cluster.start(("C", "O"), ("direct",), deadman_s=0.3)
    cluster.connect()
    cluster.wait_phase("drawing", stroke=1)
    cluster.procs.kill("cloud")
    time.sleep(0.3)
    seen = len(cluster.procs.log_text("cloud"))
    cluster.procs.start("cloud", *cloud_args(cluster.endpoint, str(cluster.bank)))
    t_restart = time.monotonic()
    wait_for(lambda: "cloud: serving bank" in cluster.procs.log_text("cloud")[seen:], 30,
             None, "the Cloud back", poll=0.01)
    t_up = time.monotonic()
    n0 = len(cluster.states)
    wait_for(lambda: len(cluster.states) > n0 + 3, 30, None, "the Edge's state again",
             poll=0.01)
    t_back = time.monotonic()
    print(f"router restart: Cloud serving {t_up - t_restart:.2f} s after its start; the "
          f"Edge's state flowing again {t_back - t_up:.2f} s after that")
    recs = cluster.wait_remote(180)
    print([(r["stroke"], r["letter"], r["how"], r.get("why")) for r in recs])
    assert recs[-1]["how"] == "done" and recs[-1]["letter"] == "O"
    assert all(r.get("limit_violations", 0) == 0 for r in recs)


def test_bad_input_on_the_wire_is_refused_and_the_nodes_keep_running(cluster):
    """Not JSON, the wrong schema version, too large: refused with a logged reason, on the
    Edge's command key and the Remote's state key, while a letter is drawn to the end."""
    cluster.start(("C",), ("direct",), deadman_s=0.5)
    probe = cluster.connect()
    cluster.wait_phase("drawing", stroke=1)
    good = Message("beat", 1, 0.0, session=cluster.session, stroke=1).to_bytes()
    ours = f'"version":{SCHEMA_VERSION}'.encode()
    assert ours in good
    bad = [b"\xff not json", good.replace(ours, b'"version":999'),
           b'{"kind": "beat", "seq": 1, "send_time": 0, ' + b' ' * 70000 + b'"version": 2}']
    for key in (cluster.key("cmd"), cluster.key("state")):
        for blob in bad:
            probe.put(key, blob)
    recs = cluster.wait_remote()
    assert recs[0]["how"] == "done" and recs[0]["limit_violations"] == 0
    for node in ("edge", "remote"):
        log = cluster.procs.log_text(node)
        assert "refused a payload" in log and "not a JSON message" in log, node
        assert "schema version 999" in log and "too large" in log, node


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                status = (d / "status").read_text()
            except OSError:
                continue
            ppid = next((int(line.split()[1]) for line in status.splitlines()
                         if line.startswith("PPid:")), None)
            if ppid == pid:
                out.append(int(d.name))
    return out


def _gone(pid: int) -> bool:
    try:
        state = next(line for line in Path(f"/proc/{pid}/status").read_text().splitlines()
                     if line.startswith("State:"))
    except (OSError, StopIteration):
        return True
    return " Z " in state  # a zombie is dead, waiting to be reaped


@pytest.mark.parametrize("how", ["ctrl-c", "ctrl-c, ignored by its parent", "sigterm",
                                 "crash"])
def test_teleseg_live_stops_every_process_it_started(tmp_path, bank_file, how):
    """``teleseg live`` on Ctrl-C (SIGINT: also when it was started with SIGINT ignored, as a
    background job of a script is), on SIGTERM, and when one of its nodes dies (SIGKILL of
    the Edge): it exits, and none of the processes it started is left."""
    import subprocess
    import sys

    def ignore_sigint():
        signal.signal(signal.SIGINT, signal.SIG_IGN)

    # more letters than the run lives: on a loaded machine two letters were over before the
    # signal came (it exited 0)
    live = subprocess.Popen([sys.executable, "-m", "teleseg.cli.main", "live", "--bank",
                             str(bank_file), "--letters", "C", "O", "L", "S", "B", "C", "O",
                             "--protocols", "direct",
                             "--scenario", "none", "--out", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True,
                            preexec_fn=ignore_sigint if "ignored" in how else None)
    try:
        kids = wait_for(lambda: len(_children(live.pid)) == 3 and _children(live.pid), 60,
                        None, "three node processes")
        time.sleep(1.0)
        if how.startswith("ctrl-c"):
            live.send_signal(signal.SIGINT)
            expect = 130
        elif how == "sigterm":
            live.send_signal(signal.SIGTERM)
            expect = 130
        else:
            edge = next(k for k in kids if "edge" in Path(f"/proc/{k}/cmdline").read_text())
            os.kill(edge, signal.SIGKILL)
            expect = 1
        try:
            out, _ = live.communicate(timeout=30)
        except subprocess.TimeoutExpired:  # say where it hangs: every thread's stack
            os.kill(live.pid, signal.SIGUSR1)  # (teleseg.cli.main), and the nodes' logs
            time.sleep(2.0)
            os.killpg(live.pid, signal.SIGKILL)
            out, _ = live.communicate(timeout=10)
            logs = "".join(f"\n--- {f.name}\n" + f.read_text(errors="replace")[-1500:]
                           for f in sorted(tmp_path.glob("*.log")))
            pytest.fail(f"teleseg live did not exit 30 s after {how}; its output and "
                        f"stacks:\n{out.decode(errors='replace')[-6000:]}{logs}")
        print(out.decode()[-600:])
        assert live.returncode == expect
        assert all(_gone(k) for k in kids)
        if how == "crash":
            assert b"the edge exited" in out
    finally:
        if live.poll() is None:
            os.killpg(live.pid, signal.SIGKILL)
            live.wait()


def test_teleseg_live_prints_the_table_and_agrees_with_the_simulator(tmp_path, bank_file,
                                                                    capsys):
    """``teleseg live`` over dallas-tokyo, two protocols: the table measured on the wall
    clock, within limits; and the same sessions simulated (same letter, seed, deadman): the
    completion lags close, the link model's delays reproduced."""
    from teleseg.cli.main import main
    from teleseg.cloud.bank import load_bank
    from teleseg.live.agreement import compare, summarize

    rc = main(["live", "--bank", str(bank_file), "--letters", "C", "--protocols", "direct,II",
               "--scenario", "dallas-tokyo", "--seed", "3", "--out", str(tmp_path),
               # a loaded machine stalls the Remote for 0.1 s at times and the deadman
               # stopped the letter: this test is about agreement (the simulated twin gets
               # the same deadman), the deadman has its own tests
               "--deadman", "0.5"])
    out = capsys.readouterr().out
    print(out)
    assert rc == 0
    rows = [line for line in out.splitlines() if line.startswith("| C |")]
    assert [r.split("|")[2].strip() for r in rows] == ["direct", "II"]
    assert all(r.rstrip(" |").endswith("0") for r in rows)  # no limit violation
    assert "deadlines missed" in out and "synthesis, protocol II" in out
    assert "safety filter: changed the Edge's command at" in out
    recs = read_records(tmp_path / "sessions.json")
    assert [r["how"] for r in recs] == ["done", "done"]
    pairs = compare(load_bank(bank_file), recs, "dallas-tokyo", 3, "integrator", 0.5)
    lag = summarize(pairs)
    print("completion lag live - sim:", lag, "hidden:", summarize(pairs, "hidden_latency_s"))
    # the goal is 20 ms at the median, and 60 ms is checked. What a loaded machine does to the
    # live run it measures itself, and that is added to the bound, nothing else: the time its
    # Edge's control loop lost (missed deadlines: a skipped tick is a plant step not taken)
    # and the transport's own hop (the simulator has none; a Remote whose samples go out
    # late shows here too, since a sample is stamped with the time it was due)
    stalls = [r["missed_deadlines"] * r["control_dt"] + r["hop_delay_ms_median"] / 1e3
              for r in recs]
    bound = 0.06 + float(np.median(stalls))
    print(f"measured stalls per session {np.round(stalls, 4).tolist()} s; load "
          f"{os.getloadavg()[0]:.1f}; bound on the median |live - sim| {bound:.3f} s")
    assert lag["n"] == 2 and lag["median_abs"] < bound
    for r in pairs:  # the link model's delay is reproduced: 71.5 +- 2 ms one way
        assert abs(r["mean_delay_s"] - r["sim_mean_delay_s"]) < 0.01
