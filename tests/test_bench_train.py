"""The training benchmark script runs in quick mode and writes its documented JSON record."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "bench" / "train_bench.py"

TOP_KEYS = {
    "schema", "quick", "dataset", "data_root", "n_letters", "n_demos", "n_samples",
    "n_features", "n_states", "max_iter", "tol", "hmmlearn_tol", "hmmlearn_init", "repeats",
    "blas", "versions", "loadavg_before", "loadavg_after", "bank_total_s", "bank_hsmm_s",
    "bank_total_runs_s", "bank_hsmm_runs_s", "methods", "targets",
    "scorer_check_max_abs_diff",
}
METHOD_KEYS = {
    "total_s", "per_model_s", "runs_s", "ratio_total_vs_hmmlearn",
    "ratio_per_model_vs_hmmlearn", "n_iter_mean", "n_iter_min", "n_iter_max", "n_converged",
    "loglik_per_sample", "objective_per_sample", "loglik_per_sample_by_letter",
    "objective_per_sample_by_letter", "n_iter_by_letter",
}


def run_script(*args: str) -> subprocess.CompletedProcess:
    # a subprocess, so that the script's BLAS environment variables stay out of this process
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)


def test_quick_json(tmp_path):
    out = tmp_path / "r.json"
    # an empty --data folder: quick mode falls back to the embedded generator
    res = run_script("--quick", "--data", str(tmp_path / "none"), "--json", str(out))
    assert res.returncode == 0, res.stderr
    assert "| method |" in res.stdout
    assert "whole bank" in res.stdout
    rec = json.loads(out.read_text())
    assert TOP_KEYS <= set(rec)
    assert rec["schema"] == "teleseg.train_bench/1"
    assert rec["quick"] is True
    assert rec["dataset"] == "generated"
    assert rec["n_letters"] == 3 and rec["max_iter"] == 3 and rec["repeats"] == 1
    assert rec["bank_total_s"] > 0 and rec["bank_hsmm_s"] > 0
    assert rec["bank_hsmm_s"] <= rec["bank_total_s"]
    expected = {"teleseg_bank", "teleseg_fit_hsmm", "teleseg_hmm"}
    has_hmmlearn = rec["versions"]["hmmlearn"] is not None
    if has_hmmlearn:
        expected |= {"hmmlearn_log", "hmmlearn_scaling"}
    assert set(rec["methods"]) == expected
    for name, m in rec["methods"].items():
        assert METHOD_KEYS <= set(m), name
        assert m["total_s"] > 0 and m["per_model_s"] > 0, name
        assert all(t > 0 for t in m["runs_s"]), name
        assert 1 <= m["n_iter_min"] <= m["n_iter_max"] <= 3, name
        assert set(m["loglik_per_sample_by_letter"]) == {"A", "B", "C"}, name
        assert m["objective_per_sample"] <= m["loglik_per_sample"] + 1e-9, name
    t = rec["targets"]
    assert isinstance(t["bank_total_ok"], bool)
    if has_hmmlearn:
        assert isinstance(t["per_model_ok"], bool)
        # same start, same M-step: both libraries reach the same likelihood after 3 iterations
        assert rec["scorer_check_max_abs_diff"] < 1e-8
        assert abs(rec["methods"]["teleseg_hmm"]["loglik_per_sample"]
                   - rec["methods"]["hmmlearn_log"]["loglik_per_sample"]) < 1e-6


def test_missing_data_is_an_error(tmp_path):
    res = run_script("--data", str(tmp_path / "none"))
    assert res.returncode == 2
    assert "2Dletters not found" in res.stderr
