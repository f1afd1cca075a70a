"""Recognize a letter until the recognizer is sure, then let the robot finish it, twice as fast.

    python examples/finish_a_letter.py [--letters ABC] [--letter B] [--out path.png]

What the Edge does in Protocol II: the rest of the letter synthesized from the robot's own state
(here a little off the operator's pen), within the robot's speed and acceleration limits.
"""

import argparse

import numpy as np

import teleseg
from teleseg.data.sources import default_spec, load_dataset

ap = argparse.ArgumentParser()
ap.add_argument("--letters", default=None)
ap.add_argument("--letter", default="B")
ap.add_argument("--out", default=None, help="draw operator and robot into this PNG")
args = ap.parse_args()

bank = teleseg.train("2dletters", letters=args.letters, dt=1 / 60)
demo = load_dataset(default_spec(), dt=1 / 60)[args.letter].pos[8]
rec = teleseg.Recognizer(bank)
sure = 0
for k, (x, y) in enumerate(demo):
    r = rec.update(x, y, k * bank.dt)
    sure = sure + 1 if r is not None and r.posterior >= 0.99 else 0
    if sure == 10:  # the calibrated commit rule: p >= 0.99 for 10 samples
        break
print(f"committed to {r.letter} at {100 * k / len(demo):.0f} % of the letter")
robot = demo[k] + np.array([0.5, -0.5])  # where the robot is: half a centimetre off
edge = teleseg.Synthesizer(bank, speedup=2.0, limits=teleseg.Limits(v_max=150, a_max=2000))
plan = edge.finish(rec, position=robot)
rest = len(demo) - k
print(f"the robot draws the remaining {rest} samples' worth in {len(plan.positions)} "
      f"(speed-up {plan.speedup:.2f}); it ends {np.linalg.norm(plan.positions[-1] - demo[-1]):.2f}"
      f" cm from where the operator does")
if args.out:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.plot(*demo.T, color="0.6", lw=4, label="operator")
    plt.plot(*plan.positions.T, color="tab:red", label="robot, synthesized")
    plt.axis("equal")
    plt.legend()
    plt.savefig(args.out)
    print(f"wrote {args.out}")
