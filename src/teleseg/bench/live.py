"""``teleseg bench live``: 1, 10 and 50 concurrent live sessions through one Zenoh router on
this machine, each a Remote-Edge pair drawing letters on the wall clock.

Per level of concurrency the Cloud's process (the router, serving the bank) starts, then the
sessions' nodes: the real :class:`~teleseg.live.edge.EdgeNode` and
:class:`~teleseg.live.remote.RemoteNode`, :data:`PER_HOST` sessions' Edges per process and
their Remotes in other processes (:mod:`teleseg.bench.livehost`: 50 pairs as 100
interpreters would measure interpreters), so every hop crosses processes and the router.
Session ``i`` draws ``--n-letters`` held-out letters (its own rotation of ``--letters``) with
protocol ``i mod len(--protocols)`` over ``--scenario``'s link models on receipt.

Measured, per letter (one JSON record each, ``--json``):

========================  ====================================================================
``protocol``, ``letter``  what was drawn; ``session`` (the pair), ``sessions`` (concurrency),
                          ``scenario``
``hop_delay_ms_median``   one-way delay Remote -> Edge through the router (receipt on the
``hop_delay_ms_p99``      Edge's clock, corrected by its offset estimate, minus the send time;
                          before the link model), every message of the letter
``lost``                  messages lost on the transport, both hops (gaps in the sequence
                          numbers each receiver saw; ``lost_cmd``, ``lost_back``)
``missed_deadlines``      the Edge's control ticks in the letter more than a period late or
                          skipped (``deadlines``: all that were due, ``ticks``: those run)
``completion_lag_s``,     the session table's figures, measured live
``hidden_latency_s``
``sim_completion_lag_s``  the same letter, protocol, scenario and seed in the simulator
========================  ====================================================================

and per level (the table, ``levels`` in the JSON): the delays pooled over every message of
every session, the return hop's (the robot's state as the Remote received it), lost messages,
missed deadlines over all letters' ticks, CPU per session (the hosts' CPU time over their wall
time, summed, per session, in % of one core) and the router's, the CPU a session *needs*
(Edge hosts: CPU time per control tick run times the control rate, since a starved loop skips
ticks and then uses less than it needs; Remote hosts: CPU over wall time, their work is paced
by the operator and done late rather than skipped), and the median live - simulated
difference of the completion lag.

Target (a full run exits 1 when it fails): at 10 sessions, p99 hop delay <= 5 ms and at most
0.1 % of the Edge's control deadlines missed. ``--quick``: one session, one letter (a test
runs it; it fails only when a letter does not run to its end).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

__all__ = ["PER_HOST", "main", "run_level"]

PER_HOST = 5
"""Sessions per host process (Edges in one, their Remotes in another)."""
TARGET_SESSIONS, TARGET_P99_MS, TARGET_MISSED = 10, 5.0, 0.001
RECORD_FIELDS = ("protocol", "scenario", "sessions", "session", "letter", "how",
                 "hop_delay_ms_median", "hop_delay_ms_p99", "lost", "lost_cmd", "lost_back",
                 "missed_deadlines", "deadlines", "ticks", "completion_lag_s", "hidden_latency_s",
                 "sim_completion_lag_s", "limit_violations")


def _cpu_s(pid: int) -> float | None:
    """CPU time (user + system) of process ``pid`` so far, from /proc."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _deadman(scenario: str | None) -> float:
    """The Edge's deadman time as ``teleseg live`` sets it: a few sample periods plus the
    link's jitter spread."""
    from ..net.scenarios import get_scenario

    return 0.1 + 2.0 * (get_scenario(scenario).default_jitter if scenario else 0.0)


def _read_jsonl(path: Path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()]


