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
    assert {r["protocol"] for r in runs} == {"direct", "I", "II", "III", "tree", "oracle"}
    assert {r["speedup_mode"] for r in runs if r["protocol"] == "tree"} == {"fixed", "fit"}
    for r in runs:
        for key in ("protocol", "plant", "letter", "scenario", "mean_delay_s",
                    "completion_lag_s", "hidden_latency_s", "spatial_error_cm", "wrong_commit",
                    "limit_violations"):
            assert key in r
        assert r["limit_violations"] == 0
    direct = [r for r in runs if r["protocol"] == "direct" and r["scenario"] == "const-1"]
    assert all(abs(r["completion_lag_s"] - 1.0) < 0.05 for r in direct)
    assert len(rec["protocol_I"]) >= 1 and rec["commits"]
    # item 5: one operator a quarter faster, every quick letter in a row through one Remote,
    # with and without the tempo adaptation
    op = rec["operator"]
    assert {(r["tempo"], r["adapt_tempo"]) for r in op} == {(1.25, False), (1.25, True)}
    for adapt in (False, True):
        rs = sorted((r for r in op if r["adapt_tempo"] == adapt), key=lambda r: r["order"])
        assert [r["order"] for r in rs] == list(range(3)) and {r["letter"] for r in rs} == {
            "A", "B", "C"}
        assert all(r["protocol"] == "II" and r["limit_violations"] == 0 for r in rs)
        # every letter is finished: nothing the Remote sends expires on the 1 s link
        assert all(r["completion_lag_s"] is not None and not r["dropped"].get("expired")
                   for r in rs)
        tempos = [r["remote_tempo"] for r in rs]
        if adapt:  # the first letter at 1, the next ones at the operator's speed
            assert tempos[0] == 1.0 and all(abs(t / 1.25 - 1) < 0.03 for t in tempos[1:])
        else:
            assert tempos == [1.0] * 3
    # the measured bound of the tree (training demonstrations): letters alone never hide
    # more than any sure set, which never hides more than the oracle
    bound = rec["tree_bound"]
    assert bound and {r["record"] for r in bound} == {"tree_bound"}
    for r in bound:
        assert 0 < r["letters_share"] <= r["bound_share"] + 1e-9 <= 1 + 1e-9
        assert r["delay_s"] in (1.5, 2.0) and r["posteriors"] == "in-sample"
    text = capsys.readouterr().out
    assert "Upper bound: any protocol that executes only what it is sure of" in text
    assert "Protocol I" in text and "Commit rules" in text
    assert "Safety filter: control ticks at which it changed" in text
    assert all(r["ticks"] > 0 and 0 <= r["interventions"] <= r["ticks"] for r in runs)
    assert "One operator off the demonstrations' speed" in text
    verdicts = [ln for ln in text.splitlines() if ln.startswith(("PASS: ", "FAIL: "))]
    assert [ln.split(": ", 1)[1] for ln in verdicts] == [t["target"] for t in rec["targets"]]
    assert [ln.startswith("PASS") for ln in verdicts] == [t["pass"] for t in rec["targets"]]
