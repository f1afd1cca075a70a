"""fetch_2dletters against a real HTTP server on 127.0.0.1 serving copies of the shared files."""

from __future__ import annotations

import functools
import hashlib
import http.server
import os
import re
import shutil
import threading
from pathlib import Path

import pytest

from teleseg.data import fetch
from teleseg.data.dataset import DataError
from teleseg.data.fetch import (
    SHA256,
    FetchError,
    default_cache_dir,
    fetch_2dletters,
    verify_2dletters,
)

REPO_ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("TELESEG_DATA") or REPO_ROOT.parent / "shared" / "data" / "2Dletters")
ALL = sorted(SHA256)

needs_data = pytest.mark.skipif(not all((DATA / n).is_file() for n in ALL),
                                reason=f"2Dletters files not found at {DATA}")


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


class _Handler(http.server.SimpleHTTPRequestHandler):
    requests: list[str]

    def do_GET(self):  # noqa: N802 (http.server API)
        self.requests.append(self.path)
        super().do_GET()

    def log_message(self, *args):  # keep test output quiet
        pass


class Server:
    def __init__(self, root: Path):
        self.root = root
        self.requests: list[str] = []
        handler = type("H", (_Handler,), {"requests": self.requests})
        self.httpd = http.server.ThreadingHTTPServer(
            ("127.0.0.1", 0), functools.partial(handler, directory=str(root)))
        self.thread = threading.Thread(target=self.httpd.serve_forever,
                                       kwargs={"poll_interval": 0.05}, daemon=True)
        self.thread.start()
        host, port = self.httpd.server_address[:2]
        self.url = f"http://{host}:{port}/2Dletters"

    def close(self):
        self.httpd.shutdown()
        self.httpd.server_close()
        self.thread.join(5)


@pytest.fixture
def server(tmp_path_factory):
    served = tmp_path_factory.mktemp("served") / "2Dletters"
    served.mkdir(parents=True)
    for n in ALL:
        if (DATA / n).is_file():
            shutil.copyfile(DATA / n, served / n)
    s = Server(served.parent)
    s.files = served
    yield s
    s.close()


def test_sha256_table_complete():
    assert sorted(SHA256) == [f"{c}.mat" for c in "ABCDEFGHIJKLMNOPQRSTUVWXYZ"]
    assert all(re.fullmatch("[0-9a-f]{64}", h) for h in SHA256.values())
    assert fetch.DEFAULT_BASE_URL == ("https://raw.githubusercontent.com/itohdak/pbdlib-python/"
                                      "d2462848daa6c70e2d07d6e2c292b803b8113cf0/"
                                      "pbdlib/data/2Dletters")
    assert issubclass(FetchError, DataError)


@needs_data
def test_shared_files_match_pins():
    assert verify_2dletters(DATA) == {n: "ok" for n in ALL}


def test_default_cache_dir(monkeypatch, tmp_path):
    monkeypatch.setenv("TELESEG_CACHE", str(tmp_path / "c"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "x"))
    assert default_cache_dir() == tmp_path / "c"
    monkeypatch.delenv("TELESEG_CACHE")
    assert default_cache_dir() == tmp_path / "x" / "teleseg" / "2Dletters"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "h"))
    assert default_cache_dir() == tmp_path / "h" / ".cache" / "teleseg" / "2Dletters"


@needs_data
def test_full_fetch_then_skip(server, tmp_path):
    dest = tmp_path / "cache" / "deep"
    events = []
    out = fetch_2dletters(dest, base_url=server.url, progress=lambda n, s: events.append((n, s)))
    assert out == dest
    assert sorted(p.name for p in dest.iterdir()) == ALL  # no temporary files left behind
    for n in ALL:
        assert sha(dest / n) == SHA256[n]
    assert verify_2dletters(dest) == {n: "ok" for n in ALL}
    assert len(server.requests) == 26
    assert ("A.mat", "downloaded") in events

    events.clear()
    fetch_2dletters(dest, base_url=server.url, progress=lambda n, s: events.append((n, s)))
    assert len(server.requests) == 26  # nothing requested the second time
    assert events == [(n, "ok") for n in ALL]


@needs_data
def test_fetched_files_load(server, tmp_path):
    from teleseg.data.letters2d import load_2dletters

    fetch_2dletters(tmp_path, base_url=server.url, letters="AB")
    ds = load_2dletters(tmp_path, letters="AB")
    assert ds["A"].n_demos == 10 and ds["B"].n_demos == 12


