"""`teleseg bench speed --quick` runs and reports every documented key."""

from __future__ import annotations

import json

from teleseg.bench.speed import TARGETS
from teleseg.cli.main import main

KEYS = ("online_update_us_median", "online_update_us_p99", "hmmlearn_rescore_us_median",
        "synthesis_ms_median", "train_bank_s", "rescore_ratio", "oracle_step_us_median",
        "online_update_noisy_us_median")


def test_quick_speed_bench_writes_its_record(tmp_path, capsys):
    out = tmp_path / "speed.json"
    assert main(["bench", "speed", "--quick", "--data", "generated", "--json", str(out)]) == 0
    rec = json.loads(out.read_text())
    for k in KEYS:
        assert rec[k] > 0, k
    assert rec["n_letters"] == 26
    assert rec["calibration"]["noisy"]["dof"] is None  # --quick: the fixed settings
    text = capsys.readouterr().out
    verdicts = [ln for ln in text.splitlines() if ln.startswith(("PASS: ", "FAIL: "))]
    assert len(verdicts) == len(TARGETS)  # one verdict per target, each naming it
    for (_, _, _, what), line in zip(TARGETS, verdicts, strict=True):
        assert what in line
