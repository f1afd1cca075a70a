"""Train a bank and watch it recognize a held-out letter as it is drawn.

    python examples/recognize_a_letter.py [--letters ABC] [--letter B]

Trains on 2Dletters when it is on this machine (``teleseg data fetch``), else on the embedded
letter generator; then replays a demonstration it was not trained on, sample by sample.
"""

import argparse

import teleseg
from teleseg.data.sources import default_spec, load_dataset

ap = argparse.ArgumentParser()
ap.add_argument("--letters", default=None, help="train on these letters only (default: all)")
ap.add_argument("--letter", default="G", help="the letter to draw")
args = ap.parse_args()

bank = teleseg.train("2dletters", letters=args.letters, dt=1 / 60)
demo = load_dataset(default_spec(), dt=1 / 60)[args.letter].pos[8]  # held out: 8 trained on
rec = teleseg.Recognizer(bank)
for k, (x, y) in enumerate(demo):
    r = rec.update(x, y, k * bank.dt)
    if r is not None and r.index % 20 == 0:
        print(f"{100 * r.index / len(demo):3.0f} %  {r.letter}  p={r.posterior:.3f}  "
              f"segment {r.segment}")
r = rec.end()
print(f"pen up: {r.letter} (p={r.posterior:.3f})")
