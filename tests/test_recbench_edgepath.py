"""Fig. 7's synthesis error on the Edge's path (teleseg.bench.recbench.edgepath): the plan is
the one a real Edge block executes; it equals the belief-based figure where the inputs are the
same (a point-mass belief, the Edge's horizon) and differs where they are not."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.bench.recbench.edgepath import (
    belief_error,
    edge_error,
    edge_plan,
    path_error,
    timeline_message,
)
from teleseg.data.features import features
from teleseg.protocols.edge import Edge
from teleseg.protocols.messages import Message
from teleseg.protocols.timeline import alpha_at
from teleseg.recognition.online import LetterFilter
from teleseg.synthesis.reference import horizon

LETTER = "P"
N_SEEN = 50  # samples of the demonstration the Remote has seen


@pytest.fixture(scope="module")
def seen(small_bank, small_data):
    """A demonstration of ``LETTER``, the filter after ``N_SEEN`` of its samples, the letter's
    most likely state after each of them, their times and the robot's state (the demo's)."""
    bank = small_bank
    pos = small_data[LETTER].pos[-1]
    x = features(pos[None], bank.dt, bank.kinds)[0]
    vel = np.gradient(pos, bank.dt, axis=0)
    f = LetterFilter.from_bank(bank)
    li = bank.index(LETTER)
    states = []
    for t in range(N_SEEN):
        states.append(int(f.update(x[t]).state[li]))
    times = np.arange(N_SEEN) * bank.dt
    x0 = np.concatenate([pos[N_SEEN - 1], vel[N_SEEN - 1]])
    return {"bank": bank, "pos": pos, "vel": vel, "filter": f, "states": np.array(states),
            "times": times, "x0": x0, "rest": pos[N_SEEN:], "li": li}


def test_path_error_is_eq18_and_holds_the_shorter_motion_at_its_end():
    a = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    b = np.array([[0.0, 1.0], [1.0, 1.0], [2.0, 1.0]])
    assert path_error(a, b) == pytest.approx(1.0)  # same lengths: the plain mean
    # the plan stops after one sample: it is held at (0, 0) while the operator goes on
    assert path_error(a[:1], b) == pytest.approx((1.0 + np.sqrt(2) + np.sqrt(5)) / 3)
    assert path_error(b, a[:1]) == path_error(a[:1], b)
    with pytest.raises(ValueError, match="at least one sample"):
        path_error(a[:0], b)


def test_edge_plan_is_what_an_edge_block_executes(seen):
    bank, times = seen["bank"], seen["times"]
    edge = Edge(bank)
    for i, t in enumerate(times):  # the robot follows the samples up to the commit
        edge.on_message(t, Message("sample", i, t, t_op=t, position=tuple(seen["pos"][i]),
                                   velocity=tuple(seen["vel"][i])))
        edge.step(t)
    now = float(times[-1])
    edge.observe(now, seen["x0"][:2], seen["x0"][2:])
    msg = timeline_message(bank, LETTER, seen["states"], times)
    edge.on_message(now, msg)
    assert edge.plan is not None and edge.plan.letter == LETTER
    plan = edge_plan(bank, LETTER, seen["states"], times, seen["x0"])
    np.testing.assert_array_equal(edge.plan.traj.positions, plan.positions)


def test_equals_the_belief_figure_where_the_inputs_are_identical(seen):
    bank = seen["bank"]
    params = bank.letter_hsmm(LETTER)
    msg = timeline_message(bank, LETTER, seen["states"], seen["times"])
    alpha = alpha_at(params, msg.entries, float(seen["times"][-1]), bank.dt)  # the Edge's
    h = horizon(params, alpha)  # the Edge's horizon, as the operator's remaining length
    rest = seen["pos"][N_SEEN:N_SEEN + h]
    rest = np.concatenate([rest, np.repeat(rest[-1:], h - len(rest), axis=0)])
    assert len(rest) == h
    ours = edge_error(bank, LETTER, seen["states"], seen["times"], seen["x0"], rest)
    assert ours == belief_error(params, alpha, seen["x0"], rest, bank.dt, bank.kinds)


def test_differs_from_the_belief_figure_where_the_edge_knows_less(seen):
    bank, f = seen["bank"], seen["filter"]
    params = bank.letter_hsmm(LETTER)
    belief = f.alpha()[seen["li"]]  # the Remote's whole forward variable
    assert np.count_nonzero(belief > 1e-9) > 1  # not the point mass a timeline gives
    rest = seen["rest"]
    plan = edge_plan(bank, LETTER, seen["states"], seen["times"], seen["x0"])
    assert plan.n_steps != len(rest)  # the Edge's horizon is not the operator's
    ours = edge_error(bank, LETTER, seen["states"], seen["times"], seen["x0"], rest)
    theirs = belief_error(params, belief, seen["x0"], rest, bank.dt, bank.kinds)
    assert np.isfinite(ours) and np.isfinite(theirs)
    assert abs(ours - theirs) > 1e-3
