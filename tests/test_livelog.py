"""Messages lost per hop, and the live nodes' session logs (MCAP): written by real processes
over a real Zenoh router, and ``teleseg log summary`` prints the table ``teleseg live`` printed
from the logs alone."""

from __future__ import annotations

import json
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
        tmp_path, capsys):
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

    bank = _bank(tmp_path)
    t = time.monotonic()
    rc = main(["live", "--bank", str(bank), "--letters", "C", "--protocols", "direct,II",
               "--scenario", "none", "--out", str(tmp_path / "run")])
    live_out = capsys.readouterr().out
    took = time.monotonic() - t
    assert rc == 0, live_out
    run = tmp_path / "run"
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
    assert len(sent) > 200 and set(sent) <= {w["message"]["seq"] for w in cmds}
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


def _bank(tmp_path):
    from teleseg.cloud.bank import save_bank
    from teleseg.cloud.train import TrainConfig, train_bank
    from teleseg.data.dataset import Dataset
    from teleseg.data.sources import load_dataset

    ds = load_dataset("generated", dt=1 / 60)
    sub = Dataset(ds.name, {L: ds[L] for L in "BCLOS"})
    bank = train_bank(sub.split(8)[0], TrainConfig(n_states=8, max_iter=15))
    bank.data["spec"] = "generated"
    path = tmp_path / "bank.tsb"
    save_bank(bank, path)
    return path