def run_level(n: int, bank_path: Path, out: Path, letters, protocols, scenario, seed: int,
              n_letters: int, per_host: int = PER_HOST, timeout: float | None = None,
              profile: bool = False) -> dict:
    """``n`` concurrent sessions; returns ``{"records": [...], "level": {...}}``."""
    from ..live.run import NodeDied, Processes, cloud_args, free_port, wait_for

    class Hosts(Processes):
        def start_host(self, name, *args):
            log = open(self.out / f"{name}.log", "ab")
            self._logs[name] = log
            p = subprocess.Popen([sys.executable, "-m", "teleseg.bench.livehost", *args],
                                 stdout=log, stderr=subprocess.STDOUT,
                                 stdin=subprocess.DEVNULL, env=self.env,
                                 start_new_session=True)
            self.procs[name] = p
            return p

    out.mkdir(parents=True, exist_ok=True)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    deadman = _deadman(scenario)
    sessions = [f"b{n}-{i}" for i in range(n)]
    groups = [sessions[i:i + per_host] for i in range(0, n, per_host)]
    link = ["--scenario", scenario, "--seed", str(seed)] if scenario else []
    link += ["--profile"] if profile else []
    timeout = timeout or 120.0 + 20.0 * n_letters + 1.0 * n
    t_start = time.monotonic()
    with Hosts(out) as procs:
        for f in out.glob("*.json"):
            f.unlink()
        procs.start("cloud", *cloud_args(endpoint, str(bank_path)), "--log-level", "warning")
        for g, names in enumerate(groups):
            common = ["--connect", endpoint, "--sessions", ",".join(names), "--deadman",
                      str(deadman), *link]
            procs.start_host(f"edge{g}", "edge", *common, "--json", str(out / f"edge{g}.json"))
        for g, names in enumerate(groups):
            idx = [sessions.index(s) for s in names]
            procs.start_host(f"remote{g}", "remote", "--connect", endpoint, "--sessions",
                             ",".join(names), "--protocols",
                             ",".join(protocols[i % len(protocols)] for i in idx),
                             "--letters", *letters, "--n-letters", str(n_letters),
                             "--deadman", str(deadman), *link,
                             "--json", str(out / f"remote{g}.json"))
        remotes = [f"remote{g}" for g in range(len(groups))]
        wait_for(lambda: all("sessions up" in procs.log_text(r) for r in remotes), 120, procs,
                 "every Remote host up", poll=0.1)
        cloud_pid = procs.procs["cloud"].pid
        cpu0, t0 = _cpu_s(cloud_pid), time.monotonic()

        def remotes_done():
            procs.check("cloud", *(f"edge{g}" for g in range(len(groups))))
            for r in remotes:
                p = procs.procs[r]
                if p.poll() is not None and p.returncode != 0:
                    raise NodeDied(f"{r} exited with status {p.returncode}; its log: "
                                   f"{out / (r + '.log')}")
            return all(procs.procs[r].poll() is not None for r in remotes)
        wait_for(remotes_done, timeout, None, f"{n} sessions to draw their letters", poll=0.2)
        cpu1, t1 = _cpu_s(cloud_pid), time.monotonic()
        procs.stop_all(grace=10.0)
    hosts, recs = [], []
    for g in range(len(groups)):
        for name in (f"edge{g}", f"remote{g}"):
            for rec in _read_jsonl(out / f"{name}.json"):
                (hosts if rec.get("type") == "host" else recs).append(rec)
    router = None if cpu0 is None or cpu1 is None else 100.0 * (cpu1 - cpu0) / (t1 - t0)
    res = summarize_level(n, recs, hosts, router, len(groups), scenario,
                          n_letters * n, time.monotonic() - t_start)
    res["hosts"] = hosts
    return res


def _write_profile(path: Path, n: int, hosts: list[dict]) -> None:
    """Append level ``n``'s host profiles (summed per role) to ``path``."""
    from .liveprof import table

    with open(path, "a") as fh:
        for role in ("edge", "remote"):
            hs = [h for h in hosts if h["role"] == role and h.get("profile")]
            if not hs:
                continue
            tot: dict = {}
            for h in hs:
                for k, v in h["profile"].items():
                    t = tot.setdefault(k, {"calls": 0, "cpu_s": 0.0})
                    t["calls"] += v["calls"]
                    t["cpu_s"] += v["cpu_s"]
            wall = sum(h["wall_s"] for h in hs) / len(hs)
            fh.write(f"\n### {n} session(s), {role} hosts ({len(hs)}), {wall:.1f} s\n\n")
            fh.write(table(tot, role, n, wall) + "\n")


