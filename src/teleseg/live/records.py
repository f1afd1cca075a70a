"""A live session's record (one row of the session table and what only a live run measures),
from what the Remote knows of a letter (:func:`stroke_inputs`: plain JSON) and the Edge's
report (:mod:`.report`).

The Remote computes its records with :func:`stroke_record`, and ``teleseg log summary``
computes them again with the same function from a session log (:mod:`.sessionlog`: the
inputs and the report are both in the Remote's MCAP file), so the table recomputed from the
logs is the one ``teleseg live`` printed. The row itself is the simulator's
:func:`~teleseg.sim.teleop.evaluate` of the Edge's trace.
"""

from __future__ import annotations

import numpy as np

from ..sim.teleop import SessionConfig, evaluate
from .report import limits_of, stroke_trace

__all__ = ["stroke_inputs", "stroke_record"]


def stroke_inputs(cfg, n: int, protocol: str, stroke_obj, remote, t0: float, how,
                  unacked: int, remote_missed: int, state_delays, lost_back: int,
                  had_report: bool) -> dict:
    """What the Remote knows of letter ``n`` drawn with ``protocol`` (the Remote block
    ``remote``, the operator's ``stroke_obj``, first sample at ``t0`` in the session's clock;
    ``had_report``: whether the Edge's report of it came), as JSON."""
    commit = getattr(remote, "commit_t", None)
    return {
        "session": cfg.session, "stroke": n, "protocol": protocol, "letter": stroke_obj.label,
        "how": how, "scenario": cfg.scenario or "none", "speedup": cfg.speedup, "ttl": cfg.ttl,
        "dt": float(stroke_obj.dt), "t0": float(t0),
        "positions": np.asarray(stroke_obj.positions, float).tolist(),
        "sent": dict(remote.sent), "commit_s": None if commit is None else float(commit - t0),
        "unacked": int(unacked), "remote_missed": int(remote_missed),
        "state_delay_s_mean": float(np.mean(state_delays)) if len(state_delays) else None,
        "lost_back": int(lost_back), "keep_paths": bool(cfg.keep_paths),
        "had_report": bool(had_report),
    }


def stroke_record(rep: dict | None, inp: dict) -> dict:
    """The session's record from the Edge's report ``rep`` (None: the letter never ran to a
    report) and the Remote's :func:`stroke_inputs` ``inp``."""
    if rep is None:
        return {"stroke": inp["stroke"], "protocol": inp["protocol"], "letter": inp["letter"],
                "how": inp["how"] or "stopped", "unacked": inp["unacked"],
                "lost_back": inp["lost_back"]}
    t0 = inp["t0"]
    trace = stroke_trace(rep, t0)
    config = SessionConfig(protocol=inp["protocol"], scenario=inp["scenario"],
                           speedup=inp["speedup"], ttl=inp["ttl"])
    positions = np.asarray(inp["positions"], float)
    keep = inp["keep_paths"]
    res = evaluate(trace, positions, inp["dt"], inp["letter"], config, limits_of(rep),
                   rep["control_dt"], inp["sent"], inp["commit_s"], keep_trace=keep)
    recv = np.array([r[2:] for r in rep["received"]], float).reshape(-1, 4)
    hop = (recv[:, 1] + recv[:, 2]) - recv[:, 0]  # receipt (session clock) - send time
    lost_fwd = rep.get("lost")
    t_all = rep["trace"].get("t") or [0.0]
    # control deadlines due in the letter: its ticks and those the pacer skipped (a stalled
    # loop catches up by skipping; a skipped tick counts as missed)
    deadlines = int(round((t_all[-1] - t_all[0]) / rep["control_dt"])) + 1
    out = res.record()
    out.update(
        stroke=rep["stroke"], how=rep["how"], why=rep["why"], plant=rep["plant"],
        missed_deadlines=rep["missed_deadlines"], ticks=rep["ticks"],
        deadlines=max(deadlines, rep["ticks"]),
        tick_work_s=rep["tick_work_s"],
        plan_compute_s=rep["plan_compute_s"], control_dt=rep["control_dt"],
        stops=rep["stops"], replans=rep["replans"], unacked=inp["unacked"],
        clock_offset_s=rep["clock"]["offset"], clock_error_s=rep["clock"]["error"],
        hop_delay_ms_median=float(np.median(hop) * 1e3) if hop.size else None,
        hop_delay_ms_p99=float(np.quantile(hop, 0.99) * 1e3) if hop.size else None,
        lost_cmd=lost_fwd, lost_back=inp["lost_back"],
        lost=None if lost_fwd is None else lost_fwd + inp["lost_back"],
        state_delay_s_mean=inp["state_delay_s_mean"], remote_missed=inp["remote_missed"],
        refused=rep["refused"], received=rep["received"], t0=t0)
    if keep:
        out["paths"] = {"pos": res.trace["pos"].tolist(), "mode": res.trace["mode"].tolist(),
                        "operator": positions.tolist()}
    return out
