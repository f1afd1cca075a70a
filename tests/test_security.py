"""Who may move the robot, with real processes: a secure Cloud (the router: mutual TLS, access
control default deny) and Edge from a development PKI, on a free loopback port, and the test's
own Zenoh clients as the intruders. For each attack: the robot did not move (the Edge's own,
signed, state says so) and the refusal is logged with its reason. The same process set serves
every test of the module (the password and bad-bank cases start the few they need).

Marked ``live``, like tests/test_live.py.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("zenoh")
pytest.importorskip("cryptography")

from teleseg.live.run import Processes, free_port, wait_for  # noqa: E402
from teleseg.net import keys  # noqa: E402
from teleseg.net.zenoh_transport import Node, config_from_dict  # noqa: E402
from teleseg.protocols.messages import Message  # noqa: E402
from teleseg.security.envelope import Envelope, Sealer  # noqa: E402
from teleseg.security.pki import init_pki, issue, load_pki  # noqa: E402
from teleseg.security.zenoh_config import client_config  # noqa: E402
from teleseg.sim.clock import WallClock  # noqa: E402

pytestmark = pytest.mark.live
S = "t"


def _bank(path: Path) -> Path:
    from teleseg.cloud.bank import save_bank
    from teleseg.cloud.train import TrainConfig, train_bank
    from teleseg.data.dataset import Dataset
    from teleseg.data.sources import load_dataset

    ds = load_dataset("generated", dt=1 / 60)
    bank = train_bank(Dataset(ds.name, {L: ds[L] for L in "CO"}).split(6)[0],
                      TrainConfig(n_states=6, max_iter=8))
    bank.data["spec"] = "generated"
    save_bank(bank, path)
    return path


class Watcher:
    """The test's client with the Remote's identity: answers the Edge's clock probes (so that
    the Edge runs and publishes its state), records the Edge's signed states and acks."""

    def __init__(self, pki_dir: Path, endpoint: str, session: str, auth: str = "mtls"):
        pki = load_pki(pki_dir, "remote")
        self.env = Envelope(pki)
        self.clock = WallClock(origin=0.0)
        self.node = Node(config_from_dict(client_config(pki, endpoint, auth)), self.clock,
                         "watcher", envelope=self.env)
        self.session = session
        self.states: list[tuple[float, Message]] = []
        self.acked: set[int] = set()
        self._lock = threading.Lock()
        self._n = 0
        self.node.queryable(keys.session_key(session, "clock"), self._clock)
        self.node.subscribe_messages(keys.session_key(session, "state"), self._state)
        self.node.subscribe_messages(keys.session_key(session, "ack"),
                                     lambda m, t: self.acked.update(m.acked))
        self.token = None

    def _clock(self) -> bytes:
        self._n += 1
        return Message("clock", self._n, self.clock.now()).to_bytes()

    def _state(self, msg, t):
        with self._lock:
            self.states.append((t, msg))

    def alive(self, on: bool) -> None:
        """The Remote's liveliness token on or off (the Edge takes a Remote that appears as
        one that may number its letters afresh)."""
        if on and self.token is None:
            self.token = self.node.session.liveliness().declare_token(
                keys.alive(self.session, "remote"))
        elif not on and self.token is not None:
            self.token.undeclare()
            self.token = None

    def sealed_start(self, stroke: int, pos) -> bytes:
        m = Message("start", 0, self.clock.now(), ttl=8.0, session=self.session,
                    position=tuple(map(float, pos)), stroke=stroke)
        key = keys.session_key(self.session, "cmd")
        return self.env.seal(key, m.to_bytes())

    def put_cmd(self, blob: bytes) -> None:
        self.node.put(keys.session_key(self.session, "cmd"), blob)

    def since(self, t0: float) -> list[Message]:
        with self._lock:
            return [m for t, m in self.states if t >= t0]

    def wait(self, pred, timeout=30.0, what="", procs=None):
        def ok():
            with self._lock:
                return bool(self.states) and pred(self.states[-1][1])
        return wait_for(ok, timeout, procs, what, poll=0.01)

    def close(self):
        self.alive(False)
        self.node.close()


def _still(states: list[Message], pos=None) -> None:
    """The robot did not move: at rest, nowhere else than ``pos`` (default: where the first
    of ``states`` was), no stroke begun."""
    assert len(states) >= 10, f"only {len(states)} states: the Edge is not publishing"
    p0 = np.asarray(states[0].position if pos is None else pos)
    for m in states:
        assert np.linalg.norm(np.asarray(m.position) - p0) < 1e-6, m
        assert np.linalg.norm(m.velocity) < 1e-6 and m.phase not in ("homing", "drawing"), m


