"""Targets, the markdown report, CSV/JSON files and the Fig. 7 figures of the recognition
benchmark."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from .commits import best_rule
from .methods import METHODS
from .splits import CONDITIONS, SPLITS
from .stats import _paired_interval
from .tempo import _fmt, tempo_lines

SCHEMA = "teleseg.recognition_bench/1"
TABLE_FRACTIONS = (0.2, 0.3, 0.5, 0.7, 1.0)
SYNTH_TABLE_FRACTIONS = (0.3, 0.5, 0.7)
TARGET_NOISY = {0.3: 0.10, 0.5: 0.02, 1.0: 0.0}
"""Noisy sensor, the mean over the random splits (issue 12; on the paper's split alone issue 3
asked 0.10 / 0.03 / 0.005, and 0.111 at 30 % stands for that split)."""
TARGET_SYNTH = {0.3: 1.56, 0.5: 1.33, 0.7: 0.93}
TARGET_MEDIAN_COMMIT_PCT = 45.0


def _rec(records, method, split, cond, f):
    for r in records:
        if (r["method"], r["split"], r["condition"]) == (method, split, cond) and \
                abs(r["fraction"] - f) < 1e-9:
            return r
    return None


def _series(records, method, split, cond):
    return sorted((r for r in records if (r["method"], r["split"], r["condition"])
                   == (method, split, cond)), key=lambda r: r["fraction"])


def _random(records, method, cond) -> dict:
    return {r["fraction"]: r for r in records if r["split"] == "random"
            and (r["method"], r["condition"]) == (method, cond)}


def evaluate_targets(res: dict) -> list[dict]:
    """The targets, each with its ``source``. Recognition counts over the seeded random splits
    where they ran (the paper's split alone is one draw: issue 12), else over the paper's."""
    recs = res["records"]
    out = []
    over_random = any(r["split"] == "random" for r in recs)
    where = "mean over random splits" if over_random else "heldout"
    for cond in CONDITIONS:
        if over_random:
            ours = {f: r["recognition_error"] for f, r in _random(recs, "teleseg", cond).items()
                    if f >= 0.2 - 1e-9}
            base = {}
            for m in ("hmmlearn", "dtw"):
                for f, r in _random(recs, m, cond).items():
                    if f in ours:
                        base[f] = min(base.get(f, np.inf), r["recognition_error"])
        else:
            ours = {r["fraction"]: r["recognition_error"] for r in
                    _series(recs, "teleseg", "heldout", cond) if r["fraction"] >= 0.2 - 1e-9}
            base = {}
            for m in ("hmmlearn", "dtw"):
                for r in _series(recs, m, "heldout", cond):
                    if r["fraction"] in ours:
                        base[r["fraction"]] = min(base.get(r["fraction"], np.inf),
                                                  r["recognition_error"])
        if not base:
            continue
        worst = max(ours, key=lambda f: ours[f] - base.get(f, np.inf))
        margin = ours[worst] - base[worst]
        bad = [f for f in ours if ours[f] > base[f] + 1e-12]
        paired = _paired_interval(res, cond, worst) if margin > 0 and not over_random else None
        out.append({"name": f"teleseg <= best baseline, {where} {cond}, every length >= 20%",
                    "source": "our goal, issue 12",
                    "passed": not bad, "value": margin, "limit": 0.0,
                    "detail": (f"worst margin {margin:+.4f} at {worst:.0%} (teleseg "
                               f"{ours[worst]:.4f} vs {base[worst]:.4f})"
                               + (f"; worse at {', '.join(f'{f:.0%}' for f in sorted(bad))}"
                                  if bad else "")
                               + (f"; paired 95 % bootstrap interval of the difference at "
                                  f"{worst:.0%}: {paired[0]:+.3f} to {paired[1]:+.3f}"
                                  if paired is not None else ""))})
    noisy = _random(recs, "teleseg", "noisy") if over_random else {}
    for f, lim in TARGET_NOISY.items():
        r = noisy.get(f) if over_random else _rec(recs, "teleseg", "heldout", "noisy", f)
        if r is None:
            continue
        v = r["recognition_error"]
        if over_random:
            ci = (r["ci_low"], r["ci_high"])
            how = f"95 % interval over {r['n_splits']} splits"
        else:
            ci = (r["recognition_error_ci_lo"], r["recognition_error_ci_hi"]) \
                if "recognition_error_ci_lo" in r else None
            how = "95 % bootstrap interval over demonstrations"
        out.append({"name": f"teleseg {where} noisy recognition error at {f:.0%}",
                    "source": "our goal, issue 12",
                    "passed": v <= lim, "value": v, "limit": lim,
                    "detail": f"{v:.4f} <= {lim}" + (f" ({how} {ci[0]:.3f}-{ci[1]:.3f})"
                                                     if ci else "")})
    crs = [c for c in res["commit"] if (c["method"], c["split"], c["condition"])
           == ("teleseg", "heldout", "noisy")]
    name = "commit rule: <=1% wrong, median commit <= 45% (heldout noisy)"
    if crs:
        b = best_rule(crs)
        if b is None:
            low = min((c for c in crs if c["wrong_among_commits"] is not None),
                      key=lambda c: c["wrong_among_commits"], default=None)
            lowest = "" if low is None else (
                f" (lowest: {low['wrong_among_commits']:.2%} with {_rule_name(low)}, median "
                f"commit at {low['median_commit_pct']:.1f}%)")
            out.append({"name": name, "source": "our goal",
                        "passed": False, "value": None, "limit": TARGET_MEDIAN_COMMIT_PCT,
                        "detail": "no rule has <= 1% wrong commits among commits" + lowest})
        else:
            v = b["median_commit_pct"]
            out.append({"name": name, "source": "our goal",
                        "passed": v <= TARGET_MEDIAN_COMMIT_PCT, "value": v,
                        "limit": TARGET_MEDIAN_COMMIT_PCT,
                        "detail": f"best rule {_rule_name(b)}: wrong {b['wrong_among_commits']:.2%}"
                                  f" of commits, no commit {b['no_commit_share']:.2%}, median "
                                  f"commit at {v:.1f}%"})
    for f, lim in TARGET_SYNTH.items():
        r = _rec(recs, "teleseg", "heldout", "clean", f)
        if r is None or r["synthesis_error_correct"] is None:
            continue
        v = r["synthesis_error_correct"]
        out.append({"name": f"synthesis error, correct letter, heldout clean, at {f:.0%}",
                    "source": "measured anchor",
                    "passed": v <= lim, "value": v, "limit": lim,
                    "detail": f"{v:.3f} cm <= {lim} cm"})
    return out


def _rule_name(c: dict) -> str:
    if c["rule"] == "window":
        return f"window W={c['window']}"
    return f"posterior >= {c['threshold']:g}, W={c['window']}"


def _first_below(series, thr):
    for r in series:
        if r["recognition_error"] < thr:
            return f"{r['fraction']:.0%}"
    return "never"


def random_lines(res: dict, fractions) -> list[str]:
    """The table of the random splits: mean error over the splits [95 % interval]."""
    rnd = [r for r in res["records"] if r["split"] == "random"]
    if not rnd:
        return []
    m = res["meta"].get("random_splits", {})
    lines = ["", f"Random splits ({rnd[0]['n_splits']} seeded splits, {m.get('n_train', '?')} "
             f"training demonstrations per letter, each trained and calibrated on its own; "
             f"{m.get('total_s', float('nan')):.0f} s): held-out recognition error, mean over "
             f"the splits [95 % interval]", "",
             "| method | condition | " + " | ".join(f"err@{f:.0%}" for f in fractions) + " |",
             "|---|---|" + "---:|" * len(fractions)]
    for method in METHODS:
        for cond in CONDITIONS:
            by = {r["fraction"]: r for r in rnd if (r["method"], r["condition"]) ==
                  (method, cond)}
            if not by:
                continue
            cells = [f"{by[f]['recognition_error']:.3f} [{by[f]['ci_low']:.3f}, "
                     f"{by[f]['ci_high']:.3f}]" if f in by else "-" for f in fractions]
            lines.append(f"| {method} | {cond} | " + " | ".join(cells) + " |")
    return lines


def report_lines(res: dict) -> list[str]:
    meta, recs = res["meta"], res["records"]
    fr = meta["fractions"]
    tf = [f for f in TABLE_FRACTIONS if f in fr]
    sf = [f for f in SYNTH_TABLE_FRACTIONS if f in fr]
    lines = [
        f"data: {meta['dataset']}: {meta['n_letters']} letters, {meta['n_samples']} samples, "
        f"dt {meta['dt']:g} s; test demos heldout {meta['n_test_demos']['heldout']}, insample "
        f"{meta['n_test_demos']['insample']}; noisy = {meta['n_draws']} draws of U(-2,2) cm pos, "
        f"U(-20,20) cm/s vel; seed {meta['seed']}",
        f"models: teleseg HSMM K={meta['n_states']} Dmax={meta['max_duration']}; hmmlearn "
        f"GaussianHMM K={meta['n_states']} full, left-to-right, n_iter={meta['hmmlearn_n_iter']}; "
        f"dtw 1-NN open-end asymmetric, stride {meta['dtw_stride']}, vel scale "
        f"{_fmt(meta['dtw_vel_scale'], '.4f')}",
        "",
        "| method | split | condition | n | " + " | ".join(f"err@{f:.0%}" for f in tf)
        + " | first <10% | first <1% | " + " | ".join(f"synth@{f:.0%} correct (cm)" for f in sf)
        + " | " + " | ".join(f"Edge's path@{f:.0%} correct (cm)" for f in sf) + " |",
        "|---|---|---|---:|" + "---:|" * (len(tf) + 2 + 2 * len(sf)),
    ]
    for m in METHODS:
        for s in SPLITS:
            for c in CONDITIONS:
                ser = _series(recs, m, s, c)
                if not ser:
                    continue
                row = [m, s, c, str(ser[0]["n_sequences"])]
                row += [_fmt(_rec(recs, m, s, c, f)["recognition_error"]) for f in tf]
                row += [_first_below(ser, 0.10), _first_below(ser, 0.01)]
                row += [_fmt(_rec(recs, m, s, c, f)["synthesis_error_correct"]) for f in sf]
                row += [_fmt(_rec(recs, m, s, c, f).get("synthesis_error_edge_correct"))
                        for f in sf]
                lines.append("| " + " | ".join(row) + " |")
    lines += random_lines(res, tf)
    lines += ["", "Commit rules (wrong = share of sequences with a wrong commit; median commit "
              "point over the sequences that committed):", "",
              "| method | split | condition | rule | wrong | wrong/commits | no commit | "
              "median commit | mean commit |", "|---|---|---|---|---:|---:|---:|---:|---:|"]

    def crow(c, tag=""):
        return (f"| {c['method']} | {c['split']} | {c['condition']} | {_rule_name(c)}{tag} | "
                f"{c['wrong_commit_share']:.2%} | {_fmt(c['wrong_among_commits'], '.2%')} | "
                f"{c['no_commit_share']:.2%} | {_fmt(c['median_commit_pct'], '.1f')}% | "
                f"{_fmt(c['mean_commit_pct'], '.1f')}% |")

    for m in METHODS:
        for s in SPLITS:
            for c in CONDITIONS:
                crs = [r for r in res["commit"] if (r["method"], r["split"], r["condition"])
                       == (m, s, c)]
                if not crs:
                    continue
                paper = [r for r in crs if r["rule"] == "window" and r["window"] == 40]
                for r in paper:
                    lines.append(crow(r, " (paper)"))
                b = best_rule(crs)
                if b is not None and b not in paper:
                    lines.append(crow(b, " (best)"))
    lines += ["", "All rules, teleseg heldout noisy:", "",
              "| rule | wrong | wrong/commits | no commit | median commit | mean commit |",
              "|---|---:|---:|---:|---:|---:|"]
    for r in res["commit"]:
        if (r["method"], r["split"], r["condition"]) == ("teleseg", "heldout", "noisy"):
            lines.append("| " + crow(r).split(" | ", 3)[3])
    lines += tempo_lines(res)
    ch = meta["checks"]
    lines += ["", f"checks: hmmlearn forward lattice vs score max |diff| "
              f"{_fmt(ch['hmmlearn_prefix_vs_score_max_abs'], '.2e')} nats; DTW vs dtw-python "
              f"max rel diff {_fmt(ch['dtw_vs_dtw_python_max_abs'], '.2e')}; synthesis failures "
              f"{meta['synthesis_failures']}",
              f"time: train bank {meta['timings']['train_bank_s']:.1f} s, calibrate both "
              f"sensors {meta['timings']['calibrate_s']:.1f} s, evaluate "
              f"{meta['timings']['evaluate_s']:.1f} s ({meta['jobs']} processes; CPU s: "
              + ", ".join(f"{k} {v:.1f}" for k, v in meta["cpu_s_by_method"].items())
              + f", of which synthesis {meta['synthesis_cpu_s']:.1f}), total "
              f"{meta['timings']['total_s']:.1f} s",
              ""]
    for t in res["targets"]:
        lines.append(f"{'PASS' if t['passed'] else 'FAIL'}: {t['name']}: {t['detail']} "
                     f"[{t['source']}]")
    return lines


def write_csv(path: Path, rows: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if not rows:
        path.write_text("")
        return
    with open(path, "w", newline="", encoding="utf-8") as f:
        keys = list(dict.fromkeys(k for r in rows for k, v in r.items()  # random splits
                                  if not isinstance(v, list)))  # add their keys
        w = csv.DictWriter(f, fieldnames=keys, lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: "" if v is None else v for k, v in r.items()
                        if not isinstance(v, list)})


def commit_csv_path(path: Path) -> Path:
    return path.with_name(path.stem + "_commit" + (path.suffix or ".csv"))


def public(res: dict) -> dict:
    return {k: v for k, v in res.items() if not k.startswith("_")}


def write_figures(res: dict, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    recs, raw = res["records"], res["_raw"]
    fr = np.array(res["meta"]["fractions"])
    paths = []
    styles = {"teleseg": "C3", "teleseg-noiseaware-on-clean": "C1", "hmmlearn": "C0",
              "hmmlearn-noiseaware": "C9", "dtw": "C2"}
    for split in SPLITS:
        fig, ax = plt.subplots(2, 1, figsize=(7, 7), sharex=True)
        for m in METHODS:
            for c in CONDITIONS:
                ser = _series(recs, m, split, c)
                if not ser:
                    continue
                ax[0].plot(100 * fr, [r["recognition_error"] for r in ser], color=styles[m],
                           ls="-" if c == "noisy" else "--", marker=".",
                           label=f"{m} ({c})")
        for c in CONDITIONS:
            ser = _series(recs, "teleseg", split, c)
            ls = "-" if c == "noisy" else "--"
            for k, col, lab in (("synthesis_error", "k", "all"),
                                ("synthesis_error_correct", "C2", "correct"),
                                ("synthesis_error_wrong", "C3", "wrong"),
                                ("synthesis_error_edge", "C1", "all, on the Edge's path")):
                v = [np.nan if r.get(k) is None else r[k] for r in ser]
                ax[1].plot(100 * fr, v, color=col, ls=ls, marker=".",
                           label=f"teleseg {lab} ({c})")
        for a in ax:
            a.axvline(30, color="r", lw=0.8)
            a.grid(alpha=0.3)
        ax[0].set_ylabel("recognition error (eq. 17)")
        ax[0].set_title(f"Fig. 7 II, {split}: recognition and synthesis error vs length")
        ax[0].legend(fontsize=7, ncol=2)
        ax[1].set_ylabel("synthesis error (cm / sample, eq. 18)")
        ax[1].set_xlabel("length of the partial trajectory (%)")
        ax[1].legend(fontsize=7, ncol=2)
        fig.tight_layout()
        p = out / f"fig7_II_{split}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)

        fig, ax = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
        for a, c in zip(ax, CONDITIONS, strict=True):
            key = ("teleseg", split, c)
            if key not in raw:
                continue
            r, y = raw[key]
            idx = [i for i in range(len(fr)) if 0 < fr[i] < 1]
            pos = 100 * fr[idx]
            good, bad = [], []
            for i in idx:
                ok = r["pred"][:, i] == y
                s = r["synth"][:, i]
                good.append(s[ok & np.isfinite(s)])
                bad.append(s[~ok & np.isfinite(s)])
            w = 1.6 if len(idx) > 8 else 3.0
            for data, off, col, lab in ((good, -w / 2, "C2", "correct"),
                                        (bad, w / 2, "C3", "wrong")):
                keep = [j for j, d in enumerate(data) if d.size]
                if not keep:
                    continue
                bp = a.boxplot([data[j] for j in keep], positions=pos[keep] + off, widths=w,
                               patch_artist=True, showfliers=False, manage_ticks=False)
                for b in bp["boxes"]:
                    b.set_facecolor(col)
                    b.set_alpha(0.5)
                a.plot([], [], color=col, lw=6, alpha=0.5, label=lab)
            a.set_title(f"Fig. 7 III, {split} {c}: synthesis error, correct vs wrong")
            a.set_xlabel("length of the partial trajectory (%)")
            a.grid(alpha=0.3)
            a.legend()
        ax[0].set_ylabel("synthesis error (cm / sample)")
        fig.tight_layout()
        p = out / f"fig7_III_{split}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths
