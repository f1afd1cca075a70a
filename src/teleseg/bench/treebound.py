"""How much latency can a protocol that commits only when it is sure hide? A measured bound.

Issue 15 asks the tree protocol to hide >= 90 % of the oracle's hidden latency at 1.5 and 2 s
one way. Before designing for it, this module measures what *any* protocol can hide that
executes autonomously only what it is sure of -- a letter, or any set of letters (a node,
whatever tree it comes from) -- on the recognizer's calibrated posteriors of the **training**
demonstrations (never the test ones):

- *sure* is the calibrated commit rule applied to a set of letters: the set's posterior (the sum
  of its letters' tempered posteriors) at least ``threshold`` (0.99) for ``window`` (10)
  consecutive samples. At each sample the candidate set is the smallest one that reaches the
  threshold (the top letters until their posterior sums to it): the set with the longest shared
  motion among those that are sure (a superset never shares more);
- what a sure set lets the robot execute is the motion all its letters share: their nominal
  paths (:func:`teleseg.protocols.prefix.nominal_paths`) stay within ``tol_cm`` of each other
  at equal times for the set's ``shared`` seconds (complete linkage,
  :func:`teleseg.cloud.tree.shared_times`); a single letter: all of it;
- an ideal robot (no plant, no limits, no synthesis error) starts when the first sample arrives,
  moves at speed-up ``s`` along the letter while it is within what it knows -- the samples
  received (``w - d`` at wall time ``w``, one-way delay ``d``) or the shared motion of a set
  sure by then -- and otherwise follows the samples. It finishes ``f`` after the first sample
  reached it, whatever ``d``: the hidden latency is ``min(d, T - f)`` (the benchmark's
  definition, ``d - max(lag, 0)``), the oracle's ``min(d, (1 - 1/s) T)``.

A sure set that does not hold the letter drawn is a wrong execution (counted, and its motion is
not credited). Two posteriors are used: *cross-validated* (the calibration's 2 folds of the
training demonstrations: banks trained on half of them recognize the other half, with the
bank's calibrated temperature, tails and duration spreads) and *in-sample* (the bank recognizes
its own training demonstrations: the recognizer at its most confident, an optimistic bound).

``bound_records`` returns one record per (posterior, tolerance, delay): the bound's share of the
ideal oracle, next to the same ideal robot with letters only (Protocol II's calibrated rule) and
with the bank's motion tree's super-nodes only, so that the model can be compared with the
sessions of :mod:`teleseg.bench.latency`.
"""

from __future__ import annotations

import numpy as np

DEFAULT_TOLERANCES = (None, 3.0, 5.0)
"""cm; None: the tree's own tolerance (one state's spread, :func:`default_tolerance`)."""


def cv_posteriors(train, bank, folds: int = 2,
                  letters=None) -> tuple[np.ndarray, np.ndarray, list]:
    """Cross-validated tempered posteriors of the training demonstrations.

    Returns ``post`` (n, T, L), ``y`` (n,) letter indices and the demonstrations' positions
    (n arrays (T, 2)); fold ``f`` holds demonstrations ``i % folds == f`` of every letter, as in
    :func:`teleseg.recognition.calibrate.calibrate_temperature`; ``letters``: recognize the
    demonstrations of these labels only.
    """
    from ..cloud.train import TrainConfig, train_bank
    from ..data.dataset import Dataset
    from ..data.features import features
    from ..recognition.online import recognize_batch

    posts, ys, poss = [], [], []
    for f in range(folds):
        tr, te = {}, {}
        for L in train:
            idx = np.arange(train[L].n_demos)
            tr[L] = train[L].subset(idx[idx % folds != f])
            te[L] = train[L].subset(idx[idx % folds == f])
        fb = train_bank(Dataset(train.name + f"/bound{f}", tr), TrainConfig())
        fb = fb.with_calibration(bank.calibration)
        mine = [L for L in bank.labels if letters is None or L in letters]
        pos = np.concatenate([te[L].pos for L in mine])
        x = features(pos, bank.dt, bank.kinds)
        r = recognize_batch(fb.recognition_hsmm(), x, temperature=bank.temperature,
                            dof=bank.dof)
        posts.append(r.posterior)
        ys.append(np.concatenate([np.full(te[L].n_demos, bank.index(L)) for L in mine]))
        poss += list(pos)
    return np.concatenate(posts), np.concatenate(ys), poss