@pytest.fixture(scope="module")
def secure(tmp_path_factory):
    """PKI (plus an ``intruder`` certificate from the same CA that no policy names, and a
    second, foreign CA), a bank, and a secure Cloud and Edge as processes; the watcher."""
    root = tmp_path_factory.mktemp("secure")
    pki = init_pki(root / "pki")
    issue(pki, "intruder")
    issue(pki, "remote-s1", role="remote", sessions=("s1",))  # a Remote of another session
    other = init_pki(root / "other")
    bank = _bank(root / "bank.tsb")
    endpoint = f"tls/127.0.0.1:{free_port()}"
    procs = Processes(root / "logs")
    watcher = None
    try:
        sec = ["--pki", str(pki)]
        procs.start("cloud", "cloud", "--listen", endpoint, "--bank", str(bank), *sec)
        procs.start("edge", "edge", "--connect", endpoint, "--session", S, "--deadman", "0.5",
                    *sec)
        watcher = Watcher(pki, endpoint, S)
        watcher.wait(lambda m: m.phase == "idle", 60, "the Edge's signed state", procs)
        yield dict(root=root, pki=pki, other=other, bank=bank, endpoint=endpoint,
                   procs=procs, watcher=watcher)
    finally:
        if watcher is not None:
            watcher.close()
        procs.stop_all()
        assert all(p.poll() is not None for p in procs.procs.values())


def _cannot_open(conf: dict, timeout_ms: int = 3000) -> str:
    conf = dict(conf, connect=dict(conf["connect"], timeout_ms=timeout_ms,
                                   exit_on_failure=True))
    with pytest.raises(Exception) as ei:  # zenoh.ZError: Unable to connect to any of [...]
        Node(config_from_dict(conf), WallClock(), "intruder").close()
    return str(ei.value)


def _log_has(procs, node, *needles, timeout=15.0):
    def ok():
        text = procs.log_text(node)
        return all(n.lower() in text.lower() for n in needles)
    try:
        wait_for(ok, timeout, None, f"{needles} in the {node}'s log", poll=0.05)
    except TimeoutError:
        raise AssertionError(f"{needles} not in the {node}'s log:\n"
                             f"{procs.log_text(node)[-3000:]}") from None


# ------------------------------------------------------------------------------------------
def test_a_client_without_a_certificate_is_refused_by_the_router(secure):
    w, procs = secure["watcher"], secure["procs"]
    t0 = w.clock.now()
    conf = client_config(load_pki(secure["pki"], "remote"), secure["endpoint"], retry=False)
    tls = conf["transport"]["link"]["tls"]
    for k in ("connect_certificate", "connect_private_key"):
        del tls[k]
    tls["enable_mtls"] = False
    print("client without a certificate:", _cannot_open(conf)[:200])
    _log_has(procs, "cloud", "no certificates")
    _still(w.since(t0))


def test_a_certificate_from_another_ca_is_refused(secure):
    w, procs = secure["watcher"], secure["procs"]
    t0 = w.clock.now()
    pki = load_pki(secure["other"], "remote")
    conf = client_config(pki, secure["endpoint"], retry=False)
    # it trusts the real CA (so that only its own certificate is the fault)
    conf["transport"]["link"]["tls"]["root_ca_certificate"] = str(Path(secure["pki"]) /
                                                                 "ca.crt")
    print("certificate from another CA:", _cannot_open(conf)[:200])
    _log_has(procs, "cloud", "invalid peer certificate")
    _still(w.since(t0))


def _client(secure, name):
    """A client node of the deployment with ``name``'s certificate and signing key (what the
    router lets it do is the policy's business)."""
    pki = load_pki(secure["pki"], name)
    return Node(config_from_dict(client_config(pki, secure["endpoint"], retry=False)),
                WallClock(origin=0.0), name, envelope=Envelope(pki))

