"""The commit study: vectorised commit rules (the paper's window rule and posterior
thresholds) over whole recognition runs, and the best rule among them."""

from __future__ import annotations

import numpy as np

WINDOWS = (10, 20, 30, 40, 50, 60)
THRESHOLDS = (0.9, 0.99, 0.999, 0.9999)
THRESHOLD_WINDOWS = (1, 5)
TARGET_WRONG_COMMITS = 0.01


def commit_points(top: np.ndarray, ptop: np.ndarray | None, window: int,
                  threshold: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised :class:`~teleseg.recognition.CommitRule` over sequences.

    ``top`` (M, T) most likely letter after each sample, ``ptop`` (M, T) its posterior. Returns
    the committed letter (-1: none) and the number of samples seen at the commit (0: none).
    """
    M, T = top.shape
    run = np.zeros(M, dtype=int)
    prev = np.full(M, -1)
    when = np.zeros(M, dtype=int)
    letter = np.full(M, -1)
    for t in range(T):
        cur = top[:, t]
        run = np.where(cur == prev, run + 1, 1)
        prev = cur
        ok = (run >= window) & (when == 0)
        if threshold is not None:
            ok &= ptop[:, t] >= threshold
        when[ok] = t + 1
        letter[ok] = cur[ok]
    return letter, when


def commit_rules(has_posterior: bool) -> list[tuple[str, int, float | None]]:
    rules = [("window", w, None) for w in WINDOWS]
    if has_posterior:
        rules += [("threshold", w, th) for th in THRESHOLDS for w in THRESHOLD_WINDOWS]
    return rules


def commit_records(method, split, cond, top, ptop, y) -> list[dict]:
    out = []
    T = top.shape[1]
    for rule, w, th in commit_rules(ptop is not None):
        letter, when = commit_points(top, ptop, w, th)
        done = when > 0
        wrong = done & (letter != y)
        pct = 100.0 * when[done] / T
        n = len(y)
        out.append({
            "method": method, "split": split, "condition": cond, "rule": rule, "window": w,
            "threshold": th, "n_sequences": int(n),
            "wrong_commit_share": float(wrong.sum() / n),
            "no_commit_share": float((~done).sum() / n),
            "wrong_among_commits": float(wrong.sum() / done.sum()) if done.any() else None,
            "median_commit_pct": float(np.median(pct)) if done.any() else None,
            "mean_commit_pct": float(np.mean(pct)) if done.any() else None,
        })
    return out


def best_rule(recs: list[dict]) -> dict | None:
    """Earliest median commit point among rules with <= 1 % wrong commits among commits."""
    ok = [r for r in recs if r["wrong_among_commits"] is not None
          and r["wrong_among_commits"] <= TARGET_WRONG_COMMITS]
    if not ok:
        return None
    return min(ok, key=lambda r: (r["median_commit_pct"], r["no_commit_share"]))