@needs_data
def test_corrupted_file_on_server(server, tmp_path):
    data = bytearray((server.files / "C.mat").read_bytes())
    data[len(data) // 2] ^= 0xFF
    (server.files / "C.mat").write_bytes(bytes(data))
    dest = tmp_path / "d"
    with pytest.raises(FetchError) as ei:
        fetch_2dletters(dest, base_url=server.url, letters="ABCD")
    msg = str(ei.value)
    assert "C.mat" in msg and SHA256["C.mat"] in msg and sha(server.files / "C.mat") in msg
    assert set(ei.value.failures) == {"C.mat"}
    assert not (dest / "C.mat").exists()
    assert sorted(p.name for p in dest.iterdir()) == ["A.mat", "B.mat", "D.mat"]  # others tried
    assert verify_2dletters(dest, "ABCD") == {"A.mat": "ok", "B.mat": "ok", "C.mat": "missing",
                                             "D.mat": "ok"}


@needs_data
def test_truncated_file_on_server(server, tmp_path):
    data = (server.files / "E.mat").read_bytes()
    (server.files / "E.mat").write_bytes(data[: len(data) // 3])
    with pytest.raises(FetchError) as ei:
        fetch_2dletters(tmp_path, base_url=server.url, letters="E")
    assert "E.mat" in str(ei.value) and SHA256["E.mat"] in str(ei.value)
    assert list(tmp_path.iterdir()) == []


@needs_data
def test_404_and_all_failures_listed(server, tmp_path):
    (server.files / "F.mat").unlink()
    (server.files / "G.mat").write_bytes(b"not a mat file")
    with pytest.raises(FetchError) as ei:
        fetch_2dletters(tmp_path, base_url=server.url, letters="FGH")
    msg = str(ei.value)
    assert "F.mat" in msg and "404" in msg
    assert "G.mat" in msg
    assert set(ei.value.failures) == {"F.mat", "G.mat"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["H.mat"]


def test_unreachable_server(tmp_path):
    import socket

    with socket.socket() as s:  # a free port with nobody listening
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(FetchError) as ei:
        fetch_2dletters(tmp_path, base_url=f"http://127.0.0.1:{port}", letters="A", timeout=2)
    assert "A.mat" in str(ei.value)
    assert list(tmp_path.iterdir()) == []


@needs_data
def test_preexisting_corrupt_file_replaced(server, tmp_path):
    (tmp_path / "I.mat").write_bytes(b"garbage")
    shutil.copyfile(DATA / "J.mat", tmp_path / "J.mat")
    events = []
    fetch_2dletters(tmp_path, base_url=server.url, letters="IJ",
                    progress=lambda n, s: events.append((n, s)))
    assert sha(tmp_path / "I.mat") == SHA256["I.mat"]
    assert server.requests == ["/2Dletters/I.mat"]
    assert ("I.mat", "corrupt") in events and ("J.mat", "ok") in events


@needs_data
def test_preexisting_corrupt_file_removed_when_redownload_fails(server, tmp_path):
    (server.files / "K.mat").unlink()
    (tmp_path / "K.mat").write_bytes(b"garbage")
    with pytest.raises(FetchError) as ei:
        fetch_2dletters(tmp_path, base_url=server.url, letters="K")
    assert "K.mat" in str(ei.value)
    assert not (tmp_path / "K.mat").exists()


def test_verify_statuses(tmp_path):
    (tmp_path / "A.mat").write_bytes(b"x")
    st = verify_2dletters(tmp_path)
    assert st["A.mat"] == "corrupt" and st["B.mat"] == "missing" and len(st) == 26


def test_unknown_letter(tmp_path):
    with pytest.raises(ValueError):
        fetch_2dletters(tmp_path, base_url="http://127.0.0.1:9", letters=["AA"])


class _ShortHandler(http.server.BaseHTTPRequestHandler):
    """Announces the full length, sends half of the bytes, then closes the connection."""

    payload = b""

    def do_GET(self):  # noqa: N802
        self.send_response(200)
        self.send_header("Content-Length", str(len(self.payload)))
        self.end_headers()
        self.wfile.write(self.payload[: len(self.payload) // 2])
        self.wfile.flush()
        self.close_connection = True

    def log_message(self, *args):
        pass


def test_connection_dropped_mid_file(tmp_path):
    # any payload: the server hangs up half-way through it (no real file needed)
    handler = type("S", (_ShortHandler,), {"payload": bytes(range(256)) * 400})
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    t = threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.05},
                         daemon=True)
    t.start()
    try:
        host, port = httpd.server_address[:2]
        with pytest.raises(FetchError) as ei:
            fetch_2dletters(tmp_path, base_url=f"http://{host}:{port}", letters="L", timeout=5)
    finally:
        httpd.shutdown()
        httpd.server_close()
        t.join(5)
    assert "L.mat" in str(ei.value)
    assert list(tmp_path.iterdir()) == []
