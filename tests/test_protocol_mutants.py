"""Remote and Edge behaviour that mutation testing (bench/mutation.py, issue 12 section 4)
found no test for: each test fails when the rule named in its docstring is changed."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.protocols import PROTOCOLS, Edge
from teleseg.recognition import CommitRule


def _draw(remote, bank, letter="O", n=None):
    """Feed ``remote`` the mean path of ``letter`` (its states' means), sample by sample."""
    p = bank.hsmm[bank.index(letter)].means[:, :2]
    path = np.concatenate([np.linspace(p[k], p[k + 1], 8, endpoint=False)
                           for k in range(len(p) - 1)] + [p[-1:]])
    vel = np.gradient(path, bank.dt, axis=0)
    out = []
    for i in range(len(path) if n is None else n):
        out += remote.on_sample(i * bank.dt, path[i], vel[i])
    return out, path


def test_the_remote_sends_at_2x_with_a_one_second_ttl_by_default(small_bank):
    """Defaults (the paper's speed-up 2, a time-to-live of 1 s): ``speedup=2.0`` and
    ``ttl=1.0`` in ``Remote.__init__``."""
    remote = PROTOCOLS["oracle"](small_bank, letter="O")
    msgs, _ = _draw(remote, small_bank, n=1)
    (cmd,) = [m for m in msgs if m.kind == "letter"]
    assert cmd.speedup == 2.0 and cmd.ttl == 1.0
    assert PROTOCOLS["II"](small_bank).speedup == 2.0


def test_messages_are_numbered_one_by_one_and_counted_per_kind(small_bank):
    """Every message gets the next sequence number (a receiver counts a gap as a loss: ``+= 1``,
    from 0), and ``sent`` counts what went out per kind (each count starts at 0)."""
    remote = PROTOCOLS["II"](small_bank, rule=CommitRule(window=5))
    msgs, path = _draw(remote, small_bank)
    msgs += remote.on_end(len(path) * small_bank.dt, path[-1])
    assert [m.seq for m in msgs] == list(range(len(msgs)))
    kinds = ("sample", "segment", "letter", "revision", "end")
    assert remote.sent == {k: sum(m.kind == k for m in msgs) for k in kinds}
    assert remote.sent["letter"] == 1 and remote.sent["sample"] > 0
    remote.reset()
    assert remote.sent == dict.fromkeys(kinds, 0)


def test_commands_carry_the_tempo_only_when_it_is_not_the_demonstrations(small_bank):
    """``tempo = None if filter.tempo == 1.0``: at the demonstrations' tempo the command says
    nothing (schema 2 readers), at another it names the tempo its models were drawn at."""
    remote = PROTOCOLS["oracle"](small_bank, letter="O")
    msgs, _ = _draw(remote, small_bank, n=1)
    assert [m.tempo for m in msgs if m.kind == "letter"] == [None]
    remote.tempo.tempo = 0.8  # as if the operator's letters so far were drawn at 0.8x
    remote.reset()
    assert remote.filter.tempo == 0.8  # the next letter is recognized at that tempo
    msgs, _ = _draw(remote, small_bank, n=1)
    assert [m.tempo for m in msgs if m.kind == "letter"] == [0.8]


def test_a_remote_without_tempo_adaptation_resets_its_filter_in_place(small_bank):
    """``if self.tempo is not None and ...`` in ``reset``: without a tracker the filter stays
    the demonstrations' (and reset does not touch the missing tracker)."""
    remote = PROTOCOLS["II"](small_bank, adapt_tempo=False)
    f = remote.filter
    _draw(remote, small_bank, n=5)
    remote.reset()
    assert remote.filter is f and remote.filter.tempo == 1.0 and remote.tempo is None


@pytest.fixture()
def edge(small_bank):
    e = Edge(small_bank)
    e.reset(small_bank.hsmm[small_bank.index("O")].means[0, :2])
    return e
