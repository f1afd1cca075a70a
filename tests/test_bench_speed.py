"""`teleseg bench speed --quick` runs and reports every documented key."""

from __future__ import annotations

import json

from teleseg.bench.speed import TARGETS, exit_code
from teleseg.cli.main import main

KEYS = ("online_update_us_median", "online_update_us_p99", "hmmlearn_rescore_us_median",
        "synthesis_ms_median", "train_bank_s", "rescore_ratio", "oracle_step_us_median",
        "online_update_noisy_us_median", "oracle_ratio", "oracle_ratio_noisy",
        "numpy_update_us_median", "letters_linearity", "sessions_us_per_update",
        "sessions_at_60hz")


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
    for t, line in zip(TARGETS, verdicts, strict=True):
        assert t.text in line and f"[{t.source}]" in line  # each target names its source
    assert set(rec["letters_us"]) == {"26", "52"} and rec["sessions"]["n_sessions"] == 20
    assert rec["sessions"]["cpu_us_per_update"] > 0  # one core's time, beside the wall clock
    # the ratios to the pure step come from the thread's CPU time; the wall clock's beside
    assert set(rec["cpu_us"]) == {"online_update", "online_update_noisy", "oracle_step"}
    assert rec["oracle_ratio"] == rec["cpu_us"]["oracle_step"] / rec["cpu_us"]["online_update"]
    assert rec["oracle_ratio_wall"] > 0
    # a full run with this record would fail (one update of 260 letters was not measured);
    # --quick never does
    assert exit_code(rec, quick=False) == 1 and exit_code(rec, quick=True) == 0
    passing = dict(rec, **{t.key: t.bound for t in TARGETS})
    assert exit_code(passing, quick=False) == 0


def test_speed_bench_measures_the_calibrated_recognizers():
    """Without --quick the bench calibrates both sensors and times what it calibrated."""
    from teleseg.bench.recognition import paper_sensor
    from teleseg.bench.speed import measure
    from teleseg.cloud.train import TrainConfig, train_bank
    from teleseg.data.generator import generate_dataset
    from teleseg.recognition.calibrate import DURATION_SCALES, calibrate_sensors

    ds = generate_dataset(letters="ABC", n_demos=10, n_samples=120, seed=2)
    rec = measure(ds, repeats=1, n_test_letters=1, synth_repeats=2, letter_sizes=(3, 6),
                  n_sessions=4, n_ticks=3, jit=False)
    train = ds.split(8)[0]
    bank = train_bank(train, TrainConfig())
    want = calibrate_sensors(train, TrainConfig(), paper_sensor(bank.kinds, bank.n_dims))
    for sensor in ("clean", "noisy"):
        cal, w = rec["calibration"][sensor], want[sensor]
        assert cal == {"dof": w["dof"], "duration_scale": w["duration_scale"],
                       "temperature": w["temperature"]}  # what the Cloud calibrated
        assert cal["duration_scale"] in DURATION_SCALES or cal["duration_scale"] < min(
            DURATION_SCALES)  # the grid grows past its sharpest end when that one wins
    assert rec["online_update_us_median"] > 0 and rec["online_update_noisy_us_median"] > 0
    assert set(rec["letters_us"]) == {"3", "6"} and rec["sessions_at_60hz"] > 0
