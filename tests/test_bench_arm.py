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


def test_full_arm_bench_exits_by_its_targets(tmp_path, capsys):
    """Without --quick the exit status is 1 exactly when a target line says FAIL."""
    spec = importlib.util.spec_from_file_location("arm_bench", ROOT / "bench" / "arm_bench.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "arm.json"
    code = mod.main(["--repeats", "1", "--json", str(out)])
    text = capsys.readouterr().out
    verdicts = [ln for ln in text.splitlines() if ln.startswith(("PASS: ", "FAIL: "))]
    targets = json.loads(out.read_text())["targets"]
    assert len(verdicts) == len(targets) == 2
    assert all(f"[{t['source']}]" in ln for t, ln in zip(targets, verdicts, strict=True))
    assert code == (0 if all(t["pass"] for t in targets) else 1)
