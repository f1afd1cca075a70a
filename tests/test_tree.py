"""The motion tree (teleseg.cloud.tree), the tree protocol and the speed-up on demand, on a
hand-made alphabet whose letters "a" and "b" share their first half exactly."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from teleseg.cloud.bank import Bank, BankError
from teleseg.cloud.tree import build_tree, covers, node_members, tree_of

DT = 1.0 / 60.0
N = 90  # samples per demonstration: 1.5 s


def _stroke(corners, rng, n=N):
    """A polyline through ``corners`` at minimum-jerk timing per leg, slightly perturbed."""
    corners = np.asarray(corners, float)
    legs = len(corners) - 1
    per = np.full(legs, n // legs)
    per[: n - per.sum()] += 1
    out = []
    for i in range(legs):
        s = np.linspace(0, 1, per[i], endpoint=i == legs - 1)
        s = 10 * s**3 - 15 * s**4 + 6 * s**5
        out.append(corners[i] + s[:, None] * (corners[i + 1] - corners[i]))
    p = np.concatenate(out)
    return p + rng.normal(0, 0.05, size=2) + rng.normal(0, 0.02, size=p.shape)


@pytest.fixture(scope="module")
def shared_data():
    from teleseg.data.dataset import Dataset, Demos

    rng = np.random.default_rng(0)
    shapes = {"a": [(-6, 0), (0, 0), (0, 6)],  # the same first leg...
              "b": [(-6, 0), (0, 0), (0, -6)],  # ...then up or down
              "c": [(4, 6), (4, -6), (-4, -6)]}
    return Dataset("shared", {
        L: Demos(L, np.stack([_stroke(c, rng) for _ in range(6)]), DT,
                 tuple(f"{L}{i}" for i in range(6)))
        for L, c in shapes.items()})


@pytest.fixture(scope="module")
def shared_bank(shared_data):
    from teleseg.cloud.train import TrainConfig, train_bank

    train, _ = shared_data.split(5)
    # temperature 5: a posterior tempered as a calibrated bank's is (without it, five nearly
    # identical demonstrations make the filter sure of "a" or "b" before they part)
    return train_bank(train, TrainConfig(n_states=6, max_iter=15)).with_tree() \
        .with_calibration({"temperature": 5.0})


def test_tree_finds_the_shared_beginning(shared_bank):
    tree = shared_bank.tree
    (node,) = tree.super_nodes
    assert node.name == "{a,b}"
    assert node_members(node.name) == ("a", "b") and node_members("a") is None
    # the first leg is half of the letter, 0.75 s; drawn alike for most of it
    assert 0.4 < node.shared_s < 0.9
    # the meta-segment: the medoid's first states, none of which ends after the shared time
    ends = np.cumsum(shared_bank.durations.mean()[node.medoid]) * DT
    assert ends[node.last_state] <= node.shared_s + 1e-9
    assert node.model.n_states == node.last_state + 1
    A = node.model.transition_matrix
    assert A[-1, -1] == 1.0 and np.allclose(A.sum(-1), 1.0)
    assert [n.name for n in tree.chain(shared_bank.index("a"))] == ["{a,b}"]
    assert tree.chain(shared_bank.index("c")) == []
    leaves = [n for n in tree.nodes if n.is_leaf]
    assert [n.name for n in leaves] == ["a", "b", "c"]
    assert covers("{a,b}", "a") and not covers("{a,b}", "c") and covers("c", "c")


def test_tree_round_trips_through_the_bank_file(shared_bank):
    again = Bank.from_bytes(shared_bank.to_bytes())
    for x, y in zip(shared_bank.tree.nodes, again.tree.nodes, strict=True):
        assert (x.name, x.members, x.shared_s, x.parent, x.medoid, x.last_state) == \
            (y.name, y.members, y.shared_s, y.parent, y.medoid, y.last_state)
        if x.model is not None:
            for f in dataclasses.fields(x.model):
                np.testing.assert_array_equal(getattr(x.model, f.name), getattr(y.model, f.name))
    assert again.content_hash == shared_bank.content_hash
    # a bank without a tree: the protocols compute the same one from its models
    bare = dataclasses.replace(shared_bank, tree=None)
    assert [n.name for n in tree_of(bare).nodes] == [n.name for n in shared_bank.tree.nodes]
    assert Bank.from_bytes(bare.to_bytes()).tree is None


def test_plot_draws_the_tree(shared_bank, tmp_path):
    from teleseg.viz.tree import plot_motion_tree

    p = plot_motion_tree(shared_bank, tmp_path / "tree.png")
    assert p.stat().st_size > 10_000


def test_a_tree_with_members_outside_the_bank_is_refused(shared_bank):
    from teleseg.cloud.bank import pack, unpack

    meta, arrays = unpack(shared_bank.to_bytes())
    meta["tree"]["nodes"][1]["members"] = [0, 7]
    with pytest.raises(BankError, match="tree node 1 has members"):
        Bank.from_bytes(pack(meta, arrays))


def test_no_super_node_where_no_letters_share_a_beginning(shared_bank):
    tree = build_tree(shared_bank, min_shared_s=2.0)
    assert tree.super_nodes == [] and len(tree.nodes) == 4
    with pytest.raises(ValueError, match="tolerance"):
        build_tree(shared_bank, tol_cm=0.0)


# ------------------------------------------------------------------ the tree protocol
def _session(bank, demo, letter, protocol, delay, mode="fixed", rule=True):
    from teleseg.net.links import Link
    from teleseg.plants.integrator import IntegratorPlant
    from teleseg.recognition.commit import calibrated_rule
    from teleseg.sim.teleop import SessionConfig, run_session

    kw = {"rule": calibrated_rule()} if rule and protocol in ("II", "III", "tree") else {}
    cfg = SessionConfig(protocol=protocol, remote_kw=kw, speedup_mode=mode)
    links = (Link(delay, mode="stream"), Link(delay, mode="stream", seed=1))
    return run_session(bank, demo, letter, IntegratorPlant(dt=1 / 250), cfg, links=links,
                       keep_trace=True)


@pytest.mark.parametrize("letter", ["a", "b"])
def test_tree_protocol_executes_the_meta_segment_then_the_letter(shared_bank, shared_data,
                                                                 letter):
    demo = shared_data[letter].pos[5]  # held out
    r = _session(shared_bank, demo, letter, "tree", 0.5)
    ii = _session(shared_bank, demo, letter, "II", 0.5)
    assert r.messages["segment"] == 1 and r.messages["letter"] == 1
    assert r.wrong_commit is False and r.final_letter == letter
    # the meta-segment ran on its own before the letter was known (II only followed then)
    t, mode = r.trace["t"], r.trace["mode"]
    commit_arrives = r.commit_time_s + 0.5
    assert np.any((mode == "plan") & (t < commit_arrives - 0.1))
    assert not np.any((ii.trace["mode"] == "plan") & (t[: len(ii.trace["t"])] < commit_arrives))
    assert r.limit_violations == 0
    assert r.completion_lag_s <= ii.completion_lag_s + 0.05
    assert r.spatial_error_cm < 1.0


def test_tree_remote_sends_the_node_once_its_posterior_is_sure(shared_bank, shared_data):
    from teleseg.protocols import TreeRemote

    remote = TreeRemote(shared_bank, speedup=2.0)
    pos = shared_data["a"].pos[5]
    vel = np.gradient(pos, DT, axis=0)
    first = None
    for i in range(len(pos)):
        msgs = remote.on_sample(i * DT, pos[i], vel[i])
        nodes = [m for m in msgs if m.kind == "segment"]
        if nodes and first is None:
            first = i
            (m,) = nodes
            assert m.letter == "{a,b}" and m.segment == shared_bank.tree.super_nodes[0].last_state
            p = remote.node_posteriors(remote.filter.result().posterior)
            assert p[0] >= 0.99
        if remote.committed is not None:
            break
    assert first is not None and first + 1 >= 10  # the window: ten sure samples at least
    assert remote.nodes_sent == ["{a,b}"]
    assert shared_bank.labels[remote.committed] == "a"


def _cmd(kind, seq, letter, segment=None, entries=(0.0,), t=0.3):
    from teleseg.protocols import Message

    return Message(kind, seq, t, 2.5, t_op=t, letter=letter, segment=segment,
                   entries=entries, speedup=2.0)


def test_edge_blends_onto_the_letter_when_the_branch_was_wrong(shared_bank, shared_data):
    from teleseg.protocols import Edge

    node = shared_bank.tree.super_nodes[0]
    edge = Edge(shared_bank)
    start = shared_data["a"].pos[0, 0]
    edge.reset(start)
    edge.on_message(0.3, _cmd("segment", 1, node.name, node.last_state))
    assert edge.plan is not None and edge.plan.letter == "{a,b}" and not edge.plan.final
    now, pos = 0.3, start
    for _ in range(40):  # the robot tracks the meta-segment for 0.16 s
        now += 0.004
        ref = edge.step(now)
        pos = ref.position
        edge.observe(now, ref.position, ref.velocity)
    edge.on_message(now, _cmd("letter", 2, "c", t=now))  # the operator drew "c" after all
    assert edge.executed == ["{a,b}", "c"] and edge.committed_letter == "c"
    ref = edge.step(now + 0.004)
    assert np.linalg.norm(ref.position - pos) < 0.5  # from where the robot is: no jump
    assert edge.plan.final


def test_edge_refuses_unknown_nodes_and_skips_a_meta_segment_it_is_past(shared_bank):
    from teleseg.protocols import Edge

    node = shared_bank.tree.super_nodes[0]
    edge = Edge(shared_bank)
    edge.reset(np.zeros(2))
    edge.on_message(0.1, _cmd("segment", 1, "{a,c}", 0))  # not a node of the tree
    edge.on_message(0.1, _cmd("letter", 2, "{a,b}"))  # a node is never a whole letter
    edge.on_message(0.1, _cmd("segment", 3, "{a,b}", node.model.n_states))  # no such state
    assert edge.stats.rejected == 3 and edge.plan is None
    edge.progress = node.shared_s + 0.5  # the robot followed past the shared part
    edge.on_message(0.1, _cmd("segment", 4, "{a,b}", node.last_state))
    assert edge.plan is None and edge.executed == []


# ------------------------------------------------------------------ the speed-up on demand
def test_least_speedup():
    from teleseg.protocols.speedup import least_speedup

    assert least_speedup(2.0, 0.5, 2.0, margin_s=0.0) == pytest.approx(2.0 / 1.5)
    assert least_speedup(2.0, 0.0, 2.0, margin_s=0.0) == 1.0  # never slower than the operator
    assert least_speedup(1.0, 0.9, 2.0) == 2.0  # cannot be hidden: the maximum
    assert least_speedup(2.0, 0.1, 1.5, margin_s=0.0) == pytest.approx(2.0 / 1.9)
    assert least_speedup(10.0, 6.0, 1.5, margin_s=0.0) == 1.5  # never above the maximum
    with pytest.raises(ValueError, match="s_max"):
        least_speedup(1.0, 0.1, 0.0)


def test_fit_hides_a_short_delay_with_less_speed_up_than_fixed(shared_bank, shared_data):
    demo = shared_data["c"].pos[5]
    fixed = _session(shared_bank, demo, "c", "II", 0.25)
    fit = _session(shared_bank, demo, "c", "II", 0.25, mode="fit")
    assert fixed.completion_lag_s <= 0.1 and fit.completion_lag_s <= 0.1  # both hide it
    assert max(fit.speedups) < min(fixed.speedups) and min(fit.speedups) >= 1.0
    assert fit.peak_acc < fixed.peak_acc and fit.peak_jerk < fixed.peak_jerk
    assert fit.limit_violations == 0


def test_the_speed_up_is_relative_to_the_operators_tempo(shared_bank, shared_data):
    """A command carries the Remote's tempo; the Edge plans with the models of that tempo,
    so the same speed-up takes a slower operator's letter proportionally longer."""
    from teleseg.protocols import Edge, Message
    from teleseg.protocols.edge import plan_model
    from teleseg.protocols.timeline import alpha_at
    from teleseg.synthesis.reference import expected_remaining_steps

    base = dict(t_op=0.0, letter="c", entries=(0.0,), speedup=2.0)
    steps = {}
    for tempo in (None, 0.8):
        edge = Edge(shared_bank)
        edge.reset(shared_data["c"].pos[0, 0])
        edge.on_message(0.0, Message("letter", 1, 0.0, 2.5, tempo=tempo, **base))
        steps[tempo] = edge.plan.traj.n_steps
        p = plan_model(shared_bank, "c", tempo)
        n = expected_remaining_steps(p, alpha_at(p, (0.0,), 0.0, DT))
        assert edge.plan.progress_end == pytest.approx(n * DT, abs=0.05)
    assert steps[0.8] == pytest.approx(steps[None] / 0.8, rel=0.05)


@pytest.mark.parametrize("argv, what", [(["--protocols", "II,IV"], "unknown protocol"),
                                        (["--rules", "strict"], "commit rules"),
                                        (["--delays", "1,x"], "delays must be")])
def test_bench_latency_refuses_unknown_protocols_and_rules(argv, what, capsys):
    from teleseg.bench.latency import main

    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2 and what in capsys.readouterr().err
