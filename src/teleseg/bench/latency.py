"""``teleseg bench latency``: the paper's section 7.2, and a sweep of every protocol over
delays, jitter and loss on both plants.

1. **Protocol I per segment of "A"** (paper: 63, 43, 81, 12 steps → 0.5, 0.3, 0.7, 0.1 s at
   60 Hz and 2x): the stationary-point segments and the delay each can hide, ``(1 - 1/s) T_i``.
2. **Protocol II for G, H, B, P, K** (paper: second phase 153, 107, 83, 61, 127 steps; 1.3,
   1.4, 0.7, 0.5, 1.0 s hidden): the commit point with the paper's rule (same letter on top
   for 40 samples), the second phase and the latency it can hide.
3. **Sweep**: every letter (its first held-out demonstration) × constant delays 0–2 s and
   jittered / lossy scenarios × protocols ``direct``, ``I``, ``II``, ``III`` and ``oracle``
   (the Remote told the letter at t = 0: at most ``(1 - 1/s) T`` hidden) × plants
   ``integrator`` and ``arm`` (MuJoCo, where installed).
4. **Wrong commits**: over all held-out demonstrations, how often the paper's rule and the
   calibrated rule commit to a letter the operator is not drawing, and what a wrong commit
   costs (extra path, time to recover, peak error) in a full session.
5. **An operator off the demonstrations' speed**: one operator at each of
   :data:`OPERATOR_TEMPOS` draws every letter (its first held-out demonstration, retimed),
   one after the other in a seeded order, through a single Protocol II Remote (calibrated
   rule) over a 1 s link, with and without its tempo adaptation
   (:mod:`teleseg.recognition.tempo`): full sessions, operator to plant.

Beside the sweep: how often the plant's safety filter changed the Edge's command, per plant
and protocol and reason (``interventions``, ``ticks``, ``filter_counts`` of each run).

Output: a markdown table on stdout (and ``--out DIR/latency.md``), figures (lag vs delay per
protocol and plant; operator and robot paths), ``--csv PATH`` and ``--json PATH``. The JSON
is an object ``{"runs": [...], "protocol_I": [...], "protocol_II": [...], "commits": [...],
"operator": [...], "targets": [...]}`` (``operator``: the session records of item 5, with
``tempo``, ``adapt_tempo``, ``order`` and ``remote_tempo``, the tempo the letter was recognized
at); each run record has at least ``protocol``, ``plant``, ``letter``,
``scenario``, ``mean_delay_s``, ``completion_lag_s``, ``hidden_latency_s``,
``spatial_error_cm``, ``wrong_commit``, ``limit_violations`` (see
:class:`teleseg.sim.teleop.SessionResult` for the rest).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import csv  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from ..recognition.commit import calibrated_rule  # noqa: E402

PROTOCOLS = ("direct", "I", "II", "III", "tree", "oracle")
DELAYS = (0.0, 0.25, 0.5, 1.0, 1.5, 2.0)
EXTRA = ("jittery-300", "lossy-300", "sydney-sao-paulo")
PAPER_II = {"G": 153, "H": 107, "B": 83, "P": 61, "K": 127}
PAPER_I_A = (63, 43, 81, 12)
DT = 1.0 / 60.0
SPEEDUP = 2.0
OPERATOR_TEMPOS = (0.8, 1.25)
"""Speeds of the operators of item 5, relative to the demonstrations."""
OPERATOR_SCENARIO = "const-1"


# ------------------------------------------------------------------------- set-up
QUICK_CALIBRATION = {"dofs": (3.0, float("inf")), "duration_scales": (1.0, 0.25)}
"""``--quick``: the calibration's grids cut to two values each (same code path, half the
filter passes)."""


def prepare(data: str | None, bank_path: str | None, quick: bool = False):
    from ..cloud.bank import load_bank
    from ..cloud.train import TrainConfig, train_bank
    from ..data.sources import default_spec, load_dataset
    from ..recognition.calibrate import calibrate_temperature

    spec = data or default_spec()
    ds = load_dataset(spec, dt=DT)
    train, test = ds.split(8)
    if bank_path:
        bank = load_bank(bank_path)
        if abs(bank.dt - DT) > 1e-9:
            raise SystemExit(f"{bank_path}: the bank's dt is {bank.dt}, the benchmark runs at "
                             f"60 Hz (train with --dt {DT:.10f})")
        if bank.data.get("fingerprint") != train.with_dt(bank.dt).fingerprint():
            raise SystemExit(f"{bank_path}: not trained on {spec} demonstrations 0-7 at 60 Hz "
                             f"(its data: {bank.data.get('name')})")
    else:
        cfg = TrainConfig()
        bank = train_bank(train, cfg)
        grids = QUICK_CALIBRATION if quick else {}
        bank = bank.with_calibration(calibrate_temperature(train, cfg, **grids)).with_tree()
    if bank.tree is None:
        bank = bank.with_tree()  # a bank stored without its motion tree
    return spec, train, test, bank


def make_plant(kind: str, control_hz: float):
    from ..plants.integrator import IntegratorPlant

    if kind == "integrator":
        return IntegratorPlant(dt=1.0 / control_hz)
    from ..plants.arm import ArmConfig, ArmPlant

    return ArmPlant(config=ArmConfig(control_dt=1.0 / control_hz))


def links_for(name: str, seed: int = 0):
    """The link pair of a sweep scenario: ``const-<d>`` (a constant one-way delay of d s,
    0 to 2 s: the paper's range and beyond), ``lossy-300`` (the jittery 300 ± 100 ms link
    with Gilbert–Elliott bursty loss, retransmitted as a stream), or a named scenario."""
    from ..net.links import GilbertElliott, Link
    from ..net.scenarios import make_scenario

    if name.startswith("const-"):
        d = float(name.split("-", 1)[1])
        return (Link(d, mode="stream", seed=seed), Link(d, mode="stream", seed=seed + 1))
    if name == "lossy-300":
        return make_scenario("jittery-300", seed=seed,
                             loss=GilbertElliott(0.02, 0.3, 0.0, 0.5))
    return make_scenario(name, seed=seed)


# ------------------------------------------------------------------------- one run
_STATE: dict = {}


def _init_worker(bank_file: str, test_file: str):
    from ..cloud.bank import load_bank

    _STATE["bank"] = load_bank(bank_file)
    _STATE["test"] = dict(np.load(test_file))


def _run(job) -> dict:
    from ..sim.teleop import SessionConfig, run_session

    plant_kind, protocol, letter, scenario, control_hz, rule, *rest = job
    mode = rest[0] if rest else "fixed"  # the speed-up: fixed, or fit (on demand)
    bank = _STATE["bank"]
    pos = _STATE["test"][letter]
    remote_kw = {}
    if protocol in ("II", "III", "tree") and rule == "calibrated":
        remote_kw["rule"] = calibrated_rule()
    cfg = SessionConfig(protocol=protocol, scenario=scenario, speedup=SPEEDUP,
                        remote_kw=remote_kw, speedup_mode=mode)
    t0 = time.perf_counter()
    r = run_session(bank, pos, letter, make_plant(plant_kind, control_hz), cfg,
                    links=links_for(scenario))
    rec = r.record()
    rec.update(plant=plant_kind, scenario=scenario, rule=rule, speedup_mode=mode,
               wall_s=time.perf_counter() - t0,
               bound_s=(1 - 1 / SPEEDUP) * (len(pos) - 1) * bank.dt)
    return rec


def _run_operator(job) -> list[dict]:
    """Item 5: one operator's letters, in order, through one Remote."""
    from ..data.features import retimed
    from ..protocols import CommitRemote
    from ..sim.teleop import SessionConfig, run_session

    tempo, adapt, letters, control_hz, seed = job
    bank = _STATE["bank"]
    cfg = SessionConfig(protocol="II", scenario=OPERATOR_SCENARIO, speedup=SPEEDUP)
    remote = CommitRemote(bank, rule=calibrated_rule(), speedup=cfg.speedup, ttl=cfg.ttl,
                          adapt_tempo=adapt)
    out = []
    for i, L in enumerate(np.random.default_rng(seed).permutation(letters)):
        pos = retimed(_STATE["test"][L], tempo)
        r = run_session(bank, pos, str(L), make_plant("integrator", control_hz), cfg,
                        links=links_for(OPERATOR_SCENARIO), remote=remote)
        rec = r.record()
        rec.update(plant="integrator", scenario=OPERATOR_SCENARIO, rule="calibrated",
                   tempo=tempo, adapt_tempo=adapt, order=i, remote_tempo=remote.filter.tempo)
        out.append(rec)
    return out


