"""The Fig. 7 recognition benchmark: quick runs write the documented layout; its fast paths
(vectorised commit rules, one-pass hmmlearn prefix scores, vectorised open-end DTW) equal the
reference implementations."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from teleseg.bench import recognition as rb
from teleseg.bench.baselines import hmmlearn_models
from teleseg.data.letters2d import available

RECORD_KEYS = {
    "method", "split", "condition", "fraction", "prefix_samples", "n_sequences",
    "recognition_error", "top3_error", "synthesis_error", "synthesis_error_correct",
    "synthesis_error_wrong", "n_correct", "n_wrong", "recognition_error_ci_lo",
    "recognition_error_ci_hi", "synthesis_error_edge", "synthesis_error_edge_correct",
    "synthesis_error_edge_wrong",
}
RANDOM_KEYS = {
    "method", "split", "condition", "fraction", "prefix_samples", "n_splits",
    "recognition_error", "ci_low", "ci_high", "recognition_error_by_split",
}
COMMIT_KEYS = {
    "method", "split", "condition", "rule", "window", "threshold", "n_sequences",
    "wrong_commit_share", "no_commit_share", "wrong_among_commits", "median_commit_pct",
    "mean_commit_pct",
}


def _check_layout(rec: dict, n_letters: int) -> None:
    assert rec["schema"] == rb.SCHEMA
    assert set(rec) >= {"meta", "records", "commit", "targets"}
    meta = rec["meta"]
    assert meta["quick"] is True and meta["n_letters"] == n_letters
    fr = meta["fractions"]
    assert fr == list(rb.QUICK_FRACTIONS)
    methods = {r["method"] for r in rec["records"]}
    assert {"teleseg", "teleseg-noiseaware-on-clean", "dtw"} <= methods
    seen = set()
    for r in rec["records"]:
        if r["split"] == "random":  # the mean over the random splits: checked on its own
            assert set(r) == RANDOM_KEYS
            assert r["ci_low"] - 1e-12 <= r["recognition_error"] <= r["ci_high"] + 1e-12
            assert len(r["recognition_error_by_split"]) == r["n_splits"] >= 2
            assert r["recognition_error"] == pytest.approx(np.mean(
                r["recognition_error_by_split"]))
            continue
        assert set(r) == RECORD_KEYS
        assert r["split"] in rb.SPLITS and r["condition"] in rb.CONDITIONS
        assert 0.0 <= r["fraction"] <= 1.0
        assert 0.0 <= r["recognition_error"] <= 1.0
        assert 0.0 <= r["top3_error"] <= r["recognition_error"] + 1e-12
        assert r["n_correct"] + r["n_wrong"] == r["n_sequences"]
        assert (r["recognition_error_ci_lo"] - 1e-12 <= r["recognition_error"]
                <= r["recognition_error_ci_hi"] + 1e-12)
        if r["fraction"] == 0.0:  # no data: the uniform prior, by definition
            assert r["recognition_error"] == pytest.approx(1 - 1 / n_letters)
            assert r["synthesis_error"] is None
        if r["fraction"] == 1.0 or not r["method"] == "teleseg":
            assert r["synthesis_error"] is None
            assert r["synthesis_error_correct"] is None
            assert r["synthesis_error_edge"] is None
        elif r["fraction"] > 0:
            assert r["synthesis_error"] is not None and 0.0 <= r["synthesis_error"] < 100.0
            assert 0.0 <= r["synthesis_error_edge"] < 100.0
        if r["method"] == "teleseg-noiseaware-on-clean" or r["method"] == "hmmlearn-noiseaware":
            assert r["condition"] == ("clean" if "clean" in r["method"] else "noisy")
        seen.add((r["method"], r["split"], r["condition"], r["fraction"]))
    assert len(seen) == sum(r["split"] != "random" for r in rec["records"])  # one each
    for m in ("teleseg", "dtw"):
        for s in rb.SPLITS:
            for c in rb.CONDITIONS:
                assert {f for (mm, ss, cc, f) in seen if (mm, ss, cc) == (m, s, c)} == set(fr)
    n_rules = len(rb.WINDOWS) + len(rb.THRESHOLDS) * len(rb.THRESHOLD_WINDOWS)
    by = {}
    for c in rec["commit"]:
        assert set(c) == COMMIT_KEYS
        assert c["rule"] in ("window", "threshold")
        assert 0.0 <= c["wrong_commit_share"] <= 1.0 and 0.0 <= c["no_commit_share"] <= 1.0
        if c["median_commit_pct"] is not None:
            assert 0.0 < c["median_commit_pct"] <= 100.0
        by.setdefault(c["method"], []).append(c)
    assert len(by["teleseg"]) == n_rules * 4
    assert len(by["dtw"]) == len(rb.WINDOWS) * 4  # no posterior, no threshold rules
    for t in rec["targets"]:
        assert {"name", "source", "passed", "value", "limit", "detail"} <= set(t)
        assert isinstance(t["passed"], bool)
    if meta["checks"]["hmmlearn_prefix_vs_score_max_abs"] is not None:
        assert meta["checks"]["hmmlearn_prefix_vs_score_max_abs"] < 1e-6
    if meta["checks"]["dtw_vs_dtw_python_max_abs"] is not None:
        assert meta["checks"]["dtw_vs_dtw_python_max_abs"] < 1e-4


@pytest.mark.skipif(not available(rb.default_data_root()), reason="2Dletters not on this machine")
def test_quick_2dletters(tmp_path, capsys):
    out = tmp_path / "r.json"
    assert rb.main(["--quick", "--json", str(out), "--csv", str(tmp_path / "r.csv"),
                    "--out", str(tmp_path / "fig")]) == 0
    text = capsys.readouterr().out
    assert "| method | split | condition |" in text
    rec = json.loads(out.read_text())
    verdicts = [ln for ln in text.splitlines() if ln.startswith(("PASS: ", "FAIL: "))]
    assert [ln.startswith("PASS") for ln in verdicts] == [t["passed"] for t in rec["targets"]]
    assert all(t["name"] in ln for t, ln in zip(rec["targets"], verdicts, strict=True))
    _check_layout(rec, rb.QUICK_LETTERS)
    assert rec["meta"]["dataset"].startswith("2Dletters")
    # seeded random splits beside the paper's: the mean over them for every method the
    # targets compare, both conditions, every fraction; the targets count over them
    rnd = {(r["method"], r["condition"], r["fraction"]) for r in rec["records"]
           if r["split"] == "random"}
    assert rnd == {(m, c, f) for m in ("teleseg", "hmmlearn", "dtw") for c in rb.CONDITIONS
                   for f in rb.QUICK_FRACTIONS}
    assert rec["meta"]["random_splits"]["n_splits"] == rb.QUICK_RANDOM_SPLITS
    assert any("mean over random splits" in t["name"] for t in rec["targets"])
    assert "Random splits (2 seeded splits" in text
    # the tempo study: every quick tempo x duration scale x fraction, the table printed
    cal = rec["meta"]["duration_scales"]["clean"]
    runs = {(1.0, "fixed"), (cal, "fixed"), (cal, "adapted")}
    assert {(r["tempo"], r["duration_scale"], r["tempo_model"], r["fraction"])
            for r in rec["tempo"]} == {
        (t, k, m, f) for t in rb.QUICK_TEMPOS for k, m in runs for f in rb.TEMPO_FRACTIONS}
    assert all(0.0 <= r["recognition_error"] <= 1.0 for r in rec["tempo"])
    assert "| x1 (fitted) |" in text and "tempo x1.25" in text
    assert "tempo from the letters before) |" in text
    assert {(c["tempo"], c["duration_scale"], c["tempo_model"]) for c in rec["tempo_commit"]} \
        == {(t, k, m) for t in rb.QUICK_TEMPOS for k, m in runs}
    for c in rec["tempo_commit"]:
        assert 0.0 <= c["wrong_commit_share"] + c["no_commit_share"] <= 1.0
        assert c["median_commit_pct"] is None or 0.0 < c["median_commit_pct"] <= 100.0
        assert (c["window"], c["threshold"]) == (10, 0.99)
        if c["wrong_among_commits"] is not None:
            done = 1.0 - c["no_commit_share"]
            assert c["wrong_among_commits"] * done == pytest.approx(c["wrong_commit_share"])
    assert "The calibrated commit rule at each speed" in text
    # the adaptation recognizes at the operator's speed: after the first letter, every
    # letter drawn a quarter faster is recognized with the models of (about) 1.25
    for r in rec["tempo"]:
        want = 1.0 if r["tempo_model"] == "fixed" else r["tempo"]
        assert r["tempo_estimate_median"] == pytest.approx(want, rel=0.02)
    # at the demonstrations' own speed the study is the main run's recognizer
    main_err = {r["fraction"]: r["recognition_error"] for r in rec["records"]
                if (r["method"], r["split"], r["condition"]) == ("teleseg", "heldout", "clean")}
    for r in rec["tempo"]:
        if r["tempo"] == 1.0 and r["duration_scale"] == cal:  # adapted too: tempo 1 found
            assert r["recognition_error"] == pytest.approx(main_err[r["fraction"]], abs=1e-12)
    rows = list(csv.DictReader(open(tmp_path / "r.csv")))
    assert len(rows) == len(rec["records"])
    assert len(list(csv.DictReader(open(tmp_path / "r_commit.csv")))) == len(rec["commit"])
    for name in ("recognition_bench.md", "recognition_bench.json", "recognition_bench.csv",
                 "recognition_bench_commit.csv", "fig7_II_heldout.png", "fig7_III_heldout.png",
                 "fig7_II_insample.png", "fig7_III_insample.png"):
        assert (tmp_path / "fig" / name).stat().st_size > 0, name


def test_quick_folder(tmp_path):
    from teleseg.data.folder import write_folder
    from teleseg.data.generator import generate_dataset

    write_folder(generate_dataset(letters="ABC", n_demos=4, n_samples=200, seed=1),
                 tmp_path / "train")
    write_folder(generate_dataset(letters="ABC", n_demos=2, n_samples=200, seed=2),
                 tmp_path / "test")
    out = tmp_path / "r.json"
    assert rb.main(["--quick", "--jobs", "1", "--seed", "3", "--train", str(tmp_path / "train"),
                    "--test", str(tmp_path / "test"), "--json", str(out)]) == 0
    rec = json.loads(out.read_text())
    _check_layout(rec, 3)
    assert rec["meta"]["n_test_demos"] == {"heldout": 6, "insample": 12}
    assert rec["meta"]["seed"] == 3
    noisy = [r for r in rec["records"] if r["condition"] == "noisy" and r["method"] == "teleseg"]
    assert {r["n_sequences"] for r in noisy} == {6 * rb.N_DRAWS, 12 * rb.N_DRAWS}
    # the tempo study on the user's own data, too (--jobs 1: inline)
    assert {r["tempo"] for r in rec["tempo"]} == set(rb.QUICK_TEMPOS)
    assert all(r["n_sequences"] == 6 for r in rec["tempo"])
    # worker processes started by spawn (nothing inherited from the parent) give the same
    # records as the inline run
    out2 = tmp_path / "r2.json"
    assert rb.main(["--quick", "--jobs", "2", "--start-method", "spawn", "--seed", "3",
                    "--train", str(tmp_path / "train"), "--test", str(tmp_path / "test"),
                    "--json", str(out2)]) == 0
    rec2 = json.loads(out2.read_text())
    assert rec2["meta"]["jobs"] == 2
    for key in ("records", "commit", "tempo", "tempo_commit", "targets"):
        assert rec2[key] == rec[key], key


def test_bad_arguments(capsys):
    with pytest.raises(SystemExit):
        rb.main(["--train", "x"])
    with pytest.raises(SystemExit):
        rb.main(["--data", "x", "--train", "a", "--test", "b"])
    with pytest.raises(SystemExit) as exc:  # checked before any work
        rb.main(["--data", "/nonexistent/folder"])
    assert exc.value.code == 2
    assert "no such folder" in capsys.readouterr().err


def test_commit_points_equal_commit_rule():
    from teleseg.recognition import CommitRule

    rng = np.random.default_rng(0)
    M, T = 40, 60
    # letters that switch rarely, so that windows fire at various samples
    top = np.cumsum(rng.random((M, T)) < 0.08, axis=1) % 3
    ptop = rng.uniform(0.5, 1.0, (M, T))
    for window, th in ((1, None), (5, None), (10, None), (1, 0.9), (5, 0.95), (70, None)):
        letter, when = rb.commit_points(top, ptop, window, th)
        for m in range(M):
            rule = CommitRule(window=window, threshold=th)
            for t in range(T):
                rule.update(top[m, t], ptop[m, t])
            assert letter[m] == (-1 if rule.committed is None else rule.committed)
            assert when[m] == (0 if rule.commit_t is None else rule.commit_t)


def test_dtw_prefix_costs_equal_dtw_python():
    dtw_mod = pytest.importorskip("dtw")
    rng = np.random.default_rng(1)
    Q = np.cumsum(rng.normal(size=(2, 15, 3)), axis=1)
    R = np.cumsum(rng.normal(size=(3, 12, 3)), axis=1)
    cost = rb.dtw_prefix_costs(Q, R)
    assert cost.shape == (2, 15, 3)
    for q in range(2):
        for p in range(3):
            for i in (0, 3, 8, 14):
                ref = dtw_mod.dtw(Q[q, :i + 1], R[p], step_pattern=dtw_mod.asymmetric,
                                  open_end=True, distance_only=True).distance
                assert cost[q, i, p] == pytest.approx(ref, rel=1e-4, abs=1e-4)


def test_hmmlearn_prefix_loglik_equals_score():
    pytest.importorskip("hmmlearn")
    rng = np.random.default_rng(2)
    K, D, T = 3, 2, 20
    params = []
    for _ in range(2):
        A = np.eye(K) * 0.8 + np.eye(K, k=1) * 0.2
        A[-1, -1] = 1.0
        cov = np.stack([np.eye(D) * rng.uniform(0.5, 2.0) for _ in range(K)])
        params.append((np.eye(K)[0], A, rng.normal(size=(K, D)), cov, 0))
    models = hmmlearn_models(params)
    X = rng.normal(size=(2, T, D))
    lp = rb.hmmlearn_prefix_loglik(models, X)
    for m in range(2):
        for j in range(2):
            for t in (1, 7, T):
                assert lp[m, t - 1, j] == pytest.approx(models[j].score(X[m, :t]), abs=1e-9)


def test_bootstrap_interval_resamples_whole_demonstrations():
    rng = np.random.default_rng(0)
    # 40 demonstrations, 3 draws each; half of the demonstrations are wrong in every draw
    groups = np.tile(np.arange(40), 3)
    wrong = np.tile(np.arange(40) < 20, 3)[:, None]
    lo, hi = rb.bootstrap_ci(wrong, groups, seed=1)[0]
    assert lo < 0.5 < hi
    # the draws of a demonstration are one sample, not three: the interval is as wide as for
    # 40 independent sequences, not for 120
    lo1, hi1 = rb.bootstrap_ci(wrong[:40], groups[:40], seed=1)[0]
    assert hi - lo == pytest.approx(hi1 - lo1, rel=0.15)
    # no error anywhere: the interval is the point
    assert rb.bootstrap_ci(np.zeros((30, 2), bool), np.arange(30)).tolist() == [[0, 0], [0, 0]]
    # a random independent case: the interval covers the rate
    w = rng.random((200, 1)) < 0.1
    lo, hi = rb.bootstrap_ci(w, np.arange(200))[0]
    assert lo <= w.mean() <= hi


def test_paired_interval_of_teleseg_minus_the_better_baseline():
    n = 60
    y = np.zeros(n, int)
    groups = np.arange(n)

    def res_of(wrong):
        return {"pred": np.where(wrong, 1, 0)[:, None]}

    ours = np.arange(n) < 12  # 12 wrong
    dtw = np.arange(n) < 6  # 6 wrong, all among ours: the difference is +0.1 exactly per draw
    hml = np.arange(n) < 30
    res = {"meta": {"fractions": [0.4], "seed": 0},
           "_raw": {("teleseg", "heldout", "clean"): (res_of(ours), y),
                    ("dtw", "heldout", "clean"): (res_of(dtw), y),
                    ("hmmlearn", "heldout", "clean"): (res_of(hml), y)},
           "_groups": {("heldout", "clean"): groups}}
    lo, hi = rb._paired_interval(res, "clean", 0.4)
    assert 0.0 < lo < 0.1 < hi  # against dtw (the better one), not hmmlearn
    assert rb._paired_interval({"meta": res["meta"]}, "clean", 0.4) is None
