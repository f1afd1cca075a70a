"""Hostile input and real network faults on the live system: real Cloud and Edge processes over
a real Zenoh router; the fault bench also a real Remote and a real toxiproxy between it and
the router (skipped, saying why, without toxiproxy). Marked ``live``."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("zenoh")
pytest.importorskip("hypothesis")

from teleseg.bench import fuzz  # noqa: E402

pytestmark = pytest.mark.live


@pytest.fixture(scope="module")
def bank_file(live_bank_file):
    return live_bank_file  # fuzz.small_bank, trained once for every live test file


def test_a_small_fuzz_of_the_live_edge(tmp_path, bank_file):
    """200 adversarial payloads (seed 0) to a live Edge drawing a letter: it does not crash,
    nothing outside the limits reaches the plant, and the payloads are refused by reason."""
    res = fuzz.run_fuzz(200, seed=0, out=tmp_path, bank=bank_file, rate=200.0,
                        baseline_s=1.0)
    print("\n".join(fuzz.fuzz_lines(res)))
    assert res["n"] == 200 and sum(res["sent"].values()) == 200
    assert all(res["sent"][c] > 0 for c in ("bytes", "truncated", "oversized", "seq"))
    assert res["crashes"] == 0 and res["edge_alive"]
    assert res["limit_violations"] == 0  # the Edge's traces and states were checked:
    assert res["ticks_checked"] > 0 and res["states_checked"] > 50
    assert res["letters_fuzzed"] >= 1
    r = res["refused"]
    assert r["wire: not a JSON message"] > 0 and r["wire: too large"] > 0
    assert sum(v for k, v in r.items() if k.startswith("wire: ")) > 100
    assert all(ok for ok, _ in fuzz.check_targets(res))


def test_bench_faults_quick_a_stall_mid_letter_with_protocol_ii(tmp_path, bank_file, capsys):
    """``teleseg bench faults --quick`` (its fuzz left to the test above): toxiproxy between a
    real Remote and the router, SIGSTOP for 0.8 s mid-letter then SIGCONT (the backlog arrives
    late, in a burst): nothing stale executed, no limit violation, the link resumes, the next
    letter is drawn; the table and the JSON records."""
    from teleseg.bench import faults
    from teleseg.cli.main import main
    from teleseg.net.toxiproxy import find_server

    if find_server() is None:
        pytest.skip("no toxiproxy server (.ci/install-toxiproxy builds it where Go is "
                    "installed)")
    out = tmp_path / "faults.json"
    rc = main(["bench", "faults", "--quick", "--fuzz-n", "0", "--bank", str(bank_file),
               "--out", str(tmp_path), "--json", str(out)])
    text = capsys.readouterr().out
    print(text)
    rows = json.loads(out.read_text())["faults"]
    assert len(rows) == 1 and "error" not in rows[0], rows
    r = rows[0]
    for key in ("fault", "protocol", "stop_s", "stale_executed", "limit_violations",
                "resume_s", "letter_ok"):
        assert key in r
    assert r["fault"] == "stall" and r["protocol"] == "II"
    assert r["stale_executed"] == 0 and r["limit_violations"] == 0
    assert r["resume_s"] is not None and r["resume_s"] < faults.RESUME_MAX_S
    assert r["next_ok"]
    assert "| stall | II |" in text and "[FAIL]" not in text
    assert rc == 0