def hop_parts(done: list[dict], hosts: list[dict]) -> dict | None:
    """The Remote -> Edge hop of every message split in three parts that add up to it (ms,
    median and p99 each): ``remote``, from the message's stamp (its send time, the sample's
    time) to when the Remote's put returned; ``transport``, from there to the Edge's receipt
    (Zenoh, the router, the Edge's callback getting the GIL); ``offset``, the Edge's clock
    estimate (every process of the bench reads the machine's one monotonic clock, so the
    true offset is 0 and the estimate is its own error). None without the Remote hosts'
    send times."""
    put = {(s, int(q)): t for h in hosts if h["role"] == "remote"
           for s, v in h["per_session"].items() for q, _, t in v.get("sent") or ()}
    rows = [(put[(r["session"], int(x[1]))] - x[2], x[3] - put[(r["session"], int(x[1]))],
             x[4]) for r in done for x in r["received"] if (r["session"], int(x[1])) in put]
    if not rows:
        return None
    a = 1e3 * np.array(rows, float)
    return {k: {"median": float(np.median(a[:, i])), "p99": float(np.quantile(a[:, i], 0.99))}
            for i, k in enumerate(("remote", "transport", "offset"))} | {"n": len(rows)}


def summarize_level(n, recs, hosts, router_cpu_pct, n_groups, scenario, expected,
                    took_s) -> dict:
    done = [r for r in recs if "ticks" in r]  # the Edge reported the letter
    hop = np.concatenate([np.array([(x[3] + x[4]) - x[2] for x in r["received"]], float)
                          for r in done] or [np.zeros(0)]) * 1e3
    missed = sum(r["missed_deadlines"] for r in done)
    ticks = sum(r["deadlines"] for r in done)  # due: the ticks run and those skipped
    back = [h["per_session"][s]["back_hop_ms"] for h in hosts if h["role"] == "remote"
            for s in h["per_session"] if h["per_session"][s]["back_hop_ms"]]
    cores = sum(h["cpu_s"] / h["wall_s"] for h in hosts if h["wall_s"] > 0)
    edge_cores = sum(h["cpu_s"] / h["wall_s"] for h in hosts
                     if h["role"] == "edge" and h["wall_s"] > 0)
    # what the sessions need, not what a loaded machine let them have: an Edge host's CPU
    # time per control tick it ran, times the control rate (a starved loop skips ticks and
    # so uses less CPU than it needs); a Remote's work is paced by its operator, every
    # sample is processed, late or not: its CPU over its wall time
    edge_need = sum(h["cpu_s"] / (h["ticks"] * h["period_s"]) for h in hosts
                    if h["role"] == "edge" and h.get("ticks"))
    remote_need = sum(h["cpu_s"] / h["wall_s"] for h in hosts
                      if h["role"] == "remote" and h["wall_s"] > 0)
    level = {
        "sessions": n, "processes": 2 * n_groups + 1, "scenario": scenario or "none",
        "letters_done": sum(r.get("how") == "done" for r in done), "letters": expected,
        # how the letters ended: done, stopped (a brake), or, with no record at all, the Edge
        # never got ready (its homing did not settle: a starved control loop)
        "outcomes": {**{h: sum(r.get("how") == h for r in recs)
                        for h in sorted({r.get("how") for r in recs})},
                     "never ready": expected - len(recs)},
        "hop_delay_ms_median": float(np.median(hop)) if hop.size else None,
        "hop_delay_ms_p99": float(np.quantile(hop, 0.99)) if hop.size else None,
        "hop_delay_ms_max": float(hop.max()) if hop.size else None,
        "back_hop_ms_median": float(np.median([b["median"] for b in back])) if back else None,
        "back_hop_ms_p99_max": max(b["p99"] for b in back) if back else None,
        "lost": int(sum(r.get("lost") or 0 for r in done)),
        "missed_deadlines": int(missed), "ticks": int(ticks),
        "missed_fraction": missed / ticks if ticks else None,
        "cpu_pct_per_session": 100.0 * cores / n if hosts else None,
        "edge_cpu_pct_per_session": 100.0 * edge_cores / n if hosts else None,
        "edge_cpu_pct_needed_per_session": 100.0 * edge_need / n if edge_need else None,
        "cpu_pct_needed_per_session": 100.0 * (edge_need + remote_need) / n
        if edge_need else None,
        "hop_parts_ms": hop_parts(done, hosts),
        # what the Edge hosts' control loops got (teleseg.live.priority), per host
        "edge_priority": [h.get("priority") for h in hosts if h["role"] == "edge"],
        "router_cpu_pct": router_cpu_pct, "load_avg_1min": os.getloadavg()[0],
        "took_s": took_s,
    }
    return {"records": recs, "level": level}


