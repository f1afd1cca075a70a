"""The tempo study: the held-out clean demonstrations replayed faster or slower, recognized
with the demonstrations' models and with the Remote's tempo adaptation; its report tables."""

from __future__ import annotations

import time

import numpy as np

from ...data.features import features, retimed
from .commits import commit_points
from .context import _ctx
from .splits import prefix_lengths

TEMPOS = (0.8, 0.9, 1.0, 1.1, 1.25)
"""Speeds at which the tempo study replays the held-out clean demonstrations (1.25: a quarter
faster, in 200 / 1.25 = 160 samples)."""
QUICK_TEMPOS = (0.8, 1.0, 1.25)
TEMPO_FRACTIONS = (0.3, 0.5, 0.7)


def _tempo_task(tempo: float, duration_scale: float, adapt: bool = False,
                seed: int = 0) -> dict:
    """The clean calibrated recognizer (with ``duration_scale`` in place of the calibrated
    one) on the held-out demonstrations replayed at ``tempo``; with ``adapt`` also the
    Remote's tempo adaptation (:class:`teleseg.recognition.TempoTracker`): an operator draws
    every demonstration at ``tempo``, one after the other in a seeded order, and each letter is
    recognized with the models of the tempo estimated from the letters before it (the first at
    tempo 1)."""
    from ...recognition.commit import calibrated_rule
    from ...recognition.online import recognize_batch
    from ...recognition.tempo import TempoTracker

    t0 = time.process_time()
    bank, ts = _ctx().bank, _ctx().tests["heldout"]
    x = features(retimed(ts.pos, tempo), bank.dt, bank.kinds)
    n, T = x.shape[:2]
    dof = _ctx().calibrations["clean"]["dof"]
    cut = prefix_lengths(TEMPO_FRACTIONS, T)
    at = [int(t) - 1 for t in cut] + [T - 1]  # the fractions, then the whole letter
    tau = _ctx().calibrations["clean"]["temperature"]
    rule = calibrated_rule()
    runs_by_tempo = {}

    def at_tempo(est: float) -> np.ndarray:
        """(n, fractions + 3) under the models of tempo ``est``: the top letter at each cut
        (the argmax of the prefix log-likelihoods, uniform prior), at the whole letter, and
        the calibrated commit rule's letter and commit sample. Filtering is per sequence, so
        one batch per tempo gives every letter's."""
        if est not in runs_by_tempo:
            r = recognize_batch(bank.recognition_hsmm(duration_scale, tempo=est), x,
                                temperature=tau, dof=np.inf if dof is None else dof)
            top = r.log_likelihood.argmax(-1)
            ptop = r.posterior.max(-1)
            letter, when = commit_points(top, ptop, rule.window, rule.threshold)
            runs_by_tempo[est] = np.column_stack([top[:, at], letter, when])
        return runs_by_tempo[est]

    runs = {"fixed": at_tempo(1.0)}
    estimates = np.ones(n)
    if adapt:
        tracker = TempoTracker(bank.expected_lengths)
        got = np.empty_like(runs["fixed"])
        for j in np.random.default_rng(seed).permutation(n):
            estimates[j] = tracker.tempo
            got[j] = at_tempo(tracker.tempo)[j]
            tracker.observe(int(got[j, len(cut)]), T)  # the letter as recognized at pen-up
        runs["adapted"] = got
    out, commits = [], []
    for model, res in runs.items():
        est = estimates if model == "adapted" else np.ones(n)
        key = {"method": "teleseg", "split": "heldout", "condition": "clean", "tempo": tempo,
               "duration_scale": duration_scale, "tempo_model": model,
               "tempo_estimate_median": float(np.median(est))}
        out += [dict(key, fraction=f, prefix_samples=int(t), n_sequences=n,
                     recognition_error=float(np.mean(res[:, i] != ts.y)))
                for i, (f, t) in enumerate(zip(TEMPO_FRACTIONS, cut, strict=True))]
        letter, when = res[:, -2], res[:, -1]
        done = when > 0
        commits.append(dict(key, window=rule.window, threshold=rule.threshold, n_sequences=n,
                            wrong_commit_share=float(np.mean(done & (letter != ts.y))),
                            no_commit_share=float(np.mean(~done)),
                            wrong_among_commits=float(np.mean(letter[done] != ts.y[done]))
                            if done.any() else None,
                            median_commit_pct=float(np.median(100.0 * when[done] / T))
                            if done.any() else None))
    return {"records": out, "commits": commits, "cpu_s": time.process_time() - t0}


def tempo_lines(res: dict) -> list[str]:
    """The tempo study's tables: recognition error, then the calibrated commit rule, against
    replay speed, one row per duration scale and tempo model."""
    recs = res.get("tempo") or []
    if not recs:
        return []
    tempos = sorted({r["tempo"] for r in recs})
    rows = sorted({(r["duration_scale"], r["tempo_model"]) for r in recs},
                  key=lambda km: (-km[0], km[1] != "fixed"))

    def table(title: str, cell) -> list[str]:
        out = ["", title, "",
               "| duration spreads | " + " | ".join(f"tempo x{t:g}" for t in tempos) + " |",
               "|---|" + "---:|" * len(tempos)]
        for k, model in rows:
            tag = ("fitted" if k == 1.0 else "calibrated") + (
                ", tempo from the letters before" if model == "adapted" else "")
            out.append(f"| x{k:g} ({tag}) | " + " | ".join(cell(t, k, model) for t in tempos)
                       + " |")
        return out

    def same(r, t, k, model):
        return (r["tempo"], r["duration_scale"], r["tempo_model"]) == (t, k, model)

    at = " / ".join(f"{f:.0%}" for f in sorted({r["fraction"] for r in recs}))
    lines = table("Tempo study (teleseg, held-out clean demonstrations replayed faster or "
                  f"slower; recognition error at {at} of the letter):",
                  lambda t, k, m: " / ".join(f"{r['recognition_error']:.3f}" for r in recs
                                             if same(r, t, k, m)))
    commits = res.get("tempo_commit") or []
    if commits:
        c0 = commits[0]

        def commit_cell(t, k, m):
            c = next((c for c in commits if same(c, t, k, m)), None)
            return "-" if c is None else (f"{c['wrong_commit_share']:.1%} / "
                                          f"{_fmt(c['median_commit_pct'], '.0f')}% / "
                                          f"{c['no_commit_share']:.1%}")

        lines += table(f"The calibrated commit rule at each speed (posterior >= "
                       f"{c0['threshold']:g} for {c0['window']} samples): wrong commits / "
                       "median commit point / no commit:", commit_cell)
    return lines


def _fmt(v, spec=".3f", none="-"):
    return none if v is None else format(v, spec)
