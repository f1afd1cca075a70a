"""`teleseg bench writers --quick`: the documented records and targets, on the generator and
on a --train/--test pair of CSV folders."""

from __future__ import annotations

import json

import pytest

from teleseg.bench import writers as wb
from teleseg.data.writers import generate_writers, write_writers_folder

KEYS = {"study", "split", "model", "adapted_after", "recorded_per_letter", "placed", "kind",
        "gate", "n_sequences"}


def _check(rec, studies=("writers", "placement", "outofbank")):
    assert rec["schema"] == wb.SCHEMA and rec["meta"]["quick"] is True
    assert {r["study"] for r in rec["records"]} == set(studies)
    if "writers" in studies:
        after = {r["adapted_after"] for r in rec["records"] if r["model"] == "relative"}
        assert after == set(wb.ADAPTED_AFTER)
        assert {r["recorded_per_letter"] for r in rec["records"]} == {0, *wb.RECORDED}
    if "placement" in studies:  # unplaced and placed, the scale-invariant model too
        pl = {(r["model"], r["placed"]) for r in rec["records"] if r["study"] == "placement"}
        assert pl == {(m, p) for m in ("absolute", "relative", "scaled") for p in (False, True)}
    if "outofbank" in studies:  # the open-set trade-off curve, on test and in the CV
        curve = [r for r in rec["records"] if "min_progress" in r]
        assert {r["split"] for r in curve} == {"inbank", "outofbank", "scribble", "pause",
                                              "cv-heldout"}
        assert "min_progress" in rec["meta"]
    for r in rec["records"]:
        assert KEYS <= set(r)
        if r["kind"] == "length":
            assert 0.0 <= r["recognition_error"] <= 1.0
        else:
            assert 0.0 <= r["wrong_commit_share"] + r["no_commit_share"] <= 1.0 + 1e-12
    assert rec["targets"] and all({"name", "passed", "value", "limit"} <= set(t)
                                  for t in rec["targets"])
    assert {t["name"].split(" ")[0] for t in rec["targets"]} <= {
        *(["unseen", "3"] if "writers" in studies else []),
        *(["placement"] if "placement" in studies else []),
        *(["letters"] if "outofbank" in studies else [])}


def test_quick_on_the_generator(tmp_path, capsys):
    assert wb.main(["--quick", "--json", str(tmp_path / "w.json")]) == 0
    _check(json.loads((tmp_path / "w.json").read_text()))
    out = capsys.readouterr().out
    assert "| study | split | model |" in out and ("PASS" in out or "FAIL" in out)


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    assert wb.main(["--train", str(tmp_path / "nope"), "--test", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and err.count("\n") == 1
    with pytest.raises(SystemExit) as e:
        wb.main(["--quick", "--studies", "writers,nope"])
    assert e.value.code == 2 and "nope" in capsys.readouterr().err


def test_quick_on_train_and_test_folders(tmp_path):
    write_writers_folder(generate_writers(range(3), 3, "ABC", seed=4), tmp_path / "tr")
    write_writers_folder(generate_writers(range(50, 52), 3, "ABC", seed=4), tmp_path / "te")
    out = tmp_path / "out"
    assert wb.main(["--quick", "--train", str(tmp_path / "tr"), "--test", str(tmp_path / "te"),
                    "--out", str(out), "--studies", "placement,outofbank"]) == 0
    rec = json.loads((out / "writers_bench.json").read_text())
    _check(rec, ("placement", "outofbank"))
    assert rec["meta"]["unseen_writers"] == ["w50", "w51"]
    assert (out / "writers_bench.md").read_text().startswith("# teleseg bench writers")


def test_the_recognition_bench_hands_study_writers_over(tmp_path, capsys):
    from teleseg.bench import recognition

    assert recognition.main(["--study", "writers", "--train", str(tmp_path / "nope"),
                             "--test", str(tmp_path)]) == 2
    assert "nope" in capsys.readouterr().err
