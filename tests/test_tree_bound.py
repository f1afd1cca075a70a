"""The measured bound of teleseg.bench.treebound: the ideal robot and the sure sets, on
hand-made posteriors whose answer is known."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.bench.treebound import ideal_finish, known_horizon, sure_events

DT = 0.1


def test_the_ideal_robot_follows_then_runs_at_the_speed_up():
    T = 4.0
    n = 41
    # nothing known beyond the samples: it follows them, done when the last one arrives
    K = np.arange(n) * DT
    assert ideal_finish(K, T, DT, 2.0) == pytest.approx(T, abs=0.02)
    # everything known from the first sample (the oracle): T / s
    assert ideal_finish(np.full(n, T), T, DT, 2.0) == pytest.approx(T / 2, abs=0.02)
    # the letter known at 1 s: 1 s following, then 3 s at 2x -> (T - c)(1 - 1/s) hidden
    K = np.where(np.arange(n) * DT >= 1.0, T, np.arange(n) * DT)
    assert ideal_finish(K, T, DT, 2.0) == pytest.approx(1.0 + 3.0 / 2, abs=0.02)
    # a shared motion up to 2 s known at 0.5 s: 0.5 following, 1.5 s of motion at 2x, then
    # the samples again (the robot is ahead of them until they catch up at 2 s), then 2 s more
    K = np.maximum(np.arange(n) * DT, np.where(np.arange(n) * DT >= 0.5, 2.0, 0.0))
    assert ideal_finish(K, T, DT, 2.0) == pytest.approx(T, abs=0.02)


def _post(rows):
    return np.asarray(rows, float)


def test_sure_sets_extend_the_horizon_and_wrong_sets_are_counted():
    n = 30
    # letters 0 and 1 share 1.5 s; the operator draws 0; from sample 5 on {0,1} holds 0.995,
    # from sample 20 on 0 alone does
    post = np.tile([0.5, 0.4, 0.1], (n, 1))
    post[5:] = [0.6, 0.395, 0.005]
    post[20:] = [0.995, 0.004, 0.001]
    S = np.array([[3.0, 1.5, 0.0], [1.5, 3.0, 0.0], [0.0, 0.0, 3.0]])
    K, wrong, used = known_horizon(sure_events(post, 0.99, 10, "any"), 0, n, S, 3.0, DT)
    assert not wrong
    assert K[13] == pytest.approx(1.3) and K[14] == pytest.approx(1.5)  # 10 samples from 5
    assert K[29] == pytest.approx(3.0) and K[28] == pytest.approx(2.8)
    assert [c for c, _ in used] == [(0, 1), (0,)]
    # letters only: nothing before sample 29
    K2, _, _ = known_horizon(sure_events(post, 0.99, 10, "letters"), 0, n, S, 3.0, DT)
    assert K2[14] == pytest.approx(1.4) and K2[29] == pytest.approx(3.0)
    # the operator draws letter 2: both sure sets are wrong, nothing is credited
    K3, wrong3, _ = known_horizon(sure_events(post, 0.99, 10, "any"), 2, n, S, 3.0, DT)
    assert wrong3 and np.allclose(K3, np.arange(n) * DT)


def test_speculation_gains_only_when_the_letter_is_known_before_the_shared_part_ends():
    from teleseg.bench import treebound as tb

    n = 30
    S = np.array([[3.0, 1.5, 0.0], [1.5, 3.0, 0.0], [0.0, 0.0, 3.0]])

    def finish(letter_from, node_rule):
        post = np.tile([0.5, 0.45, 0.05], (n, 1))  # {0,1} at 0.95: likely, not sure
        post[letter_from:] = [0.995, 0.004, 0.001]
        sure = tb.sure_events(post, 0.99, 10, "any")
        # sure: the whole alphabet (which shares nothing), then the letter
        assert all(len(c) == 1 or c == (0, 1, 2) for _, c in sure)
        ev = sure if node_rule is None else sorted(
            [e for e in sure if len(e[1]) == 1]
            + [e for e in tb.sure_events(post, *node_rule, "any") if len(e[1]) > 1])
        K, wrong, used = known_horizon(ev, 0, n, S, 3.0, DT)
        assert not wrong
        return ideal_finish(K, 3.0, DT, 2.0)

    # the letter sure at 2.9 s, after the shared 1.5 s: the robot ran ahead along {0,1}, then
    # waited for the samples; nothing gained (docs/tree.md)
    assert finish(20, (0.9, 3)) == pytest.approx(finish(20, None))
    # the letter sure at 1.3 s, inside the shared part: the robot is at 1.5 s of the letter
    # then (it ran {0,1} at 2x from 0.2 s), not at 1.3 s: done (3 - 1.5) / 2 later
    assert finish(4, None) == pytest.approx(1.3 + 1.7 / 2)
    assert finish(4, (0.9, 3)) == pytest.approx(1.3 + 1.5 / 2)
