"""The Edge-placement study (teleseg.bench.edgeplace): its records measure what they say, on
a small generated bank."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.bench import edgeplace


def test_records_and_table(small_bank, small_data):
    """Direct teleoperation follows the operator wherever the letter is drawn: its robot ends
    at the operator's end, and a shifted letter's end is the shift away from the letter as
    demonstrated (what the scaled protocols' ``end_as_demo_cm`` is compared with)."""
    recs = edgeplace.run(small_bank, small_data, ["O"],
                         arms=(("direct", False), ("II", True), ("II", "carried")))
    assert len(recs) == 6 * 3
    assert {r["condition"] for r in recs} == set(edgeplace.CONDITIONS)
    direct = [r for r in recs if r["protocol"] == "direct"]
    for r in direct:
        assert r["end_cm"] < 0.6 and not r["committed"], r
        if r["condition"] == "as drawn":
            assert r["end_as_demo_cm"] == pytest.approx(r["end_cm"])
        if r["condition"] == "shifted":
            assert abs(r["end_as_demo_cm"] - 3 * np.sqrt(2)) < 0.6, r
    # the Edge that gets the Remote's start and scale in the command (the system as it runs,
    # "carried"): a shifted letter is the same session moved (the recognizer is
    # start-relative, the link and its seed the same); without them (place=False) the Edge
    # ends where the bank's letter ends, the shift away from the operator's end
    carried = {r["condition"]: r for r in recs if r["scaled"] == "carried"}
    for r in [r for r in recs if r["scaled"] == "carried" and r["condition"] == "shifted"]:
        for k in ("spatial_error_cm", "end_cm"):
            assert r[k] == pytest.approx(carried["as drawn"][k], abs=1e-3), (k, r)
    plain = [r for r in recs if r["scaled"] is True and r["condition"] == "shifted"]
    assert all(r["committed"] and r["end_cm"] > carried["as drawn"]["end_cm"] + 2 for r in plain)
    lines = edgeplace.table(recs)
    assert len(lines) == 2 + 3 * 4 and lines[2].startswith("| direct | as drawn | 1 |")
    assert any(line.startswith("| II, scales, placement not sent | shifted | 2 |")
               for line in lines)
    assert any(line.startswith("| II, scales, placed | shifted | 2 |") for line in lines)


def test_bad_letters_exit_2(tmp_path, small_bank, capsys):
    from dataclasses import replace

    from teleseg.cloud.bank import save_bank

    f = tmp_path / "b.tsb"
    save_bank(replace(small_bank, data=dict(small_bank.data, spec="generated:1")), f)
    with pytest.raises(SystemExit) as exc:
        edgeplace.main(["--bank", "nope.tsb"])
    assert exc.value.code == 2
    assert edgeplace.main(["--bank", str(f), "--letters", "Q", "--out", str(tmp_path)]) == 2
    assert "Q" in capsys.readouterr().err
