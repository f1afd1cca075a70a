"""Edge rules that mutation testing (bench/mutation.py, issue 12 section 4) found no test for:
each test fails when the rule named in its docstring is changed."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.protocols import Edge, Message
from teleseg.protocols.edge import SPEEDUP_RANGE
from teleseg.recognition.tempo import TEMPO_BOUNDS
from teleseg.synthesis.trajectory import Limits


def _edge(bank, letter="O"):
    e = Edge(bank, Limits(300.0, 1e4))
    e.reset(bank.hsmm[bank.index(letter)].means[0, :2])
    return e


def _cmd(seq, kind="letter", letter="O", t=0.0, **kw):
    kw.setdefault("entries", (0.0,))
    kw.setdefault("speedup", 2.0)
    return Message(kind, seq, t, ttl=kw.pop("ttl", 100.0), t_op=kw.pop("t_op", t),
                   letter=letter, **kw)


def _accepted(bank, **kw) -> bool:
    e = _edge(bank)
    e.on_message(0.0, _cmd(0, **kw))
    return e.stats.rejected == 0 and e.plan is not None


def test_speed_ups_and_tempos_are_accepted_up_to_the_range_bounds_inclusive(small_bank):
    """``lo <= speedup <= hi`` and ``TEMPO_BOUNDS[0] <= tempo <= TEMPO_BOUNDS[1]``: the bounds
    themselves are commands the Edge executes, a hair beyond them it refuses."""
    lo, hi = SPEEDUP_RANGE
    assert _accepted(small_bank, speedup=lo) and _accepted(small_bank, speedup=hi)
    assert not _accepted(small_bank, speedup=lo * 0.99)
    assert not _accepted(small_bank, speedup=hi * 1.01)
    tlo, thi = TEMPO_BOUNDS
    assert _accepted(small_bank, tempo=tlo) and _accepted(small_bank, tempo=thi)
    assert not _accepted(small_bank, tempo=tlo * 0.99)
    assert not _accepted(small_bank, tempo=thi * 1.01)


def test_a_timeline_may_name_every_state_but_no_more(small_bank):
    """``len(entries) > n_states`` is refused: as many entries as states is a whole letter."""
    K = small_bank.n_states
    assert _accepted(small_bank, entries=tuple(0.1 * k for k in range(K)))
    assert not _accepted(small_bank, entries=tuple(0.1 * k for k in range(K + 1)))


def test_segments_are_checked_against_the_states_or_the_stored_segments(small_bank):
    """``0 <= segment < n``: ``n`` the letter's HSMM states for a synthesized segment, its
    stored segments for a replay (``waypoints`` given); both ends checked."""
    K = small_bank.n_states
    for seg, ok in ((0, True), (K - 1, True), (K, False), (-1, False)):
        e = _edge(small_bank)
        e.on_message(0.0, _cmd(0, kind="segment", segment=seg))
        assert (e.stats.rejected == 0) == ok, seg
    n = small_bank.segments["O"].n_segments
    wp = ((0.0, 0.0), (1.0, 1.0))
    for seg, ok in ((n - 1, True), (n, False)):
        e = _edge(small_bank)
        e.on_message(0.0, _cmd(0, kind="segment", segment=seg, waypoints=wp))
        assert (e.stats.rejected == 0) == ok, seg
        assert len(e.pending) == (1 if ok else 0)  # replays wait for their start


def test_accepted_commands_and_ends_are_acknowledged_by_seq_and_only_those(small_bank):
    """``_acks`` gets the ``seq`` of every accepted command and end, none of a rejected,
    duplicated or expired one; ``drain_acks`` empties them."""
    e = _edge(small_bank)
    e.on_message(0.0, _cmd(3))
    e.on_message(0.0, _cmd(3))  # duplicate
    e.on_message(0.0, _cmd(4, letter="Q"))  # rejected
    e.on_message(5.0, _cmd(5, ttl=1.0))  # expired: sent at 0, 5 s ago
    e.on_message(0.1, Message("end", 6, 0.1, t_op=0.1))
    assert e.drain_acks() == [3, 6] and e.drain_acks() == []
    assert (e.stats.duplicate, e.stats.rejected, e.stats.expired) == (1, 1, 1)


def test_a_message_is_fresh_up_to_its_ttl_and_a_heartbeat_keeps_plans_valid(small_bank):
    """``age > ttl`` expires (a message exactly ``ttl`` old is still on time); a beat moves
    ``_valid_until`` to its ``send_time + ttl``, the newest of all fresh messages."""
    e = _edge(small_bank)
    e.on_message(1.0, _cmd(0, t=0.0, ttl=1.0))
    assert e.stats.expired == 0 and e.plan is not None
    assert e._valid_until == pytest.approx(1.0)
    e.on_message(1.5, Message("beat", 1, 1.2, ttl=1.0))
    assert e._valid_until == pytest.approx(2.2)
    e.on_message(1.6, Message("beat", 2, 0.9, ttl=1.0))  # an older one: no step back
    assert e._valid_until == pytest.approx(2.2)


def test_samples_dedup_by_seq_and_drop_out_of_order_times(small_bank):
    """Samples: ``seq <= last`` is a duplicate; a newer seq with ``t_op <= last followed`` is
    stale; the followed sample is the newest one (no jitter buffer)."""
    e = _edge(small_bank)
    z = (0.0, 0.0)
    e.on_message(0.0, Message("sample", 0, 0.0, t_op=0.0, position=(1.0, 1.0), velocity=z))
    e.on_message(0.0, Message("sample", 1, 0.01, t_op=0.01, position=(2.0, 1.0), velocity=z))
    e.on_message(0.0, Message("sample", 1, 0.01, t_op=0.01, position=(2.0, 1.0), velocity=z))
    e.on_message(0.0, Message("sample", 2, 0.01, t_op=0.01, position=(9.0, 9.0), velocity=z))
    assert (e.stats.duplicate, e.stats.stale) == (1, 1)
    r = e.step(0.02)
    assert r.mode == "follow" and r.progress == pytest.approx(0.01)
    np.testing.assert_allclose(r.position, (2.0, 1.0))


def test_the_pen_up_pose_is_followed_only_when_newer_than_the_last_sample(small_bank):
    """An end with a position after the last sample is followed like a sample (``t_op >
    last``); one at the last sample's time adds nothing."""
    z = (0.0, 0.0)
    e = _edge(small_bank)
    e.on_message(0.0, Message("sample", 0, 0.0, t_op=0.5, position=(1.0, 1.0), velocity=z))
    e.on_message(0.0, Message("end", 1, 0.5, t_op=0.5, position=(3.0, 3.0)))
    assert len(e.samples) == 1 and e.end_t_op == 0.5
    e.on_message(0.0, Message("end", 2, 0.6, t_op=0.6, position=(3.0, 3.0)))
    assert len(e.samples) == 2 and e.samples[-1][0] == 0.6
    r = e.step(0.7)
    np.testing.assert_allclose(r.position, (3.0, 3.0))
    assert e.finish_time == pytest.approx(0.7)  # it followed the operator's last sample
