"""Teach teleseg your own motions from CSV files, save the bank, load it, recognize.

    python examples/your_own_motions.py [--folder DIR]

Writes a folder of demonstrations in the CSV format (``ROOT/<label>/<n>.csv`` with columns x, y
in cm), here three generated shapes; point --folder at your own to use them instead.
"""

import argparse
import tempfile
from pathlib import Path

import teleseg
from teleseg.data.folder import load_folder, write_folder
from teleseg.data.generator import generate_dataset

ap = argparse.ArgumentParser()
ap.add_argument("--folder", default=None, help="your demonstrations (default: three made up)")
args = ap.parse_args()

with tempfile.TemporaryDirectory() as tmp:
    folder = args.folder
    if folder is None:
        folder = Path(tmp) / "motions"
        write_folder(generate_dataset(letters="LUV", n_demos=7, n_samples=120, seed=1), folder)
    data = load_folder(folder)
    bank = teleseg.train(data, n_train=data[data.labels[0]].n_demos - 1, n_states=6)
    teleseg.save(bank, Path(tmp) / "mine.tsb")
    bank = teleseg.load(Path(tmp) / "mine.tsb")
    print(f"labels {' '.join(bank.labels)}; recognizer {bank.recognizer_summary()}")
    for label in bank.labels:
        rec = teleseg.Recognizer(bank)
        demo = data[label].pos[-1]  # the one left out of training
        for k, (x, y) in enumerate(demo):
            rec.update(x, y, k * bank.dt)
        r = rec.end()
        print(f"drew {label}: recognized {r.letter} (p={r.posterior:.3f})")