def operator_lines(recs: list[dict]) -> list[str]:
    if not recs:
        return []
    n = len({r["letter"] for r in recs})
    lines = ["## One operator off the demonstrations' speed (Protocol II, calibrated rule, "
             f"{OPERATOR_SCENARIO} link, integrator; {n} letters in a row through one Remote)",
             "", "| operator tempo | tempo adaptation | wrong commits | finished | mean commit s "
             "| mean completion lag s | mean hidden latency s | tempo recognized at (median) |",
             "|---:|---|---:|---:|---:|---:|---:|---:|"]
    for tempo in sorted({r["tempo"] for r in recs}):  # means over the sessions that have one
        for adapt in (False, True):
            rs = [r for r in recs if r["tempo"] == tempo and r["adapt_tempo"] == adapt]
            if not rs:
                continue
            wrong = sum(r["wrong_commit"] is True for r in rs)
            done = sum(r["completion_lag_s"] is not None for r in rs)
            lines.append(
                f"| x{tempo:g} | {'on' if adapt else 'off'} | {wrong}/{len(rs)} | "
                f"{done}/{len(rs)} | "
                f"{_mean([r['commit_time_s'] for r in rs]):.2f} | "
                f"{_mean([r['completion_lag_s'] for r in rs]):.2f} | "
                f"{_mean([r['hidden_latency_s'] for r in rs]):.2f} | "
                f"{np.median([r['remote_tempo'] for r in rs]):.3g} |")
    return lines + [""]


# ------------------------------------------------------------------------- section 7.2
def protocol_i_table(bank) -> list[dict]:
    seg = bank.segments["A"]
    rows = []
    for i, d in enumerate(seg.durations):
        tolerable = float(d * (1 - 1 / SPEEDUP))  # steps saved by replaying d steps s x faster
        rows.append({"segment": i + 1, "steps": int(d), "tolerable_steps": tolerable,
                     "tolerable_s": tolerable * bank.dt,
                     "paper_steps": PAPER_I_A[i] if i < len(PAPER_I_A) else None,
                     "paper_s": (0.5, 0.3, 0.7, 0.1)[i] if i < 4 else None})
    return rows


