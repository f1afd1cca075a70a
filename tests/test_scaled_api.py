"""The scale-marginalized recognizer as a library and command-line option (issue 13):
``teleseg.Recognizer(bank, scales=...)``, the bank's setting (``with_scales``), and
``--scales`` on ``teleseg demo``, ``teleseg remote`` and ``teleseg live``."""

from __future__ import annotations

import numpy as np
import pytest

import teleseg
from teleseg.cli.main import main
from teleseg.protocols.remote import PROTOCOLS
from teleseg.recognition import adapt
from teleseg.recognition.scaled import ScaledLetterFilter, bank_scales, parse_scales, with_scales


@pytest.fixture
def data(clos_data):
    return clos_data


@pytest.fixture
def bank(clos_bank):
    return clos_bank


def _drawn(pos, scale, shift):
    return pos[0] + scale * (pos - pos[0]) + np.asarray(shift)


def _run(rec, pos, dt, n=None):
    r = None
    for k, (x, y) in enumerate(pos[:n]):
        r = rec.update(x, y, k * dt)
    return r


def test_recognizer_with_scales_is_the_remotes_scaled_filter(data, bank):
    """The library recognizer and the Remote, on the same letter drawn 1.3x and elsewhere,
    report the same posteriors (the Remote's features are the library's: relative positions,
    central differences)."""
    pos = _drawn(data["S"].pos[7], 1.3, (4.0, -2.5))
    rec = teleseg.Recognizer(bank, scales=adapt.SCALES)
    assert isinstance(rec.filter, ScaledLetterFilter) and rec.scales == adapt.SCALES
    remote = PROTOCOLS["II"](bank, scales=adapt.SCALES, adapt_tempo=False)
    remote.reset()
    v = np.gradient(pos, bank.dt, axis=0)
    got = []
    for k, (x, y) in enumerate(pos):
        r = rec.update(x, y, k * bank.dt)
        if r is not None:
            got.append([r.posteriors[L] for L in bank.labels])
    got.append([rec.end().posteriors[L] for L in bank.labels])
    want = [remote.observe(k * bank.dt, pos[k], v[k]).posterior for k in range(len(pos))]
    np.testing.assert_allclose(np.array(got), np.array(want), atol=1e-9)
    assert rec.last.letter == "S"


def test_a_larger_letter_elsewhere_is_finished_where_and_as_big_as_it_is_drawn(data, bank):
    """With scales (a grid holding the true size), the plan for a letter drawn 1.3x and
    3.6 cm away ends where the plan for the letter as demonstrated ends, moved and enlarged
    with it; the plain recognizer's plan ends at the bank's size and place."""
    demo = data["L"].pos[7]
    demo = demo - demo[0] + adapt.letter_starts(bank)[bank.index("L")]  # starts where the bank's
    n = 45
    rec = teleseg.Recognizer(bank, scales=False)
    _run(rec, demo, bank.dt, n)
    as_drawn = teleseg.Synthesizer(bank).finish(rec, position=demo[n - 1], letter="L")
    s, shift = 1.3, np.array([3.0, 2.0])
    big = _drawn(demo, s, shift)
    want = _drawn(np.stack([demo[0], as_drawn.positions[-1]]), s, shift)[1]
    miss = {}
    for scales in ((0.8, 1.0, 1.3), False):
        rec = teleseg.Recognizer(bank, scales=scales)
        r = _run(rec, big, bank.dt, n)
        plan = teleseg.Synthesizer(bank).finish(rec, position=big[n - 1], letter="L")
        miss[bool(scales)] = float(np.linalg.norm(plan.positions[-1] - want))
        assert (r.letter, r.scale) == ("L", 1.3) if scales else r.scale == 1.0
    assert miss[True] < 1.0 < 4.0 < miss[False], miss


def test_the_banks_setting_and_overriding_it(bank):
    assert bank_scales(bank) is None and teleseg.Recognizer(bank).scales is None
    sb = with_scales(bank, (0.8, 1.0, 1.25))
    assert bank_scales(sb) == (0.8, 1.0, 1.25) and "scales" not in bank.calibration
    assert teleseg.Recognizer(sb).scales == (0.8, 1.0, 1.25)
    assert teleseg.Recognizer(sb, scales=False).scales is None
    assert PROTOCOLS["II"](sb).scales == (0.8, 1.0, 1.25)
    assert PROTOCOLS["II"](sb, scales=adapt.SCALES).scales == adapt.SCALES
    assert bank_scales(with_scales(sb, None)) is None
    # the setting survives the bank file (it is the recognizer's, kept with its calibration)
    assert bank_scales(type(sb).from_bytes(sb.to_bytes())) == (0.8, 1.0, 1.25)
    with pytest.raises(ValueError, match="positive"):
        teleseg.Recognizer(bank, scales=(1.0, -1.0))


def test_parse_scales():
    assert parse_scales(" default ") == adapt.SCALES
    assert parse_scales("1.25") == (1.25,)
    for bad in ("", "big", "1,,2", "0,1", "1,-2", "nan", "inf"):
        with pytest.raises(ValueError):
            parse_scales(bad)
    # a grid's scales are sizes a command to the Edge may carry (messages.SCALE_BOUNDS)
    assert parse_scales("0.25,4") == (0.25, 4.0)
    for bad in ("0.2,1", "1,4.5"):
        with pytest.raises(ValueError, match="within 0.25-4"):
            parse_scales(bad)


@pytest.mark.parametrize("command", [["demo"], ["remote", "--bank-hash", "0" * 64], ["live"]])
def test_bad_scales_exit_2_with_one_line(command, capsys):
    """Checked by the argument parser, before any training or process."""
    for bad in ("big", "1,-0.5", "1,5"):
        with pytest.raises(SystemExit) as exc:
            main([*command, "--scales", bad])
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "--scales" in err and "Traceback" not in err, err