def with_sim(bank, recs, n, scenario, seed, deadman) -> list[dict]:
    """The per-letter records of the JSON, with the simulated twin's completion lag."""
    from ..live.agreement import compare

    rows = compare(bank, recs, scenario or "none", seed, "integrator", deadman)
    out = []
    for rec, row in zip(recs, rows, strict=True):
        r = {k: rec.get(k) for k in RECORD_FIELDS}
        r["sessions"], r["scenario"] = n, scenario or "none"
        r["sim_completion_lag_s"] = row.get("sim_completion_lag_s")
        r["sim_hidden_latency_s"] = row.get("sim_hidden_latency_s")
        out.append(r)
    return out


def report(levels: list[dict], quick: bool) -> str:
    lines = ["| sessions | processes | letters | hop median ms | hop p99 ms | back hop p99 ms "
             "| lost | missed deadlines | CPU/session % | Edge CPU/session % | needed CPU/session "
             "% (Edge) | router CPU % | lag live-sim median ms | load |",
             "|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]

    def f(v, fmt):
        return "-" if v is None else format(v, fmt)
    for lv in levels:
        lines.append(
            f"| {lv['sessions']} | {lv['processes']} | {lv['letters_done']}/{lv['letters']} "
            f"| {f(lv['hop_delay_ms_median'], '.2f')} | {f(lv['hop_delay_ms_p99'], '.2f')} "
            f"| {f(lv['back_hop_ms_p99_max'], '.2f')} | {lv['lost']} "
            f"| {lv['missed_deadlines']}/{lv['ticks']} "
            f"({f(None if lv['missed_fraction'] is None else 100 * lv['missed_fraction'], '.2f')}"
            f" %) | {f(lv['cpu_pct_per_session'], '.1f')} "
            f"| {f(lv['edge_cpu_pct_per_session'], '.1f')} "
            f"| {f(lv.get('cpu_pct_needed_per_session'), '.1f')} "
            f"({f(lv.get('edge_cpu_pct_needed_per_session'), '.1f')}) "
            f"| {f(lv['router_cpu_pct'], '.1f')} "
            f"| {f(lv.get('lag_diff_ms_median_abs'), '.1f')} | {lv['load_avg_1min']:.1f} |")
    parts = [lv for lv in levels if lv.get("hop_parts_ms")]
    if parts:
        lines += ["", "Where the hop goes (ms, median / p99; the parts add up message by "
                  "message, their p99s need not):", "",
                  "| sessions | Remote: stamp -> put | transport: put -> Edge receipt "
                  "| clock estimate | messages |", "|---:|---:|---:|---:|---:|"]
        for lv in parts:
            h = lv["hop_parts_ms"]
            lines.append(f"| {lv['sessions']} | " + " | ".join(
                f"{h[k]['median']:.2f} / {h[k]['p99']:.2f}"
                for k in ("remote", "transport", "offset")) + f" | {h['n']} |")
    lines.append("")
    for text, ok in targets(levels):
        lines.append(f"{'PASS' if ok else 'FAIL'}: {text}")
    if quick:
        lines.append("(--quick: one session; the target is checked by a full run)")
    return "\n".join(lines)


def targets(levels: list[dict]) -> list[tuple[str, bool]]:
    out = []
    for lv in levels:
        if lv["sessions"] <= TARGET_SESSIONS:  # beyond, the machine may not keep up: shown
            ok = lv["letters_done"] == lv["letters"]
            out.append((f"{lv['sessions']} session(s): every letter ran to its end "
                        f"({lv['letters_done']}/{lv['letters']})", ok))
        if lv["sessions"] == TARGET_SESSIONS:
            p99, frac = lv["hop_delay_ms_p99"], lv["missed_fraction"]
            out.append((f"{TARGET_SESSIONS} sessions: p99 hop delay <= {TARGET_P99_MS:g} ms "
                        f"({f_or(p99, '.2f')} ms)", p99 is not None and p99 <= TARGET_P99_MS))
            out.append((f"{TARGET_SESSIONS} sessions: <= {100 * TARGET_MISSED:g} % control "
                        f"deadlines missed ({f_or(None if frac is None else 100 * frac, '.3f')}"
                        f" %)", frac is not None and frac <= TARGET_MISSED))
    return out


def f_or(v, fmt):
    return "-" if v is None else format(v, fmt)


def figure(levels: list[dict], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = [lv["sessions"] for lv in levels]
    fig, ax = plt.subplots(1, 3, figsize=(12, 3.4))
    ax[0].plot(n, [lv["hop_delay_ms_median"] for lv in levels], "o-", label="median")
    ax[0].plot(n, [lv["hop_delay_ms_p99"] for lv in levels], "s-", label="p99")
    ax[0].axhline(TARGET_P99_MS, color="r", lw=0.8, ls="--", label="target p99")
    ax[0].set(xlabel="concurrent sessions", ylabel="Remote -> Edge hop (ms)", xscale="log",
              yscale="log")
    ax[0].legend(fontsize=8)
    ax[1].plot(n, [100 * (lv["missed_fraction"] or 0) for lv in levels], "o-")
    ax[1].axhline(100 * TARGET_MISSED, color="r", lw=0.8, ls="--")
    ax[1].set(xlabel="concurrent sessions", ylabel="missed control deadlines (%)",
              xscale="log")
    ax[2].plot(n, [lv["cpu_pct_per_session"] for lv in levels], "o-", label="per session")
    ax[2].plot(n, [lv.get("cpu_pct_needed_per_session") for lv in levels], "^-",
               label="needed per session")
    ax[2].plot(n, [lv["router_cpu_pct"] for lv in levels], "s-", label="router")
    ax[2].set(xlabel="concurrent sessions", ylabel="CPU (% of one core)", xscale="log")
    ax[2].legend(fontsize=8)
    fig.suptitle("teleseg bench live: sessions through one Zenoh router on this machine")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="teleseg bench live", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one session, one letter (CI)")
    ap.add_argument("--json", default=None, help="write the records and levels (JSON)")
    ap.add_argument("--bank", default=None, help="a bank file (default: train the demo's)")
    ap.add_argument("--data", default=None, help="data spec to train on (as teleseg live)")
    ap.add_argument("--sessions", default=None,
                    help="levels of concurrency, comma-separated (default 1,10,50)")
    ap.add_argument("--letters", nargs="+", default=None,
                    help="letters the sessions rotate through (default B G K P, or the "
                         "bank's first four)")
    ap.add_argument("--n-letters", type=int, default=None,
                    help="letters per session (default 2; --quick 1)")
    ap.add_argument("--protocols", default="II,III,I,direct",
                    help="session i uses protocol i mod this list")
    ap.add_argument("--scenario", default="dallas-tokyo",
                    help="link model on receipt (default dallas-tokyo; 'none': the transport)")
    ap.add_argument("--per-host", type=int, default=PER_HOST,
                    help=f"sessions per host process ({PER_HOST})")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--out", default="out/bench_live")
    ap.add_argument("--profile", action="store_true",
                    help="each host's CPU time per component (teleseg.bench.liveprof; the "
                         "wrappers cost CPU of their own): tables in PROFILE.md in --out")
    args = ap.parse_args(argv)
    from ..cli.live import _protocols, _scenario
    from ..cloud.bank import BankError, load_bank

    try:
        protocols = _protocols(args.protocols)
        scenario = _scenario(args.scenario)
        levels_n = [int(v) for v in (args.sessions or ("1" if args.quick else "1,10,50"))
                    .split(",")]
        if any(v < 1 for v in levels_n) or args.per_host < 1:
            raise ValueError("sessions and --per-host must be positive")
    except (argparse.ArgumentTypeError, ValueError) as exc:
        print(f"teleseg bench live: error: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.bank:
        try:
            bank = load_bank(args.bank)
        except BankError as exc:
            print(f"teleseg bench live: error: {exc}", file=sys.stderr)
            return 2
        bank_path = Path(args.bank)
    else:
        from ..cli.main import train_demo_bank

        bank, _ = train_demo_bank(args.data, 8, out)
        bank_path = out / "bank.tsb"
    letters = args.letters or [L for L in ("B", "G", "K", "P") if L in bank.labels] \
        or list(bank.labels[:4])
    bad = [L for L in letters if L not in bank.labels]
    if bad:
        print(f"teleseg bench live: error: letters {bad} are not in the bank", file=sys.stderr)
        return 2
    n_letters = args.n_letters or (1 if args.quick else 2)
    deadman = _deadman(scenario)
    print(f"bench live: {', '.join(map(str, levels_n))} concurrent session(s) through one "
          f"router, {args.per_host} per host process, {n_letters} letter(s) each from "
          f"{' '.join(letters)}, protocols {','.join(protocols)} in turn, link "
          f"{scenario or 'none'}; {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}",
          flush=True)
    levels, records = [], []
    for n in levels_n:
        try:
            res = run_level(n, bank_path, out / f"sessions{n}", letters, protocols, scenario,
                            args.seed, n_letters, args.per_host, profile=args.profile)
        except (RuntimeError, TimeoutError) as exc:  # NodeDied: a process died on the way
            print(f"teleseg bench live: {n} session(s) failed: {exc}", file=sys.stderr)
            return 1
        lv = res["level"]
        if args.profile:
            _write_profile(out / "PROFILE.md", n, res["hosts"])
        recs = with_sim(bank, res["records"], n, scenario, args.seed, deadman)
        d = np.array([r["completion_lag_s"] - r["sim_completion_lag_s"] for r in recs
                      if r.get("completion_lag_s") is not None
                      and r.get("sim_completion_lag_s") is not None])
        lv["lag_diff_ms_median_abs"] = float(1e3 * np.median(np.abs(d))) if d.size else None
        levels.append(lv)
        records += recs
        print(f"  {n} session(s): {lv['letters_done']}/{lv['letters']} letters "
              f"({', '.join(f'{k} {v}' for k, v in lv['outcomes'].items() if v)}), p99 hop "
              f"{f_or(lv['hop_delay_ms_p99'], '.2f')} ms, missed "
              f"{lv['missed_deadlines']}/{lv['ticks']}, {lv['took_s']:.0f} s; control "
              f"loops: {', '.join(map(str, lv['edge_priority'])) or '-'}", flush=True)
    print()
    print(report(levels, args.quick))
    fig = figure(levels, out / "bench_live.png")
    print(f"wrote {fig}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        with open(args.json, "w") as fh:
            json.dump({"levels": levels, "records": records, "per_host": args.per_host,
                       "quick": args.quick}, fh, indent=1)
    return exit_code(levels, args.quick)


def exit_code(levels: list[dict], quick: bool) -> int:
    """1 when a letter did not run to its end; a full run also when the 10-session target
    fails (or was not measured)."""
    checks = targets(levels)
    if not all(ok for text, ok in checks if "every letter" in text):
        return 1
    if not quick:
        if not any(lv["sessions"] == TARGET_SESSIONS for lv in levels):
            return 1
        if not all(ok for _, ok in checks):
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