def first_commit(bank, pos: np.ndarray, rule=None):
    """Feed a demonstration to a Protocol II Remote (Remote alone, no link) until its rule
    commits; the Remote afterwards (``committed`` None: it never did)."""
    from ..protocols import CommitRemote

    vel = np.gradient(pos, bank.dt, axis=0)
    remote = CommitRemote(bank, rule=rule)
    for t in range(len(pos)):
        remote.on_sample(t * bank.dt, pos[t], vel[t])
        if remote.committed is not None:
            break
    return remote


def protocol_ii_table(bank, test) -> list[dict]:
    rows = []
    for L, paper in PAPER_II.items():
        pos = test[L]
        remote = first_commit(bank, pos)
        T = len(pos)
        if remote.committed is None:
            rows.append({"letter": L, "commit_step": None, "second_phase_steps": None,
                         "hidden_s": None, "paper_steps": paper})
            continue
        k = int(round(remote.commit_t / bank.dt))
        phase2 = T - 1 - k
        rows.append({"letter": L, "committed": bank.labels[remote.committed],
                     "commit_step": k, "second_phase_steps": phase2,
                     "hidden_s": phase2 * (1 - 1 / SPEEDUP) * bank.dt, "paper_steps": paper,
                     "paper_hidden_s": paper * (1 - 1 / SPEEDUP) * DT})
    return rows


def commit_study(bank, test_all: dict, rules: dict) -> list[dict]:
    """Per rule: commits over every held-out demonstration (Remote alone)."""
    out = []
    for name, rule in rules.items():
        for L, demos in test_all.items():
            for j, pos in enumerate(demos):
                remote = first_commit(bank, pos, rule())
                c = remote.committed
                out.append({"rule": name, "letter": L, "demo": j,
                            "committed": None if c is None else bank.labels[c],
                            "wrong": c is not None and bank.labels[c] != L,
                            "commit_fraction": None if c is None else
                            remote.commit_t / ((len(pos) - 1) * bank.dt)})
    return out


# ------------------------------------------------------------------------- report
def _mean(xs):
    xs = [x for x in xs if x is not None and np.isfinite(x)]
    return float(np.mean(xs)) if xs else float("nan")


def summarize(runs, plants, delays) -> str:
    lines = ["| plant | protocol | " + " | ".join(f"lag @ {d:g} s" for d in delays)
             + " | hidden (mean) | share of oracle | spatial err cm | wrong | violations |",
             "|---|---|" + "---:|" * (len(delays) + 5)]
    for plant in plants:
        oracle_hidden = _mean([r["hidden_latency_s"] for r in runs if r["plant"] == plant
                               and r["protocol"] == "oracle"
                               and r["scenario"].startswith("const-")])
        for proto in PROTOCOLS:
            rs = [r for r in runs if r["plant"] == plant and r["protocol"] == proto
                  and r["rule"] in ("paper", "-")
                  or (proto == "tree" and r["plant"] == plant and r["protocol"] == proto
                      and r.get("speedup_mode", "fixed") == "fixed")]
            if not rs:
                continue
            cells = [f"{v:.2f}" for v in _lags(rs, delays)]
            const = [r for r in rs if r["scenario"].startswith("const-")]
            hid = _mean([r["hidden_latency_s"] for r in const])
            lines.append(
                f"| {plant} | {proto} | " + " | ".join(cells)
                + f" | {hid:.2f} | {hid / oracle_hidden:.0%} | "
                f"{_mean([r['spatial_error_cm'] for r in rs]):.2f} | "
                f"{sum(bool(r['wrong_commit']) for r in rs)}/{len(rs)} | "
                f"{sum(r['limit_violations'] for r in rs)} |")
    return "\n".join(lines)


def _protocol_list(text: str) -> tuple[str, ...]:
    names = tuple(p for p in text.split(",") if p)
    bad = [p for p in names if p not in PROTOCOLS]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"unknown protocol(s) {bad or text!r}; choose from "
                                         f"{','.join(PROTOCOLS)}")
    return tuple(p for p in PROTOCOLS if p in names or p == "oracle")


def _delay_list(text: str) -> tuple[float, ...]:
    try:
        ds = tuple(float(p) for p in text.split(",") if p)
    except ValueError:
        ds = ()
    if not ds or not all(np.isfinite(d) and 0 <= d <= 10 for d in ds):
        raise argparse.ArgumentTypeError(f"delays must be seconds from 0 to 10, comma-separated,"
                                         f" got {text!r}")
    return tuple(sorted(set(ds)))


def _rule_list(text: str) -> tuple[str, ...]:
    names = tuple(p for p in text.split(",") if p)
    if not names or any(p not in ("paper", "calibrated") for p in names):
        raise argparse.ArgumentTypeError(f"commit rules are paper and calibrated, got {text!r}")
    return names


def filter_lines(runs, plants) -> list[str]:
    """The safety filter's interventions: how often it changed what the Edge asked for (a
    limit violation of 0 means little when the filter clips every tick)."""
    reasons = ("ACCELERATION", "SPEED", "WORKSPACE", "NONFINITE")
    out = ["## Safety filter: control ticks at which it changed the Edge's command", "",
           "| plant | protocol | ticks | changed | " + " | ".join(r.lower() for r in reasons)
           + " |", "|---|---|---:|---:|" + "---:|" * len(reasons)]
    for plant in plants:
        for proto in PROTOCOLS:
            rs = [r for r in runs if r["plant"] == plant and r["protocol"] == proto]
            ticks = sum(r.get("ticks", 0) for r in rs)
            if not ticks:
                continue
            n = sum(r["interventions"] for r in rs)
            by = [sum(r.get("filter_counts", {}).get(k, 0) for r in rs) for k in reasons]
            out.append(f"| {plant} | {proto} | {ticks} | {n} ({n / ticks:.2%}) | "
                       + " | ".join(f"{b / ticks:.2%}" for b in by) + " |")
    return out + [""]


