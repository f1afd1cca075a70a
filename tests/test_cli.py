"""The command line, end to end (in-process: ``main(argv)``)."""

from __future__ import annotations

import pytest

from teleseg.cli.main import main

from .conftest import letters_root


def test_train_then_inspect(tmp_path, capsys):
    out = tmp_path / "g.tsb"
    assert main(["train", "--data", "generated:3", "--n-train", "4", "--n-states", "5",
                 "--max-iter", "5", "--calibration-tempos", "1.1", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "| A | 4 |" in text and "sha256" in text
    assert main(["inspect", str(out)]) == 0
    table = capsys.readouterr().out
    assert table.count("\n| ") == 26 + 1  # header row + one per letter
    assert "5 states" in table
    assert "duration spreads x" in table and "for speeds 1.1" in table
    for bad in ("fast", "1,-2", "0.001"):
        with pytest.raises(SystemExit) as exc:
            main(["train", "--data", "generated:3", "--calibration-tempos", bad, "--out",
                  str(out)])
        assert exc.value.code == 2
        assert "speeds" in capsys.readouterr().err


def test_bad_data_and_bad_bank_exit_2_with_a_message(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:  # checked by the argument parser, before any work
        main(["train", "--data", str(tmp_path / "nope"), "--out", str(tmp_path / "x")])
    assert exc.value.code == 2
    assert "no such folder" in capsys.readouterr().err
    (tmp_path / "bad.tsb").write_bytes(b"garbage")
    assert main(["inspect", str(tmp_path / "bad.tsb")]) == 2
    assert "not a teleseg bank" in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["train", "--data", str(empty), "--out", str(tmp_path / "x")]) == 2
    assert "empty" in capsys.readouterr().err


def test_data_verify(capsys):
    root = letters_root()
    if not (root / "A.mat").exists():
        pytest.skip("2Dletters not here")
    assert main(["data", "verify", "--dest", str(root)]) == 0
    assert capsys.readouterr().out.count(" ok") == 26


def test_train_on_a_csv_folder(tmp_path, capsys):
    from teleseg.data.folder import write_folder
    from teleseg.data.generator import generate_dataset

    write_folder(generate_dataset(letters="LOV", n_demos=4, n_samples=80), tmp_path / "mine")
    assert main(["train", "--data", str(tmp_path / "mine"), "--n-states", "4", "--max-iter", "3",
                 "--out", str(tmp_path / "m.tsb")]) == 0
    assert "3 labels" in capsys.readouterr().out


def _spied_beside(monkeypatch, kill: bool = False) -> list:
    """Wrap calibrate_beside: what it returned goes into the list; ``kill``: the pool's worker
    processes are killed (SIGKILL) as soon as it has started them."""
    import os
    import signal
    import time

    from teleseg.recognition import calibrate

    real, seen = calibrate.calibrate_beside, []

    def spy(*args, **kwargs):
        out = real(*args, **kwargs)
        seen.append(out)
        if kill:  # once its thread has started them
            pool, t0 = calibrate.process_pool(), time.monotonic()
            while not pool._processes and time.monotonic() - t0 < 60:
                time.sleep(0.01)
            for pid in list(pool._processes):
                os.kill(pid, signal.SIGKILL)
        return out

    monkeypatch.setattr(calibrate, "calibrate_beside", spy)
    return seen


def _cos_folder(tmp_path):
    from teleseg.data.folder import write_folder
    from teleseg.data.generator import generate_dataset

    write_folder(generate_dataset(letters="COS", n_demos=5, n_samples=80), tmp_path / "mine")
    return ["train", "--data", str(tmp_path / "mine"), "--n-states", "4", "--max-iter", "4",
            "--out", str(tmp_path / "b.tsb")]


def _calibrated_here(tmp_path, argv) -> dict:
    from teleseg.cli.main import _train_config, build_parser
    from teleseg.data.sources import load_dataset
    from teleseg.recognition.calibrate import calibrate_temperature

    return calibrate_temperature(load_dataset(str(tmp_path / "mine")),
                                 _train_config(build_parser().parse_args(argv)))


def test_train_calibrates_beside_the_training_as_it_would_alone(tmp_path, capsys, monkeypatch):
    """The command calibrates in its process pool while it trains the bank: the same
    calibration as calibrate_temperature computes here, after the bank."""
    from teleseg.cloud.bank import load_bank

    seen = _spied_beside(monkeypatch)
    argv = _cos_folder(tmp_path)
    assert main(argv) == 0
    assert len(seen) == 1 and callable(seen[0])  # the pool's path, not this process's
    assert "2-fold cross-validation" in capsys.readouterr().err
    assert load_bank(tmp_path / "b.tsb").calibration == _calibrated_here(tmp_path, argv)


def test_train_calibrates_here_when_a_worker_of_the_pool_dies(tmp_path, capsys, monkeypatch):
    """The calibration's worker processes killed: the command says so, calibrates in its own
    process (the same calibration) and writes the bank; the next pool is a new, working one."""
    from teleseg.cloud.bank import load_bank
    from teleseg.recognition import calibrate

    seen = _spied_beside(monkeypatch, kill=True)
    argv = _cos_folder(tmp_path)
    assert main(argv) == 0
    assert len(seen) == 1 and callable(seen[0])
    assert "ended abruptly: calibrating in this process" in capsys.readouterr().err
    assert load_bank(tmp_path / "b.tsb").calibration == _calibrated_here(tmp_path, argv)
    assert calibrate.process_pool().submit(int, "7").result() == 7


def test_plot_writes_the_figures(tmp_path, capsys):
    bank = tmp_path / "b.tsb"
    assert main(["train", "--data", "generated:2", "--n-train", "4", "--n-states", "5",
                 "--max-iter", "3", "--out", str(bank)]) == 0
    capsys.readouterr()
    assert main(["plot", str(bank), "--n-train", "4", "--out", str(tmp_path / "f"),
                 "--letters", "A", "B"]) == 0
    names = {p.name for p in (tmp_path / "f").iterdir()}
    assert {"fig4_gmm_alphabet.png", "fig5_hsmm_A.png", "segments_B.png"} <= names


def test_demo_runs_a_teleoperation_session_on_the_embedded_default(tmp_path, capsys):
    assert main(["demo", "--data", "generated", "--letters", "B", "O", "--out",
                 str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "Cloud: training" in out and (tmp_path / "bank.tsb").exists()
    rows = [line for line in out.splitlines() if line.startswith(("| B |", "| O |"))]
    assert len(rows) == 8  # 2 letters x (direct, I, II, III)
    assert all(line.split("|")[-2].strip() == "0" for line in rows)  # no limit violations
    assert (tmp_path / "teleop_paths.png").stat().st_size > 10_000


def test_the_command_as_a_process_writes_a_whole_bank(tmp_path):
    """``python -m teleseg.cli.main`` (the console script's run(): main, then the objects
    frozen out of the last garbage collections) exits 0 with the bank written whole."""
    import subprocess
    import sys

    from teleseg.cloud.bank import load_bank

    out = tmp_path / "b.tsb"
    done = subprocess.run([sys.executable, "-m", "teleseg.cli.main", "train", "--data",
                           "generated:3", "--n-train", "4", "--n-states", "4", "--max-iter",
                           "2", "--no-calibrate", "--out", str(out)], capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"wrote {out}" in done.stdout and len(load_bank(out).labels) == 26