def test_a_valid_certificate_without_a_policy_moves_nothing(secure):
    """The intruder's certificate is from the deployment's CA, so its link opens; no policy
    names it, so the router drops everything it sends (silently: the Edge never sees it, nor
    acknowledges it); the router logs that it matched no subject."""
    w, procs = secure["watcher"], secure["procs"]
    t0 = w.clock.now()
    pki = load_pki(secure["pki"], "intruder")
    intr = _client(secure, "intruder")
    try:
        key = keys.session_key(S, "cmd")
        start = Message("start", 1, w.clock.now(), ttl=8.0, session=S, position=(5.0, 5.0),
                        stroke=1)
        intr.put(key, intr.envelope.seal(key, start.to_bytes()))  # signed with its own key
        intr.put(key, start.to_bytes())  # and unsigned
        forged = dataclasses.replace(start, seq=2)
        intr.put(key, Sealer(pki).seal(key, forged.to_bytes()))
        time.sleep(1.5)
    finally:
        intr.close()
    _log_has(procs, "cloud", "did not match any configured ACL subject")
    assert "refused a payload" not in procs.log_text("edge")  # it never got there
    _still(w.since(t0))


def test_a_remote_of_another_session_cannot_command_this_one(secure):
    """``remote-s1`` is a Remote, but of session s1 only: its commands on session t's key are
    dropped by the router (the Edge never sees them)."""
    w, procs = secure["watcher"], secure["procs"]
    t0 = w.clock.now()
    other = _client(secure, "remote-s1")
    try:
        send = other.sender(keys.session_key(S, "cmd"))
        for i in range(3):
            send(Message("start", i + 1, w.clock.now(), ttl=8.0, session=S,
                         position=(5.0, -5.0), stroke=20 + i))
            time.sleep(0.3)
    finally:
        other.close()
    time.sleep(0.5)
    assert "remote-s1" not in procs.log_text("edge")  # dropped before the Edge
    _still(w.since(t0))


def test_a_replayed_command_is_refused_and_the_robot_stays(secure):
    """A captured ``start`` (it moved the robot once) re-sent after the Remote came back on
    the session (which lets it number its letters afresh): without replay protection the
    Edge would home the robot there again; it refuses it as replayed, and the robot stays.
    A fresh command of a restarted Remote (a newer epoch) is taken: the Edge was listening."""
    w, procs = secure["watcher"], secure["procs"]
    A, B = (4.0, 3.0), (-3.0, 2.0)
    w.alive(True)
    captured = w.sealed_start(1, A)
    w.put_cmd(captured)
    w.wait(lambda m: m.stroke == 1 and m.phase == "ready", 30, "ready at A", procs)
    w.put_cmd(w.sealed_start(2, B))
    w.wait(lambda m: m.stroke == 2 and m.phase == "ready", 30, "ready at B", procs)
    w.alive(False)  # the Remote goes (the Edge stops the letter) and comes back
    w.wait(lambda m: m.phase == "stopped", 10, "stopped", procs)
    time.sleep(0.3)
    w.alive(True)
    time.sleep(0.3)
    t0 = w.clock.now()
    w.put_cmd(captured)  # the replay
    _log_has(procs, "edge", "refused a payload on teleseg/t/cmd: replayed")
    time.sleep(1.5)
    after = w.since(t0)
    _still(after)
    assert np.allclose(after[0].position, B, atol=0.05)
    # a restarted Remote's own start (a newer epoch) moves it: the refusal was the replay's
    w.env.sealer = Sealer(load_pki(secure["pki"], "remote"))
    w.put_cmd(w.sealed_start(1, A))
    w.wait(lambda m: m.stroke == 1 and m.phase == "ready", 30, "ready at A again", procs)
    assert np.allclose(w.since(t0)[-1].position, A, atol=0.05)
    w.alive(False)
    w.wait(lambda m: m.phase == "stopped", 10, "stopped", procs)


def test_only_the_cloud_may_serve_a_bank(secure):
    """An Edge's and the intruder's valid certificates: a bank queryable they declare is
    dropped by the router (nobody's query reaches it); the Cloud's identity may serve one."""
    w = secure["watcher"]
    got = {}
    for name in ("edge", "intruder", "cloud"):
        pki = load_pki(secure["pki"], name)
        n = Node(config_from_dict(client_config(pki, secure["endpoint"], retry=False)),
                 WallClock(), name)
        try:
            key = keys.bank(f"{abs(hash(name)) % 16:x}" * 64)
            n.queryable(key, lambda: b"a bank of mine")
            time.sleep(0.5)
            got[name] = w.node.get(key, timeout=2.0)
        finally:
            n.close()
    print(got)
    assert got == {"edge": [], "intruder": [], "cloud": [b"a bank of mine"]}