def _scen(d: float) -> str:
    return f"const-{d:g}"


def _lags(runs, delays) -> list[float]:
    """Mean completion lag of ``runs`` at each constant delay of the sweep."""
    return [_mean([r["completion_lag_s"] for r in runs if r["scenario"] == _scen(d)])
            for d in delays]


def check_targets(runs, commits, operator=()) -> list[tuple[bool, str]]:
    """PASS/FAIL lines; ``operator`` (item 5's sessions) counts for the limits only."""
    out = []
    for proto in ("II", "III"):
        ok_runs = [r for r in runs if r["protocol"] == proto and not r["wrong_commit"]
                   and r["rule"] == "paper" and r["scenario"].startswith("const-")
                   and r["commit_time_s"] is not None and r["completion_lag_s"] is not None]
        # the bound at the speed-up the limits allowed (the synthesizer lowers a requested s
        # that the robot cannot execute)
        below = [r for r in ok_runs
                 if r["mean_delay_s"] <= (r["operator_finish_s"] - r["commit_time_s"])
                 * (1 - 1 / (r["speedups"][0] if r["speedups"] else SPEEDUP)) - 0.05]
        bad = [r for r in below if r["completion_lag_s"] > 0.1]
        out.append((not bad, f"Protocol {proto}: zero completion lag (<= 0.1 s) wherever the "
                             f"delay is below its bound: {len(below) - len(bad)}/{len(below)}"))
    h2 = _mean([r["hidden_latency_s"] for r in runs if r["protocol"] == "II"
                and r["rule"] == "paper"])
    h3 = _mean([r["hidden_latency_s"] for r in runs if r["protocol"] == "III"
                and r["rule"] == "paper"])
    out.append((h3 > h2, f"Protocol III hides more than II on average: {h3:.3f} s vs {h2:.3f} s"))
    every = list(runs) + list(operator)
    v = sum(r["limit_violations"] for r in every)
    out.append((v == 0, f"no limit violation in any run: {v} in {len(every)} runs"))
    cal = [c for c in commits if c["rule"] == "calibrated"]
    if cal:
        w = sum(c["wrong"] for c in cal) / len(cal)
        out.append((w <= 0.01, f"calibrated rule: {w:.1%} wrong commits (<= 1 %)"))
    return out


