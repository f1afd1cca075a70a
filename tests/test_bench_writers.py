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
    assert rec["targets"] and all({"name", "passed", "value", "limit", "source"} <= set(t)
                                  for t in rec["targets"])
    assert {t["name"].split(" ")[0].rstrip(":") for t in rec["targets"]} <= {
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


# the out-of-bank curve measured on seed 0 (reports/old2/writers.md): min_progress ->
# (left-out letters' wrong commits, in-bank wrong, in-bank without a commit, median commit %)
MEASURED_CURVE = {0.0: (0.333, 0.017, 0.050, 52.0), 0.7: (0.153, 0.004, 0.054, 70.0),
                  0.8: (0.069, 0.0, 0.067, 80.0), 0.9: (0.069, 0.0, 0.100, 90.0),
                  1.0: (0.0, 0.0, 0.479, 100.0)}


def _outofbank_records(curve, chosen):
    def rec(split, wrong, none, median, **kw):
        return dict(study="outofbank", split=split, model="absolute", adapted_after=0,
                    recorded_per_letter=0, placed=False, kind="commit", gate=True,
                    n_sequences=100, wrong_commit_share=wrong, no_commit_share=none,
                    median_commit_pct=median, **kw)

    recs = []
    for p, (out, in_wrong, in_none, median) in curve.items():
        recs.append(rec("outofbank", out, 1.0 - out, 60.0, min_progress=p))
        recs.append(rec("inbank", in_wrong, in_none, median, min_progress=p))
    out, in_wrong, in_none, median = curve[0.0]  # the gate alone
    recs += [rec("outofbank", out, 1.0 - out, 56.0), rec("inbank", in_wrong, in_none, median)]
    return {"records": recs, "meta": {"min_progress": chosen}}


def test_out_of_bank_target_fails_when_the_wait_swallows_the_letter():
    """The measured situation: the wait the cross-validation chose (1.0) has 0 wrong commits
    on the left-out letters, but the in-bank letters then commit at the pen-up or not at all:
    the target fails, and says which parts."""
    t = wb.evaluate_targets(_outofbank_records(MEASURED_CURVE, 1.0))
    waited = [x for x in t if "min_progress 1.0" in x["name"]]
    assert len(waited) == 1 and not waited[0]["passed"]
    parts = {p["name"]: p["passed"] for p in waited[0]["parts"]}
    assert parts == {wb.T_OUT_WRONG.text: True, wb.T_IN_COMMITTED.text: False,
                     wb.T_IN_WRONG.text: True, wb.T_IN_BEFORE_END.text: False}
    assert waited[0]["value"] == 0.0  # the old line's PASS, now one part of a FAIL
    # the measured bound: at best 6.9 % wrong while the in-bank letters keep committing
    assert wb.open_set_bound(_outofbank_records(MEASURED_CURVE, 1.0)["records"]) == (0.8, 0.069)
    assert "0.069 wrong at best (min_progress 0.8" in waited[0]["detail"]
    gate_only = [x for x in t if x["name"].startswith("letters not in the bank (absolute, gate)")]
    assert len(gate_only) == 1 and not gate_only[0]["passed"]
    lines = wb.target_lines(t)
    assert any(line.startswith("FAIL: letters not in the bank (absolute, gate, the wait")
               for line in lines)
    assert "    FAIL: in bank: letters committed >= 80 % (0.521) [goal, issue 13 §4]" in lines
    # every line says PASS or FAIL and its source
    assert all(line.startswith(("PASS: ", "FAIL: ", "    pass: ", "    FAIL: ")) and
               "[" in line and "]" in line for line in lines)


def test_out_of_bank_target_passes_when_every_part_does():
    good = {**MEASURED_CURVE, 0.8: (0.008, 0.0, 0.1, 80.0)}
    t = wb.evaluate_targets(_outofbank_records(good, 0.8))
    waited = [x for x in t if "min_progress 0.8" in x["name"]]
    assert waited[0]["passed"] and all(p["passed"] for p in waited[0]["parts"])
    # one part short is enough to fail: the in-bank letters commit at 96 % of the letter
    late = {**good, 0.8: (0.008, 0.0, 0.1, 96.0)}
    t = wb.evaluate_targets(_outofbank_records(late, 0.8))
    assert not [x for x in t if "min_progress 0.8" in x["name"]][0]["passed"]