def test_a_stale_start_is_refused(secure):
    """A start older than its time-to-live (what a replay after an Edge restart would be:
    the Edge no longer knows the sequence numbers it saw) does not move the robot."""
    w, procs = secure["watcher"], secure["procs"]
    w.alive(True)
    t0 = w.clock.now()
    m = Message("start", 0, w.clock.now() - 10.0, ttl=2.5, session=S, position=(2.0, 2.0),
                stroke=7)
    w.put_cmd(w.env.seal(keys.session_key(S, "cmd"), m.to_bytes()))
    time.sleep(1.5)
    _still(w.since(t0))
    _log_has(procs, "edge", "refused stroke 7: its start is stale")
    w.alive(False)


def test_a_bank_with_a_bad_signature_is_refused_and_the_edge_never_runs(secure, tmp_path):
    """Someone with the Cloud's credentials (or a compromised router) serves a bank of its
    own, signed by a key that is not the pinned one: the Edge refuses it, says why, and exits
    without ever running the robot."""
    from teleseg.cloud.bank import load_bank
    from teleseg.security.banksig import load_private, sign_bank

    procs = secure["procs"]
    bank = load_bank(secure["bank"])
    bank.data["spec"] = "evil"  # another bank: another hash
    blob = bank.to_bytes()
    sha = bank.content_hash
    bad = sign_bank(blob, load_private(Path(secure["other"]) / "bank.key"))
    pki = load_pki(secure["pki"], "cloud")
    evil = Node(config_from_dict(client_config(pki, secure["endpoint"], retry=False)),
                WallClock(), "evil")
    try:
        evil.queryable(keys.bank(sha), lambda: blob)
        evil.queryable(keys.bank_sig(sha), lambda: bad)
        states = []
        w = secure["watcher"]
        w.node.subscribe_messages(keys.session_key("b", "state"), lambda m, t: states.append(m))
        p = procs.start("edge-b", "edge", "--connect", secure["endpoint"], "--session", "b",
                        "--bank-hash", sha, "--pki", str(secure["pki"]))
        wait_for(lambda: p.poll() is not None, 60, None, "the Edge to refuse the bank")
        # the same check wherever a secure node fetches a bank (the console's bank switch
        # too): fetch_bank takes the node's pinned-key check by default
        from teleseg.cloud.bank import BankError
        from teleseg.live.cloud import fetch_bank, serve_bank
        from teleseg.security.banksig import load_public, verify_bank

        pub = load_public(Path(secure["pki"]) / "bank.pub")
        w.node.bank_verify = lambda b, rec: verify_bank(b, rec, pub)
        with pytest.raises(BankError, match="refused"):
            fetch_bank(w.node, sha, timeout=3.0)
        # a bank served by a node with the Cloud's key (a retrained one) is signed and taken
        good = load_bank(secure["bank"])
        good.data["spec"] = "retrained"
        evil.bank_signer = lambda b: sign_bank(b, load_private(Path(secure["pki"]) /
                                                               "bank.key"))
        assert fetch_bank(w.node, serve_bank(evil, good), timeout=10.0).content_hash == \
            good.content_hash
    finally:
        evil.close()
    log = procs.log_text("edge-b")
    print(log[-600:])
    assert p.returncode == 2
    assert "refused a bank: bad signature" in log and "not signed by the pinned key" in log
    assert states == []  # it never ran the robot


def test_a_wrong_password_is_refused(tmp_path, secure):
    """User/password authentication over TLS (for clients without certificates): the router
    in that mode, an Edge and the watcher with their passwords; a client with a wrong one
    cannot open a session, the router logs why, the robot did not move."""
    pki = secure["pki"]
    endpoint = f"tls/127.0.0.1:{free_port()}"
    sec = ["--pki", str(pki), "--auth", "password"]
    w = None
    with Processes(tmp_path) as procs:
        procs.start("cloud", "cloud", "--listen", endpoint, "--bank", str(secure["bank"]),
                    *sec)
        procs.start("edge", "edge", "--connect", endpoint, "--session", "p", *sec)
        try:
            w = Watcher(pki, endpoint, "p", auth="password")
            w.wait(lambda m: m.phase == "idle", 60, "the Edge's state", procs)
            t0 = w.clock.now()
            conf = client_config(load_pki(pki, "remote"), endpoint, "password", retry=False,
                                 password="not-the-password")
            print("wrong password:", _cannot_open(conf)[:200])
            _log_has(procs, "cloud", "password")
            time.sleep(0.5)
            _still(w.since(t0))
        finally:
            if w is not None:
                w.close()
