"""More Edge rules that mutation testing (bench/mutation.py) found unguarded: each test fails
when the rule named in its docstring is changed."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.protocols import Edge, Message


def test_every_message_is_counted_once_as_received(small_bank):
    """``stats.received += 1`` for every message handed to the Edge, dropped ones too."""
    e = Edge(small_bank)
    e.reset(np.zeros(2))
    z = (0.0, 0.0)
    msgs = [Message("sample", 0, 0.0, t_op=0.0, position=z, velocity=z),
            Message("sample", 0, 0.0, t_op=0.0, position=z, velocity=z),  # duplicate
            Message("beat", 1, 0.0), Message("end", 2, 0.0, t_op=0.0)]
    for m in msgs:
        e.on_message(0.01, m)
    assert e.stats.received == len(msgs)


def test_the_jitter_buffer_plays_out_at_the_least_delay_seen_plus_the_buffer(small_bank):
    """``_min_delay = min(_min_delay, now - t_op)``: samples are followed ``min delay +
    jitter_buffer`` after they were drawn, interpolated, whatever the later samples took."""
    e = Edge(small_bank, jitter_buffer=0.05)
    e.reset(np.zeros(2))
    z = (0.0, 0.0)
    for k, delay in enumerate((0.3, 0.2, 0.25, 0.4, 0.22)):
        t_op = 0.1 * k
        e.on_message(t_op + delay, Message("sample", k, t_op, t_op=t_op,
                                           position=(10.0 * k, 0.0), velocity=z))
    r = e.step(0.6)  # due: 0.6 - 0.2 - 0.05 = 0.35, between the samples at 0.3 and 0.4
    assert r.mode == "follow" and r.progress == pytest.approx(0.35)
    np.testing.assert_allclose(r.position, (35.0, 0.0), atol=1e-9)