def insample_posteriors(train, bank, letters=None) -> tuple[np.ndarray, np.ndarray, list]:
    """The bank's tempered posteriors of its own training demonstrations (optimistic)."""
    from ..data.features import features
    from ..recognition.online import recognize_batch

    mine = [L for L in bank.labels if letters is None or L in letters]
    pos = np.concatenate([train[L].pos for L in mine])
    x = features(pos, bank.dt, bank.kinds)
    r = recognize_batch(bank.recognition_hsmm(), x, temperature=bank.temperature, dof=bank.dof)
    y = np.concatenate([np.full(train[L].n_demos, bank.index(L)) for L in mine])
    return r.posterior, y, list(pos)


def set_shared(members, S: np.ndarray) -> float:
    """Seconds every member's nominal path stays within the tolerance of every other's
    (complete linkage of the shared-time matrix ``S``); one letter: its duration."""
    m = list(members)
    return float(S[np.ix_(m, m)].min())


def sure_events(post: np.ndarray, threshold: float = 0.99, window: int = 10,
                sets: str = "any", node_sets=()) -> list[tuple[int, tuple[int, ...]]]:
    """The samples ``k`` of one demonstration at which a set of letters is sure (its posterior
    at least ``threshold`` for the ``window`` samples up to ``k``), with the set: ``sets`` is
    ``any`` (at each sample the smallest set reaching ``threshold``: the top letters),
    ``letters`` (the top letter only: Protocol II's calibrated rule) or ``nodes`` (the sets of
    ``node_sets`` and the top letter)."""
    n, L = post.shape
    order = np.argsort(-post, axis=1)
    csum = np.take_along_axis(post, order, 1).cumsum(1)
    masks = []  # (n, L) 0/1 per kind of candidate: the candidate set at each sample
    if sets == "any":
        j = (csum < threshold - 1e-12).sum(1) + 1  # the top j letters reach the threshold
        rank = np.empty_like(order)
        np.put_along_axis(rank, order, np.arange(L)[None].repeat(n, 0), 1)
        masks.append(rank < j[:, None])
    else:
        masks.append(np.arange(L)[None] == order[:, :1])
        if sets == "nodes":
            for m in node_sets:
                z = np.zeros((n, L), bool)
                z[:, list(m)] = True
                masks.append(z)
    out = []
    for M in masks:
        ok = np.ones(n, bool)
        ok[:window - 1] = False
        for o in range(window):  # the set at k held the threshold at k - o
            mass = np.full(n, -1.0)
            mass[o:] = (post[:n - o] * M[o:]).sum(1)
            ok &= mass >= threshold
        ks = np.flatnonzero(ok)
        if ks.size:
            change = np.r_[True, np.any(M[ks[1:]] != M[ks[:-1]], axis=1)
                           | (np.diff(ks) > 1)]  # a new set, or the same sure again
            for k in ks[change]:
                out.append((int(k), tuple(int(i) for i in np.flatnonzero(M[k]))))
    out.sort()
    return out


def known_horizon(events, y: int, n: int, S: np.ndarray, T: float,
                  dt: float) -> tuple[np.ndarray, bool, list]:
    """Per sample ``k``: how far along the letter (s of operator time) the robot may go
    autonomously with what the Remote knows after sample ``k`` (at least ``k dt``: the samples
    themselves), non-decreasing; whether a wrong set was ever sure; the sure sets that
    extended the horizon (set, sample). ``events``: :func:`sure_events`."""
    K = np.arange(n) * dt
    best = 0.0
    wrong = False
    used = []
    seen: dict = {}
    for k, c in events:
        if y not in c:
            wrong = True
            continue
        h = seen.get(c)
        if h is None:
            h = seen[c] = T if len(c) == 1 else min(set_shared(c, S), T)
        if h > best:
            best = h
            used.append((c, k))
        K[k] = max(K[k], best)
    return np.maximum.accumulate(K), wrong, used


