"""The synthesis of this checkout against another commit's, on the same inputs in one process:
``python bench/synthesis_ab.py BASELINE [--bank PATH] [--demos N] [--repeat 3]``.

``BASELINE`` (a commit of this repository) has its ``src/teleseg/synthesis`` extracted with
``git archive`` into a temporary folder and imported beside this checkout's as the package
``synthesis_base`` (its imports of the rest of teleseg resolve to this checkout's; the
package's own imports are relative). Three tables, old against new, each call on identical
inputs, the two versions alternating:

1. ``bench speed``'s call: a 200-step synthesis from the start of every letter (median wall
   time of ``--calls`` calls each);
2. the recognition benchmark's calls (:func:`teleseg.bench.recbench.methods._teleseg_task`):
   at every fraction of every test demonstration (``--demos`` per letter, 0: all of both
   splits), the belief-based synthesis over the true remaining length and the Edge's plan
   from the timeline (:mod:`teleseg.bench.recbench.edgepath`), CPU time of all of them;
3. the Edge's plan within the default robot limits (150 cm/s, 2000 cm/s^2) at s = 2
   (``synthesize_fast``, limited rollout).

Each table says how far the outputs of the two versions are apart (relative to their scale)
and whether the state sequences agree. Prints the load beside the figures. Needs 2Dletters.
"""

from __future__ import annotations

import argparse
import importlib
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from functools import partial
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FRACTIONS = tuple(round(0.05 * i, 2) for i in range(21))  # recbench's


def load_baseline(commit: str, into: Path):
    """Import ``commit``'s synthesis package as ``synthesis_base`` (modules reference, retime,
    trajectory)."""
    tar = into / "synthesis.tar"
    with open(tar, "wb") as fh:
        subprocess.run(["git", "-C", str(ROOT), "archive", commit, "src/teleseg/synthesis"],
                       stdout=fh, check=True)
    with tarfile.open(tar) as tf:
        tf.extractall(into, filter="data")
    (into / "src/teleseg/synthesis").rename(into / "synthesis_base")
    sys.path.insert(0, str(into))
    return {m: importlib.import_module(f"synthesis_base.{m}")
            for m in ("reference", "retime", "trajectory")}


def rel(a, b) -> float:
    return float(np.abs(np.asarray(a) - np.asarray(b)).max() / max(np.abs(b).max(), 1e-300))


def _start(bank, test, lab):
    """Letter ``lab``'s model, its start belief and the first test demonstration's first
    position: bench speed's synthesis inputs."""
    from teleseg.models import hsmm

    p = bank.hsmm
    i = bank.index(lab)
    return p[i], hsmm.initial_alpha(p.initial_probs[i], p.duration_pmf[i]), test[lab].pos[0, 0]


def _alternate(fs, calls: int) -> tuple[float, float]:
    """Median ms of the two calls ``fs`` (old, new), timed in turn ``calls`` times each."""
    ts = [[], []]
    for _ in range(calls):
        for k in (0, 1):
            t0 = time.perf_counter()
            fs[k]()
            ts[k].append(time.perf_counter() - t0)
    return np.median(ts[0]) * 1e3, np.median(ts[1]) * 1e3


def table_speed(bank, test, old, new, calls: int) -> list[str]:
    rows = []
    for lab in bank.labels:
        model, alpha, x0 = _start(bank, test, lab)
        fs = [partial(m.synthesize, model, alpha, 200, x0, bank.dt, kinds=bank.kinds)
              for m in (old["reference"], new["reference"])]
        a, b = fs[0](), fs[1]()
        same = bool(np.array_equal(a.states, b.states))
        rows.append((*_alternate(fs, calls), rel(b.positions, a.positions), same))
    r = np.array([x[:3] for x in rows])
    return ["| 200-step synthesis from a letter's start | old ms | new ms | old/new | "
            "max rel. diff. | states equal |", "|---|---:|---:|---:|---:|---|",
            f"| letter {bank.labels[0]} (bench speed's) | {r[0, 0]:.3f} | {r[0, 1]:.3f} | "
            f"{r[0, 0] / r[0, 1]:.2f} | {r[0, 2]:.1e} | {rows[0][3]} |",
            f"| median of {len(rows)} letters | {np.median(r[:, 0]):.3f} | "
            f"{np.median(r[:, 1]):.3f} | {np.median(r[:, 0] / r[:, 1]):.2f} | "
            f"{r[:, 2].max():.1e} | {all(x[3] for x in rows)} |"]