def figures(runs, plants, delays, traces, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    fig, axes = plt.subplots(1, len(plants), figsize=(6 * len(plants), 4.2), squeeze=False)
    for ax, plant in zip(axes[0], plants, strict=True):
        for proto in PROTOCOLS:
            rs = [r for r in runs if r["plant"] == plant and r["protocol"] == proto
                  and (r["rule"] in ("paper", "-") or proto == "tree")
                  and r.get("speedup_mode", "fixed") == "fixed"]
            ax.plot(delays, _lags(rs, delays), "o-", label=proto)
        ax.plot(delays, delays, "k:", lw=1, label="no mitigation (lag = delay)")
        ax.axhline(0, color="grey", lw=0.8)
        ax.set(title=f"completion lag vs one-way delay ({plant})", xlabel="delay [s]",
               ylabel="robot finish - operator finish [s]")
        ax.legend(fontsize=8)
    fig.tight_layout()
    p = out / "latency_lag_vs_delay.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    if traces:
        fig, axes = plt.subplots(1, len(traces), figsize=(3.6 * len(traces), 3.8),
                                 squeeze=False)
        for ax, (label, tr) in zip(axes[0], traces.items(), strict=True):
            ax.plot(*tr["operator"].T, color="0.6", lw=3, label="operator")
            for proto, rec in tr["robots"].items():
                ax.plot(*rec.T, lw=1.2, label=proto)
            ax.set_aspect("equal")
            ax.set_title(label)
        axes[0][0].legend(fontsize=7)
        fig.suptitle("operator and robot paths (integrator, 1 s delay)")
        fig.tight_layout()
        p = out / "latency_paths.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def path_traces(bank, test, letters, control_hz) -> dict:
    from ..sim.teleop import SessionConfig, run_session

    out = {}
    for L in letters:
        robots = {}
        for proto in ("direct", "II", "III"):
            r = run_session(bank, test[L], L, make_plant("integrator", control_hz),
                            SessionConfig(protocol=proto, scenario="const-1"),
                            links=links_for("const-1"), keep_trace=True)
            robots[proto] = r.trace["pos"]
        out[L] = {"operator": test[L], "robots": robots}
    return out


# ------------------------------------------------------------------------- tree, speed-up
HARD_DELAYS = (1.5, 2.0)
"""The delays no protocol hides fully: the tree's targets are measured there."""
TREE_SHARE = 0.9
TREE_WRONG = 0.01
ZERO_LAG_S = 0.1


def _cal(runs, proto, mode="fixed", plant=None, delays=None):
    """Sessions of ``proto`` with the calibrated rule (the tree's only rule) at constant
    delays (``delays``: those only)."""
    return [r for r in runs if r["protocol"] == proto and r["rule"] == "calibrated"
            and r.get("speedup_mode", "fixed") == mode and r["scenario"].startswith("const-")
            and (plant is None or r["plant"] == plant)
            and (delays is None or r["scenario"] in {_scen(d) for d in delays})]


def _oracle(runs, plant, delays=None):
    return [r for r in runs if r["protocol"] == "oracle" and r["plant"] == plant
            and r["scenario"].startswith("const-")
            and (delays is None or r["scenario"] in {_scen(d) for d in delays})]


def _coverage(rs) -> float:
    """Share of the sessions finished with zero lag (<= :data:`ZERO_LAG_S`)."""
    ok = [r["completion_lag_s"] is not None and r["completion_lag_s"] <= ZERO_LAG_S
          for r in rs]
    return float(np.mean(ok)) if ok else float("nan")


def _share(rs, oracle) -> float:
    return _mean([r["hidden_latency_s"] for r in rs]) / _mean(
        [r["hidden_latency_s"] for r in oracle])


def tree_lines(runs, plants, delays, bank) -> list[str]:
    """The calibrated rule at every delay for II, III and the tree, fixed and fitted
    speed-up; the tree's super-nodes; the paper's letters."""
    if not any(r["protocol"] == "tree" for r in runs):
        return []
    hard = [d for d in HARD_DELAYS if d in delays]
    lines = ["## Calibrated commit rule at every delay: II, III and the tree, fixed and fitted "
             "speed-up", "",
             "| plant | protocol | speed-up | " + " | ".join(f"lag @ {d:g} s" for d in delays)
             + " | hidden (mean) | share of oracle | share @ " + "/".join(f"{d:g}" for d in hard)
             + " s | zero-lag coverage | wrong | peak acc cm/s² | peak jerk cm/s³ "
               "| spatial err cm (per tick / per progress) |",
             "|---|---|---|" + "---:|" * (len(delays) + 8)]
    for plant in plants:
        for proto in ("II", "III", "tree"):
            for mode in ("fixed", "fit"):
                rs = _cal(runs, proto, mode, plant)
                if not rs:
                    continue
                cells = [f"{v:.2f}" for v in _lags(rs, delays)]
                hard_share = (_share(_cal(runs, proto, mode, plant, hard),
                                     _oracle(runs, plant, hard)) if hard else float("nan"))
                wrong = sum(r["wrong_commit"] is True for r in rs)
                lines.append(
                    f"| {plant} | {proto} | {mode} | " + " | ".join(cells)
                    + f" | {_mean([r['hidden_latency_s'] for r in rs]):.2f} | "
                      f"{_share(rs, _oracle(runs, plant)):.0%} | {hard_share:.0%} | "
                      f"{_coverage(rs):.0%} | {wrong}/{len(rs)} | "
                      f"{_mean([r['peak_acc'] for r in rs]):.0f} | "
                      f"{_mean([r['peak_jerk'] for r in rs]):.3g} | "
                      f"{_mean([r['spatial_error_cm'] for r in rs]):.2f} / "
                      f"{_mean([r['path_error_cm'] for r in rs]):.2f} |")
    plant = plants[0]
    lines += ["", f"## The tree's super-nodes ({plant}, calibrated rule, fixed speed-up)", "",
              "| super-node | shared s | meta-segment | tree sessions that executed it | hidden s, "
              "its letters: tree / II | at " + "/".join(f"{d:g}" for d in hard) + " s: tree / II |",
              "|---|---:|---|---:|---:|---:|"]
    from ..cloud.tree import tree_of

    tree = tree_of(bank)
    tr = _cal(runs, "tree", "fixed", plant)
    for n in tree.super_nodes:
        letters = {bank.labels[m] for m in n.members}
        mine = [r for r in tr if r["letter"] in letters]
        ran = sum(n.name in r.get("executed", []) for r in mine)
        ii = [r for r in _cal(runs, "II", "fixed", plant) if r["letter"] in letters]
        sc = {_scen(d) for d in hard}
        lines.append(
            f"| {n.name} | {n.shared_s:.2f} | states 0-{n.last_state} of "
            f"{bank.labels[n.medoid]} | {ran}/{len(mine)} | "
            f"{_mean([r['hidden_latency_s'] for r in mine]):.2f} / "
            f"{_mean([r['hidden_latency_s'] for r in ii]):.2f} | "
            f"{_mean([r['hidden_latency_s'] for r in mine if r['scenario'] in sc]):.2f} / "
            f"{_mean([r['hidden_latency_s'] for r in ii if r['scenario'] in sc]):.2f} |")
    if not tree.super_nodes:
        lines.append("| (none) | | | | | |")
    if hard:
        lines += ["", f"## The paper's letters: hidden latency (s) at {'/'.join(map(str, hard))}"
                  f" s one way ({plant}, calibrated rule, fixed speed-up)", "",
                  "| letter | paper (Protocol II) | II | III | tree | oracle |",
                  "|---|---:|---:|---:|---:|---:|"]
        for L, steps in PAPER_II.items():
            row = [f"{steps * (1 - 1 / SPEEDUP) * DT:.2f}"]
            for proto in ("II", "III", "tree", "oracle"):
                rs = (_oracle(runs, plant, hard) if proto == "oracle"
                      else _cal(runs, proto, "fixed", plant, hard))
                vals = [_mean([r["hidden_latency_s"] for r in rs if r["letter"] == L
                               and r["scenario"] == _scen(d)]) for d in hard]
                row.append(" / ".join(f"{v:.2f}" for v in vals))
            lines.append(f"| {L} | " + " | ".join(row) + " |")
    return lines + [""]


def tree_targets(runs, plants) -> list[tuple[bool, str]]:
    """The issue's targets for the tree and the speed-up on demand (only where measured)."""
    out = []
    plant = plants[0]
    for d in HARD_DELAYS:
        rs, orc = _cal(runs, "tree", "fixed", plant, (d,)), _oracle(runs, plant, (d,))
        if rs and orc:
            sh = _share(rs, orc)
            out.append((sh >= TREE_SHARE, f"tree hides >= {TREE_SHARE:.0%} of the oracle's "
                                          f"hidden latency at {d:g} s ({plant}): {sh:.0%}"))
    tr = [r for r in runs if r["protocol"] == "tree"]
    if tr:
        w = sum(r["wrong_commit"] is True for r in tr) / len(tr)
        out.append((w <= TREE_WRONG, f"tree: {w:.1%} wrong executions (<= {TREE_WRONG:.0%}) "
                                     f"in {len(tr)} sessions"))
    hard = _cal(runs, "tree", "fixed", plant, HARD_DELAYS)
    if hard and all(L in {r["letter"] for r in hard} for L in PAPER_II):
        worse = [f"{L} {_mean([r['hidden_latency_s'] for r in hard if r['letter'] == L]):.2f}"
                 f" < {steps * (1 - 1 / SPEEDUP) * DT:.2f}" for L, steps in PAPER_II.items()
                 if min(r["hidden_latency_s"] or -np.inf for r in hard if r["letter"] == L)
                 < steps * (1 - 1 / SPEEDUP) * DT]
        out.append((not worse, "tree beats the paper's hidden latency for "
                               f"{','.join(PAPER_II)} at 1.5 and 2 s"
                               + (f" (not: {'; '.join(worse)})" if worse else "")))
    for proto in ("II", "III", "tree"):
        fixed, fit = _cal(runs, proto, "fixed", plant), _cal(runs, proto, "fit", plant)
        if not (fixed and fit):
            continue
        cf, cx = _coverage(fit), _coverage(fixed)
        out.append((cf >= cx, f"{proto} speed-up on demand: zero-lag coverage {cf:.0%} vs "
                              f"fixed {cx:.0%}"))
        for key, name in (("peak_acc", "peak acceleration"), ("peak_jerk", "peak jerk"),
                          ("spatial_error_cm", "spatial error per control tick"),
                          ("path_error_cm", "spatial error per unit of progress")):
            a, b = _mean([r[key] for r in fit]), _mean([r[key] for r in fixed])
            out.append((a < b, f"{proto} speed-up on demand: lower mean {name} than fixed: "
                               f"{a:.4g} vs {b:.4g}"))
    return out


def tree_bound(train, bank, letters, quick: bool) -> list[dict]:
    """The measured bound of :mod:`teleseg.bench.treebound` (training demonstrations only):
    the calibrated sure rule at the tree's tolerance, 3 and 8 cm, cross-validated and
    in-sample posteriors, looser sure rules at 8 cm (cross-validated), and speculation on sets
    of letters (:func:`~teleseg.bench.treebound.bound_records`'s ``node_rule``); ``--quick``: the
    in-sample posteriors of the quick letters, the tree's tolerance."""
    from .treebound import bound_records, cv_posteriors, insample_posteriors

    if quick:
        return bound_records(train, bank, tolerances=(None,), kinds=("in-sample",),
                             letters=letters)
    post = {"cv": cv_posteriors(train, bank), "in-sample": insample_posteriors(train, bank)}
    recs = bound_records(train, bank, tolerances=(None, 3.0, 8.0), posteriors=post)
    recs += [r for r in bound_records(
        train, bank, tolerances=(8.0,), kinds=("cv",), posteriors=post, rules=BOUND_RULES)
        if (r["threshold"], r["window"]) != (0.99, 10)]
    for node_rule in ((0.9, 3), (0.5, 1)):  # speculation on sets, letters still sure
        recs += bound_records(train, bank, tolerances=(None, 8.0), kinds=("cv",),
                              posteriors=post, node_rule=node_rule)
    return recs


BOUND_RULES = ((0.95, 5), (0.9, 10), (0.9, 3), (0.8, 5), (0.99, 1), (0.5, 1))
"""Looser sure rules the bound tries (threshold, samples): a rule that still makes <= 1 %
wrong executions on the training demonstrations bounds as well as the calibrated one."""


# ------------------------------------------------------------------------- main
def main(argv=None) -> int:
    from ..cli import checks

    ap = checks.Parser(prog="teleseg bench latency", description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=checks.data_spec, default=None,
                    help="data spec (default: 2dletters if present)")
    ap.add_argument("--bank", type=checks.existing_file, default=None,
                    help="a bank trained at 60 Hz (default: train)")
    ap.add_argument("--quick", action="store_true",
                    help="3 letters, 2 delays, one plant, calibration grids of two values")
    ap.add_argument("--workers", type=checks.positive_int, default=2)
    ap.add_argument("--control-hz", type=checks.positive_float, default=250.0)
    ap.add_argument("--plants", type=checks.plants, default=None,
                    help="integrator,arm (default: both if MuJoCo)")
    ap.add_argument("--protocols", default=None, type=_protocol_list,
                    help=f"comma-separated subset of {','.join(PROTOCOLS)} (default: all; the "
                         f"oracle is always run, the shares are of it)")
    ap.add_argument("--rules", default=("paper", "calibrated"), type=_rule_list,
                    help="commit rules of II and III: paper,calibrated (default both; the tree "
                         "runs with the calibrated rule only)")
    ap.add_argument("--delays", default=None, type=_delay_list,
                    help="constant one-way delays of the sweep, s, comma-separated (default "
                         f"{','.join(f'{d:g}' for d in DELAYS)}; given: no jittered or lossy "
                         "links)")
    ap.add_argument("--skip-operator", action="store_true",
                    help="without item 5 (one operator off the demonstrations' speed)")
    ap.add_argument("--json", type=checks.writable_file, default=None)
    ap.add_argument("--csv", type=checks.writable_file, default=None)
    ap.add_argument("--out", default=None, help="folder for the table and figures")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    spec, train, test, bank = prepare(args.data, args.bank, args.quick)
    letters = list(bank.labels[:3]) if args.quick else list(bank.labels)
    delays = (0.0, 1.0) if args.quick else DELAYS
    if args.delays is not None:
        delays = args.delays
    if args.plants:
        plants = list(args.plants)
    else:
        plants = ["integrator"]
        if not args.quick:
            try:
                import mujoco  # noqa: F401

                plants.append("arm")
            except ImportError:
                print("note: MuJoCo not installed (pip install teleseg[arm]): integrator only",
                      file=sys.stderr)
    first = {L: test[L].pos[0] for L in bank.labels}
    jobs = []
    protocols = PROTOCOLS if args.protocols is None else args.protocols
    for plant in plants:
        for proto in protocols:
            rules = {"II": ("paper", "calibrated"), "III": ("paper", "calibrated"),
                     "tree": ("calibrated",)}.get(proto, ("-",))
            rules = tuple(r for r in rules if r == "-" or r in args.rules)
            for rule in rules:
                scen = [_scen(d) for d in delays]
                if rule == "calibrated" and args.quick and proto != "tree":
                    scen = [_scen(1.0)]  # (the full run: the calibrated rule at every delay)
                if plant == "integrator" and rule not in ("calibrated",) and not args.quick \
                        and args.delays is None:
                    scen += list(EXTRA)
                # the speed-up on demand beside the fixed one, with the calibrated rule
                modes = ("fixed", "fit") if rule == "calibrated" and (
                    proto == "tree" or not args.quick) else ("fixed",)
                for mode in modes:
                    for sc in scen:
                        for L in letters:
                            jobs.append((plant, proto, L, sc, args.control_hz, rule, mode))
    op_jobs = [(tempo, adapt, letters, args.control_hz, 0)
               for tempo in ((1.25,) if args.quick else OPERATOR_TEMPOS) for adapt in (False, True)]
    if args.skip_operator:
        op_jobs = []
    with tempfile.TemporaryDirectory() as tmp:
        bank_file = Path(tmp) / "bank.tsb"
        test_file = Path(tmp) / "test.npz"
        from ..cloud.bank import save_bank

        save_bank(bank, bank_file)
        np.savez(test_file, **first)
        if args.workers > 1:
            import multiprocessing as mp

            ctx = mp.get_context("fork")
            with ctx.Pool(args.workers, _init_worker, (str(bank_file), str(test_file))) as pool:
                runs = pool.map(_run, jobs, chunksize=4)
                operator = pool.map(_run_operator, op_jobs, chunksize=1)
        else:
            _init_worker(str(bank_file), str(test_file))
            runs = [_run(j) for j in jobs]
            operator = [_run_operator(j) for j in op_jobs]
    operator = [r for rs in operator for r in rs]
    t_runs = time.perf_counter() - t_start
    test_all = {L: test[L].pos for L in bank.labels} if not args.quick else \
        {L: test[L].pos[:2] for L in letters}
    from ..recognition import CommitRule

    commits = commit_study(bank, test_all, {"paper": lambda: CommitRule(window=40),
                                            "calibrated": calibrated_rule})
    bound = tree_bound(train, bank, letters, args.quick) if "tree" in protocols else []
    p1 = protocol_i_table(bank)
    p2 = protocol_ii_table(bank, first) if not args.quick else []
    targets = check_targets(runs, commits, operator) + tree_targets(runs, plants)
    text = [f"data {spec} at 60 Hz, speed-up {SPEEDUP:g}, control {args.control_hz:g} Hz, "
            f"{len(runs)} sessions of the sweep and {len(operator)} of item 5 in "
            f"{t_runs:.0f} s ({args.workers} workers); recognizer "
            f"{bank.recognizer_summary()}", "",
            "## Protocol I: stationary-point segments of A (paper 63/43/81/12 steps)", "",
            "| segment | steps | tolerable steps | tolerable s | paper steps | paper s |",
            "|---|---:|---:|---:|---:|---:|"]
    for r in p1:
        text.append(f"| {r['segment']} | {r['steps']} | {r['tolerable_steps']:.1f} | "
                    f"{r['tolerable_s']:.2f} | {r['paper_steps']} | {r['paper_s']} |")
    if p2:
        text += ["", "## Protocol II: second phase (paper's rule, first held-out demo)", "",
                 "| letter | committed | commit step | 2nd phase steps | hidden s | paper steps "
                 "| paper hidden s |", "|---|---|---:|---:|---:|---:|---:|"]
        for r in p2:
            if r["commit_step"] is None:
                text.append(f"| {r['letter']} | none | | | | {r['paper_steps']} | |")
                continue
            text.append(f"| {r['letter']} | {r['committed']} | {r['commit_step']} | "
                        f"{r['second_phase_steps']} | {r['hidden_s']:.2f} | "
                        f"{r['paper_steps']} | {r['paper_hidden_s']:.2f} |")
    text += ["", "## Sweep: mean completion lag (s) per constant delay", "",
             summarize(runs, plants, delays), ""]
    text += filter_lines(runs, plants)
    scen_extra = [s for s in EXTRA if any(r["scenario"] == s for r in runs)]
    if scen_extra:
        text += ["## Jittered and lossy links (integrator): mean lag / hidden latency (s), over "
                 "the sessions that finished (finished / all)", "",
                 "| protocol | " + " | ".join(scen_extra) + " |",
                 "|---|" + "---:|" * len(scen_extra)]
        for proto in PROTOCOLS:
            cells = []
            for s in scen_extra:
                rs = [r for r in runs if r["protocol"] == proto and r["scenario"] == s]
                done = [r for r in rs if r["completion_lag_s"] is not None]
                cells.append(f"{_mean([r['completion_lag_s'] for r in done]):.2f} / "
                             f"{_mean([r['hidden_latency_s'] for r in done]):.2f} "
                             f"({len(done)}/{len(rs)})")
            text.append(f"| {proto} | " + " | ".join(cells) + " |")
        text.append("")
    text += tree_lines(runs, plants, delays, bank)
    from .treebound import bound_lines

    text += bound_lines(bound)
    text += operator_lines(operator)
    text += ["## Commit rules over all held-out demonstrations (Remote alone)", "",
             "| rule | commits | wrong | no commit | median commit point |",
             "|---|---:|---:|---:|---:|"]
    for rule in ("paper", "calibrated"):
        cs = [c for c in commits if c["rule"] == rule]
        made = [c for c in cs if c["committed"] is not None]
        wrong = sum(c["wrong"] for c in cs)
        med = np.median([c["commit_fraction"] for c in made]) if made else float("nan")
        text.append(f"| {rule} | {len(made)}/{len(cs)} | {wrong} ({wrong / max(len(cs), 1):.1%})"
                    f" | {len(cs) - len(made)} | {med:.0%} |")
    text += ["", "## Wrong executions per protocol and commit rule (every session of the sweep)",
             "", "| protocol | rule | sessions | wrong | extra path cm | recovery s (recovered) "
             "| peak error cm | spatial error cm, wrong / right |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]
    for proto in ("I", "II", "III", "tree"):
        for rule in ("-", "paper", "calibrated"):
            rs = [r for r in runs if r["protocol"] == proto and r["rule"] == rule]
            if not rs:
                continue
            bad = [r for r in rs if r["wrong_commit"] is True]
            good = [r for r in rs if r["wrong_commit"] is not True]
            rec = [r["recovery_s"] for r in bad if r["recovery_s"] is not None]
            text.append(
                f"| {proto} | {rule} | {len(rs)} | {len(bad)} ({len(bad) / len(rs):.1%}) | "
                f"{_mean([r['extra_path_cm'] for r in bad]):.1f} | {_mean(rec):.2f} "
                f"({len(rec)}/{len(bad)}) | {_mean([r['peak_error_cm'] for r in bad]):.1f} | "
                f"{_mean([r['spatial_error_cm'] for r in bad]):.2f} / "
                f"{_mean([r['spatial_error_cm'] for r in good]):.2f} |")
    wrong_runs = [r for r in runs if r["wrong_commit"] is True]
    text += ["", f"What a wrong commit cost in the sweep ({len(wrong_runs)} sessions): mean "
             f"spatial error {_mean([r['spatial_error_cm'] for r in wrong_runs]):.2f} cm, peak "
             f"{_mean([r['peak_error_cm'] for r in wrong_runs]):.2f} cm, revisions "
             f"{_mean([r['revisions'] for r in wrong_runs]):.2f}, vs "
             f"{_mean([r['spatial_error_cm'] for r in runs if not r['wrong_commit']]):.2f} cm "
             f"without.", ""]
    for ok, msg in targets:
        text.append(f"{'PASS' if ok else 'FAIL'}: {msg}")
    report = "\n".join(text)
    print(report)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "latency.md").write_text(report + "\n")
        traces = path_traces(bank, first, [L for L in ("B", "G", "K") if L in letters]
                             or letters[:2], args.control_hz)
        for p in figures(runs, plants, delays, traces, out):
            print(f"wrote {p}")
    if args.json:
        Path(args.json).write_text(json.dumps(
            {"runs": runs, "protocol_I": p1, "protocol_II": p2, "commits": commits,
             "operator": operator, "tree_bound": bound,
             "targets": [{"pass": ok, "target": m} for ok, m in targets]}, indent=1,
            default=float))
    if args.csv:
        keys = sorted({k for r in runs for k in r if not isinstance(r[k], dict)})
        with open(args.csv, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=keys, extrasaction="ignore")
            w.writeheader()
            w.writerows(runs)
    from .targets import exit_status

    return exit_status([ok for ok, _ in targets], args.quick)


if __name__ == "__main__":
    sys.exit(main())
