"""The bank file: round trip, and refusal of anything damaged or tampered with."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from teleseg.cloud import bank as bank_mod
from teleseg.cloud.bank import Bank, BankError, load_bank, save_bank
from teleseg.data.features import features, retimed
from teleseg.recognition.online import recognize_batch


def test_round_trip_is_exact(small_bank, tmp_path):
    digest = save_bank(small_bank, tmp_path / "b.tsb")
    back = load_bank(tmp_path / "b.tsb")
    assert back.content_hash == digest == small_bank.content_hash
    assert back.labels == small_bank.labels and back.dt == small_bank.dt
    for f in ("initial_probs", "transition_matrix", "means", "covs", "duration_pmf"):
        np.testing.assert_array_equal(getattr(back.hsmm, f), getattr(small_bank.hsmm, f))
    np.testing.assert_array_equal(back.gmm.covs, small_bank.gmm.covs)
    for lab in small_bank.labels:
        a, b = back.segments[lab], small_bank.segments[lab]
        np.testing.assert_array_equal(a.waypoints, b.waypoints)
        assert len(a.templates) == len(b.templates)
        for ta, tb in zip(a.templates, b.templates, strict=True):
            np.testing.assert_array_equal(ta, tb)
        assert a.threshold == b.threshold
    assert back.training == json.loads(json.dumps(small_bank.training))
    assert back.to_bytes() == small_bank.to_bytes()  # deterministic serialization


def test_no_pickle_in_the_file(small_bank):
    blob = small_bank.to_bytes()
    assert blob[:8] == bank_mod.MAGIC
    assert b"\x80\x04\x95" not in blob[:2048]  # no pickle protocol-4 frame in the header


def _blob(bank: Bank) -> bytearray:
    return bytearray(bank.to_bytes())


def test_flipped_payload_byte_is_refused(small_bank):
    blob = _blob(small_bank)
    blob[-100] ^= 0x01
    with pytest.raises(BankError, match="hash mismatch"):
        Bank.from_bytes(bytes(blob))


def test_edited_header_is_refused(small_bank):
    blob = bytes(_blob(small_bank))
    n = struct.unpack("<Q", blob[8:16])[0]
    header = json.loads(blob[16:16 + n])
    header["meta"]["dt"] = 0.02
    hb = json.dumps(header, sort_keys=True).encode()
    forged = bank_mod.MAGIC + struct.pack("<Q", len(hb)) + hb + blob[16 + n:]
    with pytest.raises(BankError, match="hash mismatch"):
        Bank.from_bytes(forged)


@pytest.mark.parametrize("cut", [5, 20, 200, -1, -1000])
def test_truncated_file_is_refused(small_bank, tmp_path, cut):
    blob = small_bank.to_bytes()
    (tmp_path / "t.tsb").write_bytes(blob[:cut])
    with pytest.raises(BankError, match=r"t\.tsb: (truncated|not a teleseg bank|payload)"):
        load_bank(tmp_path / "t.tsb")


def test_not_a_bank_and_missing_file(tmp_path):
    (tmp_path / "x.tsb").write_bytes(b"PK\x03\x04 zip file, not a bank" * 3)
    with pytest.raises(BankError, match="bad magic"):
        load_bank(tmp_path / "x.tsb")
    with pytest.raises(BankError, match="cannot read"):
        load_bank(tmp_path / "missing.tsb")


def _repacked(bank: Bank, edit):
    arrays, meta = bank._arrays_and_meta()
    arrays = {k: np.array(v, copy=True) for k, v in arrays.items()}
    edit(arrays, meta)
    return bank_mod.pack(meta, arrays)  # a valid hash over invalid content


def test_non_positive_definite_covariance_is_refused(small_bank):
    def edit(a, m):
        a["hsmm/covs"][0, 0] = -np.eye(a["hsmm/covs"].shape[-1])

    with pytest.raises(BankError, match="hsmm/covs.*not positive definite"):
        Bank.from_bytes(_repacked(small_bank, edit))


def test_nan_wrong_shape_bad_pmf_and_version_are_refused(small_bank):
    def nan(a, m):
        a["gmm/means"][0, 0, 0] = np.nan

    def shape(a, m):
        a["hsmm/means"] = a["hsmm/means"][:, :-1]

    def pmf(a, m):
        a["hsmm/duration_pmf"][0, 0] *= 2

    for edit, msg in ((nan, "NaN"), (shape, "shape"), (pmf, "probability distribution")):
        with pytest.raises(BankError, match=msg):
            Bank.from_bytes(_repacked(small_bank, edit))
    blob = bytes(small_bank.to_bytes())
    n = struct.unpack("<Q", blob[8:16])[0]
    header = json.loads(blob[16:16 + n])
    header["version"] = 99
    hb = json.dumps(header).encode()
    with pytest.raises(BankError, match="version 99"):
        Bank.from_bytes(bank_mod.MAGIC + struct.pack("<Q", len(hb)) + hb + blob[16 + n:])


def test_unknown_label_is_a_clear_error(small_bank):
    with pytest.raises(KeyError, match="no label 'Q'"):
        small_bank.letter_hsmm("Q")


def test_recognition_hsmm_at_a_tempo_is_the_model_of_the_faster_motion(small_bank,
                                                                         small_data):
    b = small_bank
    p = b.recognition_hsmm(0.5, tempo=1.25)
    np.testing.assert_array_equal(p.duration_pmf,
                                  b.durations.sharpened(0.5).retimed(1.25).pmf())
    f = np.array([1.0, 1.0, 1.25, 1.25])  # positions, then velocities
    np.testing.assert_allclose(p.means, b.hsmm.means * f)
    np.testing.assert_allclose(p.covs, b.hsmm.covs * np.outer(f, f))
    np.testing.assert_array_equal(b.recognition_hsmm(1.0, tempo=1.0).means, b.hsmm.means)
    # every demonstration replayed a quarter faster is likelier under the model at 1.25
    # than under the model at its own tempo, and the other way round
    pos = small_data["P"].pos
    i = b.index("P")
    ll = {}
    for speed in (1.0, 1.25):
        x = features(retimed(pos, speed), small_data.dt, b.kinds)
        for tempo in (1.0, 1.25):
            q = b.recognition_hsmm(1.0, tempo=tempo)
            ll[speed, tempo] = recognize_batch(q, x).log_likelihood[:, -1, i]
    assert np.all(ll[1.25, 1.25] > ll[1.25, 1.0]) and np.all(ll[1.0, 1.0] > ll[1.0, 1.25])
    assert b.expected_lengths.shape == (len(b.labels),)
    np.testing.assert_allclose(b.expected_lengths, 120, rtol=0.02)  # the generator's length
    with pytest.raises(ValueError, match="tempo must be a positive number"):
        b.recognition_hsmm(tempo=0.0)


def test_calibration_round_trips_and_bad_calibration_is_refused(small_bank):
    cal = small_bank.with_calibration({"temperature": 12.5, "dof": 3.0, "duration_scale": 0.25})
    back = Bank.from_bytes(cal.to_bytes())
    assert back.temperature == 12.5 and back.dof == 3.0 and back.duration_scale == 0.25
    sharp = back.recognition_hsmm()
    np.testing.assert_array_equal(sharp.duration_pmf,
                                  small_bank.durations.sharpened(0.25).pmf())
    np.testing.assert_array_equal(sharp.means, small_bank.hsmm.means)
    assert small_bank.recognition_hsmm() is small_bank.hsmm  # not calibrated: as fitted
    gauss = Bank.from_bytes(small_bank.with_calibration({"temperature": 2.0,
                                                          "dof": None}).to_bytes())
    assert gauss.dof == float("inf")
    assert small_bank.dof == float("inf") and small_bank.temperature == 1.0  # not calibrated
    for key, bad in (("dof", -1.0), ("dof", "3"), ("temperature", 0.0), ("temperature", None),
                     ("duration_scale", 0.0), ("duration_scale", float("nan")),
                     ("duration_scale", None), ("duration_scale", True)):
        def edit(a, m, key=key, bad=bad):
            m["calibration"] = {"temperature": 10.0, "dof": 3.0, key: bad}

        with pytest.raises(BankError, match=f"calibration {key} must be a positive number"):
            Bank.from_bytes(_repacked(small_bank, edit))
    for bad in ([], [0.0], "1", [1.0, "fast"]):
        def edit(a, m, bad=bad):
            m["calibration"] = {"temperature": 10.0, "tempos": bad}

        with pytest.raises(BankError, match="calibration tempos must be a list"):
            Bank.from_bytes(_repacked(small_bank, edit))


def test_one_letter_model_at_a_tempo_is_its_row_of_all_letters(small_bank):
    """letter_hsmm retimes and sharpens one letter's durations alone (not every letter's to
    return one): the same arrays, bit for bit, as its row of recognition_hsmm."""
    import numpy as np

    for tempo, scale in ((1.0, 1.0), (1.1, 1.0), (0.8, 0.25), (1.0, 0.5), (2.0, 1 / 32)):
        every = small_bank.recognition_hsmm(scale, tempo=tempo)
        for i, lab in enumerate(small_bank.labels):
            one, row = small_bank.letter_hsmm(lab, tempo=tempo, duration_scale=scale), every[i]
            for name in ("initial_probs", "transition_matrix", "means", "covs",
                         "duration_pmf"):
                assert np.array_equal(getattr(one, name), getattr(row, name)), (tempo, lab, name)
