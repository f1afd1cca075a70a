"""Which HSMM the Edge plans a command from (protocols.edge.plan_model): a letter's model at
the operator's tempo, or a super-node's meta-segment, the tree's own at the demonstrations'
tempo and cut from its medoid letter's model at another tempo."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.cloud.tree import meta_segment
from teleseg.protocols.edge import plan_model
from tests.test_tree import shared_bank, shared_data  # noqa: F401 (fixtures)


def _mean_duration(p):
    return float((p.duration_pmf @ np.arange(1, p.max_duration + 1)).sum())


def test_a_super_nodes_plan_is_its_meta_segment_at_the_operators_tempo(shared_bank):  # noqa: F811
    bank = shared_bank
    node = bank.tree.super_nodes[0]
    assert plan_model(bank, node.name) is node.model  # no tempo: the tree's own model
    assert plan_model(bank, node.name, 1.0) is node.model
    medoid = bank.labels[node.medoid]
    for tempo in (0.5, 2.0):
        m = plan_model(bank, node.name, tempo)
        want = meta_segment(bank.letter_hsmm(medoid, tempo=tempo), node.last_state)
        assert m.n_states == node.last_state + 1
        np.testing.assert_allclose(m.duration_pmf, want.duration_pmf)
        np.testing.assert_allclose(m.transition_matrix, want.transition_matrix)
    assert _mean_duration(plan_model(bank, node.name, 2.0)) < _mean_duration(node.model)
    assert _mean_duration(plan_model(bank, node.name, 0.5)) > _mean_duration(node.model)


def test_a_letters_plan_is_its_model_at_the_operators_tempo(shared_bank):  # noqa: F811
    bank = shared_bank
    L = bank.labels[0]
    np.testing.assert_array_equal(plan_model(bank, L).duration_pmf,
                                  bank.letter_hsmm(L).duration_pmf)
    np.testing.assert_allclose(plan_model(bank, L, 2.0).duration_pmf,
                               bank.letter_hsmm(L, tempo=2.0).duration_pmf)


def _node_msg(node, seq, entries, t=0.3):
    from teleseg.protocols import Message

    return Message("segment", seq, t, 2.5, t_op=t, letter=node.name, segment=node.last_state,
                   entries=entries, speedup=2.0)


def test_a_meta_segment_ends_at_its_last_entry_plus_the_mean_durations_from_there(
        shared_bank):  # noqa: F811
    from teleseg.protocols import Edge

    bank = shared_bank
    node = bank.tree.super_nodes[0]
    mean = node.model.duration_pmf @ np.arange(1, node.model.max_duration + 1)
    e = Edge(bank)
    assert e._node_end(_node_msg(node, 1, (0.25,))) == pytest.approx(0.25 + mean.sum() * bank.dt)
    assert e._node_end(_node_msg(node, 1, (0.25, 0.5))) == pytest.approx(
        0.5 + mean[1:].sum() * bank.dt)
    many = tuple(0.1 * k for k in range(node.model.n_states + 2))  # more entries than states
    k = node.model.n_states - 1
    assert e._node_end(_node_msg(node, 1, many)) == pytest.approx(
        many[k] + mean[k] * bank.dt)
    assert e._node_end(_node_msg(node, 1, ())) == pytest.approx(mean.sum() * bank.dt)


@pytest.mark.parametrize("before, executed", [(6, True), (-0.5, False), (-30, False)])
def test_a_meta_segment_the_robot_is_past_is_not_executed(  # noqa: F811
        shared_bank, before, executed):  # noqa: F811
    """``actual_progress >= node end - dt``: nothing to execute once the robot's progress is
    within a sample of the meta-segment's expected end."""
    from teleseg.protocols import Edge, Message

    bank = shared_bank
    node = bank.tree.super_nodes[0]
    e = Edge(bank)
    e.reset(np.zeros(2))
    msg = _node_msg(node, 5, (0.0,))
    end = e._node_end(msg)
    t_op = end - bank.dt - before * bank.dt  # before: samples before the end less one
    z = (0.0, 0.0)
    e.on_message(t_op, Message("sample", 1, t_op, 2.5, t_op=t_op, position=z, velocity=z))
    e.step(t_op)
    assert e.progress == t_op
    e.on_message(t_op, msg)
    assert (e.plan is not None) == executed
    assert e.executed == ([node.name] if executed else [])
