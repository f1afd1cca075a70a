"""Which HSMM the Edge plans a command from (protocols.edge.plan_model): a letter's model at
the operator's tempo, or a super-node's meta-segment, the tree's own at the demonstrations'
tempo and cut from its medoid letter's model at another tempo."""

from __future__ import annotations

import numpy as np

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
