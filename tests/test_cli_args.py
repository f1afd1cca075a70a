"""Every command checks its arguments before any work: one line on stderr naming the problem,
exit status 2, no traceback (issue 12, section 4)."""

from __future__ import annotations

import pytest

from teleseg.cli.main import main


def _fails(capsys, argv, *words):
    """``teleseg argv`` exits 2 with one stderr line holding ``words``: before any work (the
    commands report their progress on stderr, so one line means nothing started; the tests
    check that no output was written)."""
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own exit
        code = exc.code
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code == 2, (argv, code, err)
    assert len(lines) == 1, (argv, err)
    assert "Traceback" not in err and "error" in lines[0], err
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


@pytest.fixture(scope="module")
def bank_file(tmp_path_factory):
    from teleseg.cloud.bank import save_bank
    from teleseg.cloud.train import TrainConfig, train_bank
    from teleseg.data.generator import generate_dataset

    ds = generate_dataset(letters="ABC", n_demos=4, n_samples=80, seed=1)
    path = tmp_path_factory.mktemp("bank") / "abc.tsb"
    save_bank(train_bank(ds, TrainConfig(n_states=4, max_iter=3)), path)
    return path


@pytest.mark.parametrize("extra, words", [
    (["--n-states", "0"], ("--n-states", "integer >= 1", "'0'")),
    (["--n-states", "ten"], ("--n-states", "not an integer")),
    (["--max-iter", "-3"], ("--max-iter",)),
    (["--reg", "0"], ("--reg", "> 0")),
    (["--dt", "nan"], ("--dt", "finite")),
    (["--features", "pos,jerk"], ("--features", "jerk")),
    (["--n-train", "0"], ("--n-train",)),
])
def test_train_checks_its_numbers(tmp_path, capsys, extra, words):
    _fails(capsys, ["train", "--data", "generated", "--out", str(tmp_path / "b.tsb"), *extra],
           *words)
    assert not (tmp_path / "b.tsb").exists()


def test_train_checks_data_and_out(tmp_path, capsys):
    out = str(tmp_path / "b.tsb")
    _fails(capsys, ["train", "--data", str(tmp_path / "nope"), "--out", out], "nope",
           "no such folder")
    _fails(capsys, ["train", "--data", "generated:x", "--out", out], "seed")
    (tmp_path / "afile").write_text("")
    _fails(capsys, ["train", "--data", "generated", "--out", str(tmp_path / "afile" / "b.tsb")],
           "--out", "not a folder")
    _fails(capsys, ["train", "--data", "generated", "--out", str(tmp_path)], "a folder")
    # more training demonstrations than the data has: named before any training
    _fails(capsys, ["train", "--data", "generated", "--n-train", "40", "--out", out],
           "cannot hold out")


def test_inspect_and_plot_check_paths_and_letters(tmp_path, capsys, bank_file):
    _fails(capsys, ["inspect", str(tmp_path / "missing.tsb")], "no such file", "missing.tsb")
    _fails(capsys, ["plot", str(tmp_path / "missing.tsb")], "no such file")
    _fails(capsys, ["plot", str(bank_file), "--letters", "A", "Q", "--out", str(tmp_path)],
           "Q", "not in the bank")
    assert not any(tmp_path.glob("*.png"))


def test_demo_checks_letters_scenario_and_speedup_before_training(tmp_path, capsys):
    base = ["demo", "--data", "generated", "--out", str(tmp_path)]
    _fails(capsys, base + ["--letters", "B", "b", "7"], "b 7", "not in the data")
    _fails(capsys, base + ["--scenario", "mars-earth"], "--scenario", "unknown scenario")
    _fails(capsys, base + ["--scenario", "paper-9"], "paper's delays")
    for bad, why in (("0.5", ">= 1"), ("0", ">= 1"), ("-2", ">= 1"), ("inf", "finite"),
                     ("fast", "not a number")):
        _fails(capsys, base + ["--speedup", bad], "--speedup", why)
    _fails(capsys, base + ["--n-train", "0"], "--n-train")
    assert not (tmp_path / "bank.tsb").exists()  # nothing was trained


def test_live_nodes_check_before_starting_anything(tmp_path, capsys, bank_file):
    out = tmp_path / "live"
    _fails(capsys, ["live", "--bank", str(tmp_path / "none.tsb"), "--out", str(out)],
           "no such file")
    _fails(capsys, ["live", "--bank", str(bank_file), "--letters", "A", "Z", "--out", str(out)],
           "Z", "not in the bank")
    _fails(capsys, ["live", "--data", "generated", "--letters", "ab", "--out", str(out)],
           "ab", "not in the data")
    _fails(capsys, ["live", "--scenario", "moon", "--out", str(out)], "unknown scenario")
    _fails(capsys, ["live", "--protocols", "II,IV", "--out", str(out)], "IV")
    _fails(capsys, ["live", "--deadman", "0", "--out", str(out)], "--deadman")
    assert not out.exists()  # no node was started (run_live makes the folder first)
    _fails(capsys, ["cloud", "--bank", str(tmp_path / "none.tsb")], "no such file")
    _fails(capsys, ["cloud", "--data", str(tmp_path / "none")], "no such folder")
    _fails(capsys, ["edge", "--deadman", "-1"], "--deadman")
    _fails(capsys, ["edge", "--scenario", "moon"], "unknown scenario")
    _fails(capsys, ["remote", "--demo", "-1"], "--demo", ">= 0")


def test_benchmarks_check_their_options(tmp_path, capsys):
    _fails(capsys, ["bench", "speed", "--data", str(tmp_path / "nope")], "no such folder")
    _fails(capsys, ["bench", "recognition", "--data", str(tmp_path / "nope")], "no such folder")
    _fails(capsys, ["bench", "recognition", "--jobs", "0"], "--jobs")
    _fails(capsys, ["bench", "recognition", "--train", str(tmp_path / "a"), "--test",
                    str(tmp_path / "b")], "no such folder")
    _fails(capsys, ["bench", "latency", "--workers", "0"], "--workers")
    _fails(capsys, ["bench", "latency", "--plants", "integrator,robot"], "robot")
    _fails(capsys, ["bench", "latency", "--bank", str(tmp_path / "x.tsb")], "no such file")
    _fails(capsys, ["bench", "latency", "--control-hz", "0"], "--control-hz")
    _fails(capsys, ["bench", "nope"], "invalid choice")


def test_unknown_command_and_option_are_one_line(capsys):
    _fails(capsys, ["fly"], "invalid choice")
    _fails(capsys, ["train", "--data", "generated", "--out", "x.tsb", "--colour", "red"],
           "--colour")
