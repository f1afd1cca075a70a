"""Statistics of the recognition benchmark: per-fraction error records and bootstrap
intervals over test demonstrations (paired ones for differences between methods)."""

from __future__ import annotations

import numpy as np

from .methods import Chunk


def _merge(chunks: list[Chunk]) -> dict:
    chunks = sorted(chunks, key=lambda c: c.lo)
    cat = {name: np.concatenate([getattr(c, name) for c in chunks])
           for name in ("pred", "rank", "top")}
    cat["synth"] = None if chunks[0].synth is None else np.concatenate([c.synth
                                                                        for c in chunks])
    cat["synth_edge"] = None if chunks[0].synth_edge is None else np.concatenate(
        [c.synth_edge for c in chunks])
    cat["ptop"] = None if chunks[0].ptop is None else np.concatenate([c.ptop for c in chunks])
    return cat


def _mean_or_none(a) -> float | None:
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else None


N_BOOTSTRAP = 2000
"""Bootstrap resamples of the test demonstrations for the error intervals."""


def bootstrap_ci(wrong: np.ndarray, groups: np.ndarray, seed: int = 0,
                 n_boot: int = N_BOOTSTRAP) -> np.ndarray:
    """95 % percentile intervals of error rates, resampling whole demonstrations.

    ``wrong`` (N, F) booleans (or any per-sequence values, e.g. the difference of two
    methods' errors on the same sequences, for a paired interval), ``groups`` (N,) the
    demonstration of each sequence (its noise draws are not independent of each other, so a
    demonstration is resampled with all of its draws). Returns (F, 2): lower and upper bound of
    the mean over sequences.
    """
    ids, g = np.unique(groups, return_inverse=True)
    sums = np.zeros((len(ids), wrong.shape[1]))
    np.add.at(sums, g, wrong.astype(float))
    counts = np.bincount(g, minlength=len(ids)).astype(float)
    w = np.random.default_rng(seed).multinomial(len(ids), np.full(len(ids), 1.0 / len(ids)),
                                                size=n_boot).astype(float)
    err = (w @ sums) / (w @ counts)[:, None]  # (B, F)
    return np.percentile(err, [2.5, 97.5], axis=0).T


def length_records(method, split, cond, res, y, fractions, tl, n_letters,
                   groups: np.ndarray | None = None, seed: int = 0) -> list[dict]:
    """One record per fraction; ``groups`` (the demonstration of each sequence) adds
    ``recognition_error_ci_lo`` and ``_ci_hi``, a 95 % bootstrap interval over
    demonstrations."""
    out = []
    ci = None
    if groups is not None:
        pred = np.asarray(res["pred"])
        ci = bootstrap_ci(pred != np.asarray(y)[:, None], groups, seed)
    for i, (f, t) in enumerate(zip(fractions, tl, strict=True)):
        n = len(y)
        if t == 0:
            rec_err, top3 = 1.0 - 1.0 / n_letters, 1.0 - min(3, n_letters) / n_letters
            correct = np.zeros(n, bool)
        else:
            correct = res["pred"][:, i] == y
            rec_err = float(1.0 - correct.mean())
            top3 = float((res["rank"][:, i] >= 3).mean())
        s = res["synth"][:, i] if res["synth"] is not None else None
        se = res["synth_edge"][:, i] if res.get("synth_edge") is not None else None
        defined = s is not None and 0 < t < len(res["top"][0])
        edge = se is not None and defined
        out.append({
            "method": method, "split": split, "condition": cond, "fraction": float(f),
            "prefix_samples": int(t), "n_sequences": int(n),
            "recognition_error": float(rec_err), "top3_error": float(top3),
            "synthesis_error": _mean_or_none(s) if defined else None,
            "synthesis_error_correct": _mean_or_none(s[correct]) if defined else None,
            "synthesis_error_wrong": _mean_or_none(s[~correct]) if defined else None,
            # the same on the path the Edge takes (its timeline, its horizon: edgepath)
            "synthesis_error_edge": _mean_or_none(se) if edge else None,
            "synthesis_error_edge_correct": _mean_or_none(se[correct]) if edge else None,
            "synthesis_error_edge_wrong": _mean_or_none(se[~correct]) if edge else None,
            "n_correct": int(correct.sum()), "n_wrong": int(n - correct.sum()),
        })
        if ci is not None:
            lo, hi = (rec_err, rec_err) if t == 0 else ci[i]
            out[-1]["recognition_error_ci_lo"] = float(lo)
            out[-1]["recognition_error_ci_hi"] = float(hi)
    return out


def _paired_interval(res: dict, cond: str, f: float):
    """95 % bootstrap interval (over test demonstrations) of teleseg's held-out error minus the
    better baseline's at fraction ``f``, on the same sequences; None without the raw results."""
    raw, groups = res.get("_raw"), res.get("_groups")
    if not raw or not groups:
        return None
    i = int(np.argmin(np.abs(np.asarray(res["meta"]["fractions"]) - f)))
    ours = raw.get(("teleseg", "heldout", cond))
    if ours is None:
        return None
    r0, y = ours
    best, err = None, np.inf
    for m in ("hmmlearn", "dtw"):
        if (m, "heldout", cond) in raw:
            rb_, yb = raw[(m, "heldout", cond)]
            e = float((rb_["pred"][:, i] != yb).mean())
            if e < err:
                best, err = rb_, e
    if best is None:
        return None
    diff = (r0["pred"][:, i] != y).astype(float) - (best["pred"][:, i] != y).astype(float)
    lo, hi = bootstrap_ci(diff[:, None], groups[("heldout", cond)], res["meta"]["seed"])[0]
    return float(lo), float(hi)
