"""Issue 10, load, third round: the hop's decomposition in ``teleseg bench live``, and the
changes that shortened it."""

from __future__ import annotations

import numpy as np

from teleseg.bench.live import hop_parts, summarize_level


def _level(recs, hosts):
    return summarize_level(1, recs, hosts, 1.0, 1, "none", len(recs), 1.0)["level"]


def test_the_hop_parts_add_up_to_the_hop_message_by_message():
    rng = np.random.default_rng(3)
    n = 200
    send = np.cumsum(rng.uniform(0.01, 0.02, n))
    put = send + rng.uniform(0.0002, 0.002, n)
    recv = put + rng.uniform(0.0001, 0.003, n)
    offset = rng.uniform(-2e-4, 2e-4, n)
    received = [["sample", i + 1, send[i], recv[i], offset[i], 1e-4] for i in range(n)]
    recs = [{"session": "s", "ticks": 10, "deadlines": 10, "missed_deadlines": 0,
             "how": "done", "received": received}]
    # the Remote host's send times, a command the Edge never got among them
    sent = [[i + 1, send[i], put[i]] for i in range(n)] + [[n + 7, 99.0, 99.1]]
    hosts = [{"role": "remote", "cpu_s": 1.0, "wall_s": 1.0,
              "per_session": {"s": {"back_hop_ms": None, "sent": sent}}}]
    parts = hop_parts(recs, hosts)
    assert parts["n"] == n
    for k, v in (("remote", put - send), ("transport", recv - put), ("offset", offset)):
        assert np.isclose(parts[k]["median"], 1e3 * np.median(v), rtol=0, atol=1e-9)
        assert np.isclose(parts[k]["p99"], 1e3 * np.quantile(v, 0.99), rtol=0, atol=1e-9)
    lv = _level(recs, hosts)
    assert lv["hop_parts_ms"] == parts
    hop = 1e3 * (recv + offset - send)
    assert np.isclose(lv["hop_delay_ms_median"], np.median(hop), rtol=0, atol=1e-9)
    # another session's numbers are not this one's
    other = [{"role": "remote", "cpu_s": 1.0, "wall_s": 1.0,
              "per_session": {"t": {"back_hop_ms": None, "sent": sent}}}]
    assert hop_parts(recs, other) is None and _level(recs, other)["hop_parts_ms"] is None
