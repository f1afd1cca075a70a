"""The Toxiproxy client and process manager against a real toxiproxy server (skipped, saying
why, when .ci/install-toxiproxy could not build one) and a TCP echo server of the test's own."""

from __future__ import annotations

import socket
import threading
import time

import pytest

from teleseg.net.toxiproxy import (
    ToxiproxyError,
    ToxiproxyServer,
    _thread_states,
    find_server,
    free_port,
    toxic_attributes,
)

needs_toxiproxy = pytest.mark.skipif(
    find_server() is None,
    reason="no toxiproxy server (.ci/install-toxiproxy builds it where Go is installed)")


def test_toxic_attributes_are_integers():
    assert toxic_attributes({"latency": 200.0, "jitter": 50}) == {"latency": 200, "jitter": 50}
    assert type(toxic_attributes({"rate": 8.0})["rate"]) is int
    for bad in ({"latency": 0.5}, {"timeout": True}, {"rate": "8"}):
        with pytest.raises(ValueError, match="integers"):
            toxic_attributes(bad)


class Echo:
    """A TCP echo server on a free loopback port (one thread per connection)."""

    def __init__(self):
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self._stop = False
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        while not self._stop:
            try:
                c, _ = self.sock.accept()
            except OSError:
                return
            threading.Thread(target=self._echo, args=(c,), daemon=True).start()

    @staticmethod
    def _echo(c):
        with c:
            while True:
                try:
                    b = c.recv(4096)
                except OSError:
                    return
                if not b:
                    return
                c.sendall(b)

    def close(self):
        self._stop = True
        self.sock.close()


def _roundtrip(conn, payload=b"x" * 16, timeout=2.0) -> float:
    conn.settimeout(timeout)
    t = time.monotonic()
    conn.sendall(payload)
    got = b""
    while len(got) < len(payload):
        b = conn.recv(4096)
        if not b:
            raise ConnectionError("closed")
        got += b
    return time.monotonic() - t


@needs_toxiproxy
def test_pause_returns_only_once_every_thread_is_stopped():
    """kill(SIGSTOP) returns before the signal has stopped the proxy's threads: one still
    running could forward bytes sent just after pause() (a CI run failed so). pause() waits
    for every thread to stop; resume() for none to be."""
    with ToxiproxyServer() as srv:
        for _ in range(40):
            srv.pause()
            assert set(_thread_states(srv.proc.pid)) == {"T"}
            srv.resume()
            assert "T" not in _thread_states(srv.proc.pid)


@needs_toxiproxy
def test_proxy_faults_on_a_real_tcp_link(tmp_path):
    """Through the proxy: bytes pass; a latency toxic delays them; a timeout-0 toxic black-holes
    them; SIGSTOP holds the backlog that SIGCONT delivers; disabling closes the connection.
    The server is gone afterwards."""
    echo = Echo()
    srv = ToxiproxyServer(log=tmp_path / "toxiproxy.log")
    try:
        with srv:
            assert srv.api.version()  # ("git": go install does not stamp a version)
            port = free_port()
            px = srv.api.create("echo", f"127.0.0.1:{port}", f"127.0.0.1:{echo.port}")
            c = socket.create_connection(("127.0.0.1", port), timeout=2)
            base = _roundtrip(c)
            px.add_toxic("latency", "downstream", latency=150.0, jitter=0)
            slow = _roundtrip(c)
            px.remove_toxic("latency_downstream")
            print(f"round trip {1e3 * base:.1f} ms, with a 150 ms latency toxic "
                  f"{1e3 * slow:.1f} ms")
            assert base < 0.1 and 0.14 < slow < 1.0
            px.add_toxic("timeout", "upstream", timeout=0)
            with pytest.raises(TimeoutError):
                _roundtrip(c, timeout=0.5)
            c.close()
            px.clear()
            c = socket.create_connection(("127.0.0.1", port), timeout=2)
            _roundtrip(c)
            srv.pause()
            c.sendall(b"y" * 8)
            c.settimeout(0.4)
            with pytest.raises(TimeoutError):
                c.recv(8)
            srv.resume()
            c.settimeout(2)
            assert c.recv(8) == b"y" * 8  # the backlog, late
            px.disable()
            c.settimeout(2)
            assert c.recv(8) == b""  # closed by the proxy
            c.close()
            with pytest.raises(ToxiproxyError, match="HTTP 4"):  # why the client sends ints
                srv.api.request("POST", "/proxies/echo/toxics", {
                    "type": "latency", "stream": "upstream", "attributes": {"latency": 200.0}})
    finally:
        echo.close()
        srv.stop()
    assert srv.proc.poll() is not None