def recbench_calls(bank, train, test, demos: int) -> list[tuple]:
    """The (belief, edge) synthesis inputs of recbench's teleseg task, clean sensor."""
    from teleseg.bench.recbench.splits import prefix_lengths
    from teleseg.data.features import features
    from teleseg.recognition.online import LetterFilter

    labels = list(bank.labels)
    if demos > 0:
        pos = np.concatenate([test[L].pos[:demos] for L in labels])
    else:
        pos = np.concatenate([test[L].pos for L in labels] + [train[L].pos for L in labels])
    x = features(pos, test.dt, bank.kinds)
    state = features(pos, test.dt, ("pos", "vel"))
    M, T, _ = x.shape
    want = set(prefix_lengths(FRACTIONS, T).tolist())
    f = LetterFilter.from_bank(bank, None, batch_shape=(M,))
    params = [bank.hsmm[i] for i in range(len(labels))]
    states = np.empty((M, T, len(labels)), dtype=np.int16)
    times = np.arange(T) * bank.dt
    calls = []
    for t in range(T):
        r = f.update(x[:, t])
        states[:, t] = r.state
        n = t + 1
        if n not in want or n >= T:
            continue
        alpha = f.alpha()
        for m in range(M):
            L = int(r.top[m])
            calls.append((params[L], alpha[m, L], state[m, n - 1], pos[m, n:], labels[L],
                          states[m, :n, L].copy(), times[:n]))
    return calls


def table_recbench(bank, calls, old, new, repeat: int) -> list[str]:
    from teleseg.bench.recbench.edgepath import path_error, timeline_message
    from teleseg.protocols import edge as edge_mod
    from teleseg.synthesis.lqt import LQTError

    def belief(mods, c):
        p, a, x0, rest = c[:4]
        tr = mods["reference"].synthesize(p, a, len(rest), x0, bank.dt, kinds=bank.kinds)
        return path_error(tr.positions[1:], rest)

    def edge(mods, c):  # edgepath.edge_plan, PlanJob.compute's steps, without limits
        _, _, x0, rest, lab, st, tm = c
        msg = timeline_message(bank, lab, st, tm)
        job = edge_mod.PlanJob(0, msg, msg.t_op, msg.t_op, np.asarray(x0, float), True, None,
                               True)
        pm = edge_mod.command_model(bank, job.msg, job.shrink)
        al = edge_mod.alpha_at(pm, job.msg.entries, job.start, bank.dt)
        tr = mods["retime"].synthesize_fast(pm, al, job.x0, bank.dt, speedup=job.msg.speedup,
                                            limits=None, kinds=bank.kinds,
                                            on_infeasible="fastest")
        return path_error(tr.positions[1:], rest)

    def safe(fn, mods, c):
        try:
            return fn(mods, c)
        except (LQTError, ValueError):
            return np.nan

    lines = ["| recbench's synthesis calls | calls | old CPU s | new CPU s | old/new | "
             "max rel. diff. of the error | failures equal |", "|---|---:|---:|---:|---:|---:|---|"]
    tot = [0.0, 0.0]
    for name, fn in (("belief-based", belief), ("Edge's path", edge)):
        err = [np.array([safe(fn, m, c) for c in calls]) for m in (old, new)]
        same_nan = bool(np.array_equal(np.isnan(err[0]), np.isnan(err[1])))
        ok = np.isfinite(err[0]) & np.isfinite(err[1])
        d = float(np.max(np.abs(err[0][ok] - err[1][ok]) / np.abs(err[0][ok])))
        cpu = [[], []]
        for _ in range(repeat):
            for k, m in enumerate((old, new)):
                t0 = time.process_time()
                for c in calls:
                    safe(fn, m, c)
                cpu[k].append(time.process_time() - t0)
        o, n = min(cpu[0]), min(cpu[1])
        tot[0] += o
        tot[1] += n
        lines.append(f"| {name} | {len(calls)} | {o:.3f} | {n:.3f} | {o / n:.2f} | {d:.1e} | "
                     f"{same_nan} |")
    lines.append(f"| both | {2 * len(calls)} | {tot[0]:.3f} | {tot[1]:.3f} | "
                 f"{tot[0] / tot[1]:.2f} | | |")
    return lines


