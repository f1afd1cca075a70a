"""`teleseg live` with a scale grid in the bank (``--scales``'s setting): the Remote process
places its commands (origin, scale) and the Edge process finishes the letter where and as big
as the operator drew it, over real Zenoh. The held-out letter is drawn 1.3 times as big as
the demonstrations and 2.5 cm away: the live robot ends where the simulator's Edge does with
the placed commands (within 0.2 cm), nearer the operator's end than the bank's letter ends,
and more than 1 cm from where it ends without the placement (``place=False``)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("zenoh")

pytestmark = pytest.mark.live
DT = 1.0 / 60.0


@pytest.fixture(scope="module")
def placed_bank(tmp_path_factory):
    """A CSV folder of three generated letters (6 demonstrations; the 6th, held out, drawn
    1.3x about its start and moved by (2.5, 2.5) cm) and a bank trained on the first five, its
    recognizer on the default scale grid (what ``teleseg live --scales default`` sets)."""
    from teleseg.cloud.bank import save_bank
    from teleseg.cloud.train import TrainConfig, train_bank
    from teleseg.data.generator import generate_dataset
    from teleseg.data.sources import load_dataset
    from teleseg.recognition.adapt import SCALES
    from teleseg.recognition.scaled import with_scales

    ds = generate_dataset(letters="CLO", n_demos=6, n_samples=120, seed=1)
    root = tmp_path_factory.mktemp("letters")
    for L in ds.labels:
        (root / L).mkdir()
        for i, p in enumerate(ds[L].pos):
            if i == 5:
                p = p[0] + 1.3 * (p - p[0]) + 2.5
            t = np.arange(len(p)) * DT
            np.savetxt(root / L / f"d{i}.csv", np.c_[p, t], delimiter=",", header="x,y,t",
                       comments="")
    train, test = load_dataset(str(root), dt=DT).split(5)
    bank = train_bank(train, TrainConfig(n_states=6, max_iter=15)).with_calibration(
        {"temperature": 20.0, "dof": 3.0, "duration_scale": 0.5})
    bank.data["spec"] = str(root)
    path = tmp_path_factory.mktemp("bank") / "bank.tsb"
    save_bank(with_scales(bank, SCALES), path)
    return path, bank, test


def test_teleseg_live_finishes_the_letter_where_the_operator_draws_it(placed_bank, tmp_path,
                                                                       capsys):
    from teleseg.cli.main import main

    path, bank, test = placed_bank
    rc = main(["live", "--bank", str(path), "--letters", "O", "--protocols", "II",
               "--scenario", "none", "--out", str(tmp_path), "--deadman", "0.5"])
    print(capsys.readouterr().out[-2000:])
    assert rc == 0
    (rec,) = [json.loads(ln) for ln in (tmp_path / "sessions.json").read_text().splitlines()
              if ln]
    assert rec["how"] == "done" and rec["limit_violations"] == 0, rec.get("why")
    assert rec["executed"] and rec["final_letter"] == "O", rec["executed"]
    op_end = np.asarray(rec["paths"]["operator"])[-1]
    robot_end = np.asarray(rec["paths"]["pos"])[-1]
    np.testing.assert_allclose(op_end, test["O"].pos[0][-1])
    # the simulator's twin (a link of a few ms, as none is live), placed and not
    from teleseg.plants import IntegratorPlant, RobotLimits
    from teleseg.recognition import calibrated_rule
    from teleseg.recognition.adapt import SCALES
    from teleseg.recognition.scaled import with_scales
    from teleseg.sim.teleop import SessionConfig, run_session

    ends = {}
    for place in (True, False):
        cfg = SessionConfig(protocol="II", scenario="same-region", seed=7,
                            remote_kw={"rule": calibrated_rule(), "place": place})
        r = run_session(with_scales(bank, SCALES), test["O"].pos[0], "O",
                        IntegratorPlant(RobotLimits(), dt=1 / 250), cfg, keep_trace=True)
        ends[place] = np.asarray(r.trace["pos"])[-1]
    bank_end = bank.hsmm.means[bank.index("O"), -1, :2]  # where the bank's letter ends
    print(f"robot end {robot_end}, simulated {ends[True]} (unplaced {ends[False]}), the "
          f"operator's {op_end}, the bank letter's {bank_end}")
    assert np.linalg.norm(robot_end - ends[True]) < 0.2
    assert np.linalg.norm(robot_end - ends[False]) > 1.0
    assert np.linalg.norm(robot_end - op_end) < 0.6 * np.linalg.norm(bank_end - op_end)