def ideal_finish(K: np.ndarray, T: float, dt: float, speedup: float) -> float:
    """Time from the first sample's arrival until an ideal robot has drawn the letter (module
    docstring): speed-up ``speedup`` while within what it knows, ``max(K[k], w)`` while sample
    ``k`` is the newest received (``w`` the wall time since the first one), else following.
    Exact: within one sample interval what it knows only grows, at rate <= 1 < ``speedup``,
    so the progress is ``min(p0 + speedup * tau, known(w0 + tau))``."""
    p = 0.0
    n = len(K)
    for k in range(n):
        w0, a = k * dt, float(K[k])
        tau = max((T - p) / speedup, 0.0 if a >= T - 1e-12 else T - w0)
        if tau <= dt or k == n - 1:
            return w0 + tau
        p = min(p + speedup * dt, max(a, w0 + dt))
    return n * dt


def bound_records(train, bank, delays=(1.5, 2.0), tolerances=DEFAULT_TOLERANCES,
                  speedup: float = 2.0, threshold: float = 0.99, window: int = 10,
                  kinds=("cv", "in-sample"), folds: int = 2, posteriors=None,
                  letters=None, rules=None, node_rule=None) -> list[dict]:
    """The bound's records (module docstring), one per (posterior kind, tolerance, delay).

    ``posteriors``: ``{kind: (post, y, pos)}`` already computed (else computed here);
    ``letters``: the demonstrations of these labels only (the posteriors stay over all);
    ``rules``: (threshold, window) pairs of the sure rule to try beside the calibrated one
    (``threshold``, ``window``), each with every tolerance: a looser rule may still make
    <= 1 % wrong executions, and then it bounds too; ``node_rule``: (threshold, window) of
    *speculation*: sets of two letters or more are executed by this (looser) rule, letters
    still by the sure one; a set that does not hold the letter drawn is then a wrong
    speculation (``wrong_any``), which an Edge would blend away, here at no cost (optimistic).
    """
    rules = [(float(threshold), int(window))] + [
        (float(a), int(b)) for a, b in (rules or ()) if (a, b) != (threshold, window)]
    posteriors = dict(posteriors or {})
    for kind in kinds:
        if kind not in posteriors:
            posteriors[kind] = (cv_posteriors(train, bank, folds, letters) if kind == "cv"
                                else insample_posteriors(train, bank, letters))
    out = []
    for thr, win in rules:
        out += _bound_records(train, bank, delays, tolerances, speedup, thr, win, kinds, folds,
                              posteriors, letters, node_rule)
    return out