def table_limits(bank, test, old, new, calls: int) -> list[str]:
    rows = []
    for lab in bank.labels:
        model, alpha, x0 = _start(bank, test, lab)
        fs = [partial(m["retime"].synthesize_fast, model, alpha, x0, bank.dt, 2.0,
                      m["trajectory"].Limits(150.0, 2000.0), kinds=bank.kinds,
                      on_infeasible="fastest") for m in (old, new)]
        a, b = fs[0](), fs[1]()
        same = (bool(np.array_equal(a.states, b.states)) and a.n_clipped == b.n_clipped)
        rows.append((*_alternate(fs, calls),
                     max(rel(b.positions, a.positions), abs(b.speedup / a.speedup - 1)), same))
    r = np.array([x[:3] for x in rows])
    return ["| Edge's plan at s = 2 within 150 cm/s, 2000 cm/s^2 | old ms | new ms | old/new | "
            "max rel. diff. (path, s) | states, clipped steps equal |",
            "|---|---:|---:|---:|---:|---|",
            f"| median of {len(rows)} letters | {np.median(r[:, 0]):.3f} | "
            f"{np.median(r[:, 1]):.3f} | {np.median(r[:, 0] / r[:, 1]):.2f} | "
            f"{r[:, 2].max():.1e} | {all(x[3] for x in rows)} |"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("baseline", help="commit whose synthesis is the baseline")
    ap.add_argument("--bank", default=None, help="a saved bank (default: train one, 8 demos)")
    ap.add_argument("--demos", type=int, default=1,
                    help="test demonstrations per letter for the recbench table (0: all of "
                         "both splits, as the benchmark)")
    ap.add_argument("--repeat", type=int, default=3, help="CPU-time repeats (the minimum)")
    ap.add_argument("--calls", type=int, default=100, help="timed calls per letter")
    args = ap.parse_args(argv)
    if args.demos < 0 or args.repeat < 1 or args.calls < 1:
        ap.error("--demos must be >= 0, --repeat and --calls >= 1")
    try:
        subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--verify", args.baseline],
                       check=True, capture_output=True)
    except subprocess.CalledProcessError:
        ap.error(f"not a commit of {ROOT}: {args.baseline}")
    from teleseg.cloud.bank import load_bank
    from teleseg.cloud.train import TrainConfig, train_bank
    from teleseg.data.sources import load_dataset

    ds = load_dataset("2dletters")
    train, test = ds.split(8)
    bank = load_bank(args.bank) if args.bank else train_bank(train, TrainConfig())
    import teleseg.synthesis.reference
    import teleseg.synthesis.retime
    import teleseg.synthesis.trajectory

    new = {"reference": teleseg.synthesis.reference, "retime": teleseg.synthesis.retime,
           "trajectory": teleseg.synthesis.trajectory}
    with tempfile.TemporaryDirectory() as tmp:
        old = load_baseline(args.baseline, Path(tmp))
        print(f"baseline {args.baseline}, new {teleseg.synthesis.reference.__file__}; "
              f"load {os.getloadavg()[0]:.2f}")
        print("\n".join(table_speed(bank, test, old, new, args.calls)), "\n")
        calls = recbench_calls(bank, train, test, args.demos)
        print("\n".join(table_recbench(bank, calls, old, new, args.repeat)), "\n")
        print("\n".join(table_limits(bank, test, old, new, max(1, args.calls // 2))))
        print(f"load {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
