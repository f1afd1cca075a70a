"""``teleseg bench live --quick``: one live session (Cloud, an Edge host and a Remote host as
real processes over a real Zenoh router), its records and the level's table."""

from __future__ import annotations

import json

import pytest

pytestmark = pytest.mark.live


def test_bench_live_quick_writes_the_records_and_the_table(tmp_path, capsys, live_bank_file):
    pytest.importorskip("zenoh")
    from teleseg.bench.live import RECORD_FIELDS, exit_code, main, targets
    bank = live_bank_file
    out = tmp_path / "out"
    rc = main(["--quick", "--bank", str(bank), "--letters", "C", "--json",
               str(tmp_path / "live.json"), "--out", str(out)])
    text = capsys.readouterr().out
    print(text)
    assert rc == 0
    assert "| sessions | processes |" in text and "PASS: 1 session(s)" in text
    res = json.loads((tmp_path / "live.json").read_text())
    (rec,) = res["records"]
    assert set(RECORD_FIELDS) <= set(rec)
    assert rec["sessions"] == 1 and rec["protocol"] == "II" and rec["letter"] == "C"
    assert rec["scenario"] == "dallas-tokyo" and rec["how"] == "done"
    assert rec["lost"] == rec["lost_cmd"] + rec["lost_back"] and rec["lost_cmd"] == 0
    assert 0 < rec["hop_delay_ms_median"] <= rec["hop_delay_ms_p99"]
    assert 0 <= rec["missed_deadlines"] <= rec["deadlines"] and rec["ticks"] <= rec["deadlines"]
    assert rec["limit_violations"] == 0
    # the simulated twin of the letter ran: both lags are there (the link's 71.5 ms apart
    # from a stalled machine; the bound is loose, the agreement test has the tight one)
    assert abs(rec["completion_lag_s"] - rec["sim_completion_lag_s"]) < 1.0
    (lv,) = res["levels"]
    assert lv["sessions"] == 1 and lv["processes"] == 3 and lv["letters_done"] == 1
    assert lv["cpu_pct_per_session"] > 0 and lv["router_cpu_pct"] is not None
    assert (out / "bench_live.png").stat().st_size > 0
    # a full run decides on the 10-session target: a level that misses it exits 1
    ten = dict(lv, sessions=10, letters=20, letters_done=20, hop_delay_ms_p99=6.0,
               missed_fraction=0.0)
    assert exit_code([lv, ten], quick=False) == 1
    assert exit_code([lv, dict(ten, hop_delay_ms_p99=4.0)], quick=False) == 0
    assert exit_code([lv], quick=False) == 1  # the target was not measured
    assert [ok for _, ok in targets([dict(ten, hop_delay_ms_p99=4.0, missed_fraction=0.002)])] \
        == [True, True, False]
