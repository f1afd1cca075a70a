"""Messages lost per hop, and the live nodes' session logs (MCAP): written by real processes
over a real Zenoh router, and ``teleseg log summary`` prints the table ``teleseg live`` printed
from the logs alone."""

from __future__ import annotations

import json
import re
import threading
import time

import numpy as np
import pytest

from teleseg.live.wirelog import MAX_GAP, seq_gaps


def test_seq_gaps_counts_the_numbers_missing_between_those_received():
    assert seq_gaps([]) == 0 and seq_gaps([7]) == 0
    assert seq_gaps([1, 2, 3, 4]) == 0
    assert seq_gaps([1, 2, 5, 6, 9]) == 4  # 3, 4, 7, 8
    assert seq_gaps([5, 3, 4, 1, 1, 2]) == 0  # order and duplicates aside
    # a jump larger than MAX_GAP is another sender's numbering (a restarted node, an
    # injected message), not a loss
    assert seq_gaps([1, 2, 4, 10**6]) == 1
    assert seq_gaps([1, 2 + MAX_GAP]) == MAX_GAP
    assert seq_gaps([1, 3 + MAX_GAP]) == 0


class _Clock:
    def __init__(self):
        self.t = 100.0

    def now(self):
        return self.t


def test_a_session_log_reads_back_and_a_cut_file_is_read_up_to_where_it_ends(tmp_path):
    pytest.importorskip("mcap")
    from teleseg.live.sessionlog import SCHEMAS, SessionLog, log_path, read_log
    from teleseg.live.wirelog import WireLog
    from teleseg.protocols.messages import Message

    p = log_path(tmp_path, "edge", "s1")
    assert p.name == "edge-s1.mcap"
    clock = _Clock()
    slog = SessionLog(p, "edge", "s1", clock)
    wire = WireLog()
    wire.sink = slog.wire
    for k in range(3000):  # several chunks
        clock.t = 100.0 + k / 60
        m = Message("state", k + 1, clock.t + 5.0, session="s1", t_op=0.0,
                    position=(1.0 * k, 2.0), velocity=(0.0, 0.0), phase="drawing", stroke=1)
        wire.add("out", "state", m, clock.t, 5.0, 1e-3)
    slog.report(json.dumps({"session": "s1", "stroke": 1, "x": 0.1 + 0.2}).encode())
    slog.close()
    assert log_path(tmp_path, "edge", "s1").name == "edge-s1-1.mcap"  # nothing overwritten
    msgs = read_log(p)
    topics = [t for t, _, _ in msgs]
    assert topics.count("/wire/out/state") == 3000 and topics.count("/robot/pose") == 3000
    w = next(o for t, _, o in msgs if t == "/wire/out/state")
    assert w["local"] == 100.0 and w["session"] == 105.0 and w["offset"] == 5.0
    assert w["message"]["position"] == [0.0, 2.0] and w["message"]["seq"] == 1
    pose = [o for t, _, o in msgs if t == "/robot/pose"][10]
    assert pose["frame_id"] == "workspace" and pose["pose"]["position"]["x"] == 0.1  # cm->m
    assert pose["timestamp"]["sec"] == 105 and pose["pose"]["orientation"]["w"] == 1.0
    assert [o["x"] for t, _, o in msgs if t == "/report"] == [0.1 + 0.2]  # exact
    log_ns = [ns for t, ns, _ in msgs if t == "/wire/out/state"]
    assert log_ns[0] == 100_000_000_000 and np.all(np.diff(log_ns) > 0)
    # the Foxglove schemas carry the fields Foxglove's panels read
    assert set(SCHEMAS["foxglove.PoseInFrame"]["properties"]) == {"timestamp", "frame_id",
                                                                  "pose"}
    assert {"timestamp", "level", "message", "name"} <= set(
        SCHEMAS["foxglove.Log"]["properties"])
    # a node killed mid-run leaves a file without its footer: read up to where it ends
    blob = p.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(blob[: len(blob) * 2 // 3])
    part = read_log(cut)
    assert 0 < len(part) < len(msgs)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    with pytest.raises(ValueError, match="not an MCAP"):
        read_log(bad)


@pytest.mark.live
def test_teleseg_live_writes_session_logs_and_log_summary_prints_the_same_table(
        tmp_path, capsys, live_bank_file):
    """``teleseg live`` (Cloud, Edge, Remote as processes, one letter, direct and II): every
    node writes its MCAP file; the Edge's holds every command it received with both clocks and
    the offset estimate, the robot's pose, the clock estimate, its reports and log lines; the
    Remote's the posterior after every sample and the commit; ``teleseg log summary`` on the
    logs prints the rows and the live figures that ``teleseg live`` printed, and the records
    carry the messages lost per hop."""
    pytest.importorskip("zenoh")
    pytest.importorskip("mcap")
    from teleseg.cli.main import main
    from teleseg.live.sessionlog import read_log

    bank = live_bank_file
    run = tmp_path / "run"
    t = time.monotonic()
    result = {}

    def live():
        try:
            result["rc"] = main(["live", "--bank", str(bank), "--letters", "C", "--protocols",
                                 "direct,II", "--scenario", "none", "--out", str(run),
                                 # a loaded machine stalls the Remote for 0.1 s at times:
                                 # this test is about the logs, not the deadman
                                 "--deadman", "0.5",
                                 # plain TCP: the test's probe below is a peer on the bus
                                 # without an identity, which access control would refuse
                                 "--insecure"])
        except BaseException as exc:  # noqa: BLE001 - reported by the test
            result["exc"] = exc
    th = threading.Thread(target=live)
    th.start()
    try:
        injected = _inject_bad_input(run, th)
    finally:
        th.join(timeout=300)
    live_out = capsys.readouterr().out
    took = time.monotonic() - t
    assert "exc" not in result and result.get("rc") == 0, (result, live_out)
    assert sorted(p.name for p in run.glob("*.mcap")) == ["cloud.mcap", "edge-live.mcap",
                                                         "remote-live.mcap"]
    rc = main(["log", "summary", str(run / "remote-live.mcap"), str(run / "edge-live.mcap")])
    summary = capsys.readouterr().out
    print(live_out, f"({took:.1f} s)\n", summary)
    assert rc == 0

    def table(text):
        lines = text.splitlines()
        i = lines.index(next(x for x in lines if x.startswith("| letter |")))
        rows = lines[i:i + 4]
        figures = [x for x in lines[i + 4:] if x.startswith(("control loop", "synthesis",
                                                             "transport", "lost on"))]
        return rows, figures
    rows, figures = table(live_out)
    assert [r.split("|")[2].strip() for r in rows[2:]] == ["direct", "II"]
    assert len(figures) == 4
    assert table(summary) == (rows, figures)

    recs = [json.loads(x) for x in (run / "sessions.json").read_text().splitlines()]
    edge = read_log(run / "edge-live.mcap")
    remote = read_log(run / "remote-live.mcap")
    # lost per hop: commands are never dropped by Zenoh (congestion control BLOCK); the
    # robot's state may be (DROP, only the newest matters): what the Remote counts as lost
    # is states the Edge's log says it sent and the Remote's that it never received
    sent_back = {o["message"]["seq"]: o["message"]["kind"] for t, _, o in edge
                 if t.startswith("/wire/out/")}
    got_back = {o["message"]["seq"] for t, _, o in remote if t.startswith("/wire/in/")}
    missing = {s: k for s, k in sent_back.items() if s not in got_back}
    assert "ack" not in missing.values()
    for r in recs:
        assert r["lost_cmd"] == 0 and r["lost"] == r["lost_cmd"] + r["lost_back"]
    assert sum(r["lost_back"] for r in recs) <= len(missing)
    topics = {t for t, _, _ in edge}
    assert {"/wire/in/cmd", "/wire/out/state", "/wire/out/ack", "/robot/pose", "/clock",
            "/report", "/log"} <= topics
    cmds = [o for t, _, o in edge if t == "/wire/in/cmd"]
    for w in cmds:  # both clocks and the estimate, and the whole message
        assert w["session"] == pytest.approx(w["local"] + w["offset"])
        assert 0 < w["error"] < 0.05 and w["message"]["session"] == "live"
    sent = [o["message"]["seq"] for t, _, o in remote if t == "/wire/out/cmd"]
    # a command that arrives before the Edge's first clock probe cannot be timed: the Edge
    # drops it with a logged reason (the Remote repeats a start until the Edge is ready), and
    # that line is in its log; every other command is on /wire/in/cmd
    early = {int(m.group(1)) for t, _, o in edge if t == "/log"
             for m in [re.match(r"dropped \w+ (\d+): no clock estimate yet", o["message"])] if m}
    assert len(early) <= 3, early
    assert len(sent) > 200 and set(sent) <= {w["message"]["seq"] for w in cmds} | early
    post = [o for t, _, o in remote if t == "/recognizer/posterior"]
    strokes = [o for t, _, o in remote if t == "/session/stroke"]
    assert [s["protocol"] for s in strokes] == ["direct", "II"]
    for s in strokes:  # the posterior after every sample of the letter
        mine = [p for p in post if p["stroke"] == s["stroke"]]
        assert len(mine) == len(s["positions"])
        assert all(abs(sum(p["p"].values()) - 1) < 1e-9 for p in mine)
    commits = [o for t, _, o in remote if t == "/recognizer/commit"]
    assert [c["kind"] for c in commits][:1] == ["letter"]
    assert commits[0]["letter"] == recs[1]["executed_letter"]
    log = [o["message"] for t, _, o in edge if t == "/log"]
    assert any("stroke 1: ready" in m for m in log)
    # the bad input injected mid-letter was refused with a logged reason, in the session logs
    # too, and both nodes went on (both letters above ran to their ends)
    assert injected
    assert [r["how"] for r in recs] == ["done", "done"]
    rlog = [o["message"] for t, _, o in remote if t == "/log"]
    for lines in (log, rlog):
        assert any("refused a payload" in m and "not a JSON message" in m for m in lines)
        assert any("schema version 999" in m for m in lines)
        assert any("too large" in m for m in lines)
    assert any("refused a report" in m and "report version 999" in m for m in rlog)
    assert any("refused a payload" in m and "not a JSON object" in m for m in rlog)


def _inject_bad_input(run, live_thread) -> bool:
    """While ``teleseg live`` draws its first letter: payloads that are not JSON, of another
    schema version, too large, on the Edge's command key and on the Remote's state and ack
    keys; a report of another version and one that is not an object on the report key."""
    from teleseg.live.run import wait_for
    from teleseg.net import keys
    from teleseg.net.zenoh_transport import Node, make_config
    from teleseg.protocols.messages import SCHEMA_VERSION, Message
    from teleseg.sim.clock import WallClock

    def endpoint():
        if not live_thread.is_alive():
            raise RuntimeError("teleseg live ended before its Cloud was up")
        try:
            m = re.search(r"serving bank \w+ on (tcp/\S+)", (run / "cloud.log").read_text())
        except OSError:
            return None
        return m and m.group(1)
    ep = wait_for(endpoint, 120, None, "the Cloud's endpoint", poll=0.1)
    probe = Node(make_config("client", ep), WallClock(origin=0.0), "test")
    try:
        phases = []
        probe.subscribe_messages(keys.session_key("live", "state"),
                                 lambda m, t: phases.append((m.stroke, m.phase)))
        wait_for(lambda: (1, "drawing") in phases, 120, None, "the first letter drawn",
                 poll=0.01)
        good = Message("beat", 1, 0.0, session="live", stroke=1).to_bytes()
        ours = f'"version":{SCHEMA_VERSION}'.encode()
        bad = [b"\xff not json", good.replace(ours, b'"version":999'),
               b'{"kind": "beat", "seq": 1, "send_time": 0, ' + b" " * 70000 + b'"version": 2}']
        for stream in ("cmd", "state", "ack"):
            for blob in bad:
                probe.put(keys.session_key("live", stream), blob)
        report = keys.session_key("live", "report")
        probe.put(report, json.dumps({"report_version": 999, "stroke": 1}).encode())
        probe.put(report, b"[1, 2, 3]")
        # the puts must leave before the probe's session closes
        wait_for(lambda: (run / "remote.log").read_text().count("refused") >= 8, 30, None,
                 "the Remote's refusals", poll=0.05)
        return True
    finally:
        probe.close()
