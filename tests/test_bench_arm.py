"""`bench/arm_bench.py --quick` runs, and its tracking numbers are those of working plants."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_quick_arm_bench(tmp_path, capsys):
    spec = importlib.util.spec_from_file_location("arm_bench", ROOT / "bench" / "arm_bench.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "arm.json"
    assert mod.main(["--quick", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "integrator" in text
    data = json.loads(out.read_text())
    rows = data["rows"]
    assert {r["plant"] for r in rows} >= {"integrator"} and len(rows) >= 4
    for r in rows:
        assert r["rms_cm"] < 0.1, r  # the plants track the references to a millimetre
        assert r["step_median_us"] > 0
