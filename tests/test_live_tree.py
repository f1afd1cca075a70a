"""`teleseg live --protocols tree` end to end: Cloud, Edge and Remote as real processes over a
real Zenoh router, on a bank whose letters "a" and "b" share their first half (the motion
tree's super-node {a,b}); the operator replays held-out "a" and "b" over a 0.5 s link each way.
The robot executes the meta-segment of {a,b} before the letter is known, then finishes the
letter drawn, inside its limits. Every process started is stopped, also on failure."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("zenoh")

from .test_tree import _stroke  # noqa: E402  (the same strokes as the in-process tree tests)

pytestmark = pytest.mark.live
DT = 1.0 / 60.0


@pytest.fixture(scope="module")
def tree_bank(tmp_path_factory):
    """A CSV folder of three letters ("a", "b" alike for their first half) and a bank trained
    on 5 of the 6 demonstrations of each, with its motion tree."""
    from teleseg.cloud.bank import save_bank
    from teleseg.cloud.train import TrainConfig, train_bank
    from teleseg.data.sources import load_dataset

    root = tmp_path_factory.mktemp("letters")
    rng = np.random.default_rng(0)
    shapes = {"a": [(-6, 0), (0, 0), (0, 6)], "b": [(-6, 0), (0, 0), (0, -6)],
              "c": [(4, 6), (4, -6), (-4, -6)]}
    for L, corners in shapes.items():
        (root / L).mkdir()
        for i in range(6):
            p = _stroke(corners, rng)
            t = np.arange(len(p)) * DT
            np.savetxt(root / L / f"d{i}.csv", np.c_[p, t], delimiter=",", header="x,y,t",
                       comments="")
    train, _ = load_dataset(str(root), dt=DT).split(5)
    # temperature 5: tempered as a calibrated bank's posterior is (tests/test_tree.py)
    bank = train_bank(train, TrainConfig(n_states=6, max_iter=15)).with_tree() \
        .with_calibration({"temperature": 5.0})
    bank.data["spec"] = str(root)
    assert [n.name for n in bank.tree.super_nodes] == ["{a,b}"]
    path = tmp_path_factory.mktemp("bank") / "bank.tsb"
    save_bank(bank, path)
    return path


def test_teleseg_live_runs_the_tree_protocol(tree_bank, tmp_path):
    exe = Path(sys.executable).with_name("teleseg")
    out = tmp_path / "live"
    proc = subprocess.Popen(
        [str(exe), "live", "--bank", str(tree_bank), "--letters", "a", "b", "--protocols",
         "tree", "--scenario", "paper-0.5", "--out", str(out), "--log-dir", "none"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
        env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
    try:
        text, _ = proc.communicate(timeout=150)
    finally:
        if proc.poll() is None:  # it, and every node it started (its process group)
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    print(text[-3000:])
    assert proc.returncode == 0, text[-3000:]
    recs = [json.loads(ln) for ln in (out / "sessions.json").read_text().splitlines() if ln]
    assert sorted(r["letter"] for r in recs) == ["a", "b"]
    for r in recs:
        assert r["protocol"] == "tree" and r["how"] == "done", r.get("how")
        # the shared motion first, on its own, then the letter the operator drew
        assert r["executed"][0] == "{a,b}" and r["final_letter"] == r["letter"], r["executed"]
        assert r["wrong_commit"] is False and r["limit_violations"] == 0
        assert r["completion_lag_s"] is not None and r["completion_lag_s"] < 0.5
        assert r["spatial_error_cm"] < 1.5
        print(f"{r['letter']}: executed {r['executed']}, lag {r['completion_lag_s']:+.3f} s, "
              f"error {r['spatial_error_cm']:.2f} cm")
