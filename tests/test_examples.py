"""The scripts in examples/ run, headless, and say what they should (CI runs them here)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(script, *args, timeout=240):
    env = dict(os.environ, MPLBACKEND="Agg", OPENBLAS_NUM_THREADS="1")
    p = subprocess.run([sys.executable, str(ROOT / "examples" / script), *args], env=env,
                       capture_output=True, text=True, timeout=timeout)
    assert p.returncode == 0, p.stderr
    return p.stdout


@pytest.mark.filterwarnings("ignore")
def test_recognize_a_letter():
    out = _run("recognize_a_letter.py", "--letters", "BGOS", "--letter", "G")
    assert out.splitlines()[-1].startswith("pen up: G")


def test_finish_a_letter(tmp_path):
    out = _run("finish_a_letter.py", "--letters", "BPR", "--letter", "B", "--out",
               str(tmp_path / "b.png"))
    assert "committed to B" in out and (tmp_path / "b.png").stat().st_size > 5000
    speedup = float(out.split("(speed-up ")[1].split(")")[0])
    assert 1.0 < speedup <= 2.0  # faster than the operator, as fast as the limits allow


def test_your_own_motions():
    out = _run("your_own_motions.py")
    lines = [ln for ln in out.splitlines() if ln.startswith("drew")]
    assert [ln.split()[1] for ln in lines] == ["L:", "U:", "V:"]
    assert all(ln.split()[1][0] == ln.split()[3] for ln in lines)  # each one recognized