def _bound_records(train, bank, delays, tolerances, speedup, threshold, window, kinds, folds,
                   posteriors, letters, node_rule=None) -> list[dict]:
    from ..cloud.tree import build_tree, default_tolerance, shared_times
    from ..protocols.prefix import nominal_paths

    paths = nominal_paths(bank)
    dt = bank.dt
    out = []
    for kind in kinds:
        post, y, pos = posteriors[kind]
        if letters is not None:
            keep = np.flatnonzero(np.isin(y, [bank.index(L) for L in letters]))
            post, y, pos = post[keep], y[keep], [pos[i] for i in keep]
        events = [{} for _ in y]  # the sure sets do not depend on the tolerance (but nodes')
        for tol in tolerances:
            for e in events:
                e.pop("nodes", None)
            tol_cm = default_tolerance(bank) if tol is None else float(tol)
            S = shared_times(paths, dt, tol_cm)
            tree = build_tree(bank, tol_cm=tol_cm, paths=paths)
            node_sets = [n.members for n in tree.super_nodes]
            fin = {m: [] for m in ("any", "letters", "nodes", "oracle")}
            wrong = {m: 0 for m in ("any", "letters", "nodes")}
            Ts, by_set = [], {}
            for i in range(len(y)):
                T = (len(pos[i]) - 1) * dt
                Ts.append(T)
                fin["oracle"].append(T / speedup)
                for m in ("any", "letters", "nodes"):
                    if m not in events[i]:
                        events[i][m] = sure_events(post[i], threshold, window, m, node_sets)
                        if node_rule is not None and m != "letters":  # speculation on sets
                            ev = sure_events(post[i], *node_rule, m, node_sets)
                            events[i][m] = sorted(
                                [e for e in events[i][m] if len(e[1]) == 1]
                                + [e for e in ev if len(e[1]) > 1])
                    K, w, used = known_horizon(events[i][m], int(y[i]), len(pos[i]), S, T, dt)
                    wrong[m] += w
                    fin[m].append(ideal_finish(K, T, dt, speedup))
                    if m == "any":
                        for c, _ in used:
                            if len(c) > 1:
                                name = "{" + ",".join(bank.labels[j] for j in c) + "}"
                                by_set[name] = by_set.get(name, 0) + 1
            Ts = np.array(Ts)
            for d in delays:
                hid = {m: np.minimum(d, Ts - np.array(f)) for m, f in fin.items()}
                orc = hid["oracle"].mean()
                out.append({
                    "record": "tree_bound", "posteriors": kind, "tol_cm": tol_cm,
                    "delay_s": float(d), "speedup": speedup, "threshold": threshold,
                    "window": window, "demos": int(len(y)),
                    "node_rule": None if node_rule is None else list(node_rule),
                    "oracle_hidden_s": float(orc),
                    "bound_hidden_s": float(hid["any"].mean()),
                    "bound_share": float(hid["any"].mean() / orc),
                    "letters_share": float(hid["letters"].mean() / orc),
                    "tree_nodes_share": float(hid["nodes"].mean() / orc),
                    # the smallest set at each sample is not always the one sure soonest
                    # (a larger set may hold the threshold for the window earlier): the
                    # better of the two ways
                    "best_share": float(max(hid["any"].mean(), hid["nodes"].mean()) / orc),
                    "wrong_any": wrong["any"] / len(y),
                    "wrong_letters": wrong["letters"] / len(y),
                    "wrong_nodes": wrong["nodes"] / len(y),
                    "super_nodes": [n.name for n in tree.super_nodes],
                    "sure_sets_used": dict(sorted(by_set.items(), key=lambda kv: -kv[1])[:12]),
                })
    return out


def bound_lines(records) -> list[str]:
    """The bound's table (markdown)."""
    if not records:
        return []
    lines = ["## Upper bound: any protocol that executes only what it is sure of (training "
             "demonstrations, ideal robot)", "",
             "| posteriors | sure: p >= , samples | tol cm | delay s | oracle hidden s "
             "| bound hidden s | smallest sets | letters only | tree's nodes | bound (best) "
             "| wrong (any set / letters) |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in records:
        spec = "" if not r.get("node_rule") else \
            f"; sets at {r['node_rule'][0]:g}, {r['node_rule'][1]} (speculative)"
        lines.append(f"| {r['posteriors']} | {r['threshold']:g}, {r['window']}{spec} | "
                     f"{r['tol_cm']:.2f} | {r['delay_s']:g} | "
                     f"{r['oracle_hidden_s']:.2f} | {r['bound_hidden_s']:.2f} | "
                     f"{r['bound_share']:.0%} | {r['letters_share']:.0%} | "
                     f"{r['tree_nodes_share']:.0%} | {r['best_share']:.0%} | "
                     f"{r['wrong_any']:.1%} / "
                     f"{r['wrong_letters']:.1%} |")
    sets = {}
    for r in records:
        if r["posteriors"] == "cv" and (r["threshold"], r["window"]) == (0.99, 10) \
                and not r.get("node_rule"):
            for k, v in r["sure_sets_used"].items():
                sets[(round(r["tol_cm"], 2), k)] = v
    if sets:
        lines += ["", "Sure sets of letters that extended the robot's horizon (cv, count over "
                  "demonstrations): " + "; ".join(f"{k} @ {t} cm: {v}"
                                                    for (t, k), v in sorted(sets.items())), ""]
    return lines
