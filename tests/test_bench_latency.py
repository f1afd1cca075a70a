"""`teleseg bench latency --quick` runs end to end and writes its documented records."""

from __future__ import annotations

import json

import pytest

from teleseg.cli.main import main

from .conftest import letters_root


def test_quick_latency_bench(tmp_path, capsys, monkeypatch):
    root = letters_root()
    if not (root / "A.mat").exists():
        pytest.skip("2Dletters not here")
    out = tmp_path / "lat.json"
    assert main(["bench", "latency", "--quick", "--data", str(root), "--workers", "1",
                 "--json", str(out), "--csv", str(tmp_path / "lat.csv")]) == 0
    rec = json.loads(out.read_text())
    runs = rec["runs"]
    assert {r["protocol"] for r in runs} == {"direct", "I", "II", "III", "oracle"}
    for r in runs:
        for key in ("protocol", "plant", "letter", "scenario", "mean_delay_s",
                    "completion_lag_s", "hidden_latency_s", "spatial_error_cm", "wrong_commit",
                    "limit_violations"):
            assert key in r
        assert r["limit_violations"] == 0
    direct = [r for r in runs if r["protocol"] == "direct" and r["scenario"] == "const-1"]
    assert all(abs(r["completion_lag_s"] - 1.0) < 0.05 for r in direct)
    assert len(rec["protocol_I"]) >= 1 and rec["commits"]
    text = capsys.readouterr().out
    assert "Protocol I" in text and "Commit rules" in text
    verdicts = [ln for ln in text.splitlines() if ln.startswith(("PASS: ", "FAIL: "))]
    assert [ln.split(": ", 1)[1] for ln in verdicts] == [t["target"] for t in rec["targets"]]
    assert [ln.startswith("PASS") for ln in verdicts] == [t["pass"] for t in rec["targets"]]
