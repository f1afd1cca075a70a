"""The same sessions live and simulated: how well the simulator twins the live system.

:func:`run_agreement` draws the letters with every protocol over the live system
(:func:`~teleseg.live.run.run_live`, real processes over Zenoh, the scenario's link models on
receipt) and the same letters, protocols, scenario and seed in the simulator
(:func:`~teleseg.sim.teleop.run_session`, with the live Edge's deadman), and returns one record
per session with both sides and their differences. Both sides meet the link models afresh per
letter with the same seed, so the k-th forward message of a letter draws the same delay; what
remains different is what only the live system has: the transport's own delay and the
processes' scheduling (messages are delivered when the real one came, if later than the model
says), the Edge's control ticks on their own grid (up to one control period, 4 ms, between a
delivery and the tick that acts on it; the simulator's ticks start with the operator's first
sample), synthesis on a worker thread (a plan starts where it was requested but is swapped in
a tick or more later), and the end's repeats, which depend on when the robot's state arrives.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["run_agreement", "summarize"]

FIELDS = ("completion_lag_s", "hidden_latency_s", "spatial_error_cm", "mean_delay_s")


def simulate_like(bank, rec: dict, scenario: str, seed: int, plant: str, deadman_s: float,
                  spec: str | None = None, demo: int = 0):
    """The simulated twin of one live record (same letter, held-out demonstration, protocol,
    scenario, seed, plant and deadman)."""
    from ..plants import make_plant
    from ..protocols.edge import Liveness
    from ..recognition import calibrated_rule
    from ..sim.teleop import SessionConfig, run_session
    from .remote import parse_operator

    op = parse_operator(f"replay:{spec or ''}", bank, [rec["letter"]], demo)
    stroke = next(op.strokes())
    proto = rec["protocol"]
    kw = {"rule": calibrated_rule()} if proto in ("II", "III") else {}
    cfg = SessionConfig(protocol=proto, scenario=scenario, seed=seed, remote_kw=kw)
    return run_session(bank, stroke.positions, rec["letter"], make_plant(plant, 250.0), cfg,
                       liveness=Liveness(deadman_s))


def run_agreement(bank_path: str | Path, letters, protocols=("direct", "I", "II", "III"),
                  scenario: str = "dallas-tokyo", seed: int = 7, plant: str = "integrator",
                  out: str | Path = "out/agreement", deadman_s: float | None = None,
                  **live_kw) -> list[dict]:
    """Live and simulated sessions side by side: per session, the live record's fields, the
    simulator's as ``sim_<field>``, and ``diff_<field>`` = live - simulated."""
    from ..cloud.bank import load_bank
    from ..net.scenarios import get_scenario
    from .run import run_live

    if deadman_s is None:
        deadman_s = 0.1 + 2.0 * get_scenario(scenario).default_jitter
    live = run_live(letters, protocols, scenario, plant, str(bank_path), out=out, seed=seed,
                    deadman_s=deadman_s, **live_kw)
    return compare(load_bank(bank_path), live, scenario, seed, plant, deadman_s)


def compare(bank, live: list[dict], scenario: str, seed: int, plant: str, deadman_s: float,
            spec: str | None = None) -> list[dict]:
    """Each live record beside its simulated twin (see :func:`run_agreement`)."""
    out_recs = []
    for rec in live:
        row = {k: rec.get(k) for k in ("letter", "protocol", "how", "stroke",
                                       "missed_deadlines", "ticks", "plan_compute_s",
                                       "hop_delay_ms_median", "hop_delay_ms_p99",
                                       "clock_error_s", "executed_letter", "final_letter")}
        row["scenario"] = scenario
        if "completion_lag_s" not in rec:
            out_recs.append(row)
            continue
        sim = simulate_like(bank, rec, scenario, seed, plant, deadman_s, spec).record()
        for f in FIELDS:
            a, b = rec.get(f), sim.get(f)
            row[f], row[f"sim_{f}"] = a, b
            row[f"diff_{f}"] = None if a is None or b is None else a - b
        row["sim_executed_letter"] = sim["executed_letter"]
        row["sim_final_letter"] = sim["final_letter"]
        out_recs.append(row)
    return out_recs


def summarize(rows: list[dict], field: str = "completion_lag_s") -> dict:
    """Median, mean and largest absolute live - simulated difference of ``field``."""
    d = np.array([r[f"diff_{field}"] for r in rows if r.get(f"diff_{field}") is not None])
    if not d.size:
        return {"n": 0}
    return {"n": int(d.size), "median_abs": float(np.median(np.abs(d))),
            "median": float(np.median(d)), "max_abs": float(np.abs(d).max())}
