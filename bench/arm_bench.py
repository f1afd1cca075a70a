#!/usr/bin/env python
"""Plant benchmark: control-step time and tracking error of the Edge's plants.

Usage::

    python bench/arm_bench.py [--quick] [--repeats N] [--json PATH]

For each plant (:class:`teleseg.plants.IntegratorPlant`, and :class:`teleseg.plants.arm.ArmPlant`
when ``mujoco`` is installed: ``pip install teleseg[arm]``) and each reference (a circle of radius
8 cm drawn in 2 s and a figure-eight of half-width 8 cm drawn in 3 s, rest to rest, at 1x and 2x
speed, 500 Hz control), it reports:

* **step time**: wall time of one ``plant.step(setpoint)`` call (``time.perf_counter`` around
  each call; for the arm this includes the task-space governor, IK, computed torque and the two
  1 ms ``mj_step`` calls), median and 99th percentile over all steps of all repeats (us);
* **tracking error**: RMS and max distance between pen and reference positions (cm);
* **interventions**: steps the safety filter changed the command; **clipped**: ticks with a joint
  torque at its limit (arm only); peak speed / acceleration of the reference.

Targets (:mod:`teleseg.bench.targets`, a PASS/FAIL line each, with its source): every plant
tracks every reference within 0.1 cm RMS, and one control step's p99 stays within the 2 ms
control period. A full run exits 1 when one fails; ``--quick`` (one repeat, default 5) exits 0.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from teleseg.bench.targets import ARM_RMS_CM, ARM_STEP_P99_US, exit_status  # noqa: E402
from teleseg.plants import (  # noqa: E402
    IntegratorPlant,
    circle,
    figure_eight,
    setpoints,
    tracking_error,
)


def make_plants():
    plants = {"integrator": IntegratorPlant()}
    try:
        from teleseg.plants.arm import ArmPlant, MuJoCoMissing
    except ImportError as e:  # pragma: no cover
        print(f"arm skipped: {e}", file=sys.stderr)
        return plants, None
    try:
        plants["arm"] = ArmPlant()
    except MuJoCoMissing as e:
        print(f"arm skipped: {e}", file=sys.stderr)
        return plants, None
    import mujoco

    return plants, mujoco.__version__


def bench_one(plant, traj, repeats: int) -> dict:
    times = []
    for _ in range(repeats):
        start = plant.reset(traj.positions[0])
        pos = [start.pos]
        for sp in setpoints(traj):
            t0 = time.perf_counter()
            s = plant.step(sp)
            times.append(time.perf_counter() - t0)
            pos.append(s.pos)
    pos = np.array(pos)
    e = np.linalg.norm(pos - traj.positions, axis=1)
    times = np.array(times) * 1e6
    return {
        "step_median_us": float(np.median(times)),
        "step_p99_us": float(np.percentile(times, 99)),
        "rms_cm": float(np.sqrt(np.mean(e * e))),
        "max_cm": float(e.max()),
        "interventions": int(plant.filter.n_interventions),
        "torque_clipped": int(getattr(plant, "n_torque_clipped", 0)),
        "n_steps": int(traj.n_steps),
        "peak_speed": traj.peak_speed,
        "peak_acc": traj.peak_acceleration,
    }


def main(argv=None) -> int:
    from teleseg.cli import checks

    ap = checks.Parser(prog="arm_bench.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="one repeat")
    ap.add_argument("--repeats", type=checks.positive_int, default=None)
    ap.add_argument("--json", type=checks.writable_file, default=None,
                    help="write the results here")
    args = ap.parse_args(argv)
    repeats = args.repeats or (1 if args.quick else 5)
    plants, mj_version = make_plants()
    refs = {}
    for speed in (1.0, 2.0):
        refs[f"circle {speed:g}x"] = circle(radius=8.0, duration=2.0, speed=speed)
        refs[f"figure-8 {speed:g}x"] = figure_eight(size=8.0, duration=3.0, speed=speed)
    rows = []
    for pname, plant in plants.items():
        for rname, traj in refs.items():
            r = bench_one(plant, traj, repeats)
            # sanity: the batch API gives the same tracking error
            check = tracking_error(plant.run(traj), traj)
            assert abs(check.rms - r["rms_cm"]) < 1e-9, (check, r)
            rows.append({"plant": pname, "reference": rname, **r})
    head = (f"{'plant':<11}{'reference':<14}{'step med us':>12}{'p99 us':>9}{'RMS cm':>10}"
            f"{'max cm':>10}{'interv.':>9}{'clipped':>9}{'v_pk':>8}{'a_pk':>8}")
    print(f"teleseg plant bench: 500 Hz control, {repeats} repeat(s), python "
          f"{platform.python_version()}, numpy {np.__version__}, mujoco {mj_version or 'absent'}")
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['plant']:<11}{r['reference']:<14}{r['step_median_us']:>12.1f}"
              f"{r['step_p99_us']:>9.1f}{r['rms_cm']:>10.4f}{r['max_cm']:>10.4f}"
              f"{r['interventions']:>9d}{r['torque_clipped']:>9d}{r['peak_speed']:>8.1f}"
              f"{r['peak_acc']:>8.0f}")
    verdicts = []
    for t in (ARM_RMS_CM, ARM_STEP_P99_US):
        worst = max(r[t.key] for r in rows)
        verdicts.append({"target": t.text, "source": t.source, "value": worst,
                         "pass": t.passed(worst)})
        print(t.line(worst))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"schema": "teleseg.arm_bench/1", "quick": args.quick, "repeats": repeats,
                       "mujoco": mj_version, "python": platform.python_version(),
                       "numpy": np.__version__, "rows": rows, "targets": verdicts}, f, indent=2)
    return exit_status([v["pass"] for v in verdicts], args.quick)


if __name__ == "__main__":
    sys.exit(main())
